"""The controller comparison as text, tables and plots (``symdfl compare --out``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..analysis.compare import VT_BAND, Comparison
from ..data.types import Case
from ..control.exciter import pss_tuning
from ..outputs import json_text, make_output_dir
from ..parallel import parallel_map
from .plots import plot_comparison
from .tables import fmt, md_table


def verdict(rows: list[dict], controllers: list[str]) -> list[str]:
    """The outcome as measured: per-controller totals and where ``robust`` loses.

    Parameters
    ----------
    rows : list of dict
        The comparison's rows.
    controllers : list of str
        The controllers, in table order.

    Returns
    -------
    list of str
        Markdown lines.
    """
    by = {(r["scenario"], r["controller"]): r for r in rows}
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    lines = []
    tot = []
    for c in controllers:
        rs = [by[(s, c)] for s in scen]
        ccts = [r["cct_s"] for r in rs if r["cct_s"] is not None]
        swings = [r["peak_swing_deg"] for r in rs if r["stable"]]
        tot.append([c, f"{sum(r['stable'] for r in rs)}/{len(rs)}",
                    fmt(float(np.median(ccts)) if ccts else None),
                    fmt(float(np.median(swings)) if swings else None, "{:.1f}"),
                    f"{sum(r['Vt_recovery_s'] is not None for r in rs)}/{len(rs)}"])
    lines += md_table(["controller", "stable", "median CCT (s)", "median peak swing, stable runs (deg)",
                       f"V_t back within {VT_BAND} p.u."], tot)
    if "robust" not in controllers:
        return lines
    others = [c for c in controllers if c != "robust"]
    unstable = [f"{s} (stable with {', '.join(c for c in others if by[(s, c)]['stable'])})"
                for s in scen if not by[(s, "robust")]["stable"]
                and any(by[(s, c)]["stable"] for c in others)]
    worse_cct = []
    for s in scen:
        rc = by[(s, "robust")]["cct_s"]
        best = max(((by[(s, c)]["cct_s"], c) for c in others if by[(s, c)]["cct_s"] is not None),
                   default=None)
        if rc is not None and best is not None and best[0] > rc + 1e-3:
            worse_cct.append(f"{s} ({rc:.3f} s vs {best[0]:.3f} s with {best[1]})")
    no_vt = [s for s in scen if by[(s, "robust")]["stable"] and by[(s, "robust")]["Vt_recovery_s"] is None
             and any(by[(s, c)]["Vt_recovery_s"] is not None for c in others)]
    lines += ["", "Where the robust DFL controller loses (as measured):", ""]
    lines += [f"- unstable where a baseline is stable: {', '.join(unstable) if unstable else 'nowhere'}"]
    lines += [f"- shorter CCT than the best baseline (by more than 1 ms): "
              f"{'; '.join(worse_cct) if worse_cct else 'nowhere'}"]
    lines += [f"- terminal voltage not back within {VT_BAND} p.u. of its pre-fault value by t_end, "
              f"while a baseline's is: {', '.join(no_vt) if no_vt else 'nowhere'}"]
    return lines


def write_outputs(case: Case, cmp: Comparison, out: Path) -> None:
    """compare.csv, compare.md, compare.json and figures/compare_<scenario>.png in ``out``.

    Parameters
    ----------
    case : Case
        The case compared.
    cmp : Comparison
        The comparison (:func:`symdfl.analysis.compare.compare`).
    out : Path
        The output directory (created).
    """
    rows, thin, controllers, names = cmp.rows, cmp.runs, list(cmp.controllers), list(cmp.scenarios)
    out = make_output_dir(out)
    (out / "figures").mkdir(exist_ok=True)
    keys = ["scenario", "controller", "stable", "cct_s", "peak_swing_deg", "settling_time_s",
            "Ef_peak_pu", "Ef_time_at_limit_s", "Vt_recovery_s", "Vt_final_dev_pu", "cct_note", "reason",
            "integrator"]
    with (out / "compare.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow(["" if r[k] is None else r[k] for k in keys])
    (out / "compare.json").write_text(json_text({"rows": rows}))
    jobs = [(nm, {c: thin[(nm, c)] for c in controllers},
             out / "figures" / f"compare_{nm.replace('@', '_at_')}.png") for nm in names]
    figs = dict(zip(names, parallel_map(_plotted, case, jobs), strict=True))   # worker processes
    table = [[r["scenario"], r["controller"], "yes" if r["stable"] else "**no**", fmt(r["cct_s"]),
              fmt(r["peak_swing_deg"], "{:.1f}"), fmt(r["settling_time_s"], "{:.2f}"),
              fmt(r["Ef_peak_pu"], "{:.2f}"), fmt(r["Ef_time_at_limit_s"], "{:.2f}"),
              fmt(r["Vt_recovery_s"], "{:.2f}", "not back"), fmt(r["Vt_final_dev_pu"], "{:.3f}"),
              f"[png](figures/{figs[r['scenario']].name})"] for r in rows]
    text = [f"# Controller comparison: {case.name}", "", *comparison_notes(rows), "",
            *verdict(rows, controllers), "", *exciter_lines(case, controllers),
            *md_table(["scenario", "controller", "stable", "CCT (s)", "peak swing (deg)",
                       "settling (s)", "peak abs(E_f)", "E_f at limit (s)", "V_t recovery (s)",
                       "abs(V_t(end) - V_t(0))", "plot"], table)]
    (out / "compare.md").write_text("\n".join(text) + "\n")


def _plotted(case: Case, job) -> Path:
    """One scenario's comparison figure (a worker's job)."""
    return plot_comparison(case, *job)


def exciter_lines(case: Case, controllers: list[str]) -> list[str]:
    """The AVR settings and the PSS tuning rule's result, when those baselines are compared.

    Parameters
    ----------
    case : Case
        The case.
    controllers : list of str
        The controllers compared.

    Returns
    -------
    list of str
    """
    if not {"avr", "avr_pss"} & set(controllers):
        return []
    ex = case.exciter
    out = [f"AVR: K_A = {ex.K_A:g}, T_R = {ex.T_R:g} s, V_ref = V_t0 + E_f0 / K_A."]
    if "avr_pss" in controllers:
        tun = pss_tuning(case)
        out += ["", f"PSS (T_W = {ex.T_W:g} s, T_2 = {ex.T2:g} s; T_1 and K_S by the GEP rule for "
                f"+{ex.zeta:g} damping of each local mode):", ""]
        out += md_table(["machine", "local mode (Hz)", "arg GEP (deg)", "T_1 (s)", "K_S",
                         "arg GEP x PSS (deg)"],
                        [[m, f"{r['freq_hz']:.3f}", f"{r['gep_phase_deg']:.1f}", f"{r['T1']:.4f}",
                          f"{r['K_S']:.2f}", f"{r['compensated_phase_deg']:.1e}"] for m, r in tun.items()
                         if "freq_hz" in r])
        if case.classical_names:
            out += ["", f"Classical machines (not excited, no AVR or PSS): "
                        f"{', '.join(case.classical_names)}."]
    return out + [""]


def integrator_note(rows: list[dict]) -> str:
    """Which integrator ran each controller (simulate's ``auto`` choice).

    Parameters
    ----------
    rows : list of dict
        The comparison's rows.

    Returns
    -------
    str
    """
    used: dict[str, list[str]] = {}
    for r in rows:
        used.setdefault(r["controller"], [])
        if r.get("integrator") and r["integrator"] not in used[r["controller"]]:
            used[r["controller"]].append(r["integrator"])
    return ("Integrators (symdfl/sim/simulate.py, `auto`: up to 12 machines per controller as "
            "measured, AUTO_METHOD; above, Rodas4 where the loop is stiff for RK4): "
            + "; ".join(f"{c}: {', '.join(m) or '-'}" for c, m in used.items()) + ".")


def comparison_notes(rows: list[dict] | None = None) -> list[str]:
    """What the comparison's columns mean (and, given rows, which integrators ran).

    Parameters
    ----------
    rows : list of dict, optional
        The comparison's rows.

    Returns
    -------
    list of str
    """
    extra = f" {integrator_note(rows)}" if rows else ""
    return [f"Every scenario with every controller, the plant model (1)-(10) with saturation. "
            f"CCT: bisection to 1 ms of the fault duration ('-': stable up to 1 s or not even at "
            f"1 ms, see compare.csv's note). Peak swing: max |delta_i - delta_i(0)|. Settling: "
            f"|delta - delta(t_end)| < 1 deg from then on. V_t recovery: from the fault's clearing "
            f"(t_open) until every V_t stays within {VT_BAND} p.u. of its pre-fault value ('not "
            f"back': outside at t_end). Controllers: symdfl/control/controllers.py CONTROLLERS; the AVR and "
            f"PSS parameters and tuning rule: symdfl/control/exciter.py.{extra}"]


def progress_line(k: int, total: int, res) -> str:
    """One progress line of a comparison: ``[k/total] scenario / controller: stable, CCT``.

    Parameters
    ----------
    k, total : int
        Runs done and in all.
    res : tuple
        ``(row, thin run)`` of one comparison job.

    Returns
    -------
    str
    """
    r = res[0]
    cct = "-" if r["cct_s"] is None else f"CCT {r['cct_s']:.3f} s"
    return (f"  [{k}/{total}] {r['scenario']} / {r['controller']}: "
            f"{'stable' if r['stable'] else 'UNSTABLE'}, {cct}")
