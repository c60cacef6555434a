"""Which reading of (21)-(23) gives the printed gains?  (docs/paper-notes.md)

Run: python examples/riccati_reading.py
At the paper's choices (v_i = 0.2, lambda = 0.99, Q_i as printed, |Pe|max = 1.4 / 1.5,
T'd0 +- 10 %, E_f up to 5 E_q) it solves every named reading, then searches all 24
combinations of the reading switches and prints the five closest to the printed gains
[-40.19, -13.24, 84.58], [-31.07, -12.71, 77.89].
"""

import itertools

import numpy as np

from symdfl.data.load import load_case
from symdfl.control.robust import with_design_v
from symdfl.control.robust import READINGS, Reading, design_case


def main():
    case = with_design_v(load_case("wang1997"), 0.2)
    printed = np.array(case.paper_gains)

    def err(res):
        if not res.solved:
            return None
        return float((np.abs(res.K - printed).max(axis=1) / np.abs(printed).max(axis=1)).max())

    print("named readings at v = 0.2:")
    for name in READINGS:
        res = design_case(case, reading=name, search=False)
        e = err(res)
        if e is None:
            print(f"  {name:14s} no stabilizing solution ({res.machines[0].reason[:60]}...)")
        else:
            print(f"  {name:14s} K1 = {np.round(res.K[0], 2)}, K2 = {np.round(res.K[1], 2)}, "
                  f"worst relative gap {e:.3f}")
    rows = []
    for w, sign, g1, e2 in itertools.product((0.0, 1.0, 2.0), (1.0, -1.0), (True, False), (True, False)):
        rd = Reading(f"w{w:g}/s{sign:+g}/g1={int(g1)}/e2={int(e2)}", "", w, sign, g1, e2)
        e = err(design_case(case, reading=rd, search=False))
        rows.append((np.inf if e is None else e, rd.name))
    rows.sort()
    print("closest switch combinations (w: W factor, s: sign of P B-bar P, g1: flux channel "
          "in B-bar, e2: E_2 term):")
    for e, name in rows[:5]:
        print(f"  {name:24s} worst relative gap {e:.4f}")
    print(f"  solvable combinations: {sum(np.isfinite(e) for e, _ in rows)} of {len(rows)}; "
          f"every one with s = +1 (the printed sign) has no solution: "
          f"{all(not np.isfinite(e) for e, nm in rows if '/s+1/' in nm)}")


if __name__ == "__main__":
    main()
