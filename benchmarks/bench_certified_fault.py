"""The proof that the plant survives one fault (issue 15) against the simulation of the same
fault, in the same run.

Run: python benchmarks/bench_certified_fault.py                       (case 1, printed gains, 0.15 s)
     python benchmarks/bench_certified_fault.py --width 1e-5 --scenario case2
Prints the terminal region's level, the proof's verdict, steps and wall time, and the ratio of
its wall time to one compiled simulation (best of 5) and to one Radau reference run of the same
fault, both measured here.
"""

import time


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="wang1997")
    ap.add_argument("--scenario", default="case1")
    ap.add_argument("--controller", default="paper")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--width", type=float, default=0.0)
    ap.add_argument("--h", type=float, default=1e-4)
    args = ap.parse_args()
    import numpy as np
    from symdfl.certification.clearing import certify_fault
    from symdfl.certification.terminal import terminal_region
    from symdfl.control.controllers import closed_loop_parameters
    from symdfl.data.load import load_case
    from symdfl.grid.stages import prepare
    from symdfl.sim.reference import reference_run
    from symdfl.sim.simulate import simulate
    case = load_case(args.case)
    simulate(case, args.scenario, args.controller)                  # compile / load once
    sim = []
    for _ in range(5):
        t0 = time.perf_counter()
        simulate(case, args.scenario, args.controller)
        sim.append(time.perf_counter() - t0)
    prep = prepare(case, args.scenario)
    K, _, _, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], args.controller)
    f = prep.scenario.fault
    grid = np.array(sorted({0.0, f.t_fault, f.t_open, *(() if f.t_reclose is None else (f.t_reclose,)),
                            prep.scenario.t_end}))
    t0 = time.perf_counter()
    reference_run(case, prep, args.controller, K, v0, grid)
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    region = terminal_region(case, args.scenario, args.controller)
    t_region = time.perf_counter() - t0
    p = certify_fault(case, args.scenario, args.controller, args.duration, width=args.width,
                      h=args.h, region=region)
    print(f"{args.case} {args.scenario} {args.controller}: durations [{p.duration[0]:g}, "
          f"{p.duration[1]:g}] s, step {args.h:g} s")
    print(f"terminal region: c = {region.c:.3g}, {t_region:.2f} s")
    print(f"proof: {'PROVED' if p.certified else 'not proved'}"
          f"{'' if p.certified else ' (' + p.reason + ')'}; inside {p.t_inside_s} s after the "
          f"last switching; widths {', '.join(f'{k} {v:.2g}' for k, v in p.widths.items())}")
    print(f"steps {p.steps}, wall {p.wall_time_s:.1f} s = {p.wall_time_s / min(sim):.0f} x a "
          f"compiled simulation ({min(sim) * 1e3:.1f} ms), {p.wall_time_s / t_ref:.0f} x the Radau "
          f"reference ({t_ref:.2f} s); {p.wall_time_s / p.steps * 1e3:.2f} ms per step")


if __name__ == "__main__":
    main()
