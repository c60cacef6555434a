"""Generated-code RK4 against an independent reference (numpy model + scipy Radau, rtol 1e-10).

Measured on 2026-12-12 at h = 2 ms: without control (smooth right-hand side) the delta error is
below 7e-9 rad on every built-in scenario; with the DFL law and the printed gains it is
1.2e-7 .. 2.5e-5 rad, all of it from the excitation limiter's kinks (fixed steps straddle the
switching instants). Issue 6 asks for 1e-6 rad: NOT met yet for the limited runs; the bounds
below pin today's accuracy so that it cannot silently get worse.
"""

import numpy as np
import pytest

from symdfl.reference import reference_run
from symdfl.simulate import simulate
from symdfl.stages import prepare

SMOOTH_TOL = 1e-8          # rad; RK4 at 2 ms on the smooth (no limiter active) runs
LIMITED_TOL = 5e-5         # rad; 2x the worst measured error with the limiter active


def _scenarios():
    from symdfl.case import load_case
    return [s.name for s in load_case().scenarios]


@pytest.mark.parametrize("controller", ["none", "paper"])
@pytest.mark.parametrize("scenario", _scenarios())
def test_delta_matches_reference(case, scenario, controller):
    prep = prepare(case, scenario)
    tr = simulate(case, scenario, controller, prepared=prep)
    K = np.array(case.paper_gains) if controller == "paper" else np.zeros((case.n, 3))
    X = reference_run(case, prep, controller, K, tr.v0, tr.t)
    err = np.abs(X[:, :case.n] - tr.delta).max()
    assert err < (SMOOTH_TOL if controller == "none" else LIMITED_TOL), err
