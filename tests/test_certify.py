"""LMI certification (cvxpy + Clarabel) and the exact certificate checker."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from symdfl.certification import lmi
from symdfl.errors import SolverError
from symdfl.certification.lmi import Channel, alpha_star, solve_lmi
from symdfl.certification.proofcheck import Rejected, check, payload_digest

ROOT = Path(__file__).resolve().parents[1]
PROOFS = ROOT / "proofs"


def _scalar_system(a: float, g: float, c: float):
    """Three decoupled states x' = -a x; a channel g*u on x_3 with u^2 <= c x_3^2.
    Small-gain (S-procedure lossless for one constraint): robust iff a > alpha g sqrt(c)."""
    Acl = -a * np.eye(3)
    G = np.array([[0.0], [0.0], [g]])
    N = np.diag([0.0, 0.0, c])
    return Acl, G, [N]


@pytest.mark.parametrize("a, g, c", [(1.0, 1.0, 1.0), (2.0, 0.5, 4.0), (0.3, 2.0, 0.25)])
def test_alpha_star_matches_small_gain_closed_form(a, g, c):
    Acl, G, Ns = _scalar_system(a, g, c)
    expected = a / (g * np.sqrt(c))
    got = alpha_star(Acl, G, Ns, n=1, rel_tol=1e-4)
    np.testing.assert_allclose(got, expected, rtol=2e-3)


def test_stable_system_certified_with_lyapunov_solution():
    """No channel weight: A = diag(-1, -2, -3) is certified; P is positive definite."""
    Acl, G, Ns = _scalar_system(1.0, 1.0, 1.0)
    Acl = np.diag([-1.0, -2.0, -3.0])
    r = solve_lmi(Acl, G, Ns, alpha=0.5, n=1)
    assert r.feasible and r.margin > 0
    assert np.all(np.linalg.eigvalsh(r.P) > 0)
    M = lmi.lmi_matrix(Acl, G, Ns, r.P, r.tau, 0.5)
    assert np.linalg.eigvalsh(M).max() < 0


def test_unstable_system_is_refused():
    Acl, G, Ns = _scalar_system(1.0, 1.0, 1.0)
    Acl = np.diag([0.1, -1.0, -1.0])             # an unstable mode no P can hide
    r = solve_lmi(Acl, G, Ns, alpha=1e-3, n=1)
    assert not r.feasible


def test_clarabel_is_the_solver_and_inaccurate_is_an_error(monkeypatch):
    import cvxpy as cp
    assert lmi.SOLVER == "CLARABEL"
    seen = {}
    orig = cp.Problem.solve

    def fake(self, *a, **k):
        seen["solver"] = k.get("solver")
        orig(self, *a, **k)
        self._status = "optimal_inaccurate"
    monkeypatch.setattr(cp.Problem, "solve", fake)
    Acl, G, Ns = _scalar_system(1.0, 1.0, 1.0)
    with pytest.raises(SolverError, match="returned status 'optimal_inaccurate'"):
        solve_lmi(Acl, G, Ns, alpha=0.5, n=1)
    assert seen["solver"] == "CLARABEL"


def test_builtin_designed_gains_certified_and_paper_gains_not(case):
    from symdfl.certification.certify import certify
    d = certify(case, "designed")
    p = certify(case, "paper")
    assert d.feasible and d.alpha_star > 1
    assert not p.feasible and 0 < p.alpha_star < 1
    np.testing.assert_allclose(p.alpha_star, 0.389, atol=2e-3)     # recorded in paper-notes
    assert all(m["inequality_feasible"] for m in d.machines)
    assert all(m["riccati_P_satisfies"] for m in d.machines)
    assert not any(m["inequality_feasible"] for m in p.machines)


def test_riccati_P_gives_minus_Q_in_the_strict_inequality(case):
    """With K of (23) and the Riccati P, the proof's inequality (25) has left side -Q_i."""
    from symdfl.symbolic.dfl import derive, linear_matrices
    from symdfl.symbolic.model import machine_params
    from symdfl.control.robust import design_case
    des = design_case(case, search=False)
    A, B = linear_matrices(derive(case.n), machine_params(case, np.zeros(2), saturation=False))
    for i, m in enumerate(des.machines):
        Acl = A[i] - np.outer(B[i], m.K)
        C = np.eye(3) + np.outer([0, 0, 1.0], m.K)
        lb = np.sqrt(m.Bbar33) * np.array([0, 0, 1.0])
        lhs = Acl.T @ m.P + m.P @ Acl + np.outer(m.P @ lb, m.P @ lb) + m.v ** 2 * C.T @ C + m.W
        np.testing.assert_allclose(lhs, -m.Q, rtol=0, atol=1e-8 * np.abs(m.Q).max())


@pytest.mark.parametrize("name", ["wang1997_designed.json", "wang1997_paper.json"])
def test_shipped_certificates_are_valid(name):
    assert "VALID" in check(PROOFS / name)


def test_checker_runs_with_the_standard_library_only():
    # -S: no site-packages at all, so neither numpy nor symdfl's dependencies can be imported
    proc = subprocess.run([sys.executable, "-S", str(PROOFS / "check.py")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("VALID") == len(list(PROOFS.glob("*.json")))


def _tampered(tmp_path, name, edit, *, redigest=True):
    cert = json.loads((PROOFS / name).read_text())
    edit(cert)
    if redigest:
        cert["digest"] = payload_digest(cert)
    p = tmp_path / name
    p.write_text(json.dumps(cert))
    shutil.copy(ROOT / "symdfl" / "data" / "cases" / "wang1997.toml", tmp_path / "wang1997.toml")
    cert["case"]["file"] = "wang1997.toml"
    if redigest:
        cert["digest"] = payload_digest(cert)
    p.write_text(json.dumps(cert))
    return p


def test_tampered_P_without_new_digest_fails_integrity(tmp_path):
    def edit(c):
        c["P"][0][0] = "1"
    p = _tampered(tmp_path, "wang1997_designed.json", edit, redigest=False)
    with pytest.raises(Rejected, match="integrity check failed"):
        check(p)


def test_tampered_P_entry_fails_the_math(tmp_path):
    def edit(c):
        c["P"][2][2] = "-" + c["P"][2][2]              # P_33 of machine 1 negated
    with pytest.raises(Rejected, match="P check failed: P is not positive definite"):
        check(_tampered(tmp_path, "wang1997_designed.json", edit))

    def edit2(c):
        c["P"][0][1] = c["P"][1][0] = str(-7 * __import__("fractions").Fraction(c["P"][0][1]))
    with pytest.raises(Rejected, match="(LMI|P) check failed"):
        check(_tampered(tmp_path, "wang1997_designed.json", edit2))


def test_tampered_gain_fails(tmp_path):
    def edit(c):
        c["gains"]["K"][0][2] = "0"                     # k_Pe of G1 removed
    with pytest.raises(Rejected, match="LMI check failed: M is not negative definite"):
        check(_tampered(tmp_path, "wang1997_designed.json", edit))

    def edit_paper(c):
        c["gains"]["K"][1][2] = "77.39"                 # the other OCR reading
    with pytest.raises(Rejected, match=r"gains check failed: K differs from the case's \[paper_gains\]"):
        check(_tampered(tmp_path, "wang1997_paper.json", edit_paper))


def test_changed_case_file_is_detected(tmp_path):
    p = _tampered(tmp_path, "wang1997_designed.json", lambda c: None)
    (tmp_path / "wang1997.toml").write_text((tmp_path / "wang1997.toml").read_text().replace("H = 4.0", "H = 4.5"))
    with pytest.raises(Rejected, match="case check failed: sha256"):
        check(p)


def test_cli_certify_json_and_exit_codes(tmp_path):
    out = tmp_path / "c.json"
    ok = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", "--json", "--out", str(out)],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    d = json.loads(ok.stdout)
    assert {"gains", "feasible", "alpha_star", "margin", "assumptions", "certificate"} <= set(d)
    assert d["feasible"] is True and d["certificate"] == str(out)
    names = {a["name"]: a for a in d["assumptions"]}
    assert names["Remark 3.4: |gamma_2ij| <= |Pe_i|max"]["holds"] is False   # violated, reported
    chk = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", str(out)],
                         capture_output=True, text=True)
    assert chk.returncode == 0 and "VALID" in chk.stdout
    bad = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", "--gains", "paper", "--json"],
                         capture_output=True, text=True)
    assert bad.returncode == 4 and json.loads(bad.stdout)["feasible"] is False
    wrong = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", "--gains", "nope"],
                           capture_output=True, text=True)
    assert wrong.returncode == 2 and "--gains: 'nope' is neither" in wrong.stderr


def test_alternative_reading_of_printed_gains(case):
    from symdfl.certification.certify import certify
    assert case.paper_gains_alt == ((-40.19, -13.24, 84.58), (-31.07, -12.71, 77.39))
    r = certify(case, "paper-alt")
    assert not r.feasible and 0 < r.alpha_star < 1


def test_gains_file(tmp_path, case):
    from symdfl.control.controllers import resolve_gains
    from symdfl.errors import DataError
    f = tmp_path / "k.json"
    f.write_text(json.dumps({"K": [[-40, -13, 85], [-31, -12, 78]]}))
    src, K = resolve_gains(case, str(f))
    assert K.shape == (2, 3)
    f.write_text(json.dumps({"K": [[1, 2]]}))
    with pytest.raises(DataError, match=r"k.json: K: expected a finite 2 x 3 matrix"):
        resolve_gains(case, str(f))


def test_channels_are_complete(case):
    from symdfl.certification.lmi import certification_data
    *_, chans, _, _ = certification_data(case, np.zeros((2, 3)))
    kinds = [(c.kind, c.i, c.j) for c in chans]
    assert kinds == [("unc", 0, None), ("speed", 0, 0), ("flux", 0, 1), ("speed", 0, 1),
                     ("unc", 1, None), ("flux", 1, 0), ("speed", 1, 0), ("speed", 1, 1)]
    assert isinstance(chans[0], Channel)


def test_synthesis_certifies_with_small_gains(case):
    from symdfl.certification.certify import synthesize
    r = synthesize(case)                        # smallest gains that certify alpha = 1
    assert r["feasible"] and r["alpha"] == 1.0
    assert max(r["gain_norms"]) <= r["kappa"] + 1e-6
    assert r["alpha_star"] >= 1.0               # re-certified by the primal (analysis) LMI
    assert max(r["gain_norms"]) < 0.05 * min(r["riccati_design"]["gain_norms"])
    rk = synthesize(case, kappa=200.0)
    assert rk["feasible"] and rk["alpha"] > 1.0 and max(rk["gain_norms"]) <= 200.0 + 1e-6


def test_synthesized_gains_simulate_stable(case):
    from symdfl.certification.certify import synthesize
    from symdfl.sim.simulate import simulate
    K = np.array(synthesize(case)["K"])
    tr = simulate(case, "case1", "robust", K=K)
    assert tr.stable


def test_cli_synthesize_and_gains_file(tmp_path):
    out = tmp_path / "g.json"
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "synthesize", "--out", str(out), "--json"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["K"] == json.loads(p.stdout)["K"]
    s = subprocess.run([sys.executable, "-m", "symdfl.cli", "simulate", "--scenario", "case2",
                        "--gains", str(out), "--json"], capture_output=True, text=True)
    assert s.returncode == 0 and json.loads(s.stdout)["stable"] is True
    bad = subprocess.run([sys.executable, "-m", "symdfl.cli", "synthesize", "--kappa", "-1"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--kappa: must be > 0" in bad.stderr


def test_alpha_star_counts_unsettled_trials_as_not_certified(monkeypatch):
    """A trial the solver cannot settle lowers alpha*; at alpha = 1 it is an error."""
    from types import SimpleNamespace

    import symdfl.certification.lmi as lmi
    from symdfl.errors import SolverError

    def fake(Acl, G, Ns, *, alpha, n, full_P=False, lumped=False):
        if alpha > 3.0:
            raise SolverError("LMI: CLARABEL returned status 'optimal_inaccurate'")
        return SimpleNamespace(feasible=True)
    monkeypatch.setattr(lmi, "solve_lmi", fake)
    a = lmi.alpha_star(None, None, None, n=2)
    assert 3.0 * (1 - 2e-3) <= a <= 3.0

    def fails_at_one(Acl, G, Ns, *, alpha, n, full_P=False, lumped=False):
        raise SolverError("LMI: CLARABEL returned status 'optimal_inaccurate'")
    monkeypatch.setattr(lmi, "solve_lmi", fails_at_one)
    with pytest.raises(SolverError):
        lmi.alpha_star(None, None, None, n=2)


def test_full_P_is_solved_only_when_asked(case, monkeypatch):
    """Issue 17: the dense 3n x 3n problem was solved even without --full-P."""
    from symdfl.certification import certify as C
    calls = []
    real = C.solve_lmi

    def spy(*a, **k):
        calls.append(k.get("full_P", False))
        return real(*a, **k)
    monkeypatch.setattr(C, "solve_lmi", spy)
    r = C.certify(case, "paper")
    assert not any(calls) and r.full_P == {"feasible": None, "margin": None, "alpha_star": None}
    r = C.certify(case, "paper", full_P=True)
    assert any(calls) and isinstance(r.full_P["feasible"], bool) and r.full_P["alpha_star"] > 0


@pytest.fixture(scope="module")
def ring5():
    """A synthetic 5-machine case at 0.9 x its machines' smallest nearest solvable v."""
    from symdfl.control.robust import design_case, with_design_v
    from symdfl.data.synthetic import synthetic_case
    case = synthetic_case(5)
    vs = [m.v if m.solvable else m.nearest["v"] for m in design_case(case).machines]
    case = with_design_v(case, 0.9 * min(vs))
    K = np.array([m.K for m in design_case(case, search=False).machines])
    return case, K


def test_separated_lmi_is_the_monolithic_one(ring5):
    """With P block diagonal the LMI is solved as n separated cones; its solution satisfies
    the monolithic M (assembled densely here) with the same margin, and the optimum t is the
    one of the monolithic problem solved by cvxpy directly."""
    import cvxpy as cp
    case, K = ring5
    Acl, G, Ns, *_ = lmi.certification_data(case, K)
    r = solve_lmi(Acl, G, Ns, alpha=1.0, n=case.n)
    assert r.feasible
    M = lmi.lmi_matrix(Acl, G, Ns, r.P, r.tau, 1.0)
    assert np.linalg.eigvalsh((M + M.T) / 2).max() < 0
    n, m = case.n, len(Ns)
    d, s = lmi.scaling(Acl, Ns, n)                    # the monolithic problem, written out
    Az, Gz = Acl * d[None, :] / d[:, None], (G / d[:, None]) * np.sqrt(s)[None, :]
    Nz = [N.scaled(d, sc).dense() for N, sc in zip(Ns, s)]
    Ps = [cp.Variable((3, 3), symmetric=True) for _ in range(n)]
    Pm = cp.bmat([[Ps[i] if i == j else np.zeros((3, 3)) for j in range(n)] for i in range(n)])
    tau, t = cp.Variable(m, nonneg=True), cp.Variable()
    M11 = Az.T @ Pm + Pm @ Az + sum(tau[c] * Nz[c] for c in range(m))
    Mm = cp.bmat([[M11, Pm @ Gz], [(Pm @ Gz).T, -cp.diag(tau)]])
    cp.Problem(cp.Maximize(t), [(Mm + Mm.T) / 2 << -t * np.eye(3 * n + m), Pm >> t * np.eye(3 * n),
                                cp.trace(Pm) + cp.sum(tau) == 1]).solve(solver="CLARABEL")
    assert r.t == pytest.approx(float(t.value), rel=1e-4)


def test_lumped_form_is_sound_and_loses_little(ring5, tmp_path):
    """The lumped form (one flux and one speed input per machine): its per-channel certificate
    passes the monolithic check and the exact rational checker; α* is at most the per-channel
    one and within 2 % of it (measured 0.2 % at n = 5, 0.6 % at n = 10)."""
    from symdfl.certification.certify import write_certificate
    from symdfl.certification.proofcheck import verify
    case, K = ring5
    Acl, G, Ns, chans, *_ = lmi.certification_data(case, K)
    r = solve_lmi(Acl, G, Ns, alpha=1.0, n=case.n, lumped=True)
    assert r.feasible
    M = lmi.lmi_matrix(Acl, G, Ns, r.P, r.tau, 1.0)
    assert np.linalg.eigvalsh((M + M.T) / 2).max() < 0
    a_mono = alpha_star(Acl, G, Ns, n=case.n)
    a_lump = alpha_star(Acl, G, Ns, n=case.n, lumped=True)
    assert 0.98 * a_mono <= a_lump <= a_mono * (1 + 2e-3)
    case_file = tmp_path / "ring5.toml"
    from symdfl.data.synthetic import synthetic_case_text
    case_file.write_text(synthetic_case_text(5))
    cert = write_certificate(case, "designed", K, r.P, r.tau, chans, 1.0, tmp_path / "c.json",
                             case_file)
    proved = verify(cert, case_path=case_file)        # raises Rejected if any check fails
    assert proved["alpha"] == 1 and proved["structure"].startswith("block")


def test_a_12_machine_case_is_certified_in_the_lumped_form_and_checked_exactly(tmp_path):
    """From 11 machines on ``certify`` solves the lumped form; the certificate it writes is a
    per-channel one that the exact (rational) checker accepts from the case file alone."""
    from symdfl.certification.certify import certify
    from symdfl.certification.proofcheck import verify
    from symdfl.control.robust import design_case
    from symdfl.data.load import loads_case
    from symdfl.data.synthetic import synthetic_case_text
    text = synthetic_case_text(12)
    vs = [m.v if m.solvable else m.nearest["v"] for m in design_case(loads_case(text)).machines]
    assert "v = 0.05" in text
    f = tmp_path / "s12.toml"
    f.write_text(text.replace("v = 0.05", f"v = {0.9 * min(vs)!r}"))
    case = symdfl_load(f)
    r = certify(case, "designed", out=tmp_path / "c.json", case_file=f)
    assert r.lmi_form == "lumped" and r.feasible and r.alpha_star > 1 and r.certificate
    assert r.to_json()["lmi_form"] == "lumped"
    proved = verify(tmp_path / "c.json", case_path=f)
    assert proved["structure"] == "block-diagonal" and proved["alpha"] == 1


def symdfl_load(path):
    from symdfl.data.load import load_case
    return load_case(path)


def test_exact_definiteness_check_by_components_agrees_with_eigenvalues():
    """The checker decides M > 0 block by block (connected components of the nonzero pattern);
    on 200 random symmetric matrices made of scattered blocks (a permutation of a block-diagonal
    matrix, some blocks indefinite) it agrees with numpy's eigenvalues and names a row of a
    failing block."""
    from fractions import Fraction
    from symdfl.certification.proofcheck import is_positive_definite
    rng = np.random.default_rng(5)
    for _ in range(200):
        sizes = rng.integers(1, 5, size=rng.integers(1, 5))
        n = int(sizes.sum())
        D = np.zeros((n, n))
        k, bad_rows = 0, set()
        for sz in sizes:
            X = rng.integers(-3, 4, size=(sz, sz)).astype(float)
            B = X @ X.T + np.eye(sz) * rng.choice([-2.0, 0.5, 3.0])
            D[k:k + sz, k:k + sz] = B
            if np.linalg.eigvalsh(B).min() <= 1e-9:
                bad_rows |= set(range(k, k + sz))
            k += sz
        perm = rng.permutation(n)
        M = D[np.ix_(perm, perm)]
        ok, row = is_positive_definite([[Fraction(int(v * 2), 2) for v in r] for r in M])
        assert ok == (not bad_rows)
        if not ok:
            assert perm[row] in bad_rows


def test_an_inaccurate_machine_inequality_candidate_is_checked_not_trusted(case, monkeypatch):
    """Clarabel's 'optimal_inaccurate' on a per-machine inequality: the candidate P is checked
    by eigenvalues like an accurate one (a true inequality holds, a false one does not), no
    exception."""
    import cvxpy as cp
    from symdfl.certification.machine import machine_inequality
    from symdfl.control.robust import design_case
    orig = cp.Problem.solve

    def inaccurate(self, *a, **k):
        orig(self, *a, **k)
        self._status = "optimal_inaccurate"
    des = design_case(case, search=False)
    m = des.machines[0]
    A, B = lmi.certification_data(case, des.K)[4:6]
    honest = machine_inequality(A[0], B[0], des.K[0], v=m.v, Bbar33=m.Bbar33, W=m.W)
    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    got = machine_inequality(A[0], B[0], des.K[0], v=m.v, Bbar33=m.Bbar33, W=m.W)
    assert bool(got[0]) and bool(honest[0])
    bad = machine_inequality(A[0], B[0], 0 * des.K[0], v=m.v, Bbar33=m.Bbar33, W=m.W)
    assert not bad[0]
