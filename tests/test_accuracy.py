"""Generated-code simulation against an independent reference (numpy model + scipy Radau,
rtol 1e-10), on every built-in scenario with every controller: delta within 1e-6 rad over the
whole run (issue 6).

Measured on 2026-12-12 at the default step (10 ms; the robust design's stiff loop bounds it to
about 0.7 ms): worst 4.4e-7 rad. Plain fixed-step RK4 that straddles the excitation limiter's
switches was at 2.5e-5 rad even at 2 ms; the integrator now splits steps at the switches.
Since the robust design's runs use Rodas4 (``method="auto"``, its RK4 step would be 0.29 ms):
worst 2.0e-7 rad over the twelve scenarios (case1_single), measured the same day.  Since
2026-12-21 ``auto`` also runs the paper's gains and LQR by Rodas4 and AVR + PSS by
Dormand-Prince (simulate.AUTO_METHOD); this test checks those choices.
"""

import numpy as np
import pytest

from symdfl.sim.reference import reference_run
from symdfl.control.controllers import controller_gains
from symdfl.sim.simulate import simulate
from symdfl.grid.stages import prepare

TOL = 1e-6                 # rad, issue 6


def _scenarios():
    from symdfl.data.load import load_case
    return [s.name for s in load_case().scenarios]


@pytest.mark.parametrize("controller", ["none", "paper", "robust", "lqr", "avr", "avr_pss"])
@pytest.mark.parametrize("scenario", _scenarios())
def test_delta_matches_reference(case, scenario, controller):
    prep = prepare(case, scenario)
    tr = simulate(case, scenario, controller, prepared=prep)
    K = controller_gains(case, controller)
    X = reference_run(case, prep, controller, K, tr.v0, tr.t)
    err = np.abs(X[:, :case.n] - tr.delta).max()
    assert err < TOL, err
