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


def _other_runs():
    """Every scenario of the other small built-in cases (WSCC 9-bus, Kundur's two areas) with
    every controller the case has gains for."""
    from symdfl.control.controllers import CONTROLLERS
    from symdfl.data.load import load_case
    from symdfl.errors import SymdflError
    runs = []
    for name in ("wscc9", "kundur"):
        c = load_case(name)
        for ctl in CONTROLLERS:
            try:
                controller_gains(c, ctl)
            except SymdflError:
                continue
            runs += [(name, s.name, ctl) for s in c.scenarios]
    return runs


@pytest.mark.parametrize("name,scenario,controller", _other_runs())
def test_other_small_cases_match_reference(name, scenario, controller):
    """The same bound on the WSCC 9-bus and Kundur cases (auto's choice per controller;
    measured 2026-12-21: worst 5.1e-7 rad, WSCC 9 uncontrolled by RK4; the plain AVR by
    Dormand-Prince 2.4e-8, by RK4 before 6.6e-7; RK4 forced with LQR there had 1.3e-5,
    benchmarks/bench_auto.py)."""
    from symdfl.data.load import load_case
    c = load_case(name)
    prep = prepare(c, scenario)
    tr = simulate(c, scenario, controller, prepared=prep)
    X = reference_run(c, prep, controller, controller_gains(c, controller), tr.v0, tr.t)
    k = min(len(X), tr.t.size)
    assert np.abs(X[:k, :c.n] - tr.delta[:k]).max() < TOL
