"""Conventional excitation baselines: static AVR (``avr``) and AVR + PSS (``avr_pss``).

AVR (IEEE ST1A-type static exciter with T_A = 0, T_B = T_C and no rate feedback)::

    E_f = K_A (V_ref - v_m + v_s),  clipped to [Ef_min, Ef_max]     T_R dv_m/dt = V_t - v_m

with ``V_ref = V_t0 + E_f0 / K_A`` so that the power-flow point is the steady state.
The PSS (speed input, washout, two identical lead-lags) adds
``v_s = K_S [sT_W/(1+sT_W)] [(1+sT_1)/(1+sT_2)]^2 (omega/omega0)``; its output is not limited.

Tuning rule (GEP method, Larsen & Swann 1981; Kundur 1994, Sec. 17.3), per machine i, at
the design operating point (the first one), on the pre-fault network:

1. the local mode: the electromechanical eigenvalue (0.1-4 Hz) of the AVR closed loop with
   the largest participation of omega_i; frequency w_n;
2. GEP_i(s) = dPe_i / dv_si with every rotor angle and speed held (the AVR loops and the
   flux dynamics of all machines active), linearized by CasADi;
3. phase: T_1 such that the washout and the two lead-lags lead by exactly -arg GEP_i(j w_n)
   (T_2 fixed), i.e. arg[W(j w_n) C(j w_n)] + arg GEP_i(j w_n) = 0;
4. gain: the damping-torque estimate D = K_S |GEP_i C_i W_i|(j w_n) / omega0 adds
   omega0 D / (4 H_i w_n) to the mode's damping ratio: K_S gives the stated ``zeta``.

K_A, T_R, T_W, T_2 and zeta are case data (``[design.avr]``, ``[design.pss]``) with the
defaults of :class:`symdfl.data.types.ExciterSpec` (K_A = 200, T_R = 0.02 s: typical ST1A values;
T_W = 10 s, T_2 = 0.05 s, zeta = 0.15).  ``K_S`` or ``T1`` given per machine override the rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..concurrency import locked_cache
from ..data.types import Case
from ..errors import DataError
from ..symbolic.closedloop import EXC_FIELDS, Layout, closed_loop
from .loop import design_point, linearize_loop

#: Frequency band of electromechanical modes (Hz) searched for the local mode.
EM_BAND_HZ = (0.1, 4.0)


def exciter_table(case: Case, op, controller: str) -> np.ndarray:
    """The ``exc`` block of the simulator's parameters (n x 7, columns EXC_FIELDS).

    Parameters
    ----------
    case : Case
        The case (its ``[design.avr]`` / ``[design.pss]`` data).
    op : OperatingPoint
        The operating point (V_ref = V_t0 + E_f0 / K_A).
    controller : str
        The controller; ``avr_pss`` fills the PSS columns by the tuning rule.

    Returns
    -------
    ndarray
    """
    ex, n = case.exciter, case.n
    out = np.zeros((n, len(EXC_FIELDS)))
    out[:, EXC_FIELDS.index("K_A")] = ex.K_A
    out[:, EXC_FIELDS.index("T_R")] = ex.T_R
    out[:, EXC_FIELDS.index("V_ref")] = np.asarray(op.Vt) + np.asarray(op.Ef0) / ex.K_A
    out[:, EXC_FIELDS.index("T_W")] = ex.T_W
    out[:, EXC_FIELDS.index("T2")] = ex.T2
    out[:, EXC_FIELDS.index("T1")] = ex.T2            # no lead without a PSS
    if controller == "avr_pss":
        tun = pss_tuning(case)
        out[:, EXC_FIELDS.index("K_S")] = [tun[m]["K_S"] for m in case.machine_names]
        out[:, EXC_FIELDS.index("T1")] = [tun[m]["T1"] for m in case.machine_names]
    return out


@dataclass(frozen=True)
class GEP:
    """GEP_i(s) = C (sI - A_ee)^-1 B of machine i (rotor angles and speeds held)."""

    A_ee: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def __call__(self, s: complex) -> complex:
        return complex(self.C @ np.linalg.solve(s * np.eye(self.A_ee.shape[0]) - self.A_ee, self.B))


def _avr_linearization(case: Case):
    """(A, J_p column of V_ref per machine, dPe/dx, x0) of the AVR closed loop at the design point."""
    n = case.n
    spec, op, net = design_point(case)
    A, x0, p = linearize_loop(case, spec, op, net, "avr", np.zeros((n, 3)),
                              exciter_table(case, op, "avr"))
    rhs = closed_loop(n, "avr")
    x, ps = ca.MX.sym("x", x0.size), ca.MX.sym("p", p.size)
    out = rhs(x, ps, ca.DM.ones(n) * 2)
    F = ca.Function("gep", [x, ps], [ca.jacobian(out[0], ps), ca.jacobian(out[1], x)])
    Jp, Cx = (np.asarray(M) for M in F(x0, p))
    off = Layout(n).offset("exc") + EXC_FIELDS.index("V_ref") * n       # column-major block
    col = [off + i for i in range(n)]
    return A, Jp[:, col], Cx, x0


def local_modes(case: Case, A: np.ndarray) -> dict[str, complex]:
    """Per machine, the electromechanical eigenvalue with the largest omega_i participation.

    Parameters
    ----------
    case : Case
        The case.
    A : ndarray
        The AVR closed loop's Jacobian.
    """
    n = case.n
    ev, R = np.linalg.eig(A)
    L = np.linalg.inv(R)
    part = np.abs(L.T * R)                      # participation of state k in mode j: |l_jk r_kj|
    part = part / part.max(axis=0, keepdims=True)
    f = np.abs(ev.imag) / (2 * np.pi)
    em = np.flatnonzero((ev.imag > 0) & (f >= EM_BAND_HZ[0]) & (f <= EM_BAND_HZ[1]))
    out = {}
    for i, m in enumerate(case.machines):
        if em.size == 0:
            raise DataError(f"pss: machine {m.name}: the AVR closed loop has no electromechanical "
                            f"mode between {EM_BAND_HZ[0]} and {EM_BAND_HZ[1]} Hz to tune for")
        out[m.name] = complex(ev[em[int(np.argmax(part[n + i, em]))]])
    return out


def gep_functions(case: Case) -> tuple[dict[str, GEP], dict[str, complex]]:
    """GEP_i and the local mode of every machine at the design operating point.

    Parameters
    ----------
    case : Case
        The case.
    """
    n = case.n
    A, Bp, Cx, _ = _avr_linearization(case)
    elec = np.r_[2 * n:A.shape[0]]              # E'_q of all machines and the AVR states
    A_ee = A[np.ix_(elec, elec)]
    geps = {m.name: GEP(A_ee, Bp[elec, i], Cx[i, elec])      # dE_f/dV_ref = dE_f/dv_s
            for i, m in enumerate(case.machines)}
    return geps, local_modes(case, A)


def lead_lag(s: complex, T1: float, T2: float, T_W: float) -> complex:
    """The PSS's transfer function without K_S: washout times two lead-lags.

    Parameters
    ----------
    s : complex
        The Laplace variable.
    T1, T2 : float
        The lead-lag time constants (s).
    T_W : float
        The washout time constant (s).
    """
    return (s * T_W / (1 + s * T_W)) * ((1 + s * T1) / (1 + s * T2)) ** 2


@locked_cache(maxsize=8)
def _tuning(case: Case) -> tuple:
    ex = case.exciter
    geps, lm = gep_functions(case)
    given_K, given_T1 = dict(ex.K_S), dict(ex.T1)
    rows = []
    for m in case.machines:
        if m.classical:                              # not excited: no PSS
            rows.append((m.name, {"model": "classical", "T1": ex.T2, "T2": ex.T2, "T_W": ex.T_W,
                                  "K_S": 0.0}))
            continue
        lam = lm[m.name]
        w = abs(lam.imag)
        g = geps[m.name](1j * w)
        wash = lead_lag(1j * w, ex.T2, ex.T2, ex.T_W)          # T1 = T2: the washout alone
        lead = -math.atan2(g.imag, g.real) - math.atan2(wash.imag, wash.real)
        lead = (lead + math.pi) % (2 * math.pi) - math.pi      # in (-pi, pi]
        stage = lead / 2 + math.atan(w * ex.T2)
        if m.name in given_T1:
            T1 = given_T1[m.name]
        elif not 0 < stage < math.pi / 2 - 1e-6:
            raise DataError(f"pss: machine {m.name}: the phase lead needed at the local mode "
                            f"({math.degrees(lead):.1f} deg at {w / (2 * math.pi):.3f} Hz) is "
                            f"outside what two lead-lags with T2 = {ex.T2} s can give; set "
                            f"[design.pss] T1.{m.name} or T2")
        else:
            T1 = math.tan(stage) / w
        C = lead_lag(1j * w, T1, ex.T2, ex.T_W)
        K_S = given_K.get(m.name, 4 * m.H * w * ex.zeta / (abs(g) * abs(C)))
        rows.append((m.name, {"mode": lam, "freq_hz": w / (2 * math.pi), "gep": g,
                              "gep_phase_deg": math.degrees(math.atan2(g.imag, g.real)),
                              "lead_deg": math.degrees(lead), "T1": T1, "T2": ex.T2, "T_W": ex.T_W,
                              "K_S": K_S, "zeta_target": ex.zeta,
                              "compensated_phase_deg": math.degrees(math.atan2((g * C).imag,
                                                                               (g * C).real))}))
    return tuple(rows)


def pss_tuning(case: Case) -> dict[str, dict]:
    """The tuning rule's result per machine (module docstring): local mode, GEP phase, T1, K_S,
    and the phase of GEP x PSS at the mode (0 when the rule sets T1).

    Parameters
    ----------
    case : Case
        The case.
    """
    return dict(_tuning(case))
