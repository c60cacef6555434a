"""Independent reference simulation: numpy right-hand side + scipy's Radau.

Written separately from the CasADi model (hand-coded (1)-(10), the law (15),
the loop (23), limits and guard) so that it checks the generated-code
simulator rather than repeating it.  Slow; used by tests and benchmarks.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..data.types import Case
from ..control.controllers import KIND
from ..control.exciter import exciter_table
from ..control.loop import controller_states0
from ..errors import SolverError
from ..grid.stages import PreparedScenario
from ..options import DEFAULT_OPTIONS
from ..symbolic.model import infinite_bus_phasor

#: Guard of the law's singularity (p.u.), the simulator's default.
IQ_GUARD = DEFAULT_OPTIONS.iq_guard


def _rhs_factory(case: Case, prep: PreparedScenario, net, controller: str, K: np.ndarray,
                 v0: np.ndarray, saturation: bool = True, exc: np.ndarray | None = None):
    """The reference right-hand side; ``exc``: the exciter table (avr / avr_pss)."""
    n = case.n
    op = prep.op
    m = case.machines
    H = np.array([x.H for x in m]); D = np.array([x.D for x in m])
    xd = np.array([x.xd for x in m]); xdp = np.array([x.xd_p for x in m])
    cl = np.array([x.classical for x in m], dtype=bool)     # constant E', E_f unused
    Td0 = np.array([1.0 if x.classical else x.Td0_p for x in m]); kc = np.array([x.kc for x in m])
    Efmin = np.array([x.Ef_min for x in m]); Efmax = np.array([x.Ef_max for x in m])
    sk = np.array([(x.saturation.b / x.saturation.a) if (x.saturation and saturation) else 0.0 for x in m])
    sn = np.array([x.saturation.n if x.saturation else 1.0 for x in m])
    Y = np.asarray(net.G) + 1j * np.asarray(net.B)
    e_inf = infinite_bus_phasor(case)
    einf = complex(e_inf[0], e_inf[1])
    Pm, w0 = op.Pm0, case.omega0

    if controller in ("avr", "avr_pss"):   # static exciter + PSS, from symdfl.control.exciter's docstring
        KA, TR, Vref, KS, TW, T1, T2 = exc.T

    def rhs(_t, x):
        d, w, E = x[:n], x[n:2 * n], x[2 * n:3 * n]
        Ec = np.append(E * np.exp(1j * d), einf)
        I = (Y @ Ec)[:n] * np.exp(-1j * d)           # machine frame
        Iq, Id = I.real, I.imag
        Pe, Qe = E * Iq, -E * Id
        if controller == "none":
            Ef = op.Ef0.copy()
        elif controller == "lqr":                     # linear baseline: E_f = E_f0 - K z
            Ef = op.Ef0 - (K[:, 0] * (d - op.delta0) + K[:, 1] * w + K[:, 2] * (Pe - Pm))
        elif controller in ("avr", "avr_pss"):
            vm, vs, extra = x[3 * n:4 * n], np.zeros(n), []
            if controller == "avr_pss":
                xw, x1, x2 = x[4 * n:5 * n], x[5 * n:6 * n], x[6 * n:]
                up = KS * w / w0
                yw = up - xw
                y1 = T1 / T2 * yw + (1 - T1 / T2) * x1
                vs = T1 / T2 * y1 + (1 - T1 / T2) * x2
                extra = [yw / TW, (yw - x1) / T2, (y1 - x2) / T2]
            Ef = KA * (Vref - vm + vs)
        else:
            v = v0 - (K[:, 0] * (d - op.delta0) + K[:, 1] * w + K[:, 2] * (Pe - Pm))
            Iqg = np.where(np.abs(Iq) < IQ_GUARD, np.where(Iq >= 0, IQ_GUARD, -IQ_GUARD), Iq)
            u = (v + Pm - (xd - xdp) * Id * Iq + Td0 * Qe * w) / (kc * Iqg)    # (15)
            Ef = kc * u
        Ef = np.where(cl, op.Ef0, np.clip(Ef, Efmin, Efmax))
        Eq = E - (xd - xdp) * Id
        ks1 = sk * np.maximum(E, 0) ** (sn - 1)
        dE = np.where(cl, 0.0, (Ef - Eq - ks1 * E) / Td0)
        out = [w, -D / (2 * H) * w + w0 / (2 * H) * (Pm - Pe), dE]
        if controller in ("avr", "avr_pss"):
            Vt = np.abs(E * np.exp(1j * d) - 1j * xdp * I * np.exp(1j * d))   # V = E' - j x'_d I
            out += [(Vt - vm) / TR, *extra]
        return np.concatenate(out)
    return rhs


def reference_run(case: Case, prep: PreparedScenario, controller: str, K: np.ndarray,
                  v0: np.ndarray, t_grid: np.ndarray, *, rtol: float = 1e-10,
                  atol: float = 1e-10, method: str = "Radau") -> np.ndarray:
    """States (len(t_grid), 3n [+ controller states]) at ``t_grid`` (which must include each
    event time).

    Parameters
    ----------
    case : Case
        The case.
    prep : PreparedScenario
        The scenario, prepared.
    controller : str
        The controller.
    K : ndarray
        Its gains (n x 3).
    v0 : ndarray
        The bumpless v0 of the DFL law.
    t_grid : ndarray
        Output times (s).
    rtol, atol : float
        solve_ivp's tolerances.
    method : str
        solve_ivp's method.

    Returns
    -------
    ndarray
    """
    n = case.n
    exc = exciter_table(case, prep.op, controller)
    x = np.r_[prep.op.delta0, np.zeros(n), prep.op.Eq_p0,
              controller_states0(case, prep.op, KIND[controller])]
    t_end = float(t_grid[-1])
    bounds = [s.t_start for s in prep.stages if s.t_start < t_end] + [t_end]
    out = np.full((t_grid.size, x.size), np.nan)
    for k in range(len(bounds) - 1):
        ta, tb = bounds[k], bounds[k + 1]
        rhs = _rhs_factory(case, prep, prep.stages[k], controller, K, v0, exc=exc)
        sel = (t_grid >= ta - 1e-12) & (t_grid <= tb + 1e-12)
        sol = solve_ivp(rhs, (ta, tb), x, method=method, rtol=rtol, atol=atol,
                        t_eval=t_grid[sel], dense_output=False)
        if not sol.success:
            raise SolverError(f"reference Radau failed in stage {prep.stages[k].name}: {sol.message}")
        out[sel] = sol.y.T
        x = sol.y[:, -1] if np.isclose(sol.t[-1], tb) else solve_ivp(
            rhs, (ta, tb), x, method=method, rtol=rtol, atol=atol).y[:, -1]
    return out
