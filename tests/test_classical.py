"""Classical machines (issue 16: PSS/E GENCLS): constant E' behind x'_d, not excited, mixed with
flux-decay machines through the whole pipeline.  The mixed case is the built-in 39-bus case
with two of its machines (G30, G35) made classical."""

import json
import re
from dataclasses import replace
import subprocess
import sys

import numpy as np
import pytest

import symdfl
from symdfl.errors import DataError

CLASSICAL = ("G30", "G35")
FLUX_ONLY = re.compile(r"\s*(xd|Td0_p|kc|xad|Ef_min|Ef_max|saturation)\s*=")


def make_classical(text: str, names) -> str:
    """The case text with machines ``names`` classical (their design tables removed)."""
    out = []
    for block in re.split(r"(?m)^(?=\[)", text):
        m = re.match(r'\[\[machine\]\]\s*\nname = "([^"]+)"', block)
        if m and m.group(1) in names:
            keep = [ln for ln in block.splitlines() if not FLUX_ONLY.match(ln)]
            block = "\n".join(keep[:2] + ['model = "classical"'] + keep[2:]) + "\n"
        d = re.match(r"\[design\.machine\.([^\]]+)\]", block)
        if d and d.group(1) in names:
            continue
        out.append(block)
    return "".join(out)


@pytest.fixture(scope="module")
def text39():
    from symdfl.data.load import builtin_case_path
    return builtin_case_path("ieee39").read_text()


@pytest.fixture(scope="module")
def mixed(text39):
    return symdfl.loads_case(make_classical(text39, CLASSICAL), "ieee39-classical.toml")


def test_parsed_classical_machine(mixed):
    m = {x.name: x for x in mixed.machines}
    assert mixed.classical_names == CLASSICAL
    assert m["G30"].classical and m["G30"].xd == m["G30"].xd_p == 0.031
    assert m["G30"].Td0_p == float("inf") and not m["G31"].classical


@pytest.mark.parametrize("edit, field, words", [
    ('model = "classical"\nTd0_p = 5.0', "Td0_p", "only H, D and xd_p"),
    ('model = "gencls"', "model", "unknown machine model"),
])
def test_classical_bad_input(text39, edit, field, words):
    text = make_classical(text39, ("G30",)).replace('model = "classical"', edit, 1)
    with pytest.raises(DataError, match=words) as exc:
        symdfl.loads_case(text, "x.toml")
    assert "x.toml" in str(exc.value) and field in str(exc.value)


def test_design_table_of_a_classical_machine_is_refused(text39):
    text = make_classical(text39, ("G30",)) + "\n[design.machine.G30]\nQ = [1, 1, 1]\nPe_max = 3\n"
    with pytest.raises(DataError, match="G30.*not excited"):
        symdfl.loads_case(text.replace("[design.machine.G30]", "[design.machine.G30]", 1), "x.toml")


def test_power_flow_and_network_do_not_depend_on_the_model(text39, mixed):
    """A classical machine's E' and angle are the flux-decay machine's E'_q and delta (both sit
    behind x'_d); only E_f changes (E' itself, since E_q = E'_q)."""
    base = symdfl.load_case("ieee39")
    a = symdfl.solve_power_flow(base, base.operating_points[0])
    b = symdfl.solve_power_flow(mixed, mixed.operating_points[0])
    assert np.allclose(a.delta0, b.delta0, atol=1e-12) and np.allclose(a.Eq_p0, b.Eq_p0, atol=1e-12)
    k = [mixed.machine_names.index(nm) for nm in CLASSICAL]
    assert np.allclose(b.Ef0[k], b.Eq_p0[k], atol=1e-12)


@pytest.mark.parametrize("controller", ["none", "robust", "lqr", "avr_pss"])
def test_classical_flux_stays_constant(mixed, controller):
    """Through a fault, every controller: the classical machines' E'_q does not move (exactly:
    its derivative is multiplied by 0), the flux-decay machines' does."""
    tr = symdfl.simulate(mixed, "L16-17@16", controller, t_end=1.5)
    k = [mixed.machine_names.index(nm) for nm in CLASSICAL]
    assert np.array_equal(tr.Eq_p[:, k], np.broadcast_to(tr.Eq_p[0, k], tr.Eq_p[:, k].shape))
    others = [i for i in range(mixed.n) if i not in k]
    assert np.ptp(tr.Eq_p[:, others], axis=0).min() > 1e-4


@pytest.mark.parametrize("controller", ["none", "robust"])
def test_mixed_case_against_the_reference(mixed, controller):
    """The generated-code run against the independent numpy + Radau reference (its own
    classical-machine branch): delta within 1e-6 rad over 2 s."""
    from symdfl.control.controllers import controller_gains
    from symdfl.grid.stages import prepare
    from symdfl.sim.reference import reference_run
    prep = prepare(mixed, "L16-17@16")
    tr = symdfl.simulate(mixed, "L16-17@16", controller, t_end=2.0, prepared=prep)
    X = reference_run(mixed, prep, controller, controller_gains(mixed, controller), tr.v0, tr.t)
    assert np.abs(X[:, :mixed.n] - tr.delta).max() < 1e-6


def test_classical_is_the_limit_of_a_slow_flux(mixed):
    """Constant E_f: a flux-decay machine with T'd0 = 1e6 s moves its E'_q by ~(E_f - E_q) t / T'd0
    ~ 1e-6 p.u. in 1 s, so its angles agree with the classical machine's to ~1e-5 rad (an
    independent model of the same limit)."""
    base = symdfl.load_case("ieee39")           # T'd0 = 1e6 s is outside the file's limits
    slow = replace(base, machines=tuple(replace(m, Td0_p=1e6) if m.name in CLASSICAL else m
                                        for m in base.machines))
    a = symdfl.simulate(mixed, "L16-17@16", "none", t_end=1.0, method="rk4")
    b = symdfl.simulate(slow, "L16-17@16", "none", t_end=1.0, method="rk4")
    assert a.t.shape == b.t.shape
    err = np.abs(a.delta - b.delta).max()
    assert err < 1e-4, err
    assert np.abs(a.delta - a.delta[0]).max() > 0.05       # the fault does move them


def test_design_skips_classical_machines(mixed):
    res = symdfl.design(mixed)
    by = {m.name: m for m in res.machines}
    assert all(by[nm].model == "classical" and np.all(by[nm].K == 0) for nm in CLASSICAL)
    assert all(m.solvable and m.P is not None for m in res.machines if m.model != "classical")
    # a classical E'_q is constant: no flux channel from it enters any design
    k = [mixed.machine_names.index(nm) for nm in CLASSICAL]
    assert np.all(np.array(res.channels["p1 (flux, g1ij = sin delta_ij)"])[:, k] == 0)
    js = res.to_json()["machines"][k[0]]
    assert js["v"] is None and js["model"] == "classical"
    json.dumps(res.to_json(), allow_nan=False)


def test_certificate_is_not_attempted(mixed):
    r = symdfl.certify(mixed, "designed")
    assert not r.feasible and "G30, G35 are classical" in r.not_covered
    assert r.to_json()["lmi_form"] == "none"


def test_modes_leave_the_constant_flux_out(mixed):
    ev = symdfl.modes(mixed, "robust")
    assert len(ev) == 3 * mixed.n - len(CLASSICAL)
    assert max(e["re"] for e in ev) < 0


def test_audit_passes_and_names_classical_machines(mixed):
    r = symdfl.audit(mixed, points=200)
    assert r.passed and r.classical == list(CLASSICAL)
    assert {i.machine for i in r.identities}.isdisjoint(CLASSICAL)


def test_fault_proof_refuses_a_mixed_case(mixed):
    from symdfl.certification.clearing import certify_fault
    with pytest.raises(DataError, match="G30, G35 are classical"):
        certify_fault(mixed, "L16-17@16", "robust", 0.1)


def test_cli_certify_exit_and_json(tmp_path, mixed, text39):
    p = tmp_path / "mixed.toml"
    p.write_text(make_classical(text39, CLASSICAL))
    r = subprocess.run([sys.executable, "-m", "symdfl.cli", "certify", str(p), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 4, r.stderr
    d = json.loads(r.stdout)
    assert d["feasible"] is False and "not covered" in d["not_covered"] and d["assumptions"] == []


def test_main_job_on_a_mixed_case(tmp_path, text39):
    """The main job on the mixed case (one scenario): the design table names the classical
    machines, the certification section says why there is no certificate, every controller is
    simulated and has a CCT row."""
    from pathlib import Path
    case = symdfl.loads_case(make_classical(text39, CLASSICAL), "mixed.toml")
    case = replace(case, scenarios=(case.scenario("L16-17@16"),))
    report = Path(symdfl.run(case, tmp_path / "rep", audit_points=100)).read_text()
    assert "| G30 | - | classical (not excited) |" in report
    assert "not covered: G30, G35 are classical" in report
    cct = report.split("## Critical clearing times")[1].split("\n\n")[2]
    assert cct.splitlines()[0].startswith("| scenario | robust |") and "L16-17@16" in cct
