"""CasADi's own warnings, caught and summarized in one line.

CasADi prints its warnings (``CasADi - <time> WARNING("... Inf detected ...")``) from C++
straight to the process's standard error, where a failing Newton iteration can leave hundreds
of lines before symdfl's own one-line message.  :func:`casadi_warnings` redirects file
descriptor 2 while a CasADi call runs, keeps whatever else was written there, and turns the
CasADi lines into one Python warning: how many there were and the first one.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import threading
import warnings
from contextlib import contextmanager

_FD_LOCK = threading.Lock()
_LINE = re.compile(r'^CasADi - \S+ \S+ WARNING\("(.*)"\)')


def _fresh_lock() -> None:
    global _FD_LOCK
    _FD_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_fresh_lock)


@contextmanager
def casadi_warnings(what: str):
    """Catch CasADi's warnings printed while the block runs (module docstring).

    Parameters
    ----------
    what : str
        What the block computes (the summary names it).
    """
    with _FD_LOCK:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError):          # no usable stderr: nothing to redirect
            yield
            return
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                tmp.seek(0)
                text = tmp.read().decode("utf-8", errors="replace")
    lines = text.splitlines()
    found = [m.group(1) for m in map(_LINE.match, lines) if m]
    other = [ln for ln in lines if not _LINE.match(ln)]
    if other:
        sys.stderr.write("\n".join(other) + "\n")
    if found:
        warnings.warn(f"{what}: CasADi warned {len(found)} time(s); the first: {found[0]}",
                      RuntimeWarning, stacklevel=3)
