r"""The per-machine strict Riccati inequality (25)-(26) of the proof of Theorem 3.1, as an LMI."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from ..concurrency import per_thread
from ..errors import SolverError
from .lmi import scaling
from .lmiforms import SOLVER, SOLVER_OPTS


def machine_inequality(A: np.ndarray, B: np.ndarray, K: np.ndarray, *, v: float, Bbar33: float,
                       W: np.ndarray, P: np.ndarray | None = None) -> tuple[bool, float, np.ndarray | None]:
    r"""The strict Riccati inequality of the proof ((25)-(26)) for one machine and given K_i:

    .. math::
        (A - BK)^T P + P (A - BK) + P \bar B P + v^2 (E_1 - E_2 K)^T (E_1 - E_2 K) + W \prec 0

    as an LMI by a Schur complement on ``P B̄ P`` (B̄ = B̄_33 e3 e3^T in this model).  With
    the Riccati solution and K of (23) the left side equals -Q_i.  Given P it is checked
    (eigenvalues); with ``P=None`` a P >= 1e-6 I is searched for with Clarabel.  Returns
    (holds, largest eigenvalue of the left side normalized by its largest entry, P).

    Parameters
    ----------
    A, B : ndarray
        Machine i's linear part and input vector.
    K : ndarray
        Its gains (3).
    v : float
        Its v_i.
    Bbar33 : float
        B-bar_33 of (22).
    W : ndarray
        The interconnection weights on x_i.
    P : ndarray, optional
        Check this P (default: search one).
    """
    Acl = A - np.outer(B, K)
    C = np.eye(3) + np.outer([0, 0, 1.0], K)                  # E_1 - E_2 K
    base = v ** 2 * C.T @ C + W
    l_bar = np.sqrt(max(Bbar33, 0.0)) * np.array([0, 0, 1.0])

    def lhs(Pv):
        return Acl.T @ Pv + Pv @ Acl + np.outer(Pv @ l_bar, Pv @ l_bar) + base

    if P is not None:
        R = lhs(P)
        lam = float(np.linalg.eigvalsh((R + R.T) / 2).max())
        return lam < 0 and np.linalg.eigvalsh(P).min() > 0, lam / np.abs(R).max(), P
    # exact power-of-2 state scaling x = D z (as in solve_lmi): high gains otherwise make
    # Clarabel return 'optimal_inaccurate'
    d, _ = scaling(Acl, [base], 1)
    Az = Acl * d[None, :] / d[:, None]
    bz = d[:, None] * base * d[None, :]
    lz = l_bar / d
    pr = _search_problem()
    pr.Az.value, pr.bz.value, pr.lz.value = Az, (bz + bz.T) / 2, lz
    pr.prob.solve(solver=SOLVER, **SOLVER_OPTS)
    status, X, t = pr.prob.status, pr.X.value, pr.t.value
    if status == "infeasible" or (status == "optimal" and t <= 0):
        return False, float("nan"), None
    if status == "optimal_inaccurate" and X is not None:
        pass              # the candidate is judged by the check below, as an accurate one
    elif status != "optimal":
        raise SolverError(f"LMI: {SOLVER} returned status {status!r} for a machine inequality")
    P = np.asarray(X) / d[:, None] / d[None, :]
    return machine_inequality(A, B, K, v=v, Bbar33=Bbar33, W=W, P=(P + P.T) / 2)


class _SearchProblem:
    """The search for P as one parametrized cvxpy problem (DPP: built once per thread and
    re-solved with each machine's numbers; building it per machine was 3.3 of the 8.3 s that
    `certify` took on 100 machines)."""

    def __init__(self):
        self.Az = cp.Parameter((3, 3))
        self.bz = cp.Parameter((3, 3), symmetric=True)
        self.lz = cp.Parameter(3)
        self.X = cp.Variable((3, 3), symmetric=True)
        self.t = cp.Variable()
        col = cp.reshape(self.X @ self.lz, (3, 1), order="F")
        M = cp.bmat([[self.Az.T @ self.X + self.X @ self.Az + self.bz, col],
                     [col.T, -np.ones((1, 1))]])
        self.prob = cp.Problem(cp.Maximize(self.t),
                               [(M + M.T) / 2 << -self.t * np.eye(4), self.X >> self.t * np.eye(3),
                                cp.trace(self.X) <= 1e6, self.t <= 1])


_search_problem = per_thread(_SearchProblem)   # cvxpy problems are mutable: one per thread
