"""The proof that the plant survives one fault (issue 15, third part): the operating point's
ball, the enclosure of a range of fault durations, and case 1 end to end."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

flint = pytest.importorskip("flint")

from symdfl.certification.clearing import (certify_fault, duration_arc, operating_ball,  # noqa: E402
                                           stage_flows)
from symdfl.certification.reach import LohnerSet, integrate  # noqa: E402
from symdfl.errors import DataError  # noqa: E402


@pytest.fixture(scope="module")
def flows(case):
    return stage_flows(case, "case1", "paper")


def _f(flow):
    return lambda t, x: np.array([float(v.mid()) for v in flow.f([flint.arb(float(a)) for a in x])[0]])


def test_the_operating_point_is_proved_inside_its_ball(flows):
    """Krawczyk's test holds at the float operating point and fails where there is no
    equilibrium (1 mrad off in machine 1's angle), or on the fault-on network."""
    fl, _, x0 = flows
    assert operating_ball(fl[0], x0, 1e-9)
    off = x0.copy()
    off[0] += 1e-3
    assert not operating_ball(fl[0], off, 1e-9)
    assert not operating_ball(fl[1], x0, 1e-9)


def test_the_Td0_factors_ride_along_as_states(case, flows):
    """With Td0_uncertainty the state carries the n plant T'd0 factors: their derivative is 0,
    at θ = 1 the machine part is the nominal loop's, at θ = 2 the flux derivative halves, and
    the operating point is proved for the whole box (it does not move with T'd0)."""
    fl, _, x0 = flows
    aug, _, _ = stage_flows(case, "case1", "paper", Td0_uncertainty=0.1)
    assert aug[1].N == 8
    x = x0 + 0.01
    nominal = [float(v.mid()) for v in fl[1].f(list(x))[0]]
    at_one = [float(v.mid()) for v in aug[1].f(list(x) + [1.0, 1.0])[0]]
    at_two = [float(v.mid()) for v in aug[1].f(list(x) + [2.0, 2.0])[0]]
    np.testing.assert_allclose(at_one[:6], nominal, rtol=1e-14, atol=1e-14)
    assert at_one[6:] == [0.0, 0.0] and at_two[6:] == [0.0, 0.0]
    np.testing.assert_allclose(at_two[4:6], np.array(nominal[4:6]) / 2, rtol=1e-12)
    np.testing.assert_allclose(at_two[:4], nominal[:4], rtol=1e-14, atol=1e-14)
    assert operating_ball(aug[0], x0, 1e-9, [flint.arb(1, 0.1), flint.arb(1, 0.1)])


def test_a_range_of_durations_is_enclosed(flows):
    """The states at the clearing for every duration in [0.05, 0.052] s: 200 of them from a
    Radau solution lie in the parallelepiped (in its own coordinates, not only its hull), and
    the set is thin across f: its other edges are below 5 % of the edge along f (measured 0.2 %:
    the arc's curvature, w²/8 |(J f)|, and the 1 ms steps' width)."""
    fl, _, x0 = flows
    S0 = LohnerSet(x0.copy(), np.eye(6), [flint.arb(0)] * 6)
    S, _ = integrate(fl[1], S0, 0.05, 1e-3)
    w = 2e-3
    arc = duration_arc(fl[1], S, w)
    sol = solve_ivp(_f(fl[1]), (0, 0.05 + w), x0, method="Radau", rtol=1e-12, atol=1e-13,
                    dense_output=True)
    Ainv = np.linalg.inv(arc.A)
    lo = np.array([float(v.mid() - v.rad()) for v in arc.r]) - 1e-9
    hi = np.array([float(v.mid() + v.rad()) for v in arc.r]) + 1e-9
    for tau in np.linspace(0, w, 200):
        r = Ainv @ (sol.sol(0.05 + tau) - arc.m)
        assert np.all(r >= lo) and np.all(r <= hi)
    assert lo[0] <= -1 + 1e-9 and hi[0] >= 1 - 1e-9
    edge = 2 * np.linalg.norm(arc.A[:, 0])
    across = max(2 * float(v.rad()) * np.linalg.norm(arc.A[:, j]) for j, v in enumerate(arc.r) if j)
    assert across < 0.05 * edge


def test_bad_arguments_are_named(case):
    for kw, msg in (({"duration": -0.1}, "duration, width"), ({"width": float("nan")}, "duration, width"),
                    ({"h": 0.0}, "h: a positive number"), ({"t_max": float("inf")}, "t_max")):
        with pytest.raises(DataError, match=msg):
            certify_fault(case, "case1", "paper", **kw)
    with pytest.raises(DataError, match="no scenario named 'nope'"):
        certify_fault(case, "nope", "paper")
    with pytest.raises(DataError, match="DFL controllers"):
        stage_flows(case, "case1", "avr")


@pytest.fixture(scope="module")
def proof(case):
    return certify_fault(case, "case1", "paper", 0.15, width=1e-5)


def test_case1_survives_its_fault_proved(case, proof):
    """Case 1, printed gains, every fault duration in [0.15, 0.15001] s (the paper's is 0.15 s):
    the enclosure enters the certified terminal region after the reclosing (measured 2.25 s,
    ~100 s of wall time).  The independent Radau reference for 0.15 s is inside the last set's
    hull at that time, and inside the terminal region."""
    from symdfl.grid.stages import prepare
    from symdfl.control.controllers import closed_loop_parameters
    from symdfl.sim.reference import reference_run
    p = proof
    assert p.certified, p.reason
    assert 1.0 < p.t_inside_s < 3.5 and p.V_over_c < 1
    assert p.widths["clearing"] < 1e-3 and p.widths["inside"] < 2e-3
    prep = prepare(case, "case1")
    K, _, _, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], "paper")
    f = prep.scenario.fault
    t_in = f.t_reclose + p.t_end_s
    grid = np.array([0.0, f.t_fault, f.t_open, f.t_reclose, t_in])
    x = reference_run(case, prep, "paper", K, v0, grid)[-1, :6]
    lo, hi = np.array(p.hull[0]), np.array(p.hull[1])
    assert np.all(x >= lo) and np.all(x <= hi)
    d = x - p.terminal.x_star
    assert d @ p.terminal.P @ d < p.terminal.c


def test_more_bad_arguments_are_named(case):
    """nan, inf and out-of-range values of the fault proof's other arguments, and a terminal
    region certified for a smaller T'd0 set than asked, are one named error each."""
    from symdfl.certification.terminal import terminal_region
    for kw, msg in (({"Td0_uncertainty": float("nan")}, "Td0_uncertainty: a fraction"),
                    ({"Td0_uncertainty": 1.0}, "Td0_uncertainty: a fraction"),
                    ({"r0": 0.0}, "r0: the radius"), ({"r0": float("nan")}, "r0: the radius"),
                    ({"t_max": 1e300}, "t_max: a positive number of seconds up to 600"), ({"check_every": float("inf")}, "check_every"),
                    ({"h_switch": -1.0}, "h_switch: a positive number"),
                    ({"duration": 1e300}, "duration, width"), ({"width": float("inf")}, "duration, width")):
        with pytest.raises(DataError, match=msg):
            certify_fault(case, "case1", "paper", **kw)
    nominal = terminal_region(case, "case1", "paper")
    with pytest.raises(DataError, match=r"region: certified for T'd0 within ±0, not the ±0.1"):
        certify_fault(case, "case1", "paper", region=nominal, Td0_uncertainty=0.1)
