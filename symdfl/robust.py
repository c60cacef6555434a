r"""Robust decentralized design (Section 3.2): bounds, one Riccati equation per machine, gains.

Work in progress (issue 4): the bounds of Remarks 3.3-3.4, the Riccati
equation (21)-(22) in SPEC.md's reading solved through the ordered Schur form
of its Hamiltonian, and the gain (23).  Numeric only (numpy/scipy).

Reading implemented (``"spec"``), for machine i with x_i = [Δδ_i, ω_i, ΔPe_i]:

.. math::
    A_t^T P + P A_t - P S P + Q_t = 0,\quad
    A_t = A_i - B_i E_{2i}^T E_{1i},\;
    S = v_i^{-2} B_i B_i^T - \bar B_i,\;
    Q_t = Q_i + v_i^2 E_{1i}^T (I - E_{2i} E_{2i}^T) E_{1i} + W_i

which is (21) with R_i = E_2i^T E_2i = 1 expanded; W_i collects the
interconnection weights on x_i (from machine i's own Assumption and from the
other machines'), B̄_i is (22) with G = 0, and K_i = v_i^{-2}(B_i^T P_i + v_i^2 E_2i^T E_1i) (23).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .errors import RiccatiError

#: Hamiltonian eigenvalues with |Re| below this (relative to the spectrum) count as imaginary.
IMAG_AXIS_TOL = 1e-9
#: Relative Riccati residual accepted for a solution.
ARE_RTOL = 1e-9


@dataclass(frozen=True)
class Bounds:
    """Bounds of Remarks 3.3-3.4 for machine i, each with the formula that produced it."""

    mu: float                       # |mu_i|max, the T'd0 uncertainty in B_i
    gamma1: dict[str, float]        # |gamma_1ij| per remote machine j
    gamma2: dict[str, float]        # |gamma_2ij| per machine j (self included)
    formulas: dict[str, str]


def bounds(names: list[str], Td0: np.ndarray, Pe_max: np.ndarray, *, Td0_uncertainty: float,
           Ef_ceiling_factor: float) -> list[Bounds]:
    """Remarks 3.3-3.4 from generator data only.

    ``mu_i = 1/T'd0i - 1/((1+e) T'd0i)`` (T'd0 up by e),
    ``|gamma_1ij| <= (c - 1) |Pe_i|max / ((1-e) T'd0j)`` (E_f up to c E_q, remote T'd0 at its
    lower bound), ``|gamma_2ij| <= |Pe_i|max`` (j = i included).
    """
    e, c = Td0_uncertainty, Ef_ceiling_factor
    out = []
    for i, ni in enumerate(names):
        mu = 1 / Td0[i] - 1 / ((1 + e) * Td0[i])
        g1 = {nj: (c - 1) * Pe_max[i] / ((1 - e) * Td0[j]) for j, nj in enumerate(names) if j != i}
        g2 = {nj: float(Pe_max[i]) for nj in names}
        out.append(Bounds(float(mu), g1, g2, {
            "mu": f"1/T'd0 - 1/((1+{e:g}) T'd0) with T'd0 = {Td0[i]:g}",
            "gamma1": f"({c:g} - 1) |Pe_{ni}|max / ((1-{e:g}) T'd0j), |Pe|max = {Pe_max[i]:g}",
            "gamma2": f"|Pe_{ni}|max = {Pe_max[i]:g}"}))
    return out


@dataclass(frozen=True)
class RiccatiSolution:
    P: np.ndarray
    K: np.ndarray
    residual: float
    closed_loop_eig: np.ndarray


def solve_are(A_t: np.ndarray, S: np.ndarray, Q_t: np.ndarray, *, what: str) -> np.ndarray:
    """Stabilizing solution of ``A_t^T P + P A_t - P S P + Q_t = 0`` (ordered Schur).

    Raises
    ------
    RiccatiError
        Hamiltonian eigenvalues on the imaginary axis, a singular U11, or a
        solution that is not symmetric, not stabilizing, or fails the residual check.
    """
    n = A_t.shape[0]
    H = np.block([[A_t, -S], [-Q_t, -A_t.T]])
    ev = np.linalg.eigvals(H)
    scale = max(1.0, np.abs(ev).max())
    on_axis = ev[np.abs(ev.real) < IMAG_AXIS_TOL * scale]
    if on_axis.size:
        raise RiccatiError(f"{what}: no stabilizing solution: the Hamiltonian has "
                           f"{on_axis.size} eigenvalue(s) on the imaginary axis "
                           f"({', '.join(f'{z:.4g}' for z in on_axis[:4])})")
    T, U, sdim = sla.schur(H, output="real", sort="lhp")
    if sdim != n:
        raise RiccatiError(f"{what}: no stabilizing solution: {sdim} stable Hamiltonian "
                           f"eigenvalues, {n} needed")
    U11, U21 = U[:n, :n], U[n:, :n]
    if np.linalg.cond(U11) > 1e12:
        raise RiccatiError(f"{what}: no stabilizing solution: U11 of the stable invariant "
                           f"subspace is singular (cond {np.linalg.cond(U11):.2g})")
    P = np.linalg.solve(U11.T, U21.T).T
    P = (P + P.T) / 2
    res = A_t.T @ P + P @ A_t - P @ S @ P + Q_t
    rel = np.abs(res).max() / max(np.abs(Q_t).max(), np.abs(A_t.T @ P).max(), 1e-300)
    if rel > ARE_RTOL:
        raise RiccatiError(f"{what}: Riccati residual {rel:.2e} (relative) exceeds {ARE_RTOL:g}")
    return P


def riccati_matrices(A: np.ndarray, B: np.ndarray, v: float, Bbar: np.ndarray, Q: np.ndarray,
                     W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_t, S, Q_t) of (21) with E_1 = I, E_2 = [0, 0, -1]^T, R = 1 (Remark 3.3)."""
    E1 = np.eye(3)
    E2 = np.array([[0.0], [0.0], [-1.0]])
    Bc = B.reshape(3, 1)
    A_t = A - Bc @ E2.T @ E1
    S = Bc @ Bc.T / v ** 2 - Bbar
    Q_t = Q + v ** 2 * E1.T @ (np.eye(3) - E2 @ E2.T) @ E1 + W
    return A_t, S, Q_t


def gain(B: np.ndarray, P: np.ndarray, v: float) -> np.ndarray:
    """(23): K = v^-2 R^-1 (B^T P + v^2 E_2^T E_1)."""
    E2 = np.array([0.0, 0.0, -1.0])
    return (B.reshape(1, 3) @ P / v ** 2 + E2).ravel()
