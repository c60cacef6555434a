"""The limiter's kinks in both adaptive methods (Rodas4, Dormand-Prince): a step over a
switching function's crossing reaches at most H_KINK past it, whether the crossing was
predicted from the step before (:func:`symdfl.sim.adaptive._control`) or located by a rejected
attempt and its retry."""

import casadi as ca
import numpy as np
import pytest

from symdfl.sim import adaptive as AD
from symdfl.sim import dopri as D
from symdfl.sim import rosenbrock as R

METHODS = {"rodas4": R.rodas4_attempt, "dopri5": D.dopri5_attempt}


def _linear_attempt(method: str, A, sw_row):
    """One attempt of the method for x' = A x (outputs: x[0]; switching function sw_row . x)."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    f = ca.Function("lin", [x, p], [ca.mtimes(ca.DM(A), x), x[0], ca.dot(ca.DM(sw_row), x)])
    return METHODS[method](f)


def _crossing_run(att, x0, h0, t_end):
    """A roll-out from t = 0 with first step h0: (the accepted steps' starts, lengths, x1 at
    their starts and ends; the attempts rejected)."""
    S, Y = AD.roll(att, 400)(np.r_[x0, 0.0, h0, 0.0, 0.0, 0.0], 0.0, [t_end, 1e-6, 1e-6, 2.5, h0])
    S, Y = np.asarray(S), np.asarray(Y)
    ok = Y[-3] > 0.5
    return Y[-2, ok], Y[-1, ok], Y[0, ok], S[0, ok], int((~ok & (Y[-1] > 0)).sum())


def _assert_straddle(t0, h, x_start, x_end, rejected):
    """One accepted step over the computed x1's crossing of 0 (x1 = cos t, slope -1 there), and
    it ends at most H_KINK past that crossing (-x1 at its end), and within H_KINK + 1e-6 of
    the exact crossing pi/2 (the solution's own error at the tolerance 1e-6: 2.8e-7 s with
    Dormand-Prince, measured)."""
    over = (x_start > 0) & (x_end <= 0)
    assert over.sum() == 1
    assert -x_end[over][0] <= AD.H_KINK * 1.001
    assert abs((t0 + h)[over][0] - np.pi / 2) <= AD.H_KINK + 1e-6


ROTATION = np.array([[0.0, 1.0], [-1.0, 0.0]])      # x = (cos t, -sin t): x1 crosses 0 at pi/2


@pytest.mark.parametrize("method", METHODS)
def test_kink_is_straddled_by_at_most_h_kink(method):
    """The accepted step over the crossing of x1 = 0, predicted or retried, reaches at most
    H_KINK past it (the sign is tested at the last stage's point, accurate to the tolerance,
    so a step can end a hair past the crossing undetected)."""
    _assert_straddle(*_crossing_run(_linear_attempt(method, ROTATION, [1.0, 0.0]), [1.0, 0.0],
                                    0.1, 3.0))


@pytest.mark.parametrize("method", METHODS)
def test_a_step_across_a_kink_is_retried_to_it(method):
    """A first step over the crossing (no earlier step to predict it from) is rejected and
    retried: the accepted step over the crossing reaches at most H_KINK past it."""
    run = _crossing_run(_linear_attempt(method, ROTATION, [1.0, 0.0]), [1.0, 0.0], 2.0, 3.0)
    t0, h, rejected = run[0], run[1], run[4]
    assert rejected >= 1 and t0[0] == 0.0 and h[0] < 2.0
    _assert_straddle(*run)


@pytest.mark.parametrize("method", METHODS)
def test_a_predicted_crossing_needs_no_retry(method):
    """x1 = 1 - t (the switching function linear in t, so its extrapolation is exact): the
    step after the first ends PREDICT_PAST past the crossing at t = 1, and no attempt is
    rejected (it had been rejected and retried)."""
    A = np.array([[0.0, -1.0], [0.0, 0.0]])
    t0, h, _, _, rejected = _crossing_run(_linear_attempt(method, A, [1.0, 0.0]), [1.0, 1.0],
                                          0.1, 3.0)
    over = (t0 < 1.0) & (t0 + h > 1.0)
    assert rejected == 0 and over.sum() == 1
    assert abs((t0 + h)[over][0] - 1.0 - AD.PREDICT_PAST) < 1e-12
