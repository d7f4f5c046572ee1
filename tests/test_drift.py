"""The tempo drift measured from the cycles (elltio.fitting.drift)."""

from __future__ import annotations

import numpy as np
import pytest

from elltio.fitting.drift import cycle_numbers, measure_drift


def test_a_cycle_whose_crossing_was_not_seen_counts_as_two():
    """Crossings every 1.05 s with one missing: numbered by the periods between them, the
    regressed mean period stays 1.05 s (numbered consecutively it came out 5 % long)."""
    c = np.delete(np.arange(20) * 1.05 + 0.3, 9)
    k = cycle_numbers(c, 1.05)
    assert k[8:11].tolist() == [8.0, 10.0, 11.0]
    assert np.polyfit(k, c, 1)[0] == pytest.approx(1.05, rel=1e-12)


def test_drift_of_a_recording_with_a_stride_held_at_its_top():
    """A steady 1.05 s rhythm held at its top for one stride (no crossing that stride): the
    mean period is the rhythm's, and the cycles' range reports no 2.1 s cycle."""
    period = 1.05
    t = np.arange(0.0, 21.0, 0.01)
    q = 0.5 + 0.4 * np.sin(2 * np.pi * t / period)
    q = np.where((t > 9.25 * period) & (t < 10.25 * period), 0.9, q) + np.random.default_rng(1).normal(0, 2e-3, t.size)
    drift, _ = measure_drift(t, q, 2 * np.pi / period, None, None)
    assert drift is not None and drift.index is not None and drift.index[-1] == drift.crossings_s.size
    assert drift.period_s == pytest.approx(period, rel=0.002)
    assert max(drift.to_dict(False)["period_range_s"]) < 1.1
