"""Critical clearing time: the longest fault duration that stays stable, by bisection.

The fault duration is ``t_open - t_fault``; moving ``t_open`` moves ``t_reclose`` with it
(the line stays open as long as in the scenario).  Each trial is a compiled simulation
(``symdfl.sim.simulate``) to the scenario's ``t_end`` (or at least ``t_open + 3 s``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..data.types import Case
from ..control.controllers import KIND, check_controller
from ..errors import DataError
from ..grid.stages import prepare
from ..numerics import bisect_boundary
from ..parallel import run_batch
from ..sim.integrators import integrator
from ..sim.simulate import simulate

#: Bisection tolerance (s) and the search range of the fault duration (s).
CCT_TOL = 1e-3
D_MIN = 1e-3
D_MAX = 1.0


def with_duration(scenario, d: float):
    """The scenario with fault duration d (s); the reclose interval is kept.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    d : float
        The fault duration t_open - t_fault (s).

    Returns
    -------
    Scenario
        ``t_end`` is at least 3 s after the last event.
    """
    f = scenario.fault
    t_open = f.t_fault + d
    t_reclose = None if f.t_reclose is None else t_open + (f.t_reclose - f.t_open)
    t_end = max(scenario.t_end, (t_reclose or t_open) + 3.0)
    return replace(scenario, fault=replace(f, t_open=t_open, t_reclose=t_reclose), t_end=t_end)


def _stable(case: Case, scenario, controller: str, K, Td0_scale=1.0) -> bool:
    prep = prepare(case, scenario)
    return simulate(case, scenario.name, controller, K=K, prepared=prep,
                    Td0_scale=Td0_scale).stable


def critical_clearing_time(case: Case, scenario: str, controller: str, *, K=None,
                           d_max: float = D_MAX, tol: float = CCT_TOL, Td0_scale=1.0,
                           bracket: bool = False) -> dict:
    """The critical clearing time of one scenario and controller, by bisection of the fault
    duration t_open - t_fault between :data:`D_MIN` and ``d_max`` to ``tol``.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario's name.
    controller : str
        One of :data:`symdfl.control.controllers.CONTROLLERS`.
    K : ndarray, optional
        Gains replacing the controller's own.
    d_max : float
        The longest duration tried (s).
    tol : float
        The bisection's resolution (s).
    Td0_scale : float or ndarray
        The plant's T'd0 scaled by this (per machine; the law keeps the nominal T'd0).
    bracket : bool
        Also return ``bracket_s``: the (stable, unstable) durations the bisection ended with
        (None for an end that was not found).

    Returns
    -------
    dict
        ``{"scenario", "controller", "cct_s", "stable_at_scenario", "note"}``; ``cct_s`` is None
        when the fault is survived for every duration up to ``d_max`` (the CCT is beyond the
        search range) or not even for ``D_MIN`` (no clearing time in range).
    """
    check_controller(controller)
    if not (0 < tol < d_max):
        raise DataError(f"cct: need 0 < tol < d_max, got tol = {tol}, d_max = {d_max}")
    sc = case.scenario(scenario)
    at_scenario = _stable(case, sc, controller, K, Td0_scale)

    def ok(d):
        return _stable(case, with_duration(sc, d), controller, K, Td0_scale)

    out = {"scenario": scenario, "controller": controller, "stable_at_scenario": at_scenario,
           "cct_s": None, "note": ""}
    if ok(d_max):
        out["note"] = f"stable for every fault duration up to {d_max:g} s (CCT beyond the range)"
        return out | ({"bracket_s": (d_max, None)} if bracket else {})
    if not ok(D_MIN):
        out["note"] = f"unstable even for a {D_MIN * 1e3:g} ms fault (no clearing time in range)"
        return out | ({"bracket_s": (None, D_MIN)} if bracket else {})
    lo, hi = bisect_boundary(ok, D_MIN, d_max, tol=tol)
    out["cct_s"] = float(np.floor(lo / tol) * tol)
    out["note"] = f"bisection to {tol * 1e3:g} ms: stable at {lo:.4f} s, unstable at {hi:.4f} s"
    if bracket:
        out["bracket_s"] = (lo, hi)
    return out


def _cct_job(case: Case, job: tuple[str, str]) -> dict:
    return critical_clearing_time(case, *job)


def warm_up(case: Case, controllers) -> None:
    """Build or load the compiled code ``controllers`` need for ``case`` (once per worker).

    Parameters
    ----------
    case : Case
        The case (its machine count).
    controllers : sequence of str
        The controllers.
    """
    for kind in sorted({KIND[c] for c in controllers}):
        integrator(case.n, kind)


def batch(case: Case, controllers: list[str], *, workers: int | None = None,
          scenarios: list[str] | None = None, progress=None,
          scheduler: str | None = None) -> list[dict]:
    """CCT of every scenario with every controller, on all cores.

    Parameters
    ----------
    case : Case
        The case (sent to the workers).
    controllers : list of str
        The controllers.
    workers : int, optional
        Worker processes (default one per core).
    scenarios : list of str, optional
        A subset of the scenarios (default all).
    progress : callable, optional
        ``progress(done, total, row)`` after each row.
    scheduler : str, optional
        A Dask scheduler's address: run on its workers (``symdfl[dask]``).

    Returns
    -------
    list of dict
        One row per (scenario, controller), scenario-major (:func:`critical_clearing_time`),
        each with ``backend`` (``"local"`` or ``"dask"``) and ``worker`` (host:pid).
    """
    for c in controllers:
        check_controller(c)
    names = scenarios or [sc.name for sc in case.scenarios]
    for nm in names:
        case.scenario(nm)
    jobs = [(nm, c) for nm in names for c in controllers]
    b = run_batch(_cct_job, case, jobs, workers=workers, progress=progress, scheduler=scheduler,
                  warm_up=(warm_up, tuple(controllers)))
    return [dict(r, backend=b.backend, worker=w) for r, w in zip(b.results, b.placed)]
