r"""A certified critical clearing time for the classical single machine against an infinite bus,
by validated integration of the fault-on stage and the energy function of the post-fault one
(issue 15: the known answer the certified CCT must come within 2 % below).

The machine: constant E′ (no flux dynamics, not excited), no damping,

.. math::
    \dot\delta = \omega, \qquad M \dot\omega = P_m - P_{max} \sin\delta, \qquad M = 2H/\omega_0,

with P_max = ``Pmax_pre`` before the fault (the operating point δ0 = asin(Pm/Pmax_pre), ω = 0),
``Pmax_fault`` while it lasts and ``Pmax_post`` after the clearing.  After the clearing the
energy

.. math::
    W(\delta, \omega) = \tfrac12 M\omega^2 - P_m(\delta - \delta_s)
                        - P_{max}(\cos\delta - \cos\delta_s),
    \qquad \delta_s = \operatorname{asin}(P_m/P_{max}),\ \delta_u = \pi - \delta_s,

is conserved, and Ω = {W < W(δ_u, 0), δ_L < δ < δ_u} is invariant when W(δ_L, 0) ≥ W(δ_u, 0)
(on δ = δ_u and δ = δ_L, W ≥ W(δ_u, 0): no trajectory of Ω reaches either edge).  A
trajectory in Ω never slips a pole.  So a clearing at any time of a step of the fault-on
enclosure is survived when the step's a-priori enclosure Y (it holds the state at every time of
the step) lies in Ω, tested in ball arithmetic.  The certified CCT is the end of the last step
of an unbroken run of such steps from t = 0, rounded down to 1 ms.

This is a certificate about all durations in [0, T] at once, and its only conservatism is the
step's width; it is also what the terminal region of a conservative (undamped, classical)
system looks like — for the case pipeline the terminal region is a quadratic V
(:mod:`.terminal`), whose reach is far smaller.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from flint import arb

from ..concurrency import BUILD_LOCK
from ..errors import DataError, SolverError
from .reach import LohnerSet, StageFlow, integrate


def _energy(Pm: arb, Pmax: arb, M: arb, delta_s: arb):
    def W(delta: arb, omega: arb) -> arb:
        return M * omega * omega / 2 - Pm * (delta - delta_s) - Pmax * (delta.cos() - delta_s.cos())
    return W


def smib_certified_cct(H: float, Pm: float, Pmax_pre: float, Pmax_post: float, *,
                       Pmax_fault: float = 0.0, omega0: float = 2 * math.pi * 50,
                       h: float = 1e-4, t_max: float = 2.0) -> dict:
    """The certified critical clearing time of a classical machine against an infinite bus
    (module docstring).

    Parameters
    ----------
    H : float
        Inertia constant (s).
    Pm : float
        Mechanical power (p.u.).
    Pmax_pre, Pmax_post : float
        E′V/X before the fault and after its clearing (p.u.).
    Pmax_fault : float
        E′V/X while the fault lasts (p.u.; 0 for a bolted fault at the terminal).
    omega0 : float
        Synchronous speed (rad/s).
    h : float
        The validated integrator's step (s).
    t_max : float
        The longest fault duration tried (s).

    Returns
    -------
    dict
        ``certified_cct_s`` (0 when no duration is certified), ``steps``, ``delta_u`` and
        ``W_crit`` (the post-fault saddle and its energy), ``reason`` (why the run of certified
        steps ended).
    """
    for name, v in (("H", H), ("Pm", Pm), ("Pmax_pre", Pmax_pre), ("Pmax_post", Pmax_post),
                    ("omega0", omega0), ("h", h), ("t_max", t_max)):
        if not (math.isfinite(v) and v > 0):
            raise DataError(f"{name}: a positive number, got {v!r}")
    if not (1e-7 <= h <= 0.1 and t_max <= 600.0):
        raise DataError(f"h, t_max: a step in [1e-7, 0.1] s and a longest duration up to 600 s, "
                        f"got {h!r} and {t_max!r}")
    if not (math.isfinite(Pmax_fault) and Pmax_fault >= 0):
        raise DataError(f"Pmax_fault: a number >= 0, got {Pmax_fault!r}")
    if not (Pm < Pmax_pre and Pm < Pmax_post):
        raise DataError(f"Pm: below Pmax_pre and Pmax_post (else there is no operating point or "
                        f"no post-fault equilibrium), got Pm = {Pm}, Pmax_pre = {Pmax_pre}, "
                        f"Pmax_post = {Pmax_post}")
    M = 2 * H / omega0
    with BUILD_LOCK:                             # CasADi builds are not thread-safe
        x = ca.SX.sym("x", 2)
        flow = StageFlow(ca.Function("smib_fault", [x], [ca.vertcat(
            x[1], (Pm - Pmax_fault * ca.sin(x[0])) / M)]))
    Pm_a, Pmax_a, M_a = arb(Pm), arb(Pmax_post), 2 * arb(H) / arb(omega0)
    delta_s = (Pm_a / Pmax_a).asin()
    delta_u = arb.pi() - delta_s
    W = _energy(Pm_a, Pmax_a, M_a, delta_s)
    W_crit = W(delta_u, arb(0))
    delta_L = delta_s - arb.pi()                   # W(δ_s − π, 0) > W(δ_u, 0) when Pm > 0
    if not W(delta_L, arb(0)) >= W_crit:
        raise SolverError("smib_certified_cct: the left edge of the invariant region is not "
                          "proved (W(δ_s − π) < W(δ_u))")
    delta0 = math.asin(Pm / Pmax_pre)
    d0 = (arb(Pm) / arb(Pmax_pre)).asin()
    S = LohnerSet(np.array([delta0, 0.0]), np.eye(2), [d0 - delta0, arb(0)])
    t, steps, reason = 0.0, 0, f"every step up to t_max = {t_max:g} s is certified"
    while t < t_max - 1e-12:
        try:
            S_next, tube = integrate(flow, S, min(h, t_max - t), h)
        except SolverError as err:
            reason = str(err)
            break
        bad = next((t0 for t0, _, Y in tube
                    if not (W(Y[0], Y[1]) < W_crit and Y[0] < delta_u and Y[0] > delta_L)), None)
        if bad is not None:
            reason = f"the fault-on enclosure leaves the invariant region at t = {t + bad:.6f} s"
            break
        S, t, steps = S_next, t + tube[-1][1], steps + len(tube)
    return {"certified_cct_s": math.floor(t * 1000 + 1e-9) / 1000, "steps": steps,
            "delta_u": float(delta_u.mid()), "W_crit": float(W_crit.mid()), "reason": reason}
