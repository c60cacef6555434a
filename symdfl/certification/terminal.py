r"""A certified terminal region: a sublevel set of V = x̃ᵀPx̃ around the closed-loop equilibrium
of a scenario's final network, on which V decreases — proved in ball arithmetic.

For the plant (1)-(10) with saturation, the derived law (15) with its bumpless v0 and the
limiter, on the final network of a scenario (reclosed, or open if the line stays open):

1. the equilibrium x* (Newton on the compiled-free CasADi Function, then checked: the ball
   enclosure of f(x*) is reported);
2. P from the Lyapunov equation AᵀP + PA = −I of the Jacobian A = f'(x*) (``structure="full"``),
   or a block-diagonal P (one 3 x 3 block per machine) from an LMI (cvxpy + Clarabel,
   ``structure="block-diagonal"``); P is only a candidate, the proof does not trust it;
3. for a level c, the box B ⊇ {x̃ᵀPx̃ ≤ c} with half-widths sqrt(c (P⁻¹)_ii) (P⁻¹ enclosed in
   ball arithmetic), and over B, in ball arithmetic (:mod:`.interval`): the Jacobian J(B) of
   the closed loop (CasADi's, replayed), E_f before the limiter, and the law's singularity
   guard.  The level is certified when, on B, E_f stays strictly within its limits and the
   guard never acts (the law is smooth there) and every symmetric matrix in
   M(B) = P J(B) + J(B)ᵀ P is below −μ I: −mid(M) − (‖rad(M)‖_F + μ) I is proved positive
   definite by an elimination whose pivots are certainly positive.  Then, with x̃ = x − x*,

   .. math::
       \dot V = 2 x̃ᵀ P f(x^*) + x̃ᵀ (P \bar J + \bar Jᵀ P) x̃
             \le 2 \|P\| \|f(x^*)\| \|x̃\| - \mu \|x̃\|^2 < 0
       \quad\text{for } \varepsilon < \|x̃\|,\ x̃ᵀPx̃ \le c,

   (J̄ ∈ J(B) by the mean-value theorem on the convex box), with ε = 2‖P‖‖f(x*)‖/μ, which is
   reported (of the order of the float equilibrium's residual, ~1e-12).  So {V ≤ c} is
   positively invariant and every trajectory in it reaches the ball ‖x̃‖ ≤ ε.

The largest certified c is found by bisection on log c.  This is the terminal region of the
certified critical clearing time (issue 15); reachability (the enclosure of the fault
transient up to this region) is not implemented yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla
from flint import arb, arb_mat

from ..chatter import casadi_warnings
from ..control.controllers import KIND, closed_loop_parameters
from ..data.types import Case
from ..errors import DataError, SolverError
from ..grid.stages import prepare
from ..numerics import bisect_boundary
from ..options import DEFAULT_OPTIONS
from ..symbolic.closedloop import Layout, closed_loop
from .interval import IntervalFunction, box

#: The singularity guard of the law (p.u.): the simulator's.
IQ_GUARD = DEFAULT_OPTIONS.iq_guard


@dataclass(frozen=True)
class TerminalRegion:
    """A certified sublevel set {(x − x*)ᵀP(x − x*) ≤ c} (module docstring).

    ``eps`` bounds ‖x − x*‖ below which the proof says nothing (the float equilibrium's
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
    reason: str = ""

    @property
    def P_eig(self) -> np.ndarray:
        """The eigenvalues of P."""
        return np.linalg.eigvalsh(self.P)


@dataclass(frozen=True)
class FinalLoop:
    """The closed loop on a scenario's final network: ``f`` and ``Jf`` (CasADi, floats), and
    ball enclosures of the Jacobian ``J``, of ``aux`` = (E_f before the limiter, guard) and of
    ``fI`` = f; the limits of E_f."""

    f: ca.Function
    Jf: ca.Function
    J: IntervalFunction
    aux: IntervalFunction
    fI: IntervalFunction
    Ef_min: np.ndarray
    Ef_max: np.ndarray


def final_loop(case: Case, scenario: str, controller: str, K=None) -> tuple[FinalLoop, np.ndarray]:
    """The closed loop on the final network of ``scenario`` and the pre-fault operating state.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        A DFL controller.
    K : ndarray, optional
        Gains replacing the controller's own.

    Returns
    -------
    (FinalLoop, x0)
    """
    if KIND.get(controller) != "dfl":
        raise DataError(f"controller: a terminal region is certified for the DFL controllers "
                        f"(robust, paper, or gains), not {controller!r}")
    prep = prepare(case, scenario)
    _, common, x0, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], controller, K=K)
    final = prep.stages[-1]
    n = case.n
    p = Layout(n).pack(G=final.G, B=final.B, v0=v0, **common)
    rhs = closed_loop(n, "dfl", iq_guard=IQ_GUARD).expand()
    x = ca.SX.sym("x", 3 * n)
    xdot, _, _, _, guard, Ef_raw = rhs(x, p, ca.DM.ones(n) * 2)
    f = ca.Function("f_final", [x], [xdot])
    J = ca.Function("J_final", [x], [ca.densify(ca.jacobian(xdot, x))])
    aux = ca.Function("aux_final", [x], [Ef_raw, guard])
    loop = FinalLoop(f, J, IntervalFunction(J), IntervalFunction(aux), IntervalFunction(f),
                 np.array(common["Ef_min"], dtype=float), np.array(common["Ef_max"], dtype=float))
    return loop, x0


def _equilibrium(loop: FinalLoop, x0: np.ndarray) -> np.ndarray:
    rf = ca.rootfinder("eq", "newton", loop.f, {"abstol": 1e-13, "max_iter": 50,
                                                 "error_on_fail": False})
    with casadi_warnings("terminal region: equilibrium"):
        xs = np.asarray(rf(x0), dtype=float).ravel()
    res = np.abs(np.asarray(loop.f(xs), dtype=float).ravel()).max()
    if not np.all(np.isfinite(xs)) or res > 1e-9:
        raise SolverError(f"terminal region: no closed-loop equilibrium found near the operating "
                          f"point on the final network (residual {res:.3g})")
    return xs


def _lyapunov_P(A: np.ndarray) -> np.ndarray:
    P = sla.solve_continuous_lyapunov(A.T, -np.eye(A.shape[0]))
    return (P + P.T) / 2


def _block_diagonal_P(A: np.ndarray, n: int) -> np.ndarray:
    import cvxpy as cp   # heavy; only the block-diagonal variant needs it
    N = 3 * n
    perm = np.array([k * n + i for i in range(n) for k in range(3)])   # machine-major order
    T = np.eye(N)[perm]                                                 # z = T x
    blocks = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
    Pz = cp.bmat([[blocks[i] if i == j else np.zeros((3, 3)) for j in range(n)] for i in range(n)])
    P = T.T @ Pz @ T
    t = cp.Variable()
    cons = [Pz >> np.eye(N), A.T @ P + P @ A << -t * np.eye(N), cp.trace(Pz) <= 1e6]
    prob = cp.Problem(cp.Maximize(t), cons)
    prob.solve(solver="CLARABEL")
    if prob.status != "optimal" or t.value is None or t.value <= 0:
        raise SolverError(f"terminal region: no block-diagonal P (one block per machine) with "
                          f"AᵀP + PA < 0 (Clarabel: {prob.status}, margin {t.value})")
    Pv = T.T @ np.asarray(Pz.value) @ T
    return (Pv + Pv.T) / 2


def _pd_margin_certified(S: arb_mat) -> bool:
    """Whether the symmetric ball matrix S is certainly positive definite (every pivot of an
    elimination without pivoting is certainly > 0)."""
    n = S.nrows()
    A = [[S[i, j] for j in range(n)] for i in range(n)]
    for k in range(n):
        if not A[k][k] > 0:
            return False
        for i in range(k + 1, n):
            f = A[i][k] / A[k][k]
            for j in range(k + 1, n):
                A[i][j] = A[i][j] - f * A[k][j]
    return True


def _frobenius_upper(M: arb_mat) -> arb:
    n = M.nrows()
    s = arb(0)
    for i in range(n):
        for j in range(n):
            r = M[i, j].rad()
            s += r * r
    return arb(s.upper()).sqrt()


def check_level(loop: FinalLoop, x_star: np.ndarray, P: np.ndarray, Pinv: arb_mat, c: float,
                mu: float) -> tuple[bool, str, np.ndarray]:
    """Whether level ``c`` is certified (module docstring, step 3).

    Parameters
    ----------
    loop : FinalLoop
        The final network's closed loop (:func:`final_loop`).
    x_star : ndarray
        The equilibrium.
    P : ndarray
        The candidate P (its float entries are used exactly).
    Pinv : arb_mat
        An enclosure of P⁻¹.
    c : float
        The level.
    mu : float
        The margin asked for: every matrix in M(B) below −mu I.

    Returns
    -------
    (certified, reason, half-widths of the box)
    """
    N = len(x_star)
    hw = np.array([math.sqrt(c * float(Pinv[i, i].upper())) for i in range(N)]) * (1 + 1e-12)
    B = box(x_star, hw)
    Ef_raw, guard = loop.aux(B)
    for i, e in enumerate(Ef_raw):
        if not (e > loop.Ef_min[i] and e < loop.Ef_max[i]):
            return False, f"E_f of machine {i + 1} may reach a limit on the box", hw
    if not guard[0] == 0:
        return False, "the law's singularity guard may act on the box", hw
    Jb = loop.J(B)[0]
    J = arb_mat(N, N, [Jb[j * N + i] for i in range(N) for j in range(N)])   # column-major
    Pa = arb_mat(P.tolist())
    M = Pa * J + J.transpose() * Pa
    rho = _frobenius_upper(M)
    S = arb_mat(N, N, [-(M[i, j].mid()) - ((rho + mu) if i == j else 0)
                       for i in range(N) for j in range(N)])
    if not _pd_margin_certified(S):
        return False, "P J + Jᵀ P is not proved below -mu I on the box", hw
    return True, "", hw


def terminal_region(case: Case, scenario: str, controller: str, *, K=None,
                    structure: str = "full", c_max: float = 1e4) -> TerminalRegion:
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

    Returns
    -------
    TerminalRegion
    """
    if structure not in ("full", "block-diagonal"):
        raise DataError(f"structure: 'full' or 'block-diagonal', got {structure!r}")
    loop, x0 = final_loop(case, scenario, controller, K)
    xs = _equilibrium(loop, x0)
    A = np.asarray(loop.Jf(xs), dtype=float)
    if np.linalg.eigvals(A).real.max() >= 0:
        raise SolverError(f"terminal region: the closed loop's equilibrium on the final network "
                          f"is not exponentially stable (largest real part "
                          f"{np.linalg.eigvals(A).real.max():.3g})")
    P = _lyapunov_P(A) if structure == "full" else _block_diagonal_P(A, case.n)
    Pinv = arb_mat(P.tolist()).inv()
    mu = 0.25 * -float(np.linalg.eigvalsh(P @ A + A.T @ P).max())       # a quarter of A's margin
    f_star = loop.fI(box(xs, np.zeros(len(xs))))[0]
    f_max = max(float(abs(v).upper()) for v in f_star)
    normP = float(np.linalg.eigvalsh(P).max())
    eps = 2 * normP * f_max * math.sqrt(len(xs)) / mu
    reasons = {}

    def ok(logc: float) -> bool:
        good, why, _ = check_level(loop, xs, P, Pinv, 10 ** logc, mu)
        reasons[logc] = why
        return good
    if not ok(-12.0):
        return TerminalRegion(scenario, controller, structure, xs, P, 0.0, eps, mu,
                              np.zeros(len(xs)), f_max, reasons[-12.0])
    hi = math.log10(c_max)
    if ok(hi):
        lo = hi
    else:
        lo, hi = bisect_boundary(ok, -12.0, hi, tol=0.01)
    c = 10 ** lo
    _, _, hw = check_level(loop, xs, P, Pinv, c, mu)
    return TerminalRegion(scenario, controller, structure, xs, P, c, eps, mu, hw, f_max,
                          reasons.get(hi, ""))
