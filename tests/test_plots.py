"""The figures: a signal that jumps at an event is drawn with a break there, not a slant."""

import numpy as np
import pytest

import symdfl
from symdfl.report.plots import JUMPING, broken_at_events, plot_trajectory


def _segments_across(t, y, te):
    """Drawn segments (both ends finite) that start before the event and end at or after it."""
    ok = np.isfinite(y)
    return [k for k in range(t.size - 1) if ok[k] and ok[k + 1] and t[k] < te <= t[k + 1]]


def test_a_jumping_signal_gets_one_break_before_each_event():
    t = np.array([0.0, 0.05, 0.1, 0.15, 0.3, 0.31])
    y = np.column_stack([t, 2 * t])
    tb, yb = broken_at_events(t, y, [0.0, 0.1, 0.2, 0.5], "Pe")
    # a break before 0.1 (a sample at the event) and before 0.2 (between samples); none at 0
    # (the first sample) or 0.5 (after the last)
    assert tb.size == t.size + 2
    assert np.isnan(yb[2]).all() and np.isnan(yb[5]).all()
    np.testing.assert_array_equal(yb[np.isfinite(yb[:, 0])], y)
    assert np.all(np.diff(tb) >= 0)
    for te in (0.1, 0.2):
        assert not _segments_across(tb, yb[:, 0], te)
    tc, yc = broken_at_events(t, y, [0.1], "delta")      # a state is continuous: not broken
    np.testing.assert_array_equal(tc, t)
    np.testing.assert_array_equal(yc, y)


@pytest.mark.parametrize("method", ["dopri5", "rk4"])
def test_a_run_s_jumps_are_not_drawn_as_slants(method, tmp_path):
    case = symdfl.load_case()
    tr = symdfl.simulate(case, "case1", "avr", method=method)
    assert tr.stable and len(tr.events) >= 2
    for key in JUMPING:
        y = getattr(tr, key)[:, 0]
        before = sum(len(_segments_across(tr.t, y, te)) for te in tr.events if te > tr.t[0])
        assert before >= 1                          # the plain line would cross the events
        tb, yb = broken_at_events(tr.t, y, tr.events, key)
        for te in tr.events:
            assert not _segments_across(tb, yb, te), (key, te)
    png = plot_trajectory(tr, tmp_path / "run.png")
    assert png.stat().st_size > 10_000


def test_the_main_job_s_runs_and_figures_are_the_same_on_workers_and_in_one_process(
        tmp_path, monkeypatch):
    """The main job simulates and plots each run as a job on worker processes: the runs'
    summaries, in order, and the figures' names must be those of one process."""
    from dataclasses import replace
    from symdfl import parallel
    from symdfl.report.mainjob import stage_simulations
    case = symdfl.load_case()
    case = replace(case, scenarios=case.scenarios[:2])
    (tmp_path / "a" / "figures").mkdir(parents=True)
    (tmp_path / "b" / "figures").mkdir(parents=True)
    spread = stage_simulations(case, ["paper", "avr"], None, tmp_path / "a")
    monkeypatch.setattr(parallel, "default_workers", lambda jobs: 1)
    alone = stage_simulations(case, ["paper", "avr"], None, tmp_path / "b")
    assert [r[:2] for r in spread.runs] == [(s.name, c) for s in case.scenarios
                                             for c in ("paper", "avr")]
    def timeless(sims):                     # a run's summary holds its own wall time
        return [(sc, c, {k: v for k, v in s.items() if k != "wall_time_s"}, fig)
                for sc, c, s, fig in sims.runs]
    assert timeless(spread) == timeless(alone) and spread.controllers == alone.controllers
    for r in spread.runs:
        assert (tmp_path / "a" / "figures" / r[3]).stat().st_size > 10_000
