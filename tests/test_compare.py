"""symdfl compare: metrics against the trajectories they summarize, verdict, CLI."""

import json
import subprocess
import sys

import numpy as np

from symdfl.analysis.compare import VT_BAND, run_metrics
from symdfl.report.compare_report import verdict
from symdfl.sim.simulate import simulate


def test_metrics_are_those_of_the_trajectory(case):
    tr = simulate(case, "case1", "avr_pss")
    r = run_metrics(tr, case)
    assert r["stable"]
    assert abs(r["peak_swing_deg"] - np.degrees(np.abs(tr.delta - tr.delta[0]).max())) < 1e-9
    assert abs(r["Ef_peak_pu"] - np.abs(tr.Ef).max()) < 1e-12
    # after the recovery time every V_t stays in the band; just before it, some V_t is outside
    t_open = tr.events[1]
    assert r["Vt_recovery_s"] > 0
    t_rec = t_open + r["Vt_recovery_s"]
    dev = np.abs(tr.Vt - tr.Vt[0]).max(axis=1)
    assert np.all(dev[tr.t >= t_rec] <= VT_BAND)
    assert dev[(tr.t < t_rec) & (tr.t >= t_open)].max() > VT_BAND


def test_unstable_run_has_no_recovery_or_settling(case):
    r = run_metrics(simulate(case, "case1", "none"), case)
    assert not r["stable"] and r["Vt_recovery_s"] is None and r["settling_time_s"] is None


def _row(s, c, stable, cct, vt=1.0):
    return {"scenario": s, "controller": c, "stable": stable, "cct_s": cct, "peak_swing_deg": 10.0,
            "Vt_recovery_s": vt}


def test_verdict_names_where_robust_loses():
    rows = [_row("a", "robust", False, 0.1, None), _row("a", "avr", True, 0.2),
            _row("b", "robust", True, 0.30), _row("b", "avr", True, 0.35),
            _row("c", "robust", True, 0.30, None), _row("c", "avr", True, 0.20)]
    text = "\n".join(verdict(rows, ["robust", "avr"]))
    assert "unstable where a baseline is stable: a (stable with avr)" in text
    assert "b (0.300 s vs 0.350 s with avr)" in text
    assert "while a baseline's is: c" in text


def test_cli_compare_json(tmp_path):
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "compare", "--scenarios", "case1",
                        "--controllers", "robust,none", "--no-cct", "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)["rows"]
    assert [(r["scenario"], r["controller"]) for r in rows] == [("case1", "robust"), ("case1", "none")]
    for k in ("stable", "cct_s", "peak_swing_deg", "settling_time_s", "Ef_time_at_limit_s",
              "Vt_recovery_s"):
        assert k in rows[0]
    assert (tmp_path / "figures" / "compare_case1.png").stat().st_size > 10_000
    md = (tmp_path / "compare.md").read_text()
    assert "| case1 | none |" in md
    # each run says which integrator ran it (auto: Rodas4 with the DFL laws, RK4 with constant E_f)
    assert [r["integrator"] for r in rows] == ["rodas4", "rk4"]
    assert "Integrators (symdfl/sim/simulate.py, `auto`: up to 12 machines per controller as " \
           "measured, AUTO_METHOD; above, Rodas4 where the loop is stiff for RK4): " \
           "robust: rodas4; none: rk4." in md


def test_cli_compare_bad_controller():
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "compare", "--controllers", "robust,pid"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "unknown controller 'pid'" in p.stderr
