"""Regenerate Figs. 2-13 of Wang, Guo & Hill (1997) as PNGs.

Run: python examples/paper_figures.py [--out DIR] [--controller paper|robust]
Default: the printed gains (``paper``), as in the paper; ``robust`` uses symdfl's design.
Each figure's title carries the paper's figure number.  Fig. 7 is the no-controller run of
case 1 to 15 s.  Default reading of the bus1-bus2 connection (two circuits).
With SYMDFL_TEST_EXAMPLES=1 (the test suite) it also asserts the paper's qualitative claims:
every controlled run stable, case 1 without control not.
"""

import argparse
import os
from pathlib import Path

from symdfl.data.load import load_case
from symdfl.report.plots import plot_overlay, plot_signal
from symdfl.sim.simulate import simulate

SINGLE = [  # (figure, scenario, signal, caption)
    (2, "case1", "delta", "case 1, power angles"),
    (3, "case1", "omega", "case 1, relative speeds"),
    (4, "case1", "Pe", "case 1, electrical powers"),
    (5, "case1", "Vt", "case 1, terminal voltages"),
    (6, "case1", "Ef", "case 1, excitation voltages"),
    (8, "case2", "delta", "case 2, power angles"),
    (9, "case2", "Vt", "case 2, terminal voltages"),
    (12, "case4", "delta", "case 4 (x12 = x13 = x23 = 0.7), power angles"),
    (13, "case4", "Ef", "case 4, excitation voltages"),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="paper-figures")
    ap.add_argument("--controller", choices=["paper", "robust"], default="paper")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    case = load_case("wang1997")
    ctl = args.controller
    runs = {}
    for sc in ("case1", "case2", "case4", "case3_l005", "case3_l050", "case3_l095"):
        runs[sc] = simulate(case, sc, ctl)
    written = []
    for fig, sc, key, cap in SINGLE:
        written.append(plot_signal(runs[sc], key, out / f"fig{fig:02d}.png",
                                   title=f"Fig. {fig}: {cap} (controller {ctl})"))
    none = simulate(case, "case1", "none", t_end=15.0)
    written.append(plot_signal(none, "delta", out / "fig07.png",
                               title="Fig. 7: case 1, power angles, no controller ("
                                     + ("stable" if none.stable else
                                        f"loses synchronism at {none.t[-1]:.2f} s") + ")"))
    c3 = [runs["case3_l005"], runs["case3_l050"], runs["case3_l095"]]
    labels = ["lambda = 0.05", "lambda = 0.5", "lambda = 0.95"]
    tr1 = [_one(t, 0) for t in c3]
    tr2 = [_one(t, 1) for t in c3]
    written.append(plot_overlay(tr1, "delta", out / "fig10.png", labels=labels,
                                title=f"Fig. 10: case 3, delta_1 at three fault locations ({ctl})"))
    written.append(plot_overlay(tr2, "delta", out / "fig11.png", labels=labels,
                                title=f"Fig. 11: case 3, delta_2 at three fault locations ({ctl})"))
    for p in sorted(written):
        print(p)
    if os.environ.get("SYMDFL_TEST_EXAMPLES"):
        assert all(r.stable for r in runs.values()), {k: r.reason for k, r in runs.items()}
        assert not none.stable
    return written


def _one(tr, i):
    """The trajectory restricted to machine i (for per-machine overlays)."""
    from dataclasses import replace
    sl = slice(i, i + 1)
    return replace(tr, delta=tr.delta[:, sl], omega=tr.omega[:, sl], Eq_p=tr.Eq_p[:, sl],
                   Pe=tr.Pe[:, sl], Vt=tr.Vt[:, sl], Ef=tr.Ef[:, sl], machines=tr.machines[sl])


if __name__ == "__main__":
    main()
