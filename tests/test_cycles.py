"""Cycle segmentation: periods, amplitudes, holds, consistency, noise floor (seeded)."""

import math

import numpy as np
import pytest

from elltio.capture.demonstration import LSB_RAD, generate
from elltio.fitting.cycles import analyse_cycles, noise_floor, running_mid_range

RATE = 100.0


def clipped_sine(period=10.0, n_cycles=8, B=0.5, C=0.4, hi=None, lo=None, noise=0.0, seed=0, phase0=-0.3):
    t = np.arange(int(period * n_cycles * RATE)) / RATE
    q = B + C * np.sin(2 * math.pi * t / period + phase0)
    q = np.clip(q, -np.inf if lo is None else lo, np.inf if hi is None else hi)
    rng = np.random.default_rng(seed)
    return t, q + rng.normal(0.0, noise, t.size)


def analytic_hold(B, C, level, period):
    """Time per period the sine B + C sin spends above ``level``."""
    return (math.pi - 2 * math.asin((level - B) / C)) / (2 * math.pi / period)


def test_periods_amplitudes_and_holds_of_a_clipped_sine():
    B, C, hi, period = 0.5, 0.4, 0.75, 10.0
    t, q = clipped_sine(period, 8, B, C, hi=hi, noise=0.005, seed=1)
    res = analyse_cycles(t, q, sat_high=hi)
    assert res.n_cycles == 7  # 8 periods, partial cycles at both ends left out
    periods = np.array([c.period_s for c in res.cycles])
    assert np.all(np.abs(periods - period) < 0.05)
    assert res.consistency["period_s"]["cv"] < 0.005
    for c in res.cycles:
        assert c.amplitude_rad == pytest.approx((hi - (B - C)) / 2, abs=0.01)
        assert c.max_rad == pytest.approx(hi, abs=0.01)
        # within tol of the level: the true hold plus the short approach on each side
        assert c.hold_high_s == pytest.approx(analytic_hold(B, C, hi, period), abs=0.4)
        assert c.hold_low_s == pytest.approx(0.0, abs=0.15)  # an unheld turn is not a pause


def test_a_pause_at_an_end_without_a_known_level_is_measured():
    # held at 0.2 rad for a while each cycle, but the caller does not know the level
    B, C, lo, period = 0.5, 0.4, 0.2, 12.0
    t, q = clipped_sine(period, 6, B, C, lo=lo, noise=0.003, seed=2)
    res = analyse_cycles(t, q)
    truth = analytic_hold(-B, C, -lo, period)  # time below lo, by symmetry
    assert truth > 2.0
    for c in res.cycles:
        assert c.hold_low_s == pytest.approx(truth, abs=1.0)
        assert c.hold_high_s < 0.3


def test_the_therapist_drift_shows_in_the_coefficient_of_variation():
    t, steady = generate("exercise2", seed=3, freq_drift=0.0, amp_drift=0.0)
    _, human = generate("exercise2", seed=3)
    hi = math.radians(60.0)
    # centre line: the offset ramp (0 to B = 0.65 rad), moved to the middle of the clipped range
    mid = 0.5 * (hi + 0.65 - 0.45)
    center = 0.65 * (1 - np.exp(-0.02 * t**2)) + (mid - 0.65)
    a = analyse_cycles(t, steady["knee"], sat_high=hi, center=center)
    b = analyse_cycles(t, human["knee"], sat_high=hi, center=center)
    assert a.n_cycles >= 14 and b.n_cycles >= 14
    assert a.consistency["period_s"]["mean"] == pytest.approx(6.155, rel=0.01)
    assert a.consistency["period_s"]["cv"] < 0.01
    assert b.consistency["period_s"]["cv"] > 0.015  # +-5 % frequency drift
    assert b.consistency["amplitude_rad"]["cv"] > a.consistency["amplitude_rad"]["cv"]


def test_without_the_ramp_as_centre_the_first_cycle_is_distorted_not_lost():
    t, steady = generate("exercise2", seed=3, freq_drift=0.0, amp_drift=0.0)
    res = analyse_cycles(t, steady["knee"], sat_high=math.radians(60.0))
    periods = [c.period_s for c in res.cycles]
    assert len(periods) >= 14
    assert np.median(periods) == pytest.approx(6.155, rel=0.005)


def test_noise_floor_from_second_differences():
    t, q = clipped_sine(20.0, 5, noise=0.01, seed=4)
    assert noise_floor(t, q) == pytest.approx(0.01, rel=0.05)
    quantised = np.round(q / LSB_RAD) * LSB_RAD
    expected = math.sqrt(0.01**2 + LSB_RAD**2 / 12)
    assert noise_floor(t, quantised) == pytest.approx(expected, rel=0.05)


def test_noise_alone_makes_no_cycles():
    rng = np.random.default_rng(5)
    t = np.arange(6000) / RATE
    res = analyse_cycles(t, rng.normal(0.0, 0.01, t.size))
    assert res.n_cycles == 0
    assert res.consistency["period_s"]["mean"] is None
    assert res.to_dict()["n_cycles"] == 0


def test_a_gap_in_the_samples_does_not_break_the_cycles():
    B, C, hi, period = 0.5, 0.4, 0.75, 10.0
    t, q = clipped_sine(period, 8, B, C, hi=hi, noise=0.005, seed=6)
    keep = (t < 31.0) | (t > 33.0)  # 2 s lost in the middle of a hold-free stretch
    res = analyse_cycles(t[keep], q[keep], sat_high=hi)
    assert res.n_cycles == 7
    assert all(abs(c.period_s - period) < 0.1 for c in res.cycles)
    holds = [c.hold_high_s for c in res.cycles]
    assert max(holds) < analytic_hold(B, C, hi, period) + 0.5  # the gap is not counted as holding


def test_running_centre_and_warm_up_cycles():
    t, steady = generate("exercise2", seed=7, freq_drift=0.0, amp_drift=0.0)
    res = analyse_cycles(t, steady["knee"], period_hint_s=6.155, sat_high=math.radians(60.0),
                         settled_from_s=15.0)
    flags = [c.settled for c in res.cycles]
    assert flags[0] is False and all(flags[3:])  # the ramp's cycles are marked
    assert flags == sorted(flags)  # the warm-up comes first
    d = res.to_dict()
    assert d["n_settled"] == sum(flags) >= 12 and d["settled"] == flags
    assert res.consistency["period_s"]["cv"] < 0.005  # over the settled cycles only
    assert res.consistency["period_s"]["mean"] == pytest.approx(6.155, rel=0.003)
    centre = running_mid_range(np.array([0.0, 1.0, 0.0, 1.0, 5.0, 6.0, 5.0, 6.0]), 3)
    assert centre.tolist() == [0.5, 0.5, 0.5, 2.5, 3.5, 5.5, 5.5, 5.5]


def test_a_two_bump_cycle_is_one_cycle_and_the_drift_clock_keeps_the_fundamental():
    """A walking ankle's two bumps cross the centre line upwards twice per stride. Cut
    there, the cycles were half-cycles, the drift's mean period half the stride, and the
    fit on that phase clock a harmonic (seen on an IMU walking recording: 0.58 s for a
    1.127 s stride). With the period known, a crossing within 0.7 of a period of the
    last one is the same cycle's second bump."""
    from elltio.fitting.fit import fit_joint

    period = 1.127
    t = np.arange(0.0, 50.0, 0.005)
    phase = 2 * np.pi * t / period + 0.15 * np.sin(2 * np.pi * t / 20.0)  # a human's tempo wander
    q = np.radians(-8 + 8 * np.sin(phase) + 8.8 * np.sin(2 * phase)) + np.random.default_rng(3).normal(0, 3e-4, t.size)
    cycles = analyse_cycles(t, q, period_hint_s=period)
    assert np.median(np.diff(cycles.crossings_s)) == pytest.approx(period, rel=0.05)
    assert cycles.n_cycles == pytest.approx(50.0 / period, abs=2)
    fit = fit_joint(t, q, joint="ankle")
    assert 2 * np.pi / fit.params.omega == pytest.approx(period, rel=0.02)
    assert fit.fundamental["period_s"] == pytest.approx(period, rel=0.02)


def test_a_drift_clock_at_another_rhythm_than_the_fit_is_not_applied(monkeypatch):
    """The second guard: cycles whose mean period is not the fitted one (here the half-cycles
    of a two-bump shape, with the one-crossing-per-cycle rule switched off) give no phase
    clock; the steady-tempo fit at the fundamental stays, and the drift says why."""
    import elltio.fitting.cycles as cycles_module
    from elltio.fitting.fit import fit_joint

    monkeypatch.setattr(cycles_module, "REFRACTORY_FRACTION", 0.0)
    period = 1.127
    t = np.arange(0.0, 50.0, 0.005)
    phase = 2 * np.pi * t / period + 0.15 * np.sin(2 * np.pi * t / 20.0)
    q = np.radians(-8 + 8 * np.sin(phase) + 8.8 * np.sin(2 * phase)) + np.random.default_rng(3).normal(0, 3e-4, t.size)
    fit = fit_joint(t, q, joint="ankle")
    assert 2 * np.pi / fit.params.omega == pytest.approx(period, rel=0.02)
    assert fit.clock is None and "not the fit's cycles" in fit.drift["not_applied"]
