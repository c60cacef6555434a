r"""Validated integration for the checker of DFL certified-CCT proofs (issue 15), with its own
code: nothing is shared with the producer (:mod:`.reach`, :mod:`.clearing`); the closed loop
is :mod:`.dflplant`'s.

A set is a parallelepiped X = m + A r (m a float point, A a float matrix, r balls).  One step
of length h (an exact rational, as a ball) from X, for the flow of one network stage:

1. the a-priori box Y ⊇ hull(X) + [0, h] f(Y), by iterating from an inflated guess
   (Picard–Lindelöf: every trajectory from X stays in Y over the step);
2. the centre x̂ = m + A mid(r): z = x̂ + h f(x̂) + (h²/2) J(Y) f(Y) ∋ φ_h(x̂) (Taylor with the
   Lagrange remainder; J(Y) holds the Clarke Jacobian across a limiter switching);
3. the flow's derivative over the step: W ⊇ I + [0, h] J(Y) W (Picard for Φ' = J Φ), then
   S = I + h J(X) + (h²/2) G(Y) W with G = ∂(J f)/∂x where f is one smooth branch on Y (no
   comparison undecided there), else S = I + h J(Y) W; φ_h(x) − φ_h(x̂) ∈ S (x − x̂);
4. the new parallelepiped: B = mid(S) A, kept when cond(B) < :data:`COND_MAX`, else the Q of
   B's QR with its widest columns first; m' = mid(z), r' = B⁻¹ S A (r − mid r) + B⁻¹ (z − m')
   with B⁻¹ enclosed in ball arithmetic.

Every box on which |I_q| may fall below the law's guard, or E'_q may reach 0, makes the step
fail (the checker's closed loop has no guard: :mod:`.dflplant`).  Also here: the arc of fault
durations {φ(τ, x): 0 ≤ τ ≤ w} as a parallelepiped (:func:`arc`) and the containment of one
parallelepiped in another (:func:`contained`).
"""

from __future__ import annotations

import functools
from fractions import Fraction

import casadi as ca
import numpy as np
from flint import arb, arb_mat, fmpq

from ..concurrency import BUILD_LOCK  # CasADi's global build lock, not proof logic
from .cctplant import CctRejected
from .ballsx import BallFunction
from .dflplant import IQ_GUARD, closed_loop

#: Largest condition number of the parallelepiped before it is re-orthogonalized (the
#: producer's method, which the proof file states).
COND_MAX = 100.0


def exact_ball(q: Fraction) -> arb:
    """The ball of an exact rational.

    Parameters
    ----------
    q : Fraction
        The number.
    """
    return arb(fmpq(q.numerator, q.denominator))


@functools.lru_cache(maxsize=8)
def _functions(n: int) -> tuple:
    """(f, J, G, the guard's signals) of n machines as BallFunctions; the stage enters only
    through the parameter balls, so one build serves every stage and proof."""
    with BUILD_LOCK:                     # CasADi's graph building is not thread-safe
        x, qs, xdot, sig = closed_loop(n)
        J = ca.jacobian(sig["xdot_d"], x)                # the selector form: module dflplant
        G = ca.jacobian(ca.mtimes(J, sig["xdot_d"]), x)
        # each common subexpression once (CasADi's cse: the same expressions, shared)
        return tuple(BallFunction(ca.Function(name, [x, qs], [ca.cse(e)])) for name, e in (
            ("f", xdot), ("J", ca.densify(J)), ("G", ca.densify(G)),
            ("sig", ca.vertcat(sig["Iq"], sig["Eq_p"]))))


class Flow:
    """One stage's closed loop for the checker: f, J, G = ∂(J f)/∂x and the guard's signals,
    replayed in balls with the stage's parameter balls ``q``.

    Parameters
    ----------
    n : int
        Machines.
    q : list of arb
        The stage's parameters (:func:`.dflplant.parameters`).
    """

    def __init__(self, n: int, q: list):
        self.f, self.J, self.G, self.sig = _functions(n)     # one build per n, every stage
        self.N, self.q, self.n = 3 * n, q, n

    def safe(self, X: list) -> bool:
        """Whether |I_q| > the guard and E'_q > 0 certainly on the box X.

        Parameters
        ----------
        X : list of arb
            The box.
        """
        s, _ = self.sig(X, self.q)
        return all(abs(v) > IQ_GUARD for v in s[:self.n]) and all(v > 0 for v in s[self.n:])

    def mat(self, fun: BallFunction, X: list) -> tuple[arb_mat, bool]:
        """(the N x N matrix of a Jacobian-like output on X, decided).

        Parameters
        ----------
        fun : BallFunction
            ``J`` or ``G``.
        X : list of arb
            The box.
        """
        v, dec = fun(X, self.q)
        N = self.N
        return arb_mat(N, N, [v[j * N + i] for i in range(N) for j in range(N)]), dec


def _inflated(Z: list) -> list:
    return [z.mid() + arb(0, float(z.rad()) * 1.5 + 1e-15) for z in Z]


def hull(m: np.ndarray, A: np.ndarray, r: list) -> list:
    """Balls holding every point of the parallelepiped m + A r.

    Parameters
    ----------
    m, A, r : ndarray, ndarray, list of arb
        The parallelepiped.
    """
    Ar = arb_mat(A.tolist()) * arb_mat([[v] for v in r])
    return [arb(float(m[i])) + Ar[i, 0] for i in range(len(m))]


def a_priori(flow: Flow, X: list, H: arb, tries: int = 8) -> list | None:
    """Y with X + H f(Y) ⊆ Y (H the time interval [0, h] as a ball), or None.

    Parameters
    ----------
    flow : Flow
        The stage.
    X : list of arb
        The box at the step's start.
    H : arb
        [0, h].
    tries : int
        Picard iterations.
    """
    F, _ = flow.f(X, flow.q)
    Y = _inflated([x + H * v for x, v in zip(X, F)])
    for _ in range(tries):
        if not all(y.is_finite() for y in Y) or not flow.safe(Y):
            return None
        F, _ = flow.f(Y, flow.q)
        Z = [x + H * v for x, v in zip(X, F)]
        if all(z.is_finite() for z in Z) and all(y.contains(z) for y, z in zip(Y, Z)):
            return Z
        Y = _inflated(Z)
    return None


def _variational(flow: Flow, X: list, Y: list, h: arb, JY: arb_mat, smooth: bool):
    N = flow.N
    eye = arb_mat(N, N, [int(i == j) for i in range(N) for j in range(N)])
    H = arb(0, 1) * h / 2 + h / 2                              # [0, h]
    W = eye + H * JY
    W = arb_mat(N, N, [W[i, j].mid() + arb(0, float(W[i, j].rad()) * 1.5 + 1e-15)
                       for i in range(N) for j in range(N)])
    for _ in range(10):
        W2 = eye + H * (JY * W)
        if all(W[i, j].contains(W2[i, j]) for i in range(N) for j in range(N)):
            break
        W = arb_mat(N, N, [W2[i, j].mid() + arb(0, float(W2[i, j].rad()) * 1.5 + 1e-15)
                           for i in range(N) for j in range(N)])
    else:
        return None
    if smooth:
        JX, _ = flow.mat(flow.J, X)
        GY, _ = flow.mat(flow.G, Y)
        return eye + h * JX + (h * h / 2) * (GY * W2), True
    return eye + h * (JY * W2), False


def step(flow: Flow, m: np.ndarray, A: np.ndarray, r: list, h: Fraction):
    """One validated step (module docstring): (m', A', r', smooth) or None when it fails.

    Parameters
    ----------
    flow : Flow
        The stage.
    m, A, r : ndarray, ndarray, list of arb
        The parallelepiped at the step's start.
    h : Fraction
        The step (s), exactly.
    """
    N = flow.N
    hb = exact_ball(h)
    X = hull(m, A, r)
    if not flow.safe(X):
        return None
    Y = a_priori(flow, X, arb(0, 1) * hb / 2 + hb / 2)
    if Y is None:
        return None
    JY, _ = flow.mat(flow.J, Y)
    FY, smooth = flow.f(Y, flow.q)
    c = np.array([float(v.mid()) for v in r])
    xhat = m + A @ c
    fx, _ = flow.f([arb(float(v)) for v in xhat], flow.q)
    rem = JY * arb_mat([[v] for v in FY])
    z = [arb(float(xhat[i])) + hb * fx[i] + (hb * hb / 2) * rem[i, 0] for i in range(N)]
    var = _variational(flow, X, Y, hb, JY, smooth)
    if var is None:
        return None
    S, smooth = var
    Smid = np.array([[float(S[i, j].mid()) for j in range(N)] for i in range(N)])
    B = Smid @ A
    if not np.all(np.isfinite(B)):
        return None
    if np.linalg.cond(B) >= COND_MAX:
        order = np.argsort([-np.linalg.norm(B[:, j]) * float(r[j].rad()) for j in range(N)])
        B, _ = np.linalg.qr(B[:, order])
    Binv = arb_mat(B.tolist()).inv()
    m_new = np.array([float(v.mid()) for v in z])
    rc = arb_mat([[v - float(ci)] for v, ci in zip(r, c)])
    r_new = (Binv * (S * arb_mat(A.tolist()))) * rc + Binv * arb_mat(
        [[z[i] - float(m_new[i])] for i in range(N)])
    out = [r_new[i, 0] for i in range(N)]
    if not all(v.is_finite() for v in out):
        return None
    return m_new, B, out, smooth


def integrate(flow: Flow, m, A, r, duration: Fraction, h: Fraction, h_switch: Fraction,
              h_min: Fraction = Fraction(1, 10 ** 7), where: str = ""):
    """The set after exactly ``duration`` seconds, and the number of steps: steps of ``h``
    (the last one to the end), halved where a step fails, at most ``h_switch`` where the
    flow is not one smooth branch; raises :class:`CctRejected` below ``h_min``.

    Parameters
    ----------
    flow : Flow
        The stage.
    m, A, r : ndarray, ndarray, list of arb
        The starting parallelepiped.
    duration, h, h_switch, h_min : Fraction
        Seconds, exactly.
    where : str
        The segment's name, for the rejection message.
    """
    t, steps = Fraction(0), 0
    while t < duration:
        hs = min(h, duration - t)
        if duration - (t + hs) < h / 10 ** 9:
            hs = duration - t
        while True:
            res = step(flow, m, A, r, hs)
            if res is not None and (res[3] or hs <= h_switch):
                break
            hs = hs / 2 if res is None else min(hs, h_switch)
            if hs < h_min:
                raise CctRejected(f"{where}: no enclosure with steps above {float(h_min):g} s at "
                                  f"t = {float(t):.6f} s into the segment")
        m, A, r, _ = res
        t += hs
        steps += 1
    return m, A, r, steps


def contained(inner: tuple, outer: tuple) -> bool:
    """Whether the parallelepiped ``inner`` lies in ``outer`` (each (m, A, r)):
    A_o⁻¹ (m_i − m_o) + (A_o⁻¹ A_i) r_i ⊆ r_o, in balls.

    Parameters
    ----------
    inner, outer : tuple
        (m, A, r) each.
    """
    (mi, Ai, ri), (mo, Ao, ro) = inner, outer
    try:
        Aoi = arb_mat(Ao.tolist()).inv()
    except ZeroDivisionError:
        return False
    dm = arb_mat([[arb(float(a)) - arb(float(b))] for a, b in zip(mi, mo)])
    y = Aoi * dm + (Aoi * arb_mat(Ai.tolist())) * arb_mat([[v] for v in ri])
    return all(o.contains(y[i, 0]) for i, o in enumerate(ro))


def arc(flow: Flow, S: tuple, w: Fraction):
    """The set {φ(τ, x): x ∈ S, 0 ≤ τ ≤ w} as a parallelepiped (m, A, r) with one edge along f,
    or None when no a-priori box holds over [0, w]: x(τ) = x + τ f(x) + (τ²/2)(J f)(ξ), ξ in
    the a-priori box.

    Parameters
    ----------
    flow : Flow
        The fault-on stage.
    S : tuple
        (m, A, r) at the shortest duration.
    w : Fraction
        The width of the range of durations (s).
    """
    m, A, r = S
    N = flow.N
    X = hull(m, A, r)
    wb = exact_ball(w)
    tau = arb(0, 1) * wb / 2 + wb / 2                          # [0, w]
    Y = a_priori(flow, X, tau)
    if Y is None:
        return None
    c = np.array([float(v.mid()) for v in r])
    xhat = m + A @ c
    fx, _ = flow.f([arb(float(v)) for v in xhat], flow.q)
    g = np.array([float(v.mid()) for v in fx]) * float(w) / 2
    JX, _ = flow.mat(flow.J, X)
    JY, _ = flow.mat(flow.J, Y)
    FY, _ = flow.f(Y, flow.q)
    dx = arb_mat(A.tolist()) * arb_mat([[v - float(ci)] for v, ci in zip(r, c)])
    df, JfY = JX * dx, JY * arb_mat([[v] for v in FY])
    one_rho = arb(1, 1)                                        # 1 + ρ, ρ ∈ [−1, 1]
    # x(τ) − (x̂ + g) = dx + (1 + ρ)(w/2 f(x̂) − g) + ρ g + τ (f(x) − f(x̂)) + τ²/2 J f
    e = [dx[i, 0] + one_rho * (wb / 2 * fx[i] - float(g[i])) + tau * df[i, 0]
         + tau * tau / 2 * JfY[i, 0] for i in range(N)]
    Q, _ = np.linalg.qr(np.column_stack([g, A]))
    B = np.column_stack([g, Q[:, 1:N]])
    y = arb_mat(B.tolist()).inv() * arb_mat([[v] for v in e])
    return xhat + g, B, [y[0, 0] + arb(0, 1)] + [y[i, 0] for i in range(1, N)]
