r"""A certified terminal region: a sublevel set of V = x̃ᵀPx̃ around the closed-loop equilibrium
of a scenario's final network, on which V decreases — proved in ball arithmetic.

For the plant (1)-(10) with saturation, the derived law (15) with its bumpless v0 and the
limiter, on the final network of a scenario (reclosed, or open if the line stays open):

1. the equilibrium x* (Newton on the compiled-free CasADi Function, then checked: the ball
   enclosure of f(x*) is reported);
2. P from the Lyapunov equation AᵀP + PA = −I of the Jacobian A = f'(x*) (``structure="full"``),
   or a block-diagonal P (one 3 x 3 block per machine) from an LMI (cvxpy + Clarabel,
   ``structure="block-diagonal"``); P is only a candidate, the proof does not trust it;
3. for a level c, the proof that V decreases on {V ≤ c} (:mod:`.levelset`: the linear decay
   of A = f'(x*) against a Hessian bound of the Taylor remainder, with E_f proved within its
   limits and the guard inactive there).

The largest certified c is found by bisection on log c.  This is the terminal region of the
certified critical clearing time (issue 15); the enclosure of the fault transient up to this
region is :mod:`.reach`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..chatter import casadi_warnings
from ..concurrency import BUILD_LOCK
from ..data.types import Case
from ..errors import DataError, SolverError
from ..numerics import bisect_boundary
from .finalloop import IQ_GUARD, FinalLoop, final_loop, with_Td0_scale
from .interval import box
from .levelset import check_level

__all__ = ["IQ_GUARD", "FinalLoop", "TerminalRegion", "check_level", "final_loop",
           "terminal_region", "with_Td0_scale"]


@dataclass(frozen=True)
class TerminalRegion:
    """A certified sublevel set {(x − x*)ᵀP(x − x*) ≤ c} (module docstring).

    On it V̇ ≤ −mu V + 2φ√V (φ = ‖f(x*)‖_P), negative outside the ball ‖x − x*‖ ≤ eps; ``q``
    is the linear part's decay rate that was proved; all of it holds for every plant T'd0 in
    [1 − Td0_uncertainty, 1 + Td0_uncertainty] x nominal.  ``eps`` bounds ‖x − x*‖ below which the proof says nothing (the float equilibrium's
    residual); ``half_widths`` are those of the box B that was checked; ``c = 0`` means no level
    was certified (``reason`` says why)."""

    scenario: str
    controller: str
    structure: str
    x_star: np.ndarray
    P: np.ndarray
    c: float
    eps: float
    mu: float
    half_widths: np.ndarray
    f_star_max: float
    q: float
    reason: str = ""
    Td0_uncertainty: float = 0.0

    @property
    def P_eig(self) -> np.ndarray:
        """The eigenvalues of P."""
        return np.linalg.eigvalsh(self.P)


def _equilibrium(loop: FinalLoop, x0: np.ndarray) -> np.ndarray:
    """Newton on the closed loop from x0; where the limiter's kink stops it (a final network
    whose equilibrium lies far from x0), Newton on the smooth law first, then on the loop."""
    opts = {"abstol": 1e-13, "max_iter": 50, "error_on_fail": False}
    with BUILD_LOCK:
        rf = ca.rootfinder("eq", "newton", loop.f, opts)
        rf_s = ca.rootfinder("eq_s", "newton", loop.f_smooth, opts)

    def residual(x):
        return np.abs(np.asarray(loop.f(x), dtype=float).ravel()).max()
    with casadi_warnings("terminal region: equilibrium"):
        xs = np.asarray(rf(x0), dtype=float).ravel()
        if not (np.all(np.isfinite(xs)) and residual(xs) <= 1e-9):
            start = np.asarray(rf_s(x0)).ravel()
            if np.all(np.isfinite(start)):
                xs = np.asarray(rf(start), dtype=float).ravel()
    res = residual(xs)
    if not np.all(np.isfinite(xs)) or res > 1e-9:
        raise SolverError(f"terminal region: no closed-loop equilibrium found near the operating "
                          f"point on the final network (residual {res:.3g})")
    return xs


def _lyapunov_P(A: np.ndarray) -> np.ndarray:
    P = sla.solve_continuous_lyapunov(A.T, -np.eye(A.shape[0]))
    return (P + P.T) / 2


def _lmi_P(As: list, n: int, block: bool) -> np.ndarray:
    """P ⪰ I with AᵀP + PA ⪯ −tI for every A in ``As`` (the vertices of the plant set), t as
    large as it goes (trace(P) ≤ 1e6); one 3 x 3 block per machine when ``block``."""
    import cvxpy as cp   # heavy; only the LMI variants need it
    N = 3 * n
    if block:
        perm = np.array([k * n + i for i in range(n) for k in range(3)])   # machine-major order
        T = np.eye(N)[perm]                                                 # z = T x
        blocks = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
        Pz = cp.bmat([[blocks[i] if i == j else np.zeros((3, 3)) for j in range(n)]
                      for i in range(n)])
    else:
        T, Pz = np.eye(N), cp.Variable((N, N), symmetric=True)
    P = T.T @ Pz @ T
    t = cp.Variable()
    cons = [Pz >> np.eye(N), cp.trace(Pz) <= 1e6] + [A.T @ P + P @ A << -t * np.eye(N) for A in As]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver="CLARABEL")
    if prob.status != "optimal" or t.value is None or t.value <= 0:
        what = "block-diagonal P (one block per machine)" if block else "P"
        raise SolverError(f"terminal region: no {what} with AᵀP + PA < 0 at every vertex of the "
                          f"plant set (Clarabel: {prob.status}, margin {t.value})")
    Pv = T.T @ np.asarray(Pz.value) @ T
    return (Pv + Pv.T) / 2


def _vertex_jacobians(loop: FinalLoop, xs: np.ndarray) -> list:
    """A = f'(x*) at every vertex of the T'd0 box (one matrix for the nominal plant)."""
    n, N = len(loop.theta), len(xs)
    e = float(loop.theta[0].rad()) if n else 0.0
    if e == 0:
        return [np.asarray(loop.Jf(xs), dtype=float)]
    return [_sym_free_mid(loop.J(box(xs, np.zeros(N)), [1 + e * (1 if c >> i & 1 else -1)
                                                         for i in range(n)])[0], N)
            for c in range(2 ** n)]


def _decay_over_vertices(P: np.ndarray, As: list) -> float:
    """The decay rate q to claim: −(PA + AᵀP) − qP ≻ 0 is affine in A, and A is affine in the
    reciprocals of the T'd0 scales, so the worst case is at a vertex of the box; 0.999 of it
    for the nominal plant, 0.9 for a box (its interval enclosure is wider than the polytope)."""
    worst = min(float(np.linalg.eigvals(np.linalg.solve(P, -(P @ A + A.T @ P))).real.min())
                for A in As)
    return (0.999 if len(As) == 1 else 0.9) * worst


def _sym_free_mid(balls, N: int) -> np.ndarray:
    return np.array([[float(balls[j * N + i].mid()) for j in range(N)] for i in range(N)])


def terminal_region(case: Case, scenario: str, controller: str, *, K=None,
                    structure: str = "full", c_max: float = 1e4,
                    Td0_uncertainty: float = 0.0) -> TerminalRegion:
    """The largest certified level c of V = x̃ᵀPx̃ on a scenario's final network (module
    docstring), by bisection on log c between 1e-12 and ``c_max``.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        A DFL controller (``robust`` or ``paper``), or one with gains ``K``.
    K : ndarray, optional
        Gains replacing the controller's own.
    structure : {"full", "block-diagonal"}
        The structure of P.
    c_max : float
        The largest level tried.
    Td0_uncertainty : float
        e: the region holds for every plant with each T'd0 in [1 − e, 1 + e] x nominal (the
        equilibrium does not move: T'd0 only divides the flux equation; the decay of A and the
        Hessian bound are proved over the whole set).

    Returns
    -------
    TerminalRegion
    """
    if structure not in ("full", "block-diagonal"):
        raise DataError(f"structure: 'full' or 'block-diagonal', got {structure!r}")
    loop, x0 = final_loop(case, scenario, controller, K, Td0_uncertainty)
    xs = _equilibrium(loop, x0)
    A = np.asarray(loop.Jf(xs), dtype=float)
    if np.linalg.eigvals(A).real.max() >= 0:
        raise SolverError(f"terminal region: the closed loop's equilibrium on the final network "
                          f"is not exponentially stable (largest real part "
                          f"{np.linalg.eigvals(A).real.max():.3g})")
    As = _vertex_jacobians(loop, xs)
    if structure == "full" and len(As) == 1:
        P = _lyapunov_P(A)
    else:
        P = _lmi_P(As, case.n, block=structure == "block-diagonal")
    q = _decay_over_vertices(P, As)
    f_star = loop.fI(box(xs, np.zeros(len(xs))), loop.theta)[0]
    f_max = max(float(abs(v).upper()) for v in f_star)
    ev = np.linalg.eigvalsh(P)
    phi = math.sqrt(ev.max() * len(xs)) * f_max                       # ≥ ‖f(x*)‖_P
    reasons = {}

    def ok(logc: float) -> bool:
        good, why, _, _ = check_level(loop, xs, P, 10 ** logc, q)
        reasons[logc] = why
        return good
    if not ok(-12.0):
        return TerminalRegion(scenario, controller, structure, xs, P, 0.0, math.inf, 0.0,
                              np.zeros(len(xs)), f_max, q, reasons[-12.0], Td0_uncertainty)
    hi = math.log10(c_max)
    if ok(hi):
        lo = hi
    else:
        lo, hi = bisect_boundary(ok, -12.0, hi, tol=0.01)
    c = 10 ** lo
    _, _, hw, mu = check_level(loop, xs, P, c, q)
    eps = 2 * phi / mu / math.sqrt(ev.min()) * (1 + 1e-6)
    return TerminalRegion(scenario, controller, structure, xs, P, c, eps, mu, hw, f_max, q,
                          reasons.get(hi, ""), Td0_uncertainty)
