"""Renderers of the main job's report: each turns one stage's result into Markdown lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.audit import AuditResult
from ..analysis.compare import Comparison
from ..data.types import Case
from .audit_report import summary_lines
from .compare_report import comparison_notes, verdict
from .tables import md_table


def header(case: Case) -> list[str]:
    """The report's title and the case file's hash.

    Parameters
    ----------
    case : Case
        The case.

    Returns
    -------
    list of str
    """
    return [f"# symdfl report: {case.name}", "", f"Case file sha256 `{case.sha256}` ({case.source}).", ""]


def operating_points(case: Case, stage) -> list[str]:
    """The operating points, beside the printed angles of the case's ``[paper]`` section.

    Parameters
    ----------
    case : Case
        The case.
    stage : OperatingPoints
        The solved operating points.

    Returns
    -------
    list of str
    """
    rows = []
    for spec, op in zip(case.operating_points, stage.points, strict=True):
        pr = case.paper.printed_delta(spec.name) if case.paper else None
        for i, m in enumerate(case.machines):
            d = np.degrees(op.delta0[i])
            rows.append([spec.name, m.name, f"{d:.3f}", "-" if pr is None else f"{pr[i]:.2f}",
                         "-" if pr is None else f"{d - pr[i]:+.3f}",
                         f"{op.Eq_p0[i]:.4f}", f"{op.Ef0[i]:.4f}", f"{op.Pe0[i]:.4f}",
                         f"{op.Qe0[i]:.4f}", f"{op.Vt[i]:.4f}"])
    out = ["## Operating points", ""]
    out += md_table(["point", "machine", "delta0 (deg)", "printed", "difference", "E'q0",
                     "Ef0", "Pe0", "Qe0", "Vt"], rows)
    if case.paper is not None and case.paper.operating_point_note:
        out += ["", case.paper.operating_point_note]
    return out


def audit(res: AuditResult) -> list[str]:
    """The derivation audit's summary.

    Parameters
    ----------
    res : AuditResult
        The audit.

    Returns
    -------
    list of str
    """
    return ["", "## Derivation audit", "", "```", *summary_lines(res), "```", "",
            "Full tables: [audit.md](audit.md)."]


def _gains(k) -> str:
    return "-" if k is None else "[" + ", ".join(f"{x:.2f}" for x in k) + "]"


def design(case: Case, stage) -> list[str]:
    """The robust design: per choice and machine, solvability and gains; the bounds.

    Parameters
    ----------
    case : Case
        The case.
    stage : Design
        The design stage.

    Returns
    -------
    list of str
    """
    out = ["", "## Robust design", ""]
    rows = []
    for label, res in stage.variants:
        for i, m in enumerate(res.machines):
            pk = case.paper_gains[i] if case.paper_gains else None
            if m.model == "classical":
                rows.append([label, m.name, "-", "classical (not excited)", _gains(m.K), _gains(pk), "-"])
                continue
            rows.append([label, m.name, f"{m.v:g}", "yes" if m.solvable else "**no**",
                         _gains(m.K), _gains(pk),
                         "-" if m.solvable else m.reason.split(";")[-1].strip()])
    out += md_table(["choices", "machine", "v", "solvable", "K designed", "K printed", "nearest"],
                    rows)
    out += ["", "Bounds (Remarks 3.3-3.4): " + "; ".join(
        f"{m.name}: |mu| <= {m.bounds.mu:.4f}, |gamma1| <= "
        f"{max(m.bounds.gamma1.values(), default=0):.4f}, |gamma2| <= {max(m.bounds.gamma2.values()):.4g}"
        for m in stage.result.machines if m.model != "classical")
        + ". Readings and the printed gains: docs/paper-notes.md."]
    if not stage.result.solved:
        out += ["", "**The design has no solution for some machine: the `robust` controller "
                "is not simulated.**"]
    return out


def certification(stage, full_p_max_n: int) -> list[str]:
    """Certificates at the stated bounds, alpha*, and the hypotheses' audit.

    Parameters
    ----------
    stage : Certification
        The certification stage.
    full_p_max_n : int
        Above this many machines the full-P search was skipped.

    Returns
    -------
    list of str
    """
    lines = ["", "## LMI certification (cvxpy + Clarabel; exact rational re-check)", ""]
    if not stage.results:
        return lines + ["Not attempted: the robust design has no solution for some machine and "
                        "the case has no printed gains, so there are no gains to certify."]
    rows, alphas = [], []
    for gains, r, verdict_ in stage.results:
        if r.not_covered:
            lines += [f"Gains {gains}: **not certified**, {r.not_covered}.", ""]
            continue
        name = Path(r.certificate).name if r.certificate else None
        rows.append([gains, "**yes**" if r.feasible else "**no**", f"{r.margin:.3g}",
                     f"{r.alpha_star:.4g}",
                     "-" if r.full_P["alpha_star"] is None else f"{r.full_P['alpha_star']:.4g}",
                     ", ".join(str(m["inequality_feasible"]) for m in r.machines),
                     f"[{name}]({name}): {verdict_}" if name else "-"])
        if r.full_P["alpha_star"] is not None:
            alphas.append((gains, r.alpha_star, r.full_P["alpha_star"]))
    if not rows:
        return lines
    lines += md_table(["gains", "certified at the stated bounds", "margin", "alpha*",
                       "alpha* (full P)", "per-machine (25) feasible", "certificate"], rows)
    lines += ["", "alpha*: largest factor on every uncertainty and interconnection bound with a "
              "certificate (bisection; a trial the solver cannot settle counts as not certified, "
              "so alpha* is a lower bound). Equal alpha* for block-diagonal and full P means "
              "decentralization costs nothing here."
              + ("" if stage.full_P_searched else
                 f" The full-P problem is not solved above {full_p_max_n} machines "
                 f"(`symdfl certify --full-P` solves it).")]
    low = [g for g, ab, af in alphas if af < ab * (1 - 1e-3)]
    if low:
        lines += ["", f"For {', '.join(low)} the full-P alpha* is below the block-diagonal one, "
                  "which cannot be a property of the problem (a block-diagonal P is a full P): "
                  "Clarabel could not settle the larger full-P problems beyond that alpha "
                  "(status 'optimal_inaccurate'), so that value is only what the solver reached."]
    if stage.hypotheses:
        lines += ["", "### The certificate's hypotheses against the model's true signals", "",
                  "Along every scenario simulated with the designed gains and at the operating "
                  "points (worst ratio signal/bound; above 1 is a violation):", ""]
        lines += md_table(["hypothesis", "holds", "worst ratio", "where"],
                          [[a["name"], "yes" if a["holds"] else "**no**", f"{a['worst']:.3g}",
                            a["where"]] for a in stage.hypotheses])
        lines += ["", "A certificate is only as good as these hypotheses: where one fails, the "
                  "LMI proves stability of the model (16) with the stated bounds, not of the plant."]
    return lines


def _per_machine(vals, f: str, none: str = "-") -> str:
    return " / ".join(none if v is None else f.format(v) for v in vals)


def simulations(case: Case, stage) -> list[str]:
    """Every scenario with every controller; robust against printed gains.

    Parameters
    ----------
    case : Case
        The case.
    stage : Simulations
        The simulations stage.

    Returns
    -------
    list of str
    """
    rows = []
    for sc, ctl, s, fig in stage.runs:
        rows.append([sc, ctl, "yes" if s["stable"] else f"**no** ({s['reason']})", f"{s['t_end']:.2f}",
                     _per_machine(s["max_delta_dev_deg"].values(), "{:.1f}"),
                     _per_machine(s["settling_time_s"].values(), "{:.2f}"),
                     _per_machine(s["Ef_at_limit_s"].values(), "{:.2f}"),
                     s["guard_events"], f"[png](figures/{fig})"])
    out = ["", "## Simulations", "",
           "Plant: model (1)-(10) with saturation; controllers: `robust`, the derived DFL law (15) "
           "with the designed gains (23); `paper`, the same law with the printed gains; `none`, "
           "constant E_f = E_f0; `lqr`, the linear baseline E_f = E_f0 - K z (no DFL law; "
           "symdfl/control/lqr.py); `avr`, a static exciter with a high-gain AVR; `avr_pss`, the "
           "same with a PSS tuned by the GEP rule (symdfl/control/exciter.py). Per-machine values "
           "separated by `/`. Settling: |delta - delta(t_end)| < 1 deg from then on.", ""]
    out += md_table(["scenario", "controller", "stable", "t_end (s)", "max |delta - delta0| (deg)",
                     "settling (s)", "E_f at limit (s)", "guard events", "plot"], rows)
    stab = {(r[0], r[1]): r[2] == "yes" for r in rows}
    if "robust" in stage.controllers and "paper" in stage.controllers:
        names = [sc.name for sc in case.scenarios]
        worse = [s for s in names if stab[(s, "paper")] and not stab[(s, "robust")]]
        better = [s for s in names if stab[(s, "robust")] and not stab[(s, "paper")]]
        out += ["", "**Robust (designed) against printed gains:** "
                + (f"the designed gains FAIL where the printed ones do not: {', '.join(worse)}. "
                   if worse else "the designed gains are stable wherever the printed ones are. ")
                + (f"They succeed where the printed ones fail: {', '.join(better)}." if better else
                   "They succeed nowhere the printed ones fail.")]
    return out


def clearing_times(case: Case, cmp: Comparison) -> list[str]:
    """The CCT table (scenario x controller) and designed against printed gains.

    Parameters
    ----------
    case : Case
        The case.
    cmp : Comparison
        The comparison (with CCTs).

    Returns
    -------
    list of str
    """
    controllers = list(cmp.controllers)
    cc = {(r["scenario"], r["controller"]): r["cct_s"] for r in cmp.rows}
    out = ["", "## Critical clearing times (bisection to 1 ms)", "",
           "Fault duration t_open - t_fault at which each scenario stops being stable (the line "
           "stays open as long as in the scenario).", ""]
    out += md_table(["scenario"] + controllers,
                    [[sc.name] + ["-" if cc[(sc.name, c)] is None else f"{cc[(sc.name, c)]:.3f}"
                                  for c in controllers] for sc in case.scenarios])
    out += ["", "'-': stable for every duration up to 1 s, or unstable even at 1 ms "
            "([compare.csv](compare.csv) says which)."]
    if "robust" in controllers and "paper" in controllers:
        diff = [f"{sc.name} ({cc[(sc.name, 'robust')]} vs {cc[(sc.name, 'paper')]})"
                for sc in case.scenarios if cc[(sc.name, "robust")] != cc[(sc.name, "paper")]]
        out += ["", f"Designed and printed gains give the same CCT to the millisecond in "
                f"{len(case.scenarios) - len(diff)} of {len(case.scenarios)} scenarios"
                + (f"; they differ in {', '.join(diff)}." if diff else ".")
                + " A likely reason (not verified here): through the fault both laws ask for more "
                  "than the excitation ceiling, so E_f is the same and the ceiling sets the first swing."]
    return out


def conventional(cmp: Comparison) -> list[str]:
    """The comparison with conventional control: notes and the verdict.

    Parameters
    ----------
    cmp : Comparison
        The comparison.

    Returns
    -------
    list of str
    """
    return ["", "## Against conventional control", "", *comparison_notes(cmp.rows), "",
            *verdict(cmp.rows, list(cmp.controllers)), "",
            "Every metric per scenario and controller, with overlaid plots: [compare.md](compare.md)."]


def paper_claims(case: Case, stage) -> list[str]:
    """What the source claims for its figures against what symdfl measures.

    Parameters
    ----------
    case : Case
        The case (its ``[paper]`` section's note).
    stage : PaperClaims
        The claims, run.

    Returns
    -------
    list of str
    """
    rows = []
    for cl, stable, reason, t_last, peak, settle in stage.rows:
        if cl.controller == "paper":
            rows.append([cl.figure, cl.label, cl.claim,
                         "stable" if stable else f"**not stable** ({reason})",
                         " / ".join(f"{p:.1f}" for p in peak), _per_machine(settle, "{:.2f}")])
        else:
            rows.append([cl.figure, cl.label, cl.claim,
                         "stable" if stable else f"loses synchronism at {t_last:.2f} s", "-", "-"])
    out = ["", "## Against the paper's figures (printed gains)", "", case.paper.claims_note, ""]
    out += md_table(["figure", "scenario", "paper", "symdfl", "peak delta (deg)", "settling (s)"], rows)
    if stage.skipped:
        out += ["", "Not run here (their scenarios are not among this run's): " + ", ".join(
            f"{cl.figure} ({cl.scenario})" for cl in stage.skipped) + "."]
    return out
