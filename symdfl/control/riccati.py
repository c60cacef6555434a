r"""The Riccati equation (21) of one machine, its stabilizing solution and the gain (23)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..errors import RiccatiError

#: Hamiltonian eigenvalues with |Re| below this (relative to the spectrum) count as imaginary.
IMAG_AXIS_TOL = 1e-9
#: Relative Riccati residual accepted for a solution.
ARE_RTOL = 1e-9


def are_residual(A_t: np.ndarray, S: np.ndarray, Q_t: np.ndarray, P: np.ndarray) -> float:
    """Relative residual of (21): max|A_t^T P + P A_t - P S P + Q_t| / max(|Q_t|, |A_t^T P|).

    Parameters
    ----------
    A_t, S, Q_t : ndarray
        The matrices of (21).
    P : ndarray
        A candidate solution.

    Returns
    -------
    float
    """
    res = A_t.T @ P + P @ A_t - P @ S @ P + Q_t
    return float(np.abs(res).max() / max(np.abs(Q_t).max(), np.abs(A_t.T @ P).max(), 1e-300))


def solve_are(A_t: np.ndarray, S: np.ndarray, Q_t: np.ndarray, *, what: str) -> np.ndarray:
    """Stabilizing solution of ``A_t^T P + P A_t - P S P + Q_t = 0`` (21), by the ordered
    Schur form of the Hamiltonian.

    Parameters
    ----------
    A_t, S, Q_t : ndarray
        The matrices of (21) (:func:`riccati_matrices`).
    what : str
        What the equation is for (errors name it, e.g. the machine).

    Returns
    -------
    ndarray
        P, symmetric, with A_t - S P stable.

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
    rel = are_residual(A_t, S, Q_t, P)
    if rel > ARE_RTOL:
        raise RiccatiError(f"{what}: Riccati residual {rel:.2e} (relative) exceeds {ARE_RTOL:g}")
    return P


def riccati_matrices(A: np.ndarray, B: np.ndarray, v: float, Bbar: np.ndarray, Q: np.ndarray,
                     W: np.ndarray, *, e2_term: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""(A_t, S, Q_t) of (21) with E_1 = I, E_2 = [0, 0, -1]^T, R = 1 (Remark 3.3).

    .. math::
        A_t = A - B E_2^T E_1,\quad S = v^{-2} B B^T - \bar B,\quad
        Q_t = Q + v^2 E_1^T (I - E_2 E_2^T) E_1 + W

    Parameters
    ----------
    A, B : ndarray
        Machine i's linear part (3 x 3) and input vector (3).
    v : float
        The designer's v_i.
    Bbar : ndarray
        The uncertainty/interconnection term B-bar_i (3 x 3), (22), with its sign.
    Q : ndarray
        The weight Q_i (3 x 3).
    W : ndarray
        The interconnection weights W^T W collected on x_i (3 x 3).
    e2_term : bool
        Keep the v^2 E_2^T E_1 terms (False: E_2 = 0, a reading of the OCR text).

    Returns
    -------
    (A_t, S, Q_t) : tuple of ndarray
    """
    E1 = np.eye(3)
    E2 = np.array([[0.0], [0.0], [-1.0]]) if e2_term else np.zeros((3, 1))
    Bc = B.reshape(3, 1)
    A_t = A - Bc @ E2.T @ E1
    S = Bc @ Bc.T / v ** 2 - Bbar
    Q_t = Q + v ** 2 * E1.T @ (np.eye(3) - E2 @ E2.T) @ E1 + W
    return A_t, S, Q_t


def gain(B: np.ndarray, P: np.ndarray, v: float, *, e2_term: bool = True) -> np.ndarray:
    """(23): K = v^-2 R^-1 (B^T P + v^2 E_2^T E_1), R = 1.

    Parameters
    ----------
    B : ndarray
        Machine i's input vector (3).
    P : ndarray
        The Riccati solution (3 x 3).
    v : float
        The designer's v_i.
    e2_term : bool
        Keep the E_2 term (as :func:`riccati_matrices`).

    Returns
    -------
    ndarray
        K_i (3).
    """
    E2 = np.array([0.0, 0.0, -1.0]) if e2_term else np.zeros(3)
    return (B.reshape(1, 3) @ P / v ** 2 + E2).ravel()
