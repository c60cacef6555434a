"""The checker as a library call: :func:`check_certificate` re-verifies a certificate with the
stand-alone checker (:mod:`.proofcheck`, standard library only) and raises from symdfl's
error hierarchy."""

from __future__ import annotations

from pathlib import Path

from ..errors import CertificateError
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
        return check(path, case_path=case_path)
    except Rejected as exc:
        raise CertificateError(f"{path}: REJECTED: {exc}") from None
