r"""A certified terminal region: a sublevel set of V = x̃ᵀPx̃ around the closed-loop equilibrium
of a scenario's final network, on which V decreases — proved in ball arithmetic.

For the plant (1)-(10) with saturation, the derived law (15) with its bumpless v0 and the
limiter, on the final network of a scenario (reclosed, or open if the line stays open):

1. the equilibrium x* (Newton on the compiled-free CasADi Function, then checked: the ball
   enclosure of f(x*) is reported);
2. P from the Lyapunov equation AᵀP + PA = −I of the Jacobian A = f'(x*) (``structure="full"``),
   or a block-diagonal P (one 3 x 3 block per machine) from an LMI (cvxpy + Clarabel,
   ``structure="block-diagonal"``); P is only a candidate, the proof does not trust it;
3. for a level c, the box B ⊇ E = {x̃ᵀPx̃ ≤ c} with half-widths sqrt(c (P⁻¹)_ii) (P⁻¹
   enclosed in ball arithmetic).  The proof uses the *smooth* law (no limiter, no guard) and
   shows that it is the physical one on E: the guard never acts on B, and E_f before the
   limiter stays strictly within its limits on E (E_f(x) = E_f(x*) + ∇E_f(ξ)·x̃ with ∇E_f over
   B, and |g·x̃| ≤ √c ‖g‖_{P⁻¹}).  Then, with x̃ = x − x*, A = f'(x*) (enclosed) and the
   Taylor remainder R_i = ½ x̃ᵀ H_i(ξ_i) x̃, ξ_i ∈ E (E is convex), H_i the Hessian of f_i
   over B:

   * the linear part: −(PA + AᵀP) − qP is proved positive definite, so
     x̃ᵀ(PA + AᵀP)x̃ ≤ −q V;
   * the remainder: |x̃ᵀH_i x̃| ≤ η_i V with η_i = λ_i + dᵀ rad(H_i) d, where λ_i P ∓ mid(H_i)
     are proved positive semi-definite and d_j = sqrt((P⁻¹)_jj) (so |x̃_j| ≤ d_j √V).  The
     bound is taken for the combinations (LᵀR)_k = ½ x̃ᵀ(Σ_i L_ik H_i)x̃, P = LLᵀ + E (L the
     float Cholesky factor, E enclosed), so that signs cancel before any absolute value; by
     Cauchy–Schwarz in the P inner product |2x̃ᵀPR| ≤ 2√V sqrt(RᵀPR) ≤ κ V^{3/2} with
     κ = ‖η̃‖ sqrt(1 + ‖L⁻¹EL⁻ᵀ‖_F), or κ = sqrt(ηᵀ|P|η) from the H_i themselves (|P|
     entrywise), whichever is smaller;
   * the equilibrium's residual: |2x̃ᵀPf(x*)| ≤ 2√V φ with φ = ‖f(x*)‖_P.

   .. math::
       \dot V \le \sqrt V\,\bigl(-(q - κ\sqrt c)\sqrt V + 2φ\bigr) < 0
       \quad\text{for } 2φ/(q - κ\sqrt c) < \sqrt V \le \sqrt c,

   so the level is certified when q − κ√c > 0 (certainly); μ = q − κ√c is the decay rate
   reported and ε (in ‖x̃‖) bounds the ball around x* inside which nothing is claimed (of the
   order of the float equilibrium's residual, ~1e-12).  {V ≤ c} is positively invariant and
   every trajectory in it reaches that ball.  This second-order form replaced one that asked
   every matrix of P J(B) + J(B)ᵀP to be negative definite, J(B) the interval Jacobian over
   B: on case 1 (printed gains, Lyapunov P) the certified level rose from 6.3e-7 to 3.5e-5
   (2026-12-18); float sampling of V̇ on {V = c} puts this P's own limit between 1e-4 and 1e-3.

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
from flint import arb, arb_mat

from ..chatter import casadi_warnings
from ..control.controllers import KIND, closed_loop_parameters
from ..data.types import Case
from ..errors import DataError, SolverError
from ..grid.stages import prepare
from ..numerics import bisect_boundary
from ..options import DEFAULT_OPTIONS
from ..symbolic.closedloop import Layout, closed_loop
from ..symbolic.model import MACHINE_FIELDS
from .interval import IntervalFunction, box

#: The singularity guard of the law (p.u.): the simulator's.
IQ_GUARD = DEFAULT_OPTIONS.iq_guard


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


@dataclass(frozen=True)
class FinalLoop:
    """The closed loop on a scenario's final network: ``f`` and ``Jf`` (CasADi, floats), and
    ball enclosures of the Jacobian ``J``, of ``aux`` = (E_f before the limiter, guard) and of
    ``fI`` = f; of the smooth law (no limiter, no guard): ``H`` the Hessian of f (column-major
    N² x N) and ``gE`` = (∂E_f/∂x, E_f); the limits of E_f; ``theta``, the balls of the plant
    T'd0 scale factors (the interval functions take (x, theta); ``f`` and ``Jf`` are nominal)."""

    f: ca.Function
    Jf: ca.Function
    J: IntervalFunction
    aux: IntervalFunction
    fI: IntervalFunction
    H: IntervalFunction
    gE: IntervalFunction
    Ef_min: np.ndarray
    Ef_max: np.ndarray
    theta: list


def with_Td0_scale(p: np.ndarray, n: int, theta: ca.SX) -> ca.SX:
    """The packed parameters ``p`` with every machine's plant T'd0 multiplied by ``theta``
    (the law keeps the nominal T'd0, which it was designed with).

    Parameters
    ----------
    p : ndarray
        The packed parameter vector (:class:`symdfl.symbolic.closedloop.Layout`).
    n : int
        Machines.
    theta : casadi.SX
        n scale factors.
    """
    ps = ca.SX(ca.DM(p))
    k0 = Layout(n).offset("mach") + n * MACHINE_FIELDS.index("Td0_p")
    for i in range(n):
        ps[k0 + i] = p[k0 + i] * theta[i]
    return ps


def final_loop(case: Case, scenario: str, controller: str, K=None,
               Td0_uncertainty: float = 0.0) -> tuple[FinalLoop, np.ndarray]:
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
    Td0_uncertainty : float
        e: every plant T'd0 anywhere in [1 − e, 1 + e] x nominal (the enclosures ``J``, ``fI``
        and ``H`` hold for all of them; ``f`` and ``Jf`` are the nominal plant's).

    Returns
    -------
    (FinalLoop, x0)
    """
    if KIND.get(controller) != "dfl":
        raise DataError(f"controller: a terminal region is certified for the DFL controllers "
                        f"(robust, paper, or gains), not {controller!r}")
    if not (math.isfinite(Td0_uncertainty) and 0 <= Td0_uncertainty < 1):
        raise DataError(f"Td0_uncertainty: a fraction in [0, 1), got {Td0_uncertainty!r}")
    prep = prepare(case, scenario)
    _, common, x0, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], controller, K=K)
    final = prep.stages[-1]
    n = case.n
    p = Layout(n).pack(G=final.G, B=final.B, v0=v0, **common)
    rhs = closed_loop(n, "dfl", iq_guard=IQ_GUARD).expand()
    x, th = ca.SX.sym("x", 3 * n), ca.SX.sym("theta", n)
    xdot, _, _, _, guard, Ef_raw = rhs(x, p, ca.DM.ones(n) * 2)
    xdot_t = rhs(x, with_Td0_scale(p, n, th), ca.DM.ones(n) * 2)[0]
    f = ca.Function("f_final", [x], [xdot])
    J = ca.Function("J_final", [x, th], [ca.densify(ca.jacobian(xdot_t, x))])
    aux = ca.Function("aux_final", [x], [Ef_raw, guard])       # the law: no plant T'd0 in it
    smooth = closed_loop(n, "dfl", iq_guard=0.0).expand()     # guard 0: it never acts
    s_dot, _, _, _, _, s_Ef = smooth(x, with_Td0_scale(p, n, th), ca.DM.zeros(n))  # m = 0
    H = ca.Function("H_final", [x, th], [ca.densify(ca.jacobian(ca.vec(ca.jacobian(s_dot, x)), x))])
    gE = ca.Function("gE_final", [x, th], [ca.densify(ca.jacobian(s_Ef, x)), s_Ef])
    theta = [arb(1, Td0_uncertainty) for _ in range(n)]
    loop = FinalLoop(f, ca.Function("Jf_final", [x], [ca.densify(ca.jacobian(xdot, x))]),
                     IntervalFunction(J), IntervalFunction(aux),
                     IntervalFunction(ca.Function("fI_final", [x, th], [xdot_t])),
                     IntervalFunction(H), IntervalFunction(gE),
                     np.array(common["Ef_min"], dtype=float), np.array(common["Ef_max"], dtype=float),
                     theta)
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


def _sym_mid(M: arb_mat) -> np.ndarray:
    n = M.nrows()
    m = np.array([[float(M[i, j].mid()) for j in range(n)] for i in range(n)])
    return (m + m.T) / 2


def _remainder_bound(Hi: arb_mat, P: np.ndarray, Pa: arb_mat, d: list) -> arb | None:
    """η with |x̃ᵀ H x̃| ≤ η x̃ᵀPx̃ for every H in the ball matrix ``Hi`` (module docstring)."""
    mid = _sym_mid(Hi)
    lam = float(np.abs(np.linalg.eigvals(np.linalg.solve(P, mid)).real).max()) * (1 + 1e-6) + 1e-12
    Ma = arb_mat(mid.tolist())
    if not (_pd_margin_certified(lam * Pa - Ma) and _pd_margin_certified(lam * Pa + Ma)):
        return None
    N = len(d)
    spread = arb(0)
    for j in range(N):
        for k in range(N):
            spread += d[j] * d[k] * arb(abs(Hi[j, k] - mid[j, k]).upper())
    return arb(lam) + spread


def _linear_decay(loop: FinalLoop, x_star: np.ndarray, Pa: arb_mat, q: float) -> bool:
    """Whether −(PA + AᵀP) − qP ≻ 0 is proved for A = f'(x*) of every plant in the T'd0 box:
    on the whole box, or else on each of k^n sub-boxes (k = 2, 4, ..., 32), since the
    elimination's wrapping grows with the box (case 1, e = 0.1: k = 16 or 32 was needed)."""
    N, n = len(x_star), len(loop.theta)
    xb = box(x_star, np.zeros(N))
    for k in (1, 2, 4, 8, 16, 32):
        ok = True
        for idx in range(k ** n if loop.theta[0].rad() > 0 else 1):
            th = []
            for i, t in enumerate(loop.theta):
                j = idx // k ** i % k
                lo, w = float(t.lower()), float(t.rad()) * 2 / k
                th.append(t if k == 1 else arb(lo + (j + 0.5) * w, w / 2 * (1 + 1e-12)))
            A = _col_major(loop.J(xb, th)[0], N)
            if not _pd_margin_certified(-(Pa * A + A.transpose() * Pa) - arb(q) * Pa):
                ok = False
                break
        if ok:
            return True
        if not loop.theta[0].rad() > 0:
            return False
    return False


def _kappa_entrywise(Hs: list, P: np.ndarray, Pa: arb_mat, d: list) -> float:
    """κ = sqrt(ηᵀ|P|η), η_i the bound of H_i (module docstring), or inf."""
    N = len(d)
    eta = [_remainder_bound(Hi, P, Pa, d) for Hi in Hs]
    if any(e is None for e in eta):
        return math.inf
    ea = arb_mat([[e] for e in eta])
    absP = arb_mat(N, N, [abs(Pa[a, b]) for a in range(N) for b in range(N)])
    return float((ea.transpose() * absP * ea)[0, 0].sqrt().upper())


def _kappa_cholesky(Hs: list, P: np.ndarray, Pa: arb_mat, d: list) -> float:
    """κ = ‖η̃‖ sqrt(1 + ‖L⁻¹EL⁻ᵀ‖_F), η̃_k the bound of Σ_i L_ik H_i (module docstring), or
    inf."""
    N = len(d)
    Lf = np.linalg.cholesky(P)                       # P = L Lᵀ + E, E enclosed
    La = arb_mat(Lf.tolist())
    Linv = La.inv()
    M = Linv * (Pa - La * La.transpose()) * Linv.transpose()
    m2 = sum(abs(M[a, b]) ** 2 for a in range(N) for b in range(N))
    eta2 = arb(0)
    for k in range(N):                               # (Lᵀ R)_k = ½ x̃ᵀ (Σ_i L_ik H_i) x̃
        Hk = Hs[0] * arb(Lf[0, k])
        for i in range(1, N):
            Hk = Hk + Hs[i] * arb(Lf[i, k])
        e = _remainder_bound(Hk, P, Pa, d)
        if e is None:
            return math.inf
        eta2 += e * e
    return float((eta2 * (1 + arb(m2.upper()).sqrt())).sqrt().upper())


def check_level(loop: FinalLoop, x_star: np.ndarray, P: np.ndarray, c: float,
                q: float) -> tuple[bool, str, np.ndarray, float]:
    """Whether level ``c`` is certified (module docstring, step 3).

    Parameters
    ----------
    loop : FinalLoop
        The final network's closed loop (:func:`final_loop`).
    x_star : ndarray
        The equilibrium.
    P : ndarray
        The candidate P (its float entries are used exactly; nothing about it is trusted).
    c : float
        The level.
    q : float
        The decay rate of the linear part claimed: −(PA + AᵀP) − qP ≻ 0 is proved.

    Returns
    -------
    (certified, reason, half-widths of the box, mu = q − κ√c)
    """
    N = len(x_star)
    Pa = arb_mat(P.tolist())
    if not _pd_margin_certified(Pa):
        return False, "P is not proved positive definite", np.zeros(N), 0.0
    Pinv = Pa.inv()
    d = [Pinv[j, j].sqrt() for j in range(N)]
    hw = np.array([math.sqrt(c) * float(dj.upper()) for dj in d]) * (1 + 1e-12)
    B = box(x_star, hw)
    if not loop.aux(B)[1][0] == 0:
        return False, "the law's singularity guard may act on the box", hw, 0.0
    grad, Ef0 = loop.gE(B, loop.theta)[0], loop.gE(box(x_star, np.zeros(N)), loop.theta)[1]
    n = len(Ef0)
    for i in range(n):
        g = [grad[i + n * k] for k in range(N)]
        gm = arb_mat([[v.mid()] for v in g])
        gr = arb_mat([[arb(v.rad())] for v in g])
        absPinv = arb_mat(N, N, [abs(Pinv[a, b]) for a in range(N) for b in range(N)])
        dev = arb(c).sqrt() * ((gm.transpose() * Pinv * gm)[0, 0].sqrt()
                               + (gr.transpose() * absPinv * gr)[0, 0].sqrt())
        if not (Ef0[i] - dev > loop.Ef_min[i] and Ef0[i] + dev < loop.Ef_max[i]):
            return False, f"E_f of machine {i + 1} may reach a limit on the level set", hw, 0.0
    if not _linear_decay(loop, x_star, Pa, q):
        return False, f"the linear part is not proved to decay at rate {q:.3g}", hw, 0.0
    H = loop.H(B, loop.theta)[0]
    Hs = [arb_mat(N, N, [H[i + N * j + N * N * k] for j in range(N) for k in range(N)])
          for i in range(N)]
    kappa = min(_kappa_entrywise(Hs, P, Pa, d), _kappa_cholesky(Hs, P, Pa, d))
    if not math.isfinite(kappa):
        return False, "no bound of the Hessian of f on the box", hw, 0.0
    mu = arb(q) - arb(kappa) * arb(c).sqrt()
    if not mu > 0:
        return False, "the Taylor remainder outweighs the linear decay on the level set", hw, 0.0
    return True, "", hw, float(mu.lower())


def _col_major(balls, N: int) -> arb_mat:
    return arb_mat(N, N, [balls[j * N + i] for i in range(N) for j in range(N)])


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
