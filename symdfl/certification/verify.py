"""The checker as a library call: :func:`check_certificate` re-verifies a certificate with the
stand-alone checker (:mod:`.proofcheck`, standard library only) and raises from symdfl's
error hierarchy."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import CertificateError
from . import cctcheck, lumpedcheck
from .proofcheck import Rejected, check


def check_certificate(path: str | Path, *, case_path: str | Path | None = None) -> str:
    """Re-verify a certificate in exact rational arithmetic (no solver, no floating point).

    The checker rebuilds the LMI

    .. math::
        M = \\begin{bmatrix} A_{cl}^T P + P A_{cl} + \\sum_c \\tau_c N_c & \\alpha P G \\\\
        \\alpha G^T P & -\\mathrm{diag}(\\tau) \\end{bmatrix}

    from the case file alone and proves :math:`M \\prec 0`, :math:`P \\succ 0` by exact
    Gaussian elimination.

    Parameters
    ----------
    path : str or Path
        The certificate (JSON).
    case_path : str or Path, optional
        The case file (default: the one the certificate names, relative to it).

    Returns
    -------
    str
        The verdict line.

    Raises
    ------
    CertificateError
        The certificate is rejected (the message says which check failed).
    """
    try:
        fmt, version = _format(path)
        if fmt == cctcheck.FORMAT:
            proved = cctcheck.check_cct_proof(path, case_path=case_path)
            return f"{path}: VALID: {cctcheck.verdict_text(proved)}"
        if version == lumpedcheck.VERSION:
            return lumpedcheck.check(path, case_path=case_path)
        return check(path, case_path=case_path)
    except (Rejected, cctcheck.CctRejected) as exc:
        raise CertificateError(f"{path}: REJECTED: {exc}") from None


def _format(path) -> tuple:
    """The ``format`` and ``lmi_version`` fields of a JSON file (None when it has none or is
    not readable: the LMI checker then names the problem)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None, None
    return (d.get("format"), d.get("lmi_version")) if isinstance(d, dict) else (None, None)


def check_files(paths) -> int:
    """Check each proof or certificate named (LMI certificates and certified-CCT proofs); print
    one verdict line each; 0 when all are valid, else 1.

    Parameters
    ----------
    paths : sequence of str
        The files.
    """
    bad = 0
    for p in paths:
        try:
            print(check_certificate(p))
        except CertificateError as exc:
            print(exc)
            bad += 1
    return 1 if bad else 0
