"""Critical clearing time: the longest fault duration that stays stable, by bisection.

The fault duration is ``t_open - t_fault``; moving ``t_open`` moves ``t_reclose`` with it
(the line stays open as long as in the scenario).  Each trial is a compiled simulation
(``symdfl.simulate``) to the scenario's ``t_end`` (or at least ``t_open + 3 s``).
"""

from __future__ import annotations

import csv
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from .case import Case
from .errors import DataError

#: Bisection tolerance (s) and the search range of the fault duration (s).
CCT_TOL = 1e-3
D_MIN = 1e-3
D_MAX = 1.0


def with_duration(scenario, d: float):
    """The scenario with fault duration d (s); the reclose interval is kept."""
    f = scenario.fault
    t_open = f.t_fault + d
    t_reclose = None if f.t_reclose is None else t_open + (f.t_reclose - f.t_open)
    t_end = max(scenario.t_end, (t_reclose or t_open) + 3.0)
    return replace(scenario, fault=replace(f, t_open=t_open, t_reclose=t_reclose), t_end=t_end)


def _stable(case: Case, scenario, controller: str, K) -> bool:
    from .simulate import simulate
    from .stages import prepare
    prep = prepare(case, scenario)
    return simulate(case, scenario.name, controller, K=K, prepared=prep).stable


def critical_clearing_time(case: Case, scenario: str, controller: str, *, K=None,
                           d_max: float = D_MAX, tol: float = CCT_TOL) -> dict:
    """``{"scenario", "controller", "cct_s", "stable_at_scenario", "note"}``.

    ``cct_s`` is None when the fault is survived for every duration up to ``d_max`` (the CCT is
    beyond the search range) or not even for ``D_MIN`` (no clearing time in range).
    """
    if not (0 < tol < d_max):
        raise DataError(f"cct: need 0 < tol < d_max, got tol = {tol}, d_max = {d_max}")
    sc = case.scenario(scenario)
    at_scenario = _stable(case, sc, controller, K)

    def ok(d):
        return _stable(case, with_duration(sc, d), controller, K)

    out = {"scenario": scenario, "controller": controller, "stable_at_scenario": at_scenario,
           "cct_s": None, "note": ""}
    if ok(d_max):
        out["note"] = f"stable for every fault duration up to {d_max:g} s (CCT beyond the range)"
        return out
    if not ok(D_MIN):
        out["note"] = f"unstable even for a {D_MIN * 1e3:g} ms fault (no clearing time in range)"
        return out
    lo, hi = D_MIN, d_max
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    out["cct_s"] = float(np.floor(lo / tol) * tol)
    out["note"] = f"bisection to {tol * 1e3:g} ms: stable at {lo:.4f} s, unstable at {hi:.4f} s"
    return out


def _job(args):
    case_src, scenario, controller = args
    from .case import load_case
    return critical_clearing_time(load_case(case_src), scenario, controller)


def batch(case: Case, case_arg: str | None, controllers: list[str], out: Path | None, *,
          workers: int | None = None, scenarios: list[str] | None = None) -> list[dict]:
    """CCT of every scenario with every controller, on all cores, with progress on stderr."""
    import multiprocessing as mp
    names = scenarios or [sc.name for sc in case.scenarios]
    jobs = [(case_arg, nm, c) for nm in names for c in controllers]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    rows = []
    ctx = mp.get_context("fork")
    with ctx.Pool(workers) as pool:
        for k, r in enumerate(pool.imap(_job, jobs), 1):
            rows.append(r)
            cct = "-" if r["cct_s"] is None else f"{r['cct_s']:.3f} s"
            print(f"  [{k}/{len(jobs)}] {r['scenario']} / {r['controller']}: {cct}",
                  file=sys.stderr, flush=True)
    if out is not None:
        write_table(rows, out)
    return rows


def write_table(rows: list[dict], out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    cp = out / "cct.csv"
    with cp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "controller", "cct_s", "stable_at_scenario", "note"])
        for r in rows:
            w.writerow([r["scenario"], r["controller"], "" if r["cct_s"] is None else f"{r['cct_s']:.3f}",
                        r["stable_at_scenario"], r["note"]])
    from .report import md_table
    mp_ = out / "cct.md"
    mp_.write_text("\n".join(["# Critical clearing times", ""] + md_table(
        ["scenario", "controller", "CCT (s)", "stable at the scenario's clearing", "note"],
        [[r["scenario"], r["controller"], "-" if r["cct_s"] is None else f"{r['cct_s']:.3f}",
          "yes" if r["stable_at_scenario"] else "no", r["note"]] for r in rows])) + "\n")
    return cp, mp_
