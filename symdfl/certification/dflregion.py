r"""The checker's proof of a DFL proof file's terminal region (issue 15), with its own code:
V = x̃ᵀPx̃ (x̃ = x − x*, P and x* the file's binary64 numbers, exact) decreases on {V ≤ c}
of the final network's closed loop (:mod:`.dflplant`).  Nothing is shared with the producer
(:mod:`.terminal`, :mod:`.levelset`).

In ball arithmetic:

1. P is positive definite (every pivot of an elimination certainly > 0);
2. the box B = x* ± sqrt(c (P⁻¹)_jj) holds the ellipsoid E = {V ≤ c}; on B, |I_q| stays above
   the law's guard and E'_q > 0;
3. the law before the limiter stays strictly within the limits on E:
   |E_f^raw(x) − E_f^raw(x*)| ≤ √c (‖mid g‖_{P⁻¹} + ‖rad g‖_{|P⁻¹|}), g = ∇E_f^raw over B;
   so on E the plant's right-hand side is the smooth one f (no limiter, no guard);
4. with A = f'(x*): −(PA + AᵀP) − qP ≻ 0 (q the file's decay rate);
5. the Taylor remainder R_i = ½ x̃ᵀH_i(ξ)x̃ (H_i the Hessian of f_i over B ⊇ E, E convex):
   |x̃ᵀHx̃| ≤ η V with η = λ + dᵀ rad(H) d, λ P ∓ mid(H) ⪰ 0 proved, d_j = sqrt((P⁻¹)_jj);
   κ the smaller of sqrt(ηᵀ|P|η) and, through P's Cholesky factor L (P = LLᵀ + E_L),
   ‖η̃‖ sqrt(1 + ‖L⁻¹E_L L⁻ᵀ‖_F) with η̃_k the bound of Σ_i L_ik H_i; then
   |2x̃ᵀPR| ≤ κ V^{3/2};
6. μ = q − κ√c > 0 and the equilibrium's residual φ = ‖f(x*)‖_P bound
   V̇ ≤ √V(−μ√V + 2φ) < 0 for 2φ/μ < √V ≤ √c, with 2φ/μ < √c.

So {V ≤ c} is positively invariant and every trajectory in it reaches {√V ≤ 2φ/μ}.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
from flint import arb, arb_mat

from ..concurrency import BUILD_LOCK  # CasADi's global build lock, not proof logic
from .cctplant import CctRejected
from .ballsx import BallFunction
from .dflplant import MACHINE_PARAMS, closed_loop
from .dfltube import Flow


def _eye(N: int) -> arb_mat:
    return arb_mat(N, N, [int(i == j) for i in range(N) for j in range(N)])


def positive_definite(S: arb_mat) -> bool:
    """Whether the symmetric ball matrix S is certainly positive definite (every pivot of an
    elimination without pivoting certainly > 0).

    Parameters
    ----------
    S : arb_mat
        The matrix.
    """
    n = S.nrows()
    a = [[S[i, j] for j in range(n)] for i in range(n)]
    for k in range(n):
        if not a[k][k] > 0:
            return False
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            for j in range(k + 1, n):
                a[i][j] = a[i][j] - f * a[k][j]
    return True


@functools.lru_cache(maxsize=8)
def _smooth_functions(n: int) -> tuple:
    """(f, J, the Hessians, E_f^raw, its gradient) of the smooth loop as BallFunctions."""
    with BUILD_LOCK:                     # CasADi's graph building is not thread-safe
        x, qs, f, sig = closed_loop(n, limiter=False)
        N = 3 * n
        # H_i[j, k] = ∂J_ij/∂x_k: row j of H_i is row i + N j of DJ, the Jacobian of vec J
        # (which encloses tighter in balls than CasADi's hessian here: case 1, κ 84 vs 142)
        DJ = ca.jacobian(ca.vec(ca.jacobian(f, x)), x)
        H = [ca.vertcat(*[DJ[i + N * j, :].T for j in range(N)]) for i in range(N)]
        outs = {"fs": f, "Js": ca.densify(ca.jacobian(f, x)),
                "Hs": ca.densify(ca.vertcat(*[ca.vec(h) for h in H])),
                "Ef": sig["Ef_raw"], "gE": ca.vec(ca.densify(ca.jacobian(sig["Ef_raw"], x)))}
        return tuple(BallFunction(ca.Function(k, [x, qs], [v])) for k, v in outs.items())


class SmoothLoop:
    """The final network's smooth closed loop (no limiter) for the region: f, J, the Hessians
    of every f_i, and ∇E_f^raw, replayed in balls.

    Parameters
    ----------
    n : int
        Machines.
    q : list of arb
        The final stage's parameters.
    """

    def __init__(self, n: int, q: list):
        self.f, self.J, self.H, self.Ef, self.gE = _smooth_functions(n)   # one build per n
        self.n, self.N, self.q = n, 3 * n, q

    def matrix(self, vals: list, k: int = 0) -> arb_mat:
        """The k-th N x N column-major block of ``vals`` as a matrix.

        Parameters
        ----------
        vals : list of arb
            A replayed output.
        k : int
            The block.
        """
        N, o = self.N, k * self.N * self.N
        return arb_mat(N, N, [vals[o + j * N + i] for i in range(N) for j in range(N)])


def _sym_mid(M: arb_mat) -> np.ndarray:
    n = M.nrows()
    m = np.array([[float(M[i, j].mid()) for j in range(n)] for i in range(n)])
    return (m + m.T) / 2


def _eta(Hm: arb_mat, P: np.ndarray, Pa: arb_mat, d: list) -> arb | None:
    """η with |x̃ᵀHx̃| ≤ η x̃ᵀPx̃ for every H in the ball matrix (step 5), or None."""
    mid = _sym_mid(Hm)
    lam = float(np.abs(np.linalg.eigvals(np.linalg.solve(P, mid)).real).max()) * (1 + 1e-6) + 1e-12
    Ma = arb_mat(mid.tolist())
    if not (positive_definite(lam * Pa - Ma) and positive_definite(lam * Pa + Ma)):
        return None
    N = len(d)
    spread = sum((d[j] * d[k] * arb(abs(Hm[j, k] - mid[j, k]).upper())
                  for j in range(N) for k in range(N)), arb(0))
    return arb(lam) + spread


def _kappa(Hs: list, P: np.ndarray, Pa: arb_mat, d: list) -> float:
    """κ of step 5 (the smaller bound), inf when neither holds."""
    N = len(d)
    etas = [_eta(Hm, P, Pa, d) for Hm in Hs]
    best = math.inf
    if all(e is not None for e in etas):
        ea = arb_mat([[e] for e in etas])
        absP = arb_mat(N, N, [abs(Pa[a, b]) for a in range(N) for b in range(N)])
        best = float((ea.transpose() * absP * ea)[0, 0].sqrt().upper())
    Lf = np.linalg.cholesky(P)
    La = arb_mat(Lf.tolist())
    Li = La.inv()
    EL = Li * (Pa - La * La.transpose()) * Li.transpose()
    frob = sum((abs(EL[a, b]) ** 2 for a in range(N) for b in range(N)), arb(0))
    eta2 = arb(0)
    for k in range(N):
        Hk = Hs[0] * arb(Lf[0, k])
        for i in range(1, N):
            Hk = Hk + Hs[i] * arb(Lf[i, k])
        e = _eta(Hk, P, Pa, d)
        if e is None:
            return best
        eta2 += e * e
    return min(best, float((eta2 * (1 + arb(frob.upper()).sqrt())).sqrt().upper()))


def check_region(loop: SmoothLoop, flow: Flow, x_star: np.ndarray, P: np.ndarray, c: float,
                 q: float) -> dict:
    """Verify the terminal region (module docstring); return ``{"mu", "eps_sqrtV", "c"}`` or
    raise :class:`CctRejected` naming the step that fails.

    Parameters
    ----------
    loop : SmoothLoop
        The final network's smooth closed loop.
    flow : Flow
        The same network's closed loop with the limiter (its guard signals).
    x_star, P : ndarray
        The file's centre and matrix (binary64, taken exactly).
    c, q : float
        The level and the decay rate claimed.
    """
    N = loop.N
    if not (c > 0 and q > 0):
        raise CctRejected(f"terminal region: c = {c!r} and q = {q!r} must be positive")
    Pa = arb_mat(P.tolist())
    if not np.array_equal(P, P.T) or not positive_definite(Pa):
        raise CctRejected("terminal region: P is not proved symmetric positive definite")
    Pinv = Pa.inv()
    d = [Pinv[j, j].sqrt() for j in range(N)]
    sc = arb(c).sqrt()
    B = [arb(float(x_star[j])) + arb(0, 1) * sc * d[j] for j in range(N)]
    xs = [arb(float(v)) for v in x_star]
    if not flow.safe(B):
        raise CctRejected("terminal region: on its box |I_q| may reach the law's guard or "
                          "E'_q may reach 0")
    g, _ = loop.gE(B, loop.q)
    E0, _ = loop.Ef(xs, loop.q)
    Ef_min, Ef_max = _limits(loop)
    absPinv = arb_mat(N, N, [abs(Pinv[a, b]) for a in range(N) for b in range(N)])
    n = loop.n
    for i in range(n):
        gi = [g[i + n * k] for k in range(N)]
        gm = arb_mat([[v.mid()] for v in gi])
        gr = arb_mat([[arb(v.rad())] for v in gi])
        dev = sc * ((gm.transpose() * Pinv * gm)[0, 0].sqrt()
                    + (gr.transpose() * absPinv * gr)[0, 0].sqrt())
        if not (E0[i] - dev > Ef_min[i] and E0[i] + dev < Ef_max[i]):
            raise CctRejected(f"terminal region: E_f of machine {i + 1} may reach a limit on "
                              f"the level set")
    A = loop.matrix(loop.J(xs, loop.q)[0])
    if not positive_definite(-(Pa * A + A.transpose() * Pa) - arb(q) * Pa):
        raise CctRejected(f"terminal region: the linear part is not proved to decay at rate {q!r}")
    Hv, _ = loop.H(B, loop.q)
    kappa = _kappa([loop.matrix(Hv, i) for i in range(N)], P, Pa, d)
    mu = arb(q) - arb(kappa) * sc
    if not (math.isfinite(kappa) and mu > 0):
        raise CctRejected("terminal region: the Taylor remainder outweighs the linear decay on "
                          "the level set")
    fs = arb_mat([[v] for v in loop.f(xs, loop.q)[0]])
    phi = (fs.transpose() * Pa * fs)[0, 0].sqrt()
    eps = 2 * phi / mu
    if not eps < sc:
        raise CctRejected("terminal region: the equilibrium's residual leaves no level set")
    return {"mu": float(mu.lower()), "eps_sqrtV": float(eps.upper()), "c": c}


def _limits(loop: SmoothLoop) -> tuple[list, list]:
    """(E_f,min, E_f,max) per machine, from the parameter balls."""
    k, base = len(MACHINE_PARAMS), len(loop.q) - len(MACHINE_PARAMS) * loop.n
    lo = [loop.q[base + i * k + MACHINE_PARAMS.index("Ef_min")] for i in range(loop.n)]
    hi = [loop.q[base + i * k + MACHINE_PARAMS.index("Ef_max")] for i in range(loop.n)]
    return lo, hi
