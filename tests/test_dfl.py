"""The derived DFL law against the paper's hand forms; the audit can fail."""

import json
import subprocess
import sys

import numpy as np
import pytest

from symdfl.analysis import audit, identities
from symdfl.symbolic import handforms
from symdfl.analysis.audit import AUDIT_RTOL, evaluate_stage, run_audit
from symdfl.symbolic.dfl import derive, linear_matrices
from symdfl.symbolic.model import machine_params
from symdfl.grid.stages import prepare


@pytest.fixture(scope="module")
def full_audit(case):
    return run_audit(case, points=10_000)


def test_every_identity_holds_on_every_stage(full_audit):
    assert full_audit.identities
    assert all(i.points >= 10_000 for i in full_audit.identities)
    bad = [i for i in full_audit.identities if not i.max_rel < AUDIT_RTOL]
    assert not bad, bad[:3]
    names = {i.name for i in full_audit.identities}
    for eq in ("(11)", "(14)", "(15)", "(27)"):
        assert any(eq in nm for nm in names), eq
    assert full_audit.passed


def test_structural_checks(full_audit, case):
    assert full_audit.affine_structural
    assert full_audit.affine_sampled_max < 1e-12
    assert full_audit.decentralized
    d = derive(case.n)
    # the input enters Pe_dot_i through machine i and (remote flux) through machine j
    assert d.input_coupling.tolist() == [[True, True], [True, True]]
    for sig, dep in d.law_dependency.items():
        assert np.array_equal(dep, np.eye(case.n, dtype=bool)), sig


def test_saturation_residual_is_reported_and_nonzero(full_audit):
    worst = max(v for s in full_audit.saturation for v in s["max_abs"].values())
    assert worst > 1e-3                 # saturation is real model error
    assert all(s["core_points"] > 0 for s in full_audit.saturation)


def test_linear_part_matches_printed_A2(case):
    """Paper, Section 4: A_2 = [[0,1,0],[0,-0.2941,-30.8],[0,0,-0.1256]], B_2 = [0,0,1/T'd02]."""
    A, B = linear_matrices(derive(case.n), machine_params(case, np.array([1.1, 1.0])))
    np.testing.assert_allclose(A[1], [[0, 1, 0], [0, -0.2941, -30.8], [0, 0, -0.1256]],
                               rtol=0, atol=5e-3)   # printed to 4 digits
    np.testing.assert_allclose(A[1, 1, 1], -3 / (2 * 5.1), rtol=1e-14)
    np.testing.assert_allclose(A[1, 1, 2], -314.159 / (2 * 5.1), rtol=1e-14)
    np.testing.assert_allclose(B[1], [0, 0, 1 / 7.96], rtol=1e-14)


def _one_stage(case, points=2000):
    prep = prepare(case, "case1")
    net = prep.stages[1]
    S, _ = audit.sample_points(case, prep.op, net, points, np.random.default_rng(0))
    return prep, net, S


def test_audit_fails_when_network_changes_after_derivation(case):
    prep, net, S = _one_stage(case)
    B_changed = np.asarray(net.B).copy()
    B_changed[0, 1] = B_changed[1, 0] = B_changed[0, 1] * 1.001
    res = evaluate_stage(case, derive(case.n), prep.op, net, S, np.array(case.paper_gains),
                         hand_B=B_changed)
    rel = {k: identities.residual(d, h)[1].max() for k, (d, h) in res.items()}
    assert rel["(15) DFL law"] > 1e-6
    assert rel["Pe_dot (Lie derivative of (6))"] > 1e-6


def test_audit_is_the_same_in_worker_processes_and_in_one(case, monkeypatch):
    """The stages are audited on worker processes (one per core); the points are drawn in the
    parent, so the result must not depend on how many workers there are."""
    from symdfl import parallel
    spread = run_audit(case, points=300).to_json()
    monkeypatch.setattr(parallel, "default_workers", lambda jobs: 1)
    alone = run_audit(case, points=300).to_json()
    assert len(spread["stages"]) > 1 and spread["identities"]
    assert spread == alone


def test_compiled_audit_equals_the_virtual_machine_s_to_the_bit(monkeypatch):
    """Up to COMPILE_MAX_N machines the mapped Functions run as generated C in blocks of CHUNK
    points; the residuals must be those of CasADi's virtual machine, bit for bit (a lossy
    stage of the 39-bus case: its einsum sums had differed in the last bits when the C
    outputs came in column-major order)."""
    from dataclasses import replace
    import symdfl
    c39 = symdfl.load_case("ieee39")
    c39 = replace(c39, scenarios=(c39.scenario("L1-2@1"),))
    compiled = run_audit(c39, points=1500).to_json()          # 1500: two blocks, one padded
    monkeypatch.setattr(identities, "COMPILE_MAX_N", 0)
    vm = run_audit(c39, points=1500).to_json()
    assert compiled["lossy"] and compiled == vm


def test_audit_fails_with_a_wrong_sign_in_a_hand_form(case, monkeypatch):
    original = handforms.law

    def wrong(delta, omega, Eq_p, v, p, B, e_inf):   # sign of T'd0 Qe omega flipped
        Iq, Id, _, Qe = handforms.currents(delta, Eq_p, B, e_inf)
        return (v + p.Pm - (p.xd - p.xd_p) * Id * Iq - p.Td0_p * Qe * omega) / (p.kc * Iq)

    monkeypatch.setattr(handforms, "law", wrong)
    result = run_audit(case, points=500)
    assert not result.passed
    failed = {i.name for i in result.identities if not i.passed}
    assert "(15) DFL law" in failed
    monkeypatch.setattr(handforms, "law", original)


def test_law_is_singular_exactly_at_Iq_zero(case):
    d = derive(case.n)
    mach = machine_params(case, np.array([1.1, 1.0]), saturation=False)
    r = d.law_local(delta=[0.3, 0.2], omega=[0.1, 0.0], Eq_p=[1.1, 1.0],
                    I_re=[np.cos(0.3 + np.pi / 2) * 0.7, 0.5], I_im=[np.sin(0.3 + np.pi / 2) * 0.7, 0.1],
                    v=[0.0, 0.0], mach=mach)
    # machine 1's current is at 90 deg to its q-axis: I_q = 0, b_loc = 0
    assert abs(float(r["b_loc"][0])) < 1e-15
    assert abs(float(r["b_loc"][1])) > 1e-3


def test_cli_audit_json(case, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "symdfl.cli", "audit", "--json", "--points", "300",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["decentralized"] is True and data["passed"] is True
    row = data["identities"][0]
    assert set(row) >= {"name", "machine", "stage", "max_abs", "max_rel", "passed"}
    md = (tmp_path / "audit.md").read_text()
    assert "Sampling is evidence, not proof" in md and "300 points" in md
    assert json.loads((tmp_path / "audit.json").read_text())["points"] == 300


def test_cli_audit_bad_points_is_refused():
    proc = subprocess.run([sys.executable, "-m", "symdfl.cli", "audit", "--points", "0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "points" in proc.stderr


def test_lossy_case_audit(case):
    """Loads and line resistance: the derived 'exact' law linearizes exactly; the paper's
    (lossless) law leaves E'_q G_ii dE'_q, reported."""
    from symdfl.data.load import loads_case
    from tests.test_case import edited
    text = edited('id = "B1"                   # HV bus 1', 'id = "B1"\nload_p = 0.3\nload_q = 0.1')
    text = text.replace("x = 0.53", "x = 0.53\nr = 0.05")
    c = loads_case(text, "lossy.toml")
    r = run_audit(c, points=2000)
    assert r.passed
    assert r.lossy and all(e["G_ii"]["G1"] > 0 for e in r.lossy)
    names = {i.name for i in r.identities}
    assert "exact law: remainder = remote channels only (lossy)" in names
    worst = max(v for e in r.lossy for v in e["paper_law_error_max"].values())
    assert worst > 1e-3


def test_channels_by_the_chain_rule_are_casadis_jacobian():
    """Gamma_delta and Gamma_E (the remote channels of the compensated model, built by the chain
    rule through the EMFs) against J_I times CasADi's own Jacobian of the network current, at
    random points of a 4-machine system: to rounding."""
    import casadi as ca
    from symdfl.symbolic.dfl import derive_core
    from symdfl.symbolic.model import MACHINE_FIELDS
    n = 4
    core = derive_core(n)
    sy = core.symbols
    x, (I_re, I_im) = sy["x"], sy["I"]
    delta, omega, Eq_p = x[:n], x[n:2 * n], x[2 * n:]
    Ir, Ii = ca.MX.sym("Ir", n), ca.MX.sym("Ii", n)
    Pe = core.model.machine(delta, omega, Eq_p, Ir, Ii, ca.MX.zeros(n), sy["mach_law"])[3]
    J_I = ca.substitute(ca.jacobian(Pe, ca.vertcat(Ir, Ii)), ca.vertcat(Ir, Ii), ca.vertcat(I_re, I_im))
    J_Ix = ca.jacobian(ca.vertcat(I_re, I_im), x)
    ref = ca.Function("ref", [x, sy["mach_law"], *sy["net"]],
                      [ca.mtimes(J_I, J_Ix[:, :n]), ca.mtimes(J_I, J_Ix[:, 2 * n:])])
    rng = np.random.default_rng(11)
    for _ in range(3):
        xv = np.r_[rng.uniform(-1, 1, n), rng.normal(0, 0.1, n), rng.uniform(0.8, 1.2, n)]
        ml = rng.uniform(0.2, 2.0, (n, len(MACHINE_FIELDS)))
        G, B, e = rng.normal(size=(n + 1, n + 1)), rng.normal(size=(n + 1, n + 1)), rng.normal(size=2)
        got = core.compensated(x=xv, v=np.zeros(n), mach_plant=ml, mach_law=ml, G=G, B=B, e_inf=e)
        want = ref(xv, ml, G, B, e)
        for k, w in zip(("Gamma_delta", "Gamma_E"), want, strict=True):
            g, w = np.asarray(got[k]), np.asarray(w)
            assert np.all(np.isfinite(w)) and np.abs(g - w).max() <= 1e-12 * np.abs(w).max(), k
