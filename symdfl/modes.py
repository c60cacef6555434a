"""Small-signal analysis: eigenvalues, damping and frequencies of the closed loop.

The closed-loop right-hand side that the simulator integrates (plant with saturation,
controller, limiter inactive at the operating point) is linearized by CasADi's Jacobian at
the pre-fault operating point.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .case import Case
from .errors import DataError
from .network import prefault_network
from .powerflow import solve_power_flow
from .simulate import _KIND, CONTROLLERS, Layout, _closed_loop, closed_loop_parameters


def linearize(case: Case, controller: str, *, operating_point: str | None = None, K=None):
    """(A, x0, p): the Jacobian of the closed loop at the operating point."""
    if controller not in CONTROLLERS:
        raise DataError(f"controller: unknown controller {controller!r} "
                        f"(choose from {', '.join(CONTROLLERS)})")
    spec = case.operating_point(operating_point) if operating_point else case.operating_points[0]
    op = solve_power_flow(case, spec)
    net = prefault_network(case, op.V, spec.line_x)
    n = case.n
    Kc, common, x0, v0 = closed_loop_parameters(case, op, net, controller, K=K)
    p = Layout(n).pack(G=net.G, B=net.B, v0=v0, **common)
    rhs = _closed_loop(n, _KIND[controller])
    x = ca.MX.sym("x", x0.size)
    J = ca.Function("J", [x], [ca.jacobian(rhs(x, p, ca.DM.ones(n) * 2)[0], x)])
    f0 = np.asarray(rhs(x0, p, ca.DM.ones(n) * 2)[0]).ravel()
    if np.abs(f0).max() > 1e-8:
        raise DataError(f"modes: the operating point {spec.name!r} is not an equilibrium of the "
                        f"closed loop (|xdot| = {np.abs(f0).max():.2e})")
    return np.asarray(J(x0)), x0, p


def modes(case: Case, controller: str, *, operating_point: str | None = None, K=None) -> list[dict]:
    """Eigenvalues with damping ratio and frequency, slowest-damped first."""
    A, _, _ = linearize(case, controller, operating_point=operating_point, K=K)
    ev = np.linalg.eigvals(A)
    out = []
    for z in sorted(ev, key=lambda z: (-z.real / max(abs(z), 1e-300), abs(z))):
        mag = abs(z)
        out.append({"re": float(z.real), "im": float(z.imag),
                    "damping": float(-z.real / mag) if mag > 1e-12 else None,
                    "freq_hz": float(abs(z.imag) / (2 * np.pi))})
    return out
