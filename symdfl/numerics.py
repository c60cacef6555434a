"""Small numerical patterns shared by the pipeline: bracketing and bisection of a boundary.

Every search of symdfl for "the largest value that still works" (the nearest solvable v of
the robust design, alpha* of the certification, the synthesis alpha, the critical clearing
time) is one call of :func:`bisect_boundary`, after a bracket by :func:`bracket_down` or
:func:`bracket_up` where the boundary is not bracketed yet.
"""

from __future__ import annotations

from collections.abc import Callable

from .errors import DataError


def bisect_boundary(ok: Callable[[float], bool], lo: float, hi: float, *, tol: float,
                    relative: bool = False, floor: float = 0.0) -> tuple[float, float]:
    """Shrink ``[lo, hi]`` with ``ok(lo)`` true and ``ok(hi)`` false around the boundary.

    Parameters
    ----------
    ok : callable
        The predicate; it is called only at midpoints.
    lo, hi : float
        A bracket: ``ok(lo)`` holds, ``ok(hi)`` does not (the caller has checked both).
    tol : float
        Stop when ``hi - lo <= tol`` (absolute) or ``hi - lo <= tol * max(lo, floor)``
        (``relative``).
    relative : bool
        Whether ``tol`` is relative to ``lo``.
    floor : float
        The smallest ``lo`` a relative tolerance is taken of (so that ``lo = 0`` ends).

    Returns
    -------
    (lo, hi) : tuple of float
        The final bracket.
    """
    if relative and not (lo > 0 or floor > 0):
        raise DataError("bisect_boundary: a relative tolerance needs lo > 0 or floor > 0")
    while hi - lo > (tol * max(lo, floor) if relative else tol):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def bracket_down(ok: Callable[[float], bool], start: float, *, factor: float = 0.5,
                 tries: int = 20) -> tuple[float | None, float]:
    """Scan ``start * factor^k`` (k = 1, 2, ...) down to the first value where ``ok`` holds.

    Parameters
    ----------
    ok : callable
        The predicate.
    start : float
        The value known (or assumed) to fail; it is not tried.
    factor : float
        The scan factor, in (0, 1).
    tries : int
        The largest number of trials.

    Returns
    -------
    (lo, hi) : tuple
        ``lo`` the first value that works (None if none did), ``hi`` the last that failed.
    """
    hi, trial = start, start
    for _ in range(tries):
        trial *= factor
        if ok(trial):
            return trial, hi
        hi = trial
    return None, hi


def bracket_up(ok: Callable[[float], bool], start: float, *, factor: float = 2.0,
               tries: int = 10) -> tuple[float, float | None]:
    """Scan ``start * factor^k`` (k = 0, 1, ...) up while ``ok`` holds.

    Parameters
    ----------
    ok : callable
        The predicate.
    start : float
        The first value tried.
    factor : float
        The scan factor, above 1.
    tries : int
        The largest number of trials.

    Returns
    -------
    (lo, hi) : tuple
        ``lo`` the last value that worked (0.0 if the first failed), ``hi`` the first that
        failed (None if every value tried worked).
    """
    lo, trial = 0.0, start
    for _ in range(tries):
        if not ok(trial):
            return lo, trial
        lo, trial = trial, trial * factor
    return lo, None


def largest_true(ok: Callable[[float], bool], *, up_tries: int = 10, down_tries: int = 20,
                 rel_tol: float = 1e-3) -> float:
    """The largest value near which ``ok`` turns false, searched from 1: doubled from 2 while
    it holds (``up_tries`` times), else halved from 1 (down to 2^-down_tries), then bisected to
    ``rel_tol``; 0.0 when no value tried holds.  ``ok`` is assumed monotone (true below the
    boundary); alpha* of every certification form is this search.

    Parameters
    ----------
    ok : callable
        The predicate.
    up_tries, down_tries : int
        The doublings above 1 and the halvings below it.
    rel_tol : float
        Relative width of the final bracket.
    """
    if ok(1.0):
        lo, hi = bracket_up(ok, 2.0, tries=up_tries)
        lo = max(lo, 1.0)
        if hi is None:
            return lo
    else:
        lo, hi = bracket_down(ok, 1.0, tries=down_tries)
        if lo is None:
            return 0.0
    return bisect_boundary(ok, lo, hi, tol=rel_tol, relative=True, floor=1e-12)[0]
