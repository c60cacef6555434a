"""The main job, ``symdfl run``: the whole pipeline on one case, with a report.

Stages now: operating points (with the paper's printed angles beside them),
the derivation audit, and every scenario simulated with each available
controller.  The robust design and the LMI certification join as they land.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .audit import run_audit, summary_lines, write_report
from .case import Case
from .compare import applicable_controllers
from .powerflow import solve_power_flow
from .report import md_table, plot_trajectory
from .robust import design_case, with_design_v
from .simulate import simulate

# Printed operating angles (deg), paper Section 5; case 1's delta_10 printed 60.78.
PRINTED_DELTA = {"wang1997": {"case1": (60.78, 60.64), "case2": (18.51, 23.68),
                              "case3": (56.09, 59.04), "case4": (64.08, 65.33)}}


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def design_section(case: Case):
    """(report lines, the design at the case's choices): the design at the case's choices and,
    if the case states them, at the source's."""
    out = ["", "## Robust design", ""]
    variants = [("case's choices", case)]
    if case.design.paper_v is not None:
        variants.append((f"source's choice v = {case.design.paper_v:g}",
                         with_design_v(case, case.design.paper_v)))
    rows = []
    results = [design_case(c) for _, c in variants]
    for (label, _), res in zip(variants, results, strict=True):
        for i, m in enumerate(res.machines):
            pk = case.paper_gains[i] if case.paper_gains else None
            rows.append([label, m.name, f"{m.v:g}", "yes" if m.solvable else "**no**",
                         "-" if m.K is None else "[" + ", ".join(f"{k:.2f}" for k in m.K) + "]",
                         "-" if pk is None else "[" + ", ".join(f"{k:.2f}" for k in pk) + "]",
                         "-" if m.solvable else m.reason.split(";")[-1].strip()])
    out += md_table(["choices", "machine", "v", "solvable", "K designed", "K printed", "nearest"],
                    rows)
    b = results[0].machines
    out += ["", "Bounds (Remarks 3.3-3.4): " + "; ".join(
        f"{m.name}: |mu| <= {m.bounds.mu:.4f}, |gamma1| <= "
        f"{max(m.bounds.gamma1.values(), default=0):.4f}, |gamma2| <= {max(m.bounds.gamma2.values()):.4g}"
        for m in b) + ". Readings and the printed gains: docs/paper-notes.md."]
    return out, results[0]


#: The full-P alpha* search (a dozen SDPs with a dense 3n x 3n P) is run up to this many
#: machines; on the 39-bus case (n = 9) it took about 10 minutes and Clarabel could not settle
#: it beyond alpha = 1.675 (the block-diagonal search reached 4.77).
FULL_P_ALPHA_MAX_N = 4


def certification_section(case: Case, out: Path, K_robust) -> list[str]:
    """Certificates at the stated bounds, alpha*, and the hypotheses' audit."""
    from .certify import certify
    from .proofcheck import Rejected, check
    lines = ["", "## LMI certification (cvxpy + Clarabel; exact rational re-check)", ""]
    rows, hyp, alphas = [], None, []
    for gains in (["designed"] if K_robust is not None else []) + (["paper"] if case.paper_gains else []):
        r = certify(case, gains, full_P=case.n <= FULL_P_ALPHA_MAX_N,
                    out=out / f"certificate_{gains}.json", assumptions=(gains == "designed"))
        try:
            verdict = check(r.certificate).split(": ", 1)[1].split(" (")[0] if r.certificate else "-"
        except Rejected as exc:
            verdict = f"REJECTED: {exc}"
        rows.append([gains, "**yes**" if r.feasible else "**no**", f"{r.margin:.3g}",
                     f"{r.alpha_star:.4g}",
                     "-" if r.full_P["alpha_star"] is None else f"{r.full_P['alpha_star']:.4g}",
                     ", ".join(str(m["inequality_feasible"]) for m in r.machines),
                     f"[{Path(r.certificate).name}]({Path(r.certificate).name}): {verdict}"
                     if r.certificate else "-"])
        if r.full_P["alpha_star"] is not None:
            alphas.append((gains, r.alpha_star, r.full_P["alpha_star"]))
        if gains == "designed":
            hyp = r.assumptions
    lines += md_table(["gains", "certified at the stated bounds", "margin", "alpha*",
                       "alpha* (full P)", "per-machine (25) feasible", "certificate"], rows)
    lines += ["", "alpha*: largest factor on every uncertainty and interconnection bound with a "
              "certificate (bisection; a trial the solver cannot settle counts as not certified, "
              "so alpha* is a lower bound). Equal alpha* for block-diagonal and full P means "
              "decentralization costs nothing here."
              + ("" if case.n <= FULL_P_ALPHA_MAX_N else
                 f" The full-P search is skipped above {FULL_P_ALPHA_MAX_N} machines (its "
                 f"certificate at alpha = 1 is still checked; `symdfl certify --full-P` runs it).")]
    low = [g for g, ab, af in alphas if af < ab * (1 - 1e-3)]
    if low:
        lines += ["", f"For {', '.join(low)} the full-P alpha* is below the block-diagonal one, "
                  "which cannot be a property of the problem (a block-diagonal P is a full P): "
                  "Clarabel could not settle the larger full-P problems beyond that alpha "
                  "(status 'optimal_inaccurate'), so that value is only what the solver reached."]
    if hyp:
        lines += ["", "### The certificate's hypotheses against the model's true signals", "",
                  "Along every scenario simulated with the designed gains and at the operating "
                  "points (worst ratio signal/bound; above 1 is a violation):", ""]
        lines += md_table(["hypothesis", "holds", "worst ratio", "where"],
                          [[a["name"], "yes" if a["holds"] else "**no**", f"{a['worst']:.3g}",
                            a["where"]] for a in hyp])
        lines += ["", "A certificate is only as good as these hypotheses: where one fails, the "
                  "LMI proves stability of the model (16) with the stated bounds, not of the plant."]
    return lines


def paper_comparison(case: Case) -> list[str]:
    """What the paper claims for its figures against what symdfl measures (paper gains)."""
    rows = []
    claims = [("Figs. 2-6", "case1", "stable, swings damped within a few seconds"),
              ("Figs. 8-9", "case2", "stable"), ("Figs. 10-11", "case3_l005", "stable"),
              ("Figs. 10-11", "case3_l050", "stable"), ("Figs. 10-11", "case3_l095", "stable"),
              ("Figs. 12-13", "case4", "stable with the unchanged controller")]
    for fig, sc, claim in claims:
        tr = simulate(case, sc, "paper")
        s = tr.summary(case)
        peak = np.degrees(tr.delta - tr.angle_ref).max(axis=0)
        rows.append([fig, sc, claim, "stable" if tr.stable else f"**not stable** ({tr.reason})",
                     " / ".join(f"{p:.1f}" for p in peak),
                     " / ".join("-" if v is None else f"{v:.2f}" for v in s["settling_time_s"].values())])
    none = simulate(case, "case1", "none", t_end=15.0)
    rows.append(["Fig. 7", "case1, no controller, 15 s", "loses synchronism",
                 "stable" if none.stable else f"loses synchronism at {none.t[-1]:.2f} s", "-", "-"])
    out = ["", "## Against the paper's figures (printed gains)", "",
           "The OCR text carries the figures' axes but not their curves, so the comparison is "
           "of the stated outcomes; the y-axis of Fig. 2 tops at 95 deg and that of Fig. 10 at "
           "110 deg, against the peaks below.", ""]
    out += md_table(["figure", "scenario", "paper", "symdfl", "peak delta (deg)", "settling (s)"], rows)
    return out


def run(case: Case, out: Path, *, audit_points: int = 10_000) -> Path:
    """Run everything and write ``out/report.md`` (figures beside it)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(exist_ok=True)
    t0 = time.perf_counter()
    rep = [f"# symdfl report: {case.name}", "",
           f"Case file sha256 `{case.sha256}` ({case.source}).", ""]

    _progress("[1/5] operating points")
    rows = []
    printed = PRINTED_DELTA.get(case.name, {})
    for spec in case.operating_points:
        op = solve_power_flow(case, spec)
        for i, m in enumerate(case.machines):
            pr = printed.get(spec.name)
            d = np.degrees(op.delta0[i])
            rows.append([spec.name, m.name, f"{d:.3f}",
                         "-" if pr is None else f"{pr[i]:.2f}",
                         "-" if pr is None else f"{d - pr[i]:+.3f}",
                         f"{op.Eq_p0[i]:.4f}", f"{op.Ef0[i]:.4f}", f"{op.Pe0[i]:.4f}",
                         f"{op.Qe0[i]:.4f}", f"{op.Vt[i]:.4f}"])
    rep += ["## Operating points", ""]
    rep += md_table(["point", "machine", "delta0 (deg)", "printed", "difference", "E'q0",
                     "Ef0", "Pe0", "Qe0", "Vt"], rows)
    if case.name == "wang1997":
        rep += ["", "Every angle is within 0.02 deg of the printed one except case 1's delta_10: "
                "60.87 deg against the printed 60.78 deg (read as a transposition of digits; "
                "the other seven agree to 0.011 deg)."]

    _progress(f"[2/5] derivation audit ({audit_points} points per identity)")
    res = run_audit(case, points=audit_points)
    write_report(res, out)
    rep += ["", "## Derivation audit", "", "```", *summary_lines(res), "```", "",
            "Full tables: [audit.md](audit.md)."]

    controllers = applicable_controllers(case)
    K_robust = None
    if case.design is not None:
        _progress("[3/5] robust design")
        lines, dres = design_section(case)
        rep += lines
        if dres.solved:
            K_robust = dres.K
        else:
            controllers.remove("robust")
            rep += ["", "**The design has no solution for some machine: the `robust` controller "
                    "is not simulated.**"]

    if case.design is not None:
        _progress("[4/5] LMI certification (designed and printed gains)")
        rep += certification_section(case, out, K_robust)

    _progress(f"[5/5] simulations: {len(case.scenarios)} scenarios x {len(controllers)} controllers")
    rows = []
    for k, sc in enumerate(case.scenarios):
        for ctl in controllers:
            tr = simulate(case, sc.name, ctl, K=K_robust if ctl == "robust" else None)
            s = tr.summary(case)
            fig = plot_trajectory(tr, out / "figures" / f"{sc.name}_{ctl}.png")
            rows.append([sc.name, ctl, "yes" if tr.stable else f"**no** ({tr.reason})",
                         f"{s['t_end']:.2f}",
                         " / ".join(f"{v:.1f}" for v in s["max_delta_dev_deg"].values()),
                         " / ".join("-" if v is None else f"{v:.2f}" for v in s["settling_time_s"].values()),
                         " / ".join(f"{v:.2f}" for v in s["Ef_at_limit_s"].values()),
                         s["guard_events"], f"[png](figures/{fig.name})"])
        _progress(f"      {k + 1}/{len(case.scenarios)} {sc.name}")
    rep += ["", "## Simulations", "",
            "Plant: model (1)-(10) with saturation; controllers: `robust`, the derived DFL law (15) "
            "with the designed gains (23); `paper`, the same law with the printed gains; `none`, "
            "constant E_f = E_f0; `lqr`, the linear baseline E_f = E_f0 - K z (no DFL law; "
            "symdfl/baselines.py); `avr`, a static exciter with a high-gain AVR; `avr_pss`, the "
            "same with a PSS tuned by the GEP rule (symdfl/exciter.py). Per-machine values separated by `/`. Settling: "
            "|delta - delta(t_end)| < 1 deg from then on.", ""]
    rep += md_table(["scenario", "controller", "stable", "t_end (s)", "max |delta - delta0| (deg)",
                     "settling (s)", "E_f at limit (s)", "guard events", "plot"], rows)
    stab = {(r[0], r[1]): r[2] == "yes" for r in rows}
    if "robust" in controllers and "paper" in controllers:
        worse = [sc.name for sc in case.scenarios if stab[(sc.name, "paper")] and not stab[(sc.name, "robust")]]
        better = [sc.name for sc in case.scenarios if stab[(sc.name, "robust")] and not stab[(sc.name, "paper")]]
        rep += ["", "**Robust (designed) against printed gains:** "
                + (f"the designed gains FAIL where the printed ones do not: {', '.join(worse)}. "
                   if worse else "the designed gains are stable wherever the printed ones are. ")
                + (f"They succeed where the printed ones fail: {', '.join(better)}." if better else
                   "They succeed nowhere the printed ones fail.")]
    _progress("      comparison with critical clearing times (both cores)")
    from .compare import compare, comparison_notes, verdict
    cmp_rows = compare(case, case.source if not case.source.startswith("<built-in") else case.name,
                       controllers, out)
    cct_rows = [{"scenario": r["scenario"], "controller": r["controller"], "cct_s": r["cct_s"]}
                for r in cmp_rows]
    rep += ["", "## Critical clearing times (bisection to 1 ms)", "",
            "Fault duration t_open - t_fault at which each scenario stops being stable (the line "
            "stays open as long as in the scenario).", ""]
    rep += md_table(["scenario"] + controllers,
                    [[sc.name] + [next(("-" if r["cct_s"] is None else f"{r['cct_s']:.3f}")
                                       for r in cct_rows if r["scenario"] == sc.name and r["controller"] == c)
                                  for c in controllers] for sc in case.scenarios])
    rep += ["", "'-': stable for every duration up to 1 s, or unstable even at 1 ms "
            "([compare.csv](compare.csv) says which)."]
    if "robust" in controllers and "paper" in controllers:
        cc = {(r["scenario"], r["controller"]): r["cct_s"] for r in cct_rows}
        diff = [f"{sc.name} ({cc[(sc.name, 'robust')]} vs {cc[(sc.name, 'paper')]})"
                for sc in case.scenarios if cc[(sc.name, "robust")] != cc[(sc.name, "paper")]]
        rep += ["", f"Designed and printed gains give the same CCT to the millisecond in "
                f"{len(case.scenarios) - len(diff)} of {len(case.scenarios)} scenarios"
                + (f"; they differ in {', '.join(diff)}." if diff else ".")
                + " A likely reason (not verified here): through the fault both laws ask for more "
                  "than the excitation ceiling, so E_f is the same and the ceiling sets the first swing."]
    rep += ["", "## Against conventional control", "", *comparison_notes(cmp_rows), "",
            *verdict(cmp_rows, controllers), "",
            "Every metric per scenario and controller, with overlaid plots: [compare.md](compare.md)."]
    if case.name == "wang1997":
        rep += paper_comparison(case)
    rep += ["", f"Wall time of the whole job: {time.perf_counter() - t0:.1f} s."]
    path = out / "report.md"
    path.write_text("\n".join(rep) + "\n")
    return path
