"""One scenario's run by simulate(), timed, and its error against scipy's Radau.

Run: python benchmarks/bench_run.py CASE SCENARIO CONTROLLER [--reps N] [--rtol R]
     (CASE a built-in name or a case file, e.g. one made by `symdfl import` from a grid's
     public files, which are not shipped)
Prints the first run (the compiled code built or loaded from the cache), the best of N warm
runs (and their minor page faults, on average), the samples and method, and the largest angle error at the run's samples against
Radau at rtol = atol = R (default 1e-10), timed too (the baseline of the ratio).
"""

import time

import numpy as np


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("case")
    ap.add_argument("scenario")
    ap.add_argument("controller")
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--rtol", type=float, default=1e-10)
    args = ap.parse_args()
    import symdfl
    from symdfl.grid.stages import prepare
    from symdfl.sim.reference import reference_run
    case = symdfl.load_case(args.case)
    prep = prepare(case, args.scenario)
    t = time.perf_counter()
    tr = symdfl.simulate(case, args.scenario, args.controller, prepared=prep)
    first = time.perf_counter() - t
    best, faults0 = float("inf"), _minor_faults()
    for _ in range(args.reps):
        t = time.perf_counter()
        tr = symdfl.simulate(case, args.scenario, args.controller, prepared=prep)
        best = min(best, time.perf_counter() - t)
    faults = (_minor_faults() - faults0) / max(args.reps, 1)
    t = time.perf_counter()
    ref = reference_run(case, prep, args.controller, symdfl.controller_gains(case, args.controller),
                        tr.v0, tr.t, rtol=args.rtol, atol=args.rtol)
    t_ref = time.perf_counter() - t
    err = np.abs(ref[:, :case.n] - tr.delta).max()
    print(f"{case.name} ({case.n} machines), {args.scenario}, {args.controller}: {tr.method}, "
          f"{tr.t.size} samples, {'stable' if tr.stable else tr.reason}")
    print(f"first run {first:.2f} s, best of {args.reps} warm runs {best * 1e3:.2f} ms "
          f"({faults:.0f} minor page faults per warm run); Radau at rtol {args.rtol:g} "
          f"{t_ref:.1f} s (ratio {t_ref / best:.0f}), max |delta error| {err:.2e} rad")


def _minor_faults() -> int:
    """This process's minor page faults so far (0 where the resource module is missing)."""
    try:
        import resource
    except ImportError:
        return 0
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


if __name__ == "__main__":
    main()
