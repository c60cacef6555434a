"""The checker as a library call: :func:`check_certificate` re-verifies a certificate with the
stand-alone checker (:mod:`.proofcheck`, standard library only) and raises from symdfl's
error hierarchy."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

from ..errors import CertificateError
from . import cctcheck, dflcheck, lumpedcheck
from .proofcheck import Rejected
from .proofcheck import check as lmi_check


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
    return check_record(path, case_path=case_path)["verdict"]


def check_record(path: str | Path, *, case_path: str | Path | None = None) -> dict:
    """As :func:`check_certificate`, the verdict as a record: ``{"file", "kind", "valid",
    "verdict", "proved"}``; ``kind`` is ``"lmi"`` or ``"cct"``, and ``proved`` is what a
    certified-CCT check verified (:func:`symdfl.certification.cctcheck.check_cct_data`:
    scenario, controller, durations, steps; None for an LMI certificate, whose verdict line
    states its claim).

    Parameters
    ----------
    path : str or Path
        The certificate or proof (JSON).
    case_path : str or Path, optional
        The case file (default: the one the file names).

    Raises
    ------
    CertificateError
        The file is rejected (the message says which check failed).
    """
    try:
        fmt, version = _format(path)
        if fmt in (cctcheck.FORMAT, dflcheck.FORMAT):
            mod = cctcheck if fmt == cctcheck.FORMAT else dflcheck
            check = cctcheck.check_cct_proof if mod is cctcheck else dflcheck.check_dfl_proof
            proved = check(path, case_path=case_path)
            return {"file": str(path), "kind": "cct", "valid": True,
                    "verdict": f"{path}: VALID: {mod.verdict_text(proved)}",
                    "proved": _plain(proved)}
        text = (lumpedcheck.check(path, case_path=case_path) if version == lumpedcheck.VERSION
                else lmi_check(path, case_path=case_path))
        return {"file": str(path), "kind": "lmi", "valid": True, "verdict": text, "proved": None}
    except (Rejected, cctcheck.CctRejected) as exc:
        raise CertificateError(f"{path}: REJECTED: {exc}") from None


def _plain(v):
    """JSON-ready: Fractions as floats, tuples as lists (a verdict's record)."""
    if isinstance(v, Fraction):
        return float(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _format(path) -> tuple:
    """The ``format`` and ``lmi_version`` fields of a JSON file (None when it has none or is
    not readable: the LMI checker then names the problem)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None, None
    return (d.get("format"), d.get("lmi_version")) if isinstance(d, dict) else (None, None)


def check_files(paths, *, as_json: bool = False) -> int:
    """Check each proof or certificate named (LMI certificates and certified-CCT proofs); print
    one verdict line each (``as_json``: one JSON list of :func:`check_record` records, a
    rejected file with ``"valid": false`` and the reason as its verdict); 0 when all are valid,
    else 1.

    Parameters
    ----------
    paths : sequence of str
        The files.
    as_json : bool
        Print JSON instead of lines.
    """
    records = []
    for p in paths:
        try:
            records.append(check_record(p))
        except CertificateError as exc:
            records.append({"file": str(p), "kind": None, "valid": False, "verdict": str(exc),
                            "proved": None})
        if not as_json:
            print(records[-1]["verdict"])
    if as_json:
        print(json.dumps(records, indent=1))
    return 0 if all(r["valid"] for r in records) else 1
