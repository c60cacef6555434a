"""The ball-arithmetic interpreter of CasADi expressions and the certified terminal region
(the first part of issue 15: reachability is not implemented yet)."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

flint = pytest.importorskip("flint")

from symdfl.certification.interval import IntervalError, IntervalFunction, box, bounds  # noqa: E402
from symdfl.certification.terminal import (_equilibrium, check_level, final_loop,  # noqa: E402
                                           terminal_region)


def test_enclosures_contain_every_sampled_value(case):
    """The closed loop (plant with saturation, derived law, limiter) and its Jacobian over
    boxes of three sizes: 2000 sampled points each, every value inside the enclosure; a
    point box reproduces CasADi's float value."""
    loop, x0 = final_loop(case, "case1", "paper")
    rng = np.random.default_rng(0)
    for scale in (1.0, 0.1, 0.01):
        rad = scale * np.array([0.05, 0.05, 0.5, 0.5, 0.02, 0.02])
        f_lo, f_hi = bounds(loop.fI(box(x0, rad), loop.theta)[0])
        j_lo, j_hi = bounds(loop.J(box(x0, rad), loop.theta)[0])
        for _ in range(2000):
            xs = x0 + rad * rng.uniform(-1, 1, 6)
            v = np.asarray(loop.f(xs)).ravel()
            jv = np.asarray(loop.Jf(xs)).ravel(order="F")
            assert np.all(v >= f_lo) and np.all(v <= f_hi)
            assert np.all(jv >= j_lo) and np.all(jv <= j_hi)
    pt = loop.fI(box(x0, np.zeros(6)), loop.theta)[0]
    np.testing.assert_allclose([float(a.mid()) for a in pt], np.asarray(loop.f(x0)).ravel(),
                               rtol=0, atol=1e-13)


def test_piecewise_operations_are_enclosed_on_both_sides():
    x = ca.SX.sym("x")
    f = IntervalFunction(ca.Function("f", [x], [ca.if_else(x > 0, x + 10, -x), ca.fmax(x, 0),
                                                ca.fabs(x), x < 1]))
    lo, hi = bounds([v[0] for v in f([flint.arb(0, 1)])])      # x in [-1, 1]
    assert lo[0] <= -0.0 and hi[0] >= 11 and lo[1] <= 0 and hi[1] >= 1
    assert lo[2] <= 0 and hi[2] >= 1
    assert lo[3] <= 0 and hi[3] >= 1                              # undecided comparison
    assert [float(v[0].mid()) for v in f([flint.arb(3)])] == [13.0, 3.0, 3.0, 0.0]


def test_the_derivative_of_a_limiter_is_enclosed_across_its_kink():
    """CasADi writes d fmin/d x as a/(a + b) of two comparisons; across the kink the replay
    gives [0, 1] for it (not the NaN of a division by [0, 2]), so the Jacobian of the clipped
    law contains both one-sided slopes, 0 and 3; decided balls give the exact slope."""
    x = ca.SX.sym("x")
    clip = ca.fmin(ca.fmax(3 * x, -1), 2)
    f = IntervalFunction(ca.Function("f", [x], [ca.jacobian(clip, x)]))
    for kink in (2 / 3, -1 / 3):
        d = f([flint.arb(kink, 0.01)])[0][0]
        assert d.is_finite() and d.contains(0) and d.contains(3)
        lo, hi = bounds([d])
        assert lo[0] >= -1e-6 and hi[0] <= 3 + 1e-6       # arb keeps radii to 30 bits
    assert f([flint.arb(0, 0.1)])[0][0] == 3 and f([flint.arb(1, 0.1)])[0][0] == 0


def test_smoothness_verdict_names_the_balls_that_straddle_a_kink():
    """``evaluate`` says whether the expression is one smooth branch on the balls: False when
    a limiter, a comparison, fabs or floor may switch on them, True otherwise."""
    x = ca.SX.sym("x")
    f = IntervalFunction(ca.Function("f", [x], [ca.fmin(ca.fmax(3 * x, -1), 2)]))
    g = IntervalFunction(ca.Function("g", [x], [ca.if_else(x > 0.5, x, -x) + ca.fabs(x - 2)
                                                + ca.floor(x)]))
    assert f.evaluate([flint.arb(0.2, 0.01)])[1] and f.evaluate([flint.arb(5, 1)])[1]
    assert not f.evaluate([flint.arb(2 / 3, 0.01)])[1]
    assert g.evaluate([flint.arb(1.2, 0.1)])[1]
    for straddling in (0.5, 2.0, 1.0):                  # the comparison, fabs, floor
        assert not g.evaluate([flint.arb(straddling, 0.01)])[1]


def _replayed(F, *inputs):
    """The instruction list replayed one operation at a time (the tables of the interval
    module, the smoothness tests of ``evaluate``): the reference for the generated replay."""
    from symdfl.certification import interval as I
    args = [[v if isinstance(v, flint.arb) else flint.arb(v) for v in x] for x in inputs]
    out, w, smooth = [[flint.arb(0)] * n for n in F.n_out], [flint.arb(0)] * max(F.work, 1), True
    for op, i, o, const in F.program:
        if op == ca.OP_INPUT:
            w[o[0]] = args[i[0]][i[1]]
        elif op == ca.OP_OUTPUT:
            out[o[0]][o[1]] = w[i[0]]
        elif op == ca.OP_CONST:
            w[o[0]] = flint.arb(const)
        elif op in I._UNARY:
            smooth &= not (op in I._KINKED_UNARY and I._at_kink(op, w[i[0]]))
            w[o[0]] = I._UNARY[op](w[i[0]])
        else:
            a, b = w[i[0]], w[i[1]]
            smooth &= not (op in (ca.OP_FMIN, ca.OP_FMAX) and a.overlaps(b) or
                           op == ca.OP_IF_ELSE_ZERO and not (a == 0 or not a.contains(0)))
            w[o[0]] = I._BINARY[op](a, b)
            smooth &= not (op in I._COMPARISONS and not w[o[0]].is_exact())
    return out, smooth


def test_generated_replay_equals_the_instruction_loop(case):
    """IntervalFunction runs its program as one generated Python function: the same balls
    (midpoints and radii, exactly) and the same smoothness verdict as the operations replayed
    one by one, for the closed loop and its Jacobian on point, small and limiter-straddling
    boxes."""
    loop, x0 = final_loop(case, "case1", "paper")
    verdicts = set()
    for F in (loop.fI, loop.J):
        for rad in (0.0, 1e-6, 0.05):
            X = box(x0, rad * np.ones(6))
            got, smooth = F.evaluate(X, loop.theta)
            ref, ref_smooth = _replayed(F, X, loop.theta)
            assert smooth == ref_smooth
            verdicts.add(smooth)
            for g, r in zip(got, ref, strict=True):
                assert [(v.mid(), v.rad()) for v in g] == [(v.mid(), v.rad()) for v in r]
    assert verdicts == {True, False}
    x = ca.SX.sym("x")
    for e in (x < 1, ca.if_else(x > 1, x, -x), ca.fmax(x, 1), ca.fabs(x - 1), ca.floor(x),
              ca.SX.binary(ca.OP_IF_ELSE_ZERO, x - 1, x)):
        F = IntervalFunction(ca.Function("k", [x], [e]))
        for X in ([flint.arb(1, 0.1)], [flint.arb(2.5, 0.1)]):        # straddling, not
            got, ref = F.evaluate(X), _replayed(F, X)
            assert got[1] == ref[1] and got[1] == (X[0].mid() == 2.5)
            assert (got[0][0][0].mid(), got[0][0][0].rad()) == (ref[0][0][0].mid(), ref[0][0][0].rad())


def test_an_operation_it_cannot_enclose_is_an_error():
    x = ca.SX.sym("x")
    with pytest.raises(IntervalError, match="OP_ERF"):
        IntervalFunction(ca.Function("g", [x], [ca.erf(x)]))


@pytest.fixture(scope="module")
def region(case):
    return terminal_region(case, "case1", "paper")


def test_terminal_region_is_certified_and_sound(case, region):
    """Case 1, printed gains, reclosed network: a level is certified, and the ball around x*
    where the proof says nothing (eps, 1.8e-9) is 1e-5 of the region's shortest semi-axis or
    less (3e-3); on 2000 points of its boundary V decreases (float evaluation), and
    trajectories started there stay inside and approach x*."""
    r = region
    assert r.c > 0 and r.structure == "full"
    assert r.eps < 1e-5 * np.sqrt(r.c / np.linalg.eigvalsh(r.P).max())
    loop, _ = final_loop(case, "case1", "paper")
    L = np.linalg.cholesky(np.linalg.inv(r.P))
    rng = np.random.default_rng(1)
    for _ in range(2000):
        d = rng.normal(size=6)
        d /= np.linalg.norm(d)
        xt = np.sqrt(r.c) * L @ d                              # xt' P xt = c
        assert abs(xt @ r.P @ xt - r.c) < 1e-9 * r.c
        f = np.asarray(loop.f(r.x_star + xt)).ravel()
        assert 2 * xt @ r.P @ f < 0
    for _ in range(5):
        d = rng.normal(size=6)
        x_init = r.x_star + np.sqrt(r.c) * L @ (d / np.linalg.norm(d))
        sol = solve_ivp(lambda t, x: np.asarray(loop.f(x)).ravel(), (0, 3), x_init,
                        rtol=1e-11, atol=1e-13, t_eval=np.linspace(0, 3, 301))
        V = np.einsum("it,ij,jt->t", sol.y - r.x_star[:, None], r.P, sol.y - r.x_star[:, None])
        assert np.all(np.diff(V) <= 1e-12 * r.c) and V[-1] < 0.01 * r.c


def test_a_wrong_P_is_not_certified(case, region):
    """The proof does not trust P: an indefinite or perturbed P fails at the same level."""
    loop, x0 = final_loop(case, "case1", "paper")
    xs = _equilibrium(loop, x0)
    ok, _, _, mu = check_level(loop, xs, region.P, region.c, region.q)
    assert ok and mu == pytest.approx(region.mu)
    bad = region.P.copy()
    bad[0, 0] = -bad[0, 0]
    assert check_level(loop, xs, bad, region.c, region.q)[1] == "P is not proved positive definite"
    bad = region.P.copy()
    bad[2, 4] += 0.5 * abs(bad).max()
    bad[4, 2] = bad[2, 4]
    assert not check_level(loop, xs, bad, region.c, region.q)[0]
    assert not check_level(loop, xs, region.P, region.c, 1.01 * region.q / 0.999)[0]
    assert not check_level(loop, xs, region.P, 1.5 * region.c, region.q)[0]


def test_a_level_where_V_grows_somewhere_is_not_certified(case, region):
    """Soundness from the other side: find by float sampling a level of the same P where V̇ > 0
    somewhere on {V = c} (E_f reaches its ceiling there, the remainder wins); check_level must
    refuse it, and every level it accepts has V̇ < 0 on 2000 sampled boundary points."""
    loop, x0 = final_loop(case, "case1", "paper")
    xs = _equilibrium(loop, x0)
    L = np.linalg.cholesky(np.linalg.inv(region.P))
    rng = np.random.default_rng(2)
    Z = rng.normal(size=(2000, 6))
    Z /= np.linalg.norm(Z, axis=1)[:, None]

    def grows(c):
        X = xs[:, None] + np.sqrt(c) * (L @ Z.T)
        F = np.asarray(loop.f.map(X.shape[1])(X)).reshape(6, -1)
        return np.any(np.einsum("ik,ij,jk->k", X - xs[:, None], region.P, F) > 0)
    bad = next(c for c in region.c * np.logspace(0, 4, 17) if grows(c))
    assert not check_level(loop, xs, region.P, bad, region.q)[0]
    for c in region.c * np.array([1e-3, 0.1, 1.0]):
        assert check_level(loop, xs, region.P, c, region.q)[0] and not grows(c)


def test_block_diagonal_P_is_one_block_per_machine(case):
    r = terminal_region(case, "case1", "paper", structure="block-diagonal")
    n = case.n
    for i in range(n):
        for j in range(n):
            if i != j:
                assert np.all(r.P[np.ix_([i, n + i, 2 * n + i], [j, n + j, 2 * n + j])] == 0)
    assert r.c > 0


def test_robust_region_holds_for_every_plant_in_the_Td0_box(case):
    """e = 0.1 (every machine's T'd0 in [0.9, 1.1] x nominal): a level is certified, and for
    plants built independently (``closed_loop_parameters(Td0_scale=...)``, not the region's own
    parametrization) at the corners and inside the box, the equilibrium is the same and V
    decreases on 1000 sampled boundary points each."""
    import casadi as ca
    from symdfl.control.controllers import closed_loop_parameters
    from symdfl.grid.stages import prepare
    from symdfl.symbolic.closedloop import Layout, closed_loop
    r = terminal_region(case, "case1", "paper", Td0_uncertainty=0.1)
    assert r.c > 0 and r.Td0_uncertainty == 0.1
    prep = prepare(case, "case1")
    _, nominal, _, v0 = closed_loop_parameters(case, prep.op, prep.stages[0], "paper")
    L = np.linalg.cholesky(np.linalg.inv(r.P))
    rng = np.random.default_rng(3)
    rhs = closed_loop(case.n, "dfl").expand()
    for th in ([0.9, 0.9], [1.1, 0.9], [0.9, 1.1], [1.1, 1.1], [1.03, 0.95]):
        _, common, _, _ = closed_loop_parameters(case, prep.op, prep.stages[0], "paper",
                                                 Td0_scale=np.array(th))
        common["mach_law"] = nominal["mach_law"]            # the law keeps the nominal T'd0
        p = Layout(case.n).pack(G=prep.stages[-1].G, B=prep.stages[-1].B, v0=v0, **common)
        x = ca.SX.sym("x", 6)
        f = ca.Function("f", [x], [rhs(x, p, ca.DM.ones(2) * 2)[0]])
        assert np.abs(np.asarray(f(r.x_star))).max() < 1e-9
        Z = rng.normal(size=(1000, 6))
        X = r.x_star[:, None] + np.sqrt(r.c) * (L @ (Z / np.linalg.norm(Z, axis=1)[:, None]).T)
        F = np.asarray(f.map(1000)(X))
        assert np.all(np.einsum("ik,ij,jk->k", X - r.x_star[:, None], r.P, F) < 0)


def test_terminal_region_refuses_bad_arguments(case):
    from symdfl.errors import DataError
    with pytest.raises(DataError, match="structure: 'full' or 'block-diagonal', got 'diag'"):
        terminal_region(case, "case1", "paper", structure="diag")
    with pytest.raises(DataError, match="terminal region is certified for the DFL controllers"):
        terminal_region(case, "case1", "avr")
    with pytest.raises(DataError, match="no scenario named 'nope'"):
        terminal_region(case, "nope", "paper")
    with pytest.raises(DataError, match=r"Td0_uncertainty: a fraction in \[0, 1\), got 1.5"):
        terminal_region(case, "case1", "paper", Td0_uncertainty=1.5)


def test_terminal_regions_from_several_threads_agree(case, region):
    """Four threads certify the same region at once (CasADi builds under the build lock, the
    ball arithmetic has no shared state): every result equals the single-threaded one."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(4) as ex:
        got = list(ex.map(lambda _: terminal_region(case, "case1", "paper"), range(4)))
    for r in got:
        assert r.c == region.c and np.array_equal(r.P, region.P) and r.mu == region.mu
