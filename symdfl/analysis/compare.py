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
* ``cct_s``: :func:`symdfl.analysis.cct.critical_clearing_time` (None: stable up to 1 s, or not even
  for 1 ms; ``cct_note`` says which).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.types import Case
from ..control.controllers import check_controller
from ..parallel import run_batch
from ..sim.simulate import simulate
from ..sim.trajectory import Trajectory
from .cct import critical_clearing_time, warm_up

#: Terminal-voltage band of the recovery time (p.u.).
VT_BAND = 0.05
#: Samples kept per run for the overlaid plots.
PLOT_SAMPLES = 2000


def run_metrics(tr: Trajectory, case: Case) -> dict:
    """The metrics of one trajectory (module docstring).

    Parameters
    ----------
    tr : Trajectory
        The run.
    case : Case
        The case simulated.

    Returns
    -------
    dict
        One row of the comparison (without the CCT).
    """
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


def _compare_job(case: Case, job: tuple[str, str, bool]):
    scenario, controller, with_cct = job
    tr = simulate(case, scenario, controller)
    row = run_metrics(tr, case)
    row["cct_s"], row["cct_note"] = None, "not computed (--no-cct)"
    if with_cct:
        c = critical_clearing_time(case, scenario, controller)
        row["cct_s"], row["cct_note"] = c["cct_s"], c["note"]
    return row, _thin(tr)


@dataclass(frozen=True)
class Comparison:
    """Rows of :func:`compare` (one per scenario and controller, scenario-major) and, per
    (scenario, controller), the run thinned for plots (t, delta in degrees, V_t, E_f)."""

    rows: list[dict]
    runs: dict
    controllers: tuple[str, ...]
    scenarios: tuple[str, ...]


def compare(case: Case, controllers: list[str], *, scenarios: list[str] | None = None,
            with_cct: bool = True, workers: int | None = None, progress=None,
            scheduler: str | None = None) -> Comparison:
    """Every scenario with every controller: stability, CCT, swing, settling, E_f use and
    terminal-voltage recovery (module docstring), on all cores.

    Parameters
    ----------
    case : Case
        The case (sent to the workers).
    controllers : list of str
        The controllers compared.
    scenarios : list of str, optional
        A subset of the scenarios (default all).
    with_cct : bool
        Also bisect each run's critical clearing time.
    workers : int, optional
        Worker processes (default one per core).
    progress : callable, optional
        ``progress(done, total, (row, thin))`` after each run.
    scheduler : str, optional
        A Dask scheduler's address: run on its workers (``symdfl[dask]``).

    Returns
    -------
    Comparison
        Each row with ``backend`` (``"local"`` or ``"dask"``) and ``worker`` (host:pid).
    """
    for c in controllers:
        check_controller(c)
    names = scenarios or [sc.name for sc in case.scenarios]
    for nm in names:
        case.scenario(nm)                                   # unknown names: DataError now
    jobs = [(nm, c, with_cct) for nm in names for c in controllers]
    b = run_batch(_compare_job, case, jobs, workers=workers, progress=progress,
                  scheduler=scheduler, warm_up=(warm_up, tuple(controllers)))
    res = b.results
    return Comparison([dict(r, backend=b.backend, worker=w) for (r, _), w in zip(res, b.placed)], {(r["scenario"], r["controller"]): th for r, th in res},
                      tuple(controllers), tuple(names))
