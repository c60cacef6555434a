"""The samples of an adaptive run from its roll-outs' columns: the accepted attempts (thinned
where the law's guard acts), and the points filled in between by the method's dense output or
cubic Hermite interpolation (:mod:`.adaptive` makes the columns, :mod:`.runs` calls these).
"""

from __future__ import annotations

import numpy as np

def accepted_rows(S: np.ndarray, Y: np.ndarray, s_start: np.ndarray, nx: int, ndense: int = 0,
                  dense_min_h: float = 0.0, thin: float = 0.0):
    """Of a roll-out's columns, the accepted attempts: (t, x, y_x, xdot, dense, stage, dense_at)
    at each one's start; the dense output only of the steps at least ``dense_min_h`` long,
    ``dense_at`` their positions among the accepted (shorter steps get no points in between,
    and the dense part is most of the outputs: 4 nx rows with Dormand-Prince).  With ``thin``,
    of the steps shorter than ``thin`` that start where the law's guard acts (y_x's last row)
    only the first in each ``thin`` of time (and in each stage) is kept: the fixed steps of
    :data:`symdfl.sim.adaptive.H_GUARD` there would be most of a run's samples (187,000 of
    187,000 on a 118-bus case); the kept samples are exact, and closer than the fill's spacing.

    Parameters
    ----------
    S, Y : ndarray
        The roll-out's states and outputs (columns).
    s_start : ndarray
        The state before the roll-out.
    nx : int
        The closed loop's state dimension.
    ndense : int
        Length of the dense-output coefficients in Y.
    dense_min_h : float
        The shortest step whose dense output is kept (s).
    thin : float
        The spacing of the samples kept where the guard acts (s; 0: all).
    """
    ok = Y[-3] > 0.5
    d0 = Y.shape[0] - 4 - ndense
    if thin > 0:
        ok = _thinned(ok, Y, d0 - nx - 1, thin)
    idx = np.flatnonzero(ok)                    # attempt k starts from the state after k - 1
    starts = np.concatenate([s_start.reshape(-1, 1), S[:, idx[1:] - 1]], axis=1) \
        if idx.size and idx[0] == 0 else S[:, idx - 1]
    long_ = ok & (Y[-1] >= dense_min_h)
    return (Y[-2, ok], starts[:nx], Y[:d0 - nx, ok], Y[d0 - nx:d0, ok], Y[d0:d0 + ndense, long_],
            Y[-4, ok].astype(int), np.flatnonzero(long_[ok]))


def _thinned(ok: np.ndarray, Y: np.ndarray, g_row: int, thin: float) -> np.ndarray:
    """``ok`` without the short steps in the guard's band that neither open a ``thin`` of time
    nor a stage (:func:`accepted_rows`)."""
    idx = np.flatnonzero(ok)
    drop = (Y[g_row, idx] > 0.5) & (Y[-1, idx] < thin)
    if not drop.any():
        return ok
    b, k = np.floor(Y[-2, idx] / thin), Y[-4, idx]
    drop[1:] &= (b[1:] == b[:-1]) & (k[1:] == k[:-1])
    drop[0] = False
    out = ok.copy()
    out[idx[drop]] = False
    return out


def guard_steps(Y: np.ndarray, nx: int, ndense: int = 0) -> int:
    """How many of a roll-out's accepted attempts started where the law's guard acts.

    Parameters
    ----------
    Y : ndarray
        The roll-out's outputs (columns).
    nx : int
        The closed loop's state dimension.
    ndense : int
        Length of the dense-output coefficients in Y.
    """
    return int(((Y[-3] > 0.5) & (Y[Y.shape[0] - 5 - ndense - nx] > 0.5)).sum())


def hermite_basis(s):
    """The cubic Hermite basis (h00, h10, h01, h11) at s in [0, 1] (numpy or CasADi):
    x(s) = h00 x0 + h10 h f0 + h01 x1 + h11 h f1 on a step of length h.

    Parameters
    ----------
    s : float, ndarray or casadi expression
        The position in the step, in [0, 1].
    """
    s2, s3 = s ** 2, s ** 3
    return (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)


def hermite_fill(t, X, F, Yo, dt_out: float):
    """Samples at most ``dt_out`` apart: between consecutive points (t, X, F = dX/dt, Yo)
    (columns), the states by cubic Hermite interpolation, the outputs Yo linearly.
    Returns (t, X, Yo, real) with ``real`` marking the original points.

    Parameters
    ----------
    t : ndarray
        Times of the points.
    X, F : ndarray
        States and their derivatives (columns).
    Yo : ndarray
        Outputs (columns).
    dt_out : float
        The largest spacing of the samples (s).
    """
    def states(i, s, h):
        h00, h10, h01, h11 = hermite_basis(s)
        return X[:, i] * h00 + F[:, i] * (h10 * h) + X[:, i + 1] * h01 + F[:, i + 1] * (h11 * h)
    return _fill(t, X, Yo, dt_out, states)


def polynomial_fill(t, X, Q, Yo, dt_out: float, cols=None):
    """As :func:`hermite_fill`, the states from each step's own dense output
    x(t_i + s h_i) = x_i + sum_m Q_m,i s^m (m = 1 .. Q.shape[0] / nx).

    Parameters
    ----------
    t : ndarray
        Times of the points.
    X : ndarray
        States (columns).
    Q : ndarray
        Per step (column; one fewer than the points), the stacked coefficients Q_1 .. Q_M.
    Yo : ndarray
        Outputs (columns).
    dt_out : float
        The largest spacing of the samples (s).
    cols : ndarray of int, optional
        Per step, its column of Q (-1: none, for steps that get no points in between); default
        column i for step i.
    """
    nx = X.shape[0]

    def states(i, s, h):
        q = i if cols is None else cols[i]
        if q.size and q.min() < 0:
            raise ValueError("polynomial_fill: a step that gets points in between has no dense output")
        Xa, pw = X[:, i].copy(), np.ones_like(s)
        for m in range(Q.shape[0] // nx):
            pw = pw * s
            Xa += Q[m * nx:(m + 1) * nx, q] * pw
        return Xa
    return _fill(t, X, Yo, dt_out, states)


def _fill(t, X, Yo, dt_out: float, states):
    """The sample grid of the fills: ``states(i, s, h)`` gives the added points' states (i: the
    interval, s: the position in it, h: its length)."""
    gaps = np.diff(t)
    m = np.maximum(np.ceil(gaps / dt_out - 1e-9).astype(int) - 1, 0)
    if not m.any():
        return t, X, Yo, np.ones(t.size, bool)
    i = np.repeat(np.arange(gaps.size), m)                 # interval of each added point
    j = np.arange(i.size) - np.repeat(np.cumsum(m) - m, m)  # its index inside the interval
    s = (j + 1) / (m[i] + 1)
    h = gaps[i]
    Xa = states(i, s, h)
    Ya = Yo[:, i] * (1 - s) + Yo[:, i + 1] * s
    # original point k goes after the points added in the intervals before it; added point q
    # (in interval i) after the i + 1 original points up to its interval and the q added before
    pos_orig = np.arange(t.size) + np.concatenate(([0], np.cumsum(m)))
    pos_add = i + 1 + np.arange(i.size)
    N = t.size + i.size
    tt, real = np.empty(N), np.zeros(N, bool)
    XX, YY = np.empty((X.shape[0], N)), np.empty((Yo.shape[0], N))
    tt[pos_orig], XX[:, pos_orig], YY[:, pos_orig], real[pos_orig] = t, X, Yo, True
    tt[pos_add], XX[:, pos_add], YY[:, pos_add] = t[i] + h * s, Xa, Ya
    return tt, XX, YY, real
