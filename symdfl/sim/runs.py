"""The integration loops over a scenario's network stages, and the loss-of-synchronism test:
fixed-step RK4 roll-outs, and the adaptive methods (Rodas4, Dormand-Prince) with their stages
handed to the generated code ``AdaptiveIntegrator.stages`` at a time (one call for a whole run
of a small system) and their samples filled to the output spacing.  Called by
:func:`symdfl.sim.simulate.simulate`, which prepares the stages and their parameters.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SolverError
from ..options import SimOptions
from .samples import accepted_rows, guard_steps, hermite_fill, polynomial_fill
from .integrators import AdaptiveIntegrator, Integrator


def run_rk4(integ: Integrator, x0, bounds, packed, n: int, e_inf, h_max: float,
             opt: SimOptions):
    """Fixed-step RK4 over the stages: (t, x, y chunks, stable, reason, guard events).

    Parameters
    ----------
    integ : Integrator
        The compiled roll-outs.
    x0 : ndarray
        The initial state.
    bounds : sequence of float
        The stages' start times and the end time (s).
    packed : list of ndarray
        Each stage's parameters (with a sparse network's values after them).
    n : int
        Machines.
    e_inf : ndarray
        The infinite bus's phasor (re, im), for the angle spread.
    h_max : float
        The longest step (s); each stage is cut into equal steps no longer.
    opt : SimOptions
        The options (the loss-of-synchronism threshold).
    """
    calls = integ.calls
    big, small = max(calls), min(calls)
    ts, xs, ys = [], [], []
    x = x0.copy()
    stable, reason, guard = True, "stable to t_end", 0
    for k, p in enumerate(packed):
        ta, tb = bounds[k], bounds[k + 1]
        N = max(1, math.ceil((tb - ta) / h_max - 1e-9))
        h = (tb - ta) / N
        done = 0
        while done < N:
            size = big if N - done >= big else small
            m = min(size, N - done)
            hv = np.zeros((1, size))
            hv[0, :m] = h
            X, Y = calls[size](x, hv, p)
            X, Y = X[:, :m], Y[:, :m]
            ts.append(ta + h * np.arange(done, done + m))
            xs.append(np.column_stack([x, X[:, :-1]]))
            ys.append(Y)
            guard += int(Y[-1].sum())
            x = X[:, -1]
            done += m
            bad = _lost(xs[-1], n, e_inf, opt.los_deg)
            if bad:
                stable, reason = False, bad
                break
        if not stable:
            break
    # the last state reached (t_end, or where the run stopped)
    ts.append(np.array([ta + h * done]))
    xs.append(x[:, None])
    ys.append(integ.step_call(x, 0.0, p)[1].ravel()[:, None])
    return ts, xs, ys, stable, reason, guard


#: Steps shorter than this many output spacings get no points in between, so their dense
#: output is not kept (a margin below 1 for the rounding of t + h against h).
DENSE_MIN = 1 - 1e-6
#: Where the law's guard acts, one sample per this much time of the short steps there
#: (:func:`symdfl.sim.adaptive.accepted_rows`).
GUARD_THIN = 1e-3


def run_adaptive(integ: AdaptiveIntegrator, x0, bounds, packed, n: int, e_inf, opt: SimOptions,
                  name: str = "Rodas4", tol_field: str = "rodas_tol"):
    """Adaptive steps (Rodas4 or Dormand-Prince) over the stages: (t, x, y chunks, stable,
    reason, guard events).

    The stages go to the generated code ``integ.stages`` at a time (one call for a whole run
    of a small system).  The samples are the accepted steps' starts, with points added where a
    step is longer than ``opt.rodas_dt_out`` (the method's dense output, or cubic Hermite; the
    last sample of a stage closes its last step and is dropped if another stage follows).
    Raises SolverError if the step size collapses (below ``opt.rodas_h_min``) or the run does
    not end.

    Parameters
    ----------
    integ : AdaptiveIntegrator
        The compiled roll-outs.
    x0 : ndarray
        The initial state.
    bounds : sequence of float
        The stages' start times and the end time (s).
    packed : list of ndarray
        Each stage's parameters (with a sparse network's values after them).
    n : int
        Machines.
    e_inf : ndarray
        The infinite bus's phasor (re, im), for the angle spread.
    opt : SimOptions
        Tolerances, step bounds, output spacing, the attempt limit.
    name : str
        The method's name, for messages.
    tol_field : str
        The option holding the method's rtol = atol.
    """
    nx, K = x0.size, integ.stages
    pieces = []
    x, h = x0.copy(), opt.rodas_h0
    run = {"stable": True, "reason": "stable to t_end", "guard": 0, "attempts": 0, "samples": 0}
    tol = getattr(opt, tol_field)
    for w in range(0, len(packed), K):
        ks = list(range(w, min(w + K, len(packed))))
        pad = ks + [ks[-1]] * (K - len(ks))
        p = np.concatenate([packed[k] for k in pad])
        c = np.array([bounds[k + 1] for k in pad] + [tol, tol, opt.rodas_h_max, opt.rodas_h0])
        s = np.concatenate([x, (bounds[w], min(h, opt.rodas_h0), 0.0, 0.0, 0.0)])
        rows, s = _window(integ, s, p, c, bounds, ks, nx, n, e_inf, opt, name, run)
        x, h = s[:nx], s[nx + 1]
        reached = min(int(s[nx + 4]), len(ks) - 1)     # the window's stage the run is in
        pieces += [_stage_points(integ, rows, j, s, packed[k], nx, bounds[k + 1])
                   for j, k in enumerate(ks[:reached + 1])]
        if not run["stable"]:
            break
    t, X, Y = _filled(pieces, integ.ndense, opt.rodas_dt_out)
    return [t], [X], [Y], run["stable"], run["reason"], run["guard"]


def _window(integ: AdaptiveIntegrator, s, p, c, bounds, ks, nx: int, n: int, e_inf,
            opt: SimOptions, name: str, run: dict):
    """Roll-out calls until the window of stages ``ks`` ends (or the run is lost): the accepted
    rows (t, x, y_x, xdot, dense, stage, dense_at) of every call, and the state reached."""
    rows, roll_size, tb = [], integ.attempts, bounds[ks[-1] + 1]
    def stage(s):                               # the stage s is in, for messages
        return f"stage {ks[min(int(s[nx + 4]), len(ks) - 1)] + 1} of {len(bounds) - 1}"
    while s[nx] < tb:
        if run["attempts"] >= opt.rodas_max_attempts:
            raise SolverError(f"{name}: no end after {run['attempts']:,} step attempts (the limit "
                              f"is {opt.rodas_max_attempts:,}), at t = {s[nx]:.6f} s with h = "
                              f"{s[nx + 1]:.3g} s ({stage(s)})")
        run["attempts"] += roll_size
        S, Y = integ.call(s, p, c)
        rows.append(accepted_rows(S, Y, s, nx, integ.ndense, DENSE_MIN * opt.rodas_dt_out,
                                  thin=GUARD_THIN))
        run["guard"] += guard_steps(Y, nx, integ.ndense)
        run["samples"] += rows[-1][0].size
        s = S[:, -1]
        bad = _lost(_with_column(rows[-1][1], s[:nx]), n, e_inf, opt.los_deg)
        if bad:
            run["stable"], run["reason"] = False, bad
            break
        _check_size(run, rows[-1][2].shape[0] + nx, opt, name, s[nx], lambda: stage(s))
        # a step below h_min while the window has not ended; not after an accepted step that
        # short (the last of a stage shorter than h_min: its successor starts from it)
        last_ok_short = Y[-3, -1] > 0.5 and Y[-1, -1] < opt.rodas_h_min
        if s[nx] < tb and not s[nx + 1] >= opt.rodas_h_min and not last_ok_short:
            raise SolverError(f"{name}: step size {s[nx + 1]:.3g} s below {opt.rodas_h_min:g} s at "
                              f"t = {s[nx]:.6f} s ({stage(s)}): the error test keeps failing there")
    if not rows:
        return None, s
    # the dense columns' positions among the accepted, counted over the whole window
    at = _positions([r[6] for r in rows], [r[0].size for r in rows])
    return [np.concatenate(v, axis=-1) for v in list(zip(*rows))[:6]] + [at], s


def _check_size(run: dict, per_sample: int, opt: SimOptions, name: str, t: float, where) -> None:
    """Refuse an adaptive run whose accepted steps so far hold more than
    ``opt.max_output_values`` numbers (the fill adds at most t_end / rodas_dt_out samples to
    them; RK4's runs are refused before they start); ``where()`` names the stage."""
    if run["samples"] * per_sample > opt.max_output_values:
        raise SolverError(f"{name}: {run['samples']:,} steps by t = {t:.6f} s ({where()}), "
                          f"{per_sample} numbers each: the run's output would exceed the limit "
                          f"of {opt.max_output_values:,} numbers (steps of "
                          f"{t / max(run['samples'], 1):.3g} s on average); use a shorter run or "
                          f"a larger max_output_values")


def _positions(parts, sizes):
    """Positions within consecutive blocks (of these sizes) as positions in their concatenation."""
    return np.concatenate([q + o for q, o in zip(parts, np.cumsum([0] + list(sizes[:-1])))])


def _stage_points(integ: AdaptiveIntegrator, rows, j: int, s, p, nx: int, t_b: float):
    """(t, X, F, Q, Y, Q_at) of the window's stage j (ending at t_b): its accepted steps' starts
    and its end (the next stage's first start, or the state reached; at t_b if the stages after
    it were too short to step), F = dX/dt there, Q the dense output
    of its steps that have one, Q_at their positions.  The stages are in time order, so each
    is a range of the rows (views, not copies)."""
    if rows is None:                            # a window of stages of no length
        ny = integ.f.function.size1_out(1)
        rows = (np.zeros(0), np.zeros((nx, 0)), np.zeros((ny, 0)), np.zeros((nx, 0)),
                np.zeros((integ.ndense, 0)), np.zeros(0, int), np.zeros(0, int))
    T, X, Yo, F, Q, k, at = rows
    a, b = np.searchsorted(k, j, "left"), np.searchsorted(k, j, "right")
    x = X[:, b] if b < k.size else s[:nx]
    t_end = T[b] if b < k.size else min(s[nx], t_b)
    qa, qb = np.searchsorted(at, a), np.searchsorted(at, b)
    f_end, y_end, _ = (np.asarray(v).ravel() for v in integ.f_call(x, p[:integ.n_p]))
    return (np.concatenate([T[a:b], [t_end]]), _with_column(X[:, a:b], x),
            _with_column(F[:, a:b], f_end), Q[:, qa:qb], _with_column(Yo[:, a:b], y_end),
            at[qa:qb] - a)


def _with_column(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """[M, v] for a matrix and a column (np.column_stack's general case costs more here)."""
    return np.concatenate([M, v.reshape(-1, 1)], axis=1)


def _filled(pieces, ndense: int, dt_out: float):
    """The stages' points filled to ``dt_out`` in one pass (a stage's end and the next one's
    start are a step of length 0: nothing is added there), each stage's end dropped but the
    last's."""
    t = np.concatenate([pc[0] for pc in pieces])
    X, Y = (np.hstack([pc[i] for pc in pieces]) for i in (1, 4))
    sizes = [pc[0].size for pc in pieces]
    ends = np.cumsum(sizes)[:-1] - 1
    if ndense:                                  # a step's column of Q (none: -1)
        Q = np.hstack([pc[3] for pc in pieces])
        cols = np.full(t.size - 1, -1)
        cols[_positions([pc[5] for pc in pieces], sizes)] = np.arange(Q.shape[1])
        t, Xs, Ys, real = polynomial_fill(t, X, Q, Y, dt_out, cols)
    else:
        t, Xs, Ys, real = hermite_fill(t, X, np.hstack([pc[2] for pc in pieces]), Y, dt_out)
    Ys[-1][~real] = 0.0                         # the guard flag: only at real steps
    if not ends.size:
        return t, Xs, Ys
    keep = np.ones(t.size, bool)
    keep[np.flatnonzero(real)[ends]] = False
    return t[keep], Xs[:, keep], Ys[:, keep]


def _spread_deg(delta_rows: np.ndarray, e_inf: np.ndarray, axis: int = 1) -> np.ndarray:
    """Largest angle between two internal nodes (machines and infinite bus), per row (deg;
    per column with ``axis=0``)."""
    a = math.atan2(e_inf[1], e_inf[0])
    return np.degrees(np.maximum(delta_rows.max(axis=axis), a) - np.minimum(delta_rows.min(axis=axis), a))


def _lost(Xcols: np.ndarray, n: int, e_inf: np.ndarray, los_deg: float) -> str:
    if not np.isfinite(Xcols).all():
        return "integration produced a non-finite state (run stopped)"
    spread = _spread_deg(Xcols[:n], e_inf, axis=0)
    if spread.max() > los_deg:
        k = int(np.argmax(spread > los_deg))
        return f"loss of synchronism: angle spread {spread[k]:.0f} deg > {los_deg:.0f} deg"
    return ""


def judged(t, X, Y, stable: bool, reason: str, n: int, e_inf, los_deg: float):
    """(t, X, Y, stable, reason) with the verdict checked on every returned sample (RK4's last
    state and the dense-output samples are in no test during the run) and a lost run cut at
    the first sample past the threshold.

    Parameters
    ----------
    t, X, Y : ndarray
        The samples' times, states (rows) and outputs (rows).
    stable, reason : bool, str
        The run's verdict so far.
    n : int
        Machines.
    e_inf : ndarray
        The infinite bus's phasor (re, im).
    los_deg : float
        The angle spread that counts as lost (deg).
    """
    if stable:
        bad = _lost(X.T, n, e_inf, los_deg)
        if bad:
            stable, reason = False, bad
    if not stable:
        k = _first_lost_index(X, n, e_inf, los_deg)
        t, X, Y = t[:k + 1], X[:k + 1], Y[:k + 1]
    return t, X, Y, stable, reason


def _first_lost_index(X: np.ndarray, n: int, e_inf: np.ndarray, los_deg: float) -> int:
    spread = _spread_deg(X[:, :n], e_inf)
    bad = ~np.isfinite(spread) | (spread > los_deg)
    return int(np.argmax(bad)) if bad.any() else X.shape[0] - 1
