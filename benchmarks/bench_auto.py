"""Which integrator `auto` should pick: RK4, Rodas4 and Dormand-Prince on the built-in
scenarios, each controller, timed and checked against Radau.

Run: python benchmarks/bench_auto.py [CASE ...] [--every K] [--controllers C,...] [--reps R]
     [--dopri-tol TOL]   (default: wang1997 ieee39, every scenario, every controller;
     --every 6 takes every sixth scenario)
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
    args = ap.parse_args()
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
          f"the runs, each the best of {args.reps}); ratio = median of the per-run time / RK4's")
    print(f"{'case':9s} {'controller':9s} {'runs':>4s} {'stable':>6s} | "
          + " | ".join(f"{m:>6s} ms  ratio  worst err" for m in METHODS) + " | verdicts | auto picked")
    for cname in args.cases:
        case = load_case(cname)
        scenarios = [s.name for s in case.scenarios][::args.every]
        for ctl in args.controllers.split(","):
            try:
                K = controller_gains(case, ctl)
            except SymdflError:
                continue
            times = {m: [] for m in METHODS}
            errs = {m: [] for m in METHODS}
            picked, stable, same = set(), 0, True
            for scen in scenarios:
                prep = prepare(case, scen)
                verdicts = set()
                for m in METHODS:
                    tr = simulate(case, scen, ctl, prepared=prep, method=m, options=opt)
                    best = float("inf")
                    for _ in range(args.reps):
                        t0 = time.perf_counter()
                        simulate(case, scen, ctl, prepared=prep, method=m, options=opt)
                        best = min(best, time.perf_counter() - t0)
                    times[m].append(best * 1e3)
                    if m == "auto":
                        picked.add(tr.method)
                    if m == "rk4":
                        stable += bool(tr.stable)
                    verdicts.add(bool(tr.stable))
                    ref = reference_run(case, prep, ctl, K, tr.v0, tr.t, rtol=1e-11, atol=1e-11)
                    k = min(len(ref), tr.t.size)
                    errs[m].append(float(np.abs(ref[:k, :case.n] - tr.delta[:k]).max()))
                same = same and len(verdicts) == 1
            cells = []
            for m in METHODS:
                ratio = statistics.median(a / b for a, b in zip(times[m], times["rk4"]))
                worst = f"{max(errs[m]):.1e}" if errs[m] else "-"
                cells.append(f"{statistics.median(times[m]):9.2f} {ratio:6.2f} {worst:>10s}")
            print(f"{cname:9s} {ctl:9s} {len(scenarios):4d} {stable:6d} | " + " | ".join(cells)
                  + f" | {'same' if same else 'DIFFER'} | " + ",".join(sorted(picked)), flush=True)


if __name__ == "__main__":
    main()
