"""Certification against n: the per-channel LMI (solved as n separated cones) and the lumped
form (one flux and one speed input per machine), on synthetic cases (issue 17).

Run: python benchmarks/bench_certify_scale.py [--max-n 200] [--alpha-max-n 10]
Each case is synthetic_case(n) at v = 0.9 x the smallest nearest solvable v of its machines.
Columns: channels, the per-channel LMI at alpha = 1 (seconds, verdict; skipped above 39, where
its cones of size 3 + 2n make it slow), the lumped LMI at alpha = 1, and for n <= --alpha-max-n
alpha* of both and their ratio.  Ratios of times are against n = 2 in the same run; the peak
memory of the process is printed at the end.
"""

import argparse
import resource
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=200)
    ap.add_argument("--alpha-max-n", type=int, default=10)
    args = ap.parse_args()
    from symdfl.certification.lmi import alpha_star, certification_data, solve_lmi
    from symdfl.control.robust import design_case, with_design_v
    from symdfl.data.synthetic import synthetic_case
    rows = []
    for n in [k for k in (2, 5, 10, 20, 39, 100, 200, 500) if k <= args.max_n]:
        case = synthetic_case(n)
        vs = [m.v if m.solvable else m.nearest["v"] for m in design_case(case).machines]
        case = with_design_v(case, 0.9 * min(vs))
        K = np.array([m.K for m in design_case(case, search=False).machines])
        t = time.perf_counter()
        Acl, G, Ns, chans, _, _ = certification_data(case, K)
        t_data = time.perf_counter() - t
        sep = None
        if n <= 39:
            t = time.perf_counter()
            r = solve_lmi(Acl, G, Ns, alpha=1.0, n=n)
            sep = (time.perf_counter() - t, r.feasible)
        t = time.perf_counter()
        r = solve_lmi(Acl, G, Ns, alpha=1.0, n=n, lumped=True)
        lump = (time.perf_counter() - t, r.feasible)
        alphas = None
        if n <= args.alpha_max_n:
            alphas = (alpha_star(Acl, G, Ns, n=n), alpha_star(Acl, G, Ns, n=n, lumped=True))
        rows.append((n, len(chans), t_data, sep, lump, alphas))
        print(f"  n = {n} done", flush=True)
    b = rows[0]
    print(f"{'n':>4s} {'channels':>8s} {'data (s)':>8s} {'per-channel (s)':>15s} {'ratio':>6s} "
          f"{'cert.':>5s} {'lumped (s)':>10s} {'ratio':>6s} {'cert.':>5s} {'alpha* per-ch.':>14s} "
          f"{'alpha* lumped':>13s} {'lumped/per-ch.':>14s}")
    for n, m, td, sep, lump, al in rows:
        s1 = f"{sep[0]:15.2f} {sep[0] / b[3][0]:6.1f} {str(sep[1]):>5s}" if sep else f"{'-':>15s} {'-':>6s} {'-':>5s}"
        s2 = f"{lump[0]:10.2f} {lump[0] / b[4][0]:6.1f} {str(lump[1]):>5s}"
        s3 = f"{al[0]:14.4g} {al[1]:13.4g} {al[1] / al[0]:14.4f}" if al else f"{'-':>14s} {'-':>13s} {'-':>14s}"
        print(f"{n:4d} {m:8d} {td:8.2f} {s1} {s2} {s3}")
    print(f"peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
