"""The main job, ``symdfl run``: the whole pipeline on one case, stage by stage.

Each stage function computes one part and returns a frozen dataclass; the renderers of
:mod:`symdfl.report.render` turn them into the sections of ``report.md``.  Nothing here is
specific to one case: what a source publication prints (angles, claims about its figures)
is data of the case file's ``[paper]`` section.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis.audit import AuditResult, default_points, run_audit
from ..analysis.certified import certifiable, region_row
from ..analysis.compare import Comparison, compare
from ..analysis.hypotheses import audit_assumptions
from ..certification.certify import CertifyResult, certify
from ..certification.proofcheck import Rejected, verdict_text, verify
from ..data.types import Case
from ..control.controllers import KIND, applicable_controllers
from ..control.robust import DesignResult, design_case, with_design_v
from ..grid.powerflow import OperatingPoint, solve_power_flow
from ..errors import DataError, SolverError
from ..outputs import make_output_dir
from ..parallel import parallel_map
from ..sim.simulate import simulate
from . import render
from .audit_report import write_report
from .certified_report import certified_section
from .compare_report import progress_line, write_outputs
from .plots import plot_trajectory

#: The full-P alpha* search (a dozen SDPs with a dense 3n x 3n P) is run up to this many
#: machines; on the 39-bus case (n = 9) it took about 10 minutes and Clarabel could not settle
#: it beyond alpha = 1.675 (the block-diagonal search reached 4.77).
FULL_P_ALPHA_MAX_N = 4
#: The most scenario x controller pairs whose terminal regions the main job computes (about
#: 0.1 s each at n = 2, 1 s at n = 9).
CERTIFIED_MAX_ROWS = 24


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass(frozen=True)
class OperatingPoints:
    """The solved operating points (in case order)."""

    points: tuple[OperatingPoint, ...]


@dataclass(frozen=True)
class Design:
    """The robust design at the case's choices and, if the case states them, at the source's."""

    variants: tuple[tuple[str, DesignResult], ...]

    @property
    def result(self) -> DesignResult:
        """The design at the case's choices."""
        return self.variants[0][1]


@dataclass(frozen=True)
class Certification:
    """Per gains: the result and the checker's verdict on its certificate; the hypotheses'
    audit of the designed gains."""

    results: tuple[tuple[str, CertifyResult, str], ...]
    hypotheses: tuple[dict, ...]
    full_P_searched: bool


@dataclass(frozen=True)
class Simulations:
    """Every scenario with every controller: (scenario, controller, summary, figure)."""

    runs: tuple[tuple[str, str, dict, str], ...]
    controllers: tuple[str, ...]


@dataclass(frozen=True)
class PaperClaims:
    """Each ``[paper]`` claim with what symdfl measures: (claim, stable, reason, t_last,
    peak delta per machine (deg), settling per machine); ``skipped`` the claims whose scenario
    is not in the run (``symdfl run --scenarios``)."""

    rows: tuple[tuple, ...]
    skipped: tuple = ()


def stage_operating_points(case: Case) -> OperatingPoints:
    """Solve every operating point's power flow.

    Parameters
    ----------
    case : Case
        The case.

    Returns
    -------
    OperatingPoints
    """
    return OperatingPoints(tuple(solve_power_flow(case, spec) for spec in case.operating_points))


def stage_design(case: Case) -> Design:
    """The robust design at the case's choices (and at the source's ``paper_v``).

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.

    Returns
    -------
    Design
    """
    variants = [("case's choices", case)]
    if case.design.paper_v is not None:
        variants.append((f"source's choice v = {case.design.paper_v:g}",
                         with_design_v(case, case.design.paper_v)))
    return Design(tuple((label, design_case(c)) for label, c in variants))


def _verdict(path: str | None) -> str:
    if not path:
        return "-"
    try:
        return f"VALID: {verdict_text(verify(path))}"
    except Rejected as exc:
        return f"REJECTED: {exc}"


def stage_certification(case: Case, out: Path, solved: bool) -> Certification:
    """Certify the designed (when solvable) and the printed gains, write and re-check their
    certificates, and audit the designed gains' hypotheses.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    out : Path
        Where the certificates go.
    solved : bool
        Whether the robust design has a solution.

    Returns
    -------
    Certification
    """
    results, hyp = [], ()
    full = case.n <= FULL_P_ALPHA_MAX_N
    for gains in (["designed"] if solved else []) + (["paper"] if case.paper_gains else []):
        r = certify(case, gains, full_P=full, out=out / f"certificate_{gains}.json")
        if gains == "designed":
            hyp = tuple(audit_assumptions(case, r.K))
            r.assumptions = list(hyp)
        results.append((gains, r, _verdict(r.certificate)))
    return Certification(tuple(results), hyp, full)


def stage_simulations(case: Case, controllers: list[str], K_robust, out: Path) -> Simulations:
    """Simulate every scenario with every controller and plot each run, one run and its figure
    per job on local worker processes (a figure costs ~100 x its 5 s run).

    Parameters
    ----------
    case : Case
        The case.
    controllers : list of str
        The controllers.
    K_robust : ndarray or None
        The designed gains (for ``robust``).
    out : Path
        The report directory (figures go to ``out/figures``).

    Returns
    -------
    Simulations
    """
    jobs = [(sc.name, ctl, K_robust if ctl == "robust" else None,
             out / "figures" / f"{sc.name}_{ctl}.png")
            for sc in case.scenarios for ctl in controllers]

    def progress(k: int, total: int, res) -> None:
        if k % len(controllers) == 0:
            j = k // len(controllers)
            _progress(f"      {j}/{len(case.scenarios)} {res[0]}")
    runs = parallel_map(_simulated_and_plotted, case, jobs, progress=progress)
    return Simulations(tuple(runs), tuple(controllers))


def _simulated_and_plotted(case: Case, job) -> tuple:
    """(scenario, controller, summary, figure's file name) of one run (a worker's job)."""
    sc, ctl, K, path = job
    tr = simulate(case, sc, ctl, K=K)
    return sc, ctl, tr.summary(case), plot_trajectory(tr, path).name


def stage_paper_claims(case: Case) -> PaperClaims:
    """Run each claim of the case's ``[paper]`` section whose scenario the case holds (a
    ``symdfl run --scenarios`` subset skips the others, and the report says which).

    Parameters
    ----------
    case : Case
        A case with a ``[paper]`` section.

    Returns
    -------
    PaperClaims
    """
    rows, names = [], {sc.name for sc in case.scenarios}
    skipped = tuple(cl for cl in case.paper.claims if cl.scenario not in names)
    for cl in (cl for cl in case.paper.claims if cl.scenario in names):
        tr = simulate(case, cl.scenario, cl.controller, t_end=cl.t_end)
        s = tr.summary(case)
        peak = np.degrees(tr.delta - tr.angle_ref).max(axis=0)
        rows.append((cl, tr.stable, tr.reason, float(tr.t[-1]), tuple(float(p) for p in peak),
                     tuple(s["settling_time_s"].values())))
    return PaperClaims(tuple(rows), skipped)


def stage_certified(case: Case, controllers: list[str], K_robust, cmp: Comparison) -> list[str]:
    """The certified-CCT section: per scenario and DFL controller (or 'none' for a classical
    machine against an infinite bus), up to :data:`CERTIFIED_MAX_ROWS` rows.

    Parameters
    ----------
    case : Case
        The case.
    controllers : list of str
        The controllers the job runs.
    K_robust : ndarray or None
        The designed gains.
    cmp : Comparison
        The comparison (its simulated CCTs).
    """
    ctls = [c for c in controllers if not certifiable(case, c)]
    jobs = [(sc.name, c) for sc in case.scenarios for c in ctls]
    skipped = ""
    if not ctls:
        why = sorted({certifiable(case, c) for c in controllers if KIND.get(c) == "dfl"})
        skipped = ("No controller here is covered by a certified CCT (the DFL laws, or 'none' for "
                   "one classical machine against an infinite bus)" + (f": {why[0]}." if why else "."))
    elif len(jobs) > CERTIFIED_MAX_ROWS:
        skipped = (f"Not computed by the main job for this case ({len(jobs)} scenario x controller "
                   f"pairs): `symdfl cct CASE --certified --all` computes them.")
        jobs = []
    rows = parallel_map(_region, case, [(sc, c, K_robust if c == "robust" else None)
                                        for sc, c in jobs])      # worker processes
    cct = {(r["scenario"], r["controller"]): r["cct_s"] for r in cmp.rows}
    return certified_section(rows, cct, skipped)


def _region(case: Case, job) -> dict:
    """One row of the certified-CCT section (a worker's job); a failure is a row saying why."""
    sc, c, K = job
    try:
        return region_row(case, sc, c, K=K)
    except (DataError, SolverError) as exc:
        return {"scenario": sc, "controller": c, "certified_cct_s": None,
                "method": f"failed: {exc}", "c": None, "delta_half_width_rad": None,
                "fast_estimate_s": None, "reason": str(exc)}


def _compare_progress(k: int, total: int, res) -> None:
    _progress(progress_line(k, total, res))


def run(case: Case, out: Path, *, audit_points: int | None = None, scheduler: str | None = None) -> Path:
    """Run everything and write ``out/report.md`` (figures, certificates and tables beside it).

    Parameters
    ----------
    case : Case
        The case.
    out : Path
        The report directory (created).
    audit_points : int, optional
        Sampled points per identity in the derivation audit (default
        :func:`symdfl.analysis.audit.default_points`).
    scheduler : str, optional
        A Dask scheduler's address: the comparison runs on its workers (the audit, the runs
        with their figures and the certified-CCT rows on local processes).

    Returns
    -------
    Path
        The report.
    """
    out = make_output_dir(out, "report directory")
    (out / "figures").mkdir(exist_ok=True)
    t0 = time.perf_counter()
    _progress("[1/5] operating points")
    rep = render.header(case) + render.operating_points(case, stage_operating_points(case))
    audit_points = default_points(case.n) if audit_points is None else audit_points
    _progress(f"[2/5] derivation audit ({audit_points} points per identity)")
    audit: AuditResult = run_audit(case, points=audit_points)
    write_report(audit, out)
    rep += render.audit(audit)
    controllers = applicable_controllers(case)
    K_robust = None
    if case.design is not None:
        _progress("[3/5] robust design")
        design = stage_design(case)
        rep += render.design(case, design)
        if design.result.solved:
            K_robust = design.result.K
        else:
            controllers.remove("robust")
        _progress("[4/5] LMI certification (designed and printed gains)")
        rep += render.certification(stage_certification(case, out, design.result.solved),
                                    FULL_P_ALPHA_MAX_N)
    _progress(f"[5/5] simulations: {len(case.scenarios)} scenarios x {len(controllers)} controllers")
    sims = stage_simulations(case, controllers, K_robust, out)
    rep += render.simulations(case, sims)
    _progress("      comparison with critical clearing times ("
              + (f"Dask scheduler {scheduler})" if scheduler else "local processes)"))
    cmp: Comparison = compare(case, controllers, progress=_compare_progress, scheduler=scheduler)
    write_outputs(case, cmp, out)
    rep += render.clearing_times(case, cmp) + render.conventional(cmp)
    _progress("      certified clearing times (terminal regions, fast estimates)")
    rep += stage_certified(case, controllers, K_robust, cmp)
    if case.paper is not None and case.paper.claims:
        rep += render.paper_claims(case, stage_paper_claims(case))
    rep += ["", f"Wall time of the whole job: {time.perf_counter() - t0:.1f} s."]
    path = out / "report.md"
    path.write_text("\n".join(rep) + "\n")
    return path


__all__ = ["run", "stage_operating_points", "stage_design", "stage_certification",
           "stage_simulations", "stage_paper_claims", "stage_certified"]
