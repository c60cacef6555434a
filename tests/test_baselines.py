"""The LQR baseline: its steady state is the operating point; it is a real LQR."""

import numpy as np
import scipy.linalg as sla

from symdfl.control.lqr import local_linearization, lqr_gains
from symdfl.sim.simulate import simulate


def test_lqr_steady_state_is_the_power_flow_point(case):
    from symdfl.grid.stages import prepare
    tr = simulate(case, "case1", "lqr")
    op = prepare(case, "case1").op
    k = np.searchsorted(tr.t, 0.1)
    np.testing.assert_allclose(tr.delta[:k + 1], np.broadcast_to(op.delta0, (k + 1, 2)), atol=1e-12)
    np.testing.assert_allclose(tr.Ef[0], op.Ef0, atol=1e-12)
    assert tr.stable


def test_lqr_gain_solves_its_riccati_equation_and_stabilizes(case):
    K = lqr_gains(case)
    for i, (m, md) in enumerate(zip(case.machines, case.design.machines, strict=True)):
        Az, Bz, op = local_linearization(case, i)
        R = 1.0 / (m.Ef_max - op.Ef0[i]) ** 2
        P = sla.solve_continuous_are(Az, Bz.reshape(3, 1), np.diag(md.Q), np.array([[R]]))
        np.testing.assert_allclose(K[i], Bz @ P / R, rtol=1e-10)
        assert np.all(np.linalg.eigvals(Az - np.outer(Bz, K[i])).real < 0)
