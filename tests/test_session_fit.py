"""Fitting a whole session: calibration window, static joints, errors naming file and column."""

import json
import math

import numpy as np
import pytest

from elltio.capture.demonstration import generate
from elltio.capture.session import Recording, read_recording, write_session
from elltio.fitting.errors import InputError, NotFittable
from elltio.fitting.session_fit import calibration_end_s, fit_recording, flat_rows, joint_lsb

META = {"session_id": "S1", "patient_id": "P0042", "exercise": "exercise2", "synthetic": True,
        "calibration": {"start_s": 0.0, "end_s": 2.0}}
CONTRACT = {"B", "C", "Ci", "omega", "t_shift", "sat_low", "sat_high", "stderr", "rmse", "r2",
            "aic", "bic", "residual_acf", "cycles", "cpm", "comparison", "form"}


@pytest.fixture(scope="module")
def steady_session(tmp_path_factory):
    """Exercise 2 without human drift (so the truth is the paper's), 2 s still pre-roll."""
    t, angles = generate("exercise2", seed=31, preroll_s=2.0, freq_drift=0.0, amp_drift=0.0)
    folder = tmp_path_factory.mktemp("sess") / "s1"
    write_session(folder, Recording(str(folder), t, angles), META)
    return folder


def test_recovery_of_exercise2_from_a_session_directory(steady_session):
    fit = fit_recording(read_recording(steady_session))
    d = fit.to_dict()
    assert d["source"].endswith("samples.csv")
    assert (d["session_id"], d["patient_id"], d["exercise"], d["synthetic"]) == ("S1", "P0042", "exercise2", True)
    assert d["time_origin_s"] == 2.0  # fitted from the end of the calibration window
    assert d["joints"]["hip"] == {"static": True, "mean": pytest.approx(0.0, abs=0.002),
                                  "std": pytest.approx(0.0106, rel=0.1), "reason": d["joints"]["hip"]["reason"],
                                  "moving": False, "verdict": None, "verdict_reason": None}
    knee = d["joints"]["knee"]
    assert CONTRACT <= set(knee) and knee["static"] is False
    assert knee["verdict"] == "good" and "describes this knee" in knee["verdict_reason"]  # no human drift
    assert knee["omega"] == pytest.approx(2 * math.pi / 6.155, rel=2e-3)
    assert knee["B"] == pytest.approx(0.65, abs=0.02)
    assert knee["C"] == pytest.approx(0.45, abs=0.02)
    assert knee["sat_high"] == pytest.approx(math.radians(60.0), abs=0.01)
    assert abs(knee["t_shift"]) < 0.3  # the motion starts where the calibration ends
    # the noise floor is 0.0106 rad; the first dip of the warm-up is clipped at the comfort
    # minimum (0 rad), a hold the fit does not model, which adds a little
    assert knee["rmse"] < 0.03
    assert d["joints"]["ankle"]["rmse"] == pytest.approx(0.0106, rel=0.15)
    assert knee["cycles"]["n_cycles"] >= 14
    assert knee["cycles"]["consistency"]["period_s"]["cv"] < 0.01
    assert knee["cpm"]["rom_max_deg"] == pytest.approx(60.0, abs=0.6)
    # no drift: the paper's model is at the noise floor and nothing explains it much better
    assert knee["comparison"]["paper_rmse_over_noise"] < 1.2
    assert d["joints"]["ankle"]["comparison"]["best"] == "paper"
    json.dumps(d, allow_nan=False)  # JSON-ready


def test_without_the_calibration_window_the_still_preroll_is_fitted(steady_session):
    rec = read_recording(steady_session)
    rec.meta.pop("calibration")
    d = fit_recording(rec, joints=["knee"]).to_dict()
    assert d["time_origin_s"] == 0.0 and set(d["joints"]) == {"knee"}
    assert d["joints"]["knee"]["t_shift"] == pytest.approx(-2.0, abs=0.3)


def test_a_static_joint_asked_for_is_an_error_naming_file_and_column(steady_session):
    rec = read_recording(steady_session)
    with pytest.raises(InputError) as err:
        fit_recording(rec, joints=["hip", "knee"])
    msg = str(err.value)
    assert rec.source in msg and "'hip_rad'" in msg and "expected a moving joint" in msg
    assert "constant" in msg


def test_a_missing_joint_asked_for_names_the_column():
    t, angles = generate("exercise2", seed=32)
    rec = Recording("only_knee.csv", t, {"knee": angles["knee"]})
    with pytest.raises(InputError, match=r"only_knee.csv: missing column 'ankle_rad'"):
        fit_recording(rec, joints=["ankle"])
    with pytest.raises(InputError, match="expected one of"):
        fit_recording(rec, joints=["elbow"])


def test_fewer_than_two_cycles_says_how_many():
    t, angles = generate("exercise1", duration_s=60.0, seed=33)
    rec = Recording("short.csv", t, angles)
    with pytest.raises(NotFittable) as err:
        fit_recording(rec)
    msg = str(err.value)
    assert "short.csv" in msg and "'knee_rad'" in msg or "'ankle_rad'" in msg
    assert "found 1." in msg and "need at least 2" in msg


def test_nothing_moves():
    rng = np.random.default_rng(34)
    t = np.arange(3000) / 100.0
    rec = Recording("still.csv", t, {j: np.round(rng.normal(0, 0.002, t.size), 3) for j in ("hip", "knee")})
    with pytest.raises(InputError, match=r"still.csv: no joint moves .*expected at least one joint"):
        fit_recording(rec)


def test_metadata_helpers_and_flat_rows(steady_session):
    assert calibration_end_s({"calibration": {"window_s": [0.5, 3.0]}}) == 3.0
    assert calibration_end_s({"calibration_end_s": "1.5"}) == 1.5
    assert calibration_end_s({}) is None
    captured = {"calibration": {"source": "capture", "still_s": 2.0, "zero_count": {"knee": 3}}}
    assert calibration_end_s(captured, t_first=10.0) == 12.0  # elltio capture's own first seconds
    assert calibration_end_s({"calibration": {"source": "file", "still_s": 2.0}}) is None
    assert joint_lsb({"brace": {"joints": {"knee": {"counts_per_rev": 1024, "gear_ratio": 2}}}}, "knee") == pytest.approx(2 * math.pi / 2048)
    assert joint_lsb({}, "knee") == pytest.approx(2 * math.pi / 512)
    d = fit_recording(read_recording(steady_session), form="paper").to_dict()
    rows = flat_rows(d)
    assert [r["joint"] for r in rows] == ["hip", "knee", "ankle"]
    assert rows[0]["static"] and rows[0]["mean_rad"] == d["joints"]["hip"]["mean"]
    knee = rows[1]
    assert knee["form"] == "paper" and knee["omega_rad_s"] == d["joints"]["knee"]["omega"]
    assert {"B_rad", "stderr_omega_rad_s", "period_cv", "cpm_rom_span_deg", "noise_floor_rad",
            "template_scaled_rmse_rad"} <= set(knee)


def test_a_gap_in_the_samples(steady_session):
    rec = read_recording(steady_session)
    keep = (rec.t < 40.0) | (rec.t > 43.5)  # 3.5 s lost (the radio link dropped)
    gapped = Recording(rec.source, rec.t[keep], {j: q[keep] for j, q in rec.angles.items()}, rec.meta)
    d = fit_recording(gapped, joints=["ankle"]).to_dict()
    ankle = d["joints"]["ankle"]
    assert ankle["omega"] == pytest.approx(2 * math.pi / 6.155, rel=3e-3)
    assert ankle["n"] == int(keep.sum()) - 200  # the 2 s calibration window left out
    periods = ankle["cycles"]["period_s"]
    assert len(periods) >= 13 and max(abs(p - 6.155) for p in periods) < 0.1


def test_stderr_is_widened_for_correlated_residuals_and_not_for_white_ones():
    from elltio.fitting.session_fit import correlated_stderr

    widened, factor = correlated_stderr({"B": 0.01, "sat_low": None}, 0.99)
    assert factor == pytest.approx(np.sqrt(1.99 / 0.01)) and widened["B"] == pytest.approx(0.01 * factor)
    assert widened["sat_low"] is None
    assert correlated_stderr({"B": 0.01}, -0.2) == ({"B": 0.01}, 1.0)
    assert correlated_stderr({"B": 0.01}, None)[1] == 1.0


def test_a_joint_that_may_be_a_harmonic_of_the_others_rhythm_is_not_fitted_exit_1():
    """One stride of walking (1.3 s): knee and hip hold 1.4 cycles of their 0.9 s rhythm, too few;
    the ankle repeats at half of it. That may be a harmonic, and the recording cannot tell:
    no joint is fitted, a failed check (exit 1), not a fit of the ankle at half the stride."""
    t = np.arange(0.0, 1.3, 0.01)
    angles = {"hip": 0.3 + 0.3 * np.sin(2 * np.pi * t / 0.9), "knee": 1.0 + 0.5 * np.sin(2 * np.pi * t / 0.9 + 1.0),
              "ankle": 0.1 * np.sin(2 * np.pi * t / 0.45)}
    with pytest.raises(NotFittable, match="need at least 2"):
        fit_recording(Recording("stride.csv", t, angles))
    alone = fit_recording(Recording("stride.csv", t, {"ankle": angles["ankle"]}))  # nothing to say otherwise
    assert 2 * np.pi / alone.joints["ankle"].fit.params.omega == pytest.approx(0.45, rel=0.02)


def test_a_repeating_joint_the_sine_does_not_describe_says_so(steady_session, monkeypatch):
    """A joint left unfitted for a low R2 is said to repeat (with its period), not to be
    without periodic motion, and the way to fit it anyway is named."""
    import elltio.fitting.session_fit as session_fit

    monkeypatch.setattr(session_fit, "MIN_PERIODIC_R2", 1.1)  # no sine is good enough: every joint left out
    with pytest.raises(NotFittable, match="describes none of the joints that move") as info:
        fit_recording(read_recording(steady_session))  # moving joints, no fit: a failed check (exit 1)
    assert "although the motion repeats every" in str(info.value) and "--joints knee" in str(info.value)


def test_a_recording_too_short_to_fit_is_a_failed_check_not_bad_input():
    """15 samples of a real file (OpenSim's CRLF test motion is that long): well formed, too short."""
    t = np.arange(15) / 60.0
    with pytest.raises(NotFittable, match="expected at least 16 samples to fit, got 15"):
        fit_recording(Recording("short.mot", t, {"knee": 1.0 + 0.3 * np.sin(8 * t)}))
