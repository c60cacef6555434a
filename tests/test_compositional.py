"""Compositional certification (issue 17): one LMI per machine, an M-matrix coupling test, and
the lumped certificate with its stand-alone exact checker."""

import json
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from symdfl.certification import compositional as comp
from symdfl.certification import lmi
from symdfl.certification.certify import certify
from symdfl.certification.lumpedcheck import Rejected, check, round_up, verify
from symdfl.certification.proofcheck import payload_digest
from symdfl.control.robust import design_case
from symdfl.data.load import load_case, loads_case
from symdfl.data.synthetic import synthetic_case_text

ROOT = Path(__file__).resolve().parents[1]


def _synthetic(tmp_path, n: int):
    """A synthetic case at 0.9 x the smallest nearest solvable v, written to a file."""
    text = synthetic_case_text(n)
    vs = [m.v if m.solvable else m.nearest["v"] for m in design_case(loads_case(text)).machines]
    f = tmp_path / f"s{n}.toml"
    f.write_text(text.replace("v = 0.05", f"v = {0.9 * min(vs)!r}"))
    return load_case(f), f


@pytest.fixture(scope="module")
def ring5(tmp_path_factory):
    case, f = _synthetic(tmp_path_factory.mktemp("ring5"), 5)
    K = np.array([m.K for m in design_case(case, search=False).machines])
    return case, f, K


def test_decomposition_is_a_special_case_and_loses_little(ring5):
    """α* along the chain compositional <= lumped <= per-channel (each a restriction of the
    next); the decomposition loses under 10 % here (measured 6.0 % at n = 5)."""
    case, _, K = ring5
    data, _, _ = comp.case_lumped_data(case, K)
    a_comp = comp.compositional_alpha_star(data)
    Acl, G, Ns, *_ = lmi.certification_data(case, K)
    a_lump = lmi.alpha_star(Acl, G, Ns, n=case.n, lumped=True)
    a_pc = lmi.alpha_star(Acl, G, Ns, n=case.n)
    assert 0.9 * a_pc <= a_comp <= a_lump * (1 + 2e-3) <= a_pc * (1 + 4e-3)


def test_its_certificate_is_one_of_the_per_channel_lmi(ring5):
    """The lumped multipliers spread over the channels (τ_c = τ̂ g_c / T) satisfy the
    per-channel LMI of Theorem 3.1 assembled densely: an independent check of the lumped
    formulas (the Schur complements agree)."""
    case, _, K = ring5
    data, _, _ = comp.case_lumped_data(case, K)
    r = comp.solve_compositional(data, 1.0)
    assert r.feasible and 0 <= r.rho < 1
    Acl, G, Ns, *_ = lmi.certification_data(case, K)
    P = np.zeros((3 * case.n, 3 * case.n))
    for i in range(case.n):
        P[3 * i:3 * i + 3, 3 * i:3 * i + 3] = r.P[i]
    M = lmi.lmi_matrix(Acl, G, Ns, P, comp.per_channel_tau(data, r.tau), 1.0)
    d = 1 / np.sqrt(np.abs(np.diag(M)))
    assert np.linalg.eigvalsh(d[:, None] * M * d[None, :]).max() < -1e-9


def test_a_failed_local_test_names_the_machine():
    case = load_case("wang1997")
    r = certify(case, "paper", lmi_form="compositional")
    assert not r.feasible and r.lmi_status == "local test of machine G1: infeasible"


def test_the_coupling_test_is_what_closes_the_loop(ring5, monkeypatch):
    """Where the coupling matrix's spectral radius is not below 1 the verdict is 'not
    certified' by the coupling test, even if every local test holds."""
    case, _, K = ring5
    data, _, _ = comp.case_lumped_data(case, K)
    strong = comp.LumpedData(data.Acl, data.C, data.g, data.pi * 1e6, data.varpi)   # π only: not local
    r = comp.solve_compositional(strong, 1.0)
    assert not r.feasible and r.status == "coupling test" and r.rho >= 1


def test_certify_compositional_writes_a_certificate_the_exact_checker_accepts(ring5, tmp_path):
    case, f, _ = ring5
    r = certify(case, "designed", out=tmp_path / "c.json", case_file=f, lmi_form="compositional")
    assert r.lmi_form == "compositional" and r.feasible and r.certificate
    assert 0 <= r.to_json()["coupling_rho"] < 1
    proved = verify(tmp_path / "c.json", case_path=f)
    assert proved["alpha"] == 1 and proved["size"] == 5
    assert "VALID" in check(tmp_path / "c.json", case_path=f)


def test_auto_keeps_the_per_channel_lmi_for_small_cases():
    from symdfl.certification.certify import lmi_form_for
    assert [lmi_form_for(n) for n in (2, 10, 11, 39, 40, 500)] == \
        ["per-channel", "per-channel", "lumped", "lumped", "compositional", "compositional"]
    with pytest.raises(Exception, match="lmi_form: one of"):
        lmi_form_for(5, "sparse")


def test_round_up_is_outward_and_tight():
    rng = np.random.default_rng(3)
    for _ in range(300):
        q = Fraction(int(rng.integers(1, 10 ** 12)), int(rng.integers(1, 10 ** 12))) * \
            Fraction(10) ** int(rng.integers(-30, 30))
        u = round_up(q)
        assert q <= u <= q * (1 + Fraction(1, 2 ** 62))
        assert u.denominator & (u.denominator - 1) == 0            # a dyadic rational
    assert round_up(Fraction(0)) == 0 and round_up(Fraction(3, 4)) == Fraction(3, 4)


# --- the certificate file: tampering and malformed input -------------------------------------

@pytest.fixture(scope="module")
def cert_dir(ring5, tmp_path_factory):
    case, f, _ = ring5
    d = tmp_path_factory.mktemp("lumped")
    shutil.copy(f, d / "case.toml")
    certify(load_case(d / "case.toml"), "designed", out=d / "c.json", case_file=d / "case.toml",
            lmi_form="compositional")
    return d


def _edited(cert_dir, tmp_path, edit, *, redigest=True):
    cert = json.loads((cert_dir / "c.json").read_text())
    edit(cert)
    if redigest:
        cert["digest"] = payload_digest(cert)
    shutil.copy(cert_dir / "case.toml", tmp_path / "case.toml")
    cert["case"]["file"] = "case.toml"
    if redigest:
        cert["digest"] = payload_digest(cert)
    p = tmp_path / "c.json"
    p.write_text(json.dumps(cert))
    return p


def _set(path, value):
    def edit(c):
        obj = c
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value
    return edit


@pytest.mark.parametrize("edit, message", [
    (_set(["blocks", 0, "P", 2, 2], "-1"), "machine G0: P is not positive definite"),
    (_set(["blocks", 2, "tau", 1], "1/1000000000000"), "machine G2: its block of the LMI"),
    (_set(["blocks", 1, "tau", 2], "-1"), "machine G1: a multiplier is not positive"),
    (_set(["alpha"], "1000"), "its block of the LMI is not negative definite"),
    (_set(["gains", "K", 0, 2], "0"), "machine G0: its block"),
])
def test_tampered_numbers_fail_the_math_at_the_machine_named(cert_dir, tmp_path, edit, message):
    with pytest.raises(Rejected, match=message):
        check(_edited(cert_dir, tmp_path, edit))


def test_the_untampered_copy_passes_and_an_edit_without_digest_fails(cert_dir, tmp_path):
    assert "VALID" in check(_edited(cert_dir, tmp_path, lambda c: None))
    with pytest.raises(Rejected, match="integrity check failed"):
        check(_edited(cert_dir, tmp_path, _set(["blocks", 0, "tau", 0], "1"), redigest=False))


def test_an_edited_case_file_is_detected(cert_dir, tmp_path):
    p = _edited(cert_dir, tmp_path, lambda c: None)
    text = (tmp_path / "case.toml").read_text()
    (tmp_path / "case.toml").write_text(text.replace("Td0_uncertainty = 0.1", "Td0_uncertainty = 0.05"))
    with pytest.raises(Rejected, match="case check failed: sha256"):
        check(p)


@pytest.mark.parametrize("edit, message", [
    (lambda c: c.pop("blocks"), "field blocks is missing"),
    (lambda c: c["blocks"].reverse(), "one block per machine"),
    (lambda c: c["blocks"].pop(), "one block per machine"),
    (_set(["blocks", 0, "P"], [[1, 0], [0, 1]]), "blocks\\[0\\].P must be a 3 x 3 array"),
    (_set(["blocks", 0, "tau"], "1"), "field blocks\\[0\\].tau has the wrong type"),
    (_set(["blocks", 0, "tau", 0], "1/0"), "not a rational number"),
    (_set(["blocks", 0, "tau", 0], "9" * 20000), "a number of 20000 characters"),
    (_set(["blocks", 0, "tau", 0], True), "expected a number"),
    (_set(["alpha"], 1.5), "field alpha has the wrong type"),
    (_set(["alpha"], "0"), "alpha must be > 0"),
    (_set(["lmi_version"], "wgh97-lumped-v0"), "unknown format or LMI version"),
])
def test_malformed_certificates_are_one_line_rejections(cert_dir, tmp_path, edit, message):
    with pytest.raises(Rejected, match=message):
        check(_edited(cert_dir, tmp_path, edit))


def test_check_proof_and_the_standard_library_checker_dispatch_on_the_version(cert_dir, tmp_path):
    p = _edited(cert_dir, tmp_path, lambda c: None)
    cli = subprocess.run([sys.executable, "-m", "symdfl.cli", "check-proof", str(p)],
                         capture_output=True, text=True)
    assert cli.returncode == 0 and "VALID" in cli.stdout and "lumped" in cli.stdout, cli.stdout + cli.stderr
    std = subprocess.run([sys.executable, "-S", str(ROOT / "proofs" / "check.py"), str(p),
                          str(ROOT / "proofs" / "wang1997_paper.json")], capture_output=True, text=True)
    assert std.returncode == 0 and std.stdout.count("VALID") == 2, std.stdout + std.stderr
    bad = _edited(cert_dir, tmp_path, _set(["alpha"], "1000"))
    std = subprocess.run([sys.executable, "-S", str(ROOT / "proofs" / "check.py"), str(bad)],
                         capture_output=True, text=True)
    assert std.returncode == 1 and "REJECTED" in std.stdout and "Traceback" not in std.stderr


def test_the_lumped_checker_uses_the_standard_library_only():
    import ast
    tree = ast.parse((ROOT / "symdfl" / "certification" / "lumpedcheck.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.module in {"__future__", "fractions", "pathlib", "certparse"}, node.module
        elif isinstance(node, ast.Import):
            raise AssertionError(f"import {node.names[0].name}")


def test_cli_certify_no_audit_and_the_form_in_json_and_text(ring5):
    _, f, _ = ring5
    run = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", str(f), "--lmi-form",
                          "compositional", "--no-audit", "--json"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["assumptions"] is None and out["lmi_form"] == "compositional"
    assert out["feasible"] and 0 <= out["coupling_rho"] < 1 and out["alpha_star"] > 1
    txt = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", str(f), "--lmi-form",
                          "compositional", "--no-audit"], capture_output=True, text=True)
    assert "compositional LMI): CERTIFIED" in txt.stdout and "not audited (--no-audit" in txt.stdout
    assert "spectral radius" in txt.stdout
    bad = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", str(f), "--lmi-form",
                          "sparse"], capture_output=True, text=True)
    assert bad.returncode == 2 and "invalid choice: 'sparse'" in bad.stderr


def test_threads_give_the_same_certificate(ring5):
    """Each thread solves with its own parametrized problem: four at once equal one alone."""
    from concurrent.futures import ThreadPoolExecutor
    case, _, K = ring5
    data, _, _ = comp.case_lumped_data(case, K)
    alone = comp.solve_compositional(data, 1.3)
    with ThreadPoolExecutor(4) as ex:
        runs = list(ex.map(lambda a: comp.solve_compositional(data, a), [1.3] * 4))
    for r in runs:
        assert r.feasible == alone.feasible and r.rho == alone.rho
        np.testing.assert_array_equal(r.P, alone.P)
        np.testing.assert_array_equal(r.tau, alone.tau)


def test_the_audit_channels_expanded_equal_the_derived_graph():
    """The hypotheses' audit evaluates Gamma_delta, Gamma_E as an SX expansion of the derived
    MX graph (faster); both give the same numbers at random points."""
    from symdfl.analysis.hypotheses import channel_function
    from symdfl.symbolic.dfl import derive_core
    n, N = 6, 5
    comp, ch = derive_core(n).compensated, channel_function(n)
    assert ch.is_a("SXFunction")
    rng = np.random.default_rng(1)
    G, B = rng.normal(size=(n + 1, n + 1)), rng.normal(size=(n + 1, n + 1))
    kw = dict(x=rng.normal(size=(3 * n, N)), v=np.zeros((n, N)),
              mach_plant=rng.uniform(0.5, 2, (n, comp.size2_in(2))),
              mach_law=rng.uniform(0.5, 2, (n, comp.size2_in(3))), G=G + G.T, B=B + B.T,
              e_inf=[1.0, 0.1])
    a, b = comp.map(N)(**kw), ch.map(N)(**kw)
    for k in ("Gamma_delta", "Gamma_E"):
        np.testing.assert_allclose(np.asarray(b[k]), np.asarray(a[k]), rtol=1e-12, atol=1e-12)


def test_a_certificate_of_a_built_in_case_is_checked_wherever_it_is_moved(tmp_path):
    """The certificate names its case file by a relative path; moved without it, a built-in
    case is found by name (its sha256 still compared), a missing one is named."""
    (tmp_path / "a").mkdir()
    r = certify(load_case("wscc9"), "designed", out=tmp_path / "a" / "c.json", lmi_form="compositional")
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    shutil.copy(r.certificate, moved / "c.json")
    assert "VALID" in check(moved / "c.json")
    shutil.copy(ROOT / "proofs" / "wang1997_paper.json", moved / "p.json")
    from symdfl.certification.proofcheck import check as check_per_channel
    assert "VALID" in check_per_channel(moved / "p.json")
    cert = json.loads((moved / "c.json").read_text())
    cert["case"]["file"] = "../nowhere/mine.toml"
    cert["digest"] = payload_digest(cert)
    (moved / "d.json").write_text(json.dumps(cert))
    with pytest.raises(Rejected, match="case file .*mine.toml not found"):
        check(moved / "d.json")


def test_large_cases_skip_the_audit_unless_asked(ring5, monkeypatch, capsys):
    """Above AUDIT_MAX_N machines `certify` skips the hypotheses' audit (it simulates every
    scenario) and says so on stderr; --audit runs it (here with the limit lowered to 2 machines,
    so the 5-machine ring is "large")."""
    from symdfl.cli import main
    from symdfl.cli import commands
    _, f, _ = ring5
    monkeypatch.setattr(commands, "AUDIT_MAX_N", 2)
    assert main(["certify", str(f), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["assumptions"] is None
    assert "hypotheses' audit is skipped: 5 machines > 2" in cap.err
    assert main(["certify", str(f), "--json", "--audit"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["assumptions"] and "skipped" not in cap.err


def test_audit_and_no_audit_are_exclusive(ring5):
    _, f, _ = ring5
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", str(f), "--audit", "--no-audit"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "not allowed with argument" in p.stderr and "Traceback" not in p.stderr
