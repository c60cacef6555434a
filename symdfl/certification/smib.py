r"""The certified critical clearing time of a classical machine against an infinite bus, from a
case file through the pipeline's own model, with a proof file for the independent checker
(:mod:`.cctcheck`; issue 15's known answer).

Scope: one classical machine (constant E'), an infinite bus, the controller ``none``, a fault
whose line stays open (no reclosing).  On every stage the reduced network gives, with
φ = δ − θ∞ and the pre-fault E' of the power flow,

.. math::
    P_e(δ) = a + b\cos φ + c \sin φ, \qquad
    a = E'^2 G_{11},\ b = E' V G_{12},\ c = E' V B_{12},

(6), (8)-(9), and after the clearing the energy

.. math::
    W(φ, ω) = \tfrac12 M ω^2 - (P_m - a) φ + b \sin φ - c \cos φ, \qquad M = 2H/ω_0,

decreases, Ẇ = −(D/ω0) ω² ≤ 0 by (1)-(2).  Let e_lo < φ_s < e_hi be the edges of a strip: the
two saddles φ_u and φ_u − 2π, each cut to (−π, π) so that a trajectory in the strip keeps the
simulator's angle spread below 180°; W_c = min W(e, 0) over both edges.  Then
Ω = {W < W_c, e_lo < φ < e_hi} is invariant (W ≥ W_c on both edges and W never increases), so a
clearing whose state lies in Ω is survived forever.

The fault-on stage is enclosed from a ball around the operating point by validated steps on
boxes (a-priori box Y by Picard–Lindelöf, then x(h) ∈ c + h f(c) + (I + h J(X))(X − c) +
(h²/2)(J f)(Y), with f, J and J f CasADi's own closed loop replayed in ball arithmetic,
:mod:`.interval`).  Every duration in [0, T] is survived when every step's Y up to T lies in Ω
(Y holds the state at every time of its step).  The certified CCT is T rounded down to 1 ms.
The boxes are stored as binary64 numbers (dyadic rationals), widened by a relative 1e-9 so that
a checker with its own rounding can re-verify each step.
"""

from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path

import casadi as ca
import numpy as np
from flint import arb

from ..concurrency import BUILD_LOCK
from ..control.controllers import closed_loop_parameters
from ..data.load import case_file
from ..data.types import Case
from ..errors import DataError, SolverError
from ..grid.stages import prepare
from ..symbolic.closedloop import Layout, closed_loop
from ..symbolic.model import infinite_bus_phasor
from .interval import PREC_BITS, IntervalFunction, bounds

#: The format of the proof files this module writes (:mod:`.cctcheck` reads them).
FORMAT = "symdfl-cct-smib-v1"
#: Relative widening of every stored box (over its own width and magnitude).
WIDEN = 1e-9
#: Sub-intervals on which the producer bounds U_R − U_o when the line recloses.
SUBDIVISIONS = 512


def covered(case: Case, controller: str) -> str:
    """Why this method does not cover the case and controller, or "" when it does (every
    scenario of a covered case is: the line may stay open or reclose).

    Parameters
    ----------
    case : Case
        The case.
    controller : str
        The controller.
    """
    if case.n != 1 or not case.classical_names:
        return "the energy method covers one classical machine against an infinite bus"
    if controller != "none":
        return "the energy method covers the classical machine without control ('none')"
    return ""


def _stage_coefficients(st, E: float, e_inf: np.ndarray) -> tuple[float, float, float]:
    V = float(np.hypot(*e_inf))
    return E * E * float(st.G[0, 0]), E * V * float(st.G[0, 1]), E * V * float(st.B[0, 1])


def _energy_region_from(Pm: float, a: float, b: float, c: float, M: arb = arb(1)):
    """:func:`_energy_region` for a stage's coefficients (M only scales the kinetic part)."""
    Pa, Y = arb(Pm) - arb(a), (arb(b) ** 2 + arb(c) ** 2).sqrt()
    if not abs(Pa) < Y:
        raise DataError(f"no post-fault equilibrium (|Pm - a| >= the peak transfer "
                        f"{float(Y.mid()):.6g} p.u.)")
    phi_u = float((arb.pi() - (Pa / Y).asin() - arb.atan2(arb(b), arb(c))).mid())

    def W(phi: arb, omega: arb) -> arb:
        return M * omega * omega / 2 - Pa * phi + arb(b) * phi.sin() - arb(c) * phi.cos()

    phi_hi, phi_lo = min(phi_u, math.pi), max(phi_u - 2 * math.pi, -math.pi)
    W_c = min(float(W(arb(e), arb(0)).lower()) for e in (phi_lo, phi_hi))
    return W, phi_lo, phi_hi, W_c - 1e-12 * abs(W_c)


def _energy_region(case: Case, Pm: float, a: float, b: float, c: float):
    """(W, phi_lo, phi_hi, W_c) of the post-fault stage: W in ball arithmetic, the strip's
    edges as floats within (−π, π), W_c the lower bound of W at both edges (docstring)."""
    M = 2 * arb(case.machines[0].H) / arb(case.omega0)
    try:
        return _energy_region_from(Pm, a, b, c, M)
    except DataError as exc:
        raise DataError(f"{case.source}: {exc}") from None


def _U(Pm: float, a: float, b: float, c: float):
    """The potential part of W, U(φ) = W(φ, 0), in ball arithmetic."""
    Pa = arb(Pm) - arb(a)
    return lambda phi: -Pa * phi + arb(b) * phi.sin() - arb(c) * phi.cos()


def _upper_bound(g, lo: float, hi: float, pieces: int = SUBDIVISIONS) -> arb:
    """An upper bound of g over [lo, hi] (the largest upper end of g on equal sub-intervals)."""
    out = None
    for k in range(pieces):
        a, z = lo + (hi - lo) * k / pieces, lo + (hi - lo) * (k + 1) / pieces
        v = g(arb.union(arb(a), arb(z))).upper()
        out = v if out is None or v > out else out
    return out


def _reclosing_region(Pm: float, opened: tuple, reclosed: tuple, lo_o, hi_o, c_o):
    """A level c' <= c_o of the open network's energy whose region {W_o < c'} lies inside the
    reclosed network's {W_R < c_R} (module docstring), or None.

    Returns (c', lo', hi', reclosed terminal dict)."""
    _, lo_R, hi_R, c_R = _energy_region_from(Pm, *reclosed)
    U_o, U_R = _U(Pm, *opened), _U(Pm, *reclosed)

    def edges(level):
        """The strip where U_o < level, its edges where U_o >= level (floats inside lo_o, hi_o)."""
        grid = np.linspace(lo_o, hi_o, 4001)
        inside = [float(U_o(arb(v)).mid()) < level for v in grid]
        if not any(inside):
            return None
        k0, k1 = inside.index(True), len(inside) - 1 - inside[::-1].index(True)
        lo, hi = grid[max(k0 - 1, 0)], grid[min(k1 + 1, len(grid) - 1)]
        ok = all(U_o(arb(e)) >= arb(level) for e in (lo, hi))
        return (float(lo), float(hi)) if ok and lo_R <= lo and hi <= hi_R else None

    def fits(level):
        e = edges(level)
        return e is not None and _upper_bound(lambda phi: U_R(phi) - U_o(phi), *e) + arb(level) < arb(c_R)

    if fits(c_o):
        best = c_o
    else:
        floor = min(float(U_o(arb(v)).mid()) for v in np.linspace(lo_o, hi_o, 4001))
        lo_c, hi_c = floor, c_o
        for _ in range(40):
            mid = (lo_c + hi_c) / 2
            lo_c, hi_c = (mid, hi_c) if fits(mid) else (lo_c, mid)
        best = lo_c
        if not fits(best):
            return None
    lo, hi = edges(best)
    return best, lo, hi, {"W_c": c_R, "phi_lo": lo_R, "phi_hi": hi_R}


def _fault_flow(case: Case, scenario: str):
    """(prepared scenario, x0, fault-on f, J, Jf) of the pipeline's 'none' loop."""
    prep = prepare(case, scenario)
    _, common, x0, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], "none")
    with BUILD_LOCK:                          # CasADi builds are not thread-safe
        rhs = closed_loop(case.n, "const").expand()
        x = ca.SX.sym("x", 3)
        p = Layout(case.n).pack(G=prep.stages[1].G, B=prep.stages[1].B, v0=v0, **common)
        fx = rhs(x, p, ca.DM.ones(1) * 2)[0]
        J = ca.jacobian(fx, x)
        fns = [IntervalFunction(ca.Function(nm, [x], [ca.densify(e)]))
               for nm, e in (("f_fault", fx), ("J_fault", J), ("Jf_fault", ca.mtimes(J, fx)))]
    return prep, np.asarray(x0, dtype=float), fns


def _widen(balls) -> list[arb]:
    lo, hi = bounds(balls)
    out = []
    for a, z in zip(lo, hi, strict=True):
        pad = WIDEN * (z - a + abs(a) + abs(z)) + 1e-300
        out.append(arb((a + z) / 2) + arb(0, (z - a) / 2 + pad))
    return out


def _a_priori(f, X: list, h: float):
    """A box Y with X + [0, h] f(Y) inside Y (the verified inclusion), or None."""
    H = arb(h / 2, h / 2)
    Z = [x + H * v for x, v in zip(X, f(X)[0], strict=True)]
    for _ in range(8):
        Y = [z.mid() + arb(0, float(z.rad()) * 1.5 + 1e-15) for z in Z]
        Z = [x + H * v for x, v in zip(X, f(Y)[0], strict=True)]
        if all(z.is_finite() for z in Z) and all(y.contains(z) for y, z in zip(Y, Z, strict=True)):
            return Y
    return None


def _step(fns, X: list, Y: list, h: float) -> list[arb]:
    f, J, Jf = fns
    cm = [arb(x.mid()) for x in X]
    fc, JX, rem = f(cm)[0], J(X)[0], Jf(Y)[0]
    N = len(X)
    out = []
    for i in range(N):
        lin = sum(((1 if i == j else 0) + h * JX[i + N * j]) * (X[j] - cm[j]) for j in range(N))
        out.append(cm[i] + h * fc[i] + lin + (h * h / 2) * rem[i])
    return out


def _case_file(case: Case) -> Path:
    p = case_file(case)
    if p is None:
        raise DataError(f"{case.source}: a proof names its case file, and this case was not read "
                        f"from one")
    return p


def smib_proof(case: Case, scenario: str, *, h: float = 1e-4, t_max: float = 2.0,
               r0: float = 1e-9) -> dict:
    """The certified CCT and its proof (module docstring).

    Parameters
    ----------
    case : Case
        One classical machine against an infinite bus (:func:`covered`).
    scenario : str
        A scenario whose faulted line stays open.
    h : float
        The validated step (s).
    t_max : float
        The longest fault duration tried (s).
    r0 : float
        The half-width of the starting box around the float operating angle (rad).

    Returns
    -------
    dict
        The proof (format :data:`FORMAT`); its ``claim`` holds ``certified_cct_s``, ``covered_s``
        and ``reason`` (why the run of certified steps ended).
    """
    why = covered(case, "none")
    if why:
        raise DataError(f"{case.source}: {why}")
    if not (1e-7 <= h <= 0.01 and 0 < t_max <= 60 and 0 < r0 <= 1e-3):
        raise DataError(f"h, t_max, r0: a step in [1e-7, 0.01] s, a longest duration in (0, 60] s "
                        f"and a radius in (0, 1e-3], got {h!r}, {t_max!r}, {r0!r}")
    path = _case_file(case)
    t0 = time.perf_counter()
    prep, x0, fns = _fault_flow(case, scenario)
    e_inf = infinite_bus_phasor(case)
    theta = math.atan2(e_inf[1], e_inf[0])
    Pm = float(prep.op.Pm0[0])
    opened = _stage_coefficients(prep.stages[2], float(x0[2]), e_inf)
    W, e_lo, e_hi, W_c = _energy_region(case, Pm, *opened)
    reclosed_terminal = None
    if len(prep.stages) > 3:                  # the line recloses: a level inside the reclosed region
        reclosed = _stage_coefficients(prep.stages[3], float(x0[2]), e_inf)
        try:
            found = _reclosing_region(Pm, opened, reclosed, e_lo, e_hi, W_c)
        except DataError as exc:
            raise DataError(f"{case.source}: the reclosed network: {exc}") from None
        if found is None:
            raise SolverError(f"{case.source}: scenario {scenario!r}: no level of the open "
                              f"network's energy region lies inside the reclosed network's "
                              f"(the energy method cannot carry the state across the reclosing)")
        W_c, e_lo, e_hi, reclosed_terminal = found
    X = [arb(float(x0[0]), r0), arb(0), arb(float(x0[2]))]
    steps, t, reason = [], 0.0, f"every step up to t_max = {t_max:g} s is certified"
    while t < t_max - 1e-12:
        hk = min(h, t_max - t)
        Y = _a_priori(fns[0], X, hk)
        if Y is None:
            reason = f"no a-priori enclosure at t = {t:.6f} s"
            break
        Y = _widen(Y)
        phi = Y[0] - theta
        if not (W(phi, Y[1]) < W_c and phi > e_lo and phi < e_hi):
            reason = f"the fault-on enclosure leaves the invariant region at t = {t:.6f} s"
            break
        Xn = _widen(_step(fns, X, Y, hk))
        steps.append([t, hk, *(list(v) for v in bounds(X[:2])), *(list(v) for v in bounds(Y[:2]))])
        X, t = Xn[:2] + [X[2]], t + hk
    covered_s = math.fsum(s[1] for s in steps)
    return {"format": FORMAT,
            "case": {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()},
            "scenario": scenario, "controller": "none", "plant": {"Td0_uncertainty": 0.0},
            "precision_bits": PREC_BITS, "state": ["delta", "omega"],
            "terminal": {"kind": "energy", "W_c": W_c, "phi_lo": e_lo, "phi_hi": e_hi,
                         **({"reclosed": reclosed_terminal} if reclosed_terminal else {})},
            "claim": {"certified_cct_s": math.floor(covered_s * 1000 + 1e-9) / 1000,
                      "covered_s": covered_s, "reason": reason},
            "steps": steps, "wall_time_s": time.perf_counter() - t0}
