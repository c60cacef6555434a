"""The decentralized LQR baseline (``lqr``), for comparison with the DFL design.

``lqr``: a decentralized linear state feedback E_fi = E_fi0 - K_i z_i on the same measured
signals as the robust controller, z_i = [delta_i - delta_i0, omega_i, Pe_i - Pm_i0], designed
by LQR on machine i's own linearization at the design operating point (the other machines
held at their operating point).  Tuning rule (documented defaults, not tuned to lose):
Q_i = the case's design Q_i (the same weights as the robust design), R_i = 1/(Ef_max - Ef0)^2
(Bryson's rule: the full excursion to the ceiling costs as much as a unit of the weighted
state).
"""

from __future__ import annotations


import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..concurrency import BUILD_LOCK, locked_cache
from ..data.types import Case
from ..errors import DataError, RiccatiError
from ..symbolic.model import build_model, machine_params, network_args
from ..grid.network import prefault_network
from ..grid.powerflow import solve_power_flow


def local_linearization(case: Case, i: int, *, operating_point: str | None = None):
    """(A_z, B_z) of machine i in z = [Ddelta, omega, DPe], input E_f (p.u.).

    Parameters
    ----------
    case : Case
        The case.
    i : int
        The machine's index.
    operating_point : str, optional
        Default the first.
    """
    spec = case.operating_point(operating_point) if operating_point else case.operating_points[0]
    op = solve_power_flow(case, spec)
    net = prefault_network(case, op.V, spec.line_x)
    n = case.n
    kw = network_args(case, net)
    mach = machine_params(case, op.Pm0)
    x0 = np.r_[op.delta0, np.zeros(n), op.Eq_p0]
    kc = np.array([m.kc for m in case.machines])
    with BUILD_LOCK:
        model = build_model(n)
        x, u = ca.MX.sym("x", 3 * n), ca.MX.sym("u", n)
        xdot, Pe = model.plant(x, u, mach, kw["G"], kw["B"], kw["e_inf"])[:2]
        z = ca.vertcat(x[:n], x[n:2 * n], Pe)
        F = ca.Function("lin", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u), ca.jacobian(z, x)])
        A, B, C = (np.asarray(M) for M in F(x0, op.Ef0 / kc))
    idx = [i, n + i, 2 * n + i]
    Ci = C[np.ix_(idx, idx)]
    if abs(np.linalg.det(Ci)) < 1e-12:
        raise DataError(f"lqr: machine {case.machines[i].name}: Pe does not depend on its own "
                        f"E'_q at the operating point (I_q = 0); no local z-coordinates")
    Az = Ci @ A[np.ix_(idx, idx)] @ np.linalg.inv(Ci)
    Bz = Ci @ B[idx, i] / kc[i]
    return Az, Bz, op


@locked_cache(maxsize=16)
def lqr_gains(case: Case) -> np.ndarray:
    """K (n x 3) of the decentralized LQR baseline (module docstring); cached per case (a CCT
    bisection simulates the same case a dozen times), returned read-only.

    Parameters
    ----------
    case : Case
        A case with a ``[design]`` section.
    """
    if case.design is None:
        raise DataError(f"{case.source}: design: the lqr baseline takes Q_i from [design]")
    K = []
    for i, (m, md) in enumerate(zip(case.machines, case.design.machines, strict=True)):
        if m.classical:                              # not excited: no gain
            K.append(np.zeros(3))
            continue
        Az, Bz, op = local_linearization(case, i)
        R = np.array([[1.0 / (m.Ef_max - op.Ef0[i]) ** 2]])
        try:
            P = sla.solve_continuous_are(Az, Bz.reshape(3, 1), np.diag(md.Q), R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise RiccatiError(f"lqr: machine {m.name}: no stabilizing LQR solution ({exc})") from None
        K.append((np.linalg.solve(R, Bz.reshape(1, 3) @ P)).ravel())
    K = np.array(K)
    K.setflags(write=False)
    return K
