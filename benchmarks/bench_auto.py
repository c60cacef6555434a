"""Which integrator `auto` should pick: RK4, Rodas4 and Dormand-Prince on the built-in
scenarios, each controller, timed and checked against Radau.

Run: python benchmarks/bench_auto.py [CASE ...] [--every K | --scenarios S,...] [--controllers C,...]
     [--methods M,...] [--reps R] [--dopri-tol TOL] [--ref-tol TOL] [--per-run]
     (default: wang1997 ieee39, every scenario, every controller, every method; --every 6 takes
     every sixth scenario; --per-run prints each run's error and where it is largest)
Per run: the whole `simulate` call, best of R (default 3), for each method and for `auto`, and
the largest delta error against scipy's Radau at rtol = atol = 1e-11 at every sample of the
run (a run that loses synchronism up to where it stops, as tests/test_accuracy.py compares).
The table gives, per case and controller, the median time of each method, the median of its
per-run ratio to RK4's time in the same run (RK4 is what `auto` used for these loops before
2026-12-21, but for the robust design), the worst error over all the runs, whether every
method gave RK4's verdict (stable or not), and what `auto` picked.
"""

import argparse
import dataclasses
import statistics
import time

import numpy as np

METHODS = ("rk4", "rodas4", "dopri5", "auto")
CONTROLLERS = ("robust", "paper", "none", "lqr", "avr", "avr_pss")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=["wang1997", "ieee39"])
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--dopri-tol", type=float, default=None)
    ap.add_argument("--scenarios", default=None, help="comma-separated names (instead of --every)")
    ap.add_argument("--methods", default=",".join(METHODS), help="a subset of " + ",".join(METHODS))
    ap.add_argument("--ref-tol", type=float, default=1e-11, help="Radau's rtol = atol")
    ap.add_argument("--per-run", action="store_true")
    args = ap.parse_args()
    methods = tuple(args.methods.split(","))
    if not set(methods) <= set(METHODS):
        ap.error(f"--methods: unknown {', '.join(sorted(set(methods) - set(METHODS)))} "
                 f"(choose from {', '.join(METHODS)})")
    base = "rk4" if "rk4" in methods else methods[0]
    from symdfl.control.controllers import controller_gains
    from symdfl.data.load import load_case
    from symdfl.errors import SymdflError
    from symdfl.grid.stages import prepare
    from symdfl.options import DEFAULT_OPTIONS
    from symdfl.sim.reference import reference_run
    from symdfl.sim.simulate import simulate
    opt = DEFAULT_OPTIONS if args.dopri_tol is None else \
        dataclasses.replace(DEFAULT_OPTIONS, dopri_tol=args.dopri_tol)
    print(f"dopri_tol {opt.dopri_tol:g}, rodas_tol {opt.rodas_tol:g}; times in ms (median over "
          f"the runs, each the best of {args.reps}); ratio = median of the per-run time / {base}'s; "
          f"reference Radau at {args.ref_tol:g}")
    print(f"{'case':9s} {'controller':9s} {'runs':>4s} {'stable':>6s} | "
          + " | ".join(f"{m:>6s} ms  ratio  worst err" for m in methods) + " | verdicts | auto picked")
    for cname in args.cases:
        case = load_case(cname)
        scenarios = (args.scenarios.split(",") if args.scenarios
                     else [s.name for s in case.scenarios][::args.every])
        for ctl in args.controllers.split(","):
            try:
                K = controller_gains(case, ctl)
            except SymdflError:
                continue
            times = {m: [] for m in methods}
            errs = {m: [] for m in methods}
            picked, stable, same = set(), 0, True
            for scen in scenarios:
                prep = prepare(case, scen)
                verdicts = set()
                for m in methods:
                    tr = simulate(case, scen, ctl, prepared=prep, method=m, options=opt)
                    best = float("inf")
                    for _ in range(args.reps):
                        t0 = time.perf_counter()
                        simulate(case, scen, ctl, prepared=prep, method=m, options=opt)
                        best = min(best, time.perf_counter() - t0)
                    times[m].append(best * 1e3)
                    if m == "auto":
                        picked.add(tr.method)
                    if m == base:
                        stable += bool(tr.stable)
                    verdicts.add(bool(tr.stable))
                    ref = reference_run(case, prep, ctl, K, tr.v0, tr.t, rtol=args.ref_tol,
                                        atol=args.ref_tol)
                    k = min(len(ref), tr.t.size)
                    e = np.abs(ref[:k, :case.n] - tr.delta[:k]).max(axis=1)
                    errs[m].append(float(e.max()))
                    if args.per_run:
                        print(f"  {scen} {ctl} {m}: {'stable' if tr.stable else 'lost'}, "
                              f"{tr.t.size} samples, error {e.max():.2e} at t = "
                              f"{tr.t[int(e.argmax())]:.4f} s (end {tr.t[-1]:.4f} s)", flush=True)
                same = same and len(verdicts) == 1
            cells = []
            for m in methods:
                ratio = statistics.median(a / b for a, b in zip(times[m], times[base]))
                worst = f"{max(errs[m]):.1e}" if errs[m] else "-"
                cells.append(f"{statistics.median(times[m]):9.2f} {ratio:6.2f} {worst:>10s}")
            print(f"{cname:9s} {ctl:9s} {len(scenarios):4d} {stable:6d} | " + " | ".join(cells)
                  + f" | {'same' if same else 'DIFFER'} | " + ",".join(sorted(picked)), flush=True)


if __name__ == "__main__":
    main()
