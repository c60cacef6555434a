"""Validated integration (issue 15, prototype): the enclosures contain the true solutions."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

flint = pytest.importorskip("flint")

from symdfl.certification.reach import LohnerSet, StageFlow, integrate  # noqa: E402
from symdfl.errors import DataError  # noqa: E402
from symdfl.control.controllers import closed_loop_parameters  # noqa: E402
from symdfl.grid.stages import prepare  # noqa: E402
from symdfl.symbolic.closedloop import Layout, closed_loop  # noqa: E402

A = np.array([[0.0, 1.0], [-4.0, -0.5]])


@pytest.mark.parametrize("cubic", [0.0, -0.3])
def test_enclosure_of_an_oscillator_contains_every_solution(cubic):
    """x'' + 0.5 x' + 4 x = cubic x^3 from a box, 5 s: 100 solutions (Radau, rtol 1e-12) end
    inside the enclosure, which stays within 2x their spread (the parallelepiped method)."""
    x = ca.SX.sym("x", 2)
    flow = StageFlow(ca.Function("osc", [x], [ca.mtimes(ca.DM(A), x) + ca.vertcat(0, cubic * x[0] ** 3)]))
    S, tube = integrate(flow, LohnerSet.from_box([0.9, -0.1], [1.1, 0.1]), 5.0, 0.002)
    assert len(tube) == 2500 and abs(tube[-1][1] - 5.0) < 1e-12
    hull = S.hull()
    lo, hi = np.array([float(b.lower()) for b in hull]), np.array([float(b.upper()) for b in hull])
    rng = np.random.default_rng(0)
    ends = []
    for _ in range(100):
        sol = solve_ivp(lambda t, y: A @ y + np.array([0, cubic * y[0] ** 3]), (0, 5),
                        rng.uniform([0.9, -0.1], [1.1, 0.1]), rtol=1e-12, atol=1e-14)
        ends.append(sol.y[:, -1])
    ends = np.array(ends)
    assert np.all(ends >= lo) and np.all(ends <= hi)
    assert np.all(hi - lo < 2 * (ends.max(axis=0) - ends.min(axis=0)) + 0.05)


def test_enclosure_across_a_limiter_contains_every_solution():
    """A damped oscillator driven through a saturating feedback, x'' = -4 x - 0.5 x' +
    clip(-5 x', -0.5, 0.5): the set crosses both kinks several times in 2 s.  Every one of 30 sampled
    solutions ends inside the enclosure (steps across a kink use the first-order form of the
    variational bound); the crossings are kept short by ``h_switch``."""
    x = ca.SX.sym("x", 2)
    u = ca.fmin(ca.fmax(-5 * x[1], -0.5), 0.5)
    f = ca.Function("sat", [x], [ca.vertcat(x[1], -4 * x[0] - 0.5 * x[1] + u)])
    flow = StageFlow(f)
    S, tube = integrate(flow, LohnerSet.from_box([0.99, -0.01], [1.01, 0.01]), 2.0, 0.004,
                        h_switch=5e-4)
    assert abs(tube[-1][1] - 2.0) < 1e-12
    hull = S.hull()
    lo, hi = np.array([float(b.lower()) for b in hull]), np.array([float(b.upper()) for b in hull])
    rng = np.random.default_rng(1)
    for _ in range(30):
        sol = solve_ivp(lambda t, y: np.asarray(f(y)).ravel(), (0, 2),
                        rng.uniform([0.99, -0.01], [1.01, 0.01]), rtol=1e-11, atol=1e-13,
                        max_step=1e-3)
        assert np.all(sol.y[:, -1] >= lo) and np.all(sol.y[:, -1] <= hi)
    assert S.width() < 0.2
    kinked = [flow.f.evaluate(Y)[1] for _, _, Y in tube]
    assert not all(kinked) and any(kinked)


def test_fault_on_enclosure_contains_the_trajectory(case):
    """The closed loop (printed gains) through case 1's 0.15 s fault from the operating
    point: the enclosure at the clearing contains the solution (Radau, rtol 1e-12)."""
    prep = prepare(case, "case1")
    _, common, x0, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], "paper")
    fault = prep.stages[1]
    p = Layout(case.n).pack(G=fault.G, B=fault.B, v0=v0, **common)
    x = ca.SX.sym("x", 6)
    f = ca.Function("f", [x], [closed_loop(case.n, "dfl").expand()(x, p, ca.DM.ones(2) * 2)[0]])
    S, _ = integrate(StageFlow(f), LohnerSet(x0.copy(), np.eye(6), [flint.arb(0)] * 6), 0.15, 5e-4)
    sol = solve_ivp(lambda t, y: np.asarray(f(y)).ravel(), (0, 0.15), x0, method="Radau",
                    rtol=1e-12, atol=1e-14)
    assert all(b.contains(flint.arb(float(v))) for b, v in zip(S.hull(), sol.y[:, -1]))
    assert S.width() < 1e-4


@pytest.mark.parametrize("bad", [0.0, -1e-4, float("nan"), float("inf")])
def test_a_bad_kink_step_is_named(bad):
    x = ca.SX.sym("x", 2)
    flow = StageFlow(ca.Function("osc", [x], [ca.mtimes(ca.DM(A), x)]))
    with pytest.raises(DataError, match="h_switch: a positive step"):
        integrate(flow, LohnerSet.from_box([0.9, -0.1], [1.1, 0.1]), 0.1, 0.01, h_switch=bad)
