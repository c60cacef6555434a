"""Kron reduction against solving the full network, and the fault stages."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from symdfl.data.load import loads_case
from symdfl.errors import NetworkError
from symdfl.grid.network import kron_reduce, stage_networks, ybus
from symdfl.grid.powerflow import solve_power_flow

ROOT_CASE = __import__("pathlib").Path(__file__).resolve().parents[1] / "symdfl" / "data" / "cases" / "wang1997.toml"


def _random_network(seed: int, nb: int, lossy: bool):
    rng = np.random.default_rng(seed)
    Y = np.zeros((nb, nb), complex)
    edges = [(k, rng.integers(0, k)) for k in range(1, nb)]              # spanning tree
    edges += [tuple(rng.choice(nb, 2, replace=False)) for _ in range(nb)]
    for i, j in edges:
        z = complex(rng.uniform(0, 0.1) if lossy else 0.0, rng.uniform(0.05, 1.0))
        y = 1 / z
        Y[i, i] += y; Y[j, j] += y; Y[i, j] -= y; Y[j, i] -= y
    if lossy:
        Y += np.diag(rng.uniform(0, 0.5, nb) - 1j * rng.uniform(0, 0.2, nb))
    Y[0, 0] += -10j                                                      # a grounded branch
    return Y, rng


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), nb=st.integers(3, 12), nkeep=st.integers(1, 4),
       lossy=st.booleans())
def test_kron_matches_full_network_solve(seed, nb, nkeep, lossy):
    Y, rng = _random_network(seed, nb, lossy)
    keep = sorted(rng.choice(nb, min(nkeep, nb - 1), replace=False).tolist())
    elim = [k for k in range(nb) if k not in keep]
    E = rng.normal(size=len(keep)) + 1j * rng.normal(size=len(keep))
    # full solve: voltages E at kept nodes, zero injection at eliminated nodes
    Vf = np.zeros(nb, complex)
    Vf[keep] = E
    Vf[elim] = np.linalg.solve(Y[np.ix_(elim, elim)], -Y[np.ix_(elim, keep)] @ E)
    I_full = (Y @ Vf)[keep]
    np.testing.assert_allclose(np.abs((Y @ Vf)[elim]), 0, atol=1e-9)
    I_red = kron_reduce(Y, keep) @ E
    np.testing.assert_allclose(I_red, I_full, rtol=1e-9, atol=1e-9)


def test_singular_block_is_refused():
    Y = np.zeros((3, 3), complex)
    Y[0, 0] = Y[1, 1] = -1j
    try:
        kron_reduce(Y, [0, 1], what="test network")
    except NetworkError as exc:
        assert "test network: cannot Kron-reduce" in str(exc)
    else:
        raise AssertionError("expected NetworkError")


def test_stages_of_case1(case):
    sc = case.scenario("case1")
    op = solve_power_flow(case, case.operating_point("case1"))
    st_ = stage_networks(case, sc, op.V)
    assert [s.name for s in st_] == ["prefault", "fault", "open", "reclosed"]
    assert [s.t_start for s in st_] == [0.0, 0.1, 0.25, 1.0]
    for s in st_:
        assert s.lossless
        np.testing.assert_allclose(s.B, s.B.T, atol=1e-14)
    np.testing.assert_array_equal(st_[0].B, st_[3].B)
    # two circuits: opening one halves the B1-B2 admittance only; the stages differ
    assert not np.allclose(st_[0].B, st_[2].B)


def test_fault_location_limits_are_bus_faults(case):
    """lambda -> 0 approaches the bus fault at the from-bus (continuity of the split line)."""
    from tests.test_case import edited
    ops = {}
    for lam in ("0.0", "1e-9", "1.0", "0.999999999"):
        c = loads_case(edited("location = 0.2,", f"location = {lam},"), "c.toml")
        op = solve_power_flow(c, c.operating_point("case1"))
        ops[lam] = stage_networks(c, c.scenario("case1"), op.V)[1].B
    np.testing.assert_allclose(ops["1e-9"], ops["0.0"], atol=1e-6)
    np.testing.assert_allclose(ops["0.999999999"], ops["1.0"], atol=1e-6)
    # a bus fault at B1 cuts machine 1 off: its row vanishes except the self term
    B = ops["0.0"]
    np.testing.assert_allclose(B[0, 1:], 0, atol=1e-12)


def test_single_line_reading_has_same_prefault(case):
    from symdfl.grid.stages import prepare
    a, b = prepare(case, "case1"), prepare(case, "case1_single")
    np.testing.assert_allclose(a.stages[0].B, b.stages[0].B, atol=1e-14)
    np.testing.assert_allclose(a.op.delta0, b.op.delta0, atol=1e-12)
    assert not np.allclose(a.stages[2].B, b.stages[2].B)   # opening the single line differs


def test_ybus_is_symmetric_and_rows_sum_to_zero_without_shunts(case):
    Y = ybus(case, case.lines)
    np.testing.assert_allclose(Y, Y.T)
    np.testing.assert_allclose(Y.sum(axis=1), 0, atol=1e-12)


def test_bus_shunts_and_phase_shifters_in_the_admittance_matrix():
    """A bus shunt adds gs + j bs on the diagonal; a phase shifter a = t e^{j theta} gives
    Y_ft = -y/conj(a), Y_tf = -y/a (MATPOWER's makeYbus), against the hand formula; with
    theta = 0 the matrix is the tap-only one."""
    import math

    import numpy as np

    from symdfl.data.load import loads_case
    text = ROOT_CASE.read_text()
    assert 'id = "B1"' in text
    base = text.replace('id = "B1"', 'id = "B1"\ngs = 0.05\nbs = -0.4', 1)
    c0 = loads_case(base)
    c1 = loads_case(base.replace('name = "L13"', 'name = "L13"\ntap = 0.97\nshift_deg = 12.0', 1))
    Y0, Y1 = ybus(c0, c0.lines), ybus(c1, c1.lines)
    idx = {b.id: k for k, b in enumerate(c0.buses)}
    plain = loads_case(text)
    d = Y0[idx["B1"], idx["B1"]] - ybus(plain, plain.lines)[idx["B1"], idx["B1"]]
    assert abs(d - complex(0.05, -0.4)) < 1e-13
    ln = c1.line("L13")
    i, j = idx[ln.from_bus], idx[ln.to_bus]
    y = 1 / complex(ln.r, ln.x)
    a = 0.97 * complex(math.cos(math.radians(12)), math.sin(math.radians(12)))
    y0 = 1 / complex(c0.line("L13").r, c0.line("L13").x)
    np.testing.assert_allclose(Y1[i, j] - (Y0[i, j] + y0), -y / a.conjugate(), rtol=1e-14)
    np.testing.assert_allclose(Y1[j, i] - (Y0[j, i] + y0), -y / a, rtol=1e-14)
    assert abs(Y1[i, i] - (Y0[i, i] - (y0 + 0.5j * c0.line("L13").b)
                           + (y + 0.5j * ln.b) / 0.97 ** 2)) < 1e-12
