"""The block LU of the bus network's matrix (symdfl.sim.blocklu), Rodas4's sparse solve above
12 machines (issue 17): against numpy, its fill on a tree, a singular matrix, and the QR it
replaces where there is no C compiler."""

import casadi as ca
import numpy as np
import pytest

import symdfl
from symdfl.data.synthetic import synthetic_case
from symdfl.grid.busnetwork import bus_networks, sparse_values
from symdfl.grid.stages import prepare
from symdfl.sim import blocklu
from symdfl.sim.netsolve import matrix_pattern, sparse_kernel
from symdfl.symbolic import codegen
from symdfl.symbolic.closedloop import Layout, n_states


def _pattern(case):
    sc = case.scenarios[-1]
    return bus_networks(case, sc, prepare(case, sc).op.V,
                        case.operating_point(sc.operating_point).line_x).pattern


@pytest.mark.parametrize("source", ["ieee39", 100])
def test_block_lu_solves_as_numpy(source):
    """factor, then solve against numpy.linalg.solve, on random diagonally dominant values of
    H's pattern (the 39-bus case: 10 machines, 39 buses; the synthetic ring of 100 machines):
    relative 1e-12 (measured below 2e-15), two right-hand sides with one factorization."""
    case = symdfl.load_case(source) if isinstance(source, str) else synthetic_case(source)
    pattern = _pattern(case)
    kernel = sparse_kernel(pattern)
    assert kernel is not None and kernel.buses == pattern[0]
    sp = matrix_pattern(pattern)
    r, c = (np.asarray(v) for v in sp.get_triplet())
    rng = np.random.default_rng(5)
    vals = rng.standard_normal(sp.nnz()) + 8.0 * (r == c)
    H = np.zeros((2 * kernel.buses,) * 2)
    H[r, c] = vals
    lu = kernel.factor(ca.DM(vals))
    for _ in range(2):
        b = rng.standard_normal(2 * kernel.buses)
        x = np.asarray(kernel.solve(lu, ca.DM(b))).ravel()
        ref = np.linalg.solve(H, b)
        assert np.abs(x - ref).max() <= 1e-12 * np.abs(ref).max()


def test_a_tree_has_no_fill():
    """On a tree (a path of buses) the minimum-degree order eliminates leaves: each pivot has
    one later neighbour, so no block is added to the pattern and there are m - 1 updates."""
    m = 7
    order, later = blocklu.elimination(m, [(i, i + 1) for i in range(m - 1)])
    assert sorted(order) == list(range(m))
    assert [len(nk) for nk in later] == [1] * (m - 1) + [0]
    cells = sorted({(i + di, j + dj) for i in range(m) for j in (i - 1, i, i + 1) if 0 <= j < m
                    for di in (0, m) for dj in (0, m)}, key=lambda rc: (rc[1], rc[0]))
    sp = ca.Sparsity.triplet(2 * m, 2 * m, [a for a, _ in cells], [b for _, b in cells])
    plan = blocklu.plan(m, sp)
    assert plan["slots"] == m + 2 * (m - 1) and len(plan["upd"]) == m - 1


def test_a_singular_matrix_gives_nan_not_a_number_that_looks_right():
    """An all-zero matrix (every block's determinant 0): the solve gives NaN, which the Rodas4
    attempt's residual test counts as bad (the step is rejected), never a finite wrong answer."""
    kernel = sparse_kernel(_pattern(symdfl.load_case("ieee39")))
    lu = kernel.factor(ca.DM.zeros(kernel.factor.size1_in(0)))
    x = np.asarray(kernel.solve(lu, ca.DM.ones(2 * kernel.buses))).ravel()
    assert not np.isfinite(x).any()


def test_without_a_compiler_the_solve_is_casadis_qr(monkeypatch):
    """No C compiler: no kernel, and the sparse solve is CasADi's QR at each stage, with the
    same result as the kernel's to 1e-12 (relative) at random states, every stage of the
    39-bus case."""
    from tests.test_busnetwork import _solvers
    case = symdfl.load_case("ieee39")
    F, prep, net = _solvers(case, "dfl")
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    assert sparse_kernel(net.pattern) is None
    F_qr, _, _ = _solvers(case, "dfl")
    monkeypatch.undo()
    calls = lambda G: " ".join(str(G.instruction_MX(k)) for k in range(G.n_instructions()))  # noqa: E731
    assert "symdfl_blu" in calls(F) and "symdfl_blu" not in calls(F_qr)
    rng = np.random.default_rng(2)
    n, nx = case.n, n_states(case.n, "dfl")
    for k in range(len(prep.stages)):
        pv = rng.uniform(0.2, 2.0, Layout(n).size)
        xv, bv = rng.uniform(0.5, 1.2, nx), rng.normal(0, 1, nx)
        args = (xv, pv, np.full(n, 2.0), 1e3, bv, sparse_values(net, k))
        z, z_qr = (np.asarray(G(*args)[0]).ravel() for G in (F, F_qr))
        assert np.abs(z - z_qr).max() <= 1e-12 * np.abs(z_qr).max()


def test_sparse_runs_from_four_threads_equal_serial_ones():
    """The block LU's C functions keep no state between calls (their work is in the caller's
    buffers): four threads running the 39-bus case through the sparse solve (sx_max_n lowered
    to 5) at once give the serial runs to the bit."""
    import dataclasses
    from tests.threads import in_threads
    case = symdfl.load_case("ieee39")
    opt = dataclasses.replace(symdfl.DEFAULT_OPTIONS, sx_max_n=5, sparse_min_n=6)
    jobs = [sc.name for sc in case.scenarios[:8]]
    run = lambda s: symdfl.simulate(case, s, "robust", method="rodas4", options=opt, t_end=2.0)  # noqa: E731
    serial = {s: run(s) for s in jobs}
    out = {}

    def work(k):
        for s in jobs[k::4]:
            out[s] = run(s)
    assert not in_threads(work, 4)
    for s in jobs:
        np.testing.assert_array_equal(out[s].t, serial[s].t)
        np.testing.assert_array_equal(out[s].delta, serial[s].delta)


def _block_pattern(m: int, edges) -> ca.Sparsity:
    """H's pattern for m buses: every bus's 2 x 2 diagonal block and each edge's two blocks."""
    pairs = {(i, i) for i in range(m)} | {(i, j) for i, j in edges} | {(j, i) for i, j in edges}
    cells = sorted({(i + di, j + dj) for i, j in pairs for di in (0, m) for dj in (0, m)},
                   key=lambda rc: (rc[1], rc[0]))
    return ca.Sparsity.triplet(2 * m, 2 * m, [a for a, _ in cells], [b for _, b in cells])


def test_random_topologies_solve_as_numpy():
    """On random bus graphs (trees, rings with chords, dense clusters, isolated buses; 12
    seeded ones) with random diagonally dominant block values, factor and solve agree with
    numpy to 1e-12 (relative): the elimination's fill, slots and update lists are right
    whatever the pattern."""
    rng = np.random.default_rng(8)
    for trial in range(12):
        m = int(rng.integers(2, 40))
        edges = {(i, int(rng.integers(0, i))) for i in range(1, m) if rng.random() < 0.9}
        edges |= {tuple(sorted(map(int, rng.choice(m, 2, replace=False))))
                  for _ in range(int(rng.integers(0, 2 * m)))}
        sp = _block_pattern(m, edges)
        kernel = blocklu.block_lu(m, (tuple(sp.row()), tuple(sp.colind())))
        r, c = (np.asarray(v) for v in sp.get_triplet())
        vals = rng.standard_normal(sp.nnz()) + (4.0 + 2 * len(edges) / m) * (r == c)
        H = np.zeros((2 * m, 2 * m))
        H[r, c] = vals
        b = rng.standard_normal(2 * m)
        x = np.asarray(kernel.solve(kernel.factor(ca.DM(vals)), ca.DM(b))).ravel()
        ref = np.linalg.solve(H, b)
        assert np.abs(x - ref).max() <= 1e-12 * np.abs(ref).max() * np.linalg.cond(H), trial
