"""Conventional baselines (AVR, AVR + PSS, LQR): steady state, tuning rule, damping."""

import math

import numpy as np
import pytest

from symdfl.control.exciter import gep_functions, lead_lag, pss_tuning
from symdfl.analysis.modes import modes
from symdfl.control.controllers import linearize
from symdfl.control.controllers import KIND
from symdfl.sim.simulate import simulate
from symdfl.symbolic.closedloop import closed_loop


@pytest.mark.parametrize("controller", ["avr", "avr_pss", "lqr"])
def test_baseline_steady_state_is_the_power_flow_point(case, controller):
    """At the power-flow point the closed loop's right-hand side vanishes, and a run on the
    intact network (stopped before the fault) stays there."""
    A, x0, p = linearize(case, controller)       # raises if |xdot(x0)| > 1e-8
    rhs = closed_loop(case.n, KIND[controller])
    f0 = np.asarray(rhs(x0, p, np.full(case.n, 2.0))[0]).ravel()
    assert np.abs(f0).max() < 1e-10
    sc = case.scenarios[0]
    tr = simulate(case, sc.name, controller, t_end=sc.fault.t_fault)
    assert np.abs(tr.delta - x0[:case.n]).max() < 1e-9
    assert np.abs(tr.Ef - tr.Ef[0]).max() < 1e-9


def _gep_finite_differences(case, i, s):
    """GEP_i(s) from central differences of the closed loop's rhs (no CasADi Jacobian)."""
    from symdfl.symbolic.closedloop import EXC_FIELDS, Layout
    _, x0, p = linearize(case, "avr")
    rhs = closed_loop(case.n, "avr")
    n, m = case.n, np.full(case.n, 2.0)
    f = lambda x, pp: np.asarray(rhs(x, pp, m)[0]).ravel()    # noqa: E731
    pe = lambda x: float(np.asarray(rhs(x, p, m)[1]).ravel()[i])    # noqa: E731
    elec = list(range(2 * n, x0.size))
    eps = 1e-6
    A = np.zeros((len(elec), len(elec)))
    C = np.zeros(len(elec))
    for c, k in enumerate(elec):
        d = np.zeros(x0.size)
        d[k] = eps
        A[:, c] = (f(x0 + d, p) - f(x0 - d, p))[elec] / (2 * eps)
        C[c] = (pe(x0 + d) - pe(x0 - d)) / (2 * eps)
    k = Layout(n).offset("exc") + EXC_FIELDS.index("V_ref") * n + i
    dp = np.zeros(p.size)
    dp[k] = eps
    B = (f(x0, p + dp) - f(x0, p - dp))[elec] / (2 * eps)
    return complex(C @ np.linalg.solve(s * np.eye(len(elec)) - A, B))


def test_pss_tuning_compensates_the_gep_phase_at_the_local_mode(case):
    """The rule's T1 makes arg[PSS(j w_n)] = -arg GEP(j w_n): checked against a GEP built from
    finite differences, to 0.1 deg; the rule's own compensated phase is 0."""
    tun = pss_tuning(case)
    for i, m in enumerate(case.machines):
        r = tun[m.name]
        w = 2 * math.pi * r["freq_hz"]
        g_fd = _gep_finite_differences(case, i, 1j * w)
        pss = lead_lag(1j * w, r["T1"], r["T2"], r["T_W"])
        assert abs(math.degrees(math.atan2((g_fd * pss).imag, (g_fd * pss).real))) < 0.1
        assert abs(r["compensated_phase_deg"]) < 1e-9
        assert abs(abs(g_fd) / abs(r["gep"]) - 1) < 1e-5


def test_pss_gain_gives_about_the_stated_damping(case):
    """The damping-torque estimate is approximate (single-machine formula); the local modes of
    the AVR + PSS loop must gain damping, within 0.05 of the target, and the AVR alone is
    the classic case of a high-gain AVR that removes damping."""
    tun = pss_tuning(case)
    geps, lm = gep_functions(case)
    pss_modes = [complex(m["re"], m["im"]) for m in modes(case, "avr_pss")]
    for m in case.machines:
        lam_avr = lm[m.name]
        lam = min(pss_modes, key=lambda z: abs(z - lam_avr))
        zeta_avr = -lam_avr.real / abs(lam_avr)
        zeta = -lam.real / abs(lam)
        assert zeta > zeta_avr + 0.1
        assert abs(zeta - tun[m.name]["zeta_target"] - zeta_avr) < 0.05, (m.name, zeta, zeta_avr)


def test_pss_parameters_from_the_case_override_the_rule():
    from importlib import resources

    from symdfl.data.load import loads_case
    from symdfl.errors import DataError
    text = (resources.files("symdfl.data.cases") / "wang1997.toml").read_text()
    c = loads_case(text + "\n[design.pss]\nzeta = 0.3\nT1 = { G1 = 0.2 }\nK_S = { G2 = 3.0 }\n")
    tun = pss_tuning(c)
    assert tun["G1"]["T1"] == 0.2 and tun["G2"]["K_S"] == 3.0
    assert tun["G1"]["zeta_target"] == 0.3
    assert tun["G1"]["compensated_phase_deg"] != pytest.approx(0.0, abs=1e-6)   # T1 not the rule's
    with pytest.raises(DataError, match=r"design\.pss\.T1: unknown field\(s\) G9"):
        loads_case(text + "\n[design.pss]\nT1 = { G9 = 0.2 }\n")


def test_pss_lead_out_of_reach_is_a_clear_error():
    """Two lead-lags cannot lead by 90 deg or more each: with T2 = 100 s the rule has no T1."""
    from importlib import resources

    from symdfl.data.load import loads_case
    from symdfl.errors import DataError
    text = (resources.files("symdfl.data.cases") / "wang1997.toml").read_text()
    c = loads_case(text + "\n[design.pss]\nT2 = 100.0\n")
    with pytest.raises(DataError, match=r"pss: machine G1: the phase lead needed at the local mode "
                                        r".* is outside what two lead-lags with T2 = 100.0 s can give"):
        pss_tuning(c)
