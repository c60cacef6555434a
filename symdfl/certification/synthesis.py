r"""Synthesis: decentralized gains and P together (Y_i = P_i^-1, Z_i = K_i Y_i), cvxpy + Clarabel."""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..errors import SolverError
from .lmi import Channel
from .lmiforms import SOLVER, SOLVER_OPTS


def _channel_rows(ch: Channel, n: int):
    """(machine, row vectors on that machine's 3 states) of C_c with N_c = C_c^T C_c
    (unc: E_1 - E_2 K_i, which depends on K and is built from Z in the LMI)."""
    if ch.kind == "flux":
        s2 = np.sqrt(2.0)
        return [(ch.i, s2 * np.array([1.0, 0, 0])), (ch.j, s2 * np.array([1.0, 0, 0]))]
    if ch.kind == "speed":
        return [(ch.j, np.array([0, 1.0, 0]))]
    return None


def _channel_columns(chans: list[Channel], Ys, Zs, n: int):
    """The off-diagonal columns Y C_c^T of the Schur form, one block per channel, and sizes."""
    cols, sizes = [], []
    zero = np.zeros((3, 1))
    for ch in chans:
        if ch.kind == "unc":                                  # (E1 - E2 K_i) Y_i = Y_i - E2 Z_i
            E2 = np.array([[0.0], [0.0], [-1.0]])
            CY_T = (Ys[ch.i] - E2 @ Zs[ch.i]).T                # 3 x 3, on machine i's block
            cols.append(cp.vstack([CY_T if j == ch.i else np.zeros((3, 3)) for j in range(n)]))
            sizes.append(3)
            continue
        rows = _channel_rows(ch, n)                           # [(machine, w)], C row = w on it
        col_parts = []
        for mj, w in rows:                                    # column for row (mj, w): Y_mj w
            col_parts.append(cp.vstack([Ys[j] @ w.reshape(3, 1) if j == mj else zero
                                        for j in range(n)]))
        cols.append(cp.hstack(col_parts))
        sizes.append(len(rows))
    return cols, sizes


#: Margin of the synthesis LMI when the gain norm is minimized (Y_i >= I fixes the scale).
SYN_MARGIN = 1e-6


@dataclass
class SynthesisResult:
    feasible: bool
    alpha: float
    kappa: float
    K: np.ndarray | None
    status: str


def synthesize_lmi(A: np.ndarray, B: np.ndarray, chans: list[Channel], *, alpha: float,
                   kappa: float | None) -> SynthesisResult:
    r"""Decentralized gains from the dual LMI (Y = blockdiag(Y_i) = P^-1, Z_i = K_i Y_i):

    .. math::
        \begin{bmatrix} AY + YA^T - BZ - Z^TB^T + \alpha^2 \sum_c \sigma_c G_c G_c^T & Y C_c^T \\
        C_c Y & -\sigma_c I \end{bmatrix} \prec 0,\quad Y_i \succeq I,\quad
        \begin{bmatrix} \kappa^2 & Z_i \\ Z_i^T & I \end{bmatrix} \succeq 0

    (the Schur form of the primal LMI of this module multiplied by P^-1; sigma_c = 1/tau_c),
    so ||K_i|| <= ||Z_i|| ||Y_i^-1|| <= kappa.  With ``kappa=None`` the gain bound is
    minimized instead (kappa^2 a variable).  A is (n,3,3), B (n,3).

    Parameters
    ----------
    A : ndarray
        Linear parts (n, 3, 3).
    B : ndarray
        Input vectors (n, 3).
    chans : list of Channel
        The channels.
    alpha : float
        The bound factor.
    kappa : float or None
        The gain bound (None: minimize it).

    Returns
    -------
    SynthesisResult
    """
    n = A.shape[0]
    Ys = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
    Zs = [cp.Variable((1, 3)) for _ in range(n)]
    m = len(chans)
    sig = cp.Variable(m, nonneg=True)
    k2 = cp.Variable(nonneg=True) if kappa is None else kappa ** 2
    blocks_ = []
    for i in range(n):
        blk = A[i] @ Ys[i] + Ys[i] @ A[i].T - B[i].reshape(3, 1) @ Zs[i] - Zs[i].T @ B[i].reshape(1, 3)
        blocks_.append(blk)
    N3 = 3 * n
    top = cp.bmat([[blocks_[i] if i == j else np.zeros((3, 3)) for j in range(n)] for i in range(n)])
    for c, ch in enumerate(chans):
        g = np.zeros((N3, 1))
        g[3 * ch.i + 2, 0] = ch.bound
        top = top + alpha ** 2 * sig[c] * (g @ g.T)
    cols, sizes = _channel_columns(chans, Ys, Zs, n)
    right = cp.hstack(cols)
    D = cp.bmat([[(-sig[c]) * np.eye(sizes[c]) if c == d else np.zeros((sizes[c], sizes[d]))
                  for d in range(m)] for c in range(m)])
    M = cp.bmat([[top, right], [right.T, D]])
    tot = N3 + sum(sizes)
    t = cp.Variable() if kappa is not None else SYN_MARGIN
    cons = [(M + M.T) / 2 << -t * np.eye(tot)] + ([t <= 1e-3] if kappa is not None else [])
    for i in range(n):
        cons += [Ys[i] >> np.eye(3), cp.bmat([[cp.reshape(k2, (1, 1), order="F") if kappa is None
                                                else np.array([[k2]]), Zs[i]],
                                               [Zs[i].T, np.eye(3)]]) >> 0]
    prob = cp.Problem(cp.Maximize(t) if kappa is not None else cp.Minimize(k2), cons)
    try:
        prob.solve(solver=SOLVER, **SOLVER_OPTS)
    except cp.error.SolverError as exc:
        raise SolverError(f"synthesis LMI: {SOLVER} failed: {exc}") from None
    if prob.status in ("infeasible", "infeasible_inaccurate") and kappa is None:
        return SynthesisResult(False, alpha, float("nan"), None, prob.status)
    if prob.status == "infeasible":
        return SynthesisResult(False, alpha, kappa, None, prob.status)
    if prob.status != "optimal":
        raise SolverError(f"synthesis LMI: {SOLVER} returned status {prob.status!r}")
    if kappa is not None and (t.value is None or t.value <= 0):
        return SynthesisResult(False, alpha, kappa, None, prob.status)
    K = np.vstack([np.asarray(Zs[i].value) @ np.linalg.inv(np.asarray(Ys[i].value)) for i in range(n)])
    kap = kappa if kappa is not None else float(np.sqrt(k2.value))
    return SynthesisResult(True, alpha, kap, K, prob.status)
