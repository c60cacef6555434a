"""The CLI end to end, as a user runs it."""

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "symdfl.cli", *args], capture_output=True, text=True)


def test_powerflow_json_contract():
    p = run("powerflow", "--json")
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    ops = data["operating_points"]
    assert [o["name"] for o in ops] == ["case1", "case2", "case3", "case4"]
    m = ops[0]["machines"][0]
    assert set(m) == {"name", "delta0_deg", "Eq_p0", "Ef0", "Pe0", "Qe0", "Vt"}
    assert abs(m["delta0_deg"] - 60.873) < 1e-3
    buses = data["buses"]                     # solved voltages of the first operating point
    assert [b["name"] for b in buses] == ["T1", "T2", "B1", "B2", "B3"]
    assert all(set(b) == {"name", "vm_pu", "va_deg"} for b in buses)
    assert abs(buses[0]["vm_pu"] - 1.0) < 1e-9 and abs(buses[4]["vm_pu"] - 1.0) < 1e-9  # Vt, V_inf


def test_simulate_outputs(tmp_path):
    csv, png = tmp_path / "r.csv", tmp_path / "r.png"
    p = run("simulate", "--scenario", "case2", "--controller", "paper", "--json",
            "--out", str(csv), "--plot", str(png))
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["stable"] is True and s["scenario"] == "case2" and s["controller"] == "paper"
    assert set(s["max_delta_dev_deg"]) == {"G1", "G2"}
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:7] == ["t", "delta_G1_deg", "omega_G1", "Pe_G1", "Vt_G1", "Ef_G1", "Eq_p_G1"]
    assert png.stat().st_size > 10_000


def test_simulate_integrator_flag():
    """--integrator forces one; the summary names it and counts its steps."""
    outs = {m: json.loads(run("simulate", "--scenario", "case1", "--controller", "robust",
                              "--t-end", "1", "--integrator", m, "--json").stdout)
            for m in ("rk4", "rodas4", "auto")}
    assert [outs[m]["integrator"] for m in ("rk4", "rodas4", "auto")] == ["rk4", "rodas4", "rodas4"]
    assert outs["rodas4"]["steps"] < outs["rk4"]["steps"] / 10
    for m in ("rodas4", "auto"):   # peak swings within 0.05 deg (sampling; measured 0.009)
        for g, v in outs["rk4"]["max_delta_dev_deg"].items():
            assert abs(outs[m]["max_delta_dev_deg"][g] - v) < 0.05


def test_simulate_needs_scenario():
    p = run("simulate")
    assert p.returncode == 2 and "--scenario: required" in p.stderr


def test_run_writes_report(tmp_path):
    p = run("run", "--out", str(tmp_path), "--points", "200")
    assert p.returncode == 0, p.stderr
    rep = (tmp_path / "report.md").read_text()
    for section in ("## Operating points", "## Derivation audit", "## Simulations"):
        assert section in rep
    assert "| case1 | none | **no**" in rep and "| case1 | paper | yes" in rep
    assert (tmp_path / "figures" / "case1_paper.png").is_file()


def test_run_on_a_subset_of_the_scenarios_skips_the_other_claims(tmp_path):
    """`run --scenarios case1,case2` ran everything and then failed (exit 2) at the paper's
    claims, which name scenarios outside the subset; now they are skipped and named."""
    p = run("run", "--out", str(tmp_path), "--points", "200", "--scenarios", "case1,case2")
    assert p.returncode == 0, p.stderr
    rep = (tmp_path / "report.md").read_text()
    assert "| case2 | paper | yes" in rep and "case3_l005" not in rep.split("## Against")[0]
    assert "Not run here (their scenarios are not among this run's): Figs. 10-11 (case3_l005)" in rep


@pytest.mark.parametrize("args, message", [
    (["modes", "--operating-point", "nope"], "no operating point named 'nope'"),
    (["cct"], "--scenario: required unless --all"),
    (["cct", "--scenario", "case1", "--controller", "pss"], "--controller: unknown controller 'pss'"),
    (["simulate", "--scenario", "case1", "--controller", "none", "--gains", "x.json"],
     "--gains: not with --controller none"),
    (["simulate", "--scenario", "nope"], "no scenario named 'nope'"),
    (["design", "--reading", "nope"], "invalid choice"),
    (["certify", "--gains", "paper-alt", "wscc9"], "the case has no alternative reading"),
    (["powerflow", "no_such_case.toml"], "no such case file"),
    (["synthesize", "--alpha", "0"], "--alpha: must be > 0"),
    (["study", "--samples", "-3"], "--samples: must be at least 1"),
    (["run", "--scenarios", "case1,nope"], "no scenario named 'nope'"),
    (["run", "--points", "0"], "--points: must be >= 1, got 0"),
    (["compare", "--scenarios", "nope", "--no-cct"], "no scenario named 'nope'"),
    (["simulate", "--scenario", "case1", "--controller", "avr", "--gains", "x.json"],
     "--gains: not with --controller avr"),
    (["simulate", "--scenario", "case1", "--integrator", "rk45"],
     "argument --integrator: invalid choice: 'rk45'"),
])
def test_cli_bad_input_is_one_clear_line(args, message):
    p = run(*args)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert message in p.stderr
    assert "Traceback" not in p.stderr
