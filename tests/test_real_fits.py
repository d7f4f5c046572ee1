"""The fitter on real human recordings (data/real/) and on a simulated human with drift."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from elltio.capture import demonstration
from elltio.capture.session import Recording, read_recording
from elltio.fitting.errors import NotFittable
from elltio.fitting.fit import fit_joint
from elltio.fitting.fundamental import find_fundamental
from elltio.fitting.session_fit import fit_recording

REAL = Path(__file__).resolve().parent.parent / "data" / "real"
#: fixture -> the period the recording repeats with (s), from its own autocorrelation
#: (the stride; one squat); None: the recording holds a single stride, no repetition.
STRIDE_S = {
    "gait2392_walk.mot": 1.22,
    "hamner_run.mot": 0.69,
    "rajagopal_run.mot": 0.69,
    "opencap_squats.mot": 1.56,
    "opencap_walk.mot": None,
}
CASES = [(name, side, joint) for name in sorted(STRIDE_S) for side in ("r", "l") for joint in ("hip", "knee", "ankle")]


@pytest.mark.parametrize("name, side, joint", CASES)
def test_every_moving_joint_of_a_real_recording_gets_its_stride_or_a_reason(name, side, joint):
    rec = read_recording(REAL / name, side=side)
    stride = STRIDE_S[name]
    try:
        fit = fit_recording(rec, joints=[joint]).joints[joint]
    except NotFittable as exc:  # says why, naming the file and the joint's column
        assert stride is None, f"{name} {side} {joint}: {exc}"
        column = {"hip": "hip_flexion", "knee": "knee_angle", "ankle": "ankle_angle"}[joint] + "_" + side
        assert str(REAL / name) in str(exc) and f"'{column}'" in str(exc)
        return
    period = 2 * math.pi / fit.fit.params.omega
    if stride is None:  # a single stride: whatever repeats inside it is not the stride
        assert fit.verdict.verdict == "does not describe", (name, side, joint, period)
        return
    assert period == pytest.approx(stride, rel=0.05), (name, side, joint)
    assert fit.verdict.verdict in ("good", "approximate", "does not describe")
    assert fit.verdict.reason


@pytest.mark.parametrize("name, side", [("hamner_run.mot", "l"), ("gait2392_walk.mot", "r"), ("opencap_squats.mot", "r")])
def test_a_harmonic_start_is_taken_back_to_the_stride(name, side):
    rec = read_recording(REAL / name, side=side)
    stride = STRIDE_S[name]
    for joint in ("knee", "ankle"):
        check = find_fundamental(rec.t, rec.angles[joint], 2 * (2 * math.pi / stride))  # the 2nd harmonic
        assert check.changed and check.period_s == pytest.approx(stride, rel=0.05), (joint, check.to_dict())


def _strides(name: str, side: str, joint: str, stride: float, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` strides made of a real one, each with its own length (CV 3 %) and size (CV 5 %)."""
    rng = np.random.default_rng(seed)
    rec = read_recording(REAL / name, side=side)
    t = rec.t - rec.t[0]
    keep = t <= stride
    phase, q = t[keep] / stride, rec.angles[joint][keep]
    q = q + (q[0] - q[-1]) * phase  # close the stride on itself
    parts = []
    for _ in range(n):
        m = int(stride * (1 + 0.03 * rng.standard_normal()) * 100.0)
        one = np.interp(np.arange(m) / m, phase, q)
        parts.append(one.mean() + (1 + 0.05 * rng.standard_normal()) * (one - one.mean()) + 0.02 * rng.standard_normal())
    out = np.concatenate(parts)
    return np.arange(out.size) / 100.0, out + rng.normal(0.0, 0.003, out.size)


def test_walking_strides_that_crashed_the_start_values_now_fit():
    # five strides of a real running ankle: the start's hold level once held every sample and
    # numba's lstsq failed with "Arrays cannot be empty"
    t, q = _strides("rajagopal_run.mot", "r", "ankle", 0.69, 5, seed=3)
    fit = fit_joint(t, q, joint="ankle")
    assert 2 * math.pi / fit.params.omega == pytest.approx(0.69, rel=0.05)


def test_a_knee_with_two_bumps_per_stride_is_not_fitted_at_half_the_stride():
    t, q = _strides("hamner_run.mot", "l", "knee", 0.69, 20, seed=3)
    fit = fit_joint(t, q, joint="knee")
    assert 2 * math.pi / fit.params.omega == pytest.approx(0.69, rel=0.05)


@pytest.fixture
def held_human(monkeypatch):
    """The therapist model held at the knee's 60 deg limit ~2 s of every 12 s, +-5 % tempo, +-10 % size."""
    monkeypatch.setitem(demonstration.EXERCISES, "hold12", {"knee": (0.65, 0.45, 0.0, 12.0), "ankle": (0.05, 0.25, 0.0, 12.0)})
    monkeypatch.setitem(demonstration.DURATION_S, "hold12", 240.0)
    return lambda seed: demonstration.generate("hold12", seed=seed)


@pytest.mark.parametrize("seed", [0, 3])
def test_holds_and_amplitude_of_a_drifting_human(held_human, seed):
    t, angles = held_human(seed)
    knee = fit_recording(Recording("held", t, angles), joints=["knee"]).joints["knee"]
    p = knee.fit.params
    assert p.sat_high == pytest.approx(math.radians(60.0), abs=0.01)
    assert p.C == pytest.approx(0.45, abs=0.08)
    drift = knee.fit.drift
    assert drift["applied"] and 0.01 < drift["period_cv"] < 0.1 and drift["phase_wander_rad"] > 0.15
    assert knee.to_dict()["drift"]["mean_period_s"] == pytest.approx(12.0, rel=0.05)
