"""Fixed-step RK4 steps of the closed loop, with the excitation limiter's switches located.

The limiter makes the right-hand side non-smooth; a fixed step that straddles a switch loses
RK4's order.  :func:`switched_step` integrates with every machine's limiter mode frozen and
splits the step at the first switch (regula falsi on the step's cubic Hermite interpolant),
nested up to a depth; the split branches are short-circuited in the generated code.
"""

from __future__ import annotations

import casadi as ca

from ..symbolic.closedloop import Layout
from .samples import hermite_basis


def _rk4(rhs: ca.Function, x, h, p, m, first=None):
    """One RK4 step with modes m: (x_next, guard in any stage, k1, Ef_raw at x).
    ``first = (k1, g1, e0)`` reuses an evaluation at x already made."""
    k1, *_, g1, e0 = rhs(x, p, m) if first is None else (first[0], None, None, None, first[1], first[2])
    k2, *_, g2, _ = rhs(x + h / 2 * k1, p, m)
    k3, *_, g3, _ = rhs(x + h / 2 * k2, p, m)
    k4, *_, g4, _ = rhs(x + h * k3, p, m)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), ca.fmax(ca.fmax(g1, g2), ca.fmax(g3, g4)), k1, e0


def rk4_step(rhs: ca.Function, n: int) -> ca.Function:
    """One RK4 step with the physical limiter: (x, h, p) -> (x_next, y), y = [Pe; Vt; Ef; guard]
    at x (guard: 1 if the singularity guard acted in any of the four stages).

    Parameters
    ----------
    rhs : casadi.Function
        The closed loop (:func:`symdfl.symbolic.closedloop.closed_loop`).
    n : int
        Machines.

    Returns
    -------
    casadi.Function
    """
    x, h, p = ca.MX.sym("x", rhs.size1_in(0)), ca.MX.sym("h"), ca.MX.sym("p", Layout(n).size)
    clip = ca.DM.ones(n) * 2
    _, Pe, Vt, Ef, _, _ = rhs(x, p, clip)
    x_next, g, _, _ = _rk4(rhs, x, h, p, clip)
    return ca.Function(f"{rhs.name()}_rk4", [x, h, p], [x_next, ca.vertcat(Pe, Vt, Ef, g * (h > 0))],
                       ["x", "h", "p"], ["x_next", "y"])


def _frozen(m):
    """Mode passed to the right-hand side: at a limit stays at it; inside, the physical
    (clipped) limiter, so that a switch the endpoint test misses (out and back within one
    step) is straddled, not integrated with an unclipped E_f."""
    return ca.if_else(m == 0, 2, m)


def _located_step(rhs: ca.Function, n: int, depth: int, iters: int, *,
                  given_k1: bool = False) -> ca.Function:
    """(x, h, p, m[, k1, g1, e0]) -> [x_next; guard]: RK4 from x with start modes m,
    splitting at up to ``depth`` limiter switches (regula falsi on the cubic Hermite
    interpolant of the step).  With ``given_k1`` the evaluation at x is an input (the
    caller already made it: at the start mode it equals the clipped right-hand side).
    Locating and splitting are one short-circuited branch: a step without a switch costs
    the RK4 stages and one evaluation at its end."""
    lay, nx = Layout(n), rhs.size1_in(0)
    x, h, p, m = ca.MX.sym("x", nx), ca.MX.sym("h"), ca.MX.sym("p", lay.size), ca.MX.sym("m", n)
    extra = [ca.MX.sym("k1", nx), ca.MX.sym("g1"), ca.MX.sym("e0", n)] if given_k1 else []
    P = lay.unpack(p)
    r0 = _frozen(m)
    x1, g1, f0, e0 = _rk4(rhs, x, h, p, r0, extra or None)
    if depth == 0:
        return ca.Function(f"located0_{n}", [x, h, p, m, *extra], [ca.vertcat(x1, g1)])
    f1, *_, e1 = rhs(x1, p, r0)
    m1 = _mode(e1, P["Ef_min"], P["Ef_max"])
    split = _locate_and_split(rhs, n, depth, iters)
    out = ca.if_else(ca.mmax(m1 != m), split(x, h, p, m, x1, f0, f1, e0, e1, m1),
                     ca.vertcat(x1, g1), True)
    return ca.Function(f"located{depth}_{n}{'k' if given_k1 else ''}", [x, h, p, m, *extra], [out])


def _locate_and_split(rhs: ca.Function, n: int, depth: int, iters: int) -> ca.Function:
    """The branch of a step in which some limiter mode changed: (x, h, p, m, x1, f0, f1, e0,
    e1, m1) -> [x_next; guard]."""
    lay, nx = Layout(n), rhs.size1_in(0)
    x, x1, f0, f1 = (ca.MX.sym(nm, nx) for nm in ("x", "x1", "f0", "f1"))
    h, p = ca.MX.sym("h"), ca.MX.sym("p", lay.size)
    m, e0, e1, m1 = (ca.MX.sym(nm, n) for nm in ("m", "e0", "e1", "m1"))
    P = lay.unpack(p)
    lo, hi = P["Ef_min"], P["Ef_max"]
    r0 = _frozen(m)
    changed = m1 != m
    # the limit being crossed; the earliest switching machine by linear interpolation
    L = ca.if_else((m > 0.5) + ((m == 0) * (m1 > 0.5)), hi, lo)
    sa_v, sb_v = e0 - L, e1 - L
    t_lin = ca.if_else(changed, ca.fmin(ca.fmax(h * sa_v / (sa_v - sb_v + 1e-300), 0), h),
                       ca.repmat(h, n, 1))
    first = changed * (t_lin <= ca.mmin(t_lin))
    k = first / ca.fmax(ca.sum1(first), 1)            # one-hot (ties share equally)
    sa, sb = ca.dot(k, sa_v), ca.dot(k, sb_v)
    a, b = ca.MX(0), h

    def hermite(t):                      # cubic Hermite on [0, h]
        h00, h10, h01, h11 = hermite_basis(t / h)
        return h00 * x + h10 * h * f0 + h01 * x1 + h11 * h * f1

    # regula falsi on that machine's switching function (one evaluation per iteration)
    for _ in range(iters):
        t = ca.fmin(ca.fmax(a - sa * (b - a) / (sb - sa + 1e-300), a), b)
        st = ca.dot(k, rhs(hermite(t), p, r0)[5] - L)
        same = (st * sa) > 0
        a, sa = ca.if_else(same, t, a), ca.if_else(same, st, sa)
        b, sb = ca.if_else(same, b, t), ca.if_else(same, sb, st)
    tau = ca.fmin(ca.fmax(a - sa * (b - a) / (sb - sa + 1e-300), 0), h)
    # just past the crossed limit: from a limit into the range, or from the range onto the
    # limit in the direction of m1 (not m1 itself: the step may cross the whole range)
    beyond = ca.if_else(m == 0, ca.sign(m1), 0)
    m_after = ca.if_else(first, beyond, m)
    # the split: up to the switch with the old modes, then the rest (which may switch again)
    xa, ga, _, _ = _rk4(rhs, x, tau, p, r0)
    rest = _located_step(rhs, n, depth - 1, iters)(xa, h - tau, p, m_after)
    return ca.Function(f"split{depth}_{n}", [x, h, p, m, x1, f0, f1, e0, e1, m1],
                       [ca.vertcat(rest[:nx], ca.fmax(ga, rest[nx]))])


def _mode(e, lo, hi):
    return (e > hi) - (e < lo)


def switched_step(rhs: ca.Function, n: int, *, depth: int, iters: int = 3) -> ca.Function:
    """RK4 step that splits at excitation-limiter switches inside it.

    The limiter makes the right-hand side non-smooth; a fixed step that straddles a switch
    loses RK4's order.  Here each step is integrated with every machine's limiter mode frozen
    (at the upper limit, at the lower limit, or inside the limits).  If a mode differs at the
    end, the machine that switches first (by linear interpolation of its switching function)
    is picked and its switching time located by regula falsi on the cubic Hermite
    interpolant of the step, and the step is redone in two parts, the second of which
    may split again (up to ``depth`` switches per step; ``iters`` regula falsi iterations
    locate each).  Split branches are
    short-circuited (evaluated only when a switch happens).

    Parameters
    ----------
    rhs : casadi.Function
        The closed loop (:func:`symdfl.symbolic.closedloop.closed_loop`).
    n : int
        Machines.
    depth : int
        Switches located per step, at most.
    iters : int
        Regula falsi iterations per switch.

    Returns
    -------
    casadi.Function
        ``(x, h, p) -> (x_next, y)``.
    """
    lay, nx = Layout(n), rhs.size1_in(0)
    x, h, p = ca.MX.sym("x", nx), ca.MX.sym("h"), ca.MX.sym("p", lay.size)
    P = lay.unpack(p)
    k1, Pe, Vt, Ef, g1, e0 = rhs(x, p, ca.DM.ones(n) * 2)
    m0 = _mode(e0, P["Ef_min"], P["Ef_max"])
    full = _located_step(rhs, n, depth, iters, given_k1=True)
    # padding steps (h = 0) of a roll-out cost nothing: short-circuit them
    out = ca.if_else(h > 0, full(x, h, p, m0, k1, g1, e0), ca.vertcat(x, 0), True)
    x_next, g = out[:nx], out[nx]
    return ca.Function(f"{rhs.name()}_rk4s", [x, h, p],
                       [x_next, ca.vertcat(Pe, Vt, Ef, g * (h > 0))], ["x", "h", "p"], ["x_next", "y"])
