"""Numbers of a closed loop at an operating point: parameters, initial state, linearization.

Given the gains and the exciter table, this fills the packed parameter vector of
:func:`symdfl.symbolic.closedloop.closed_loop` and its steady state; the controller
registry (:mod:`symdfl.control.controllers`) supplies the gains and tables by controller name.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..concurrency import BUILD_LOCK
from ..data.types import Case
from ..errors import DataError
from ..grid.network import prefault_network
from ..grid.powerflow import solve_power_flow
from ..options import DEFAULT_OPTIONS
from ..symbolic.closedloop import EXTRA_STATES, Layout, bumpless_v0, closed_loop
from ..symbolic.model import infinite_bus_phasor, machine_params


#: The E_f limits packed for a classical machine (its own are -inf/inf; its E_f stays E_f0, so
#: finite stand-ins keep the limiter's switching functions finite without ever being reached).
CLASSICAL_EF_LIMIT = 1e6


def controller_states0(case: Case, op, kind: str) -> np.ndarray:
    """Steady-state controller states of a compiled kind: v_m = V_t0 (and zero PSS states).

    Parameters
    ----------
    case : Case
        The case.
    op : OperatingPoint
        The operating point (its V_t).
    kind : str
        The compiled kind (:data:`symdfl.symbolic.closedloop.KINDS`).

    Returns
    -------
    ndarray
        The controller part of x0 (empty for kinds without states).
    """
    k = EXTRA_STATES[kind]
    if k == 0:
        return np.zeros(0)
    return np.concatenate([np.asarray(op.Vt, dtype=float), np.zeros((k - 1) * case.n)])


def loop_parameters(case: Case, op, prefault, kind: str, K: np.ndarray, exc: np.ndarray, *,
                    saturation: bool = True, Td0_scale=1.0, sx_max_n: int = 12,
                    iq_guard: float = DEFAULT_OPTIONS.iq_guard):
    """(the Layout fields but the network and v0, x0, v0) of a closed loop at an operating point.

    ``v0`` makes the start bumpless: the law gives E_f0 at x0 on the pre-fault network.

    Parameters
    ----------
    case : Case
        The case.
    op : OperatingPoint
        The operating point.
    prefault : ReducedNetwork
        The pre-fault reduced network (for v0).
    kind : str
        The compiled kind.
    K : ndarray
        Gains (n x 3).
    exc : ndarray
        The exciter table (n x len(EXC_FIELDS)).
    saturation : bool
        Saturation in the plant (the law ignores it).
    Td0_scale : float or ndarray
        Plant T'd0 scaled by this (the law keeps the nominal values).
    sx_max_n : int
        Up to this many machines the law is expanded to SX for v0.
    iq_guard : float
        The DFL law's guard on |I_q| (:func:`check_law_defined`).

    Returns
    -------
    (common, x0, v0) : tuple
    """
    n = case.n
    mach = machine_params(case, op.Pm0, saturation=saturation, Td0_scale=Td0_scale)
    mach_law = machine_params(case, op.Pm0, saturation=False)
    kc = np.array([m.kc for m in case.machines])
    common = dict(mach=mach, mach_law=mach_law, e_inf=infinite_bus_phasor(case), K=K,
                  delta_ref=op.delta0, u0=op.Ef0 / kc,
                  Ef_min=[max(m.Ef_min, -CLASSICAL_EF_LIMIT) for m in case.machines],
                  Ef_max=[min(m.Ef_max, CLASSICAL_EF_LIMIT) for m in case.machines],
                  exc=exc)
    if kind == "dfl":
        check_law_defined(case, op, iq_guard)
    x0 = np.concatenate([np.asarray(v, dtype=float) for v in
                         (op.delta0, np.zeros(n), op.Eq_p0, controller_states0(case, op, kind))])
    v0 = (bumpless_v0(case, op, prefault, mach_law, x0[:3 * n], sx_max_n=sx_max_n)
          if kind == "dfl" else np.zeros(n))
    return common, x0, v0


def check_law_defined(case: Case, op, iq_guard: float = DEFAULT_OPTIONS.iq_guard) -> None:
    """Refuse the DFL law where it is singular at the operating point: (15) divides by I_q,
    and I_q = P_e / E'_q is 0 for a flux-decay machine that delivers no active power (a
    synchronous condenser).  There the simulator's guard replaced I_q by ±iq_guard, the start
    was not bumpless (E_f jumped from E_f0 to 0 at t = 0 on MATPOWER's 118-bus case, whose
    condensers have P_g = 0) and the run showed the guard, not the design.

    Parameters
    ----------
    case : Case
        The case.
    op : OperatingPoint
        The operating point (P_m0, E'_q0).
    iq_guard : float
        The guard's bound on |I_q| (p.u.).

    Raises
    ------
    DataError
        Naming the machines.
    """
    Iq = np.asarray(op.Pm0, dtype=float) / np.asarray(op.Eq_p0, dtype=float)
    bad = [i for i, m in enumerate(case.machines) if not m.classical and not abs(Iq[i]) >= iq_guard]
    if bad:
        names = ", ".join(f"{case.machines[i].name} (I_q = {Iq[i]:.3g})" for i in bad[:6])
        more = f" and {len(bad) - 6} more" if len(bad) > 6 else ""
        raise DataError(f"controller: the DFL law (15) divides by I_q, which is below {iq_guard:g} "
                        f"p.u. at the operating point for {len(bad)} machine(s): {names}{more} "
                        f"(a machine that delivers no active power, such as a synchronous "
                        f"condenser, has I_q = 0); the law is singular there: use a controller "
                        f"without it (none, avr, avr_pss, lqr)")


def design_point(case: Case, operating_point: str | None = None):
    """(spec, operating point, pre-fault network) at a named operating point (default the first).

    Parameters
    ----------
    case : Case
        The case.
    operating_point : str, optional
        The operating point's name.

    Returns
    -------
    (spec, op, net) : tuple
    """
    spec = case.operating_point(operating_point) if operating_point else case.operating_points[0]
    op = solve_power_flow(case, spec)
    return spec, op, prefault_network(case, op.V, spec.line_x)


def linearize_loop(case: Case, spec, op, net, kind: str, K: np.ndarray, exc: np.ndarray):
    """(A, x0, p): CasADi's Jacobian of the closed loop at the operating point, limiter inactive.

    Parameters
    ----------
    case : Case
        The case.
    spec : OperatingPointSpec
        The operating point's specification (errors name it).
    op : OperatingPoint
        The solved operating point.
    net : ReducedNetwork
        The pre-fault network.
    kind : str
        The compiled kind.
    K : ndarray
        Gains (n x 3).
    exc : ndarray
        The exciter table.

    Returns
    -------
    (A, x0, p) : tuple
        The Jacobian, the equilibrium and the packed parameters.

    Raises
    ------
    DataError
        The operating point is not an equilibrium of the closed loop.
    """
    n = case.n
    common, x0, v0 = loop_parameters(case, op, net, kind, K, exc)
    p = Layout(n).pack(G=net.G, B=net.B, v0=v0, **common)
    with BUILD_LOCK:
        rhs = closed_loop(n, kind)
        x = ca.MX.sym("x", x0.size)
        J = ca.Function("J", [x], [ca.jacobian(rhs(x, p, ca.DM.ones(n) * 2)[0], x)])
        f0 = np.asarray(rhs(x0, p, ca.DM.ones(n) * 2)[0]).ravel()
        A = np.asarray(J(x0))
    if np.abs(f0).max() > 1e-8:
        raise DataError(f"modes: the operating point {spec.name!r} is not an equilibrium of the "
                        f"closed loop (|xdot| = {np.abs(f0).max():.2e})")
    return A, x0, p
