r"""Bounds of the uncertainty and interconnection channels (Remarks 3.3-3.4), from generator
data alone, and the loss factor a lossy network needs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Bounds:
    """Bounds of Remarks 3.3-3.4 for machine i, each with the formula that produced it."""

    mu: float                       # |mu_i|max, the T'd0 uncertainty in B_i
    gamma1: dict[str, float]        # |gamma_1ij| per remote machine j
    gamma2: dict[str, float]        # |gamma_2ij| per machine j (self included)
    formulas: dict[str, str]


def bounds(names: list[str], Td0: np.ndarray, Pe_max: np.ndarray, *, Td0_uncertainty: float,
           Ef_ceiling_factor: float, loss_factor: np.ndarray | None = None) -> list[Bounds]:
    """Remarks 3.3-3.4 from generator data only.

    ``mu_i = 1/T'd0i - 1/((1+e) T'd0i)`` (T'd0 up by e),
    ``|gamma_1ij| <= rho_i (c - 1) |Pe_i|max / ((1-e) T'd0j)`` (E_f up to c E_q, remote T'd0 at
    its lower bound), ``|gamma_2ij| <= rho_i |Pe_i|max`` (j = i included).

    ``rho_i`` (the loss factor, 1 on a lossless network) accounts for the conductances of a
    lossy reduced network: there the coupling of machine i to j is
    ``E'_qi E'_qj (B_ij sin d_ij + G_ij cos d_ij) = E'_qi E'_qj |Y_ij| sin(d_ij + phi_ij)``,
    phi_ij = atan2(G_ij, B_ij), so the flux channel is g_1ij = sin(d_ij + phi_ij) with
    gamma_1ij = E'_qi dE'_qj |Y_ij|, and the speed channel's coefficient is
    E'_qi E'_qj (B_ij cos d_ij - G_ij sin d_ij), at most E'_qi E'_qj |Y_ij| in size: both
    paper bounds, stated for |B_ij|, grow by |Y_ij| / |B_ij| <= rho_i.

    Parameters
    ----------
    names : list of str
        Machine names.
    Td0 : ndarray
        Nominal T'd0 per machine (s).
    Pe_max : ndarray
        |Pe_i|max per machine (p.u.).
    Td0_uncertainty : float
        e: T'd0 within [(1 - e), (1 + e)] x nominal.
    Ef_ceiling_factor : float
        c: E_f may reach c E_q.
    loss_factor : ndarray, optional
        rho_i per machine (default 1, lossless).

    Returns
    -------
    list of Bounds
    """
    e, c = Td0_uncertainty, Ef_ceiling_factor
    rho = np.ones(len(names)) if loss_factor is None else np.asarray(loss_factor, dtype=float)
    out = []
    for i, ni in enumerate(names):
        mu = 1 / Td0[i] - 1 / ((1 + e) * Td0[i])
        g1 = {nj: rho[i] * (c - 1) * Pe_max[i] / ((1 - e) * Td0[j])
              for j, nj in enumerate(names) if j != i}
        g2 = {nj: float(rho[i] * Pe_max[i]) for nj in names}
        r = "" if rho[i] == 1 else f"{rho[i]:g} "
        out.append(Bounds(float(mu), g1, g2, {
            "mu": f"1/T'd0 - 1/((1+{e:g}) T'd0) with T'd0 = {Td0[i]:g}",
            "gamma1": f"{r}({c:g} - 1) |Pe_{ni}|max / ((1-{e:g}) T'd0j), |Pe|max = {Pe_max[i]:g}"
                      + (f", loss factor {rho[i]:g}" if r else ""),
            "gamma2": f"{r}|Pe_{ni}|max = {rho[i] * Pe_max[i]:g}"
                      + (f" (loss factor {rho[i]:g})" if r else "")}))
    return out


def case_bounds(case) -> list[Bounds]:
    """:func:`bounds` with the case's machine data and ``[design]`` section.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    """
    ds = case.design
    return bounds(list(case.machine_names), np.array([m.Td0_p for m in case.machines]),
                  np.array([m.Pe_max for m in ds.machines]), Td0_uncertainty=ds.Td0_uncertainty,
                  Ef_ceiling_factor=ds.Ef_ceiling_factor,
                  loss_factor=np.array([m.loss_factor for m in ds.machines]))


def required_loss_factor(G: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """max_j |Y_ij| / |B_ij| over the other internal nodes (infinite bus included), per machine:
    the smallest loss factor that covers this network (1 when G = 0).

    Parameters
    ----------
    G, B : ndarray
        The reduced network's conductance and susceptance (internal nodes, infinite bus last).
    n : int
        Machines.
    """
    Y = np.abs(np.asarray(G) + 1j * np.asarray(B))
    with np.errstate(divide="ignore", invalid="ignore"):
        R = np.where(Y > 0, Y / np.abs(np.asarray(B)), 1.0)
    np.fill_diagonal(R, 1.0)
    return R[:n].max(axis=1)
