r"""Robust decentralized design (Section 3.2): bounds, one Riccati equation per machine, gains.

From generator data alone (the case's ``[design]`` section) the bounds of
Remarks 3.3-3.4 are computed; with the linear part ``A_i, B_i`` and the
interconnection channels taken from the *derived* compensated model
(``symdfl.symbolic.dfl``), one Riccati equation per machine is solved for its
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

from dataclasses import dataclass, replace

import numpy as np

from ..concurrency import BUILD_LOCK, locked_cache
from ..data.types import Case
from ..errors import DataError, RiccatiError
from ..grid.network import prefault_network
from ..grid.powerflow import solve_power_flow
from ..numerics import bisect_boundary, bracket_down
from ..symbolic.dfl import derive_core, linear_matrices
from ..symbolic.model import infinite_bus_phasor, machine_params
from .bounds import Bounds, case_bounds, required_loss_factor
from .riccati import are_residual, gain, riccati_matrices, solve_are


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
    model: str = "flux_decay"

    def to_json(self) -> dict:
        """The machine's design as JSON-ready data."""
        b = self.bounds
        return {"name": self.name, "model": self.model, "solvable": self.solvable,
                "K": None if self.K is None else self.K.tolist(),
                "P_eig": None if self.P is None else np.linalg.eigvalsh(self.P).tolist(),
                "closed_loop_eig": None if self.closed_loop_eig is None else
                [[float(z.real), float(z.imag)] for z in self.closed_loop_eig],
                "riccati_residual": self.residual,
                "bounds": {"mu": b.mu, "gamma1": b.gamma1, "gamma2": b.gamma2, "formulas": b.formulas},
                **({"v": self.v, "lambda": self.lam, "Q": self.Q.tolist()} if self.model != "classical"
                   else {"v": None, "lambda": None, "Q": None}),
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
        """The design as JSON-ready data."""
        return {"reading": self.reading, "machines": [m.to_json() for m in self.machines],
                "channels": self.channels}


def _classical_result(name: str, bd: Bounds) -> MachineResult:
    """A classical machine's row: not excited, nothing to design, K = 0."""
    return MachineResult(name, True, float("nan"), float("nan"), np.zeros((3, 3)), bd, 0.0, 0.0,
                         K=np.zeros(3), model="classical",
                         reason="classical machine: not excited, no design (K = 0); its speed "
                                "enters the flux-decay machines' designs as a speed channel")


def _W(p1: np.ndarray, p2: np.ndarray, i: int, reading: Reading, skip=None) -> np.ndarray:
    """Weights W^T W collected on x_i (Remark 3.3): W1 = [1 0 0] on both ends of every
    flux channel, W2 = [0 1 0] on the remote end of every speed channel and on the self
    channel g_2ii = omega_i; ``skip`` (bool per machine): machines without a design of their
    own (classical), whose channels need no weight on x_i."""
    e1, e2 = np.diag([1.0, 0, 0]), np.diag([0, 1.0, 0])
    n = p1.shape[0]
    W = np.zeros((3, 3))
    for j in range(n):
        if j == i:
            W += p2[i, i] * e2
            continue
        if skip is not None and skip[j]:
            continue
        W += p1[i, j] * e1 + p1[j, i] * e1        # own Assumption and machine j's
        W += p2[j, i] * e2                         # machine j's speed channel sees omega_i
    return reading.w_factor * W


def design_machine(name: str, A: np.ndarray, B: np.ndarray, bd: Bounds, *, v: float, lam: float,
                   Q: np.ndarray, W: np.ndarray, p1_row: dict[str, float], p2_row: dict[str, float],
                   reading: Reading, search: bool = True) -> MachineResult:
    """One machine's Riccati equation (21) and gain (23).

    Parameters
    ----------
    name : str
        The machine.
    A, B : ndarray
        Its linear part (3 x 3) and input vector (3).
    bd : Bounds
        Its bounds (Remarks 3.3-3.4).
    v, lam : float
        The designer's v_i and lambda_i.
    Q : ndarray
        The weight Q_i (3 x 3).
    W : ndarray
        The interconnection weights collected on x_i.
    p1_row, p2_row : dict
        Which flux and speed channels of machine i exist (1) or not (0), by machine.
    reading : Reading
        The reading of (21)-(23).
    search : bool
        Bisect the nearest solvable v when there is no solution.

    Returns
    -------
    MachineResult
    """
    def bbar33(v_):
        g1 = sum(p1_row.get(j, 0) * g ** 2 for j, g in bd.gamma1.items()) if reading.gamma1 else 0.0
        g2 = sum(p2_row.get(j, 0) * g ** 2 for j, g in bd.gamma2.items())
        return bd.mu ** 2 / v_ ** 2 + (g1 + g2) / lam          # (22) with G = 0

    def attempt(v_):
        Bbar = reading.bbar_sign * bbar33(v_) * np.diag([0, 0, 1.0])           # (22)
        A_t, S, Q_t = riccati_matrices(A, B, v_, Bbar, Q, W, e2_term=reading.e2_term)
        P = solve_are(A_t, S, Q_t, what=name)                                   # (21)
        return P, gain(B, P, v_, e2_term=reading.e2_term), are_residual(A_t, S, Q_t, P)  # (23)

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
    """Largest v' <= v with a stabilizing solution (scan down by factors of 2, then bisect).

    Parameters
    ----------
    attempt : callable
        ``attempt(v) -> (P, K, residual)``, raising RiccatiError without a solution.
    v : float
        The choice that failed.
    rel_tol : float
        Relative width of the final bracket.

    Returns
    -------
    dict or None
        ``{"v", "K", "method"}`` of the nearest solvable choice, None if no v in (0, v] works
        (of the 20 halvings tried).
    """
    def ok(trial):
        try:
            attempt(trial)
            return True
        except RiccatiError:
            return False

    lo, hi = bracket_down(ok, v)
    if lo is None:
        return None
    lo, _ = bisect_boundary(ok, lo, hi, tol=rel_tol, relative=True)
    P, K, _ = attempt(lo)
    return {"v": lo, "K": K.tolist(), "method": f"bisection on v to {rel_tol:g} relative"}


def with_design_v(case: Case, v: float) -> Case:
    """The case with every machine's design v_i replaced (a new Case; the old one is kept).

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    v : float
        The new v_i of every machine.

    Returns
    -------
    Case
    """
    if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
        raise DataError(f"{case.source}: design.v: must be finite and > 0, got {v!r}")
    ds = case.design
    if ds is None:
        raise DataError(f"{case.source}: design: the case has no [design] section")
    return replace(case, design=replace(ds, machines=tuple(replace(m, v=v) for m in ds.machines)))


def design_case(case: Case, *, reading: str | Reading = "spec", search: bool = True) -> DesignResult:
    r"""Design every machine of ``case`` from its ``[design]`` section (Section 3.2).

    Per machine: the bounds of Remarks 3.3-3.4, the channel structure of the derived
    compensated model, the Riccati equation (21)
    :math:`A_t^T P + P A_t - P S P + Q_t = 0` with
    :math:`S = v_i^{-2} B_i B_i^T - \bar B_i` and the gain (23)
    :math:`K_i = v_i^{-2}(B_i^T P_i + v_i^2 E_{2i}^T E_{1i})`.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    reading : str or Reading
        The reading of (21)-(23) (:data:`READINGS`; default SPEC.md's).
    search : bool
        For a machine without solution, bisect the nearest solvable v.

    Returns
    -------
    DesignResult

    Raises
    ------
    DataError
        The case has no ``[design]`` section or the reading is unknown.
    """
    if case.design is None:
        raise DataError(f"{case.source}: design: the case has no [design] section")
    if isinstance(reading, Reading):
        rd = reading
    elif reading in READINGS:
        rd = READINGS[reading]
    else:
        raise DataError(f"reading: unknown reading {reading!r} (known: {', '.join(READINGS)})")
    ds = case.design
    n = case.n
    spec0 = case.operating_points[0]
    op = solve_power_flow(case, spec0)
    deriv = derive_core(n)               # the law and the compensated model suffice
    mach = machine_params(case, op.Pm0, saturation=False)
    A, B = linear_matrices(deriv, mach)
    # channel structure p_kij from the derived remainder on the intact network
    net = prefault_network(case, op.V, spec0.line_x)
    x0 = np.r_[op.delta0, np.zeros(n), op.Eq_p0]
    with BUILD_LOCK:
        comp = deriv.compensated(x=x0, v=np.zeros(n), mach_plant=mach, mach_law=mach, G=net.G,
                                 B=net.B, e_inf=infinite_bus_phasor(case))
    G_d = np.asarray(comp["Gamma_delta"]).reshape(n, n)
    G_E = np.asarray(comp["Gamma_E"]).reshape(n, n)
    cl = np.array(case.classical, dtype=bool)
    p2 = (np.abs(G_d) > 1e-12).astype(float)            # speed channels, self included
    p1 = (np.abs(G_E) > 1e-12).astype(float)            # flux channels (lossless: j != i only)
    p1[:, cl] = 0.0                                     # a classical E'_q is constant
    names = list(case.machine_names)
    bds = case_bounds(case)
    results = []
    for i, md in enumerate(ds.machines):
        if cl[i]:
            results.append(_classical_result(md.name, bds[i]))
            continue
        W = _W(p1, p2, i, rd, skip=cl)
        results.append(design_machine(
            md.name, A[i], B[i], bds[i], v=md.v, lam=md.lam, Q=np.diag(md.Q), W=W,
            p1_row={nj: p1[i, j] for j, nj in enumerate(names)},
            p2_row={nj: p2[i, j] for j, nj in enumerate(names)}, reading=rd, search=search))
    channels = {"p1 (flux, g1ij = sin delta_ij)": p1.astype(int).tolist(),
                "p2 (speed, g2ij = omega_j; diagonal = self)": p2.astype(int).tolist(),
                "from": f"derived remainder at operating point {spec0.name!r}, intact network",
                "loss_factor_needed": required_loss_factor(net.G, net.B, n).tolist()}
    return DesignResult(rd.name, results, channels)


@locked_cache(maxsize=16)
def _robust_gains(case: Case) -> np.ndarray:
    K = design_case(case, search=False).K
    K.setflags(write=False)
    return K


def robust_gains(case: Case) -> np.ndarray:
    """The robust design's K (n x 3) at the case's choices, read-only; cached per case (a CCT
    bisection or a comparison simulates the same case dozens of times, and the design costs
    ~25 ms on the 39-bus case).

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.

    Returns
    -------
    ndarray

    Raises
    ------
    RiccatiError
        Some machine has no stabilizing solution at the case's choices.
    """
    return _robust_gains(case)
