"""One brace per session (spec 1.1): binding, other braces kept out and counted, --brace, replay.

Frames are built by digi-xbee and written to a real pseudo-terminal read through pyserial.
"""

import json

import numpy as np
import pandas as pd
import pytest
from digi_frames import TimedBrace, brace_frames, start_when_opened, still_then_moving
from typer.testing import CliRunner

from elltio.capture.capture import capture_session
from elltio.capture.errors import BraceConflictError, ConfigError
from elltio.capture.replay import replay
from elltio.capture.sources import parse_address

A64 = 0x0013A20040A1B2C3
B64 = 0x0013A200AABBCCDD
RPC = 2 * np.pi / 512


def _capture(tmp_path, frames, name="s", **kw):
    brace = TimedBrace(frames, speed=kw.pop("speed", 10.0))
    try:
        capture_session(brace.port, tmp_path / name, live=False, on_started=brace.start,
                        stop=brace.drained, **kw)
    finally:
        brace.stop()
    return tmp_path / name


def _two_braces(b_start_s):
    a = still_then_moving(250, 250)
    b = still_then_moving(250, 100, base=(-7, 9, 40), step=(1, 1, 1))
    frames = brace_frames(a, source64=A64) + brace_frames(b, source64=B64, t0_us=77_000_000, start_s=b_start_s)
    return a, b, frames


def _csv_counts(directory, zero):
    csv = pd.read_csv(directory / "samples.csv")
    return np.rint(np.column_stack([csv[f"{j}_rad"] / RPC + zero[j] for j in ("hip", "knee", "ankle")])).astype(int)


def test_two_braces_in_the_calibration_window_stop_before_recording(tmp_path):
    _, _, frames = _two_braces(b_start_s=0.5)
    with pytest.raises(BraceConflictError, match=r"0013A20040A1B2C3 .*0013A200AABBCCDD .*--brace"):
        _capture(tmp_path, frames)
    d = tmp_path / "s"
    assert (d / "samples.csv").read_text() == "t_s,hip_rad,knee_rad,ankle_rad\n"  # nothing recorded
    assert (d / "raw.bin").stat().st_size > 0 and "--brace" in json.loads((d / "session.json").read_text())["error"]


def test_cli_two_braces_exit_2_naming_them(tmp_path):
    from elltio.pipeline.cli import app

    _, _, frames = _two_braces(b_start_s=0.3)
    brace = TimedBrace(frames, speed=10.0)
    start_when_opened(brace)
    try:
        result = CliRunner().invoke(app, ["capture", "--port", brace.port, "--out", str(tmp_path / "s")])
    finally:
        brace.stop()
    assert result.exit_code == 2, result.output
    (line,) = result.stderr.strip().splitlines()  # one error line; the summary on stdout
    assert "0013A200AABBCCDD" in line and "0013A20040A1B2C3" in line and "--brace" in line


@pytest.mark.parametrize("given", [None, "0013a200-40a1b2c3"])
def test_the_bound_brace_alone_is_recorded_and_the_other_counted(tmp_path, given):
    a, b, frames = _two_braces(b_start_s=0.5 if given else 3.0)  # no --brace: B comes after the window
    d = _capture(tmp_path, frames, brace=given)
    meta = json.loads((d / "session.json").read_text())
    assert meta["brace_address"] == "0013A20040A1B2C3"
    assert np.array_equal(_csv_counts(d, meta["calibration"]["zero_count"]), a)  # every sample of A, none of B
    sources = meta["link_stats"]["sources"]
    assert sources["0013A200AABBCCDD"]["packets"] == len(b) // 5 and not sources["0013A200AABBCCDD"]["bound"]
    assert sources["0013A20040A1B2C3"]["packets"] == len(a) // 5 and sources["0013A20040A1B2C3"]["bound"]
    other = sources["0013A200AABBCCDD"]
    assert 0 <= other["first_pc_s"] < other["last_pc_s"]
    assert meta["gaps"] == [] and meta["link_stats"]["receiver"]["time_backwards"] == 0


def test_replay_gives_the_same_samples_and_can_select_the_other_brace(tmp_path):
    a, b, frames = _two_braces(b_start_s=3.0)
    d = _capture(tmp_path, frames)
    same = replay(d / "raw.bin", tmp_path / "again")
    assert (same / "samples.csv").read_bytes() == (d / "samples.csv").read_bytes()
    other = replay(d / "raw.bin", tmp_path / "b", brace="0013A200AABBCCDD")
    meta = json.loads((other / "session.json").read_text())
    assert meta["brace_address"] == "0013A200AABBCCDD"
    assert np.array_equal(_csv_counts(other, meta["calibration"]["zero_count"]), b)


def test_cli_replay_brace(tmp_path):
    from elltio.pipeline.cli import app

    _, b, frames = _two_braces(b_start_s=3.0)
    d = _capture(tmp_path, frames)
    result = CliRunner().invoke(app, ["replay", str(d / "raw.bin"), "--brace", "0013A200AABBCCDD",
                                      "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    assert len(pd.read_csv(tmp_path / "r" / "samples.csv")) == len(b)


def test_16_bit_sources_of_0x81_frames(tmp_path):
    a = still_then_moving(250, 50)
    frames = brace_frames(a, frame_type=0x81, source16=0x1A2B) + brace_frames(
        a[:100], frame_type=0x81, source16=0x0042, start_s=2.6)
    d = _capture(tmp_path, frames)
    meta = json.loads((d / "session.json").read_text())
    assert meta["brace_address"] == "1A2B" and meta["link_stats"]["sources"]["0042"]["packets"] == 20


@pytest.mark.parametrize("text", ["xyz", "0013A20040A1B2", "12345", ""])
def test_a_bad_brace_address_is_refused(text, tmp_path):
    from elltio.pipeline.cli import app

    with pytest.raises(ConfigError, match="--brace"):
        parse_address(text)
    result = CliRunner().invoke(app, ["capture", "--simulate", "--brace", text, "--out", str(tmp_path / "s")])
    assert result.exit_code == 2 and "--brace" in result.output and not (tmp_path / "s").exists()


def test_addresses_read_as_typed():
    assert parse_address("0x0013a20040a1b2c3") == "0013A20040A1B2C3"
    assert parse_address("00:13:A2:00:40:A1:B2:C3") == "0013A20040A1B2C3"
    assert parse_address("1a2b") == "1A2B"
