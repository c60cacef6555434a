r"""Robust decentralized design (Section 3.2): bounds, one Riccati equation per machine, gains.

From generator data alone (the case's ``[design]`` section) the bounds of
Remarks 3.3-3.4 are computed; with the linear part ``A_i, B_i`` and the
interconnection channels taken from the *derived* compensated model
(``symdfl.dfl``), one Riccati equation per machine is solved for its
stabilizing solution (ordered Schur form of the Hamiltonian, residual check),
and the gain (23) follows.  Numeric only (numpy/scipy).

The default reading (``"spec"``, SPEC.md), for x_i = [Δδ_i, ω_i, ΔPe_i]:

.. math::
    A_t^T P + P A_t - P S P + Q_t = 0,\quad
    A_t = A_i - B_i E_{2i}^T E_{1i},\;
    S = v_i^{-2} B_i B_i^T - \bar B_i,\;
    Q_t = Q_i + v_i^2 E_{1i}^T (I - E_{2i} E_{2i}^T) E_{1i} + W_i

which is (21) with R_i = E_2i^T E_2i = 1 expanded; W_i collects the
interconnection weights W^T W on x_i (from machine i's own Assumption and from
the other machines'), B̄_i is (22) with G = 0, and
K_i = v_i^{-2}(B_i^T P_i + v_i^2 E_2i^T E_1i) (23).  Other readings are named
variants (:data:`READINGS`), kept to compare with the printed gains.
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
    """:func:`bounds` with the case's machine data and ``[design]`` section."""
    ds = case.design
    return bounds(list(case.machine_names), np.array([m.Td0_p for m in case.machines]),
                  np.array([m.Pe_max for m in ds.machines]), Td0_uncertainty=ds.Td0_uncertainty,
                  Ef_ceiling_factor=ds.Ef_ceiling_factor,
                  loss_factor=np.array([m.loss_factor for m in ds.machines]))


def required_loss_factor(G: np.ndarray, B: np.ndarray, n: int) -> np.ndarray:
    """max_j |Y_ij| / |B_ij| over the other internal nodes (infinite bus included), per machine:
    the smallest loss factor that covers this network (1 when G = 0)."""
    Y = np.abs(np.asarray(G) + 1j * np.asarray(B))
    with np.errstate(divide="ignore", invalid="ignore"):
        R = np.where(Y > 0, Y / np.abs(np.asarray(B)), 1.0)
    np.fill_diagonal(R, 1.0)
    return R[:n].max(axis=1)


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


# ----------------------------------------------------------------------------
# Readings and the per-machine design


@dataclass(frozen=True)
class Reading:
    """Switches that distinguish the readings of (21)-(23) (the OCR drops operators)."""

    name: str
    description: str
    w_factor: float = 1.0       # weight of the W^T W terms (2: (a+b)^2 <= 2a^2 + 2b^2)
    bbar_sign: float = 1.0      # +1: +P B-bar P as printed; -1: B-bar on the side of B B^T
    gamma1: bool = True         # flux channels in B-bar
    e2_term: bool = True        # the v^2 E_2^T E_1 terms of B-hat and (23)


READINGS = {r.name: r for r in (
    Reading("spec", "SPEC.md's reading of (21)-(23): +P B-bar P, W^T W once per Assumption"),
    Reading("spec-2W", "as spec, with the factor 2 that (a+b)^2 <= 2a^2 + 2b^2 puts on the "
                       "W^T W terms (what the proof of Theorem 3.1 needs)", w_factor=2.0),
    Reading("flipped-bbar", "as spec, but B-bar with the opposite sign (-P B-bar P): not robust, "
                            "kept because the printed gains are close to it", bbar_sign=-1.0),
    Reading("fit-printed", "the combination of switches closest to the printed gains found by "
                           "examples/riccati_reading.py (a fit, not a claim about the authors): "
                           "-P B-bar P, no flux channel in B-bar, no E_2 term, factor 2 on W",
            w_factor=2.0, bbar_sign=-1.0, gamma1=False, e2_term=False),
)}


@dataclass
class MachineResult:
    """Design of one machine; ``K`` and ``P`` are None when it has no solution."""

    name: str
    solvable: bool
    v: float
    lam: float
    Q: np.ndarray
    bounds: Bounds
    Bbar33: float
    BB33: float
    W: np.ndarray | None = None
    P: np.ndarray | None = None
    K: np.ndarray | None = None
    residual: float | None = None
    closed_loop_eig: np.ndarray | None = None
    reason: str = ""
    nearest: dict | None = None

    def to_json(self) -> dict:
        b = self.bounds
        return {"name": self.name, "solvable": self.solvable,
                "K": None if self.K is None else self.K.tolist(),
                "P_eig": None if self.P is None else np.linalg.eigvalsh(self.P).tolist(),
                "closed_loop_eig": None if self.closed_loop_eig is None else
                [[float(z.real), float(z.imag)] for z in self.closed_loop_eig],
                "riccati_residual": self.residual,
                "bounds": {"mu": b.mu, "gamma1": b.gamma1, "gamma2": b.gamma2, "formulas": b.formulas},
                "v": self.v, "lambda": self.lam, "Q": self.Q.tolist(),
                "quadratic_term": {"v^-2 B_3^2": self.BB33, "Bbar_33": self.Bbar33},
                "reason": self.reason, "nearest": self.nearest}


@dataclass
class DesignResult:
    reading: str
    machines: list[MachineResult]
    channels: dict

    @property
    def solved(self) -> bool:
        return all(m.solvable for m in self.machines)

    @property
    def K(self) -> np.ndarray:
        """Gains (n x 3); raises RiccatiError if some machine has no solution."""
        bad = [m for m in self.machines if not m.solvable]
        if bad:
            raise RiccatiError("; ".join(f"{m.name}: {m.reason}" for m in bad))
        return np.array([m.K for m in self.machines])

    def to_json(self) -> dict:
        return {"reading": self.reading, "machines": [m.to_json() for m in self.machines],
                "channels": self.channels}


def _W(p1: np.ndarray, p2: np.ndarray, i: int, reading: Reading) -> np.ndarray:
    """Weights W^T W collected on x_i (Remark 3.3): W1 = [1 0 0] on both ends of every
    flux channel, W2 = [0 1 0] on the remote end of every speed channel and on the self
    channel g_2ii = omega_i."""
    e1, e2 = np.diag([1.0, 0, 0]), np.diag([0, 1.0, 0])
    n = p1.shape[0]
    W = np.zeros((3, 3))
    for j in range(n):
        if j == i:
            W += p2[i, i] * e2
            continue
        W += p1[i, j] * e1 + p1[j, i] * e1        # own Assumption and machine j's
        W += p2[j, i] * e2                         # machine j's speed channel sees omega_i
    return reading.w_factor * W


def _matrices(A, B, v, lam, Q, Bbar33, W, reading: Reading):
    E2 = np.array([[0.0], [0.0], [-1.0]]) if reading.e2_term else np.zeros((3, 1))
    Bc = B.reshape(3, 1)
    A_t = A - Bc @ E2.T
    S = Bc @ Bc.T / v ** 2 - reading.bbar_sign * Bbar33 * np.diag([0, 0, 1.0])
    Q_t = Q + v ** 2 * (np.eye(3) - E2 @ E2.T) + W
    return A_t, S, Q_t, E2


def design_machine(name: str, A: np.ndarray, B: np.ndarray, bd: Bounds, *, v: float, lam: float,
                   Q: np.ndarray, W: np.ndarray, p1_row: dict[str, float], p2_row: dict[str, float],
                   reading: Reading, search: bool = True) -> MachineResult:
    """One machine's Riccati equation (21) and gain (23)."""
    def bbar33(v_):
        g1 = sum(p1_row.get(j, 0) * g ** 2 for j, g in bd.gamma1.items()) if reading.gamma1 else 0.0
        g2 = sum(p2_row.get(j, 0) * g ** 2 for j, g in bd.gamma2.items())
        return bd.mu ** 2 / v_ ** 2 + (g1 + g2) / lam          # (22) with G = 0

    def attempt(v_):
        A_t, S, Q_t, E2 = _matrices(A, B, v_, lam, Q, bbar33(v_), W, reading)
        P = solve_are(A_t, S, Q_t, what=name)
        K = (B.reshape(1, 3) @ P / v_ ** 2 + E2.T).ravel()                    # (23)
        res = A_t.T @ P + P @ A_t - P @ S @ P + Q_t
        rel = float(np.abs(res).max() / max(np.abs(Q_t).max(), np.abs(A_t.T @ P).max()))
        return P, K, rel

    r = MachineResult(name, False, v, lam, Q, bd, bbar33(v), float(B[2] ** 2 / v ** 2), W)
    try:
        r.P, r.K, r.residual = attempt(v)
        r.solvable = True
        r.closed_loop_eig = np.linalg.eigvals(A - np.outer(B, r.K))
        return r
    except RiccatiError as exc:
        r.reason = str(exc).split(": ", 1)[1]
    if r.Bbar33 * reading.bbar_sign >= r.BB33:
        r.reason += (f"; the uncertainty/interconnection term B-bar_33 = {r.Bbar33:.4g} outweighs "
                     f"v^-2 B_3^2 = {r.BB33:.4g} (dominant: |gamma_2| = "
                     f"{max(bd.gamma2.values()):.4g}, |gamma_1| = "
                     f"{max(bd.gamma1.values(), default=0):.4g})")
    if search:
        r.nearest = nearest_v(attempt, v)
        if r.nearest:
            r.reason += f"; nearest solvable choice: v = {r.nearest['v']:.4g} (same lambda, Q)"
        else:
            r.reason += "; no v in (0, v] gives a solution"
    return r


def nearest_v(attempt, v: float, *, rel_tol: float = 1e-3) -> dict | None:
    """Largest v' <= v with a stabilizing solution (scan down by factors of 2, then bisect)."""
    lo = None
    hi = v
    trial = v
    for _ in range(20):
        trial /= 2
        try:
            attempt(trial)
            lo = trial
            break
        except RiccatiError:
            hi = trial
    if lo is None:
        return None
    while hi - lo > rel_tol * lo:
        mid = 0.5 * (lo + hi)
        try:
            attempt(mid)
            lo = mid
        except RiccatiError:
            hi = mid
    P, K, _ = attempt(lo)
    return {"v": lo, "K": K.tolist(), "method": f"bisection on v to {rel_tol:g} relative"}


def with_design_v(case, v: float):
    """The case with every machine's design v_i replaced (a new Case; the old one is kept)."""
    from dataclasses import replace

    from .errors import DataError
    ds = case.design
    if ds is None:
        raise DataError(f"{case.source}: design: the case has no [design] section")
    return replace(case, design=replace(ds, machines=tuple(replace(m, v=v) for m in ds.machines)))


def design_case(case, *, reading: str | Reading = "spec", search: bool = True) -> DesignResult:
    """Design every machine of ``case`` from its ``[design]`` section.

    Raises
    ------
    DataError
        The case has no ``[design]`` section or the reading is unknown.
    """
    from .dfl import derive, linear_matrices
    from .errors import DataError
    from .model import infinite_bus_phasor, machine_params
    from .network import prefault_network
    from .powerflow import solve_power_flow
    if case.design is None:
        raise DataError(f"{case.source}: design: the case has no [design] section")
    if isinstance(reading, Reading):
        rd = reading
    elif reading in READINGS:
        rd = READINGS[reading]
    else:
        raise DataError(f"--reading: unknown reading {reading!r} (known: {', '.join(READINGS)})")
    ds = case.design
    n = case.n
    spec0 = case.operating_points[0]
    op = solve_power_flow(case, spec0)
    deriv = derive(n)
    mach = machine_params(case, op.Pm0, saturation=False)
    A, B = linear_matrices(deriv, mach)
    # channel structure p_kij from the derived remainder on the intact network
    net = prefault_network(case, op.V, spec0.line_x)
    x0 = np.r_[op.delta0, np.zeros(n), op.Eq_p0]
    comp = deriv.compensated(x=x0, v=np.zeros(n), mach_plant=mach, mach_law=mach, G=net.G, B=net.B,
                             e_inf=infinite_bus_phasor(case))
    G_d = np.asarray(comp["Gamma_delta"]).reshape(n, n)
    G_E = np.asarray(comp["Gamma_E"]).reshape(n, n)
    p2 = (np.abs(G_d) > 1e-12).astype(float)            # speed channels, self included
    p1 = (np.abs(G_E) > 1e-12).astype(float)            # flux channels (lossless: j != i only)
    names = list(case.machine_names)
    bds = case_bounds(case)
    results = []
    for i, md in enumerate(ds.machines):
        W = _W(p1, p2, i, rd)
        results.append(design_machine(
            md.name, A[i], B[i], bds[i], v=md.v, lam=md.lam, Q=np.diag(md.Q), W=W,
            p1_row={nj: p1[i, j] for j, nj in enumerate(names)},
            p2_row={nj: p2[i, j] for j, nj in enumerate(names)}, reading=rd, search=search))
    channels = {"p1 (flux, g1ij = sin delta_ij)": p1.astype(int).tolist(),
                "p2 (speed, g2ij = omega_j; diagonal = self)": p2.astype(int).tolist(),
                "from": f"derived remainder at operating point {spec0.name!r}, intact network",
                "loss_factor_needed": required_loss_factor(net.G, net.B, n).tolist()}
    return DesignResult(rd.name, results, channels)
