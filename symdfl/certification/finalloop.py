"""The closed loop of a scenario's final network stage, as CasADi Functions and their ball
enclosures (:mod:`.interval`): the plant (1)-(10) with saturation, the derived law (15) with its
bumpless v0, the limiter and the guard; its Jacobian, the Hessian of the smooth law (no limiter,
no guard), E_f before the limiter — for one plant or every plant with T'd0 in a box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from flint import arb

from ..concurrency import BUILD_LOCK
from ..control.controllers import KIND, closed_loop_parameters
from ..data.types import Case
from ..errors import DataError
from ..grid.stages import prepare
from ..options import DEFAULT_OPTIONS
from ..symbolic.closedloop import Layout, closed_loop
from ..symbolic.model import MACHINE_FIELDS
from .interval import IntervalFunction

#: The singularity guard of the law (p.u.): the simulator's.
IQ_GUARD = DEFAULT_OPTIONS.iq_guard

@dataclass(frozen=True)
class FinalLoop:
    """The closed loop on a scenario's final network: ``f`` and ``Jf`` (CasADi, floats), and
    ball enclosures of the Jacobian ``J``, of ``aux`` = (E_f before the limiter, guard) and of
    ``fI`` = f; ``f_smooth`` the nominal loop with the smooth law (floats); of the smooth law (no limiter, no guard): ``H`` the Hessian of f (column-major
    N² x N) and ``gE`` = (∂E_f/∂x, E_f); the limits of E_f; ``theta``, the balls of the plant
    T'd0 scale factors (the interval functions take (x, theta); ``f`` and ``Jf`` are nominal)."""

    f: ca.Function
    Jf: ca.Function
    f_smooth: ca.Function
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


def dfl_setup(case: Case, scenario: str, controller: str, K, Td0_uncertainty: float, what: str):
    """(prepared scenario, the Layout fields but the network, x0, v0) of a DFL controller's loop,
    after checking the controller and the T'd0 uncertainty.

    Parameters
    ----------
    case : Case
        The case.
    scenario : str
        The scenario.
    controller : str
        A DFL controller.
    K : ndarray or None
        Gains replacing the controller's own.
    Td0_uncertainty : float
        e, a fraction in [0, 1).
    what : str
        What is certified, for the message (``"a fault"``).
    """
    if KIND.get(controller) != "dfl":
        raise DataError(f"controller: {what} is certified for the DFL controllers "
                        f"(robust, paper, or gains), not {controller!r}")
    if not (math.isfinite(Td0_uncertainty) and 0 <= Td0_uncertainty < 1):
        raise DataError(f"Td0_uncertainty: a fraction in [0, 1), got {Td0_uncertainty!r}")
    if case.classical_names:
        raise DataError(f"{case.source}: {what} is certified for cases whose machines are all "
                        f"flux-decay, and {', '.join(case.classical_names)} "
                        f"{'is' if len(case.classical_names) == 1 else 'are'} classical (a constant "
                        f"E'_q leaves a zero eigenvalue in the quadratic Lyapunov function's "
                        f"state)")
    prep = prepare(case, scenario)
    _, common, x0, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], controller, K=K)
    return prep, common, x0, v0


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
    prep, common, x0, v0 = dfl_setup(case, scenario, controller, K, Td0_uncertainty,
                                     "a terminal region")
    final = prep.stages[-1]
    n = case.n
    p = Layout(n).pack(G=final.G, B=final.B, v0=v0, **common)
    with BUILD_LOCK:                 # CasADi builds are not thread-safe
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
        s_nominal = smooth(x, p, ca.DM.zeros(n))[0]
        loop = FinalLoop(f, ca.Function("Jf_final", [x], [ca.densify(ca.jacobian(xdot, x))]),
                         ca.Function("f_smooth_final", [x], [s_nominal]),
                         IntervalFunction(J), IntervalFunction(aux),
                         IntervalFunction(ca.Function("fI_final", [x, th], [xdot_t])),
                         IntervalFunction(H), IntervalFunction(gE),
                         np.array(common["Ef_min"], dtype=float), np.array(common["Ef_max"], dtype=float),
                         theta)
    return loop, x0


