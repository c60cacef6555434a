"""The derivation audit as text: ``audit.md``, ``audit.json`` and the summary lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..outputs import json_text, make_output_dir
from ..analysis.audit import (AUDIT_RTOL, DELTA_SPAN, EQ_P_RANGE, IQ_EXCLUDE, OMEGA_SPAN, V_SPAN,
                              AuditResult, Identity)


def write_report(result: AuditResult, out: Path) -> tuple[Path, Path]:
    """Write ``audit.md`` and ``audit.json`` into ``out``.

    Parameters
    ----------
    result : AuditResult
        The audit.
    out : Path
        The directory (created).
    """
    out = make_output_dir(out)
    jp = out / "audit.json"
    jp.write_text(json_text(result.to_json()))
    lines = [f"# Derivation audit: {result.case}", "",
             f"Verdict: **{'PASSED' if result.passed else 'FAILED'}** "
             f"(tolerance max_rel < {AUDIT_RTOL:g}).", "",
             "## What was checked and how", "",
             f"- Each identity compares the CasADi derivation (`symdfl.symbolic.dfl`) with the paper's "
             f"hand-written form (`symdfl.symbolic.handforms`) at {result.points} points per identity, per "
             f"machine and per distinct stage network ({len(result.stages)} networks).",
             f"- Points are drawn uniformly: delta_i0 +- {np.degrees(DELTA_SPAN):.0f} deg, "
             f"|omega_i| <= {OMEGA_SPAN} rad/s, E'_qi in {EQ_P_RANGE} x E'_qi0, u_fi within the "
             f"excitation limits, |v_fi| <= {V_SPAN}; points with some |I_q| < {IQ_EXCLUDE} "
             f"(next to the singular set) were redrawn ({result.resampled} redrawn).",
             "- Sampling is evidence, not proof. The affinity and decentralization checks are "
             "structural (sparsity of exact expression graphs) and hold for every point.",
             "- max_rel = max |derived - hand| / max(|hand|, rms(hand)) over the sample.", "",
             "## Structural checks", "",
             f"- Pe_dot affine in u (d2/du2 structurally zero): **{result.affine_structural}**; "
             f"sampled second difference / scale: {result.affine_sampled_max:.2e}",
             f"- Input coupling of Pe_dot (d Pe_dot_i / d u_j structurally nonzero): "
             f"{result.input_coupling} (off-diagonal entries are the remote flux terms of (14))",
             f"- Decentralized law (Remark 3.1): **{result.decentralized}**"]
    lines += [f"  - {s}" for s in result.dependency]
    lines += [f"- Singular set: {result.singular_set}", "",
              "## Identities", "", "| identity | machine | stage | max_abs | max_rel | passed |",
              "|---|---|---|---|---|---|"]
    for i in result.identities:
        lines.append(f"| {i.name} | {i.machine} | {i.stage} | {i.max_abs:.2e} | {i.max_rel:.2e} | "
                     f"{'yes' if i.passed else '**NO**'} |")
    if result.lossy:
        lines += ["", "## Lossy stages (G != 0)", "",
                  "The paper's hand forms are lossless, so on these stages the audit checks the "
                  "derivation against itself (remainder = its channels) and checks that the 'exact' "
                  "law, which also cancels E'_qi G_ii dE'_qi, leaves only remote terms. The paper's "
                  "law leaves that self term (p.u./s), shown with E_f clipped to the excitation "
                  "limits (and, last column, with the unclipped law output):", "",
                  "| stage | machine | G_ii | max term | rms term / mean \\|v\\|/T'd0 | max unclipped |",
                  "|---|---|---|---|---|---|"]
        for e in result.lossy:
            for m, v in e["paper_law_error_max"].items():
                lines.append(f"| {e['stage']} | {m} | {e['G_ii'][m]:.4g} | {v:.4g} | "
                             f"{e['paper_law_error_rms_over_v_scale'][m]:.3g} | "
                             f"{e['unclipped_max'][m]:.4g} |")
    lines += ["", "## Saturation: the model error the robust loop must absorb", "",
              "The DFL law assumes no saturation. With the case's saturation in the plant, the "
              "compensated Pe-dynamics gain the extra term below (p.u./s), over the whole sampled "
              "region and over its core (|delta - delta0| < 30 deg, E'_q within 10 %).", "",
              "| stage | machine | max over region | max over core |", "|---|---|---|---|"]
    for s in result.saturation:
        for m, v in s["max_abs"].items():
            core = s["core_max_abs"][m]
            lines.append(f"| {s['stage']} | {m} | {v:.4g} | {'-' if core is None else f'{core:.4g}'} |")
    mp = out / "audit.md"
    mp.write_text("\n".join(lines) + "\n")
    return mp, jp


def summary_lines(result: AuditResult) -> list[str]:
    """One screen: worst residual per identity, structural checks, verdict.

    Parameters
    ----------
    result : AuditResult
        The audit.
    """
    worst: dict[str, Identity] = {}
    for i in result.identities:
        if i.name not in worst or i.max_rel > worst[i.name].max_rel:
            worst[i.name] = i
    out = [f"Derivation audit of {result.case}: {len(result.stages)} stage networks, "
           f"{result.points} points per identity and machine"]
    for name, i in worst.items():
        out.append(f"  {'ok  ' if i.passed else 'FAIL'} {name:<64s} worst max_rel {i.max_rel:.1e} "
                   f"({i.machine}, {i.stage})")
    out.append(f"  {'ok  ' if result.affine_structural else 'FAIL'} Pe_dot affine in u "
               f"(structural; sampled 2nd difference {result.affine_sampled_max:.1e})")
    out.append(f"  {'ok  ' if result.decentralized else 'FAIL'} law decentralized (Remark 3.1)")
    sat = max((v for s in result.saturation for v in s["max_abs"].values()), default=0.0)
    out.append(f"  info saturation model error in dPe/dt: up to {sat:.3g} p.u./s over the region")
    if result.lossy:
        rel = max(v for e in result.lossy for v in e["paper_law_error_rms_over_v_scale"].values())
        out.append(f"  info lossy stages: {len(result.lossy)}; the paper's (lossless) law leaves "
                   f"E'_q G_ii dE'_q (E_f within limits): rms up to {rel:.3g} x mean |v|/T'd0; "
                   f"the exact law leaves none")
    if result.classical:
        out.append(f"  info classical machines (no law, E'_q constant; their rows are not compared): "
                   f"{', '.join(result.classical)}")
    if not result.identities:
        out.append("  info no flux-decay machine: no identity was compared (the verdict covers the "
                   "structural checks only)")
    out.append(f"Verdict: {'PASSED' if result.passed else 'FAILED'}")
    return out
