r"""A proof that the plant survives one fault: the enclosure of its trajectory from the operating
point through the fault, the clearing, the open line and the reclosing, until it lies inside a
certified terminal region (issue 15, third part; the certified CCT over a whole range of
durations is not reached yet, see ``docs/certified-cct-progress.md``).

For a scenario, a DFL controller and a fault duration d (or every duration in [d, d + w]):

1. **the operating point.** Krawczyk's test on the pre-fault closed loop proves that a ball of
   radius ``r0`` around the float operating point x0 holds exactly one equilibrium x_op:
   K(X) = x0 − Y f(x0) + (I − Y J(X))(X − x0) ⊂ int X with Y ≈ J(x0)⁻¹, all in ball
   arithmetic.  The proof starts from that ball, so it is about the true operating point;
2. **the fault-on stage** from the ball for d seconds (:func:`.reach.integrate`);
3. **a range of durations** [d, d + w]: the set {φ_F(τ, X) : 0 ≤ τ ≤ w} is enclosed as a
   parallelepiped with one edge along f_F, x(τ) ∈ x̂ + τ f_F(x) + (τ²/2)(J f)_F(Y), Y the
   a-priori enclosure over [0, w] (the reclose interval is kept, as for the simulated CCT, so
   what follows the clearing does not depend on when it happened);
4. **the open line** for t_reclose − t_open, then **the final network** in chunks of
   ``check_every`` seconds; after each chunk the set's hull is tested against the terminal
   region (:mod:`.terminal`): sup (x − x*)ᵀP(x − x*) over the hull, in ball arithmetic, < c.

When the test passes, every trajectory of the plant (1)-(10) with saturation, the derived law,
its limiter and guard, from the operating point and a fault of any duration in the range,
enters {V ≤ c} and so converges to the post-fault equilibrium (up to the terminal region's
ε).  The enclosures are of CasADi's own closed loop, replayed in arb (:mod:`.interval`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from fractions import Fraction

import casadi as ca
import numpy as np
from flint import arb, arb_mat

from ..concurrency import BUILD_LOCK
from ..data.types import Case
from ..errors import DataError, SolverError
from ..options import DEFAULT_OPTIONS
from ..symbolic.closedloop import Layout, closed_loop
from .interval import bounds
from .reach import LohnerSet, StageFlow, integrate
from .finalloop import IQ_GUARD, dfl_setup, with_Td0_scale
from .terminal import TerminalRegion, terminal_region


#: The longest duration, width, step or waiting time accepted (s): the simulator's limit.
MAX_SECONDS = DEFAULT_OPTIONS.max_t_end
#: At every checkpoint (each ``check_every`` seconds of a stage, and after the arc of
#: durations) the set's radii are widened by this fraction and by :data:`CHECKPOINT_ABS`:
#: the proof file records these sets, and the independent checker's enclosure of a segment
#: from one of them must fit inside the next.  Measured on case 1 (printed gains): the
#: checker's radii after 500 steps within 2.6e-7 of the producer's; widened 1e-5 per 10 ms,
#: a 3 s tube grows by (1 + 1e-5)^300 = 1.003.
CHECKPOINT_REL = 1e-5
CHECKPOINT_ABS = 1e-13


@dataclass(frozen=True)
class FaultProof:
    """The verdict of :func:`certify_fault`.

    ``duration`` is the range of fault durations covered (s); ``t_inside_s`` the time after the
    last switching (the reclosing, or the clearing) at which the set lay inside the terminal
    region (None when it did not); ``widths`` the set's largest hull width at the clearing, the
    reclosing and the end (of the 3n machine states); ``V_over_c`` the bound of V/c over the last set; ``r0`` the radius
    of the ball proved to hold the operating point; ``hull`` the (lower, upper) corners of the
    last set's hull, at ``t_end_s`` after the last switching; ``checkpoints`` the sets recorded
    after every segment (stage, its length as an exact fraction, m, A, r as [mid, rad]), what a
    proof file holds; ``x0`` the centre of the operating point's ball."""

    scenario: str
    controller: str
    duration: tuple
    certified: bool
    reason: str
    t_inside_s: float | None
    widths: dict
    V_over_c: float
    steps: int
    wall_time_s: float
    r0: float
    terminal: TerminalRegion
    hull: tuple = ()
    t_end_s: float = 0.0
    Td0_uncertainty: float = 0.0
    checkpoints: tuple = ()
    x0: tuple = ()


def stage_flows(case: Case, scenario: str, controller: str, K=None,
                Td0_uncertainty: float = 0.0) -> tuple[list, list, np.ndarray]:
    """The enclosed closed loop of every network stage of ``scenario``.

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
        e > 0: the state is augmented with the n plant T'd0 scale factors θ (θ' = 0), so a set
        of states carries every plant with T'd0 in [1 − e, 1 + e] x nominal, the flow's
        dependence on θ tracked like that on the initial state.

    Returns
    -------
    (list of StageFlow, list of ReducedNetwork, x0)
        One flow per stage (prefault, fault, open and, if the line recloses, reclosed), the
        stages, and the float operating point (3n states).
    """
    prep, common, x0, v0 = dfl_setup(case, scenario, controller, K, Td0_uncertainty, "a fault")
    with BUILD_LOCK:                 # CasADi builds are not thread-safe
        rhs = closed_loop(case.n, "dfl", iq_guard=IQ_GUARD).expand()
        x, th = ca.SX.sym("x", 3 * case.n), ca.SX.sym("theta", case.n)
        flows = []
        for st in prep.stages:
            p = Layout(case.n).pack(G=st.G, B=st.B, v0=v0, **common)
            if Td0_uncertainty > 0:
                xdot = rhs(x, with_Td0_scale(p, case.n, th), ca.DM.ones(case.n) * 2)[0]
                f = ca.Function(f"f_{st.name}", [ca.vertcat(x, th)], [ca.vertcat(xdot, ca.SX.zeros(case.n))])
            else:
                xdot = rhs(x, p, ca.DM.ones(case.n) * 2)[0]           # m = 2: the physical limiter
                f = ca.Function(f"f_{st.name}", [x], [xdot])
            flows.append(StageFlow(f))
    return flows, list(prep.stages), np.asarray(x0, dtype=float)


def operating_ball(flow: StageFlow, x0: np.ndarray, r0: float = 1e-9, theta=()) -> bool:
    """Whether the ball |x − x0|_∞ ≤ r0 provably holds exactly one equilibrium of ``flow``
    (Krawczyk's test, module docstring, step 1), for every parameter in ``theta``.

    Parameters
    ----------
    flow : StageFlow
        The pre-fault closed loop (its state may be augmented with parameters θ, θ' = 0).
    x0 : ndarray
        The float operating point.
    r0 : float
        The ball's radius.
    theta : sequence of arb
        The balls of the augmenting parameters (none for a plain flow).
    """
    N, M = len(x0), flow.N

    def J(z):
        Jz = flow.J(z)[0]
        return arb_mat(N, N, [Jz[j * M + i] for i in range(N) for j in range(N)])
    pt = [arb(float(v)) for v in x0] + list(theta)
    J0 = np.array([[float(J(pt)[i, j].mid()) for j in range(N)] for i in range(N)])
    Y = arb_mat(np.linalg.inv(J0).tolist())
    fx0 = arb_mat([[v] for v in flow.f(pt)[0][:N]])
    JX = J([arb(float(v), r0) for v in x0] + list(theta))
    eye = arb_mat(N, N, [int(i == j) for i in range(N) for j in range(N)])
    dX = arb_mat([[arb(0, r0)] for _ in range(N)])
    K = Y * fx0 * -1 + (eye - Y * JX) * dX                   # K(X) − x0
    return all(abs(K[i, 0]) < r0 for i in range(N))


def duration_arc(flow: StageFlow, S: LohnerSet, w: float) -> LohnerSet:
    """The set {φ(τ, x) : x ∈ S, 0 ≤ τ ≤ w} as a parallelepiped with one edge along f
    (module docstring, step 3).

    Parameters
    ----------
    flow : StageFlow
        The fault-on closed loop.
    S : LohnerSet
        The set at the shortest duration.
    w : float
        The width of the range of durations (s).
    """
    N = flow.N
    X = S.hull()
    Y = flow.a_priori(X, w)
    if Y is None:
        raise SolverError(f"certified fault: no a-priori enclosure over the {w:g} s range of "
                          f"fault durations; take a narrower range")
    c = np.array([float(v.mid()) for v in S.r])
    xhat = S.m + S.A @ c
    fx = flow.f([arb(float(v)) for v in xhat])[0]
    g = np.array([float(v.mid()) for v in fx]) * (w / 2)
    JX = arb_mat(N, N, [flow.J(X)[0][j * N + i] for i in range(N) for j in range(N)])
    dx = arb_mat(S.A.tolist()) * arb_mat([[v - float(ci)] for v, ci in zip(S.r, c)])
    df = JX * dx                                               # f(x) − f(x̂) for x in S
    JfY = arb_mat(N, N, [flow.J(Y)[0][j * N + i] for i in range(N) for j in range(N)]) * \
        arb_mat([[v] for v in flow.f(Y)[0]])
    tau, one_rho = arb(w / 2, w / 2), arb(1, 1)                # τ = (w/2)(1 + ρ), ρ ∈ [−1, 1]
    e = [dx[i, 0] + one_rho * (arb(w) / 2 * fx[i] - float(g[i])) + tau * df[i, 0]
         + tau * tau / 2 * JfY[i, 0] for i in range(N)]
    Q, _ = np.linalg.qr(np.column_stack([g, S.A]))
    A = np.column_stack([g, Q[:, 1:N]])
    r = arb_mat(A.tolist()).inv() * arb_mat([[v] for v in e])
    return LohnerSet(xhat + g, A, [r[0, 0] + arb(0, 1)] + [r[i, 0] for i in range(1, N)])


def _inside(S: LohnerSet, region: TerminalRegion) -> float:
    """An upper bound of V/c over the hull of S."""
    X = S.hull()
    d = arb_mat([[X[i] - float(region.x_star[i])] for i in range(len(region.x_star))])
    V = (d.transpose() * arb_mat(region.P.tolist()) * d)[0, 0]
    return float(V.upper()) / region.c if region.c > 0 else math.inf


def certify_fault(case: Case, scenario: str, controller: str, duration: float | None = None, *,
                  width: float = 0.0, K=None, structure: str = "full",
                  region: TerminalRegion | None = None, h: float = 1e-4, h_switch: float = 5e-6,
                  t_max: float = 5.0, check_every: float = 0.01, r0: float = 1e-9,
                  Td0_uncertainty: float = 0.0) -> FaultProof:
    """Try to prove that the plant survives the scenario's fault for every duration in
    [duration, duration + width] (module docstring).

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        A DFL controller (``robust``, ``paper``), or one with gains ``K``.
    duration : float, optional
        The shortest fault duration (s); default the scenario's t_open − t_fault.
    width : float
        The width of the range of durations (s); 0 for one duration.
    K : ndarray, optional
        Gains replacing the controller's own.
    structure : {"full", "block-diagonal"}
        The terminal region's P (:func:`.terminal.terminal_region`), unless ``region`` is given.
    region : TerminalRegion, optional
        A terminal region of this scenario and controller, certified before.
    h, h_switch : float
        The validated integrator's step, and its longest step across a kink (s).
    t_max : float
        How long after the last switching to wait for the set to enter the region (s).
    check_every : float
        How often the set is tested against the region (s).
    r0 : float
        The radius of the ball proved to hold the operating point.
    Td0_uncertainty : float
        e: prove it for every plant with each machine's T'd0 anywhere in [1 − e, 1 + e] x
        nominal (the state carries the scale factors, :func:`stage_flows`; the terminal region
        is certified for the same set).

    Returns
    -------
    FaultProof
        ``certified`` False with a ``reason`` when the enclosure grew too wide, could not be
        continued, or did not enter the region within ``t_max``.
    """
    t_start = time.perf_counter()
    d = _checked_duration(case, scenario, duration, width, h=h, h_switch=h_switch, t_max=t_max,
                          check_every=check_every)
    if not 0 < r0 <= 1e-3:
        raise DataError(f"r0: the radius of the operating point's ball, in (0, 1e-3], got {r0!r}")
    e = Td0_uncertainty
    region = region or terminal_region(case, scenario, controller, K=K, structure=structure,
                                       Td0_uncertainty=e)
    if region.Td0_uncertainty < e:
        raise DataError(f"region: certified for T'd0 within ±{region.Td0_uncertainty:g}, not the "
                        f"±{e:g} asked for")
    flows, stages, x0 = stage_flows(case, scenario, controller, K, Td0_uncertainty=e)
    theta = [arb(1, e) for _ in range(case.n)] if e > 0 else []
    tube = _Tube(LohnerSet(np.concatenate([x0, np.ones(len(theta))]), np.eye(len(x0) + len(theta)),
                           [arb(0, r0)] * len(x0) + [t - 1 for t in theta]), len(x0))
    if region.c <= 0:
        ok, why, t_in, v = False, f"no terminal region: {region.reason}", None, math.inf
    elif not operating_ball(flows[0], x0, r0, theta):
        ok, why, t_in, v = (False, f"the operating point is not proved inside a ball of radius "
                                   f"{r0:g}", None, math.inf)
    else:
        ok, why, t_in, v = _carry(tube, flows, stages, d, width, region, h, h_switch, t_max,
                                  check_every)
    lo, hi = bounds(tube.S.hull())
    return FaultProof(scenario, controller, (d, d + width), ok, why, t_in, tube.widths, v,
                      tube.steps, time.perf_counter() - t_start, r0, region,
                      (tuple(lo), tuple(hi)), tube.t, e, tuple(tube.checkpoints),
                      tuple(float(v) for v in x0))


def _checked_duration(case: Case, scenario: str, duration, width, **positive) -> float:
    f = case.scenario(scenario).fault
    d = (f.t_open - f.t_fault) if duration is None else float(duration)
    if not (0 < d <= MAX_SECONDS) or not (0 <= width <= MAX_SECONDS):
        raise DataError(f"duration, width: a fault duration in (0, {MAX_SECONDS:g}] s and a width "
                        f"in [0, {MAX_SECONDS:g}] s, got {duration!r} and {width!r}")
    for name, v in positive.items():
        if not (0 < v <= MAX_SECONDS):
            raise DataError(f"{name}: a positive number of seconds up to {MAX_SECONDS:g}, got {v!r}")
    return d


class _Tube:
    """The set being carried, its step count, the widths recorded, the time after the last
    switching and the checkpoints (mutable: the bookkeeping of one :func:`certify_fault`)."""

    def __init__(self, S: LohnerSet, N: int):
        self.S, self.N, self.steps, self.widths, self.t = S, N, 0, {}, 0.0
        self.checkpoints: list = []

    def advance(self, flow: StageFlow, duration: Fraction, h: float, h_switch: float,
                stage: str, check_every: float) -> None:
        """Carry the set ``duration`` seconds through ``stage`` in segments of ``check_every``
        (:func:`segments`), a checkpoint after each."""
        for dt in segments(duration, Fraction(check_every)):
            self.segment(flow, dt, h, h_switch, stage)

    def segment(self, flow: StageFlow, dt: Fraction, h: float, h_switch: float, stage: str) -> None:
        """One segment of ``dt`` seconds, then its checkpoint."""
        self.S, steps = integrate(flow, self.S, float(dt), h, h_switch=h_switch)
        self.steps += len(steps)
        self.checkpoint(stage, dt)

    def checkpoint(self, stage: str, dt: Fraction) -> None:
        """Widen the set by :data:`CHECKPOINT_REL` and :data:`CHECKPOINT_ABS` (what the proof
        file records, so that an independent enclosure of the same segment fits inside it) and
        record it."""
        self.S = LohnerSet(self.S.m, self.S.A, [_widened(v) for v in self.S.r])
        self.checkpoints.append({"stage": stage, "dt": f"{dt.numerator}/{dt.denominator}",
                                 "m": self.S.m.tolist(), "A": self.S.A.tolist(),
                                 "r": [[float(v.mid()), float(v.rad())] for v in self.S.r]})

    def note(self, key: str) -> None:
        self.widths[key] = max(2 * float(b.rad()) for b in self.S.hull()[:self.N])


def _widened(v: arb) -> arb:
    """A ball with a binary64 midpoint and radius holding v widened (module constants)."""
    mid = float(v.mid())
    rad = (float(v.rad()) + float(abs(v.mid() - mid).upper())) * (1 + CHECKPOINT_REL) + CHECKPOINT_ABS
    out = arb(mid, rad)
    return out if out.contains(v) else arb(mid, 2 * rad)


def segments(duration: Fraction, every: Fraction) -> list[Fraction]:
    """``duration`` cut into segments of ``every`` seconds (the last one shorter), exactly.

    Parameters
    ----------
    duration, every : Fraction
        Seconds.
    """
    out, t = [], Fraction(0)
    while t < duration:
        out.append(min(every, duration - t))
        t += out[-1]
    return out


def _carry(tube: _Tube, flows, stages, d, width, region, h, h_switch, t_max, check_every):
    """(certified, reason, t_inside, V/c): the tube through every stage (module docstring)."""
    v = math.inf
    try:
        tube.advance(flows[1], Fraction(d), h, h_switch, "fault", check_every)
        if width > 0:
            tube.S = duration_arc(flows[1], tube.S, width)
            tube.checkpoint("arc", Fraction(width))
        tube.note("clearing")
        for k in range(2, len(stages) - 1):                      # the open line, if it recloses
            tube.advance(flows[k], Fraction(stages[k + 1].t_start) - Fraction(stages[k].t_start),
                         h, h_switch, stages[k].name, check_every)
        tube.note("reclosing" if len(stages) > 3 else "open")
        while tube.t < t_max:
            tube.segment(flows[-1], Fraction(check_every), h, h_switch, stages[-1].name)
            tube.t += check_every
            v = _inside(tube.S, region)
            if v < 1:
                tube.note("inside")
                return True, "", tube.t, v
    except SolverError as err:
        tube.note("failed")
        return False, str(err), None, v
    tube.note("end")
    return (False, f"the set did not enter the terminal region within {t_max:g} s (V/c <= "
                   f"{v:.3g} at the end)", None, v)
