"""Fixed-point tables: rounding, integer Hermite, overflow bound, quantisation bound, table range."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elltio.export.firmware.binfmt import load_table_reference, to_bytes
from elltio.export.errors import InputError, SafetyError
from elltio.export.routine.motion import motion_limits
from elltio.export.routine.build import build_routine
from elltio.export.firmware.tables import (
    LONG_MAX, SCALES, build_tables, check_no_overflow, evaluate_ticks, hermite, linear,
    check_steps, quantise, reference, sample_times, weights,
)
from elltio.export.firmware.interp import F1, FL, MAX_STEP, round_half_away, rsh
from elltio.fitting.model import PAPER_EXERCISES

LIMITS = motion_limits()


@pytest.fixture(scope="module")
def ex2():
    routine = build_routine(PAPER_EXERCISES["exercise2"], LIMITS, repetitions=2, sets=2, rest_s=6.0)
    tables, bound = build_tables(routine, 1000)
    return routine, tables, bound


def _round_half_away(fr: Fraction) -> int:
    sign = 1 if fr >= 0 else -1
    a = abs(fr)
    floor = a.numerator // a.denominator
    return sign * (floor + (1 if a - floor >= Fraction(1, 2) else 0))


@given(st.integers(-2**40, 2**40), st.integers(1, 10**6))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_round_half_away_rounds_halves_away_from_zero(n, d):
    assert round_half_away(Fraction(n, d)) == _round_half_away(Fraction(n, d))


@given(st.integers(-2**31, 2**31 - 1), st.integers(1, 20))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_rsh_is_the_nearest_integer_with_halves_up(n, k):
    exact = Fraction(n, 2**k)
    got = int(rsh(np.array([n]), k)[0])
    assert exact - Fraction(1, 2) < got <= exact + Fraction(1, 2)


@given(st.integers(-32768, 32767), st.integers(-MAX_STEP, MAX_STEP), st.integers(-32768, 32767),
       st.integers(-32768, 32767), st.sampled_from([(100, 10), (50, 20), (40, 25), (125, 8)]), st.data())
@settings(max_examples=300, deadline=None, derandomize=True)
def test_integer_hermite_is_the_cubic_hermite_rounded(p0, step, m0, m1, rates, data):
    p1 = min(max(p0 + step, -32768), 32767)
    R, D = rates
    j = data.draw(st.integers(0, D - 1))
    g = 1
    w = weights(R, D, g)
    s = Fraction(j, D)
    exact = (p0 * (2 * s**3 - 3 * s**2 + 1) + p1 * (-2 * s**3 + 3 * s**2)
             + Fraction(m0 * 2**g, R) * (s**3 - 2 * s**2 + s) + Fraction(m1 * 2**g, R) * (s**3 - s**2))
    got = int(hermite(p0, p1, m0, m1, j, w, g))
    # one final rounding and the weights' (half a weight unit each)
    slack = Fraction(1, 2) + Fraction(abs(p1 - p0), 2 ** (F1 + 1)) + Fraction(abs(m0) + abs(m1), 2 ** (F1 + 1))
    assert abs(got - exact) <= slack
    assert int(hermite(p0, p1, m0, m1, 0, w, g)) == p0


def test_weights_are_the_basis_rounded_and_fit_16_bits():
    for R, D in ((100, 10), (40, 25), (25, 40), (125, 8), (4, 250)):
        w = weights(R, D)
        assert w.w01[0] == w.w10[0] == w.w11[0] == w.wl[0] == 0
        assert max(abs(a) + abs(b) for a, b in zip(w.w10, w.w11)) < 2**15
        assert all(0 <= x < 2**16 for x in w.w01 + w.wl) and all(b <= 0 <= a for a, b in zip(w.w10, w.w11))
        assert w.wl[D // 2] == round(2**FL * (D // 2) / D)
        assert w.w01[D // 2] == round(2**F1 * (3 * (D // 2 / D) ** 2 - 2 * (D // 2 / D) ** 3))


def test_rsh_rounds_halves_up():
    assert rsh(np.array([3, -3, 2, -2, 1, -1, 5]), 1).tolist() == [2, -1, 1, -1, 1, 0, 3]
    assert rsh(np.array([2**16 * 7 + 2**15, -(2**16) * 7 - 2**15]), 16).tolist() == [8, -7]


def test_linear_interpolation_endpoints_and_midpoint():
    w = weights(100, 10)
    assert linear(100, 200, 0, w) == 100
    assert linear(100, 200, 5, w) == 150
    assert linear(-100, -201, 5, w) == -150  # -150.5 rounds up


@pytest.mark.parametrize("R,D", [(100, 10), (50, 20), (40, 25), (25, 40)])
def test_no_intermediate_reaches_2_31_for_any_table_with_small_steps(R, D):
    bound = check_no_overflow(R, R * D, SCALES.shifts)
    assert bound < LONG_MAX - 2**15
    worst = 0
    w = weights(R, D)
    for step in (-MAX_STEP, MAX_STEP):
        for m0 in (-32768, 32767):
            for m1 in (-32768, 32767):
                for j in range(D):
                    total = step * w.w01[j] + (m0 * w.w10[j] + m1 * w.w11[j]) * 2
                    worst = max(worst, abs(total) + 2**15, abs(step * w.wl[j]) + 2**15)
    assert worst <= bound


def test_a_step_beyond_the_limit_is_refused(ex2):
    import dataclasses

    _, tables, _ = ex2
    data = tables.data.copy()
    data[0, 0, 500] = data[0, 0, 499] + MAX_STEP + 1
    with pytest.raises(SafetyError, match="table step: knee q_d jumps by"):
        check_steps(dataclasses.replace(tables, data=data))


def test_overflowing_rates_are_refused():
    with pytest.raises(InputError, match="1 to 256 control ticks"):
        check_no_overflow(1, 100000, SCALES.shifts)
    with pytest.raises(InputError, match="cannot be interpolated"):
        check_no_overflow(100, 1000, (14, 4, 2))
    with pytest.raises(InputError, match="multiple"):
        check_no_overflow(30, 1000, SCALES.shifts)


def test_firmware_reference_is_within_the_stated_bound(ex2):
    routine, tables, bound = ex2
    t, q, qd, qdd = reference(tables)
    cont = routine.continuous(t)
    for k, joint in enumerate(tables.joints):
        for got, want, key in zip((q, qd, qdd), cont[joint], ("q_rad", "qd_rad_s", "qdd_rad_s2")):
            err = np.max(np.abs(got[:, k] - want))
            assert err <= bound[joint][key], (joint, key, err, bound[joint][key])
    # the bound is a few table units: stated, and tight enough to mean something
    assert bound["knee"]["q_deg"] < 0.01
    assert np.max(np.abs(q[:, 0] - cont["knee"][0])) > 0.3 * SCALES.lsb[0]


def test_exercise1_at_a_lower_rate_is_within_its_bound():
    routine = build_routine(PAPER_EXERCISES["exercise1"], LIMITS, repetitions=1, rate_hz=50)
    tables, bound = build_tables(routine, 1000)
    t, q, qd, qdd = reference(tables)
    cont = routine.continuous(t)
    for k, joint in enumerate(tables.joints):
        assert np.max(np.abs(q[:, k] - cont[joint][0])) <= bound[joint]["q_rad"]
        assert np.max(np.abs(qd[:, k] - cont[joint][1])) <= bound[joint]["qd_rad_s"]


def test_every_table_sample_is_reproduced_at_its_tick(ex2):
    routine, tables, _ = ex2
    ticks = np.round(sample_times(routine) * tables.control_rate_hz).astype(np.int64)
    for k in range(len(tables.joints)):
        q, qd, qdd = evaluate_ticks(tables, k, ticks)
        assert np.array_equal(q, tables.data[k, 0]) and np.array_equal(qdd, tables.data[k, 2])


def test_routine_ends_exactly_at_the_rest_pose_and_holds_it(ex2):
    _, tables, _ = ex2
    for k in range(2):
        q, qd, qdd = evaluate_ticks(tables, k, np.array([tables.total_ticks, tables.total_ticks + 10**6]))
        assert q.tolist() == [0, 0] and qd.tolist() == [0, 0] and qdd.tolist() == [0, 0]


def test_a_value_out_of_int16_names_joint_time_and_value():
    routine = build_routine(PAPER_EXERCISES["exercise2"], LIMITS, repetitions=1)
    routine.samples["ankle"][300, 1] = 5.0  # rad/s: beyond +-4 rad/s at 2^-13
    with pytest.raises(SafetyError, match=r"ankle qd_d = 5 rad/s at t = 3\.000 s"):
        quantise(routine, 1000)


def test_memory_counts_every_table_and_run(ex2):
    _, tables, _ = ex2
    mem = tables.memory_bytes()
    assert mem["tables"] == 2 * 3 * tables.n_samples * 2
    assert mem["program"] == len(tables.segments) * 20
    assert mem["interpolation"] == 8 * tables.decimation
    assert tables.largest_object_bytes() == tables.n_samples * 6
    assert mem["total"] < LIMITS.memory_budget_bytes


def test_load_table_reference_reads_the_bin_as_the_firmware(ex2, tmp_path):
    _, tables, _ = ex2
    (tmp_path / "trajectory.bin").write_bytes(to_bytes(tables))
    t, q, qd, qdd = load_table_reference(tmp_path)
    t2, q2, qd2, qdd2 = reference(tables)
    assert q.shape == (tables.total_ticks + 1, 2)
    assert np.array_equal(q, q2) and np.array_equal(qd, qd2) and np.array_equal(qdd, qdd2)
    assert t[1] - t[0] == pytest.approx(1e-3)
    with pytest.raises(InputError, match="1000 Hz controller"):
        load_table_reference(tmp_path, control_rate_hz=500.0)


def test_a_hold_at_the_comfort_limit_is_never_rounded_past_it():
    from dataclasses import replace

    limits = replace(LIMITS, hold_margin=0.0)  # the paper's ankle held at exactly 2 deg
    routine = build_routine(PAPER_EXERCISES["exercise2"], limits, repetitions=1)
    hi = limits.joints["ankle"].q_max
    plain = quantise(routine, 1000)
    assert plain.data[1, 0].max() * SCALES.lsb[0] > hi  # nearest rounding would cross the limit
    inward = quantise(routine, 1000, ranges={"ankle": (limits.joints["ankle"].q_min, hi)})
    _, q, _, _ = reference(inward)
    assert q[:, 1].max() <= hi


def test_a_routine_longer_than_the_firmware_tick_counter_is_refused(monkeypatch, ex2):
    import elltio.export.firmware.tables as tables_module

    routine = ex2[0]
    monkeypatch.setattr(tables_module, "MAX_TICKS", 1000)
    with pytest.raises(SafetyError, match="exceed the firmware's signed 32-bit tick counter"):
        tables_module.quantise(routine, LIMITS.control_rate_hz)
