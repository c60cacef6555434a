"""The WSCC 9-bus case against its published power flow (Anderson & Fouad, Example 2.6)."""

import numpy as np
import pytest

from symdfl.data.load import load_case
from symdfl.grid.powerflow import solve_power_flow

# Anderson & Fouad, Fig. 2.19: bus voltage magnitudes (p.u., 3 decimals) and angles (deg, 1 decimal)
PUBLISHED = {"1": (1.040, 0.0), "2": (1.025, 9.3), "3": (1.025, 4.7), "4": (1.026, -2.2),
             "5": (0.996, -4.0), "6": (1.013, -3.7), "7": (1.026, 3.7), "8": (1.016, 0.7),
             "9": (1.032, 2.0)}


@pytest.fixture(scope="module")
def wscc():
    c = load_case("wscc9")
    return c, solve_power_flow(c, c.operating_points[0])


def test_bus_voltages_to_printed_precision(wscc):
    c, op = wscc
    for k, b in enumerate(c.buses):
        Vm, ang = PUBLISHED[b.id]
        assert abs(abs(op.V[k]) - Vm) <= 0.0005 + 1e-12, b.id
        assert abs(np.degrees(np.angle(op.V[k])) - ang) <= 0.05 + 1e-12, b.id


def test_steady_state_is_an_equilibrium(wscc):
    """Lossy network with loads and line charging: the power-flow point is an equilibrium."""
    from symdfl.symbolic.model import build_model, machine_params, network_args
    from symdfl.grid.network import prefault_network
    c, op = wscc
    net = prefault_network(c, op.V)
    r = build_model(c.n).plant(x=np.r_[op.delta0, 0, 0, op.Eq_p0], u=op.Ef0,
                               mach=machine_params(c, op.Pm0), **network_args(c, net))
    np.testing.assert_allclose(np.asarray(r["xdot"]).ravel(), 0, atol=1e-10)
    np.testing.assert_allclose(op.Pe0, [1.63, 0.85], atol=1e-10)


def test_pipeline_on_lossy_case():
    from symdfl.analysis.audit import run_audit
    from symdfl.control.robust import design_case
    c = load_case("wscc9")
    r = run_audit(c, points=500)
    assert r.passed and len(r.lossy) == len(r.stages)
    d = design_case(c, search=False)
    assert d.solved
