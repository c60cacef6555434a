"""One parallel map with progress for every batch of symdfl (CCT tables, studies, comparisons).

Jobs are ``fn(case, item)`` with the :class:`~symdfl.data.types.Case` object itself sent to
the workers (pickled), never a path or a case name to reload.  One code path through a
``concurrent.futures`` executor: local processes (the ``fork`` start method where it exists,
so the parent's compiled code cache in memory is inherited), or, given a scheduler address,
Dask distributed's ``Client(address).get_executor()`` (the optional extra ``symdfl[dask]``),
where every worker first runs a warm-up that builds or loads its own compiled code (the
cache key holds the platform and the compiler).  Results come back in the order of the
items, each with the worker that computed it (:class:`Batch`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import socket
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from .errors import DataError, SolverError

#: The environment variable the CLI reads for a Dask scheduler's address.
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"


@dataclass(frozen=True)
class Batch:
    """The results of a batch, in the order of its items; ``backend`` is ``"local"`` or
    ``"dask"``, ``where`` says where it ran (this process, local processes, or the scheduler's
    address) and ``placed`` names the worker (host:pid) of each result."""

    results: list
    backend: str
    where: str
    placed: tuple[str, ...]


def here() -> str:
    """This process, as host:pid."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _call(job):
    fn, case, item = job
    return fn(case, item), here()


def _warm(warm_up, case) -> str:
    warm_up[0](case, warm_up[1])
    return here()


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
    """``[fn(case, item) for item in items]``, on local worker processes (:func:`run_batch`).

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
    return run_batch(fn, case, items, workers=workers, progress=progress).results


def _dask_executor(address: str, warm_up, case):
    try:
        from distributed import Client   # optional extra: pip install 'symdfl[dask]'
    except ImportError:
        raise DataError(f"scheduler: {address!r} asks for Dask distributed, which is not "
                        f"installed (pip install 'symdfl[dask]')") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise SolverError(f"scheduler: cannot reach the Dask scheduler at {address!r} ({e})") from None
    if warm_up is not None:
        client.run(_warm, warm_up, case)
    return client, client.get_executor()


def _stop_local(pool: Executor) -> None:
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in mp.active_children():
        proc.terminate()
    for proc in mp.active_children():
        proc.join(timeout=5)
        if proc.is_alive():             # stuck in a long C call: no more waiting
            proc.kill()
            proc.join(timeout=5)


def run_batch(fn: Callable[[Any, Any], Any], case, items: Iterable, *, workers: int | None = None,
              progress: Callable[[int, int, Any], None] | None = None,
              scheduler: str | None = None, warm_up: tuple | None = None) -> Batch:
    """``fn(case, item)`` for every item, with where each ran.

    Parameters
    ----------
    fn : callable
        A module-level function ``fn(case, item)`` (it is pickled by reference).
    case : Case
        The case, sent to every worker as it is.
    items : iterable
        The jobs' arguments (picklable).
    workers : int, optional
        Local worker processes; default one per core (at most one per item).  With 1 the
        jobs run in this process.  Ignored with a scheduler (its workers are used).
    progress : callable, optional
        ``progress(done, total, result)`` after each result, in order.
    scheduler : str, optional
        A Dask scheduler's address (``tcp://host:8786``): run on its workers.
    warm_up : (callable, arg), optional
        Run as ``warm_up[0](case, warm_up[1])`` once on every Dask worker before the jobs
        (to build or load the compiled code).

    Returns
    -------
    Batch

    Raises
    ------
    DataError
        A scheduler was given but Dask distributed is not installed.
    SolverError
        The scheduler cannot be reached.
    """
    items = list(items)
    out, placed = [], []
    if scheduler is None and ((workers or default_workers(len(items))) <= 1 or len(items) <= 1):
        for k, it in enumerate(items, 1):
            out.append(fn(case, it))
            placed.append(here())
            if progress:
                progress(k, len(items), out[-1])
        return Batch(out, "local", "this process", tuple(placed))
    client = None
    if scheduler is not None:
        client, pool = _dask_executor(scheduler, warm_up, case)
        backend, where = "dask", f"Dask scheduler {scheduler}"
    else:
        workers = workers or default_workers(len(items))
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
        backend, where = "local", f"{workers} local processes"
    try:
        for k, (r, w) in enumerate(pool.map(_call, [(fn, case, it) for it in items]), 1):
            out.append(r)
            placed.append(w)
            if progress:
                progress(k, len(items), r)
    except BaseException:               # Ctrl-C or a failed job: stop every worker now
        if client is None:
            _stop_local(pool)
        else:
            pool.shutdown(wait=False)
            client.close()
        raise
    pool.shutdown(wait=True)
    if client is not None:
        client.close()
    return Batch(out, backend, where, tuple(placed))
