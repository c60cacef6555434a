"""Design, certification and simulation time against the number of machines n.

Run: python benchmarks/bench_scaling.py [--max-n N] [--max-cert-n M] [--shipped]
Synthetic lossless cases (symdfl/synthetic.py); baseline n = 2 in the same run.  Columns:
the robust design (n Riccati equations), the whole-system certification LMI at alpha = 1
(block-diagonal P; its size grows with the number of channels, n + n(n-1) + n^2), the code
generation + compilation of the integrator (fresh cache), and one 5 s fault simulation.
Certification is skipped above --max-cert-n (its SDP has O(n^2) multipliers: n = 100 would
have 19,900).  --shipped adds the built-in cases (their first scenario, designed gains).
"""

import argparse
import os
import tempfile
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=20)
    ap.add_argument("--max-cert-n", type=int, default=39)
    ap.add_argument("--shipped", action="store_true")
    ap.add_argument("--integrator", default="rk4", choices=("rk4", "rodas4", "auto"),
                    help="the simulation's integrator (default rk4: Rodas4 exists only up to n = 12)")
    args = ap.parse_args()
    os.environ["SYMDFL_CACHE"] = tempfile.mkdtemp(prefix="symdfl-scale-")
    from symdfl.certification.lmi import certification_data, solve_lmi
    from symdfl.control.robust import design_case, with_design_v
    from symdfl.sim.integrators import integrator
    from symdfl.sim.simulate import simulate
    from symdfl.data.synthetic import synthetic_case

    rows = []
    for n in [k for k in (2, 5, 10, 20, 39, 70, 100) if k <= args.max_n]:
        case = synthetic_case(n)
        # the interconnection term grows with n (sum of gamma^2 over the other machines), so
        # the case's v = 0.05 stops working; use 0.95 x the nearest solvable v the tool finds
        probe = design_case(case, search=True)
        v_used = case.design.machines[0].v
        if not probe.solved:
            v_used = 0.95 * min(m.nearest["v"] for m in probe.machines if m.nearest)
            case = with_design_v(case, v_used)
        t = time.perf_counter()
        des = design_case(case, search=False)
        t_design = time.perf_counter() - t
        K = des.K
        t = time.perf_counter()
        Acl, G, Ns, chans, _, _ = certification_data(case, K)
        res = solve_lmi(Acl, G, Ns, alpha=1.0, n=n) if n <= args.max_cert_n else None
        t_cert = time.perf_counter() - t if res is not None else float("nan")
        t = time.perf_counter()
        integrator(n, "dfl")
        t_comp = time.perf_counter() - t
        tr = simulate(case, "fault_R0", "robust", K=K, method=args.integrator)
        rows.append((n, len(chans), t_design, t_cert, "-" if res is None else res.feasible, t_comp,
                     tr.wall_time_s, tr.stable, v_used, float(abs(K).max())))
        print(f"  n = {n} done", flush=True)
    b = rows[0]
    print(f"{'n':>3s} {'v':>7s} {'max|K|':>9s} {'channels':>8s} {'design (s)':>10s} {'ratio':>6s} "
          f"{'certify (s)':>11s} {'ratio':>7s} {'cert.':>5s} {'compile (s)':>11s} {'sim 5 s (s)':>11s} "
          f"{'ratio':>7s} {'stable':>6s}")
    for n, m, td, tc, ok, tcp, ts, st, v, kmax in rows:
        print(f"{n:3d} {v:7.4f} {kmax:9.0f} {m:8d} {td:10.3f} {td / b[2]:6.1f} {tc:11.3f} {tc / b[3]:7.1f} "
              f"{str(ok):>5s} {tcp:11.2f} {ts:11.4f} {ts / b[6]:7.1f} {str(st):>6s}")
    if args.shipped:
        shipped(args.integrator)


def shipped(method: str = "rk4"):
    """The built-in cases: design, certification (with its hypothesis audit: every scenario
    simulated), compile and one run of the first scenario."""
    from symdfl.data.load import BUILTIN_CASES, load_case
    from symdfl.certification.lmi import certification_data, solve_lmi
    from symdfl.control.controllers import KIND as _KIND
    from symdfl.control.robust import design_case
    from symdfl.sim.integrators import integrator
    from symdfl.sim.simulate import simulate
    print(f"\n{'case':>9s} {'n':>3s} {'design (s)':>10s} {'LMI (s)':>8s} {'cert.':>5s} "
          f"{'compile (s)':>11s} {'first scenario':>18s} {'sim (s)':>8s} {'sim length (s)':>14s}")
    for name in BUILTIN_CASES:
        case = load_case(name)
        t = time.perf_counter()
        K = design_case(case, search=False).K
        t_design = time.perf_counter() - t
        t = time.perf_counter()
        Acl, G, Ns, chans, _, _ = certification_data(case, K)
        res = solve_lmi(Acl, G, Ns, alpha=1.0, n=case.n)
        t_cert = time.perf_counter() - t
        t = time.perf_counter()
        integrator(case.n, _KIND["robust"])
        t_comp = time.perf_counter() - t
        sc = case.scenarios[0]
        tr = simulate(case, sc.name, "robust", K=K, method=method)
        print(f"{name:>9s} {case.n:3d} {t_design:10.3f} {t_cert:8.3f} {str(res.feasible):>5s} "
              f"{t_comp:11.2f} {sc.name:>18s} {tr.wall_time_s:8.3f} {tr.t[-1]:14.1f}")


if __name__ == "__main__":
    main()
