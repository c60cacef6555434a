"""Reading a certified-CCT proof and its case file, for the independent checkers
(:mod:`.cctcheck`, :mod:`.dflcheck`): the JSON, the case file it names (next to it, else the
built-in case of that name) and the case file's sha256 against the proof's.  Checker code only.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..data.load import BUILTIN_CASES, builtin_case_path  # the case parser's file lookup
from .cctplant import CctRejected


def read_proof(path: str | Path, case_path: str | Path | None = None) -> tuple[dict, Path]:
    """(the parsed proof, the case file to check it against).

    Parameters
    ----------
    path : str or Path
        The proof (JSON).
    case_path : str or Path, optional
        The case file (default the one the proof names, next to it, else the built-in case of
        that name; its sha256 is checked either way).
    """
    path = Path(path)
    try:
        proof = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CctRejected(f"malformed: {path}: not readable as JSON ({exc})") from None
    name = proof.get("case", {}).get("file") if isinstance(proof, dict) and isinstance(
        proof.get("case"), dict) else None
    if not (isinstance(name, str) and name and Path(name).name == name):
        raise CctRejected(f"malformed: {path}: case.file: a file name next to the proof expected")
    if case_path is None:
        case_path = path.parent / name
        stem = name.removesuffix(".toml")
        if not case_path.exists() and name.endswith(".toml") and stem in BUILTIN_CASES:
            case_path = builtin_case_path(stem)
    return proof, Path(case_path)


def case_sha256(case_path: str | Path, expected: str) -> str:
    """The case file's sha256, which must be the proof's ``expected`` one.

    Parameters
    ----------
    case_path : str or Path
        The case file.
    expected : str
        The proof's sha256 of it.
    """
    cp = Path(case_path)
    try:
        raw = cp.read_bytes()
    except OSError as exc:
        raise CctRejected(f"case: {cp}: not readable ({exc.strerror})") from None
    sha = hashlib.sha256(raw).hexdigest()
    if sha != expected:
        raise CctRejected(f"case: {cp}: sha256 {sha[:12]}... differs from the proof's "
                          f"{expected[:12]}... (the case file was changed)")
    return sha
