"""Critical clearing time by bisection."""

import json
import subprocess
import sys

import pytest

from symdfl.analysis.cct import CCT_TOL, batch, critical_clearing_time, with_duration
from symdfl.report.cct_report import write_cct_table
from symdfl.errors import DataError
from symdfl.sim.simulate import simulate
from symdfl.grid.stages import prepare


def _stable(case, sc, ctl, d):
    s = with_duration(case.scenario(sc), d)
    return simulate(case, sc, ctl, prepared=prepare(case, s)).stable


@pytest.mark.parametrize("controller", ["none", "paper"])
def test_cct_brackets_the_stability_boundary(case, controller):
    r = critical_clearing_time(case, "case1", controller)
    cct = r["cct_s"]
    assert cct is not None
    assert _stable(case, "case1", controller, cct)
    assert not _stable(case, "case1", controller, cct + 2 * CCT_TOL)
    # consistent with the scenario's own clearing after 0.15 s (paper: Figs. 2 and 7)
    assert (cct >= 0.15) == r["stable_at_scenario"]


def test_cct_beyond_range_is_not_a_number(case):
    r = critical_clearing_time(case, "case2", "paper", d_max=0.5)
    assert r["cct_s"] is None and "beyond the range" in r["note"]


def test_with_duration_keeps_the_reclose_interval(case):
    s = with_duration(case.scenario("case1"), 0.3)
    assert s.fault.t_open == pytest.approx(0.4) and s.fault.t_reclose == pytest.approx(1.15)


def test_bad_tolerance(case):
    with pytest.raises(DataError, match="need 0 < tol < d_max"):
        critical_clearing_time(case, "case1", "none", tol=2.0)


def test_batch_table_and_cli(case, tmp_path):
    rows = batch(case, ["none"], workers=2, scenarios=["case1", "case4"])
    write_cct_table(rows, tmp_path)
    assert [r["scenario"] for r in rows] == ["case1", "case4"]
    assert (tmp_path / "cct.csv").read_text().splitlines()[0] == "scenario,controller,cct_s,stable_at_scenario,note"
    assert "| case1 | none |" in (tmp_path / "cct.md").read_text()
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", "--scenario", "case1",
                        "--controller", "none", "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)["cct"][0]
    assert set(d) >= {"scenario", "controller", "cct_s", "stable_at_scenario"}
    assert d["cct_s"] == rows[0]["cct_s"]
    bad = subprocess.run([sys.executable, "-m", "symdfl.cli", "cct", "--all", "--controllers", "pss"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown controller 'pss'" in bad.stderr


def test_synthetic_cases_solve_their_power_flow():
    """The scaling benchmark's synthetic networks are solvable at any size it uses."""
    import numpy as np
    from symdfl.grid.powerflow import solve_power_flow
    from symdfl.data.synthetic import synthetic_case
    for n in (2, 5, 12):
        c = synthetic_case(n)
        op = solve_power_flow(c, c.operating_points[0])
        np.testing.assert_allclose(op.Pe0, 0.8, atol=1e-10)
