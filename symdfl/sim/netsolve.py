"""The linear solve of Rosenbrock steps through the network's structure (Woodbury).

Rodas4 factorizes W = c I - J (c = 1/(h gamma)) at every attempt and solves six systems with
it.  The closed loop's Jacobian has the structure
J = D + L Yhat R (:func:`symdfl.symbolic.closedloop.closed_loop_jacobian_factors`): D, L, R
block-diagonal per machine (k x k, k x 2, 2 x k) and Yhat = [[G, -B], [B, G]] the network.
With Dw = c I - D,

    W z = b  <=>  (I - M Yhat) u = R Dw^-1 b,   z = Dw^-1 (b + L Yhat u),   M = R Dw^-1 L,

so the only dense matrix is S = I - M Yhat, 2n x 2n instead of 3n x 3n (M is block-diagonal
2 x 2), and it is inverted once per attempt (one QR and 2n triangular solves) instead of
factorized once per stage: the six stages then cost a product with S^-1 each.  Dw^-1 is the
inverse of n small k x k blocks, written out in SX and mapped over the machines.

S is dense because the reduced network Yhat is; the network before the reduction is as sparse
as the grid.  :func:`sparse_network_solver` solves S u = r through it
(:mod:`symdfl.grid.busnetwork`): the bus admittance matrix with a 2 x 2 update at each
machine's bus (2 x buses rows), factorized once per attempt by a block LU in a minimum-degree
order (:mod:`.blocklu`, C written for the pattern and loaded as CasADi externals) and solved
six times.  Until 2026-12-22 CasADi's sparse QR factorized it again at each of the six stages
(measured on the synthetic ring at n = 100, 400 x 400 with 2,664 nonzeros: the six solves
0.6-0.84 ms, against ~14 ms for the dense inverse); without a C compiler it still does.  Its
pattern is the case's, so the generated code is per grid topology (the code cache keys it by
its expressions).  An LU written out in SX (AMD order, scalar pivots) solved in 0.22 ms but
took gcc 21 s at n = 100: not used.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..concurrency import locked_cache
from .blocklu import BlockLU, block_lu


@locked_cache(maxsize=16)
def _local(k: int, n: int) -> ca.Function:
    """Per machine (mapped over n): (c, vec Jx_i, vec JI_i, De_i) -> (vec Dw_i^-1,
    vec Dw_i^-1 L_i, vec M_i), with R_i's columns at delta (0) and E'_q (2)."""
    c, Jx, JI, De = ca.SX.sym("c"), ca.SX.sym("Jx", k * k), ca.SX.sym("JI", 2 * k), ca.SX.sym("De", 4)
    Dinv = ca.inv(c * ca.SX.eye(k) - ca.reshape(Jx, k, k))
    L = ca.reshape(JI, k, 2)
    R = ca.SX.zeros(2, k)
    R[:, 0], R[:, 2] = De[0:2], De[2:4]
    DinvL = ca.mtimes(Dinv, L)
    return ca.Function("wood_local", [c, Jx, JI, De],
                       [ca.vec(Dinv), ca.vec(DinvL), ca.vec(ca.mtimes(R, DinvL))]).map(n)


@locked_cache(maxsize=16)
def _apply_block(k: int, n: int) -> ca.Function:
    """Per machine (mapped): (vec A_i, b_i) -> A_i b_i for k x k blocks."""
    A, b = ca.SX.sym("A", k * k), ca.SX.sym("b", k)
    return ca.Function("wood_block", [A, b], [ca.mtimes(ca.reshape(A, k, k), b)]).map(n)


def _emf(De, Z):
    """R Z per machine (columns): the (re, im) of the EMF change from the states' columns at
    delta (0) and E'_q (2)."""
    return De[0, :] * Z[0, :] + De[2, :] * Z[2, :], De[1, :] * Z[0, :] + De[3, :] * Z[2, :]


def _back(Y, DinvL, w_re, w_im, k: int, n: int):
    """z = Y + Dw^-1 L w as the state-major column vector (w: the network's current change
    per machine, row vectors)."""
    return ca.reshape((Y + DinvL[:k, :] * ca.repmat(w_re, k, 1)
                       + DinvL[k:, :] * ca.repmat(w_im, k, 1)).T, k * n, 1)


def _network(G, B, re, im):
    """Yhat [re; im] = [G re - B im; B re + G im] (column vectors)."""
    return ca.mtimes(G, re) - ca.mtimes(B, im), ca.mtimes(B, re) + ca.mtimes(G, im)


def network_solver(Jx, JI, De, G, B, c):
    """(solve, apply) for W = c I - J with J given by its factors (module docstring):
    ``solve(b) = W^-1 b`` and ``apply(z) = W z``, both on MX column vectors ordered as the
    closed loop's state (state-major: all delta, all omega, ...).

    Parameters
    ----------
    Jx, JI, De : casadi.MX
        The per-machine factors (columns are machines).
    G, B : casadi.MX
        The machines' block of the network (n x n).
    c : casadi.MX
        The shift 1/(h gamma).
    """
    n, k = Jx.size2(), round(Jx.size1() ** 0.5)
    Dinv, DinvL, M = _local(k, n)(ca.repmat(c, 1, n), Jx, JI, De)
    rows = lambda v: ca.repmat(v.T, 1, n)          # noqa: E731  (scales row i by v_i)
    MY = ca.vertcat(ca.horzcat(rows(M[0, :]) * G + rows(M[2, :]) * B,
                               rows(M[2, :]) * G - rows(M[0, :]) * B),
                    ca.horzcat(rows(M[1, :]) * G + rows(M[3, :]) * B,
                               rows(M[3, :]) * G - rows(M[1, :]) * B))
    Sinv = ca.solve(ca.MX.eye(2 * n) - MY, ca.densify(ca.DM.eye(2 * n)), "qr")
    block = _apply_block(k, n)

    def to_cols(v):
        return ca.reshape(v, n, k).T               # k x n: machine i's states in column i

    def solve(b):
        Y = block(Dinv, to_cols(b))
        r_re, r_im = _emf(De, Y)
        u = ca.mtimes(Sinv, ca.vertcat(r_re.T, r_im.T))
        w_re, w_im = _network(G, B, u[:n], u[n:])
        return _back(Y, DinvL, w_re.T, w_im.T, k, n)

    return solve, network_apply(Jx, JI, De, G, B, c)


def network_apply(Jx, JI, De, G, B, c):
    """``apply(z) = W z`` for W = c I - J with J given by its factors (as
    :func:`network_solver`), through the reduced network G + jB.

    Parameters
    ----------
    Jx, JI, De, G, B, c
        As :func:`network_solver`.
    """
    n, k = Jx.size2(), round(Jx.size1() ** 0.5)
    block = _apply_block(k, n)

    def apply(z):
        Z = ca.reshape(z, n, k).T
        e_re, e_im = _emf(De, Z)
        w_re, w_im = _network(G, B, e_re.T, e_im.T)
        JZ = block(Jx, Z) + JI[:k, :] * ca.repmat(w_re.T, k, 1) + JI[k:, :] * ca.repmat(w_im.T, k, 1)
        return c * z - ca.reshape(JZ.T, k * n, 1)

    return apply


@locked_cache(maxsize=16)
def _real_pattern(pattern) -> tuple[ca.Sparsity, ca.DM, ca.DM, ca.DM]:
    """The real form H = [[G, -B], [B, G]] of the bus pattern, with a 2 x 2 block at every
    bus: (sparsity, T_g, T_b, T_u) such that H's nonzeros are T_g g + T_b b + T_u u for the
    pattern's conductances g, susceptances b and the machines' 2 x 2 updates u (4 per
    machine, column-major, added at their buses); the T are sparse (±1 entries)."""
    nb, rows, cols, machine_bus = pattern
    n = len(machine_bus)
    src = {}                                  # (row, col) -> list of (kind, index, sign)
    for k, (r, c) in enumerate(zip(rows, cols)):
        for (rr, cc), kind, sign in (((r, c), "g", 1), ((r, nb + c), "b", -1),
                                     ((nb + r, c), "b", 1), ((nb + r, nb + c), "g", 1)):
            src.setdefault((rr, cc), []).append((kind, k, sign))
    for i, a in enumerate(machine_bus):
        for j, (rr, cc) in enumerate(((a, a), (nb + a, a), (a, nb + a), (nb + a, nb + a))):
            src.setdefault((rr, cc), []).append(("u", 4 * i + j, 1))
    keys = sorted(src, key=lambda rc: (rc[1], rc[0]))          # column-major
    colind = np.searchsorted([c for _, c in keys], np.arange(2 * nb + 1))
    sp = ca.Sparsity(2 * nb, 2 * nb, colind.tolist(), [r for r, _ in keys])
    sizes = {"g": len(rows), "b": len(rows), "u": 4 * n}
    trip = {kind: ([], [], []) for kind in sizes}            # (row, col, value) per kind
    for p, key in enumerate(keys):
        for kind, k, sign in src[key]:
            for lst, v in zip(trip[kind], (p, k, float(sign))):
                lst.append(v)
    return sp, *(ca.DM.triplet(*trip[kind], len(keys), sizes[kind]) for kind in ("g", "b", "u"))


def _block_apply(A, xr, xi):
    """Per machine (columns), the 2 x 2 block A (4 rows, column-major) times (xr, xi)."""
    return A[0, :] * xr + A[2, :] * xi, A[1, :] * xr + A[3, :] * xi


@locked_cache(maxsize=16)
def _sparse_local(n: int) -> ca.Function:
    """Per machine (mapped): (vec M_i, yk_i, yc_i) -> (vec D1^-1, vec yc_r D1^-1,
    vec D1^-1 M yc_r, vec yc_r D1^-1 M yc_r), D1 = I - M yk_r, y_r = [[re, -im], [im, re]]."""
    M, yk, yc = ca.SX.sym("M", 4), ca.SX.sym("yk", 2), ca.SX.sym("yc", 2)
    Mm = ca.reshape(M, 2, 2)
    real = lambda y: ca.vertcat(ca.horzcat(y[0], -y[1]), ca.horzcat(y[1], y[0]))  # noqa: E731
    D1inv = ca.inv(ca.SX.eye(2) - ca.mtimes(Mm, real(yk)))
    Q = ca.mtimes(real(yc), D1inv)
    P = ca.mtimes(ca.mtimes(D1inv, Mm), real(yc))
    U = ca.mtimes(ca.mtimes(Q, Mm), real(yc))
    return ca.Function("sparse_local", [M, yk, yc],
                       [ca.vec(D1inv), ca.vec(Q), ca.vec(P), ca.vec(U)]).map(n)


def sparse_network_solver(Jx, JI, De, G, B, c, q, pattern):
    """(solve, apply) as :func:`network_solver`, with S u = r solved through the unreduced,
    sparse network instead of a dense inverse of S (:mod:`symdfl.grid.busnetwork`).

    With Ŷ = Y_kk - Y_ke Y_ee^-1 Y_ek and v = Y_ee^-1 Y_ek u (minus the bus voltages),
    S u = r is D1 u + M Y_ke v = r, Y_ee v - Y_ek u = 0 (D1 = I - M Y_kk, 2 x 2 per machine),
    so (Y_ee + Y_ek D1^-1 M Y_ke) v = Y_ek D1^-1 r — the bus admittance matrix with a 2 x 2
    update at each machine's bus, as sparse as the grid, solved by CasADi's sparse QR — then
    u = D1^-1 (r - M Y_ke v) and Ŷ u = Y_kk u - Y_ke v.

    Parameters
    ----------
    Jx, JI, De, G, B, c
        As :func:`network_solver` (G, B, the reduced network, only for ``apply``).
    q : casadi.MX
        The stage's values: [Re Y_ee; Im Y_ee on the pattern; Re y, Im y (Y_kk); Re, Im of
        the couplings -Y_ke].
    pattern : tuple
        :attr:`symdfl.grid.busnetwork.BusNetworks.pattern`.
    """
    nb, rows, _, machine_bus = pattern
    n, k, nnz = Jx.size2(), round(Jx.size1() ** 0.5), len(rows)
    apply = network_apply(Jx, JI, De, G, B, c)
    Dinv, DinvL, M = _local(k, n)(ca.repmat(c, 1, n), Jx, JI, De)
    o = np.cumsum([0, nnz, nnz, n, n, n, n])
    g, b, yk_re, yk_im, yc_re, yc_im = (q[o[j]:o[j + 1]] for j in range(6))
    D1inv, Q, P, U = _sparse_local(n)(M, ca.vertcat(yk_re.T, yk_im.T), ca.vertcat(yc_re.T, yc_im.T))
    sp, Tg, Tb, Tu = _real_pattern(pattern)
    h_nz = ca.mtimes(Tg, g) + ca.mtimes(Tb, b) + ca.mtimes(Tu, ca.vec(U))
    blu = sparse_kernel(pattern)
    if blu is None:                            # no compiler: CasADi's QR at every stage
        H = ca.MX(sp, h_nz)
        network = lambda rhs: ca.solve(H, rhs, "qr")      # noqa: E731
    else:                                      # factorized once, six solves
        factors = blu.factor(h_nz)
        network = lambda rhs: blu.solve(factors, rhs)     # noqa: E731
    inc = ca.DM.triplet(list(machine_bus), list(range(n)), [1.0] * n, nb, n)  # bus x machine
    block = _apply_block(k, n)

    def to_cols(v):
        return ca.reshape(v, n, k).T

    def solve(bv):
        Y = block(Dinv, to_cols(bv))
        r_re, r_im = _emf(De, Y)
        w_re, w_im = _block_apply(D1inv, r_re, r_im)
        s_re, s_im = _block_apply(Q, r_re, r_im)               # yc_r D1^-1 r per machine
        v = network(-ca.vertcat(ca.mtimes(inc, s_re.T), ca.mtimes(inc, s_im.T)))
        va_re, va_im = ca.mtimes(inc.T, v[:nb]).T, ca.mtimes(inc.T, v[nb:]).T
        t_re, t_im = _block_apply(P, va_re, va_im)              # D1^-1 M yc_r v_a
        u_re, u_im = w_re + t_re, w_im + t_im
        yu_re = yk_re.T * u_re - yk_im.T * u_im + yc_re.T * va_re - yc_im.T * va_im
        yu_im = yk_re.T * u_im + yk_im.T * u_re + yc_re.T * va_im + yc_im.T * va_re
        return _back(Y, DinvL, yu_re, yu_im, k, n)

    return solve, apply


def sparse_kernel(pattern) -> BlockLU | None:
    """The block LU (:mod:`.blocklu`) of the sparse solve's matrix for ``pattern``
    (:attr:`symdfl.grid.busnetwork.BusNetworks.pattern`); None without a C compiler.

    Parameters
    ----------
    pattern : tuple
        The network's pattern.
    """
    sp = matrix_pattern(pattern)
    return block_lu(pattern[0], (tuple(sp.row()), tuple(sp.colind())))


def matrix_pattern(pattern) -> ca.Sparsity:
    """The sparsity of the sparse solve's matrix H (2 x buses square; its nonzeros in this
    order are the block LU's input).

    Parameters
    ----------
    pattern : tuple
        The network's pattern (:attr:`symdfl.grid.busnetwork.BusNetworks.pattern`).
    """
    return _real_pattern(pattern)[0]
