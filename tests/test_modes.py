"""Small-signal analysis against a finite-difference linearization of the compiled step."""

import json
import subprocess
import sys

import numpy as np
import pytest

from symdfl.analysis.modes import modes
from symdfl.control.controllers import linearize
from symdfl.sim.integrators import integrator


@pytest.mark.parametrize("controller", ["none", "paper", "robust", "lqr", "avr", "avr_pss"])
def test_eigenvalues_match_finite_differences_of_compiled_step(case, controller):
    """The compiled RK4 step map is R(hA) near the equilibrium, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24:
    its finite-difference Jacobian's eigenvalues must be R(h lambda_i)."""
    A, x0, p = linearize(case, controller)
    lam = np.linalg.eigvals(A)
    h = 0.2 / max(np.abs(lam).max(), 1.0)
    from symdfl.control.controllers import KIND
    step = integrator(case.n, KIND[controller]).step.function
    eps = 1e-6
    J = np.zeros((len(x0), len(x0)))
    for k in range(len(x0)):
        dx = np.zeros(len(x0))
        dx[k] = eps
        J[:, k] = (np.asarray(step(x0 + dx, h, p)[0]).ravel()
                   - np.asarray(step(x0 - dx, h, p)[0]).ravel()) / (2 * eps)
    z = h * lam
    R = 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24
    mu = np.linalg.eigvals(J)
    # match each R(h lambda) to its nearest eigenvalue of J
    err = max(np.abs(mu - r).min() for r in R)
    assert err < 1e-6


def test_open_loop_modes_are_lightly_damped_and_control_adds_damping(case):
    none = [m for m in modes(case, "none") if m["im"] > 0]
    paper = [m for m in modes(case, "paper") if m["im"] > 0]
    assert all(m["damping"] < 0.1 for m in none)           # electromechanical modes, D only
    assert all(m["damping"] > 0.4 for m in paper)


def test_robust_fast_modes_are_the_designs(case):
    """Linearizing the whole nonlinear closed loop recovers the design's fast modes
    A_i - B_i K_i (the DFL law decouples the Pe channel)."""
    from symdfl.control.robust import design_case
    des = design_case(case, search=False)
    fast_design = sorted(min(m.closed_loop_eig.real) for m in des.machines)
    fast = sorted(m["re"] for m in modes(case, "robust"))[:2]
    np.testing.assert_allclose(fast, fast_design, rtol=1e-2)


def test_cli_modes_json():
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "modes", "--controller", "none", "--json"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["controller"] == "none" and len(d["modes"]) == 6
    assert {"re", "im", "damping", "freq_hz"} <= set(d["modes"][0])
