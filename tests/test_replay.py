"""Replay: decoding raw.bin again gives bit for bit the live capture's samples.csv."""

import json

import pytest
from typer.testing import CliRunner

from elltio.capture.calibration import save_calibration
from elltio.capture.capture import capture_simulated
from elltio.capture.errors import SessionError
from elltio.capture.replay import decode_raw, replay
from elltio.capture.session import read_recording
from elltio.capture.simulator import BraceSimulator, Faults

FAULTS = Faults(drop=0.05, corrupt=0.05, truncate=0.05, garbage=0.05, dup=0.05)


def captured(tmp_path, api_mode=2, **kw):
    sim = BraceSimulator.from_exercise("exercise2", 8.0, seed=11, speed=50.0, baud=0, api_mode=api_mode, faults=FAULTS)
    capture_simulated(tmp_path / "live", simulator=sim, live=False, api_mode=api_mode, **kw)
    return tmp_path / "live"


@pytest.mark.parametrize("api_mode", [1, 2])
def test_replay_is_bit_for_bit_the_live_capture(tmp_path, api_mode):
    live = captured(tmp_path, api_mode)
    out = replay(live / "raw.bin", tmp_path / "again")
    assert (out / "samples.csv").read_bytes() == (live / "samples.csv").read_bytes()
    a, b = (json.loads((d / "session.json").read_text()) for d in (live, out))
    assert a["gaps"] == b["gaps"]
    assert a["calibration"]["zero_count"] == b["calibration"]["zero_count"]
    assert a["link_stats"]["receiver"] == b["link_stats"]["receiver"]


def test_chunking_never_changes_the_samples(tmp_path):
    live = captured(tmp_path)
    data = (live / "raw.bin").read_bytes()
    reference, _ = decode_raw(data)
    for chunk in (1, 7, 333):
        from elltio.capture.stream import CSV_HEADER, SampleStream, format_rows

        s = SampleStream()
        text = CSV_HEADER + "".join(format_rows(s.feed(data[k : k + chunk])) for k in range(0, len(data), chunk))
        assert text + format_rows(s.finish()) == reference


def test_replay_with_a_calibration_file_used_by_the_capture(tmp_path):
    first = captured(tmp_path)
    from elltio.capture.calibration import calibration_from_dict

    cal = calibration_from_dict(json.loads((first / "session.json").read_text())["calibration"], "x")
    cal.zero_count = {j: z + 10 for j, z in cal.zero_count.items()}  # a different zero: different angles
    path = save_calibration(tmp_path / "cal.json", cal)
    sim = BraceSimulator.from_exercise("exercise2", 4.0, seed=11, speed=50.0, baud=0)
    live = tmp_path / "withcal"
    capture_simulated(live, simulator=sim, live=False, calibration=path)
    out = replay(live / "raw.bin", tmp_path / "again")  # uses the recorded calibration
    assert (out / "samples.csv").read_bytes() == (live / "samples.csv").read_bytes()
    assert read_recording(out).meta["calibration"]["source"] == "cal.json"


def test_replay_never_overwrites(tmp_path):
    live = captured(tmp_path)
    out = replay(live / "raw.bin", live)  # asked to write over the session itself
    assert out != live and (out / "samples.csv").read_bytes() == (live / "samples.csv").read_bytes()


def test_cli_replay(tmp_path):
    from elltio.pipeline.cli import app

    live = captured(tmp_path)
    result = CliRunner().invoke(app, ["replay", str(live / "raw.bin"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "r" / "samples.csv").read_bytes() == (live / "samples.csv").read_bytes()
    missing = CliRunner().invoke(app, ["replay", str(tmp_path / "nope.bin"), "--out", str(tmp_path / "x")])
    assert missing.exit_code == 2 and "nope.bin: file not found" in missing.output


def test_missing_raw_bin_is_a_session_error(tmp_path):
    with pytest.raises(SessionError, match="file not found"):
        replay(tmp_path / "raw.bin", tmp_path / "out")


def test_a_stream_decoded_in_the_wrong_api_mode_is_refused_not_written_empty(tmp_path):
    raw = captured(tmp_path, api_mode=2) / "raw.bin"
    with pytest.raises(SessionError, match="no sample decoded .* is --api-mode right"):
        replay(raw, tmp_path / "wrong", api_mode=1)
    assert not (tmp_path / "wrong").exists()
