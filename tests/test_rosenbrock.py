"""The compiled Rodas4 integrator (symdfl.rosenbrock): its order, its unpivoted LU and the
guard on it, its kink rule, its failure report, and the closed-loop runs against the
independent numpy + Radau reference."""

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from symdfl.sim import adaptive as AD
from symdfl.sim import samples as SM
from symdfl.sim import rosenbrock as R
from symdfl.errors import SolverError
from symdfl.sim.reference import reference_run
from symdfl.control.controllers import controller_gains
from symdfl.options import DEFAULT_OPTIONS, SimOptions
from symdfl.sim.simulate import simulate

RODAS_TOL = DEFAULT_OPTIONS.rodas_tol
from symdfl.grid.stages import prepare


def _linear_attempt(A: np.ndarray, sw_row=None):
    """An attempt for x' = A x (outputs: x[0]; switching function: sw_row . x, or none)."""
    nx = A.shape[0]
    x, p = ca.SX.sym("x", nx), ca.SX.sym("p", 1)
    xdot = ca.mtimes(ca.DM(A), x)
    sw = ca.dot(ca.DM(sw_row), x) if sw_row is not None else ca.SX(1)
    return R.rodas4_attempt(ca.Function("lin", [x, p], [xdot, x[0], sw]))


def _one_step(att, x0, h):
    s = np.r_[x0, 0.0, h, 0.0, 0.0, 0.0]
    S, Y = att(s, 0.0, [h, 1e3, 1e3, 1.0, h])        # loose tolerance: always accepted
    assert float(Y[-3]) == 1.0
    return np.asarray(S).ravel()[:x0.size]


def test_local_error_is_fifth_order():
    """Order 4: the one-step error against expm on a damped oscillator falls like h^5
    (log2 ratio 5 per halving)."""
    A = np.array([[-0.5, 3.0], [-3.0, -0.5]])
    att = _linear_attempt(A)
    x0 = np.array([1.0, 0.5])
    errs = [np.abs(_one_step(att, x0, h) - expm(A * h) @ x0).max() for h in (0.2, 0.1, 0.05)]
    slopes = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((slopes > 4.6) & (slopes < 5.4)), (errs, slopes)


def test_stability_function_is_l_stable():
    """R(z) = one step on x' = lambda x from 1 with z = h lambda: |R| <= 1 on the imaginary
    axis and the negative real axis (A-stability samples), and R(z) -> 0 as z -> -inf."""
    def R_of(lam, h=1.0):
        att = _linear_attempt(np.array([[lam]]))
        return _one_step(att, np.array([1.0]), h)[0]
    for z in (-0.5, -5.0, -50.0, -500.0):
        assert abs(R_of(z)) <= 1.0
    assert abs(R_of(-1e9)) < 1e-6
    # the imaginary axis: a harmonic oscillator's one-step amplification
    for y in (0.5, 2.0, 10.0, 100.0):
        att = _linear_attempt(np.array([[0.0, y], [-y, 0.0]]))
        assert np.linalg.norm(_one_step(att, np.array([1.0, 0.0]), 1.0)) <= 1.0 + 1e-12


def test_qr_variant_takes_the_same_step():
    """lu="qr" (CasADi's sparse QR, used above 12 machines) and the SX LU give the same step."""
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 1)
    xdot = ca.vertcat(x[1], -ca.sin(x[0]) - 0.1 * x[1] + x[2], -50 * (x[2] - 0.1 * x[0] ** 2))
    f = ca.Function("pend", [x, p], [xdot, x[0], ca.SX(1)])
    s0 = np.r_[0.5, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0, 0.0]
    a = [np.asarray(v) for v in R.rodas4_attempt(f)(s0, 0.0, [1.0, 1e-6, 1e-6, 1.0, 0.05])]
    b = [np.asarray(v) for v in R.rodas4_attempt(f, lu="qr")(s0, 0.0, [1.0, 1e-6, 1e-6, 1.0, 0.05])]
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="lu: 'sx', 'qr', 'network' or 'sparse'"):
        R.rodas4_attempt(f, lu="lapack")


def test_lu_matches_numpy_solve(rng):
    nx = 12
    sp = ca.Sparsity.diag(nx) + ca.DM(rng.random((nx, nx)) < 0.3).sparsity()
    factor, solve = R.lu_functions(sp, "t")
    W = ca.DM(sp, 1.0)
    Wn = np.array(ca.densify(W))
    Wn[Wn != 0] = rng.normal(0, 1, int((Wn != 0).sum()))
    Wn += np.diag(np.full(nx, 8.0))
    b = rng.normal(0, 1, nx)
    x = np.asarray(solve(factor(ca.sparsify(ca.DM(Wn) * ca.DM(sp, 1.0))), b)).ravel()
    np.testing.assert_allclose(Wn @ x, b, atol=1e-12)


def test_zero_pivot_is_rejected_and_recovered():
    """W = I/(h gamma) - J with a zero leading pivot at the first step (h = 1 s): the step is
    rejected (the unpivoted LU divides by zero), shortened, and the run still matches expm."""
    J = np.array([[1.0 / R.GAMMA, 1.0], [1.0, -3.0]])
    att = _linear_attempt(J)
    x0 = np.array([1.0, -1.0])
    s, c = np.r_[x0, 0.0, 1.0, 0.0, 0.0, 0.0], [1.5, 1e-8, 1e-8, 1.0, 1.0]
    S, Y = att(s, 0.0, c)
    assert float(Y[-3]) == 0.0                       # the first attempt is rejected
    S, Y = AD.roll(att, 1000)(s, 0.0, c)
    S = np.asarray(S)
    assert S[2, -1] == 1.5
    np.testing.assert_allclose(S[:2, -1], expm(J * 1.5) @ x0, rtol=1e-6)


@pytest.mark.parametrize("stages", [1, 4])
def test_collapsing_step_is_reported(stages):
    """A right-hand side that turns NaN (every later step fails) ends in a SolverError naming
    the time, not in a silent stop or a NaN trajectory.  x2' = -1 + sqrt(x2 - 0.5) from
    x2 = 1 reaches 0.5 at t = 2 (ln(1 / (1 - u)) - u), u = sqrt(0.5): 1.04168 s.  Also with
    the roll-out carrying four stages (a step collapsed below 1e-13 s once ran on to t_end,
    "stable", when the end of a stage was taken from h instead of the remainder)."""
    from symdfl.sim.integrators import AdaptiveIntegrator
    from symdfl.sim.runs import run_adaptive
    from symdfl.symbolic.codegen import Compiled
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 1)
    xdot = ca.vertcat(0, 0, -1 + ca.sqrt(x[2] - 0.5))             # NaN once x2 < 0.5
    f = ca.Function("nanf", [x, p], [xdot, x[0], ca.SX(1)])
    roll = AD.roll(R.rodas4_attempt(f, stages=stages), 64)
    integ = AdaptiveIntegrator(Compiled(roll, "vm", None, False, 0.0, 0),
                            Compiled(f, "vm", None, False, 0.0, 0))
    with pytest.raises(SolverError, match=r"Rodas4: step size .* at t = 1\.04\d+ s \(stage 1 of 1\)"):
        run_adaptive(integ, np.array([0.0, 0.0, 1.0]), [0.0, 2.0], [np.zeros(1)], 1,
                    np.array([1.0, 0.0]), DEFAULT_OPTIONS)
    u = np.sqrt(0.5)
    assert 2 * (np.log(1 / (1 - u)) - u) == pytest.approx(1.04168, abs=1e-5)


@pytest.mark.parametrize("controller", ["robust", "none", "avr_pss"])
@pytest.mark.parametrize("scenario", ["case1", "case3_l005", "case4"])
def test_builtin_runs_match_reference(case, scenario, controller):
    """Rodas4 (forced) on the paper's example against Radau rtol 1e-10: delta within 1e-6 rad,
    the bound the RK4 runs meet (measured 2e-8 to 1.6e-7 at RODAS_TOL = 1e-7)."""
    prep = prepare(case, scenario)
    tr = simulate(case, scenario, controller, prepared=prep, method="rodas4")
    assert tr.method == "rodas4"
    X = reference_run(case, prep, controller, controller_gains(case, controller), tr.v0, tr.t)
    assert np.abs(X[:, :case.n] - tr.delta).max() < 1e-6


def test_auto_picks_the_measured_method_per_controller(case):
    """auto, up to sx_max_n machines: Rodas4 with the DFL laws and LQR, Dormand-Prince with
    the conventional exciters (simulate.AUTO_METHOD, measured by benchmarks/bench_auto.py), RK4
    with constant E_f; above, Rodas4 only where RK4 is stiff (tests/test_mapped.py)."""
    from symdfl.data.load import load_case
    from symdfl.sim.simulate import AUTO_METHOD
    assert AUTO_METHOD == {"dfl": "rodas4", "lin": "rodas4", "avr": "dopri5", "pss": "dopri5"}
    picks = {c: simulate(case, "case1", c, t_end=0.3).method for c in
             ("robust", "paper", "lqr", "avr_pss", "avr", "none")}
    assert picks == {"robust": "rodas4", "paper": "rodas4", "lqr": "rodas4", "avr_pss": "dopri5",
                     "avr": "dopri5", "none": "rk4"}
    c39 = load_case("ieee39")
    assert simulate(c39, "L16-17@16", "robust", t_end=0.3).method == "rodas4"  # 79 us
    assert simulate(c39, "L16-17@16", "avr_pss", t_end=0.3).method == "dopri5"
    assert simulate(c39, "L16-17@16", "avr", t_end=0.3).method == "dopri5"
    assert simulate(c39, "L16-17@16", "none", t_end=0.3).method == "rk4"


def test_rodas4_and_rk4_agree_on_the_39_bus_run():
    """The two compiled integrators on the 39-bus robust run (2 s): RK4 at 79 us steps
    (error 2e-8 against Radau), linearly interpolated (error < 1e-7 at that spacing), and
    Rodas4 agree within 10 x RODAS_TOL rad at Rodas4's samples."""
    from symdfl.data.load import load_case
    c = load_case("ieee39")
    prep = prepare(c, "L16-17@16")
    a = simulate(c, "L16-17@16", "robust", prepared=prep, method="rodas4", t_end=2.0)
    b = simulate(c, "L16-17@16", "robust", prepared=prep, method="rk4", t_end=2.0)
    assert a.t.size < b.t.size / 50
    err = max(np.abs(np.interp(a.t, b.t, b.delta[:, i]) - a.delta[:, i]).max() for i in range(c.n))
    assert err < 10 * RODAS_TOL, err


def test_kink_retry_makes_progress():
    """Regression: in this CCT trial (39-bus, L4-5@5, fault 0.1561 s) a retry after a kink had
    the same length as the rejected step and was rejected again, forever, at t = 0.8629 s.
    Retries now end short of the crossing; the run ends (it loses synchronism) in about 500
    attempts."""
    from symdfl.data.load import load_case
    from symdfl.analysis.cct import with_duration
    c = load_case("ieee39")
    sc = with_duration(c.scenario("L4-5@5"), 0.2561181640625 - 0.1)
    assert sc.fault.t_open == 0.2561181640625
    tr = simulate(c, sc.name, "robust", prepared=prepare(c, sc))    # raised SolverError before
    assert tr.method == "rodas4" and not tr.stable


def test_attempt_cap_is_reported(case, monkeypatch):
    """At rtol 1e-10 the run needs more than one roll-out's attempts: a limit of one stops it
    after the first, at a time inside the run."""
    opts = SimOptions(rodas_max_attempts=DEFAULT_OPTIONS.rodas_roll, rodas_tol=1e-10)
    with pytest.raises(SolverError, match=r"Rodas4: no end after 256 step attempts \(the limit is "
                                          r"256\), at t = [0-4]\.\d+ s"):
        simulate(case, "case1", "robust", method="rodas4", options=opts)


def test_hermite_fill_is_exact_for_cubics():
    """The added samples lie on the cubic Hermite interpolant: exact for a cubic, times
    ordered, spacing at most dt_out, the original points kept and marked."""
    t = np.array([0.0, 0.01, 0.1, 0.13, 0.5])
    x = lambda t: 1 + t - 2 * t ** 2 + 3 * t ** 3           # noqa: E731
    dx = lambda t: 1 - 4 * t + 9 * t ** 2                    # noqa: E731
    tt, X, Y, real = SM.hermite_fill(t, x(t)[None], dx(t)[None], (2 * t)[None], 0.02)
    assert np.all(np.diff(tt) > 0) and np.diff(tt).max() <= 0.02 + 1e-15
    np.testing.assert_allclose(X[0], x(tt), atol=1e-14)
    np.testing.assert_allclose(Y[0], 2 * tt, atol=1e-14)
    np.testing.assert_array_equal(tt[real], t)


def _sliding_roll(guard: bool):
    """x' = -1 for x > 0, +1 otherwise (from x = 0.1 it reaches 0 at t = 0.1 and stays there:
    the right-hand side jumps at 0), with a "guard" flag |x| < 1e-3 as y_x's last entry."""
    x, p = ca.SX.sym("x", 1), ca.SX.sym("p", 1)
    y = ca.vertcat(x[0], ca.fabs(x[0]) < 1e-3)
    f = ca.Function("slide", [x, p], [ca.if_else(x[0] > 0, -1.0, 1.0), y, ca.SX(1)])
    return AD.roll(R.rodas4_attempt(f, guard=guard), 500)


@pytest.mark.parametrize("guard", [True, False])
def test_a_jump_where_the_guard_acts_is_stepped_over(guard):
    """Where the law's singularity guard acts its divisor's sign flips E_f between its limits:
    the right-hand side jumps, no step passes the error test, and a run crawled (a 118-bus
    case: 1,000,000 attempts for 1.03 s, then refused).  There steps of H_GUARD are taken as
    a fixed-step method takes them: on x' = -sign(x) the run reaches t = 1 in under 20,000
    attempts and stays within 2 H_GUARD of the solution x = 0; without the guard flag it is
    still at t ~ 0.1005 after 40,000."""
    roll = _sliding_roll(guard)
    s, n, late = np.r_[0.1, 0.0, 1e-3, 0.0, 0.0, 0.0], 0, []
    while s[1] < 1.0 and n < 40_000:
        S, Y = (np.asarray(v) for v in roll(s, 0.0, [1.0, 1e-7, 1e-7, 0.05, 1e-3]))
        s, n = S[:, -1], n + 500
        ok = (Y[-3] > 0.5) & (Y[-2] > 0.12)
        late.append(S[0, ok])
    late = np.concatenate(late)
    if guard:
        assert s[1] == 1.0 and n <= 20_000
        assert late.size and np.abs(late).max() <= 2 * AD.H_GUARD
    else:
        assert s[1] < 0.11 and not late.size


def test_thinned_samples_where_the_guard_acts():
    """accepted_rows with thin: of the short accepted steps that start where the guard acts only
    the first in each `thin` of time and each stage's first are kept (a rejected attempt and
    the steps outside the band all); guard_steps counts them all."""
    nx, t = 1, np.r_[0.0, 1e-4, 2e-4, 1.05e-3, 1.1e-3, 1.2e-3, 1.3e-3, 2.5e-3]
    g = np.r_[1, 1, 1, 1, 1, 0, 1, 1.0]            # guard flag at each attempt's start
    k = np.r_[0, 0, 0, 0, 1, 1, 1, 1.0]            # stage
    acc = np.r_[1, 1, 1, 1, 1, 1, 0, 1.0]          # the seventh attempt rejected
    h = np.r_[1e-4, 1e-4, 8.5e-4, 5e-5, 1e-4, 1e-4, 1e-4, 1e-4]
    Y = np.vstack([t * 10, g, t * 0, k, acc, t, h])  # y_x = [x, guard]; xdot; k; ok; t; h
    S = np.vstack([t, t, h, 0 * t, 0 * t, k])
    rows = SM.accepted_rows(S, Y, np.zeros(6), nx, 0, 0.0, thin=1e-3)
    # kept: 0 (first), 1.05e-3 (a new ms), 1.1e-3 (stage 1 starts), 1.2e-3 (no guard), 2.5e-3
    np.testing.assert_array_equal(rows[0], [0.0, 1.05e-3, 1.1e-3, 1.2e-3, 2.5e-3])
    assert SM.guard_steps(Y, nx) == 6
    full = SM.accepted_rows(S, Y, np.zeros(6), nx, 0, 0.0)
    assert full[0].size == 7
