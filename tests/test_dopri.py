"""The compiled Dormand-Prince 5(4) integrator (symdfl.sim.dopri): its order, its dense
output (against scipy's table and the exact solution), its kink rule, and closed-loop runs
against the independent numpy + Radau reference."""

import json
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from symdfl.sim import samples as SM
from symdfl.sim import dopri as D
from symdfl.control.controllers import controller_gains
from symdfl.grid.stages import prepare
from symdfl.sim.reference import reference_run
from symdfl.sim.simulate import simulate


def _linear_attempt(M: np.ndarray, sw_row=None):
    """An attempt for x' = M x (outputs: x[0]; switching function: sw_row . x, or none)."""
    nx = M.shape[0]
    x, p = ca.SX.sym("x", nx), ca.SX.sym("p", 1)
    sw = ca.dot(ca.DM(sw_row), x) if sw_row is not None else ca.SX(1)
    return D.dopri5_attempt(ca.Function("lin", [x, p], [ca.mtimes(ca.DM(M), x), x[0], sw]))


def _one_step(att, x0, h):
    S, Y = att(np.r_[x0, 0.0, h, 0.0, 0.0, 0.0], 0.0, [h, 1e3, 1e3, 1.0, h])   # always accepted
    Y = np.asarray(Y).ravel()
    assert Y[-3] == 1.0
    return np.asarray(S).ravel()[:x0.size], Y


def test_local_error_is_sixth_order():
    """Order 5: the one-step error against expm falls like h^6 (log2 ratio 6 per halving)."""
    M = np.array([[-0.5, 3.0], [-3.0, -0.5]])
    att, x0 = _linear_attempt(M), np.array([1.0, 0.5])
    errs = [np.abs(_one_step(att, x0, h)[0] - expm(M * h) @ x0).max() for h in (0.2, 0.1, 0.05)]
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((slopes > 5.5) & (slopes < 6.5)), (errs, slopes)


def test_tableau_and_dense_output_match_scipy():
    """The coefficients against scipy's RK45 (an independent copy of the same pair): the
    solution weights, the error weights (up to sign) and the dense-output table P."""
    from scipy.integrate._ivp.rk import RK45
    np.testing.assert_allclose(D.B5[:6], RK45.B, rtol=1e-15)
    np.testing.assert_allclose(np.abs(D.E), np.abs(RK45.E), rtol=1e-14)
    np.testing.assert_allclose(np.array(D.P), RK45.P, rtol=1e-14)
    for i, row in enumerate(D.A[1:], start=1):
        np.testing.assert_allclose(row, RK45.A[i, :i] if i < 6 else RK45.B, rtol=1e-15)


def test_dense_output_is_accurate_inside_the_step():
    """polynomial_fill from one step's coefficients: exact at both ends, and inside the step
    within the order-4 interpolant's error against expm (h = 0.1: measured 4e-7; asserted
    1e-5, and ten times better than the cubic Hermite interpolant between the same points)."""
    M = np.array([[-0.5, 3.0], [-3.0, -0.5]])
    att, x0, h = _linear_attempt(M), np.array([1.0, 0.5]), 0.1
    x1, Y = _one_step(att, x0, h)
    nx = 2
    Q = Y[1 + nx:1 + nx + 4 * nx]                # y = [y_x; f0; Q; ok; t; h]
    t, X, _, real = SM.polynomial_fill(np.array([0.0, h]), np.column_stack([x0, x1]), Q[:, None],
                                       np.zeros((1, 2)), h / 10)
    exact = np.column_stack([expm(M * tt) @ x0 for tt in t])
    err = np.abs(X - exact)[:, ~real].max()
    np.testing.assert_allclose(X[:, real], np.column_stack([x0, x1]))
    _, Xh, _, _ = SM.hermite_fill(np.array([0.0, h]), np.column_stack([x0, x1]),
                                  np.column_stack([M @ x0, M @ x1]), np.zeros((1, 2)), h / 10)
    assert err < 1e-5 and err * 10 < np.abs(Xh - exact)[:, ~real].max(), err


def test_dense_output_only_of_long_steps_fills_the_same():
    """The fill from the dense output of only the steps that get points in between (what
    accepted_rows keeps with dense_min_h) equals the fill from every step's, to the bit; a step
    that needs points but has no dense output is an error, not a silent sample."""
    rng = np.random.default_rng(3)
    nx, dt = 2, 0.02
    h = np.array([0.001, 0.05, 0.003, 0.02, 0.0201, 0.07, 0.002])   # 0.02 itself: no points
    t = np.r_[0.0, np.cumsum(h)]
    X, Q, Yo = rng.normal(size=(nx, t.size)), rng.normal(size=(4 * nx, h.size)), rng.normal(size=(1, t.size))
    # the accepted steps as a roll-out's columns (y = [y_x; f0; Q; k; ok; t; h]), one rejected
    ok = np.r_[np.ones(3), 0, np.ones(4)]
    cols_h = np.insert(h, 3, 0.01)
    Y = np.vstack([rng.normal(size=(1 + nx, 8)), np.insert(Q, 3, 9.0, axis=1), np.zeros(8), ok,
                   np.insert(t[:-1], 3, t[3]), cols_h])
    S = rng.normal(size=(nx + 5, 8))
    rows = SM.accepted_rows(S, Y, rng.normal(size=nx + 5), nx, 4 * nx, dense_min_h=0.999999 * dt)
    long_ = np.flatnonzero(h >= 0.999999 * dt)
    np.testing.assert_array_equal(rows[6], long_)
    np.testing.assert_array_equal(rows[4], Q[:, long_])
    cols = np.full(h.size, -1)
    cols[rows[6]] = np.arange(long_.size)
    full = SM.polynomial_fill(t, X, Q, Yo, dt)
    part = SM.polynomial_fill(t, X, rows[4], Yo, dt, cols)
    assert full[0].size > t.size
    for a, b in zip(full, part):
        np.testing.assert_array_equal(a, b)
    cols[long_[0]] = -1
    with pytest.raises(ValueError, match="has no dense output"):
        SM.polynomial_fill(t, X, rows[4], Yo, dt, cols)


@pytest.mark.parametrize("scenario,controller", [("case1", "paper"), ("case3_l005", "avr_pss"),
                                                 ("case4", "lqr")])
def test_closed_loop_matches_reference(case, scenario, controller):
    """Dormand-Prince at its default tolerance (1e-10) against the numpy + Radau reference at
    every sample (dense-output ones included): within 1e-6 rad (measured at 1e-7: 1.7e-7,
    3.9e-7, 5.3e-7); it takes fewer samples than RK4's 5 ms grid needs steps."""
    prep = prepare(case, scenario)
    tr = simulate(case, scenario, controller, prepared=prep, method="dopri5")
    assert tr.method == "dopri5" and tr.stable
    X = reference_run(case, prep, controller, controller_gains(case, controller), tr.v0, tr.t)
    assert np.abs(X[:, :case.n] - tr.delta).max() < 1e-6
    assert tr.t.size < simulate(case, scenario, controller, prepared=prep, method="rk4").t.size


def _auto_39_bus_error(scenario: str, controller: str):
    """(trajectory by `auto`, its largest delta error against Radau at rtol 1e-11, the case,
    the prepared scenario)."""
    from symdfl.data.load import load_case
    c = load_case("ieee39")
    prep = prepare(c, scenario)
    tr = simulate(c, scenario, controller, prepared=prep)
    X = reference_run(c, prep, controller, controller_gains(c, controller), tr.v0, tr.t,
                      rtol=1e-11, atol=1e-11)
    return tr, float(np.abs(X[:, :c.n] - tr.delta).max()), c, prep


def test_auto_with_avr_pss_on_the_39_bus_case_matches_reference():
    """`auto` runs AVR + PSS by Dormand-Prince: on the 39-bus L26-28@26 fault (10 s) within
    1e-6 rad of Radau at every sample (measured 3.1e-8 at dopri_tol 1e-9, 1.2e-7 at 1e-8,
    1.6e-6 at 1e-7; RK4, auto's choice before, 4.5e-8 here but 2.3e-6 on L2-3@3 in the
    survey), in fewer samples than RK4's steps (1111 against 4001 at 1e-10, 875 at 1e-9)."""
    tr, err, c, prep = _auto_39_bus_error("L26-28@26", "avr_pss")
    assert tr.method == "dopri5" and tr.stable and err < 1e-6
    assert tr.t.size < simulate(c, "L26-28@26", "avr_pss", prepared=prep, method="rk4").t.size / 3


def test_auto_with_the_plain_avr_on_the_39_bus_case_matches_reference():
    """`auto` runs the plain AVR by Dormand-Prince at dopri_tol = 1e-10: on the 39-bus L1-2@1
    fault, a stable 10 s run with E_f swinging between its limits, within 1e-6 rad of Radau
    at every sample (measured 7.6e-8; 1.1e-6 at 1e-9, the tolerance the default was raised
    from; RK4, auto's choice before, 3.5e-7)."""
    tr, err, _, _ = _auto_39_bus_error("L1-2@1", "avr")
    assert tr.method == "dopri5" and tr.stable and err < 1e-6


def test_cli_integrator_dopri5():
    """`symdfl simulate --integrator dopri5` runs it and says so."""
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "simulate", "--scenario", "case1",
                        "--controller", "paper", "--t-end", "1", "--integrator", "dopri5", "--json"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["integrator"] == "dopri5" and out["stable"]
