"""What a certified critical clearing time is, in one picture: the known answer of
the built-in case smib (a classical machine against an infinite bus).

Run: python examples/certified_cct.py [--out DIR]
Writes DIR/certified_cct.png (default: the current folder) and prints the certified CCT beside
the equal-area and the bisected ones.  The figure shows, in the (delta, omega) plane, the boxes
of the fault-on enclosure (each one holds the state at every time of its step, for the plant),
the post-fault energy region {W < W_c} whose edges the proof checks, and the simulated
fault-on trajectory up to the bisected CCT: every clearing inside the region is survived, so the
certified CCT is the time the boxes leave it.
"""

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=".")
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from symdfl.analysis.cct import with_duration
    from symdfl.analysis.certified import certified_cct
    from symdfl.data.load import load_case
    from symdfl.grid.stages import prepare
    from symdfl.sim.simulate import simulate
    case = load_case("smib")
    with tempfile.TemporaryDirectory() as tmp:
        res = certified_cct(case, "bolted", "none", proof_path=Path(tmp) / "proof.json")
        proof = json.loads((Path(tmp) / "proof.json").read_text())
    sc = with_duration(case.scenario("bolted"), 0.5)
    tr = simulate(case, "bolted", "none", prepared=prepare(case, sc), method="rk4")
    t_f = sc.fault.t_fault
    on = (tr.t >= t_f) & (tr.t <= t_f + res["simulated_cct_s"])
    # the post-fault energy W(phi, omega) = M omega^2 / 2 - (Pm - a) phi + b sin phi - c cos phi
    st = prepare(case, "bolted").stages[2]
    E, V = float(tr.Eq_p[0, 0]), 1.0
    a, b, c = E * E * st.G[0, 0], E * V * st.G[0, 1], E * V * st.B[0, 1]
    M = 2 * case.machines[0].H / case.omega0
    Pm = case.operating_point("base").Pm[0]
    term = proof["terminal"]
    phi = np.linspace(term["phi_lo"], term["phi_hi"], 1600)
    om = np.linspace(-1, 9, 800)
    P, O = np.meshgrid(phi, om)
    Wg = M * O ** 2 / 2 - (Pm - a) * P + b * np.sin(P) - c * np.cos(P)

    fig, ax = plt.subplots(figsize=(7.5, 5.2))

    def region(axis):
        axis.contourf(np.degrees(P), O, Wg < term["W_c"], levels=[0.5, 1.5], colors=["#dff0d8"])
        axis.contour(np.degrees(P), O, Wg, levels=[term["W_c"]], colors="green",
                     linewidths=1.2, linestyles="solid")
        axis.plot(np.degrees(tr.delta[on, 0]), tr.omega[on, 0], color="k", lw=1.0)

    region(ax)
    centres = np.array([[(s[4][0] + s[5][0]) / 2, (s[4][1] + s[5][1]) / 2] for s in proof["steps"]])
    ax.plot(np.degrees(centres[::40, 0]), centres[::40, 1], ".", color="tab:blue", ms=3)
    ax.plot([], [], color="k", lw=1.0,
            label=f"simulated fault-on state, to the bisected CCT {res['simulated_cct_s']:.3f} s")
    ax.plot([], [], ".", color="tab:blue", label="fault-on enclosure (every 40th box; inset: the last)")
    ax.plot([], [], color="green", label="post-fault energy region W < W_c (proved invariant)")
    # the last boxes, where the enclosure leaves the region, magnified
    last = proof["steps"][-12:]
    x0, y0 = math.degrees(last[-1][5][0]), last[-1][5][1]
    ins = ax.inset_axes([0.62, 0.62, 0.36, 0.34])
    region(ins)
    for s in last:
        lo, hi = s[4], s[5]
        ins.add_patch(Rectangle((math.degrees(lo[0]), lo[1]), math.degrees(hi[0] - lo[0]),
                                hi[1] - lo[1], fill=False, ec="tab:blue", lw=0.8))
    ins.set_xlim(x0 - 0.8, x0 + 0.4)
    ins.set_ylim(y0 - 0.12, y0 + 0.06)
    ins.tick_params(labelsize=6)
    ins.set_title("the last 12 a-priori boxes", fontsize=7)
    ax.set_xlim(-20, 145)
    ax.set_ylim(-0.5, 8)
    ax.set_xlabel("delta (deg)")
    ax.set_ylabel("omega (rad/s)")
    ax.set_title(f"smib / bolted: certified CCT {res['certified_cct_s']:.3f} s (checked), "
                 f"simulated {res['simulated_cct_s']:.3f} s")
    ax.legend(loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)
    out = Path(args.out) / "certified_cct.png"
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"certified CCT {res['certified_cct_s']:.3f} s (every duration in [0, "
          f"{res['covered_s']:.4f}] s proved, re-checked: {res['checked']}), simulated "
          f"{res['simulated_cct_s']:.3f} s; figure {out}")


if __name__ == "__main__":
    main()
