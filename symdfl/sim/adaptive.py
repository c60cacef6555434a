"""Adaptive step attempts generated to C: step-size control and the limiter's kinks, shared by
the compiled Rodas4 (:mod:`.rosenbrock`) and Dormand-Prince 5(4) (:mod:`.dopri`) integrators.

A method supplies its *core*, ``(x, p, h) -> [x_new; error estimate; switching functions at
its stage points, in time order; bad; y_x; f0; dense]`` (``bad`` = 1 rejects the step whatever
its error, e.g. an unpivoted LU that failed; ``dense``: the coefficients of the method's own
dense output, if it has one, for :func:`polynomial_fill`).  :func:`attempt` wraps it into one step attempt on
the carried state ``s = [x; t; h; h_mem; rejected; k]``, so a roll-out of attempts is a chain
of calls (:func:`roll`); an attempt after the end of the last stage is skipped.

Stages: an attempt holds the parameters of ``stages`` consecutive network stages (k: the one
being integrated).  The attempt that reaches the end of stage k < stages − 1 goes on to stage
k + 1 with its first step min(h, h0), as a new stage starts (no kink memory, no rejection), so
a whole run of up to ``stages`` stages is one call of the roll-out (the small systems, where the
calls from Python cost as much as the steps).  Only stage k's core runs (a switch on k), and
the parameters are not copied per attempt, so the stages cost nothing while unused.

Step control (as in KPP / Hairer's RODAS and DOPRI5): h_new = h min(FAC_MAX, max(FAC_MIN,
SAFETY err^(-1/q))) with q the local order of the error estimate, h_new <= h after a rejection
and after the step that follows one, h <= h_max, and the last step of a stage shortened to land
on t_b.

Kinks: the right-hand side is non-smooth where a switching function (the excitation
limiter's) changes sign, and a step across a kink loses the method's order without the error
estimate noticing.  The switching functions are evaluated at the stage points (which
approximate x at t + alpha_i h) in time order; if one changes sign more than ``H_KINK``
before the step's end (piecewise-linear interpolation between stage points, so a sign change
in and out again inside the step is seen too), the step is rejected and retried to just past
the crossing, and the step the error control wanted is remembered and restored after the
kink (no regrowth from a tiny step).  The stage points are accurate to the tolerance, so a
step can end a hair past a crossing undetected.  After an accepted step, a switching function
heading for 0 is extrapolated from its last two stage points, and a next step that would
cross it ends just past the predicted crossing instead: most kinks are then passed without a
rejected attempt (the 39-bus robust run: 108 kink rejections in 456 attempts before, for 26
limiter switchings).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

SAFETY, FAC_MIN, FAC_MAX = 0.9, 0.2, 6.0
#: Up to this many states the step control is one flat SX function.
FLAT_MAX_STATES = 100
#: How far a step may reach past a kink (s).  A straddle of eps costs an error of about
#: |d(Ef_raw)/dt| eps^2 / (2 T'd0) in E'_q: ~5e-9 at 1e-5 s for the 39-bus loops (~1000 p.u./s);
#: measured on the 39-bus run with Rodas4 (delta error, attempts): 1e-5 -> 1.7e-7, 451;
#: 3e-6 -> 1.5e-7, 467.  With the crossings predicted (below) few steps are retried, so a
#: tighter rule costs little: on the synthetic ring's robust 5 s run against Radau at 1e-10,
#: 3e-6 -> 1e-6 took the error from 2.0e-7 to 1.0e-7 (n = 13), 3.5e-7 to 2.7e-7 (n = 39) and
#: 8.1e-7 to 7.2e-7 (n = 100), for 8 % more attempts at n = 39 and the same time.
H_KINK = 1e-6
#: A retry after a kink ends this many H_KINK past the interpolated crossing (always
#: shorter than the rejected step: a retry of the same length was rejected again, forever,
#: on the 39-bus case).
KINK_PAST = 0.25
#: A step aimed at a predicted crossing ends this far past it (s), as a retry does.
PREDICT_PAST = KINK_PAST * H_KINK
#: Where the law's singularity guard acts at a step's start (the law's divisor below
#: ``iq_guard`` in size, its sign kept: the law, and E_f, jump where the divisor crosses 0), a
#: step of up to this length (s) is taken without the error and kink tests, as a fixed-step
#: method takes it, and no shorter step is proposed: the right-hand side is discontinuous there,
#: so the error test could fail at every step size, and the run crawled (MATPOWER's 118-bus
#: case, typical machines, robust design: after 1,000,000 attempts and 258 s the run had reached
#: 1.03 s of 10 s, h ~3e-7 s, and was refused; RK4 at its 5.3e-5 s steps had the guard acting in
#: 60 % of them).  The guard's events are counted in the result.
H_GUARD = 5e-5


def start_and_stage(f: ca.Function, jac: ca.Function | None = None, *,
                     with_jacobian: bool = True) -> tuple[ca.Function, ca.Function]:
    """From f(x, p) -> (xdot, y_x, sw): the start of a step, (x, p) -> (xdot, y_x, sw, J) with
    J = d xdot / dx (``jac(x, p)`` if given, else CasADi's Jacobian of f, sharing f's
    subexpressions; without J if not ``with_jacobian``), and a stage, (x, p) -> (xdot, sw)
    (y_x is not needed there).  Shared by the methods' cores (:mod:`.rosenbrock`, :mod:`.dopri`).

    Parameters
    ----------
    f : casadi.Function
        The closed loop ``f(x, p) -> (xdot, y_x, sw)``.
    jac : casadi.Function, optional
        J(x, p) (default CasADi's Jacobian of f).
    with_jacobian : bool
        Whether the start returns J.
    """
    sym = ca.SX.sym if f.is_a("SXFunction") else ca.MX.sym
    x, p = sym("x", f.size1_in(0)), sym("p", f.size1_in(1))
    xdot, y_x, sw = f(x, p)
    J = [ca.jacobian(xdot, x) if jac is None else jac(x, p)] if with_jacobian else []
    start, stage = [xdot, y_x, sw, *J], [xdot, sw]
    if sym is ca.SX.sym:        # the same sin, cos and quotients once (the law repeats the plant's)
        start, stage = ca.cse(start), ca.cse(stage)
    return (ca.Function(f"{f.name()}_start", [x, p], start),
            ca.Function(f"{f.name()}_stage", [x, p], stage))


def _kink(sw, alpha, h_use, nsw: int):
    """(kink, tau): whether a switching function changes sign more than H_KINK before the
    step's end, and the first interpolated crossing time (h_use if none)."""
    T = type(h_use)
    crossed, tau = T.zeros(nsw), h_use * T.ones(nsw)
    for j in range(len(sw) - 1):
        a0, a1 = alpha[j], alpha[j + 1]
        here = (sw[j] * sw[j + 1] < 0) * (1 - crossed)
        t_j = h_use * (a0 + (a1 - a0) * sw[j] / (sw[j] - sw[j + 1] + 1e-300))
        tau = ca.if_else(here, t_j, tau)
        crossed = crossed + here
    tau = ca.mmin(tau)
    return ca.mmax(crossed) * (h_use - tau > H_KINK), tau


def _next_crossing(sw, alpha, h_use, nsw: int):
    """The step that ends PREDICT_PAST past the first predicted crossing of a switching
    function after the step (linear extrapolation of its last two stage points, ``sw`` as in
    :func:`_kink`; inf if none heads for 0)."""
    last, prev = sw[-1], sw[-2]
    rate = (last - prev) / ((alpha[-1] - alpha[-2]) * h_use)
    dist = ca.if_else(last * rate < 0, -last / (rate + 1e-300), np.inf * type(h_use).ones(nsw))
    return ca.fmax(H_KINK, ca.mmin(dist) + PREDICT_PAST)


def attempt(core: ca.Function, *, nx: int, ny: int, nsw: int, alpha, order: float,
            name: str, ndense: int = 0, stages: int = 1, guard: bool = False) -> ca.Function:
    """(s, p, c) -> (s_next, y): one step attempt of a method given by its core.

    ``s = [x; t; h; h_mem; rejected; k]`` (h_mem: the step the error control wanted before a
    kink shortened it, 0 if none; rejected: 1 after an attempt that failed the error test; k:
    the stage, 0 .. stages − 1); ``p = [p_0; ...; p_{stages-1}]`` the stages' parameters;
    ``c = [t_b(0) .. t_b(stages-1); rtol; atol; h_max; h0]`` with t_b the stages' ends.
    ``y = [y_x; xdot; dense; k; accepted; t; h_used]`` at the attempt's start (accepted = 1 if
    the step was taken, 0 if it was rejected; all zero but k once the run is done; dense: the
    method's dense-output coefficients, if any).

    Parameters
    ----------
    core : casadi.Function
        ``(x, p, h) -> [x_new; err; sw at the stage points; bad; y_x; f0; dense]`` (module
        docstring).
    nx, ny, nsw : int
        Sizes of the state, of y_x and of the switching functions.
    alpha : sequence of float
        The times, as fractions of the step, of the stage points whose switching functions
        the core returns (increasing).
    order : float
        The local order of the error estimate (the step-size exponent is -1/order).
    name : str
        The Function's name.
    ndense : int
        Length of the dense-output coefficients the core returns last (0: none).
    stages : int
        Network stages per call (module docstring).
    guard : bool
        y_x's last entry is the law's singularity-guard flag: where it is set at a step's
        start, steps of :data:`H_GUARD` are taken without the error and kink tests.
    """
    n_out, n_p = core.size1_out(0), core.size1_in(1)
    p = ca.MX.sym("p", n_p * stages)
    s, c = ca.MX.sym("s", nx + 5), ca.MX.sym("c", stages + 4)
    k = s[nx + 4]
    t_b = _select(k, [c[j] for j in range(stages)])
    h_use = ca.fmin(s[nx + 1], t_b - s[nx])
    # nothing is evaluated once the stage is done (short-circuited); only stage k's core runs
    out = ca.if_else(h_use > 1e-13, _staged(core, stages)(k, s[:nx], p, h_use),
                     ca.MX.zeros(n_out), True)
    # the step control: one flat SX function for small systems (as MX operations it cost about
    # 0.6 us per attempt on the three-machine example, half a step's work), MX operations on
    # vectors for large ones (flat, 100 machines gave an 18,000-line C function that doubled
    # gcc's time)
    ctl = _control(nx=nx, ny=ny, nsw=nsw, alpha=alpha, order=order, name=f"{name}_ctl",
                   ndense=ndense, n_out=n_out, sym=ca.SX.sym if nx <= FLAT_MAX_STATES else ca.MX.sym,
                   guard=guard)
    s_next, y = ctl(s[:nx + 4], ca.vertcat(t_b, c[stages:stages + 3]), out)
    # the end of stage k: on to the next, as a new stage starts
    on = (s_next[nx] >= t_b) * (k < stages - 1)
    s_next = ca.vertcat(s_next[:nx + 1], ca.if_else(on, ca.fmin(s_next[nx + 1], c[stages + 3]),
                                                    s_next[nx + 1]),
                        ca.if_else(on, ca.MX.zeros(2), s_next[nx + 2:nx + 4]), k + on)
    y = ca.vertcat(y[:-3], k, y[-3:])
    # once the last stage is done the whole attempt is skipped (a roll-out's tail costs ~nothing)
    live = ca.Function(f"{name}_live", [s, p, c], [s_next, y])
    idle = ca.Function(f"{name}_idle", [s, p, c],
                       [ca.vertcat(s[:nx], t_b, s[nx + 1:]),
                        ca.vertcat(ca.MX.zeros(y.size1() - 4), k, 0, s[nx], 0)])
    done = (t_b - s[nx] <= 1e-13) * (k >= stages - 1)       # the remainder, not h (above)
    s_next, y = ca.Function.conditional(f"{name}_skip", [live], idle)(done, s, p, c)
    return ca.Function(name, [s, p, c], [s_next, y], ["s", "p", "c"], ["s_next", "y"])


def _staged(core: ca.Function, stages: int):
    """(k, x, p, h) -> the core on stage k's slice of p (a switch: only that case runs)."""
    if stages == 1:
        return lambda k, x, p, h: core(x, p, h)
    n_p = core.size1_in(1)
    x, p, h = ca.MX.sym("x", core.size1_in(0)), ca.MX.sym("p", n_p * stages), ca.MX.sym("h")
    cases = [ca.Function(f"{core.name()}_{j}", [x, p, h], [core(x, p[j * n_p:(j + 1) * n_p], h)])
             for j in range(stages)]
    return ca.Function.conditional(f"{core.name()}_staged", cases[:-1], cases[-1])


def _select(k, items: list):
    """items[k] for a symbolic stage index k (exact: a chain of if_else, no arithmetic)."""
    out = items[-1]
    for j in reversed(range(len(items) - 1)):
        out = ca.if_else(k == j, items[j], out)
    return out


def _control(*, nx: int, ny: int, nsw: int, alpha, order: float, name: str, ndense: int,
             n_out: int, sym, guard: bool = False) -> ca.Function:
    """(s, c, core output) -> (s_next, y): the error test, the kink test and the next step."""
    s, c, out = sym("s", nx + 4), sym("c", 4), sym("out", n_out)
    x, t, h, h_mem, rejected = s[:nx], s[nx], s[nx + 1], s[nx + 2], s[nx + 3]
    t_b, rtol, atol, h_max = c[0], c[1], c[2], c[3]
    h_use = ca.fmin(h, t_b - t)
    live = h_use > 1e-13
    m = len(alpha)
    k = np.cumsum([0, nx, nx, m * nsw, 1, ny, nx, ndense])
    x_new, err_v, sw_all, bad, y_x, f0, dense = (out[k[i]:k[i + 1]] for i in range(7))
    scale = atol + rtol * ca.fmax(ca.fabs(x), ca.fabs(x_new))
    err = ca.sqrt(ca.sumsqr(err_v / scale) / nx)
    fac = ca.fmin(FAC_MAX, ca.fmax(FAC_MIN, SAFETY * err ** (-1 / order)))
    sw = [sw_all[j * nsw:(j + 1) * nsw] for j in range(m)]     # per stage point, in time order
    kink, tau = _kink(sw, alpha, h_use, nsw)
    bad = 1 - (bad < 0.5)                      # NaN counts as bad
    # where the law's guard acts at the start, a step of at most H_GUARD is taken as it is
    band = y_x[ny - 1] > 0.5 if guard else 0
    short = band * (h_use <= H_GUARD * (1 + 1e-9))
    kink = kink * (1 - short)
    ok = live * ca.logic_or(err <= 1, short) * (1 - kink) * (1 - bad)
    # the error control's next step; no growth right after an error rejection (Hairer's
    # RODAS: otherwise a step that failed is retried, passes small and grows back into the
    # failing size, over and over)
    h_err = h_use * ca.if_else(ok * (1 - rejected), fac, ca.fmin(fac, 1.0))
    # after a kink: aim just past the interpolated crossing (strictly shorter than the
    # rejected step, so retries progress), and remember the step the error control wanted
    h_next = ca.if_else(kink, ca.fmax(H_KINK, ca.fmin(h_err, tau + KINK_PAST * H_KINK)), h_err)
    h_next = ca.if_else(ok * (h_mem > 0), ca.fmax(h_next, h_mem), h_next)
    mem_next = ca.if_else(kink, ca.fmax(h_mem, ca.fmin(h_use * fac, h_max)), ca.if_else(ok, 0, h_mem))
    # after an accepted step: a switching function heading for 0 at the rate of its last two
    # stage points, and predicted to reach it within the next step, ends that step just past
    # the crossing (an early guess: a short accepted step, whose guess is closer; a late one:
    # the kink rejection above)
    h_next = ca.if_else(ok * (1 - band), ca.fmin(h_next, _next_crossing(sw, alpha, h_use, nsw)),
                        h_next)
    h_next = ca.if_else(bad, h_use * FAC_MIN, h_next)
    if guard:                                  # and no shorter step is proposed there
        h_next = ca.if_else(band * (1 - bad), ca.fmax(h_next, H_GUARD), h_next)
    h_next = ca.if_else(live, ca.fmin(h_next, h_max), h)
    # a remainder of the stage too short to step (at most 1e-13 s) is passed over: the state
    # cannot move in it (it had stalled the run until the attempt limit)
    # (the remainder, not h: a step that collapsed below it must not jump to the end)
    t_next = ca.if_else(t_b - t > 1e-13, ca.if_else(ok, ca.if_else(h_use >= t_b - t, t_b, t + h_use), t),
                        t_b)
    err_rejected = ca.if_else(live, (1 - ok) * (1 - kink), rejected)
    s_next = ca.vertcat(ca.if_else(ok, x_new, x), t_next, h_next, ca.if_else(live, mem_next, h_mem),
                        err_rejected)
    return ca.Function(name, [s, c, out], [s_next, ca.vertcat(y_x, f0, dense, ok, t, h_use * live)])


def roll(attempt: ca.Function, count: int) -> ca.Function:
    """``count`` attempts chained, p and c shared: (s0, p, c) -> (S, Y).  (Not a mapaccum,
    which copies p and c once per attempt: with the stages' parameters that cost as much as
    an attempt on the three-machine example.)

    Parameters
    ----------
    attempt : casadi.Function
        One attempt (:func:`attempt`).
    count : int
        Attempts per roll-out.
    """
    s0 = ca.MX.sym("s0", attempt.size1_in(0))
    p, c = ca.MX.sym("p", attempt.size1_in(1)), ca.MX.sym("c", attempt.size1_in(2))
    S, Y, s = [], [], s0
    for _ in range(count):
        s, y = attempt(s, p, c)
        S.append(s)
        Y.append(y)
    return ca.Function(f"{attempt.name()}_roll{count}", [s0, p, c], [ca.horzcat(*S), ca.horzcat(*Y)],
                       ["s0", "p", "c"], ["s", "y"])
