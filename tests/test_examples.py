"""The example scripts run and assert what they reproduce (SYMDFL_TEST_EXAMPLES=1)."""

import runpy
import sys
from pathlib import Path

EX = Path(__file__).resolve().parents[1] / "examples"


def test_paper_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("SYMDFL_TEST_EXAMPLES", "1")
    monkeypatch.setattr(sys, "argv", ["paper_figures.py", "--out", str(tmp_path)])
    runpy.run_path(str(EX / "paper_figures.py"), run_name="__main__")
    names = sorted(p.name for p in tmp_path.glob("fig*.png"))
    assert names == [f"fig{k:02d}.png" for k in range(2, 14)]
    assert all(p.stat().st_size > 10_000 for p in tmp_path.glob("fig*.png"))


def test_riccati_reading(capsys):
    runpy.run_path(str(EX / "riccati_reading.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "spec           no stabilizing solution" in out
    assert "every one with s = +1 (the printed sign) has no solution: True" in out


def test_certified_cct_figure(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["certified_cct.py", "--out", str(tmp_path)])
    runpy.run_path(str(EX / "certified_cct.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "certified CCT 0.156 s" in out and "re-checked: True" in out
    assert (tmp_path / "certified_cct.png").stat().st_size > 10_000
