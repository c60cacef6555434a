"""Robustness study: reproducible with a seed, every controller, honest counts."""

import json
import subprocess
import sys

from symdfl.analysis.study import draw, sample_case, study


def test_same_seed_same_study(case):
    a = study(case, samples=12, seed=5, controllers=["none", "paper"], workers=2)
    b = study(case, samples=12, seed=5, controllers=["none", "paper"], workers=1)
    def key(r):
        return json.dumps({k: r[k] for k in ("scenario", "load", "location", "line_change")})
    assert sorted(map(key, a["rows"])) == sorted(map(key, b["rows"]))
    assert a["summary"]["controllers"] == b["summary"]["controllers"]
    s = a["summary"]
    assert s["simulated"] + s["skipped"] == 12
    assert 0.0 <= s["controllers"]["paper"]["stable_fraction"] <= 1.0


def test_study_runs_the_case_it_is_given():
    """The workers receive the Case object: a study of wscc9 draws wscc9's scenarios (the
    workers used to reload the built-in wang1997 from a case name of None)."""
    from symdfl.data.load import load_case
    c = load_case("wscc9")
    r = study(c, samples=4, seed=1, controllers=["none"], workers=2)
    names = {sc.name for sc in c.scenarios}
    assert len(r["rows"]) == 4 and all(row["scenario"] in names for row in r["rows"])


def test_sample_changes_what_it_says(case):
    import numpy as np
    s = draw(case, np.random.default_rng(3))
    s["line_change"] = ["L13", 1.2]
    c, name = sample_case(case, s)
    sc = c.scenario(name)
    base = case.scenario(s["scenario"])
    assert sc.fault.location == s["location"]
    assert dict(sc.line_x)["L13"] == 1.2 * 0.53 or dict(sc.line_x)["L13"] == 1.2 * 0.7
    spec = c.operating_point(sc.operating_point)
    np.testing.assert_allclose(spec.Pm, np.array(case.operating_point(base.operating_point).Pm) * s["load"])


def test_cli_study(tmp_path):
    p = subprocess.run([sys.executable, "-m", "symdfl.cli", "study", "--samples", "8", "--out",
                        str(tmp_path), "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["samples"] == 8
    assert (tmp_path / "study.png").stat().st_size > 10_000
    bad = subprocess.run([sys.executable, "-m", "symdfl.cli", "study", "--samples", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "--samples: must be at least 1" in bad.stderr
