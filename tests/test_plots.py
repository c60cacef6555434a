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
