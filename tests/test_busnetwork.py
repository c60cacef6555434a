"""The unreduced stage networks (symdfl.grid.busnetwork) and Rodas4's sparse linear solve
through them (symdfl.sim.netsolve.sparse_network_solver), issue 17: checked against the Kron
reduction, against numpy on the assembled Jacobian, and a whole run against the dense solve."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import symdfl
from symdfl.data.load import loads_case
from symdfl.data.types import Case
from symdfl.errors import DataError
from symdfl.grid.busnetwork import bus_networks, sparse_values
from symdfl.grid.stages import prepare
from symdfl.symbolic.closedloop import KINDS, Layout, closed_loop_jacobian, n_states

#: Bus faults: at machine 1's terminal T1 (a second step-up circuit keeps T1 connected when
#: the faulted one opens), and at the 39-bus case's bus 1 (loads elsewhere).
BUS_FAULTS = {
    "wang1997": ('\n[[line]]\nname = "T1-B1b"\nfrom = "T1"\nto = "B1"\nx = 0.258\n'
                 '\n[[scenario]]\nname = "at_T1"\noperating_point = "case1"\n'
                 'fault = { line = "T1-B1", location = 0.0, t_fault = 0.1, t_open = 0.2, '
                 't_reclose = 0.5 }\nt_end = 1.0\n'),
    "ieee39": ('\n[[scenario]]\nname = "at_1"\noperating_point = "base"\n'
               'fault = { line = "L1-2", location = 0.0, t_fault = 0.1, t_open = 0.2 }\n'
               't_end = 1.0\n'),
}


def _with_bus_fault(name: str) -> Case:
    from symdfl.data.load import case_file
    return loads_case(case_file(symdfl.load_case(name)).read_text() + BUS_FAULTS[name],
                      source=f"<{name} + bus fault>")


def _networks(case: Case, sc):
    prep = prepare(case, sc)
    return prep, bus_networks(case, sc, prep.op.V, case.operating_point(sc.operating_point).line_x)


@pytest.mark.parametrize("name", ["wang1997", "ieee39", "kundur", "wscc9", "smib", "bus faults"])
def test_bus_networks_reduce_to_the_stage_networks(name):
    """Y_kk - Y_ke Y_ee^-1 Y_ek of every stage equals the stage's reduced machine block (two
    computations: a Schur complement on the bus set against the Kron reduction of the whole
    network), every scenario, loads and bus faults at a machine's own bus included; relative
    1e-12 (measured below 2e-16)."""
    cases = ([_with_bus_fault("wang1997"), _with_bus_fault("ieee39")] if name == "bus faults"
             else [symdfl.load_case(name)])
    checked = 0
    for case in cases:
        scenarios = case.scenarios if name != "bus faults" else case.scenarios[-1:]
        for sc in scenarios:
            prep, net = _networks(case, sc)
            n = case.n
            for k, st in enumerate(prep.stages):
                Yke = np.zeros((n, len(net.buses)), complex)
                Yke[np.arange(n), net.machine_bus] = -net.y_coupling[k]
                Yhat = np.diag(net.y_machine) - Yke @ np.linalg.solve(net.dense(k), Yke.T)
                ref = st.G[:n, :n] + 1j * st.B[:n, :n]
                assert np.abs(Yhat - ref).max() <= 1e-12 * np.abs(ref).max(), (sc.name, st.name)
                checked += 1
            if case.name == "wang1997" and name == "bus faults":   # G1's bus grounded
                assert list(net.y_coupling[1] == 0) == [True, False]
    assert checked >= 3


def _solvers(case: Case, kind: str):
    from symdfl.sim.netsolve import network_solver, sparse_network_solver
    from symdfl.symbolic.closedloop import closed_loop_jacobian_factors
    n = case.n
    sc = case.scenarios[-1]
    prep, net = _networks(case, sc)
    nx, nq = n_states(n, kind), 2 * net.rows.size + 4 * n
    x, p, m = ca.MX.sym("x", nx), ca.MX.sym("p", Layout(n).size), ca.MX.sym("m", n)
    c, b, q = ca.MX.sym("c"), ca.MX.sym("b", nx), ca.MX.sym("q", nq)
    factors = closed_loop_jacobian_factors(n, kind)(x, p, m)
    dense, _ = network_solver(*factors, c)
    sparse, apply = sparse_network_solver(*factors, c, q, net.pattern)
    F = ca.Function("F", [x, p, m, c, b, q], [sparse(b), dense(b), apply(b),
                                              closed_loop_jacobian(n, kind)(x, p, m)])
    return F, prep, net


@pytest.mark.parametrize("kind", KINDS)
def test_sparse_solve_is_the_dense_solve(kind):
    """The sparse solve against numpy on the assembled J = the loop's Jacobian (residual
    |W z - b| <= 1e-9 |W| |z|) and against the dense Woodbury solve (relative 1e-9), at random
    states and limiter modes, shifts c from 1e1 to 1e5, on the 39-bus case with a fault at
    bus 1 (the loads as impedances, a grounded bus) in every stage."""
    case = _with_bus_fault("ieee39")
    n, nx = case.n, n_states(case.n, kind)
    F, prep, net = _solvers(case, kind)
    rng = np.random.default_rng(11)
    for k, st in enumerate(prep.stages):
        pv, lay = rng.uniform(0.2, 2.0, Layout(n).size), Layout(n)
        for name, M in (("G", st.G), ("B", st.B)):      # the stage's own network in p
            pv[lay.offset(name):lay.offset(name) + M.size] = M.ravel(order="F")
        for mv in (np.full(n, 2.0), rng.integers(-1, 3, n).astype(float)):
            xv, bv = rng.uniform(0.5, 1.2, nx), rng.normal(0, 1, nx)
            for cv in (1e1, 1e3, 1e5):
                z, zd, Wb, J = (np.asarray(v) for v in F(xv, pv, mv, cv, bv, sparse_values(net, k)))
                W = cv * np.eye(nx) - J
                assert np.abs(W @ z.ravel() - bv).max() <= 1e-9 * np.abs(W).max() * np.abs(z).max()
                assert np.abs(z - zd).max() <= 1e-9 * np.abs(zd).max()
                assert np.abs(Wb.ravel() - W @ bv).max() <= 1e-12 * np.abs(W).max() * np.abs(bv).max()


@pytest.mark.parametrize("classical", [(), ("G30", "G35")])
def test_sparse_rodas_run_is_the_dense_run(classical):
    """The 39-bus robust design's run with a fault at bus 1 (and with two classical machines),
    Rodas4 through the mapped loop (sx_max_n lowered to 5): the sparse and the dense solve give
    the same verdict, and both are within 1e-6 rad of the Radau reference at every sample
    (their steps differ by rounding: the limiter's kink tests decide at the last digits; 203
    against 196 samples)."""
    from symdfl.sim.reference import reference_run
    from symdfl.sim.simulate import simulate
    from tests.test_classical import make_classical
    from symdfl.data.load import case_file
    text = case_file(symdfl.load_case("ieee39")).read_text() + BUS_FAULTS["ieee39"]
    case = loads_case(make_classical(text, classical), source="<ieee39 + bus fault>")
    sc = case.scenarios[-1]
    prep = prepare(case, sc)
    runs = {}
    for label, m in (("sparse", 6), ("dense", 10 ** 6)):
        opt = dataclasses.replace(symdfl.DEFAULT_OPTIONS, sx_max_n=5, sparse_min_n=m)
        runs[label] = tr = simulate(case, sc.name, "robust", prepared=prep, method="rodas4",
                                    options=opt)
        ref = reference_run(case, prep, "robust", symdfl.controller_gains(case, "robust"), tr.v0,
                            tr.t, rtol=1e-11, atol=1e-11)
        assert np.abs(ref[:, :case.n] - tr.delta).max() < 1e-6, label
    assert runs["sparse"].stable == runs["dense"].stable


def test_pattern_is_asked_for_where_it_applies():
    from symdfl.sim.integrators import rodas_integrator
    from symdfl.sim.rosenbrock import rodas4_attempt
    with pytest.raises(DataError, match="network: the sparse solve is for more than 12"):
        rodas_integrator(3, "dfl", network=(1, (0,), (0,), (0, 0, 0)))
    for bad in ((1,), (2, (0,), (0, 1), tuple(range(13))), (20, (0,), (0,), (5,) * 13),
                (20, (0,), (0,), tuple(range(12))), (2, (0,), (0,), tuple(range(13)))):
        with pytest.raises(DataError, match="network: .buses, rows, cols, machine_bus."):
            rodas_integrator(13, "dfl", network=bad)
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 1)
    f = ca.Function("f", [x, p], [x, x[0], ca.SX(1)])
    with pytest.raises(DataError, match="pattern: given with lu='sparse'"):
        rodas4_attempt(f, lu="sparse")


def test_one_pattern_per_case():
    """Scenarios of the 39-bus case, one with line 1-2 out of service (its only link to bus 2),
    share the case's one pattern, so the generated code is built once per grid; the line out
    has zero values on it."""
    from symdfl.data.load import case_file
    text = case_file(symdfl.load_case("ieee39")).read_text() + (
        '\n[[scenario]]\nname = "out_1_2"\noperating_point = "base"\nlines_out = ["L1-2"]\n'
        'fault = { line = "L2-3", location = 0.5, t_fault = 0.1, t_open = 0.2 }\nt_end = 1.0\n')
    case = loads_case(text, source="<ieee39 + a line out>")
    nets = [_networks(case, sc)[1] for sc in case.scenarios[::9] + case.scenarios[-1:]]
    assert len({net.pattern for net in nets}) == 1
    out = nets[-1]
    i, j = out.buses.index("1"), out.buses.index("2")
    assert nets[0].dense(0)[i, j] != 0 and out.dense(0)[i, j] == 0
