"""A compiled stiff integrator: Rodas4 with step-size control, generated to C.

The robust design's decentralized loops are fast (on the 39-bus case the fastest closed-loop
mode is about -5000 1/s), which limits the explicit RK4 of ``symdfl.sim.simulate`` to steps of
tens of microseconds.  Rodas4 (Hairer & Wanner, *Solving ODEs II*, 2nd ed., 1996, sec. IV.7;
coefficients as printed in KPP's Rosenbrock integrator, Sandu et al. 1997) is a linearly
implicit, L-stable, stiffly accurate Rosenbrock method of order 4 with an embedded order-3
solution: its step is set by the accuracy asked for, not by the fast mode.

One *attempt* is one CasADi Function, generated to C: the Jacobian of the closed loop
(CasADi's, exact, with the limiter clipped at x), W = I/(h gamma) - J factorized once, six
stages, the error estimate and the step-size update.  The state carried from attempt to
attempt is [x; t; h; h_mem; rejected], so a roll-out of attempts is a ``mapaccum`` like the
RK4 one; an attempt at the end of the stage (t = t_b) does nothing.

Factorization: for small systems (``lu="sx"``) an LU without pivoting written out in SX on
the sparsity of W (27 x 27 with 360 entries on the 39-bus case: 5263 instructions, each solve
1539); it is checked by the residual of the first stage's solve, and a step whose residual
exceeds ``LU_RESIDUAL`` (or is NaN: a zero pivot) is rejected and shortened (as h -> 0,
W -> I/(h gamma), for which no pivoting is needed).  For large systems (``lu="qr"``)
CasADi's sparse QR (generates code; slower, no pivoting issue).

Step control (as in KPP / Hairer's RODAS): h_new = h min(FAC_MAX, max(FAC_MIN,
SAFETY err^(-1/4))), h_new <= h after a rejection and after the step that follows one,
h <= h_max, and the last step of a stage shortened to land on t_b.

Kinks: the right-hand side is non-smooth where a switching function (the excitation
limiter's) changes sign, and a step across a kink loses the method's order without the error
estimate noticing.  The switching functions are evaluated at the stage points (which
approximate x at t + alpha_i h) in time order; if one changes sign more than ``H_KINK``
before the step's end (piecewise-linear interpolation between stage points, so a sign change
in and out again inside the step is seen too), the step is rejected and retried to just past
the crossing, and the step the error control wanted is remembered and restored after the
kink (no regrowth from a tiny step).  The stage points are accurate to the tolerance, so a
step can end a hair past a crossing undetected.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import DataError

#: Rodas4: stage weights A (row-wise strictly lower), C, solution M, error E, gamma.
GAMMA = 0.25
_A = (1.544, 0.9466785280815826, 0.2557011698983284, 3.314825187068521, 2.896124015972201,
      0.9986419139977817, 1.221224509226641, 6.019134481288629, 12.53708332932087,
      -0.6878860361058950, 1.221224509226641, 6.019134481288629, 12.53708332932087,
      -0.6878860361058950, 1.0)
_C = (-5.6688, -2.430093356833875, -0.2063599157091915, -0.1073529058151375, -9.594562251023355,
      -20.47028614809616, 7.496443313967647, -10.24680431464352, -33.99990352819905,
      11.70890893206160, 8.083246795921522, -7.981132988064893, -31.52159432874371,
      16.31930543123136, -6.058818238834054)
_M = (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 1.0)
_E = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
STAGES = 6
#: Rodas4's stage times as fractions of the step (the stage points approximate x there).
_ALPHA = (0.0, 0.386, 0.21, 0.63, 1.0, 1.0)
#: Stages whose switching functions locate kinks, in time order (stage 6's point is the
#: embedded solution, near x_new).
_SW_STAGES = (0, 2, 1, 3, 5)
ORDER_EST = 4.0          # local order of the error estimate (min of the two orders + 1)
SAFETY, FAC_MIN, FAC_MAX = 0.9, 0.2, 6.0
#: How far a step may reach past a kink (s).  A straddle of eps costs an error of about
#: |d(Ef_raw)/dt| eps^2 / (2 T'd0) in E'_q: ~5e-9 at 1e-5 s for the 39-bus loops (~1000 p.u./s);
#: measured on the 39-bus run (delta error, attempts): 1e-5 -> 1.7e-7, 451; 3e-6 -> 1.5e-7, 467.
H_KINK = 3e-6
#: A retry after a kink ends this many H_KINK past the interpolated crossing (always
#: shorter than the rejected step: a retry of the same length was rejected again, forever,
#: on the 39-bus case).
KINK_PAST = 0.25
#: Largest relative residual |W k1 - f0|_inf / |f0|_inf of the unpivoted LU.
LU_RESIDUAL = 1e-8


def _lower(vals, i, j):
    """Entry (i, j), i > j >= 0, of a strictly lower-triangular table stored row-wise."""
    return vals[i * (i - 1) // 2 + j]


def lu_functions(sp: ca.Sparsity, name: str) -> tuple[ca.Function, ca.Function]:
    """(factor, solve) for matrices of sparsity ``sp``: LU without pivoting written out in SX
    (structural zeros stay zero, so fill is only where elimination creates it).
    ``factor(W) -> F`` packs L (unit, below the diagonal) and U; ``solve(F, b) -> W^-1 b``.

    Parameters
    ----------
    sp : casadi.Sparsity
        The matrix's sparsity (with its diagonal).
    name : str
        Prefix of the Functions' names.
    """
    nx = sp.size1()
    Wsym = ca.SX.sym("W", sp)
    A = [[Wsym[i, j] for j in range(nx)] for i in range(nx)]
    for k in range(nx):
        for i in range(k + 1, nx):
            if A[i][k].is_zero():
                continue
            A[i][k] = A[i][k] / A[k][k]
            for j in range(k + 1, nx):
                if not A[k][j].is_zero():
                    A[i][j] = A[i][j] - A[i][k] * A[k][j]
    F = ca.vertcat(*[ca.horzcat(*row) for row in A])
    factor = ca.Function(f"{name}_lu", [Wsym], [ca.densify(F)])
    Fs, b = ca.SX.sym("F", nx, nx), ca.SX.sym("b", nx)
    y = []
    for i in range(nx):       # forward: L y = b
        acc = b[i]
        for j in range(i):
            if not A[i][j].is_zero():
                acc = acc - Fs[i, j] * y[j]
        y.append(acc)
    z = [None] * nx
    for i in reversed(range(nx)):   # backward: U z = y
        acc = y[i]
        for j in range(i + 1, nx):
            if not A[i][j].is_zero():
                acc = acc - Fs[i, j] * z[j]
        z[i] = acc / Fs[i, i]
    solve = ca.Function(f"{name}_lusolve", [Fs, b], [ca.vertcat(*z)])
    return factor, solve


def _start_and_stage(f: ca.Function, jac: ca.Function | None = None) -> tuple[ca.Function, ca.Function]:
    """From f(x, p) -> (xdot, y_x, sw): the start of a step, (x, p) -> (xdot, y_x, sw, J) with
    J = d xdot / dx (``jac(x, p)`` if given, else CasADi's Jacobian of f, sharing f's
    subexpressions), and a stage, (x, p) -> (xdot, sw) (y_x is not needed there)."""
    sym = ca.SX.sym if f.is_a("SXFunction") else ca.MX.sym
    x, p = sym("x", f.size1_in(0)), sym("p", f.size1_in(1))
    xdot, y_x, sw = f(x, p)
    J = ca.jacobian(xdot, x) if jac is None else jac(x, p)
    start = ca.Function(f"{f.name()}_start", [x, p], [xdot, y_x, sw, J])
    stage = ca.Function(f"{f.name()}_stage", [x, p], [xdot, sw])
    return start, stage


def _rodas4_core(f: ca.Function, lu: str, jac: ca.Function | None = None) -> ca.Function:
    """(x, p, h) -> [x_new; error estimate; switching functions at the stage points; LU
    residual; y_x; f0]: the six stages of one Rodas4 step with W = I/(h gamma) - J."""
    nx, n_p = f.size1_in(0), f.size1_in(1)
    start, stage = _start_and_stage(f, jac)
    x, p, h = ca.MX.sym("x", nx), ca.MX.sym("p", n_p), ca.MX.sym("h")
    f0, y_x, sw0, J = start(x, p)
    sp = J.sparsity() + ca.Sparsity.diag(nx)
    W = ca.MX.eye(nx) / (h * GAMMA) - J
    if lu == "sx":
        factor, lsolve = lu_functions(sp, f"{f.name()}_w")
        F = factor(ca.project(W, sp))
        solve = lambda b: lsolve(F, b)          # noqa: E731
    elif lu == "qr":
        solve = lambda b: ca.solve(W, b, "qr")  # noqa: E731
    else:
        raise DataError(f"lu: 'sx' or 'qr', got {lu!r}")
    K, sw_st = [], {0: sw0}
    for i in range(STAGES):
        if i == 0:
            rhs = f0
        else:
            xi = x + sum(_lower(_A, i, j) * K[j] for j in range(i))
            fi, sw_st[i] = stage(xi, p)
            rhs = fi + sum(_lower(_C, i, j) / h * K[j] for j in range(i))
        K.append(solve(rhs))
    res = ca.norm_inf(ca.mtimes(W, K[0]) - f0) / (ca.norm_inf(f0) + 1e-300)
    x_new = x + sum(m * k for m, k in zip(_M, K, strict=True) if m != 0.0)
    err_v = sum(e * k for e, k in zip(_E, K, strict=True) if e != 0.0)
    return ca.Function(f"{f.name()}_rodas4_core", [x, p, h],
                       [ca.vertcat(x_new, err_v, *(sw_st[i] for i in _SW_STAGES), res, y_x, f0)])


def rodas4_attempt(f: ca.Function, *, lu: str = "sx", jac: ca.Function | None = None) -> ca.Function:
    """(s, p, c) -> (s_next, y): one step attempt.

    ``f(x, p) -> (xdot, y_x, sw)``: the closed loop, its outputs at x and its switching
    functions (its Jacobian in x is CasADi's).  ``s = [x; t; h; h_mem; rejected]`` (h_mem:
    the step the error control wanted before a kink shortened it, 0 if none; rejected: 1
    after an attempt that failed the error test);
    ``c = [t_b, rtol, atol, h_max]``.  ``y = [y_x; xdot; accepted; t; h_used]`` at the
    attempt's start (accepted = 1 if the step was taken, 0 if it was rejected; all zero once
    the stage is done, t = t_b).

    Parameters
    ----------
    f : casadi.Function
        The closed loop ``f(x, p) -> (xdot, y_x, sw)``.
    lu : {"sx", "qr"}
        The linear solve: LU written out in SX, or CasADi's sparse QR.
    jac : casadi.Function, optional
        J(x, p) = d xdot / dx (default CasADi's Jacobian of f).
    """
    nx = f.size1_in(0)
    ny, nsw = f.size1_out(1), f.size1_out(2)
    core = _rodas4_core(f, lu, jac)
    p = ca.MX.sym("p", f.size1_in(1))
    s, c = ca.MX.sym("s", nx + 4), ca.MX.sym("c", 4)
    x, t, h, h_mem, rejected = s[:nx], s[nx], s[nx + 1], s[nx + 2], s[nx + 3]
    t_b, rtol, atol, h_max = c[0], c[1], c[2], c[3]
    h_use = ca.fmin(h, t_b - t)
    live = h_use > 1e-13
    # nothing is evaluated once the stage is done (short-circuited)
    out = ca.if_else(live, core(x, p, h_use), ca.MX.zeros(core.size1_out(0)), True)
    m = len(_SW_STAGES)
    k = np.cumsum([0, nx, nx, m * nsw, 1, ny, nx])
    x_new, err_v, sw_all, res, y_x, f0 = (out[k[i]:k[i + 1]] for i in range(6))
    scale = atol + rtol * ca.fmax(ca.fabs(x), ca.fabs(x_new))
    err = ca.sqrt(ca.sumsqr(err_v / scale) / nx)
    fac = ca.fmin(FAC_MAX, ca.fmax(FAC_MIN, SAFETY * err ** (-1 / ORDER_EST)))
    # kinks: the switching functions at the stage points (in time order) change sign, the
    # first crossing (piecewise-linear in time between stage points) more than H_KINK before
    # the step's end; a sign change in and out again inside the step is seen too
    sw = [sw_all[j * nsw:(j + 1) * nsw] for j in range(m)]
    crossed, tau = ca.MX.zeros(nsw), h_use * ca.MX.ones(nsw)
    for j in range(m - 1):
        a0, a1 = _ALPHA[_SW_STAGES[j]], _ALPHA[_SW_STAGES[j + 1]]
        here = (sw[j] * sw[j + 1] < 0) * (1 - crossed)
        t_j = h_use * (a0 + (a1 - a0) * sw[j] / (sw[j] - sw[j + 1] + 1e-300))
        tau = ca.if_else(here, t_j, tau)
        crossed = crossed + here
    tau = ca.mmin(tau)
    kink = ca.mmax(crossed) * (h_use - tau > H_KINK)
    bad_lu = 1 - (res <= LU_RESIDUAL)          # NaN (a zero pivot) counts as bad
    ok = live * (err <= 1) * (1 - kink) * (1 - bad_lu)
    # the error control's next step; no growth right after an error rejection (Hairer's
    # RODAS: otherwise a step that failed is retried, passes small and grows back into the
    # failing size, over and over)
    h_err = h_use * ca.if_else(ok * (1 - rejected), fac, ca.fmin(fac, 1.0))
    # after a kink: aim just past the interpolated crossing (strictly shorter than the
    # rejected step, so retries progress), and remember the step the error control wanted
    h_next = ca.if_else(kink, ca.fmax(H_KINK, ca.fmin(h_err, tau + KINK_PAST * H_KINK)), h_err)
    h_next = ca.if_else(ok * (h_mem > 0), ca.fmax(h_next, h_mem), h_next)
    mem_next = ca.if_else(kink, ca.fmax(h_mem, ca.fmin(h_use * fac, h_max)), ca.if_else(ok, 0, h_mem))
    h_next = ca.if_else(bad_lu, h_use * FAC_MIN, h_next)
    h_next = ca.if_else(live, ca.fmin(h_next, h_max), h)
    t_next = ca.if_else(ok, ca.if_else(h_use >= t_b - t, t_b, t + h_use), t)
    err_rejected = ca.if_else(live, (1 - ok) * (1 - kink), rejected)
    s_next = ca.vertcat(ca.if_else(ok, x_new, x), t_next, h_next, ca.if_else(live, mem_next, h_mem),
                        err_rejected)
    return ca.Function(f"{f.name()}_rodas4", [s, p, c],
                       [s_next, ca.vertcat(y_x, f0, ok, t, h_use * live)], ["s", "p", "c"],
                       ["s_next", "y"])


def roll(attempt: ca.Function, count: int) -> ca.Function:
    """``count`` attempts (mapaccum), p and c shared: (s0, p, c) -> (S, Y).

    Parameters
    ----------
    attempt : casadi.Function
        One attempt (:func:`rodas4_attempt`).
    count : int
        Attempts per roll-out.
    """
    acc = attempt.mapaccum(f"{attempt.name()}_acc{count}", count)
    s0 = ca.MX.sym("s0", attempt.size1_in(0))
    p, c = ca.MX.sym("p", attempt.size1_in(1)), ca.MX.sym("c", 4)
    S, Y = acc(s0, ca.repmat(p, 1, count), ca.repmat(c, 1, count))
    return ca.Function(f"{attempt.name()}_roll{count}", [s0, p, c], [S, Y],
                       ["s0", "p", "c"], ["s", "y"])


def accepted_rows(S: np.ndarray, Y: np.ndarray, s_start: np.ndarray, nx: int):
    """Of a roll-out's columns, the accepted attempts: (t, x, y_x, xdot) at each one's start.

    Parameters
    ----------
    S, Y : ndarray
        The roll-out's states and outputs (columns).
    s_start : ndarray
        The state before the roll-out.
    nx : int
        The closed loop's state dimension.
    """
    ok = Y[-3] > 0.5
    starts = np.column_stack([s_start, S[:, :-1]])[:, ok]
    return Y[-2, ok], starts[:nx], Y[:-3 - nx, ok], Y[-3 - nx:-3, ok]


def hermite_basis(s):
    """The cubic Hermite basis (h00, h10, h01, h11) at s in [0, 1] (numpy or CasADi):
    x(s) = h00 x0 + h10 h f0 + h01 x1 + h11 h f1 on a step of length h.

    Parameters
    ----------
    s : float, ndarray or casadi expression
        The position in the step, in [0, 1].
    """
    return (2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s,
            -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2)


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
    gaps = np.diff(t)
    m = np.maximum(np.ceil(gaps / dt_out - 1e-9).astype(int) - 1, 0)
    if not m.any():
        return t, X, Yo, np.ones(t.size, bool)
    i = np.repeat(np.arange(gaps.size), m)                 # interval of each added point
    j = np.arange(i.size) - np.repeat(np.cumsum(m) - m, m)  # its index inside the interval
    s = (j + 1) / (m[i] + 1)
    h = gaps[i]
    h00, h10, h01, h11 = hermite_basis(s)
    Xa = X[:, i] * h00 + F[:, i] * (h10 * h) + X[:, i + 1] * h01 + F[:, i + 1] * (h11 * h)
    Ya = Yo[:, i] * (1 - s) + Yo[:, i + 1] * s
    # original point k goes after the points added in the intervals before it
    pos_orig = np.arange(t.size) + np.r_[0, np.cumsum(m)]
    N = t.size + i.size
    is_add = np.ones(N, bool)
    is_add[pos_orig] = False
    pos_add = np.flatnonzero(is_add)
    tt, real = np.empty(N), np.zeros(N, bool)
    XX, YY = np.empty((X.shape[0], N)), np.empty((Yo.shape[0], N))
    tt[pos_orig], XX[:, pos_orig], YY[:, pos_orig], real[pos_orig] = t, X, Yo, True
    tt[pos_add], XX[:, pos_add], YY[:, pos_add] = t[i] + h * s, Xa, Ya
    return tt, XX, YY, real
