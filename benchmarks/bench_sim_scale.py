"""Compiled simulation against n above the SX limit: Rodas4 (mapped loop, chain-rule
Jacobian, the sparse network solve) against Rodas4 with the dense reduced-network solve and
against RK4 (mapped loop), on the robust design's 5 s fault run.

Run: python benchmarks/bench_sim_scale.py [N ...] [--dense-max N] [--rk4-max N]
     (default 13 20 39 100; the dense solve up to 100 machines, RK4 up to 200)
Synthetic lossless cases (symdfl/data/synthetic.py) at 0.95 x the nearest solvable v; a fresh
code cache, so the compile columns include code generation; the run columns are the second
run (warm).  The first n is the baseline of the ratio columns.  samples: the run's output
points (Rodas4: accepted steps plus Hermite points at most rodas_dt_out apart; RK4: its steps).
'agree' is the largest angle difference between the two integrators at Rodas4's samples (RK4
interpolated).
"""

import os
import tempfile
import time

import numpy as np


def main():
    import argparse
    import dataclasses
    ap = argparse.ArgumentParser()
    ap.add_argument("ns", nargs="*", type=int, default=[13, 20, 39, 100])
    ap.add_argument("--dense-max", type=int, default=100)
    ap.add_argument("--rk4-max", type=int, default=200)
    args = ap.parse_args()
    ns = args.ns
    os.environ["SYMDFL_CACHE"] = tempfile.mkdtemp(prefix="symdfl-simscale-")
    from symdfl.control.robust import design_case, with_design_v
    from symdfl.data.synthetic import synthetic_case
    from symdfl.sim.integrators import integrator, rodas_integrator
    from symdfl.grid.busnetwork import bus_networks
    from symdfl.grid.stages import prepare
    from symdfl.options import DEFAULT_OPTIONS
    from symdfl.sim.simulate import simulate
    dense = dataclasses.replace(DEFAULT_OPTIONS, sparse_min_n=10 ** 9)
    print(f"{'n':>4s} {'Rodas4 compile (s)':>18s} {'run (s)':>8s} {'ratio':>6s} {'samples':>7s} "
          f"{'us/sample':>9s} | {'dense run (s)':>13s} {'dense/sparse':>12s} | "
          f"{'RK4 compile (s)':>15s} {'run (s)':>8s} {'samples':>7s} {'agree (rad)':>11s}")
    base = None
    for n in ns:
        case = synthetic_case(n)
        probe = design_case(case, search=True)
        if not probe.solved:
            case = with_design_v(case, 0.95 * min(m.nearest["v"] for m in probe.machines if m.nearest))
        K = design_case(case, search=False).K
        sc = case.scenario("fault_R0")
        net = bus_networks(case, sc, prepare(case, sc).op.V)
        t = time.perf_counter()
        rodas_integrator(n, "dfl", network=net.pattern if n >= DEFAULT_OPTIONS.sparse_min_n else None)
        c_ro = time.perf_counter() - t
        simulate(case, "fault_R0", "robust", K=K, method="rodas4")
        ra = simulate(case, "fault_R0", "robust", K=K, method="rodas4")
        base = base or ra.wall_time_s
        steps = ra.t.size - 1
        row = (f"{n:4d} {c_ro:18.2f} {ra.wall_time_s:8.3f} {ra.wall_time_s / base:6.1f} {steps:7d} "
               f"{ra.wall_time_s / steps * 1e6:9.0f} | ")
        if n <= args.dense_max:
            simulate(case, "fault_R0", "robust", K=K, method="rodas4", options=dense)
            rd = simulate(case, "fault_R0", "robust", K=K, method="rodas4", options=dense)
            row += f"{rd.wall_time_s:13.3f} {rd.wall_time_s / ra.wall_time_s:12.1f} | "
        else:
            row += f"{'-':>13s} {'-':>12s} | "
        if n <= args.rk4_max:
            t = time.perf_counter()
            integrator(n, "dfl")
            c_rk = time.perf_counter() - t
            simulate(case, "fault_R0", "robust", K=K, method="rk4")
            rk = simulate(case, "fault_R0", "robust", K=K, method="rk4")
            agree = max(np.abs(np.interp(ra.t, rk.t, rk.delta[:, j]) - ra.delta[:, j]).max()
                        for j in range(n))
            row += f"{c_rk:15.2f} {rk.wall_time_s:8.3f} {rk.t.size - 1:7d} {agree:11.1e}"
        print(row, flush=True)


if __name__ == "__main__":
    main()
