"""What the stand-alone checkers (``proofcheck.py``, ``lumpedcheck.py``) share: reading symdfl
certificates (exact rationals, fields checked by type, the case file found and compared by
sha256, the content digest) and the exact definiteness test by Gaussian elimination.  The
standard library only, like the checkers.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from fractions import Fraction
from pathlib import Path

#: The built-in case files (a certificate of one is checked wherever it is moved; the sha256 is
#: still compared).
BUILTIN_DIR = Path(__file__).resolve().parent.parent / "data" / "cases"

class Rejected(Exception):
    """A certificate check failed (the message says which)."""


def frac(x) -> Fraction:
    """A rational from a certificate string "p/q", an int, or a TOML number as written.

    Parameters
    ----------
    x : str, int or float
        The value.
    """
    if isinstance(x, (str, int)) and not isinstance(x, bool):
        return Fraction(x)
    if isinstance(x, float):
        return Fraction(repr(x))        # the decimal as written in the TOML file
    raise Rejected(f"expected a number, got {x!r}")


def payload_digest(cert: dict) -> str:
    """sha256 of the certificate without its ``digest`` field (canonical JSON).

    Parameters
    ----------
    cert : dict
        The certificate.
    """
    body = {k: v for k, v in cert.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


#: The longest number string a certificate may hold (a larger one is refused, not parsed).
MAX_NUMBER_CHARS = 10_000


class Malformed(Exception):
    """A certificate field is missing, of the wrong type or not a number (the message says
    which); the checkers turn it into a :class:`Rejected`."""


def field(d, key: str, kind, where: str = ""):
    """``d[key]``, checked to be of type ``kind`` (never a bool).

    Parameters
    ----------
    d : dict
        The object read.
    key : str
        The field.
    kind : type or tuple of types
        The types accepted.
    where : str
        The path of ``d`` in the certificate, for the message.
    """
    if not isinstance(d, dict):
        raise Malformed(f"{where or 'certificate'}: expected an object")
    if key not in d:
        raise Malformed(f"field {where + '.' if where else ''}{key} is missing")
    v = d[key]
    if not isinstance(v, kind) or isinstance(v, bool):
        raise Malformed(f"field {where + '.' if where else ''}{key} has the wrong type "
                         f"({type(v).__name__})")
    return v


def number(x, where: str) -> Fraction:
    """A certificate number as an exact rational (at most :data:`MAX_NUMBER_CHARS` characters).

    Parameters
    ----------
    x : str or int
        The value.
    where : str
        Its path in the certificate, for the message.
    """
    if isinstance(x, str) and len(x) > MAX_NUMBER_CHARS:
        raise Malformed(f"{where}: a number of {len(x)} characters")
    try:
        return frac(x)
    except Rejected as exc:
        raise Malformed(f"{where}: {exc}") from None
    except (ValueError, ZeroDivisionError, TypeError, OverflowError):
        raise Malformed(f"{where}: not a rational number: {str(x)[:40]!r}") from None


def matrix(v, rows: int, cols: int, where: str) -> list[list[Fraction]]:
    """A ``rows`` x ``cols`` array of certificate numbers as rationals.

    Parameters
    ----------
    v : list of list
        The array.
    rows, cols : int
        Its shape.
    where : str
        Its path in the certificate, for the message.
    """
    if (not isinstance(v, list) or len(v) != rows
            or any(not isinstance(r, list) or len(r) != cols for r in v)):
        raise Malformed(f"{where} must be a {rows} x {cols} array")
    return [[number(x, f"{where}[{a}][{b}]") for b, x in enumerate(r)] for a, r in enumerate(v)]


def case_of(cert_path: Path, cert: dict, case_path):
    """(case data, sha256 computed from its bytes, file, machine names) of the case the
    certificate names, after its sha256 is compared with the certificate's.

    Parameters
    ----------
    cert_path : Path
        The certificate (case files are relative to it).
    cert : dict
        The certificate.
    case_path : str or Path or None
        The case file, when the caller names one.
    """
    case = field(cert, "case", dict)
    cp = Path(case_path) if case_path else (cert_path.parent / field(case, "file", str, "case"))
    builtin = BUILTIN_DIR / Path(str(case.get("file", ""))).name
    if not case_path and not cp.exists() and builtin.suffix == ".toml" and builtin.is_file():
        cp = builtin                     # a built-in case, wherever the certificate was moved
    try:
        raw = cp.read_bytes()
    except OSError:
        raise Rejected(f"{cert_path}: case file {cp} not found") from None
    sha = hashlib.sha256(raw).hexdigest()
    if sha != field(case, "sha256", str, "case"):
        raise Rejected(f"{cert_path}: case check failed: sha256 of {cp} differs from the certificate's")
    try:
        data = tomllib.loads(raw.decode())
        names = [m["name"] for m in data["machine"]]
        frac(data["system"]["omega0"])
        data["design"]["machine"]
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError, ValueError,
            Rejected) as exc:
        raise Rejected(f"{cert_path}: case file {cp} is not a case with a [design] section "
                       f"({type(exc).__name__}: {exc})") from None
    return data, sha, cp, names


def load(cert_path: Path, version: str) -> dict:
    """The certificate's JSON, after its format, LMI version and digest are checked.

    Parameters
    ----------
    cert_path : Path
        The certificate.
    version : str
        The LMI version the caller checks.
    """
    try:
        cert = json.loads(cert_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise Rejected(f"{cert_path}: not a readable JSON certificate ({type(exc).__name__})") from None
    if not isinstance(cert, dict):
        raise Rejected(f"{cert_path}: malformed certificate: expected a JSON object, got "
                       f"{type(cert).__name__}")
    if cert.get("format") != "symdfl-certificate" or cert.get("lmi_version") != version:
        raise Rejected(f"{cert_path}: unknown format or LMI version "
                       f"({str(cert.get('format'))[:40]!r}, {str(cert.get('lmi_version'))[:40]!r}; "
                       f"expected {version!r})")
    if cert.get("digest") != payload_digest(cert):
        raise Rejected(f"{cert_path}: integrity check failed: the digest does not match the "
                       f"content (the file was edited after it was issued)")
    return cert


def gains_of(cert_path: Path, cert: dict, data: dict, names: list[str]):
    """(K as rationals, a description) of the certificate's gains; 'paper' gains must be the
    case's [paper_gains].

    Parameters
    ----------
    cert_path : Path
        The certificate, for the message.
    cert : dict
        The certificate.
    data : dict
        The parsed case file.
    names : list of str
        Machine names.
    """
    n = len(names)
    K = matrix(field(field(cert, "gains", dict), "K", list, "gains"), n, 3, "gains.K")
    printed = None
    if isinstance(data.get("paper_gains"), dict):
        try:
            printed = [[frac(k) for k in data["paper_gains"][nm]] for nm in names]
        except (KeyError, TypeError, ValueError, Rejected):
            printed = None
    if cert["gains"].get("source") == "paper" and printed != K:
        raise Rejected(f"{cert_path}: gains check failed: K differs from the case's "
                       f"[paper_gains] although the certificate says 'paper'")
    if printed == K:
        desc = "the case's printed gains [paper_gains]"
    elif n <= 4:
        desc = "K = [" + "; ".join(", ".join(f"{float(k):.6g}" for k in row) for row in K) + "]"
    else:                                  # a long list says nothing on one line
        desc = f"the certificate's {n} x 3 gains (largest |k| {max(abs(float(k)) for r in K for k in r):.6g})"
    return K, desc




def rejecting(cert_path: Path, verify_fn, *args):
    """``verify_fn(*args)`` with every sign of a malformed certificate (a :class:`Malformed`
    field, a missing key, a wrong type, a number out of range) turned into one
    :class:`Rejected` line that names the file.

    Parameters
    ----------
    cert_path : Path
        The certificate, for the message.
    verify_fn : callable
        The checker's verification.
    *args
        Its arguments.
    """
    try:
        return verify_fn(*args)
    except Rejected:
        raise
    except Malformed as exc:
        raise Rejected(f"{cert_path}: malformed certificate: {exc}") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, ZeroDivisionError,
            RecursionError, OverflowError, MemoryError) as exc:
        raise Rejected(f"{cert_path}: malformed certificate ({type(exc).__name__}: {exc})") from None


def alpha_text(a: Fraction) -> str:
    """A checked bound factor as the verdicts print it (exact when an integer).

    Parameters
    ----------
    a : Fraction
        The factor.
    """
    return str(a) if a.denominator == 1 else f"{float(a):.6g}"


def is_positive_definite(M) -> tuple[bool, int]:
    """Exact, for M symmetric: every connected component of its nonzero pattern (a symmetric
    permutation makes M block diagonal, so M > 0 iff each block is) has all pivots of Gaussian
    elimination without pivoting positive.  (ok, index of the first failing pivot or -1).

    Parameters
    ----------
    M : list of list of Fraction
        The symmetric matrix.
    """
    seen = [False] * len(M)
    for root in range(len(M)):
        if seen[root]:
            continue
        comp, stack, seen[root] = [], [root], True
        while stack:
            comp.append(stack.pop())
            new = [s for s, v in enumerate(M[comp[-1]]) if v and not seen[s]]
            for s in new:
                seen[s] = True
            stack += new
        comp.sort()
        A = [[M[r][s] for s in comp] for r in comp]
        for k in range(len(A)):
            piv = A[k][k]
            if piv <= 0:
                return False, comp[k]
            for i in range(k + 1, len(A)):
                f = A[i][k] / piv
                if f:
                    A[i][k:] = [a - f * b for a, b in zip(A[i][k:], A[k][k:])]
    return True, -1
