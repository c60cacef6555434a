"""Certification against n: the per-channel LMI (solved as n separated cones), the lumped
form (one flux and one speed input per machine) and the compositional test (one LMI per
machine and an M-matrix coupling test), on synthetic cases (issue 17).

Run: python benchmarks/bench_certify_scale.py [--max-n 500] [--alpha-max-n 10] [--lumped-max-n 200]
Each case is synthetic_case(n) at v = 0.9 x the smallest nearest solvable v of its machines.
Columns: channels, the per-channel LMI at alpha = 1 (seconds, verdict; skipped above 39, where
its cones of size 3 + 2n make it slow), the lumped LMI at alpha = 1, and for n <= --alpha-max-n
alpha* of both and their ratio; the compositional test at alpha = 1 and its alpha* (every n),
with the exact check of its certificate (``lumpedcheck.py``); the design (the Riccati
equations, search=False, its symbolic derivation cached) that ``symdfl certify`` also runs.
Ratios of times are against n = 2 in the same run; the peak memory of the process is printed
at the end.
"""

import argparse
import resource
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=500)
    ap.add_argument("--alpha-max-n", type=int, default=10)
    ap.add_argument("--lumped-max-n", type=int, default=200)
    args = ap.parse_args()
    import tempfile
    from pathlib import Path
    from symdfl.certification.certfile import write_lumped_certificate
    from symdfl.certification.compositional import (case_lumped_data, compositional_alpha_star,
                                                    solve_compositional)
    from symdfl.certification.lmi import alpha_star, certification_data, solve_lmi
    from symdfl.certification.lumpedcheck import verify
    from symdfl.data.load import load_case
    from symdfl.data.synthetic import synthetic_case_text
    from symdfl.control.robust import design_case
    from symdfl.data.synthetic import synthetic_case
    rows = []
    tmp = Path(tempfile.mkdtemp())
    for n in [k for k in (2, 5, 10, 20, 39, 100, 200, 500) if k <= args.max_n]:
        case = synthetic_case(n)
        vs = [m.v if m.solvable else m.nearest["v"] for m in design_case(case).machines]
        text = synthetic_case_text(n).replace("v = 0.05", f"v = {0.9 * min(vs)!r}")
        (tmp / f"s{n}.toml").write_text(text)
        case = load_case(tmp / f"s{n}.toml")
        t = time.perf_counter()
        K = np.array([m.K for m in design_case(case, search=False).machines])
        t_design = time.perf_counter() - t
        t = time.perf_counter()
        data, _, _ = case_lumped_data(case, K)
        r = solve_compositional(data, 1.0)
        t_comp = time.perf_counter() - t
        t = time.perf_counter()
        a_comp = compositional_alpha_star(data)
        t_acomp = time.perf_counter() - t
        t = time.perf_counter()
        exact = "-"
        if r.feasible:
            f = write_lumped_certificate(case, "designed", K, r.P, r.tau, 1.0, tmp / f"c{n}.json",
                                         tmp / f"s{n}.toml")
            exact = "valid" if verify(f, case_path=tmp / f"s{n}.toml")["alpha"] == 1 else "?"
        t_exact = time.perf_counter() - t
        compo = (t_comp, r.feasible, r.rho, t_acomp, a_comp, t_exact, exact, t_design)
        if n > args.lumped_max_n:
            rows.append((n, 2 * n * n, None, None, None, None, compo))
            print(f"  n = {n} done", flush=True)
            continue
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
        rows.append((n, len(chans), t_data, sep, lump, alphas, compo))
        print(f"  n = {n} done", flush=True)
    b = rows[0]
    print(f"{'n':>4s} {'channels':>8s} {'data (s)':>8s} {'per-channel (s)':>15s} {'ratio':>6s} "
          f"{'cert.':>5s} {'lumped (s)':>10s} {'ratio':>6s} {'cert.':>5s} {'alpha* per-ch.':>14s} "
          f"{'alpha* lumped':>13s} {'lumped/per-ch.':>14s}")
    for n, m, td, sep, lump, al, _ in rows:
        if lump is None:
            continue
        s1 = f"{sep[0]:15.2f} {sep[0] / b[3][0]:6.1f} {str(sep[1]):>5s}" if sep else f"{'-':>15s} {'-':>6s} {'-':>5s}"
        s2 = f"{lump[0]:10.2f} {lump[0] / b[4][0]:6.1f} {str(lump[1]):>5s}"
        s3 = f"{al[0]:14.4g} {al[1]:13.4g} {al[1] / al[0]:14.4f}" if al else f"{'-':>14s} {'-':>13s} {'-':>14s}"
        print(f"{n:4d} {m:8d} {td:8.2f} {s1} {s2} {s3}")
    print()
    c0 = b[6]
    print(f"{'n':>4s} {'compositional (s)':>17s} {'ratio':>6s} {'cert.':>5s} {'rho(C)':>7s} "
          f"{'alpha* (s)':>10s} {'alpha* comp.':>12s} {'comp./per-ch.':>13s} {'exact check (s)':>15s} "
          f"{'verdict':>7s} {'design (s)':>10s} {'ratio':>6s}")
    for n, _, _, _, _, al, (tc, ok, rho, ta, ac, te, ex, tdes) in rows:
        rel = f"{ac / al[0]:13.4f}" if al else f"{'-':>13s}"
        print(f"{n:4d} {tc:17.2f} {tc / c0[0]:6.1f} {str(ok):>5s} {rho:7.3g} {ta:10.2f} {ac:12.4g} "
              f"{rel} {te:15.2f} {ex:>7s} {tdes:10.2f} {tdes / c0[7]:6.1f}")
    print(f"peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
