"""One parallel map with progress for every batch of symdfl (CCT tables, studies, comparisons).

Jobs are ``fn(case, item)`` with the :class:`~symdfl.data.types.Case` object itself sent to
the workers (pickled), never a path or a case name to reload.  The workers are local
processes (``concurrent.futures`` with the ``fork`` start method where it exists, so the
parent's compiled code cache in memory is inherited); results come back in the order of
the items.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def _call(job):
    fn, case, item = job
    return fn(case, item)


def _worker_init() -> None:
    """Workers leave Ctrl-C to the parent (which stops them) and clean up on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_term)


def _exit_on_term(signum, frame):
    raise SystemExit(128 + signum)      # unwinds: temporary directories are removed


def default_workers(jobs: int) -> int:
    """Workers for ``jobs`` jobs: one per core, no more than jobs.

    Parameters
    ----------
    jobs : int
        The number of jobs.
    """
    return max(1, min(jobs, os.cpu_count() or 1))


def parallel_map(fn: Callable[[Any, Any], Any], case, items: Iterable, *, workers: int | None = None,
                 progress: Callable[[int, int, Any], None] | None = None) -> list:
    """``[fn(case, item) for item in items]``, on local worker processes.

    Parameters
    ----------
    fn : callable
        A module-level function ``fn(case, item)`` (it is pickled by reference).
    case : Case
        The case, sent to every worker as it is.
    items : iterable
        The jobs' arguments (picklable).
    workers : int, optional
        Worker processes; default one per core (at most one per item).  With 1 the jobs run
        in this process.
    progress : callable, optional
        ``progress(done, total, result)`` after each result, in order.

    Returns
    -------
    list
        The results, in the order of ``items``.
    """
    items = list(items)
    workers = workers or default_workers(len(items))
    out = []
    if workers <= 1 or len(items) <= 1:
        for k, it in enumerate(items, 1):
            out.append(fn(case, it))
            if progress:
                progress(k, len(items), out[-1])
        return out
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else "spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    try:
        for k, r in enumerate(pool.map(_call, [(fn, case, it) for it in items]), 1):
            out.append(r)
            if progress:
                progress(k, len(items), r)
    except BaseException:               # Ctrl-C or a failed job: stop every worker now
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in mp.active_children():
            proc.terminate()
        for proc in mp.active_children():
            proc.join(timeout=5)
            if proc.is_alive():             # stuck in a long C call: no more waiting
                proc.kill()
                proc.join(timeout=5)
        raise
    pool.shutdown(wait=True)
    return out
