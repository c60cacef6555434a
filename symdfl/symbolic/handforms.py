"""The paper's hand-written formulas, in numpy, for auditing the derivation only.

Nothing in the pipeline calls these; ``symdfl.analysis.audit`` compares them with the
CasADi derivation of ``symdfl.symbolic.dfl``.  Lossless network (G = 0), no saturation,
as in the paper.  Arrays are vectorized over samples: states have shape
(N, n); ``B`` is (n+1, n+1) with the infinite bus last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Params:
    """Machine constants, arrays of shape (n,)."""

    Pm: np.ndarray
    xd: np.ndarray
    xd_p: np.ndarray
    Td0_p: np.ndarray
    kc: np.ndarray


def _full(delta: np.ndarray, Eq_p: np.ndarray, e_inf: np.ndarray):
    """Append the infinite bus (E' = |e_inf|, delta = angle(e_inf))."""
    N = delta.shape[0]
    d = np.hstack([delta, np.full((N, 1), np.arctan2(e_inf[1], e_inf[0]))])
    E = np.hstack([Eq_p, np.full((N, 1), np.hypot(e_inf[0], e_inf[1]))])
    return d, E


def currents(delta, Eq_p, B, e_inf):
    """(8)-(9): I_q, I_d; and (6)-(7): Pe, Qe (lossless).

    Parameters
    ----------
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    """
    n = delta.shape[1]
    d, E = _full(delta, Eq_p, e_inf)
    dij = d[:, :n, None] - d[:, None, :]                     # delta_ij, (N, n, n+1)
    Iq = np.einsum("kij,kj->ki", B[None, :n, :] * np.sin(dij), E)       # (8)
    Id = np.einsum("kij,kj->ki", B[None, :n, :] * np.cos(dij), E)       # (9)
    return Iq, Id, Eq_p * Iq, -Eq_p * Id                                # (6), (7)


def Eq_p_dot(delta, Eq_p, u, p: Params, B, e_inf):
    """(3)-(5) without saturation.

    Parameters
    ----------
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    u : ndarray
        Exciter input u_f.
    p : Params
        Machine constants.
    """
    _, Id, _, _ = currents(delta, Eq_p, B, e_inf)
    return (p.kc * u - (Eq_p - (p.xd - p.xd_p) * Id)) / p.Td0_p


def remote_terms(delta, omega, Eq_p, dEq_p, B, e_inf):
    """The remote terms of (14): sum_j E'_qi dE'_qj B_ij sin d_ij - E'_qi sum_j E'_qj B_ij cos d_ij w_j.

    Parameters
    ----------
    omega : ndarray
        Speed deviations (rad/s).
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    dEq_p : ndarray
        dE'_q/dt.
    """
    N, n = delta.shape
    d, E = _full(delta, Eq_p, e_inf)
    dE = np.hstack([dEq_p, np.zeros((N, 1))])
    w = np.hstack([omega, np.zeros((N, 1))])
    dij = d[:, :n, None] - d[:, None, :]
    Bn = B[None, :n, :]
    flux = Eq_p * np.einsum("kij,kj->ki", Bn * np.sin(dij), dE)
    speed = -Eq_p * np.einsum("kij,kj->ki", Bn * np.cos(dij), E * w)
    return flux + speed


def Pe_dot(delta, omega, Eq_p, u, p: Params, B, e_inf):
    """The derivative of (6) as the paper writes it before (11):
    dPe_i = dE'_qi I_qi - Qe_i w_i + remote terms of (14).

    Parameters
    ----------
    omega : ndarray
        Speed deviations (rad/s).
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    u : ndarray
        Exciter input u_f.
    p : Params
        Machine constants.
    """
    Iq, _, _, Qe = currents(delta, Eq_p, B, e_inf)
    dE = Eq_p_dot(delta, Eq_p, u, p, B, e_inf)
    return dE * Iq - Qe * omega + remote_terms(delta, omega, Eq_p, dE, B, e_inf)


def v_of_u(delta, omega, Eq_p, u, p: Params, B, e_inf):
    """(11): v_fi = k_ci u_fi I_qi - Pm_i0 + (x_di - x'_di) I_di I_qi - T'd0i Qe_i w_i.

    Parameters
    ----------
    omega : ndarray
        Speed deviations (rad/s).
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    u : ndarray
        Exciter input u_f.
    p : Params
        Machine constants.
    """
    Iq, Id, _, Qe = currents(delta, Eq_p, B, e_inf)
    return p.kc * u * Iq - p.Pm + (p.xd - p.xd_p) * Id * Iq - p.Td0_p * Qe * omega


def law(delta, omega, Eq_p, v, p: Params, B, e_inf):
    """(15): u_fi = [v_fi + Pm_i0 - (x_di - x'_di) I_di I_qi + T'd0i Qe_i w_i] / (k_ci I_qi).

    Parameters
    ----------
    omega : ndarray
        Speed deviations (rad/s).
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    v : ndarray
        The new input v_f.
    p : Params
        Machine constants.
    """
    Iq, Id, _, Qe = currents(delta, Eq_p, B, e_inf)
    return (v + p.Pm - (p.xd - p.xd_p) * Id * Iq + p.Td0_p * Qe * omega) / (p.kc * Iq)


def law_closed(delta, omega, Eq_p, K, delta0, p: Params, B, e_inf):
    """(27)-(28): the law (15) with v_fi = -K_i [delta_i - delta_i0, w_i, Pe_i - Pm_i0].

    Parameters
    ----------
    omega : ndarray
        Speed deviations (rad/s).
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    K : ndarray
        Gains (n x 3).
    delta0 : ndarray
        Operating-point angles.
    p : Params
        Machine constants.
    """
    _, _, Pe, _ = currents(delta, Eq_p, B, e_inf)
    z = np.stack([delta - delta0, omega, Pe - p.Pm], axis=-1)      # (N, n, 3)
    v = -np.einsum("ik,nik->ni", K, z)                               # (23)
    return law(delta, omega, Eq_p, v, p, B, e_inf), v


def channels(delta, Eq_p, B, e_inf):
    """Remote channels of (14): gamma_2ij = -E'_qi E'_qj B_ij cos d_ij (j = i included),
    and the flux channel E'_qi B_ij sin d_ij (so that gamma_1ij = E'_qi dE'_qj B_ij).

    Parameters
    ----------
    delta, Eq_p : ndarray
        Rotor angles (rad) and E'_q (p.u.), shape (N, n) or (n,).
    B : ndarray
        Imaginary part of the reduced admittance matrix, internal nodes and infinite bus.
    e_inf : ndarray
        The infinite bus phasor [Re, Im].
    """
    n = delta.shape[1]
    d, E = _full(delta, Eq_p, e_inf)
    dij = d[:, :n, None] - d[:, None, :n]
    Bn = B[None, :n, :n]
    g2 = -Eq_p[:, :, None] * E[:, None, :n] * Bn * np.cos(dij)
    g1 = Eq_p[:, :, None] * Bn * np.sin(dij)
    return g2, g1
