"""The one rule for output paths, checked before any work starts.

An output file's directory must exist and be writable.  An output directory is created if
it does not exist, but only that directory: its parent must exist and be writable.  symdfl
never creates missing parent directories.  A path that breaks the rule is a
:class:`~symdfl.errors.DataError` naming the path and what is wrong.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import DataError


def _parent(p: Path) -> Path:
    return p.parent if str(p.parent) else Path(".")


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
    d = _parent(p)
    if not d.is_dir():
        raise DataError(f"{what}: directory {d} does not exist (symdfl creates no parent "
                        f"directories)")
    if not os.access(d, os.W_OK):
        raise DataError(f"{what}: directory {d} is not writable")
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
    d = _parent(p)
    if not d.is_dir():
        raise DataError(f"{what}: cannot create {p}: its parent {d} does not exist (symdfl "
                        f"creates no parent directories)")
    if not os.access(d, os.W_OK):
        raise DataError(f"{what}: cannot create {p}: directory {d} is not writable")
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
