"""Comparison of controllers on every scenario: stability, CCT, swing, settling, E_f use and
terminal-voltage recovery (``symdfl compare``), with a table, overlaid plots and JSON rows.

Metrics of one run (the scenario as written, fault cleared at its ``t_open``):

* ``peak_swing_deg``: largest |delta_i(t) - delta_i(0)| over machines and time (deg);
* ``settling_time_s``: the latest machine's settling time (|delta - delta(t_end)| < 1 deg
  from then on); None if unstable or not settled by t_end;
* ``Ef_peak_pu``, ``Ef_time_at_limit_s``: largest |E_f| and the longest time one machine's
  E_f spends on a limit;
* ``Vt_recovery_s``: time from the fault's clearing (t_open) until every terminal voltage is back
  within :data:`VT_BAND` of its pre-fault value for good; None if not back by t_end (the
  DFL loop has no voltage reference: this is what that costs); ``Vt_final_dev_pu`` the
  largest |V_t(t_end) - V_t(0)|;
* ``cct_s``: :func:`symdfl.cct.critical_clearing_time` (None: stable up to 1 s, or not even
  for 1 ms; ``cct_note`` says which).
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np

from .case import Case

#: Terminal-voltage band of the recovery time (p.u.).
VT_BAND = 0.05
#: Samples kept per run for the overlaid plots.
PLOT_SAMPLES = 2000


def run_metrics(tr, case: Case) -> dict:
    """The metrics of one trajectory (module docstring)."""
    s = tr.summary(case)
    settle = list(s["settling_time_s"].values())
    dev = np.abs(tr.Vt - tr.Vt[0]).max(axis=1)
    t_clear = tr.events[1] if len(tr.events) > 1 else 0.0      # the fault's clearing, t_open
    rec = None
    if tr.stable and dev[-1] <= VT_BAND:
        out = np.flatnonzero((tr.t >= t_clear) & (dev > VT_BAND))
        rec = 0.0 if out.size == 0 else float(tr.t[min(out[-1] + 1, tr.t.size - 1)] - t_clear)
    return {"scenario": tr.scenario, "controller": tr.controller, "stable": tr.stable,
            "reason": tr.reason,
            "peak_swing_deg": float(max(s["max_delta_dev_deg"].values())),
            "settling_time_s": (max(settle) if tr.stable and all(v is not None for v in settle)
                                else None),
            "Ef_peak_pu": float(np.abs(tr.Ef).max()),
            "Ef_time_at_limit_s": float(max(s["Ef_at_limit_s"].values())),
            "Vt_recovery_s": rec, "Vt_final_dev_pu": float(dev[-1]) if tr.stable else None,
            "integrator": tr.method}


def _thin(tr):
    """The trajectory's t, delta (deg), Vt, Ef on at most PLOT_SAMPLES rows (for plots)."""
    k = max(1, tr.t.size // PLOT_SAMPLES)
    return {"t": tr.t[::k], "delta": np.degrees(tr.delta[::k] - tr.angle_ref), "Vt": tr.Vt[::k],
            "Ef": tr.Ef[::k], "stable": tr.stable, "events": tr.events}


def _job(args):
    case_src, scenario, controller, with_cct = args
    from .case import load_case
    from .cct import critical_clearing_time
    from .simulate import simulate
    case = load_case(case_src)
    tr = simulate(case, scenario, controller)
    row = run_metrics(tr, case)
    row["cct_s"], row["cct_note"] = None, "not computed (--no-cct)"
    if with_cct:
        c = critical_clearing_time(case, scenario, controller)
        row["cct_s"], row["cct_note"] = c["cct_s"], c["note"]
    return row, _thin(tr)


def applicable_controllers(case: Case) -> list[str]:
    """Every controller the case has data for (``paper`` needs printed gains, ``robust`` and
    ``lqr`` a [design] section)."""
    from .simulate import CONTROLLERS
    return [c for c in CONTROLLERS if not (c == "paper" and case.paper_gains is None)
            and not (c in ("robust", "lqr") and case.design is None)]


def compare(case: Case, case_arg: str, controllers: list[str], out: Path | None, *,
            scenarios: list[str] | None = None, with_cct: bool = True,
            workers: int | None = None) -> list[dict]:
    """Rows (one per scenario and controller), on all cores, progress on stderr; with ``out``
    also compare.csv, compare.md, compare.json and figures/compare_<scenario>.png."""
    import multiprocessing as mp
    names = scenarios or [sc.name for sc in case.scenarios]
    for nm in names:
        case.scenario(nm)                                   # unknown names: DataError now
    jobs = [(case_arg, nm, c, with_cct) for nm in names for c in controllers]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    rows, thin = [], {}
    with mp.get_context("fork").Pool(workers) as pool:
        for k, (r, th) in enumerate(pool.imap(_job, jobs), 1):
            rows.append(r)
            thin[(r["scenario"], r["controller"])] = th
            cct = "-" if r["cct_s"] is None else f"CCT {r['cct_s']:.3f} s"
            print(f"  [{k}/{len(jobs)}] {r['scenario']} / {r['controller']}: "
                  f"{'stable' if r['stable'] else 'UNSTABLE'}, {cct}", file=sys.stderr, flush=True)
    if out is not None:
        write_outputs(case, rows, thin, out, controllers, names)
    return rows


def fmt(v, f="{:.3f}", none="-"):
    """A number formatted, or ``none`` for None."""
    return none if v is None else f.format(v)


def verdict(rows: list[dict], controllers: list[str]) -> list[str]:
    """The outcome as measured: per-controller totals and where ``robust`` loses."""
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
    from .report import md_table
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


def write_outputs(case: Case, rows: list[dict], thin: dict, out: Path, controllers: list[str],
                  names: list[str]) -> None:
    from .report import md_table
    out.mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(exist_ok=True)
    keys = ["scenario", "controller", "stable", "cct_s", "peak_swing_deg", "settling_time_s",
            "Ef_peak_pu", "Ef_time_at_limit_s", "Vt_recovery_s", "Vt_final_dev_pu", "cct_note", "reason",
            "integrator"]
    with (out / "compare.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow(["" if r[k] is None else r[k] for k in keys])
    (out / "compare.json").write_text(json.dumps({"rows": rows}, indent=1))
    figs = {nm: plot_comparison(case, nm, {c: thin[(nm, c)] for c in controllers},
                                out / "figures" / f"compare_{nm.replace('@', '_at_')}.png")
            for nm in names}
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


def exciter_lines(case: Case, controllers: list[str]) -> list[str]:
    """The AVR settings and the PSS tuning rule's result, when those baselines are compared."""
    if not {"avr", "avr_pss"} & set(controllers):
        return []
    from .exciter import pss_tuning
    from .report import md_table
    ex = case.exciter
    out = [f"AVR: K_A = {ex.K_A:g}, T_R = {ex.T_R:g} s, V_ref = V_t0 + E_f0 / K_A."]
    if "avr_pss" in controllers:
        tun = pss_tuning(case)
        out += ["", f"PSS (T_W = {ex.T_W:g} s, T_2 = {ex.T2:g} s; T_1 and K_S by the GEP rule for "
                f"+{ex.zeta:g} damping of each local mode):", ""]
        out += md_table(["machine", "local mode (Hz)", "arg GEP (deg)", "T_1 (s)", "K_S",
                         "arg GEP x PSS (deg)"],
                        [[m, f"{r['freq_hz']:.3f}", f"{r['gep_phase_deg']:.1f}", f"{r['T1']:.4f}",
                          f"{r['K_S']:.2f}", f"{r['compensated_phase_deg']:.1e}"] for m, r in tun.items()])
    return out + [""]


def integrator_note(rows: list[dict]) -> str:
    """Which integrator ran each controller (simulate's ``auto`` choice)."""
    used: dict[str, list[str]] = {}
    for r in rows:
        used.setdefault(r["controller"], [])
        if r.get("integrator") and r["integrator"] not in used[r["controller"]]:
            used[r["controller"]].append(r["integrator"])
    return ("Integrators (symdfl/simulate.py, `auto`: Rodas4 where the loop is stiff for RK4): "
            + "; ".join(f"{c}: {', '.join(m) or '-'}" for c, m in used.items()) + ".")


def comparison_notes(rows: list[dict] | None = None) -> list[str]:
    extra = f" {integrator_note(rows)}" if rows else ""
    return [f"Every scenario with every controller, the plant model (1)-(10) with saturation. "
            f"CCT: bisection to 1 ms of the fault duration ('-': stable up to 1 s or not even at "
            f"1 ms, see compare.csv's note). Peak swing: max |delta_i - delta_i(0)|. Settling: "
            f"|delta - delta(t_end)| < 1 deg from then on. V_t recovery: from the fault's clearing "
            f"(t_open) until every V_t stays within {VT_BAND} p.u. of its pre-fault value ('not "
            f"back': outside at t_end). Controllers: symdfl/simulate.py CONTROLLERS; the AVR and "
            f"PSS parameters and tuning rule: symdfl/exciter.py.{extra}"]


def plot_comparison(case: Case, scenario: str, runs: dict, path: Path) -> Path:
    """delta of the machine that swings most, its V_t and E_f, one line per controller."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    swing = {c: np.abs(r["delta"] - r["delta"][0]).max(axis=0) for c, r in runs.items()}
    i = int(np.argmax(np.max(np.vstack(list(swing.values())), axis=0)))
    m = case.machine_names[i]
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.6), sharex=True)
    for c, r in runs.items():
        lab = c if r["stable"] else f"{c} (unstable)"
        axes[0].plot(r["t"], r["delta"][:, i], label=lab)
        axes[1].plot(r["t"], r["Vt"][:, i], label=lab)
        axes[2].plot(r["t"], r["Ef"][:, i], label=lab)
    for ax, lab in zip(axes, (rf"$\delta$ {m} (deg)", rf"$V_t$ {m} (p.u.)", rf"$E_f$ {m} (p.u.)"),
                       strict=True):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        for te in next(iter(runs.values()))["events"]:
            ax.axvline(te, color="0.6", lw=0.7, ls="--")
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{case.name}: {scenario}, machine {m} (largest swing)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
