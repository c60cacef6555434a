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
"""

from __future__ import annotations

import casadi as ca

from ..concurrency import locked_cache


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

    def to_vec(Z):
        return ca.reshape(Z.T, k * n, 1)

    def solve(b):
        Y = block(Dinv, to_cols(b))
        r_re, r_im = De[0, :] * Y[0, :] + De[2, :] * Y[2, :], De[1, :] * Y[0, :] + De[3, :] * Y[2, :]
        u = ca.mtimes(Sinv, ca.vertcat(r_re.T, r_im.T))
        w_re, w_im = _network(G, B, u[:n], u[n:])
        return to_vec(Y + DinvL[:k, :] * ca.repmat(w_re.T, k, 1) + DinvL[k:, :] * ca.repmat(w_im.T, k, 1))

    def apply(z):
        Z = to_cols(z)
        e_re, e_im = De[0, :] * Z[0, :] + De[2, :] * Z[2, :], De[1, :] * Z[0, :] + De[3, :] * Z[2, :]
        w_re, w_im = _network(G, B, e_re.T, e_im.T)
        JZ = block(Jx, Z) + JI[:k, :] * ca.repmat(w_re.T, k, 1) + JI[k:, :] * ca.repmat(w_im.T, k, 1)
        return c * z - to_vec(JZ)

    return solve, apply
