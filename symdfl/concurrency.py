"""Thread safety of what symdfl builds once and shares.

Building CasADi expressions and Functions is not safe from several threads at once, and two
threads asking for the same cached build would both build it.  :data:`BUILD_LOCK` (re-entrant)
serializes every such build; :func:`locked_cache` is ``functools.lru_cache`` whose misses are
computed under it.  Evaluating a finished compiled Function is not serialized (its C work
buffers are per thread: :class:`symdfl.symbolic.nativecall.NativeCall`).
"""

from __future__ import annotations

import functools
import os
import threading


class _ForkSafeRLock:
    """A re-entrant lock that a forked child gets back unlocked: a worker process forked while
    another thread of its parent held the lock would otherwise wait for it forever."""

    def __init__(self):
        self._lock = threading.RLock()

    def reset(self) -> None:
        """A fresh lock (called in a forked child)."""
        self._lock = threading.RLock()

    def __enter__(self):
        self._lock.acquire()
        return self

    def __exit__(self, *exc):
        self._lock.release()
        return False


#: The lock under which CasADi expressions and Functions are built.
BUILD_LOCK = _ForkSafeRLock()
os.register_at_fork(after_in_child=BUILD_LOCK.reset)


def locked_cache(maxsize: int | None = 128):
    """``functools.lru_cache(maxsize)`` computed under :data:`BUILD_LOCK`.

    Parameters
    ----------
    maxsize : int or None
        The cache's size (None: unbounded).

    Returns
    -------
    callable
        A decorator; the wrapped function keeps ``cache_clear``.
    """
    def deco(fn):
        cached = functools.lru_cache(maxsize=maxsize)(fn)

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            with BUILD_LOCK:
                return cached(*args, **kwargs)
        wrapper.cache_clear = cached.cache_clear
        wrapper.cache_info = cached.cache_info
        return wrapper
    return deco


def per_thread(factory):
    """A function returning the calling thread's own ``factory()``, made on its first call there
    (for mutable objects reused across calls, such as a parametrized cvxpy problem).

    Parameters
    ----------
    factory : callable
        Makes the object (no arguments).
    """
    local = threading.local()

    def get():
        obj = getattr(local, "obj", None)
        if obj is None:
            obj = local.obj = factory()
        return obj
    return get
