"""The large-n formulation (issue 17): the machine-level closed loop built once for one machine
and mapped over n, and Rodas4's Jacobian assembled by the chain rule from one machine's
derivatives.  Both are checked against the direct forms (the n-vector loop and CasADi's
Jacobian of the whole loop) and, on a 13-machine case, the Rodas4 run against RK4."""

import casadi as ca
import numpy as np
import pytest

from symdfl.symbolic.closedloop import KINDS, Layout, closed_loop, closed_loop_jacobian, n_states


def _points(n, kind, rng):
    x = rng.uniform(0.5, 1.2, n_states(n, kind))
    p = rng.uniform(0.2, 2.0, Layout(n).size)
    return x, p, [np.full(n, 2.0), rng.integers(-1, 3, n).astype(float), np.zeros(n)]


@pytest.mark.parametrize("kind", KINDS)
def test_mapped_loop_is_the_loop(kind):
    """Every output at random points and limiter modes, to rounding (both are CasADi graphs of
    the same operations; the map changes only how they are laid out)."""
    rng = np.random.default_rng(3)
    n = 4
    a, b = closed_loop(n, kind), closed_loop(n, kind, mapped=True)
    for _ in range(3):
        x, p, modes = _points(n, kind, rng)
        for m in modes:
            for u, v in zip(a(x, p, m), b(x, p, m), strict=True):
                u, v = np.asarray(u), np.asarray(v)
                assert np.allclose(u, v, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(u).max()))


@pytest.mark.parametrize("kind", KINDS)
def test_chain_rule_jacobian_is_casadis(kind):
    """J by the chain rule against CasADi's Jacobian of the whole loop, at random points and in
    every limiter mode: relative 1e-12 (measured below 5e-16)."""
    rng = np.random.default_rng(5)
    n = 5
    f, jf = closed_loop(n, kind), closed_loop_jacobian(n, kind)
    x, p, m = ca.MX.sym("x", n_states(n, kind)), ca.MX.sym("p", Layout(n).size), ca.MX.sym("m", n)
    ref = ca.Function("ref", [x, p, m], [ca.jacobian(f(x, p, m)[0], x)])
    for _ in range(3):
        xv, pv, modes = _points(n, kind, rng)
        for mv in modes:
            A, B = np.asarray(ref(xv, pv, mv)), np.asarray(jf(xv, pv, mv))
            assert np.abs(A - B).max() <= 1e-12 * np.abs(A).max()


@pytest.mark.parametrize("kind", KINDS)
def test_network_solve_is_the_dense_solve(kind):
    """The Woodbury solve of W = c I - J through J's factors (symdfl.sim.netsolve) against
    numpy on the assembled J, at random points, limiter modes and shifts c from 1e1 to 1e5:
    residual |W z - b| <= 1e-9 |W| |z| (measured 1e-16 relative), and W z by the factors."""
    from symdfl.sim.netsolve import network_solver
    from symdfl.symbolic.closedloop import closed_loop_jacobian_factors
    rng = np.random.default_rng(7)
    n = 5
    nx = n_states(n, kind)
    x, p, m = ca.MX.sym("x", nx), ca.MX.sym("p", Layout(n).size), ca.MX.sym("m", n)
    c, b = ca.MX.sym("c"), ca.MX.sym("b", nx)
    solve, apply = network_solver(*closed_loop_jacobian_factors(n, kind)(x, p, m), c)
    F = ca.Function("F", [x, p, m, c, b], [solve(b), apply(b), closed_loop_jacobian(n, kind)(x, p, m)])
    for _ in range(2):
        xv, pv, modes = _points(n, kind, rng)
        for mv in modes:
            bv = rng.normal(0, 1, nx)
            for cv in (1e1, 1e3, 1e5):
                z, Wb, J = (np.asarray(v) for v in F(xv, pv, mv, cv, bv))
                W = cv * np.eye(nx) - J
                scale = np.abs(W).max() * np.abs(z).max()
                assert np.abs(W @ z.ravel() - bv).max() <= 1e-9 * scale
                assert np.abs(Wb.ravel() - W @ bv).max() <= 1e-12 * np.abs(W).max() * np.abs(bv).max()


def test_rodas4_above_the_sx_limit_agrees_with_rk4():
    """13 machines (one above options.sx_max_n: the mapped loop, the chain-rule Jacobian's
    factors, the network-structured solve):
    the robust design's 5 s fault run by Rodas4 within 2e-6 rad of RK4 at 10,000+ steps (RK4 at
    its stability-limited step is accurate to ~1e-8 here; measured 8.8e-7), and `auto` picks
    Rodas4."""
    from symdfl.control.robust import design_case, with_design_v
    from symdfl.data.synthetic import synthetic_case
    from symdfl.sim.simulate import simulate
    case = synthetic_case(13)
    probe = design_case(case, search=True)
    case = with_design_v(case, 0.95 * min(m.nearest["v"] for m in probe.machines if m.nearest))
    K = design_case(case, search=False).K
    ra = simulate(case, "fault_R0", "robust", K=K)
    rk = simulate(case, "fault_R0", "robust", K=K, method="rk4")
    # above rodas_max_n machines auto keeps RK4 unless RK4 would need too many steps
    from symdfl.options import SimOptions
    assert simulate(case, "fault_R0", "robust", K=K, t_end=0.2,
                    options=SimOptions(rodas_max_n=12)).method == "rk4"
    assert simulate(case, "fault_R0", "robust", K=K, t_end=0.2,
                    options=SimOptions(rodas_max_n=12, rk4_auto_max_steps=100)).method == "rodas4"
    assert ra.method == "rodas4" and ra.stable and rk.stable and ra.t.size * 10 < rk.t.size
    err = max(np.abs(np.interp(ra.t, rk.t, rk.delta[:, j]) - ra.delta[:, j]).max() for j in range(13))
    assert err < 2e-6, err
