"""Outputs: the one rule for output paths, checked before any work starts, and JSON that is
always valid.

An output file's directory must exist and be writable.  An output directory is created if
it does not exist, but only that directory: its parent must exist and be writable.  symdfl
never creates missing parent directories.  A path that breaks the rule is a
:class:`~symdfl.errors.DataError` naming the path and what is wrong.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from .errors import DataError


def _writable_parent(p: Path, prefix: str) -> None:
    d = p.parent if str(p.parent) else Path(".")
    if not d.is_dir():
        raise DataError(f"{prefix}directory {d} does not exist (symdfl creates no parent "
                        f"directories)")
    if not os.access(d, os.W_OK):
        raise DataError(f"{prefix}directory {d} is not writable")


def check_output_file(path: str | Path, what: str = "output") -> Path:
    """``path`` if a file can be written there (module docstring).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the error names (a parameter or flag).

    Returns
    -------
    Path
    """
    p = Path(path)
    if p.is_dir():
        raise DataError(f"{what}: {p} is a directory, expected a file name")
    _writable_parent(p, f"{what}: ")
    return p


def check_output_dir(path: str | Path, what: str = "output") -> Path:
    """``path`` if it is, or can be made, a writable directory (module docstring).

    Parameters
    ----------
    path : str or Path
        The directory.
    what : str
        What the error names.

    Returns
    -------
    Path
    """
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise DataError(f"{what}: {p} exists and is not a directory")
        if not os.access(p, os.W_OK):
            raise DataError(f"{what}: directory {p} is not writable")
        return p
    _writable_parent(p, f"{what}: cannot create {p}: ")
    return p


def make_output_dir(path: str | Path, what: str = "output") -> Path:
    """Check ``path`` (:func:`check_output_dir`) and create it.

    Parameters
    ----------
    path : str or Path
        The directory.
    what : str
        What the error names.

    Returns
    -------
    Path
    """
    p = check_output_dir(path, what)
    p.mkdir(exist_ok=True)
    return p


def _clean(x, path: str, bad: list[str]):
    if isinstance(x, dict):
        return {k: _clean(v, f"{path}.{k}" if path else str(k), bad) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v, f"{path}[{i}]", bad) for i, v in enumerate(x)]
    if hasattr(x, "item") and callable(x.item) and getattr(x, "ndim", 1) == 0:
        x = x.item()                                    # numpy scalars
    if isinstance(x, float) and not math.isfinite(x):
        bad.append(path or "(top)")
        return None
    return x


def json_text(obj) -> str:
    """``obj`` as JSON (indent 1) that is always valid: a NaN or infinite number becomes null,
    and a top-level object gains ``"non_finite": {"fields": [...], "reason": ...}`` naming them.

    Parameters
    ----------
    obj : object
        JSON-ready data (dicts, lists, numbers, strings, None; numpy scalars allowed).

    Returns
    -------
    str
    """
    bad: list[str] = []
    out = _clean(obj, "", bad)
    if bad and isinstance(out, dict):
        out["non_finite"] = {"fields": bad, "reason": "not a finite number; written as null"}
    return json.dumps(out, indent=1, allow_nan=False)
