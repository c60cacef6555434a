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
attempt is [x; t; h; h_mem; rejected; stage], so a roll-out of attempts is a chain of calls
(:func:`.adaptive.roll`), through up to ``SimOptions.rodas_stages`` network stages; an attempt
after the end of the last stage does nothing.

Factorization: for small systems (``lu="sx"``) an LU without pivoting written out in SX on
the sparsity of W (27 x 27 with 360 entries on the 39-bus case: 5263 instructions, each solve
1539); it is checked by the residual of the first stage's solve, and a step whose residual
exceeds ``LU_RESIDUAL`` (or is NaN: a zero pivot) is rejected and shortened (as h -> 0,
W -> I/(h gamma), for which no pivoting is needed).  For large systems (``lu="network"``)
W's structure, block-diagonal machines plus the network, reduces the dense part to 2n x 2n,
inverted once per attempt by CasADi's QR (:mod:`.netsolve`; checked by the same residual);
``lu="qr"`` (CasADi's QR of the whole W at every stage) is kept as its reference.

Step control and the limiter's kinks: :mod:`.adaptive` (shared with the explicit Dormand-Prince
integrator).
"""

from __future__ import annotations

import casadi as ca

from ..errors import DataError
from .adaptive import attempt, start_and_stage
from .netsolve import network_solver, sparse_network_solver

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


def _rodas4_core(f: ca.Function, lu: str, jac: ca.Function | None = None,
                 pattern: tuple | None = None) -> ca.Function:
    """(x, p, h) -> [x_new; error estimate; switching functions at the stage points; bad (the
    LU's residual too large); y_x; f0]: the six stages of one Rodas4 step with W = I/(h gamma) - J.
    With ``lu="sparse"`` p is f's parameters followed by the stage's sparse network values."""
    nx, n_p = f.size1_in(0), f.size1_in(1)
    if lu not in ("sx", "qr", "network", "sparse"):
        raise DataError(f"lu: 'sx', 'qr', 'network' or 'sparse', got {lu!r}")
    n_q = 2 * len(pattern[1]) + 4 * len(pattern[3]) if lu == "sparse" else 0
    x, p_all, h = ca.MX.sym("x", nx), ca.MX.sym("p", n_p + n_q), ca.MX.sym("h")
    p = p_all[:n_p] if n_q else p_all
    if lu in ("network", "sparse"):             # jac gives J's factors (module netsolve)
        start, stage = start_and_stage(f, with_jacobian=False)
        f0, y_x, sw0 = start(x, p)
        solve, apply = (network_solver(*jac(x, p), 1 / (h * GAMMA)) if lu == "network" else
                        sparse_network_solver(*jac(x, p), 1 / (h * GAMMA), p_all[n_p:], pattern))
    else:
        start, stage = start_and_stage(f, jac)
        f0, y_x, sw0, J = start(x, p)
        W = ca.MX.eye(nx) / (h * GAMMA) - J
        apply = lambda z: ca.mtimes(W, z)       # noqa: E731
        if lu == "sx":
            sp = J.sparsity() + ca.Sparsity.diag(nx)
            factor, lsolve = lu_functions(sp, f"{f.name()}_w")
            F = factor(ca.project(W, sp))
            solve = lambda b: lsolve(F, b)      # noqa: E731
        else:
            solve = lambda b: ca.solve(W, b, "qr")  # noqa: E731
    K, sw_st = [], {0: sw0}
    for i in range(STAGES):
        if i == 0:
            rhs = f0
        else:
            xi = x + sum(_lower(_A, i, j) * K[j] for j in range(i))
            fi, sw_st[i] = stage(xi, p)
            rhs = fi + sum(_lower(_C, i, j) / h * K[j] for j in range(i))
        K.append(solve(rhs))
    res = ca.norm_inf(apply(K[0]) - f0) / (ca.norm_inf(f0) + 1e-300)
    bad = 1 - (res <= LU_RESIDUAL)             # NaN (a zero pivot) counts as bad
    x_new = x + sum(m * k for m, k in zip(_M, K, strict=True) if m != 0.0)
    err_v = sum(e * k for e, k in zip(_E, K, strict=True) if e != 0.0)
    return ca.Function(f"{f.name()}_rodas4_core", [x, p_all, h],
                       [ca.vertcat(x_new, err_v, *(sw_st[i] for i in _SW_STAGES), bad, y_x, f0)])


def rodas4_attempt(f: ca.Function, *, lu: str = "sx", jac: ca.Function | None = None,
                   pattern: tuple | None = None, stages: int = 1, guard: bool = False) -> ca.Function:
    """(s, p, c) -> (s_next, y): one Rodas4 step attempt (:func:`symdfl.sim.adaptive.attempt`).

    Parameters
    ----------
    f : casadi.Function
        The closed loop ``f(x, p) -> (xdot, y_x, sw)``: its outputs at x and its switching
        functions (its Jacobian in x is CasADi's unless ``jac`` is given).
    lu : {"sx", "qr", "network", "sparse"}
        The linear solve: LU written out in SX, CasADi's sparse QR, or through the network's
        structure (:mod:`.netsolve`; then ``jac`` gives J's factors): the reduced network's
        dense 2n x 2n matrix inverted, or the unreduced network's sparse one factorized.
    jac : casadi.Function, optional
        J(x, p) = d xdot / dx (default CasADi's Jacobian of f), or with ``lu="network"`` or
        ``"sparse"`` (x, p) -> (Jx, JI, De, G, B).
    pattern : tuple, optional
        With ``lu="sparse"``: the network's pattern
        (:attr:`symdfl.grid.busnetwork.BusNetworks.pattern`); the attempt's p is then f's
        parameters followed by the stage's values (:func:`.netsolve.sparse_network_solver`).
    stages : int
        Network stages per call (:func:`symdfl.sim.adaptive.attempt`).
    guard : bool
        y_x's last entry is the law's guard flag (:func:`symdfl.sim.adaptive.attempt`).
    """
    if (lu == "sparse") != (pattern is not None):
        raise DataError("pattern: given with lu='sparse', and only then")
    return attempt(_rodas4_core(f, lu, jac, pattern), nx=f.size1_in(0), ny=f.size1_out(1),
                   nsw=f.size1_out(2), alpha=[_ALPHA[i] for i in _SW_STAGES], order=ORDER_EST,
                   name=f"{f.name()}_rodas4", stages=stages, guard=guard)
