"""Plain-text renderings of the design, certification and synthesis results for the terminal."""

from __future__ import annotations

import numpy as np

from ..analysis.hypotheses import AUDIT_MAX_N


def _pair(a: str, b: str) -> str:
    """Channel subscript as the paper prints it (",12") for names G1..G9, else "[a,b]"."""
    if all(len(x) == 2 and x[0] == "G" and x[1].isdigit() for x in (a, b)):
        return f",{a[1]}{b[1]}"
    return f"[{a},{b}]"


def _machine_design(case, res, i: int, m, printed) -> list[str]:
    if m.model == "classical":
        return [f"\n{m.name}: {m.reason}"]
    b = m.bounds
    out = [f"\n{m.name}: v = {m.v:g}, lambda = {m.lam:g}, Q = diag({', '.join(f'{q:g}' for q in m.Q.diagonal())})",
           f"  bounds: |mu| <= {b.mu:.4f} [{b.formulas['mu']}]",
           "          " + ", ".join(f"|gamma1{_pair(m.name, j)}| <= {g:.4f}" for j, g in b.gamma1.items())
           + f" [{b.formulas['gamma1']}]",
           "          " + ", ".join(f"|gamma2{_pair(m.name, j)}| <= {g:.4f}" for j, g in b.gamma2.items())
           + f" [{b.formulas['gamma2']}]"]
    need = res.channels["loss_factor_needed"][i]
    rho = case.design.machines[i].loss_factor
    out.append(f"  loss factor: {rho:g} (the intact network needs |Y_ij|/|B_ij| <= {need:.4f}"
               + ("" if rho >= need else ": NOT COVERED, the bounds are too small") + ")")
    out.append(f"  quadratic term: v^-2 B_3^2 = {m.BB33:.4g}, B-bar_33 = {m.Bbar33:.4g}")
    if not m.solvable:
        return out + [f"  NO SOLUTION: {m.reason}"]
    out.append(f"  stabilizing solution: yes (Riccati residual {m.residual:.1e}); P eigenvalues "
               + ", ".join(f"{e:.4g}" for e in np.linalg.eigvalsh(m.P)))
    out.append(f"  K = [{', '.join(f'{k:.2f}' for k in m.K)}]"
               + (f"   printed: [{', '.join(f'{k:.2f}' for k in printed[i])}]" if printed else ""))
    out.append("  closed loop A - B K: " + ", ".join(f"{z.real:.3f}{z.imag:+.3f}j" for z in m.closed_loop_eig))
    return out


def design_lines(case, res) -> list[str]:
    """``symdfl design`` as text.

    Parameters
    ----------
    case : Case
        The case.
    res : DesignResult
        The design.

    Returns
    -------
    list of str
    """
    out = [f"Robust design of {case.name}, reading {res.reading!r}"]
    for i, m in enumerate(res.machines):
        out += _machine_design(case, res, i, m, case.paper_gains)
    return out


def certify_lines(case, res) -> list[str]:
    """``symdfl certify`` as text.

    Parameters
    ----------
    case : Case
        The case.
    res : CertifyResult
        The certification (with its hypotheses' audit).

    Returns
    -------
    list of str
    """
    out = [f"LMI certification of {case.name}, gains {res.gains} (solver Clarabel via cvxpy)",
           "  K = " + "; ".join("[" + ", ".join(f"{k:.2f}" for k in row) + "]" for row in res.K)]
    if res.not_covered:
        return out + [f"  NOT certified: {res.not_covered}"]
    for m in res.machines:
        line = f"  {m['name']}: per-machine strict Riccati inequality (25) feasible: {m['inequality_feasible']}"
        if "riccati_P_satisfies" in m:
            line += f"; satisfied by the Riccati P: {m['riccati_P_satisfies']}"
        out.append(line)
    margin = "none" if res.margin is None else f"{res.margin:.3g}"
    out.append(f"  whole system, block-diagonal P ({res.lmi_form} LMI): "
               f"{'CERTIFIED' if res.feasible else 'NOT certified'} at the stated bounds (alpha = 1), "
               f"margin {margin}; alpha* = {res.alpha_star:.4g}")
    if res.coupling_rho is not None:
        out.append(f"  compositional: one LMI per machine; coupling matrix spectral radius "
                   f"{res.coupling_rho:.3g} (< 1 closes the loop: M-matrix test)")
    if res.lmi_form == "compositional" and not res.feasible:
        out.append(f"  compositional: failed at the {res.lmi_status}")
    fp = res.full_P
    if fp["feasible"] is None:
        out.append("  full P (not decentralized): not computed (symdfl certify --full-P)")
    else:
        out.append(f"  full P (not decentralized): {'certified' if fp['feasible'] else 'not certified'}, "
                   f"margin {fp['margin']:.3g}" + (f", alpha* = {fp['alpha_star']:.4g}" if fp["alpha_star"] else ""))
    if res.assumptions is None:
        out.append("  hypotheses of the certificate: not audited (--no-audit, or above "
                   f"{AUDIT_MAX_N} machines without --audit)")
    else:
        out.append("  hypotheses of the certificate, against the model's true signals:")
    for a in res.assumptions or []:
        out.append(f"    {'holds   ' if a['holds'] else 'VIOLATED'} {a['name']}: worst ratio "
                   f"{a['worst']:.3g} ({a['where']})")
    if res.certificate:
        out.append(f"  certificate: {res.certificate} (check with: symdfl check-proof {res.certificate})")
    return out


def synthesize_lines(case, r: dict, out_path: str | None) -> list[str]:
    """``symdfl synthesize`` as text.

    Parameters
    ----------
    case : Case
        The case.
    r : dict
        The synthesis (:func:`symdfl.certification.certify.synthesize`).
    out_path : str or None
        Where the gains were written.

    Returns
    -------
    list of str
    """
    if not r["feasible"]:
        return [f"synthesis: {r['reason']}"]
    out = [f"Decentralized gains from the synthesis LMI for {case.name}:"]
    for name, k, nk in zip(case.machine_names, r["K"], r["gain_norms"], strict=True):
        out.append(f"  {name}: K = [{', '.join(f'{x:.2f}' for x in k)}], ||K|| = {nk:.1f}")
    out.append(f"  certified (primal LMI) at alpha = {r['alpha']:.4g}, margin {r['primal_margin']:.3g}; "
               f"alpha* = {r['alpha_star']:.4g}; gain bound kappa = {r['kappa']:.4g}")
    rd = r.get("riccati_design", {})
    if "K" in rd:
        out.append(f"  Riccati design for comparison: ||K|| = {', '.join(f'{x:.0f}' for x in rd['gain_norms'])}, "
                   f"alpha* = {rd['alpha_star']:.4g}")
    if out_path:
        out.append(f"  gains written to {out_path} (use: symdfl certify --gains {out_path}, "
                   f"symdfl simulate --gains {out_path})")
    return out
