"""Calibration: zero counts from a still window, refusal when the leg moved, calibration files."""

import json
import math

import numpy as np
import pytest

from elltio.capture.calibration import (
    CalibrationSettings,
    calibrate,
    load_calibration,
    save_calibration,
)
from elltio.capture.config import load_config
from elltio.capture.errors import CalibrationError
from elltio.capture.protocol import encode_rx_frame, encode_samples_payload
from elltio.capture.receiver import joint_configs
from elltio.capture.stream import SampleStream

JOINTS = joint_configs(load_config()["brace"])


def still_counts(n=200, zero=(1234, -777, 42), seed=0, jitter=1):
    rng = np.random.default_rng(seed)
    return np.array(zero) + rng.integers(-jitter, jitter + 1, size=(n, 3))


def test_zero_counts_are_the_mean_of_the_still_window():
    counts = still_counts()
    t = np.arange(200) * 0.01
    cal = calibrate(t, counts, JOINTS, CalibrationSettings())
    assert cal.zero_count["hip"] == pytest.approx(counts[:, 0].mean())
    assert max(cal.motion_deg.values()) < 1.5  # one count of noise is not motion
    assert cal.n_samples == 200


def test_reference_pose_shifts_the_zero():
    counts = np.full((100, 3), 1000)
    settings = CalibrationSettings(reference_pose_deg={"hip": 0.0, "knee": 45.0, "ankle": -10.0})
    cal = calibrate(np.arange(100) * 0.01, counts, JOINTS, settings)
    # at the reference pose the knee reads +45 deg: zero = 1000 - 45 deg / 0.703125 deg
    assert cal.zero_count["knee"] == pytest.approx(1000 - 64.0)
    assert cal.zero_count["ankle"] == pytest.approx(1000 + 10 / 0.703125)


def test_calibration_refused_when_the_leg_moved_says_by_how_much():
    counts = still_counts(jitter=0).astype(float)
    counts[100:, 1] += 8  # the knee moved by 8 counts = 5.625 deg
    with pytest.raises(CalibrationError, match=r"knee by 5\.62 deg") as info:
        calibrate(np.arange(200) * 0.01, counts, JOINTS, CalibrationSettings())
    assert "hip" not in str(info.value)


def test_too_few_samples_refused():
    with pytest.raises(CalibrationError, match="expected at least"):
        calibrate(np.arange(3) * 0.01, still_counts(3), JOINTS, CalibrationSettings())


def test_save_and_load_round_trip(tmp_path):
    cal = calibrate(np.arange(200) * 0.01, still_counts(), JOINTS, CalibrationSettings())
    path = save_calibration(tmp_path / "cal.json", cal)
    back = load_calibration(path)
    assert back.zero_count == cal.zero_count and back.reference_pose_deg == cal.reference_pose_deg


def test_bad_calibration_files_name_file_and_field(tmp_path):
    p = tmp_path / "c.json"
    with pytest.raises(CalibrationError, match="not found"):
        load_calibration(p)
    p.write_text("{")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibration(p)
    p.write_text(json.dumps({"format": "elltio-calibration", "version": 1, "zero_count": {"hip": 1}}))
    with pytest.raises(CalibrationError, match=r"c\.json: field zero_count"):
        load_calibration(p)


def test_settings_from_config_and_override():
    s = CalibrationSettings.from_config(load_config()["brace"], still_s=3.5)
    assert s.still_s == 3.5 and s.max_motion_deg == 1.5
    with pytest.raises(CalibrationError, match="still seconds"):
        CalibrationSettings.from_config({}, still_s=0)


def _frames(counts, per=5):
    return b"".join(
        encode_rx_frame(encode_samples_payload(k, k * per * 10_000, 10_000, 0, counts[k * per:(k + 1) * per].tolist()))
        for k in range(len(counts) // per)
    )


def test_stream_holds_samples_until_calibrated_then_keeps_them_all():
    still = np.tile([500, 600, 700], (300, 1))
    motion = still + np.arange(300)[:, None] // 10
    s = SampleStream(settings=CalibrationSettings(still_s=2.0))
    data = _frames(np.vstack([still, motion]))
    out = s.feed(data[: len(data) // 4])
    assert out == [] and s.calibration is None  # 1.5 s: not yet
    out += s.feed(data[len(data) // 4 :]) + s.finish()
    assert len(out) == 600 and s.calibration.zero_count == {"hip": 500, "knee": 600, "ankle": 700}
    assert out[-1][2] == pytest.approx(29 * 2 * math.pi / 512)


def test_stream_refuses_when_the_leg_moves_in_the_window():
    counts = np.tile([0, 0, 0], (400, 1))
    counts[50:, 2] = np.arange(350) // 20  # the ankle drifts during the window
    s = SampleStream()
    with pytest.raises(CalibrationError, match="ankle by"):
        s.feed(_frames(counts))


def _sim(**kw):
    from elltio.capture.simulator import BraceSimulator

    return BraceSimulator.from_exercise("exercise1", 5.0, seed=21, speed=20.0, baud=0, **kw)


def test_cli_calibrate_through_a_pty_then_capture_with_the_file(tmp_path):
    from typer.testing import CliRunner

    from elltio.capture.session import read_recording
    from elltio.pipeline.cli import app

    sim = _sim()
    sim.start_when_opened(60.0)
    result = CliRunner().invoke(app, ["calibrate", "--port", sim.port, "--out", str(tmp_path / "cal.json"), "--still", "1.5"])
    sim.stop()
    assert result.exit_code == 0, result.output
    cal = load_calibration(tmp_path / "cal.json")
    assert cal.zero_count == {j: sim.encoders[j].zero_count for j in ("hip", "knee", "ankle")}
    assert cal.still_s == pytest.approx(1.49) and "zero counts" in result.output

    from elltio.capture.capture import capture_simulated

    sim = _sim(preroll_s=0.0)  # no still pre-roll needed: the brace was calibrated
    capture_simulated(tmp_path / "s", simulator=sim, live=False, calibration=tmp_path / "cal.json")
    rec = read_recording(tmp_path / "s")
    assert rec.t.size == len(sim.counts)
    assert rec.meta["calibration"]["zero_count"] == cal.zero_count
    np.testing.assert_array_equal(
        np.rint(rec.angles["knee"] / (2 * math.pi / 512)).astype(int) + sim.encoders["knee"].zero_count,
        sim.counts[:, 1],
    )


def test_cli_calibrate_refuses_when_the_leg_moves(tmp_path):
    from typer.testing import CliRunner

    from elltio.pipeline.cli import app

    sim = _sim(preroll_s=0.0)
    sim.start_when_opened(60.0)
    result = CliRunner().invoke(app, ["calibrate", "--port", sim.port, "--out", str(tmp_path / "cal.json")])
    sim.stop()
    assert result.exit_code == 2, result.output
    assert "the leg moved" in result.output and "knee by" in result.output
    assert not (tmp_path / "cal.json").exists()


def test_cli_calibrate_says_when_nothing_answers(tmp_path):
    from elltio.capture.calibrate_port import calibrate_port
    from elltio.capture.errors import LinkError
    from elltio.capture.simulator import BraceSimulator

    sim = BraceSimulator.idle().start()
    with pytest.raises(LinkError, match="0 samples from the brace"):
        calibrate_port(sim.port, tmp_path / "c.json", timeout_s=0.5)
    sim.stop()
