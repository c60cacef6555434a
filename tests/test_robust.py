"""Robust design pieces (issue 4, in progress): bounds and the Riccati solver."""

import numpy as np
import pytest

from symdfl.symbolic.dfl import derive, linear_matrices
from symdfl.errors import RiccatiError
from symdfl.symbolic.model import machine_params
from symdfl.control.bounds import bounds
from symdfl.control.riccati import gain, riccati_matrices, solve_are


def test_bounds_reproduce_printed_values(case):
    """Paper, Section 4: mu_1 <= 0.0132, |g1,12| <= 0.7817, |g2,11|, |g2,12| <= 1.4 (|Pe1|max = 1.4);
    |g1,21| <= 0.9662, |g2,22|, |g2,21| <= 1.5 (|Pe2|max = 1.5)."""
    Td0 = np.array([m.Td0_p for m in case.machines])
    b1, b2 = bounds(["G1", "G2"], Td0, np.array([1.4, 1.5]), Td0_uncertainty=0.1,
                    Ef_ceiling_factor=5.0)
    np.testing.assert_allclose(b1.mu, 0.0132, atol=5e-5)
    np.testing.assert_allclose(b1.gamma1["G2"], 0.7817, atol=5e-5)
    np.testing.assert_allclose([b1.gamma2["G1"], b1.gamma2["G2"]], 1.4, rtol=1e-15)
    np.testing.assert_allclose(b2.gamma1["G1"], 0.9662, atol=5e-5)
    np.testing.assert_allclose([b2.gamma2["G1"], b2.gamma2["G2"]], 1.5, rtol=1e-15)
    # the paper prints mu_2 <= 0.0111; the same formula gives 0.0114 (a gap of 3e-4)
    np.testing.assert_allclose(b2.mu, 0.01142, atol=5e-6)


@pytest.mark.parametrize("a, s, q", [(0.0, 1.0, 1.0), (-2.0, 0.5, 3.0), (1.5, 2.0, 0.1)])
def test_scalar_riccati_closed_form(a, s, q):
    P = solve_are(np.array([[a]]), np.array([[s]]), np.array([[q]]), what="scalar")
    expected = (a + np.sqrt(a * a + s * q)) / s        # root with a - s P < 0
    np.testing.assert_allclose(P[0, 0], expected, rtol=1e-12)


def test_decoupled_chain_is_solved_blockwise():
    a, s, q = np.array([0.0, -1.0, 2.0]), np.array([1.0, 3.0, 0.5]), np.array([2.0, 1.0, 4.0])
    P = solve_are(np.diag(a), np.diag(s), np.diag(q), what="chain")
    np.testing.assert_allclose(P, np.diag((a + np.sqrt(a * a + s * q)) / s), rtol=1e-12, atol=1e-12)


def test_no_solution_is_reported_with_reason():
    # A^T P + P A + P^2 + 1 = 0 (S = -1): Hamiltonian eigenvalues +-j, no real solution
    with pytest.raises(RiccatiError, match=r"G9: no stabilizing solution: the Hamiltonian has 2 "
                                           r"eigenvalue\(s\) on the imaginary axis"):
        solve_are(np.zeros((1, 1)), -np.eye(1), np.eye(1), what="G9")


def test_paper_choices_have_no_solution_in_the_spec_reading(case):
    """SPEC.md's known difficulty: with v = 0.2 the B-bar term outweighs v^-2 B B^T."""
    A, B = linear_matrices(derive(case.n), machine_params(case, np.array([1.1, 1.0])))
    Td0 = np.array([m.Td0_p for m in case.machines])
    b1 = bounds(["G1", "G2"], Td0, np.array([1.4, 1.5]), Td0_uncertainty=0.1,
                Ef_ceiling_factor=5.0)[0]
    e3 = np.array([[0.0], [0.0], [1.0]])

    def solve(v):
        Bbar = e3 @ e3.T * (b1.mu ** 2 / v ** 2 + (sum(g * g for g in b1.gamma1.values())
                                                 + sum(g * g for g in b1.gamma2.values())) / 0.99)
        At, S, Qt = riccati_matrices(A[0], B[0], v, Bbar, np.diag([500.0, 10.0, 2000.0]),
                                     np.diag([2.0, 2.0, 0.0]))
        return At, S, Qt, solve_are(At, S, Qt, what="G1")

    with pytest.raises(RiccatiError, match="G1: no stabilizing solution"):
        solve(0.2)
    At, S, Qt, P = solve(0.05)
    res = At.T @ P + P @ At - P @ S @ P + Qt
    assert np.abs(res).max() / np.abs(Qt).max() < 1e-9
    assert np.all(np.linalg.eigvalsh(P) > 0)
    K = gain(B[0], P, 0.05)
    assert np.all(np.linalg.eigvals(A[0] - np.outer(B[0], K)).real < 0)


# ---------------------------------------------------------------- the case's design


def test_design_of_builtin_case_is_solved_with_small_residual(case):
    from symdfl.control.robust import design_case
    res = design_case(case)
    assert res.solved
    for m in res.machines:
        assert m.residual < 1e-9
        assert np.all(np.linalg.eigvalsh(m.P) > 0)
        assert np.all(m.closed_loop_eig.real < 0)
    # channels derived from the compensated model: flux between the machines, speed everywhere
    assert res.channels["p1 (flux, g1ij = sin delta_ij)"] == [[0, 1], [1, 0]]
    assert res.channels["p2 (speed, g2ij = omega_j; diagonal = self)"] == [[1, 1], [1, 1]]


def test_paper_v_has_no_solution_and_nearest_is_found(case):
    from symdfl.control.robust import with_design_v
    from symdfl.control.robust import design_case
    res = design_case(with_design_v(case, 0.2))
    assert not res.solved
    for m, v_near in zip(res.machines, (0.06743, 0.05337), strict=True):
        assert "imaginary axis" in m.reason and "outweighs" in m.reason
        np.testing.assert_allclose(m.nearest["v"], v_near, rtol=2e-3)
    with pytest.raises(RiccatiError, match="G1: no stabilizing solution"):
        _ = res.K


@pytest.mark.parametrize("reading", ["spec", "spec-2W", "flipped-bbar", "fit-printed"])
def test_readings_at_paper_choices(case, reading):
    """At the paper's v = 0.2 only the sign-flipped readings solve; fit-printed is within 4 %."""
    from symdfl.control.robust import with_design_v
    from symdfl.control.robust import design_case
    res = design_case(with_design_v(case, case.design.paper_v), reading=reading, search=False)
    assert res.solved == (reading in ("flipped-bbar", "fit-printed"))
    if reading == "fit-printed":
        printed = np.array(case.paper_gains)
        rel = np.abs(res.K - printed).max(axis=1) / np.abs(printed).max(axis=1)
        assert np.all(rel < 0.04), rel          # within 4 % of the printed gains


def test_design_cli_exit_codes_and_json():
    import json
    import subprocess
    import sys
    ok = subprocess.run([sys.executable, "-m", "symdfl.cli", "design", "--json"],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    d = json.loads(ok.stdout)
    assert d["reading"] == "spec"
    m = d["machines"][0]
    assert {"name", "solvable", "K", "P_eig", "closed_loop_eig", "bounds", "paper_K"} <= set(m)
    bad = subprocess.run([sys.executable, "-m", "symdfl.cli", "design", "--v", "0.2", "--json"],
                         capture_output=True, text=True)
    assert bad.returncode == 3
    assert json.loads(bad.stdout)["machines"][0]["solvable"] is False
    wrong = subprocess.run([sys.executable, "-m", "symdfl.cli", "design", "--v", "-1"],
                           capture_output=True, text=True)
    assert wrong.returncode == 2 and "--v: must be > 0" in wrong.stderr


BAD_DESIGN = [
    (("\nlambda = 0.99", "\nlambda = 1.0"), r"design\.lambda: must be < 1"),
    (("Ef_ceiling_factor = 5.0", "Ef_ceiling_factor = 1.0"), r"design\.Ef_ceiling_factor: must be > 1"),
    (("Q = [500, 10, 2000]", "Q = [500, 10]"), r"design\.machine\.G1\.Q: expected the diagonal"),
    (("Pe_max = 1.4\n", ""), r"design\.machine\.G1\.Pe_max: required field is missing"),
    (("[design.machine.G2]", "[design.machine.G7]"), r"design\.machine: unknown field\(s\) G7"),
    (("v = 0.067 ", "v = -0.067 "), r"design\.machine\.G1\.v: must be > 0"),
]


@pytest.mark.parametrize("old_new, pattern", BAD_DESIGN)
def test_design_section_errors(old_new, pattern):
    from symdfl.data.load import loads_case
    from symdfl.errors import DataError
    from tests.test_case import edited
    with pytest.raises(DataError, match=pattern):
        loads_case(edited(*old_new), "case.toml")
