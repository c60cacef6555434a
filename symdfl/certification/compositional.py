r"""Compositional certification (issue 17): one small LMI per machine, closed by a coupling test
on an n x n matrix — the decentralized V = Σ d_i x_iᵀ P_i x_i of Theorem 3.1 without any
problem that grows with n.

The lumped model (:mod:`.lmi`'s lumped form, normalized): machine i's ΔPe-equation receives
three scalar inputs, each entering along e_3 = ΔPe_i,

.. math::
    \dot x_i = A_{cl,i} x_i + \alpha e_3 (\mu_i u_i + T_{f,i} w_{f,i} + T_{s,i} w_{s,i}),

with T_{f,i} = Σ_{j≠i} |γ_1ij|, T_{s,i} = Σ_j |γ_2ij| and, by Cauchy–Schwarz on the
per-channel Assumption (π_ij = |γ_1ij| / T_{f,i}, ϖ_ij = |γ_2ij| / T_{s,i}, each summing to 1),

.. math::
    u_i^2 \le x_i^T C_i^T C_i x_i, \quad
    w_{f,i}^2 \le 2\delta_i^2 + \textstyle\sum_{j\ne i} 2\pi_{ij} \delta_j^2, \quad
    w_{s,i}^2 \le \textstyle\sum_j \varpi_{ij} \omega_j^2,

C_i = E_1 − E_2 K_i (17).  **Local test** (machine i alone, P_i ⪰ 0, τ_i ≥ 0):

.. math::
    L_i = \begin{bmatrix} A_{cl,i}^T P_i + P_i A_{cl,i} + τ_u C_i^TC_i + 2τ_f e_δe_δ^T
          + τ_s ϖ_{ii} e_ωe_ω^T + \mathrm{diag}(1, 1, 0) & α P_i e_3 g_i^T \\
          α g_i e_3^T P_i & -\mathrm{diag}(τ_i) \end{bmatrix} \prec 0,

g_i = (μ_i, T_{f,i}, T_{s,i}), minimizing the coupling it sends out, Σ_{j≠i} C_ij with
C_ij = max(2 τ_f π_ij, τ_s ϖ_ij) (the weight machine i's inputs put on δ_j², ω_j²).  So
V̇_i ≤ −(δ_i² + ω_i²) + Σ_{j≠i} C_ij (δ_j² + ω_j²).  **Coupling test**: I − Cᵀ is a
nonsingular M-matrix, shown by d = (I − Cᵀ)⁻¹ 1 > 0 (then Cᵀ d = d − 1 < d, the vector
Lyapunov / M-matrix condition).  Then V = Σ d_i V_i decreases: with P̃_i = d_i P_i and
τ̃_i = d_i τ_i every block of the lumped whole-system LMI

.. math::
    M_j = \begin{bmatrix} A_{cl,j}^T P̃_j + P̃_j A_{cl,j} + τ̃_{u,j} C_j^TC_j
          + (2τ̃_{f,j} + s_{δ,j}) e_δe_δ^T + (τ̃_{s,j} ϖ_{jj} + s_{ω,j}) e_ωe_ω^T
          & α P̃_j e_3 g_j^T \\ α g_j e_3^T P̃_j & -\mathrm{diag}(τ̃_j) \end{bmatrix} \prec 0,
    \quad s_{δ,j} = Σ_{i≠j} 2 τ̃_{f,i} π_{ij}, \; s_{ω,j} = Σ_{i≠j} τ̃_{s,i} ϖ_{ij},

holds, because M_j ⪯ d_j L_j + (Σ_i d_i C_ij − d_j) diag(1, 1, 0).  That whole-system
certificate (P̃, τ̃: 9 numbers a machine) is what is checked, in floats here and exactly by
``symdfl/certification/lumpedcheck.py`` (definition version :data:`LUMPED_VERSION`); the coupling
test is how it was found.  It is a special case of the lumped form, which is a special case
of the per-channel LMI: α* can only shrink along that chain (BENCHMARKS.md gives by how much).
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from ..concurrency import per_thread
from ..control.bounds import case_bounds
from ..numerics import largest_true
from .lmi import linear_parts, pow2
from .lmiforms import EIG_MARGIN, SOLVER, SOLVER_OPTS

LUMPED_VERSION = "wgh97-lumped-v1"

#: The local test asks L_i ⪯ −LOCAL_MARGIN I in its balanced coordinates (room for rounding).
LOCAL_MARGIN = 1e-7

_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class LumpedData:
    """The lumped model of n machines (module docstring): ``Acl`` (n, 3, 3), ``C`` (n, 3, 3),
    ``g`` (n, 3) = (μ_i, T_f,i, T_s,i), ``pi`` and ``varpi`` (n, n; π_ii = 0, rows summing to
    1, or 0 where a machine has no flux coupling)."""

    Acl: np.ndarray
    C: np.ndarray
    g: np.ndarray
    pi: np.ndarray
    varpi: np.ndarray
    names: tuple = ()             # machine names, for messages

    @property
    def n(self) -> int:
        """Machines."""
        return self.Acl.shape[0]


def lumped_data(A: np.ndarray, B: np.ndarray, K: np.ndarray, bounds_list, names) -> LumpedData:
    """The lumped model from the linear parts, the gains and the bounds of Remarks 3.3-3.4.

    Parameters
    ----------
    A, B, K : ndarray
        (n, 3, 3), (n, 3) and (n, 3).
    bounds_list : list of Bounds
        Every machine's bounds (:func:`symdfl.control.bounds.case_bounds`).
    names : sequence of str
        Machine names, in order.
    """
    n = len(names)
    Acl = np.stack([A[i] - np.outer(B[i], K[i]) for i in range(n)])
    C = np.stack([np.eye(3) + np.outer(_E3, K[i]) for i in range(n)])       # E1 - E2 K_i (17)
    g1 = np.array([[0.0 if j == i else bounds_list[i].gamma1[names[j]] for j in range(n)]
                   for i in range(n)])
    g2 = np.array([[bounds_list[i].gamma2[names[j]] for j in range(n)] for i in range(n)])
    Tf, Ts = g1.sum(axis=1), g2.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        pi = np.where(Tf[:, None] > 0, g1 / Tf[:, None], 0.0)
        varpi = np.where(Ts[:, None] > 0, g2 / Ts[:, None], 0.0)
    g = np.column_stack([[b.mu for b in bounds_list], Tf, Ts])
    return LumpedData(Acl, C, g, pi, varpi, tuple(names))


def case_lumped_data(case, K: np.ndarray) -> tuple[LumpedData, np.ndarray, np.ndarray]:
    """(the lumped model of a case for the gains K, A, B): no per-channel lists, O(n²) numbers.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    K : ndarray
        Gains (n x 3).
    """
    K, A, B = linear_parts(case, K)
    return lumped_data(A, B, K, case_bounds(case), list(case.machine_names)), A, B


def per_channel_tau(data: LumpedData, tau: np.ndarray) -> np.ndarray:
    """The per-channel multipliers (:func:`symdfl.certification.lmi.channels` order) that the
    lumped ones stand for: τ_c = τ̂ g_c / T (:mod:`.lmi`'s lumped form, normalized), so the
    lumped certificate is also one of the per-channel LMI (a cross-check for small n).

    Parameters
    ----------
    data : LumpedData
        The lumped model.
    tau : ndarray
        (n, 3) lumped multipliers.
    """
    n, out = data.n, []
    for i in range(n):
        out.append(tau[i, 0])
        for j in range(n):
            if j != i:
                out.append(tau[i, 1] * data.pi[i, j])
            out.append(tau[i, 2] * data.varpi[i, j])
    return np.array(out)


class _LocalProblem:
    """Machine i's local test as one parametrized cvxpy problem (DPP: built once per thread,
    re-solved with each machine's numbers), in balanced coordinates x = D z."""

    def __init__(self):
        self.Az = cp.Parameter((3, 3))
        self.Nu = cp.Parameter((3, 3), PSD=True)
        self.ge = cp.Parameter(3, nonneg=True)          # α g / D_3, scaled inputs
        self.diag = cp.Parameter(2, nonneg=True)         # (2 D_1², ϖ_ii D_2²) / input scales
        self.slack = cp.Parameter(2, nonneg=True)        # (D_1², D_2²): diag(1, 1, 0) in z
        self.cost = cp.Parameter(2, nonneg=True)
        self.P = cp.Variable((3, 3), symmetric=True)
        self.tau = cp.Variable(3, nonneg=True)
        ed, ew = np.diag([1.0, 0, 0]), np.diag([0, 1.0, 0])
        top = (self.Az.T @ self.P + self.P @ self.Az + self.tau[0] * self.Nu
               + self.tau[1] * self.diag[0] * ed + self.tau[2] * self.diag[1] * ew
               + self.slack[0] * ed + self.slack[1] * ew)
        PG = cp.reshape(self.P[:, 2], (3, 1), order="F") @ cp.reshape(self.ge, (1, 3), order="F")
        L = cp.bmat([[top, PG], [PG.T, -cp.diag(self.tau)]])
        cons = [(L + L.T) / 2 << -LOCAL_MARGIN * np.eye(6), self.P >> 0]
        self.prob = cp.Problem(cp.Minimize(self.cost @ self.tau[1:]), cons)


_local_problem = per_thread(_LocalProblem)   # cvxpy problems are mutable: one per thread


def _solve_local(data: LumpedData, i: int, alpha: float):
    """(P_i, τ_i) of machine i's local test (x coordinates), or the solver's status when it
    found none ('solver failed' when Clarabel failed with three settings)."""
    A, C, g = data.Acl[i], data.C[i], data.g[i]
    _, (dsc, _) = sla.matrix_balance(A, permute=False, separate=True)
    D = pow2(dsc)
    Az = A * D[None, :] / D[:, None]
    Nu = D[:, None] * (C.T @ C) * D[None, :]
    s = pow2(np.sqrt(np.array([np.abs(Nu).max(), 2 * D[0] ** 2, max(data.varpi[i, i], 1e-300) * D[1] ** 2])))
    s = s ** 2                                      # 4^k: N / s and G sqrt(s) stay exact
    pr = _local_problem()
    pr.Az.value = Az
    pr.Nu.value = (Nu + Nu.T) / 2 / s[0]
    pr.ge.value = alpha * g / D[2] * np.sqrt(s)
    pr.diag.value = np.array([2 * D[0] ** 2 / s[1], data.varpi[i, i] * D[1] ** 2 / s[2]])
    pr.slack.value = np.array([D[0] ** 2, D[1] ** 2])
    pr.cost.value = np.array([2.0 / s[1], (1 - data.varpi[i, i]) / s[2]])
    status = "solver failed"
    for extra in ({}, {"equilibrate_enable": False}, {"static_regularization_constant": 1e-6}):
        try:                      # Clarabel can fail outright, or end inaccurate: retry
            pr.prob.solve(solver=SOLVER, **SOLVER_OPTS, **extra)
        except cp.error.SolverError:
            continue
        status = pr.prob.status
        if status in ("optimal", "infeasible"):
            break
    # an inaccurate candidate is only a candidate: the whole-system check judges it
    if status not in ("optimal", "optimal_inaccurate") or pr.P.value is None or pr.tau.value is None:
        return status
    Pz = (pr.P.value + pr.P.value.T) / 2
    return Pz / D[:, None] / D[None, :], np.maximum(pr.tau.value, 0) / s


@dataclass(frozen=True)
class LumpedCertificate:
    """A candidate certificate of the lumped whole-system LMI: ``P`` (n, 3, 3), ``tau`` (n, 3)
    = (τ_u, τ_f, τ_s) per machine, ``alpha``; ``rho`` the spectral radius of the coupling
    matrix C when it came from the coupling test (None otherwise); ``feasible`` and
    ``margin`` (−λ_max(M_j)/max|M_j| over the machines, balanced) from the float check."""

    P: np.ndarray
    tau: np.ndarray
    alpha: float
    feasible: bool
    margin: float
    rho: float | None
    status: str


def machine_block(data: LumpedData, P: np.ndarray, tau: np.ndarray, alpha: float, j: int) -> np.ndarray:
    """M_j of the lumped whole-system LMI (module docstring), 6 x 6.

    Parameters
    ----------
    data : LumpedData
        The lumped model.
    P : ndarray
        (n, 3, 3) blocks of P.
    tau : ndarray
        (n, 3) multipliers.
    alpha : float
        The bound factor.
    j : int
        The machine.
    """
    s_d = 2 * (tau[:, 1] @ data.pi[:, j])                 # π_jj = 0: other machines only
    s_w = tau[:, 2] @ data.varpi[:, j] - tau[j, 2] * data.varpi[j, j]
    A, Pj = data.Acl[j], P[j]
    top = (A.T @ Pj + Pj @ A + tau[j, 0] * data.C[j].T @ data.C[j]
           + np.diag([2 * tau[j, 1] + s_d, tau[j, 2] * data.varpi[j, j] + s_w, 0.0]))
    PG = alpha * np.outer(Pj @ _E3, data.g[j])
    return np.block([[top, PG], [PG.T, -np.diag(tau[j])]])


def check_lumped(data: LumpedData, P: np.ndarray, tau: np.ndarray, alpha: float) -> tuple[bool, float]:
    """(every M_j ≺ 0 and P_j ≻ 0 by more than float rounding, the worst scale-free margin),
    each block judged in its balanced coordinates.

    Parameters
    ----------
    data : LumpedData
        The lumped model.
    P : ndarray
        (n, 3, 3) blocks of P.
    tau : ndarray
        (n, 3) multipliers.
    alpha : float
        The bound factor.
    """
    worst, ok = np.inf, True
    for j in range(data.n):
        M = machine_block(data, P, tau, alpha, j)
        d = 1 / np.sqrt(np.maximum(np.abs(np.diag(M)), 1e-300))     # a congruence
        Ms = d[:, None] * M * d[None, :]
        lam = np.linalg.eigvalsh((Ms + Ms.T) / 2).max()
        margin = -lam / np.abs(Ms).max()
        worst = min(worst, margin)
        ok = ok and lam < -EIG_MARGIN * np.abs(Ms).max() and np.linalg.eigvalsh(P[j]).min() > 0
    return bool(ok), float(worst)


def solve_compositional(data: LumpedData, alpha: float) -> LumpedCertificate:
    """The local tests, the coupling test and the float check of the resulting certificate.

    Parameters
    ----------
    data : LumpedData
        The lumped model.
    alpha : float
        The bound factor.

    Returns
    -------
    LumpedCertificate
        ``feasible`` False (with ``status`` saying which test failed) when a local test has no
        solution, the coupling test fails or the check does not pass.
    """
    n = data.n
    P, tau = np.zeros((n, 3, 3)), np.zeros((n, 3))
    for i in range(n):
        sol = _solve_local(data, i, alpha)
        if isinstance(sol, str):
            name = data.names[i] if data.names else str(i + 1)
            return LumpedCertificate(P, tau, alpha, False, -np.inf, None,
                                     f"local test of machine {name}: {sol}")
        P[i], tau[i] = sol
    Cm = np.maximum(2 * tau[:, 1:2] * data.pi, tau[:, 2:3] * data.varpi)
    np.fill_diagonal(Cm, 0.0)
    rho = float(np.abs(np.linalg.eigvals(Cm)).max()) if n > 1 else 0.0
    try:
        d = np.linalg.solve(np.eye(n) - Cm.T, np.ones(n))
    except np.linalg.LinAlgError:
        d = np.full(n, -1.0)
    if not (rho < 1 and np.all(np.isfinite(d)) and np.all(d > 0)):
        return LumpedCertificate(P, tau, alpha, False, -np.inf, rho, "coupling test")
    P, tau = P * d[:, None, None], tau * d[:, None]
    ok, margin = check_lumped(data, P, tau, alpha)
    return LumpedCertificate(P, tau, alpha, ok, margin, rho, "optimal" if ok else "float check")


def compositional_alpha_star(data: LumpedData, *, rel_tol: float = 1e-3) -> float:
    """The largest bound factor the compositional test certifies (:func:`symdfl.numerics.largest_true`).

    Parameters
    ----------
    data : LumpedData
        The lumped model.
    rel_tol : float
        Relative width of the final bracket.
    """
    return largest_true(lambda a: solve_compositional(data, a).feasible, rel_tol=rel_tol)
