"""Certificate files: the LMI's solution written as exact rational strings with the case
file's sha256 and a content digest, for the stand-alone checkers (``proofcheck.py`` for the
per-channel LMI, ``lumpedcheck.py`` for the lumped one)."""

from __future__ import annotations

import json
import os
from fractions import Fraction
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from ..data.load import builtin_case_path
from ..data.types import Case
from ..errors import DataError
from ..outputs import check_output_file
from .compositional import LUMPED_VERSION
from .lmi import LMI_VERSION
from .proofcheck import payload_digest


def _version() -> str:
    try:
        return version("symdfl")
    except PackageNotFoundError:
        return "unknown"


def _q(x: float) -> str:
    f = Fraction(float(x))
    return str(f)


def write_certificate(case: Case, source: str, K, P, tau, chans, alpha: float, out: Path,
                      case_file: Path | None) -> Path:
    """A certificate JSON: every number an exact rational string; a content digest.

    Parameters
    ----------
    case : Case
        The case certified.
    source : str
        The gains' label (:func:`symdfl.control.controllers.resolve_gains`).
    K : ndarray
        The gains.
    P, tau : ndarray
        The LMI's solution.
    chans : list of Channel
        The channels, in the order of tau.
    alpha : float
        The bound factor certified.
    out : Path
        The certificate file.
    case_file : Path or None
        The case file it names (default the case's own).

    Returns
    -------
    Path
    """
    out, common = _common(case, source, K, alpha, out, case_file)
    n = case.n
    Pq = P.copy()
    if not np.allclose(Pq, Pq.T):
        raise DataError("certificate: P is not symmetric")
    Pq = (Pq + Pq.T) / 2
    block = all(abs(Pq[r, s]) == 0 for r in range(3 * n) for s in range(3 * n) if r // 3 != s // 3)
    names = list(case.machine_names)
    cert = {
        "format": "symdfl-certificate", "lmi_version": LMI_VERSION,
        "claim_short": (f"V = x'Px decreases for case {case.name}, gains {Path(source).name}, "
                        f"bounds x {alpha:g}"),
        "claim": (f"For the uncertain interconnected model (16) of case {case.name!r} with the "
                  f"uncertainty and interconnection bounds of its [design] section scaled by "
                  f"alpha = {alpha:g}, and v_i = -K_i x_i, V(x) = x'Px "
                  f"({'block diagonal: sum_i x_i P_i x_i' if block else 'full P'}) decreases "
                  f"along every trajectory admitted by (17)-(20) and the Assumption (S-procedure "
                  f"with the listed multipliers; M < 0 and P > 0 exactly)."),
        **common,
        "structure": "block-diagonal" if block else "full",
        "P": [[_q(Pq[r, s]) for s in range(3 * n)] for r in range(3 * n)],
        "multipliers": [{"channel": ch.label(names), "tau": _q(t)} for ch, t in zip(chans, tau, strict=True)],
        "symdfl_version": _version(),
    }
    return _write(cert, out)


def write_lumped_certificate(case: Case, source: str, K, P, tau, alpha: float, out: Path,
                             case_file: Path | None) -> Path:
    """A certificate of the lumped whole-system LMI (:mod:`.compositional`, version
    :data:`~symdfl.certification.compositional.LUMPED_VERSION`): per machine its 3 x 3 block
    of P and its three multipliers (τ_u, τ_f, τ_s), exact rational strings; a content digest.

    Parameters
    ----------
    case : Case
        The case certified.
    source : str
        The gains' label.
    K : ndarray
        The gains.
    P : ndarray
        (n, 3, 3) blocks.
    tau : ndarray
        (n, 3) multipliers.
    alpha : float
        The bound factor certified.
    out : Path
        The certificate file.
    case_file : Path or None
        The case file it names (default the case's own).

    Returns
    -------
    Path
    """
    out, common = _common(case, source, K, alpha, out, case_file)
    Ps = [(b + b.T) / 2 for b in np.asarray(P, dtype=float)]
    cert = {
        "format": "symdfl-certificate", "lmi_version": LUMPED_VERSION,
        "claim_short": (f"V = sum x_i'P_i x_i decreases for case {case.name}, gains "
                        f"{Path(source).name}, bounds x {alpha:g} (lumped channels)"),
        "claim": (f"For the uncertain interconnected model (16) of case {case.name!r} with the "
                  f"bounds of its [design] section scaled by alpha = {alpha:g}, and v_i = -K_i x_i, "
                  f"V(x) = sum_i x_i'P_i x_i decreases along every trajectory admitted by (17)-(20) "
                  f"and the Assumption, each machine's flux and speed channels lumped into one "
                  f"input each (Cauchy-Schwarz; S-procedure with the listed multipliers)."),
        **common,
        "structure": "block-diagonal",
        "blocks": [{"machine": nm, "P": [[_q(b[r, c]) for c in range(3)] for r in range(3)],
                    "tau": [_q(t) for t in row]}
                   for nm, b, row in zip(case.machine_names, Ps, np.asarray(tau), strict=True)],
        "symdfl_version": _version(),
    }
    return _write(cert, out)


def _common(case: Case, source: str, K, alpha: float, out: Path, case_file):
    """(the checked output path, the fields every certificate has: case, gains, alpha)."""
    out = check_output_file(out, "certificate")
    if case_file is None:
        case_file = builtin_case_path(case.name) if case.source.startswith("<built-in ") else Path(case.source)
    rel = os.path.relpath(Path(case_file).resolve(), out.parent.resolve())
    K_out = ([[repr(float(k)) for k in row] for row in K] if source == "paper"
             else [[_q(k) for k in row] for row in K])
    return out, {
        "case": {"name": case.name, "file": rel, "sha256": case.sha256},
        "gains": {"source": "paper" if source == "paper" else
                  ("designed" if source == "designed" else Path(source).name), "K": K_out,
                  "machines": list(case.machine_names)},
        "alpha": str(Fraction(repr(alpha)))}


def _write(cert: dict, out: Path) -> Path:
    cert["digest"] = payload_digest(cert)
    out.write_text(json.dumps(cert, indent=1) + "\n")
    return out
