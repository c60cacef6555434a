"""Power flow and the machine operating point.

Generator terminals are PV buses (``Pm_i0``, ``V_ti``), the infinite bus is the
slack, every other bus is PQ (loads at constant power for the flow; they are
then frozen as constant impedances).  The equations are built symbolically in
CasADi and solved with its Newton rootfinder.  From the terminal quantities:
``E'_i = V_ti + j x'_di I_i`` gives ``delta_i0`` and ``E'_qi0``; the machine-frame
currents give ``I_qi0``, ``I_di0`` (paper's convention, SPEC.md section 1), and
the equilibrium field voltage is ``E_fi0 = E_qi0 + (k_si - 1) E'_qi0``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..chatter import casadi_warnings
from ..concurrency import BUILD_LOCK
from ..data.types import Case, OperatingPointSpec
from ..errors import PowerFlowError
from ..grid.network import bus_index, effective_lines, ybus

#: Newton tolerance on the power mismatch (p.u.), and the largest mismatch
#: accepted after the solve.
PF_ABSTOL = 1e-12
PF_MISMATCH_MAX = 1e-9


@dataclass(frozen=True, slots=True)
class OperatingPoint:
    """Steady state of every machine (arrays in machine order; angles in rad).

    ``V`` are the complex bus voltages (case bus order); ``delta0`` is measured
    in the network frame, whose reference is the infinite bus angle.
    """

    name: str
    Pm0: np.ndarray
    Vt: np.ndarray
    delta0: np.ndarray
    Eq_p0: np.ndarray
    Eq0: np.ndarray
    Ef0: np.ndarray
    Iq0: np.ndarray
    Id0: np.ndarray
    Pe0: np.ndarray
    Qe0: np.ndarray
    V: np.ndarray
    line_x: tuple[tuple[str, float], ...]
    lines_out: tuple[str, ...]
    mismatch: float


def saturation_factor(case: Case, Eq_p: np.ndarray) -> np.ndarray:
    """``k_s - 1 = (b/a) E'_q^(n-1)`` per machine (0 where the case has none).

    Parameters
    ----------
    case : Case
        The case.
    Eq_p : ndarray
        E'_q per machine.
    """
    out = np.zeros(case.n)
    for i, m in enumerate(case.machines):
        if m.saturation is not None:
            s = m.saturation
            out[i] = (s.b / s.a) * max(Eq_p[i], 0.0) ** (s.n - 1.0)
    return out


def _sparse_dm(M: np.ndarray) -> ca.DM:
    r, c = np.nonzero(M)
    sp = ca.Sparsity.triplet(M.shape[0], M.shape[1], r.tolist(), c.tolist())
    return ca.DM(sp, M[r, c].tolist())


def _newton(case: Case, spec: OperatingPointSpec, Y: np.ndarray, idx: dict, gen_bus: dict):
    """Newton (CasADi rootfinder) on the bus mismatches: (theta, |V|, mismatch max)."""
    nb = len(idx)
    slack = idx[case.infinite_bus.bus]
    ang_buses = [k for k in range(nb) if k != slack]
    pq_buses = [k for k in range(nb) if k != slack and k not in gen_bus]
    Pspec = np.array([-b.load_p for b in case.buses])
    Qspec = np.array([-b.load_q for b in case.buses])
    Vset = np.ones(nb)
    for k, i in gen_bus.items():
        Pspec[k] += spec.Pm[i]
        Vset[k] = spec.Vt[i]
    Vset[slack] = case.infinite_bus.V

    z = ca.SX.sym("z", len(ang_buses) + len(pq_buses))
    theta = [ca.SX(case.infinite_bus.angle)] * nb
    Vm = [ca.SX(v) for v in Vset]
    for p, k in enumerate(ang_buses):
        theta[k] = z[p]
    for p, k in enumerate(pq_buses):
        Vm[k] = z[len(ang_buses) + p]
    theta_v, Vm_v = ca.vertcat(*theta), ca.vertcat(*Vm)
    Vr, Vi = Vm_v * ca.cos(theta_v), Vm_v * ca.sin(theta_v)
    Gs, Bs = _sparse_dm(Y.real), _sparse_dm(Y.imag)
    Ir = ca.mtimes(Gs, Vr) - ca.mtimes(Bs, Vi)
    Ii = ca.mtimes(Gs, Vi) + ca.mtimes(Bs, Vr)
    P = Vr * Ir + Vi * Ii
    Q = Vi * Ir - Vr * Ii
    res = ca.vertcat(*[P[k] - Pspec[k] for k in ang_buses], *[Q[k] - Qspec[k] for k in pq_buses])
    g = ca.Function("pf_residual", [z], [res], ["z"], ["mismatch"])
    rf = ca.rootfinder("pf", "newton", g, {"abstol": PF_ABSTOL, "max_iter": 60,
                                             "error_on_fail": False})
    z0 = np.r_[np.zeros(len(ang_buses)), np.ones(len(pq_buses))]
    with casadi_warnings(f"{case.source}: operating point {spec.name!r}: power flow"):
        zs = np.asarray(rf(z0), dtype=float).ravel()
    mis = np.abs(np.asarray(g(zs), dtype=float).ravel()) if zs.size else np.zeros(0)
    names = ([f"P at bus {case.buses[k].id}" for k in ang_buses]
             + [f"Q at bus {case.buses[k].id}" for k in pq_buses])
    if mis.size and (not np.all(np.isfinite(mis)) or mis.max() > PF_MISMATCH_MAX):
        w = int(np.nanargmax(np.where(np.isfinite(mis), mis, np.inf)))
        status = rf.stats().get("return_status", "?")
        how = (f"Newton stopped ({status}) with the largest mismatch {mis[w]:.3g} p.u. at {names[w]}, "
               f"above the {PF_MISMATCH_MAX:g} p.u. accepted" if status == "success" else
               f"Newton failed ({status}); largest mismatch {mis[w]:.3g} p.u. at {names[w]}")
        raise PowerFlowError(f"{case.source}: operating point {spec.name!r}: power flow did not "
                             f"converge: {how}")
    th = np.full(nb, case.infinite_bus.angle)
    Vmag = Vset.copy()
    th[ang_buses] = zs[:len(ang_buses)]
    Vmag[pq_buses] = zs[len(ang_buses):]
    return th, Vmag, float(mis.max()) if mis.size else 0.0


_EF_WARNED: set[tuple[str, str, str]] = set()


def _check_excitation(case: Case, spec: OperatingPointSpec, Ef0: np.ndarray) -> None:
    """Warn (once per case, operating point and machine) when E_f0 is outside its limits: the
    operating point is then not one the excitation can hold."""
    for i, m in enumerate(case.machines):
        over = max(m.Ef_min - Ef0[i], Ef0[i] - m.Ef_max)
        key = (case.source, spec.name, m.name)
        if over > 0 and key not in _EF_WARNED:
            with BUILD_LOCK:
                _EF_WARNED.add(key)
            side = "ceiling" if Ef0[i] > m.Ef_max else "floor"
            warnings.warn(f"{case.source}: operating point {spec.name!r}: machine {m.name}: "
                          f"E_f0 = {Ef0[i]:.4g} p.u. is outside [Ef_min, Ef_max] = [{m.Ef_min:g}, "
                          f"{m.Ef_max:g}], {over:.3g} p.u. beyond the {side}; the excitation "
                          f"cannot hold this point", RuntimeWarning, stacklevel=3)


def solve_power_flow(case: Case, spec: OperatingPointSpec, *,
                     line_x: tuple[tuple[str, float], ...] = (),
                     lines_out: tuple[str, ...] = ()) -> OperatingPoint:
    """Solve the power flow of ``spec`` and derive every machine's steady state.

    Terminal buses are PV (P_m, V_t), the infinite bus is the slack; then per machine
    E' = V + j x'_d I, delta0 = arg E', I_q + j I_d = I e^{-j delta} (8)-(9),
    Pe = E'_q I_q (6), Qe = -E'_q I_d (7), E_q = E'_q - (x_d - x'_d) I_d (4) and E_f0 from (3)
    in steady state.

    Parameters
    ----------
    case : Case
        The case.
    spec : OperatingPointSpec
        The operating point (P_m and V_t per machine).
    line_x : tuple of (str, float)
        Extra line reactances (a scenario's), on top of ``spec.line_x``.
    lines_out : tuple of str
        Lines out of service (a scenario's).

    Returns
    -------
    OperatingPoint

    Raises
    ------
    PowerFlowError
        Newton did not converge; the message gives the largest mismatch and its bus.
    """
    lx = tuple(spec.line_x) + tuple(line_x)
    lines = effective_lines(case, lx, lines_out)
    Y = ybus(case, lines)
    idx = bus_index(case)
    gen_bus = {idx[m.bus]: i for i, m in enumerate(case.machines)}
    with BUILD_LOCK:                       # CasADi builds the rootfinder
        th, Vmag, mismatch = _newton(case, spec, Y, idx, gen_bus)
    V = Vmag * np.exp(1j * th)
    S_inj = V * np.conj(Y @ V)

    n = case.n
    out = {k: np.zeros(n) for k in ("delta0", "Eq_p0", "Iq0", "Id0", "Pe0", "Qe0", "Vt")}
    for k, i in gen_bus.items():
        m = case.machines[i]
        b = case.buses[k]
        S_gen = S_inj[k] + complex(b.load_p, b.load_q)
        I_gen = np.conj(S_gen / V[k])
        E = V[k] + 1j * m.xd_p * I_gen
        d = float(np.angle(E))
        I_frame = I_gen * np.exp(-1j * d)        # q-axis along E'_q
        out["delta0"][i] = d
        out["Eq_p0"][i] = abs(E)
        out["Iq0"][i] = I_frame.real              # (8)
        out["Id0"][i] = I_frame.imag              # (9), paper's sign convention
        out["Vt"][i] = abs(V[k])
    out["Pe0"] = out["Eq_p0"] * out["Iq0"]          # Pe = E'_q I_q
    out["Qe0"] = -out["Eq_p0"] * out["Id0"]         # Qe = -E'_q I_d
    xd = np.array([m.xd for m in case.machines])
    xd_p = np.array([m.xd_p for m in case.machines])
    Eq0 = out["Eq_p0"] - (xd - xd_p) * out["Id0"]   # (4)
    Ef0 = Eq0 + saturation_factor(case, out["Eq_p0"]) * out["Eq_p0"]   # Ė'_q = 0 in (3)
    _check_excitation(case, spec, Ef0)
    arrays = dict(out, Eq0=Eq0, Ef0=Ef0, Pm0=np.array(spec.Pm, dtype=float), V=V)
    for a in arrays.values():
        a.setflags(write=False)
    return OperatingPoint(name=spec.name, line_x=lx, lines_out=tuple(lines_out),
                          mismatch=mismatch, **arrays)
