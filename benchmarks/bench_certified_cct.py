"""Certified critical clearing times (issue 15) against the simulated CCT's bisection, measured
in the same run.

Run: python benchmarks/bench_certified_cct.py                  (the classical example, then
                                                                 one DFL piece at n = 2, 3, 4)
     python benchmarks/bench_certified_cct.py --n 2 3 4 6 --width 1e-5

Prints, for the built-in smib case (energy method), the certified and the simulated CCT, the wall
time of each and their ratio; then, for the DFL tube, per machine count n: the terminal
region's time and level, the wall time of one piece of durations [1e-6, 1e-6 + w] (the first
piece of `cct --certified`), and its ratio to one compiled simulation of the same scenario;
for a proved piece of a case read from a file, the independent check of its proof file
against the piece's own time.
n = 2 is the built-in case 1 with the printed gains; n >= 3 are synthetic cases
(symdfl.data.synthetic) with the robust design.
"""

import time



def _best(fn, k=3):
    out = []
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def smib():
    from symdfl.analysis.cct import critical_clearing_time
    from symdfl.analysis.certified import certified_cct
    from symdfl.data.load import load_case
    case = load_case("smib")
    critical_clearing_time(case, "bolted", "none")                   # compile / load once
    t_sim = _best(lambda: critical_clearing_time(case, "bolted", "none"))
    res = {}
    t_cert = _best(lambda: res.update(certified_cct(case, "bolted", "none")))
    t_cert -= t_sim                                    # certified_cct runs the bisection too
    print(f"smib (energy method): certified {res['certified_cct_s']:.3f} s, simulated "
          f"{res['simulated_cct_s']:.3f} s, ratio {res['ratio']:.3f}; {res['boxes']} boxes")
    print(f"  wall: proof + independent check {t_cert:.3f} s, simulated bisection {t_sim:.3f} s "
          f"(ratio {t_cert / t_sim:.2f})")


def dfl(n: int, width: float):
    from symdfl.certification.clearing import certify_fault
    from symdfl.certification.terminal import terminal_region
    from symdfl.data.load import load_case
    from symdfl.data.synthetic import synthetic_case
    from symdfl.sim.simulate import simulate
    if n == 2:
        case, sc, ctl = load_case(), "case1", "paper"
    else:
        case = synthetic_case(n)
        sc, ctl = case.scenarios[0].name, "robust"
    simulate(case, sc, ctl)
    t_sim = _best(lambda: simulate(case, sc, ctl))
    t0 = time.perf_counter()
    region = terminal_region(case, sc, ctl)
    t_reg = time.perf_counter() - t0
    line = (f"n = {n} ({case.name}/{sc}/{ctl}): terminal region c = {region.c:.3g} in {t_reg:.1f} s")
    if region.c <= 0:
        print(line + f" (none: {region.reason})")
        return
    t0 = time.perf_counter()
    res = certify_fault(case, sc, ctl, 1e-6, width=width, region=region)
    t_piece = time.perf_counter() - t0
    print(line + f"; piece [1e-6, {1e-6 + width:g}] s {'proved' if res.certified else 'NOT proved'}"
          f" in {t_piece:.1f} s, {res.steps} steps ({t_piece / t_sim:.0f}x one simulation of "
          f"{t_sim * 1e3:.1f} ms){'' if res.certified else ': ' + res.reason}")
    if res.certified:
        check_piece(case, sc, ctl, region, res, width, t_piece)


def check_piece(case, sc, ctl, region, res, width: float, t_piece: float):
    """The piece's proof file (the checkpoints certify_fault recorded) re-verified by the
    independent checker, against the piece's own time (a case read from a file only)."""
    import json
    import numpy as np
    from symdfl.certification.dflcheck import check_dfl_data
    from symdfl.certification.dflproof import dfl_proof
    from symdfl.control.controllers import controller_gains
    from symdfl.data.load import case_file
    if case_file(case) is None:
        print("  (a synthetic case: no proof file, it names its case file)")
        return
    method = {"h": 1e-4, "h_switch": 5e-6, "check_every": 0.01, "r0": 1e-9, "d_start": 1e-6}
    proof = dfl_proof(case, sc, ctl, controller_gains(case, ctl), region, np.array(res.x0),
                      method, [(1e-6, width, res.checkpoints)], "")
    t0 = time.perf_counter()
    got = check_dfl_data(proof, case_file(case))
    t_chk = time.perf_counter() - t0
    print(f"  independent check of its proof file ({len(json.dumps(proof)) / 1e3:.0f} kB, "
          f"{len(res.checkpoints)} checkpoints, {got['steps']} steps): {t_chk:.1f} s, "
          f"{t_chk / t_piece:.2f} x the piece's proof")


def main():
    import argparse
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--width", type=float, default=1e-4)
    args = ap.parse_args()
    smib()
    from symdfl.errors import SymdflError
    for n in args.n:
        try:
            dfl(n, args.width)
        except SymdflError as exc:
            print(f"n = {n}: not attempted: {str(exc)[:160]}")


if __name__ == "__main__":
    main()
