"""The routine: approach, warm-up, repetitions, rests and stop, continuous and inside the limits."""

import math

import numpy as np
import pytest

from elltio.export.errors import InputError, ModelMismatch
from elltio.export.routine.fades import fade
from elltio.export.routine.motion import motion_limits
from elltio.export.routine.build import SETTLE_THRESHOLDS, build_routine, settle_time
from elltio.export.routine.exercise import Demonstration, StillJoint, exercise_joints
from elltio.export.firmware.tables import SCALES
from elltio.fitting.model import PAPER_EXERCISES, evaluate

LIMITS = motion_limits()
HALF_LSB = tuple(0.5 * s for s in SCALES.lsb)


@pytest.fixture(scope="module")
def ex2():
    return build_routine(PAPER_EXERCISES["exercise2"], LIMITS, repetitions=4, sets=3, rest_s=30.0)


def _run_bounds(routine):
    h = 1.0 / routine.rate_hz
    t, out = 0.0, []
    for seg in routine.segments:
        out.append((seg, t))
        t += seg.length * seg.repeats * h
    return out


def test_program_follows_the_prescription(ex2):
    kinds = [s.kind for s in ex2.segments]
    assert kinds == ["approach", "warmup", "period_tail", "period", "rest_in", "hold", "rest_out", "period",
                     "rest_in", "hold", "rest_out", "period", "stop", "final"]
    assert [s.repeats for s in ex2.segments if s.kind == "period"] == [4, 4, 4]
    st = ex2.structure
    assert st["rest_s"] == pytest.approx(30.0)
    expected = (st["approach_s"] + st["warmup_s"] + st["period_tail_s"] + 12 * st["period_s"] + 2 * 30.0
                + st["stop_s"] + st["final_hold_s"])
    assert ex2.duration_s == pytest.approx(expected)
    # one period stored once, a whole number of samples, the frequency moved by < 0.1 %
    assert st["period_s"] * ex2.rate_hz == pytest.approx(round(st["period_s"] * ex2.rate_hz))
    assert abs(st["omega_used"] / st["omega_fitted"]["knee"] - 1) < 1e-3
    assert ex2.n_samples < 0.2 * ex2.duration_s * ex2.rate_hz


def test_starts_and_ends_at_rest(ex2):
    for joint in ex2.joints:
        rest = LIMITS.joints[joint].rest
        assert ex2.samples[joint][0].tolist() == [rest, 0.0, 0.0]
        assert ex2.samples[joint][-1].tolist() == [rest, 0.0, 0.0]
        q, qd, qdd = ex2.continuous(np.array([ex2.duration_s + 5.0]))[joint]
        assert (q[0], qd[0], qdd[0]) == (rest, 0.0, 0.0)


def test_every_run_boundary_is_continuous(ex2):
    """The sample the firmware goes to after a run equals the continuous routine there."""
    h = 1.0 / ex2.rate_hz
    bounds = _run_bounds(ex2)
    for (seg, t0), (nxt, t1) in zip(bounds, bounds[1:]):
        for r in range(seg.repeats):
            t_end = t0 + (r + 1) * seg.length * h
            target = nxt.start if r == seg.repeats - 1 else seg.start
            left = ex2.pieces[seg.piece]
            for joint in ex2.joints:
                if seg.kind in ("hold", "final"):
                    reached = left[joint](np.array([seg.u0]))
                else:
                    reached = left[joint](np.array([seg.u0 + (r + 1) * seg.length * h]))
                for level in range(3):
                    gap = abs(float(reached[level][0]) - ex2.samples[joint][target, level])
                    assert gap < HALF_LSB[level] + 1e-12, (seg.kind, r, joint, level, gap, t_end)


def test_warmup_lasts_until_the_ramps_are_below_half_a_step():
    plan = exercise_joints(PAPER_EXERCISES["exercise1"], LIMITS, 100)
    params, n_p = plan.joints, plan.n_period
    tau_s = settle_time(params, n_p, 100, HALF_LSB)
    period = n_p / 100
    early = False
    for p in params.values():
        tau = np.arange(tau_s, tau_s + 2 * period, 0.01)
        for now, settled, half in zip(p.evaluate(tau), p.evaluate(tau + 100 * period), HALF_LSB):
            assert np.max(np.abs(now - settled)) < half
        tau = np.arange(tau_s - 0.5, tau_s, 0.01)  # not longer than needed
        for now, settled, half in zip(p.evaluate(tau), p.evaluate(tau + 100 * period), HALF_LSB):
            early |= bool(np.max(np.abs(now - settled)) >= half)
    assert early
    assert 15.0 < tau_s < 40.0  # the offset ramp exp(-0.02 t^2) needs about 22 s


def test_exercise2_skips_the_unsafe_start_of_the_paper_warmup(ex2):
    """With Ci = 0 the paper's ramps take the knee to -13.6 deg at tau = 4.45 s (measured here)."""
    p = PAPER_EXERCISES["exercise2"]["knee"]
    tau = np.arange(0.0, 8.0, 0.01)
    assert math.degrees(evaluate(tau, p)[0].min()) < -13.0
    assert ex2.structure["warmup_start_tau_s"] > 4.45
    t = np.arange(0.0, ex2.duration_s, 0.002)
    cont = ex2.continuous(t)
    for joint in ex2.joints:
        lim = LIMITS.joints[joint]
        q, qd, qdd = cont[joint]
        assert q.min() >= lim.q_min - 1e-9 and q.max() <= lim.q_max + 1e-9
        assert np.max(np.abs(qd)) <= lim.velocity and np.max(np.abs(qdd)) <= lim.acceleration


def test_exercise1_keeps_the_whole_paper_warmup():
    routine = build_routine(PAPER_EXERCISES["exercise1"], LIMITS, repetitions=1, rate_hz=50)
    assert routine.structure["warmup_start_tau_s"] == 0.0
    assert routine.structure["approach_s"] >= LIMITS.min_blend_s


def test_fades_join_the_model_and_the_still_pose_with_continuous_jerk():
    p = PAPER_EXERCISES["exercise2"]["knee"]
    model = lambda u: evaluate(u, p)  # noqa: E731
    T, u0, anchor = 3.0, 30.0, 0.1
    fin, fout = fade(model, u0, T, anchor, True), fade(model, u0, T, anchor, False)
    end = np.array([u0 + T])
    for got, want in zip(fin(np.array([T])), model(end)):
        assert got[0] == pytest.approx(want[0], abs=1e-12)
    assert [float(v[0]) for v in fin(np.array([0.0]))] == pytest.approx([anchor, 0.0, 0.0], abs=1e-12)
    assert [float(v[0]) for v in fout(np.array([T]))] == pytest.approx([anchor, 0.0, 0.0], abs=1e-12)
    dt = 1e-4  # the jerk at both ends equals the joined motion's (zero at the still pose)
    jerk_in = (fin(np.array([T]))[2] - fin(np.array([T - dt]))[2]) / dt
    jerk_model = (model(end)[2] - model(end - dt)[2]) / dt
    assert jerk_in[0] == pytest.approx(jerk_model[0], abs=1e-3)
    assert abs((fin(np.array([dt]))[2][0] - fin(np.array([0.0]))[2][0]) / dt) < 1e-3
    u = np.linspace(0, T, 301)  # a convex combination: between the model and the anchor
    q, m = fout(u)[0], model(u0 + u)[0]
    assert np.all((q - np.minimum(m, anchor) >= -1e-12) & (np.maximum(m, anchor) - q >= -1e-12))


def test_bad_prescriptions_are_refused():
    ex = PAPER_EXERCISES["exercise2"]
    with pytest.raises(InputError, match="repetitions per set: expected a whole number from 1 to 65535"):
        build_routine(ex, LIMITS, repetitions=0)
    with pytest.raises(InputError, match="too short"):
        build_routine(ex, LIMITS, repetitions=1, sets=2, rest_s=0.01)
    skewed = {"knee": ex["knee"], "ankle": ex["ankle"].with_(omega=ex["knee"].omega * 1.2)}
    with pytest.raises(ModelMismatch, match="do not move at one common rhythm: the knee repeats every 6.16 s, "
                       "the ankle every 5.13 s"):
        build_routine(skewed, LIMITS)
    with pytest.raises(InputError, match="neither knee nor ankle moves"):
        build_routine({}, LIMITS)


def test_the_recorded_coordination_of_knee_and_ankle_is_kept():
    ex = PAPER_EXERCISES["exercise2"]
    fit = {"knee": ex["knee"].with_(t_shift=-6.6), "ankle": ex["ankle"].with_(t_shift=-7.1)}
    routine = build_routine(fit, LIMITS, repetitions=2)
    knee, ankle = routine.params["knee"], routine.params["ankle"]
    assert knee.phase == 0.0 and knee.Ci == ankle.Ci == 0.0  # both warm up together, from the rest pose
    assert ankle.phase == pytest.approx(-0.5 * ex["ankle"].omega, abs=1e-8)
    assert routine.structure["phase_s"]["ankle"] == pytest.approx(-0.5, abs=2e-3)
    # in the settled period, the ankle lags the knee by 0.5 s as in the recording
    seg = next(s for s in routine.segments if s.kind == "period")
    u = seg.u0 + np.arange(seg.length) / routine.rate_hz
    shifted = ankle.with_(phase=0.0).evaluate(u + ankle.phase / ankle.omega)[0]
    assert np.max(np.abs(routine.samples["ankle"][seg.start:seg.start + seg.length, 0] - shifted)) < 2 * HALF_LSB[0]


def _fit_at(t_shift_knee: float, t_shift_ankle: float, ex: str = "exercise2") -> Demonstration:
    p = PAPER_EXERCISES[ex]
    return Demonstration(moving={"knee": p["knee"].with_(t_shift=t_shift_knee, Ci=0.2),
                                 "ankle": p["ankle"].with_(t_shift=t_shift_ankle, Ci=-0.1)},
                         stderr={"knee": {"omega": 2e-3}, "ankle": {"omega": 1e-3}}, span_s=(0.0, 100.0))


def test_whole_periods_of_t_shift_change_nothing():
    """t_shift is known only modulo the period: 10 more knee periods give the same routine, sample for sample."""
    period = 2 * math.pi / PAPER_EXERCISES["exercise2"]["knee"].omega
    a = build_routine(_fit_at(37.7, 1.14), LIMITS, repetitions=3, sets=2, rest_s=10.0)
    b = build_routine(_fit_at(37.7 + 10 * period, 1.14), LIMITS, repetitions=3, sets=2, rest_s=10.0)
    c = build_routine(_fit_at(37.7 - 3 * period, 1.14 + 2 * period), LIMITS, repetitions=3, sets=2, rest_s=10.0)
    for other in (b, c):
        assert other.duration_s == a.duration_s and other.segments == a.segments
        for joint in a.joints:
            assert np.array_equal(other.samples[joint], a.samples[joint])
    # the warm-up is the exporter's: both joints start their ramps together from the rest pose,
    # and no joint waits for the other (the knee's 36.6 s of "extra onset" play no part)
    assert a.structure["warmup_s"] < 30.0 and a.duration_s < 4 + 30 + 6 * period + 10 + 4 + 5 + 5


def test_joints_that_disagree_on_the_phase_relation_are_refused_with_that_reason():
    demo = _fit_at(0.0, 0.0)
    demo.moving["ankle"] = demo.moving["ankle"].with_(omega=demo.moving["knee"].omega * 1.002)
    demo.stderr = {"knee": {"omega": 1e-4}, "ankle": {"omega": 1e-4}}
    with pytest.raises(ModelMismatch, match=r"do not keep one phase relation: .* over the 100 s recording the "
                       r"ankle drifts 12 deg of its cycle against the knee, more than the fit's uncertainty "
                       r"\(2 deg, 3 standard errors\)"):
        build_routine(demo, LIMITS)
    demo.stderr = {"knee": {"omega": 2e-3}, "ankle": {"omega": 1e-3}}  # within the uncertainty: one frequency
    routine = build_routine(demo, LIMITS, repetitions=1)
    w = routine.structure["omega_fitted"]
    assert w["knee"] < routine.structure["omega_common"] < w["ankle"]  # weighted towards the surer ankle
    assert routine.structure["omega_common"] - w["knee"] == pytest.approx(0.8 * (w["ankle"] - w["knee"]))


def test_a_joint_the_fit_says_the_model_does_not_describe_is_refused():
    demo = _fit_at(0.0, 0.0)
    demo.verdicts = {"knee": ("does not describe", "two flexions per cycle (walking)")}
    with pytest.raises(ModelMismatch, match="knee: the paper's model does not describe this demonstration: two "
                       "flexions per cycle"):
        build_routine(demo, LIMITS)
    demo.verdicts = {"knee": ("approximate", "drift")}
    build_routine(demo, LIMITS, repetitions=1)


@pytest.mark.parametrize("still, held_deg, says", [
    (None, 0.0, "ankle: not demonstrated (not in the fit): held at its rest pose 0.0 deg"),
    (StillJoint(math.radians(-5.0), 0.001, "does not move"), -5.0,
     "ankle: did not move (does not move): held at its recorded mean -5.0 deg"),
    (StillJoint(math.radians(10.0), 0.001, "does not move"), 1.8,
     "its recorded mean 10.0 deg is outside the comfort range [-14, 2] deg: held at 1.8 deg, the nearest "
     "comfortable angle (0.2 deg inside the limit)"),
])
def test_a_knee_only_exercise_holds_the_ankle(still, held_deg, says):
    knee = PAPER_EXERCISES["exercise2"]["knee"]
    fit = {"knee": knee} if still is None else Demonstration(moving={"knee": knee}, still={"ankle": still})
    routine = build_routine(fit, LIMITS, repetitions=2, sets=2, rest_s=10.0)
    assert any(says in note for note in routine.structure["adjustments"])
    assert routine.params["ankle"].held and routine.structure["held"]["ankle"]["angle_deg"] == pytest.approx(held_deg)
    t = np.arange(0.0, routine.duration_s, 0.01)
    q, qd, _ = routine.continuous(t)["ankle"]
    periods = [s for s in routine.segments if s.kind == "period"]
    h = 1.0 / routine.rate_hz
    t0 = sum(s.length * s.repeats for s in routine.segments[:routine.segments.index(periods[0])]) * h
    during = (t >= t0) & (t < t0 + periods[0].length * periods[0].repeats * h)
    assert np.max(np.abs(q[during] - math.radians(held_deg))) < HALF_LSB[0]  # held while the knee exercises
    assert q[0] == q[-1] == 0.0  # from rest, back to rest
    assert np.max(np.abs(qd)) <= LIMITS.joints["ankle"].velocity * LIMITS.approach_fraction


def test_holds_at_the_comfort_limit_are_placed_inside_it_and_beyond_it_refused_later():
    from elltio.export.routine.build import hold_levels

    ankle = PAPER_EXERCISES["exercise2"]["ankle"]
    near = {"ankle": ankle.with_(sat_high=math.radians(2.05))}
    far = {"ankle": ankle.with_(sat_high=math.radians(2.5))}
    placed, notes = hold_levels(near, LIMITS)
    assert placed["ankle"].sat_high == pytest.approx(math.radians(1.8))
    assert notes == ["ankle sat_high 2.050 deg placed at 1.800 deg, 0.2 deg inside the comfort limit"]
    kept, notes = hold_levels(far, LIMITS)
    assert kept["ankle"].sat_high == far["ankle"].sat_high and notes == []


def test_a_swing_touching_the_limit_without_a_fitted_hold_is_held_and_a_larger_one_is_not():
    from elltio.export.routine.build import hold_levels

    knee = PAPER_EXERCISES["exercise2"]["knee"].with_(sat_high=None)  # swings to 63.0 deg
    touching = {"knee": knee.with_(C=math.radians(60.8) - knee.B)}
    placed, notes = hold_levels(touching, LIMITS)
    assert placed["knee"].sat_high == pytest.approx(math.radians(59.8))
    assert len(notes) == 1 and "swings to 60.800 deg with no fitted hold" in notes[0]
    beyond = {"knee": knee.with_(C=math.radians(64.0) - knee.B)}
    kept, notes = hold_levels(beyond, LIMITS)
    assert kept["knee"].sat_high is None and notes == []
    routine_q = evaluate(np.linspace(50, 80, 3001), placed["knee"])[0]
    assert routine_q.max() < math.radians(60.0)


def test_settle_thresholds_are_half_a_step_of_the_firmware_scales():
    assert SETTLE_THRESHOLDS == tuple(0.5 * s for s in SCALES.lsb)
