"""Operating points against the paper's printed values (SPEC.md section 4)."""

import numpy as np
import pytest

from symdfl.data.load import loads_case
from symdfl.errors import PowerFlowError
from symdfl.symbolic.model import build_model, machine_params, network_args
from symdfl.grid.network import prefault_network
from symdfl.grid.powerflow import solve_power_flow

# Paper, Section 5: printed delta_10, delta_20 (deg).  Case 1's delta_10 is printed
# 60.78; the power flow gives 60.87 (read as transposed digits, README table).
PRINTED = {"case1": (60.87, 60.64), "case2": (18.51, 23.68), "case3": (56.09, 59.04),
           "case4": (64.08, 65.33)}


@pytest.mark.parametrize("name", sorted(PRINTED))
def test_operating_point_angles(case, name):
    op = solve_power_flow(case, case.operating_point(name))
    # printed to 2 decimals: within 0.02 deg
    np.testing.assert_allclose(np.degrees(op.delta0), PRINTED[name], rtol=0, atol=0.02)
    spec = case.operating_point(name)
    np.testing.assert_allclose(op.Pe0, spec.Pm, rtol=0, atol=1e-10)
    np.testing.assert_allclose(op.Vt, spec.Vt, rtol=0, atol=1e-12)


def test_case1_delta10_gap_is_the_transposition(case):
    op = solve_power_flow(case, case.operating_point("case1"))
    d10 = np.degrees(op.delta0[0])
    assert abs(d10 - 60.78) > 0.08          # not the printed digits
    assert abs(d10 - 60.87) < 0.005         # but their transposition


@pytest.mark.parametrize("name", sorted(PRINTED))
@pytest.mark.parametrize("saturation", [True, False])
def test_steady_state_is_equilibrium(case, name, saturation):
    spec = case.operating_point(name)
    op = solve_power_flow(case, spec)
    net = prefault_network(case, op.V, spec.line_x)
    m = build_model(case.n)
    x = np.r_[op.delta0, np.zeros(case.n), op.Eq_p0]
    Ef0 = op.Ef0 if saturation else op.Eq0
    kc = np.array([mm.kc for mm in case.machines])
    r = m.plant(x=x, u=Ef0 / kc, mach=machine_params(case, op.Pm0, saturation=saturation),
                **network_args(case, net))
    np.testing.assert_allclose(np.asarray(r["xdot"]).ravel(), 0.0, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(r["Vt"]).ravel(), spec.Vt, rtol=0, atol=1e-10)


def test_saturation_raises_Ef0(case):
    op = solve_power_flow(case, case.operating_point("case1"))
    s = case.machines[0].saturation
    expected = op.Eq0[0] + (s.b / s.a) * op.Eq_p0[0] ** (s.n - 1) * op.Eq_p0[0]
    np.testing.assert_allclose(op.Ef0[0], expected, rtol=1e-14)
    assert op.Ef0[0] > op.Eq0[0]


def test_non_convergence_is_reported(case):
    from tests.test_case import edited
    c = loads_case(edited('Pm = { G1 = 1.1, G2 = 1.0 }', 'Pm = { G1 = 9.0, G2 = 1.0 }'), "big.toml")
    with pytest.raises(PowerFlowError, match=r"big.toml: operating point 'case1': power flow did "
                                             r"not converge: Newton failed \(\w+\); largest mismatch .* p\.u\. at [PQ] at bus"):
        solve_power_flow(c, c.operating_point("case1"))


def test_lossy_case_with_load_is_handled_exactly(case):
    """r > 0 and a load: power balance and equilibrium still hold exactly."""
    from tests.test_case import edited
    text = edited('id = "B1"                   # HV bus 1', 'id = "B1"\nload_p = 0.3\nload_q = 0.1')
    text = text.replace("x = 0.53", "x = 0.53\nr = 0.05")
    c = loads_case(text, "lossy.toml")
    spec = c.operating_point("case1")
    op = solve_power_flow(c, spec)
    np.testing.assert_allclose(op.Pe0, spec.Pm, atol=1e-10)
    net = prefault_network(c, op.V)
    assert not net.lossless
    r = build_model(c.n).plant(x=np.r_[op.delta0, 0, 0, op.Eq_p0], u=op.Ef0,
                               mach=machine_params(c, op.Pm0), **network_args(c, net))
    np.testing.assert_allclose(np.asarray(r["xdot"]).ravel(), 0.0, atol=1e-10)
