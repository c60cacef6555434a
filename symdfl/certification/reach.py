r"""Validated integration in ball arithmetic (issue 15, second part).

Measured on the built-in case 1 with the printed gains, from the operating point through the
0.15 s fault, the open line and the reclosing (``docs/certified-cct-progress.md``): with 0.1 ms
steps the enclosure is 2e-6 wide at the clearing, 5e-5 at the reclosing and 5e-4 when it
enters the certified terminal region (:mod:`.terminal`) 2.2 s after the reclosing, ~100 s of
wall time (:mod:`.clearing` chains the stages).  Left alone it grows without bound ~2.6 s after
the reclosing (the parallelepiped's condition number and the Jacobian's spread feed back),
and a range of fault durations wider than ~1e-5 s does not reach the region.

A set of states is carried in Lohner's form X = m + A r (m a point, A an invertible matrix,
r a vector of balls).  One step of length h from X:

1. an a-priori enclosure Y of every trajectory from X over [0, h]: Y = hull(X) + [0, h] f(Y)
   iterated from an inflated guess until it maps into itself (Picard–Lindelöf); the step is
   halved when it does not;
2. the centre x̂ = m + A mid(r) is advanced with a second-order Taylor step whose remainder
   is enclosed over Y: x(h) ∈ x̂ + h f(x̂) + (h²/2) J(Y) f(Y) (valid for Lipschitz f, the
   limiter's kinks included: J(Y) encloses both sides of a kink);
3. the flow's derivative over the step is enclosed by S (:meth:`StageFlow.variational`:
   second order, I + h J(X) + (h²/2) G(Y) W, where f is one smooth branch on Y; first order,
   I + h J(Y) W, on a step across a kink, which :func:`integrate` keeps short), so
   φ(h, x) − φ(h, x̂) ∈ S (x − x̂);
4. against the wrapping effect, A' = mid(S) A (the parallelepiped method, no wrapping) while
   its condition number stays below :data:`COND_MAX`, else Lohner's QR (Q of mid(S) A with
   its widest columns first); m' = mid(z), r' = A'⁻¹ S A (r − mid r) + A'⁻¹ (z − m'), with
   A'⁻¹ enclosed in ball arithmetic.

Every closed-loop evaluation is :class:`symdfl.certification.interval.IntervalFunction`
over CasADi's own expressions (limiter and singularity guard included), so the enclosure is
of the plant model (1)–(10) with the derived law, not of a re-typed copy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb, arb_mat

from ..concurrency import BUILD_LOCK
from ..errors import DataError, SolverError
from .interval import IntervalFunction

#: Largest condition number of the parallelepiped A before it is re-orthogonalized.  Measured
#: on case 1 (printed gains, 0.1 ms steps): with 1e4 the tube blew up 1.0 s after the
#: reclosing, with 1e3 1.6 s after, with 100 2.6 s after; always QR (1) failed earlier.
COND_MAX = 100.0


@dataclass
class LohnerSet:
    """X = m + A r: ``m`` (N floats), ``A`` (N x N floats), ``r`` (N balls)."""

    m: np.ndarray
    A: np.ndarray
    r: list

    @classmethod
    def from_box(cls, lo, hi) -> "LohnerSet":
        """The box [lo, hi] as a Lohner set.

        Parameters
        ----------
        lo, hi : sequence of float
            The box's corners.
        """
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        m = (lo + hi) / 2
        r = [arb(0, float(max(abs(h - c), abs(c - a))) * (1 + 1e-12)) for a, h, c in zip(lo, hi, m)]
        return cls(m, np.eye(len(m)), r)

    def hull(self) -> list:
        """Balls enclosing every point of the set."""
        Ar = arb_mat(self.A.tolist()) * arb_mat([[v] for v in self.r])
        return [arb(float(self.m[i])) + Ar[i, 0] for i in range(len(self.m))]

    def width(self) -> float:
        """The largest width of the hull."""
        return max(2 * float(b.rad()) for b in self.hull())


def _mat(balls, N: int) -> arb_mat:
    return arb_mat(N, N, [balls[j * N + i] for i in range(N) for j in range(N)])   # column-major


def _eye(N: int) -> arb_mat:
    return arb_mat(N, N, [int(i == j) for i in range(N) for j in range(N)])


def _inflate(W: arb_mat) -> arb_mat:
    """W with every radius widened by half (a Picard iteration's next guess)."""
    N, M = W.nrows(), W.ncols()
    return arb_mat(N, M, [W[i, j].mid() + arb(0, float(W[i, j].rad()) * 1.5 + 1e-15)
                          for i in range(N) for j in range(M)])


def _contains(outer, inner) -> bool:
    return all(o.contains(i) for o, i in zip(outer, inner))


class StageFlow:
    """The closed loop of one network stage, enclosed: f and its Jacobian (dense).

    Parameters
    ----------
    rhs : casadi.Function
        ``x -> xdot`` of the stage (SX or MX; expanded).
    """

    def __init__(self, rhs: ca.Function):
        with BUILD_LOCK:                         # CasADi builds are not thread-safe
            x = ca.SX.sym("x", rhs.size1_in(0))
            fx = rhs.expand()(x) if not rhs.is_a("SXFunction") else rhs(x)
            self.N = x.size1()
            self.f = IntervalFunction(ca.Function("f_stage", [x], [fx]))
            Jx = ca.jacobian(fx, x)
            self.J = IntervalFunction(ca.Function("J_stage", [x], [ca.densify(Jx)]))
            G = ca.jacobian(ca.mtimes(Jx, fx), x)              # Φ'' = G Φ on a smooth branch
            self.G = IntervalFunction(ca.Function("G_stage", [x], [ca.densify(G)]))

    def a_priori(self, X: list, h: float, tries: int = 8):
        """An enclosure Y of every trajectory from the balls X over [0, h], or None.

        Parameters
        ----------
        X : list of arb
            The starting set's hull.
        h : float
            The step.
        tries : int
            Picard iterations.
        """
        H = arb(h / 2, h / 2)                                   # the time interval [0, h]
        F = self.f(X)[0]
        Y = [x + H * v for x, v in zip(X, F)]
        Y = [y.mid() + arb(0, float(y.rad()) * 1.5 + 1e-15) if y.is_finite() else y for y in Y]
        for _ in range(tries):
            F = self.f(Y)[0]
            Z = [x + H * v for x, v in zip(X, F)]
            if all(z.is_finite() for z in Z) and _contains(Y, Z):
                return Z
            Y = [z.mid() + arb(0, float(z.rad()) * 1.5 + 1e-15) if z.is_finite() else z
                 for z in Z]
        return None

    def variational(self, X: list, Y: list, h: float, JY: arb_mat | None = None,
                    smooth: bool | None = None) -> tuple[arb_mat, bool] | None:
        """An enclosure S of the flow's derivative over the step, for every start in X, and
        whether the step was smooth; None when the a-priori bound of the derivative fails.

        The derivative Φ of the flow solves Φ' = J Φ, Φ(0) = I (for a Lipschitz f, with J(s)
        in the Clarke Jacobian: the difference of two solutions obeys u' = M(s) u with M(s) in
        the convex hull J(Y)).  W ⊇ Φ([0, h]) comes from the Picard iteration
        W = I + [0, h] J(Y) W.  Where f is one smooth branch on Y (no limiter, guard or
        other kink undecided there) S = I + h J(X) + (h²/2) G(Y) W with G = ∂(J f)/∂x (so
        Φ'' = G Φ): the spread of the step's motion enters only at h²; otherwise
        S = I + h J(Y) W.

        Parameters
        ----------
        X : list of arb
            The hull of the set at the step's start.
        Y : list of arb
            The a-priori enclosure over the step.
        h : float
            The step.
        JY : arb_mat, optional
            J(Y), when the caller has it already.
        smooth : bool, optional
            Whether f is one smooth branch on Y (:meth:`IntervalFunction.evaluate`), when the
            caller has it already.
        """
        N = self.N
        JY = _mat(self.J(Y)[0], N) if JY is None else JY
        eye = _eye(N)
        H = arb(h / 2, h / 2)
        W = _inflate(eye + H * JY)
        for _ in range(10):
            W2 = eye + H * (JY * W)
            if all(W[i, j].contains(W2[i, j]) for i in range(N) for j in range(N)):
                break
            W = _inflate(W2)
        else:
            return None
        if smooth is None:
            _, smooth = self.f.evaluate(Y)
        if smooth:
            return eye + h * _mat(self.J(X)[0], N) + (h * h / 2) * (_mat(self.G(Y)[0], N) * W2), True
        return eye + h * (JY * W2), False

    def step(self, S0: LohnerSet, h: float) -> tuple[LohnerSet, list, bool] | None:
        """One validated step (module docstring), or None when an a-priori enclosure fails.

        Parameters
        ----------
        S0 : LohnerSet
            The set at the step's start.
        h : float
            The step.

        Returns
        -------
        (LohnerSet, list of arb, bool) or None
            The set at the step's end, the a-priori enclosure over the step, and whether the
            step was smooth (:meth:`variational`).
        """
        N = self.N
        X = S0.hull()
        Y = self.a_priori(X, h)
        if Y is None:
            return None
        JY = _mat(self.J(Y)[0], N)
        fy, smooth_Y = self.f.evaluate(Y)
        FY = arb_mat([[v] for v in fy[0]])
        c = np.array([float(v.mid()) for v in S0.r])
        xhat = S0.m + S0.A @ c
        fx = self.f([arb(float(v)) for v in xhat])[0]
        rem = JY * FY
        z = [arb(float(xhat[i])) + h * fx[i] + (h * h / 2) * rem[i, 0] for i in range(N)]
        var = self.variational(X, Y, h, JY, smooth_Y)
        if var is None:
            return None
        S, smooth = var
        Smid = np.array([[float(S[i, j].mid()) for j in range(N)] for i in range(N)])
        B = Smid @ S0.A
        if not np.all(np.isfinite(B)):            # J(Y) lost all accuracy (a guard or a pole)
            return None
        if np.linalg.cond(B) < COND_MAX:          # the parallelepiped: no wrapping
            Q = B
        else:                                     # re-orthogonalize, widest columns first
            order = np.argsort([-np.linalg.norm(B[:, j]) * float(S0.r[j].rad()) for j in range(N)])
            Q, _ = np.linalg.qr(B[:, order])
        Qinv = arb_mat(Q.tolist()).inv()
        m_new = np.array([float(v.mid()) for v in z])
        rc = arb_mat([[v - float(ci)] for v, ci in zip(S0.r, c)])
        C = Qinv * (S * arb_mat(S0.A.tolist()))          # the matrix first: no wrapping
        r_new = C * rc + Qinv * arb_mat([[z[i] - float(m_new[i])] for i in range(N)])
        r_list = [r_new[i, 0] for i in range(N)]
        if not all(v.is_finite() for v in r_list):
            return None
        return LohnerSet(m_new, Q, r_list), Y, smooth


def integrate(flow: StageFlow, S0: LohnerSet, duration: float, h: float, *,
              h_min: float = 1e-7, h_switch: float | None = None) -> tuple[LohnerSet, list]:
    """The set after ``duration`` seconds, and the a-priori enclosures of every step.

    Parameters
    ----------
    flow : StageFlow
        The stage's enclosed closed loop.
    S0 : LohnerSet
        The starting set.
    duration : float
        How long (s); the last step ends exactly there.
    h : float
        The step tried first (halved where the a-priori enclosure fails).
    h_min : float
        Below this step the integration gives up.
    h_switch : float, optional
        The longest step across a kink (a limiter switching, the guard): there the Jacobian
        enclosure holds both branches, and the enclosure widens in proportion to the time
        spent on such steps' overlap, so they are kept short (default ``h``: no limit).

    Returns
    -------
    (LohnerSet, list of (t0, t1, Y))

    Raises
    ------
    DataError
        ``h_switch`` is not a positive number.
    SolverError
        The step fell below ``h_min``: the enclosure cannot be continued.
    """
    if h_switch is not None and not (math.isfinite(h_switch) and h_switch > 0):
        raise DataError(f"h_switch: a positive step in seconds, got {h_switch!r}")
    t, S, tube = 0.0, S0, []
    while t < duration:
        hs = min(h, duration - t)
        if duration - (t + hs) < 1e-9 * h:        # no sliver of a step at the end
            hs = duration - t
        h_kink = h if h_switch is None else min(h, h_switch)
        while True:
            res = flow.step(S, hs)
            if res is not None and (res[2] or hs <= h_kink):
                break
            hs = hs / 2 if res is None else h_kink
            if hs < h_min:
                raise SolverError(f"validated integration: no enclosure with steps above "
                                  f"{h_min:g} s at t = {t:.6f} s (set width {S.width():.3g})")
        S, Y, _ = res
        t_next = duration if duration - (t + hs) < 1e-9 * h else t + hs
        tube.append((t, t_next, Y))
        t = t_next
    return S, tube
