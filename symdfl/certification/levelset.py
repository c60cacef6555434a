r"""The proof that V = x̃ᵀPx̃ decreases on a level set {V ≤ c} around the closed-loop
equilibrium of a final network (the terminal region's step 3, :mod:`.terminal`).

For the level c, the box B ⊇ E = {x̃ᵀPx̃ ≤ c} with half-widths sqrt(c (P⁻¹)_ii) (P⁻¹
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
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb, arb_mat

from .finalloop import FinalLoop
from .interval import box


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
