r"""Certified critical clearing times against simulated ones (issue 15): the largest T such
that the plant survives *every* fault duration in [0, T], proved, beside the bisected CCT.

Two methods, chosen by the case:

* **one classical machine against an infinite bus, no control** (the known answer): the
  fault-on enclosure inside the post-fault energy region (:mod:`symdfl.certification.smib`);
  the proof is re-verified at once by the independent checker
  (:mod:`symdfl.certification.cctcheck`) and the number reported is the checker's.
* **a DFL controller** (robust, paper, or gains): the fault-on, open-line and reclosed stages
  enclosed into the certified quadratic terminal region
  (:func:`symdfl.certification.clearing.certify_fault`) for consecutive pieces
  [d, d + w] of durations from d = ``D_START`` (w doubled after a proof, quartered after a
  failure), while a wall-time budget lasts.  Measured on case 1 with the printed gains: near
  d = 0 a piece of 1e-4 s is proved in ~10 s and one of 1e-3 s is not (its enclosure is lost in
  the open-line stage); near d = 0.15 s a piece of 1e-5 s takes ~54 s.  So a budget of minutes
  covers a few milliseconds of durations, and the certified CCT is a few ms against a
  simulated 0.25 s — reported as such, with the range covered and why it stopped.

Beside either, the **fast estimate**: the last time of the (simulated) fault-on trajectory that
lies in the final network's terminal region {V ≤ c}, with no reachability — what a quadratic
V alone would give.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..certification.cctcheck import CctRejected, check_cct_data
from ..certification.clearing import certify_fault
from ..certification.dflcheck import check_dfl_data
from ..certification.dflplant import not_covered
from ..certification.dflproof import dfl_proof, exact_cct
from ..certification.smib import covered as smib_covered, smib_proof
from ..certification.terminal import terminal_region
from ..control.controllers import KIND, applicable_controllers, check_controller, controller_gains
from ..data.load import case_file
from ..data.types import Case
from ..errors import DataError, SolverError
from ..grid.stages import prepare
from ..options import DEFAULT_OPTIONS
from ..parallel import run_batch
from ..sim.simulate import simulate
from .cct import critical_clearing_time, with_duration

#: The shortest duration of the DFL method's first piece (s): the proof needs a fault.
D_START = 1e-6
#: The narrowest and widest piece of durations the DFL method tries (s).
PIECE_MIN_S, PIECE_MAX_S = 1e-6, 0.01
#: The validated integrator's default step (s), both methods.
DEFAULT_H = 1e-4
#: The DFL method's default wall-time budget (s).
DEFAULT_BUDGET_S = 120.0
#: The fast estimate's window of fault durations (s) and its simulator settings (RK4 steps of
#: 20 µs, so the estimate resolves durations far below the certified CCT's 1 ms).
FAST_WINDOW_S = 0.3
FAST_OPTIONS = replace(DEFAULT_OPTIONS, h_max=2e-5)
#: The longest budget a single certified CCT may take (s).
MAX_BUDGET_S = 86_400.0
#: The DFL tube's longest step across a limiter switching, how often its set is checkpointed
#: (and tested against the terminal region), and the radius of the operating point's ball.
H_SWITCH, CHECK_EVERY, R0 = 5e-6, 0.01, 1e-9
#: Each piece is this fraction wider than its step: consecutive pieces overlap (no ulp gaps).
PIECE_OVERLAP = 1e-9


def fast_estimate(case: Case, scenario: str, controller: str, region, *, K=None) -> float | None:
    """The last fault duration whose simulated fault-on state lies in ``region`` (s, to RK4's
    20 µs steps, within :data:`FAST_WINDOW_S`; None when there is no region or the operating
    point is outside it).

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        The controller.
    region : TerminalRegion
        A terminal region of the scenario's final network.
    K : ndarray, optional
        Gains replacing the controller's own.
    """
    if region.c <= 0:
        return None
    sc = with_duration(case.scenario(scenario), FAST_WINDOW_S)
    t_f = sc.fault.t_fault
    tr = simulate(case, scenario, controller, K=K, t_end=t_f + FAST_WINDOW_S,
                  prepared=prepare(case, sc), method="rk4", options=FAST_OPTIONS)
    on = tr.t >= t_f - 1e-12
    dx = np.column_stack([tr.delta, tr.omega, tr.Eq_p])[on] - region.x_star
    inside = np.einsum("ij,jk,ik->i", dx, region.P, dx) <= region.c
    if not inside.size or not inside[0]:
        return None
    k = inside.size if inside.all() else int(np.argmin(inside))
    return float(tr.t[on][k - 1] - t_f)


def _smib(case: Case, scenario: str, h: float, proof_path) -> dict:
    proof = smib_proof(case, scenario, h=h)
    try:
        proved = check_cct_data(proof, case_file(case))
    except CctRejected as exc:
        raise SolverError(f"certified CCT: the independent checker rejected the proof just made "
                          f"({exc})") from None
    if proof_path is not None:
        Path(proof_path).write_text(json.dumps(proof, allow_nan=False) + "\n")
    t = proof["terminal"]
    return {"certified_cct_s": proved["certified_cct_s"], "method": "energy",
            "proved_range_s": [0.0, float(proved["durations_s"])],
            "terminal": {"c": t["W_c"], "P_eig": None, "structure": "energy (W < W_c)"},
            "boxes": len(proof["steps"]), "checked": True, "fast_estimate_s": None,
            "reason": proof["claim"]["reason"], "covered_s": float(proved["durations_s"])}


def _region(case: Case, scenario: str, controller: str, K, e: float = 0.0,
            structure: str = "full"):
    """(terminal region, fast estimate) of a DFL controller on the scenario's final network."""
    region = terminal_region(case, scenario, controller, K=K, Td0_uncertainty=e,
                             structure=structure)
    return region, fast_estimate(case, scenario, controller, region, K=K)


def _dfl(case: Case, scenario: str, controller: str, K, e: float, budget_s: float,
         piece_s: float, h: float, structure: str, pieces: int, scheduler, proof_path=None) -> dict:
    region, fast = _region(case, scenario, controller, K, e, structure)
    out = {"method": "tube", "terminal": {"c": region.c, "P_eig": [float(v) for v in region.P_eig],
                                           "structure": region.structure},
           "boxes": 0, "checked": False, "covered_s": 0.0, "fast_estimate_s": fast}
    if region.c <= 0:
        return out | {"certified_cct_s": 0.0, "proved_range_s": None,
                      "reason": f"no terminal region: {region.reason}"}
    t0, d, w, reason = time.perf_counter(), D_START, piece_s, f"the {budget_s:g} s budget ran out"
    spec = (scenario, controller, K, e, h, region)
    done_pieces = []
    while time.perf_counter() - t0 < budget_s:
        # `pieces` consecutive pieces at once (local processes or a Dask cluster); each one a
        # hair wider than w, so that the next one's float start leaves no gap
        items = [(spec, d + k * w, w * (1 + PIECE_OVERLAP)) for k in range(pieces)]
        results = run_batch(_piece, case, items, workers=pieces, scheduler=scheduler).results
        out["boxes"] += sum(r[1] for r in results)
        proved = next((k for k, r in enumerate(results) if not r[0]), len(results))
        done_pieces += [(it[1], it[2], r[3]) for it, r in zip(items[:proved], results[:proved])]
        d += proved * w
        if proved == len(results):        # the next pieces twice as wide, up to PIECE_MAX_S
            w = min(2 * w, PIECE_MAX_S)
        elif w / 4 >= PIECE_MIN_S:        # narrower pieces from the first one not proved
            w /= 4
        else:
            reason = f"durations [{d:.6g}, {d + w:.6g}] s not proved: {results[proved][2]}"
            break
    covered = d - D_START
    done = (f"every duration in [{D_START:g}, {d:.6g}] s proved" if covered > 0 else
            "no range of durations proved")
    cct, _ = exact_cct(D_START, [(p[0], p[1]) for p in done_pieces])
    out |= {"certified_cct_s": cct, "covered_s": covered,
            "proved_range_s": [D_START, d] if covered > 0 else None,
            "reason": (f"{done} (pieces from {piece_s:g} s, {pieces} at a time, doubled after a "
                       f"proof, quartered after a failure); {reason}")}
    if proof_path is not None:
        out = _write_dfl_proof(case, scenario, controller, K, region, h, done_pieces, out,
                               proof_path)
    return out


def _write_dfl_proof(case: Case, scenario: str, controller: str, K, region, h: float,
                     done: list, out: dict, proof_path) -> dict:
    """Write the proof of the pieces proved, re-verify it with the independent checker and
    report the checker's number (or say that nothing was proved, and write nothing)."""
    if not done:
        return out | {"reason": out["reason"] + "; no proof file written: nothing was proved"}
    method = {"h": h, "h_switch": H_SWITCH, "check_every": CHECK_EVERY, "r0": R0,
              "d_start": D_START}
    Kf = controller_gains(case, controller) if K is None else np.asarray(K, float)
    proof = dfl_proof(case, scenario, controller, Kf, region, np.array(done[0][2][1]), method,
                      [(d, w, cps) for d, w, (cps, _) in done], out["reason"])
    try:
        proved = check_dfl_data(proof, case_file(case))
    except CctRejected as exc:
        raise SolverError(f"certified CCT: the independent checker rejected the proof just made "
                          f"({exc})") from None
    Path(proof_path).write_text(json.dumps(proof, allow_nan=False) + "\n")
    return out | {"certified_cct_s": proved["certified_cct_s"], "checked": True}


def _piece(case: Case, item: tuple) -> tuple:
    """(proved, steps, reason, (checkpoints, x0)) of one piece of durations (a worker's job)."""
    (scenario, controller, K, e, h, region), d, w = item
    res = certify_fault(case, scenario, controller, d, width=w, K=K, region=region, h=h,
                        h_switch=H_SWITCH, check_every=CHECK_EVERY, r0=R0, Td0_uncertainty=e)
    return res.certified, res.steps, res.reason, (res.checkpoints, res.x0)


def _check_arguments(structure: str, pieces, **positive) -> None:
    if structure not in ("full", "block-diagonal"):
        raise DataError(f"structure: 'full' or 'block-diagonal', got {structure!r}")
    if not (isinstance(pieces, int) and not isinstance(pieces, bool) and 1 <= pieces <= 4096):
        raise DataError(f"pieces: a whole number in [1, 4096], got {pieces!r}")
    limits = {"budget_s": MAX_BUDGET_S, "piece_s": 1.0, "h": 0.01}
    for name, v in positive.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= limits[name]):
            raise DataError(f"{name}: a positive number up to {limits[name]:g}, got {v!r}")


def _no_proof_file(proof_path, e: float, case: Case) -> None:      # what dflcheck can't check
    if proof_path is not None and e > 0:
        raise DataError("--out: the DFL proof files and their checker cover the nominal plant; "
                        "with --robust (every T'd0 in the case's box) no proof file is written")
    if why := proof_path is not None and (not_covered(case) or case_file(case) is None and
                                          "not read from a file; a proof names its case file"):
        raise DataError(f"--out: {case.source}: {why}; no proof file is written")


def _corner_ccts(case: Case, scenario: str, controller: str, K, e: float) -> dict:
    """The simulated CCT at every corner of the T'd0 box (keys: the scale factors)."""
    out = {}
    for sc in itertools.product((1 - e, 1 + e), repeat=case.n):
        out[",".join(f"{v:g}" for v in sc)] = critical_clearing_time(
            case, scenario, controller, K=K, Td0_scale=np.array(sc))["cct_s"]
    return out


def certified_cct(case: Case, scenario: str, controller: str, *, K=None, robust: bool = False,
                  budget_s: float = DEFAULT_BUDGET_S, piece_s: float = 1e-4, h: float = DEFAULT_H,
                  structure: str = "full", pieces: int = 1, scheduler: str | None = None,
                  proof_path=None) -> dict:
    """The certified CCT of one scenario and controller beside the simulated one (module
    docstring).

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        ``none`` for a classical machine against an infinite bus, else a DFL controller.
    K : ndarray, optional
        Gains replacing the controller's own.
    robust : bool
        Prove it for every plant with T'd0 in [1 − e, 1 + e] x nominal (e the case's
        ``Td0_uncertainty``); a classical machine has no T'd0, so its proof holds as it is.
    budget_s : float
        Wall-time budget of the DFL method (s).
    piece_s : float
        The DFL method's piece of durations (s).
    h : float
        The validated integrator's step (s).
    structure : {"full", "block-diagonal"}
        The DFL terminal region's P (:func:`symdfl.certification.terminal.terminal_region`).
    pieces : int
        The DFL method's pieces proved at once (consecutive ranges, one per worker process, or
        on the Dask cluster of ``scheduler``); 1 runs them in this process.
    scheduler : str, optional
        A Dask scheduler's address for the pieces (``symdfl[dask]``).
    proof_path : str or Path, optional
        Write the proof there, re-verified by its independent checker (DFL: not ``robust``).

    Returns
    -------
    dict
        ``scenario``, ``controller``, ``certified_cct_s``, ``simulated_cct_s``, ``ratio``,
        ``terminal`` {``c``, ``P_eig``, ``structure``}, ``boxes``, ``wall_time_s``, and
        ``method``, ``checked``, ``covered_s``, ``proved_range_s``, ``simulated_unstable_s`` (the
        shortest duration the bisection found unstable: a sound certified CCT is below it; the
        simulated CCT is its stable end floored to 1 ms, so a tight certified CCT can exceed
        that by up to 1 ms), ``fast_estimate_s``, ``robust``, ``reason``; with ``robust`` (DFL)
        also ``simulated_corners_s``, the simulated CCT at each T'd0 corner.
    """
    check_controller(controller)
    case.scenario(scenario)
    _check_arguments(structure, pieces, budget_s=budget_s, piece_s=piece_s, h=h)
    t0, e = time.perf_counter(), 0.0
    why = smib_covered(case, controller)
    if not why:
        res = _smib(case, scenario, h, proof_path)
        if robust:
            res["reason"] += ("; --robust: a classical machine has no T'd0, so this proof holds "
                              "for the whole T'd0 set")
    elif KIND.get(controller) == "dfl":
        e = case.design.Td0_uncertainty if robust and case.design is not None else 0.0
        _no_proof_file(proof_path, e, case)
        res = _dfl(case, scenario, controller, K, e, budget_s, piece_s, h, structure, pieces,
                   scheduler, proof_path)
    else:
        raise DataError(f"controller: a certified CCT is proved for the DFL controllers (robust, "
                        f"paper, or gains) or, for one classical machine against an infinite "
                        f"bus, 'none' ({why}); not {controller!r}")
    sim_res = critical_clearing_time(case, scenario, controller, K=K, bracket=True)
    sim, cert = sim_res["cct_s"], res["certified_cct_s"]
    corners = (_corner_ccts(case, scenario, controller, K, e)
               if robust and res["method"] == "tube" and e > 0 else {})
    return {"scenario": scenario, "controller": controller, "certified_cct_s": cert,
            "simulated_cct_s": sim, "ratio": cert / sim if sim else None,
            **{k: res[k] for k in ("terminal", "boxes")},
            "wall_time_s": time.perf_counter() - t0, "method": res["method"],
            "checked": res["checked"], "covered_s": res["covered_s"],
            "fast_estimate_s": res["fast_estimate_s"], "robust": bool(robust),
            "proved_range_s": res.get("proved_range_s"),
            "simulated_unstable_s": (sim_res.get("bracket_s") or (None, None))[1],
            **({"simulated_corners_s": corners} if corners else {}),
            "reason": res["reason"]}


def region_row(case: Case, scenario: str, controller: str, *, K=None) -> dict:
    """What the main job reports for one scenario and controller without the (costly) tube:
    the energy method's certified CCT where it applies, else the terminal region and the fast
    estimate.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        ``none`` (one classical machine against an infinite bus) or a DFL controller.
    K : ndarray, optional
        Gains replacing the controller's own.

    Returns
    -------
    dict
        ``scenario``, ``controller``, ``certified_cct_s`` (None where the tube was not run),
        ``method``, ``c``, ``delta_half_width_rad`` (the region's largest half-width in an angle),
        ``fast_estimate_s``, ``reason``.
    """
    if not smib_covered(case, controller):
        res = _smib(case, scenario, DEFAULT_H, None)
        return {"scenario": scenario, "controller": controller,
                "certified_cct_s": res["certified_cct_s"], "method": "energy",
                "c": res["terminal"]["c"], "delta_half_width_rad": None, "fast_estimate_s": None,
                "reason": res["reason"]}
    region, fast = _region(case, scenario, controller, K)
    hw = float(np.max(region.half_widths[:case.n])) if region.c > 0 else None
    return {"scenario": scenario, "controller": controller, "certified_cct_s": None,
            "method": "tube (not run here)", "c": region.c, "delta_half_width_rad": hw,
            "fast_estimate_s": fast, "reason": region.reason}


def certifiable(case: Case, controller: str) -> str:
    """Why no certified CCT is attempted for ``controller`` on ``case``, or "" when it is.

    Parameters
    ----------
    case : Case
        The case.
    controller : str
        The controller.
    """
    if controller not in applicable_controllers(case):
        return "not applicable to this case (symdfl.applicable_controllers)"
    if KIND.get(controller) == "dfl":
        if case.classical_names:
            return (f"the DFL tube needs every machine flux-decay ({', '.join(case.classical_names)} "
                    f"classical)")
        return ""
    if controller == "none" and not smib_covered(case, "none"):
        return ""
    return ("a certified CCT is proved for the DFL controllers (robust, paper) or, for one "
            "classical machine against an infinite bus, 'none'")


def _job(case: Case, job: tuple) -> dict:
    scenario, controller, kw = job
    return certified_cct(case, scenario, controller, **dict(kw))


def certified_batch(case: Case, controllers: list[str], *, workers: int | None = None,
                    progress=None, scheduler: str | None = None, **kw) -> list[dict]:
    """:func:`certified_cct` of every scenario with every controller, on every core.

    Parameters
    ----------
    case : Case
        The case.
    controllers : list of str
        The controllers.
    workers : int, optional
        Worker processes (default one per core).
    progress : callable, optional
        ``progress(done, total, row)`` after each row.
    scheduler : str, optional
        A Dask scheduler's address: run on its workers (``symdfl[dask]``).
    **kw
        Passed to :func:`certified_cct` (not ``proof_path``).
    """
    jobs = [(sc.name, c, tuple(sorted(kw.items()))) for sc in case.scenarios for c in controllers]
    for c in controllers:
        check_controller(c)
    return run_batch(_job, case, jobs, workers=workers, progress=progress,
                     scheduler=scheduler).results
