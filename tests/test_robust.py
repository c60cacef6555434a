"""Robust design pieces (issue 4, in progress): bounds and the Riccati solver."""

import numpy as np
import pytest

from symdfl.dfl import derive, linear_matrices
from symdfl.errors import RiccatiError
from symdfl.model import machine_params
from symdfl.robust import bounds, gain, riccati_matrices, solve_are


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
