"""Brace restarts (spec 1.1): a new epoch, the raw bytes kept, angles again after a new still window.

digi-xbee frames through a real pseudo-terminal and pyserial; the brace clock runs 5x the PC's.
"""

import json

import numpy as np
import pandas as pd
import pytest
from digi_frames import RecordingView, TimedBrace, brace_frames, still_then_moving

from elltio.capture.capture import capture_session
from elltio.capture.protocol import SamplesPacket
from elltio.capture.receiver import Receiver
from elltio.capture.replay import replay

RPC = 2 * np.pi / 512
SPEED = 5.0


def _restart_session(tmp_path, view=False):
    before = still_then_moving(250, 200)  # 4.5 s: calibrated on the first 2 s
    move = np.tile([10, 20, 30], (100, 1)) + np.arange(100)[:, None] // 3  # 1 s to the reference posture
    after = np.vstack([move, still_then_moving(250, 150, base=move[-1])])
    frames = brace_frames(before, t0_us=5_000_000, seq0=200)
    frames += brace_frames(after, t0_us=1234, seq0=0, start_s=5.0)  # rebooted: 0.5 s without samples
    brace = TimedBrace(frames, speed=SPEED)
    try:
        capture_session(brace.port, tmp_path / "s", live=view, on_started=brace.start, stop=brace.drained,
                        extra_meta={"simulator": {"speed": SPEED}})
    finally:
        brace.stop()
    return tmp_path / "s", before, after


def test_a_restart_starts_a_new_epoch_recalibrated_on_a_still_window(tmp_path):
    view = RecordingView()
    d, before, after = _restart_session(tmp_path, view)
    meta = json.loads((d / "session.json").read_text())
    csv = pd.read_csv(d / "samples.csv")
    first, second = meta["epochs"]
    why = (meta["gaps"], meta["link_stats"]["receiver"], meta["link_stats"]["decoder"])
    assert second["calibration"] is not None and first["samples_written"] == len(before) == 450, why
    assert second["samples_written"] == 400 and second["samples_uncalibrated"] == 100  # moving to the pose
    assert second["start_s"] == pytest.approx(5.0, abs=0.15)  # placed by the PC arrival times
    assert second["first_written_s"] == pytest.approx(second["start_s"] + 1.0, abs=1e-9)
    kinds = [(g["kind"], g["samples_missing"]) for g in meta["gaps"]]
    assert kinds[0][0] == "brace_restart" and kinds[1] == ("uncalibrated", 100)
    restart = meta["gaps"][0]
    assert restart["t_s"] == pytest.approx(4.5) and restart["duration_s"] == pytest.approx(0.5, abs=0.15)
    assert meta["link_stats"]["receiver"]["restarts"] == 1 and meta["link_stats"]["receiver"]["time_backwards"] == 0
    t = csv["t_s"].to_numpy()
    assert len(t) == 850 and np.all(np.diff(t) > 0)
    for ep, rows, sent in ((first, slice(0, 450), before), (second, slice(450, None), after[100:])):
        zero = ep["calibration"]["zero_count"]
        back = np.column_stack([csv[f"{j}_rad"][rows] / RPC + zero[j] for j in ("hip", "knee", "ankle")])
        assert np.array_equal(np.rint(back).astype(int), sent)  # every count, bit for bit
    assert np.allclose(csv[["hip_rad", "knee_rad", "ankle_rad"]][450:650], 0.0)  # the reference posture
    states = [s["state"] for _, s in view.snaps]
    assert "recalibrating" in states and states.index("recalibrating") > states.index("recording")
    assert view.snaps[-1][1]["epoch"] == 1 and "brace restarted 1 time" in view.summary


def test_replay_of_a_restarted_session_is_bit_for_bit(tmp_path):
    d, _, _ = _restart_session(tmp_path)
    out = replay(d / "raw.bin", tmp_path / "again")
    assert (out / "samples.csv").read_bytes() == (d / "samples.csv").read_bytes()
    a, b = (json.loads((x / "session.json").read_text()) for x in (d, out))
    assert a["gaps"] == b["gaps"] and [e["samples_written"] for e in a["epochs"]] == [450, 400]


def pkt(seq, t0, n=5, period=10000):
    return SamplesPacket(seq % 65536, t0 % 2**32, period, 0, tuple((k, k, k) for k in range(n)))


@pytest.mark.parametrize("last,new,restart", [
    ((500, 25_000_000), (0, 1000), True),          # seq back 500, t0 back: a restart
    ((500, 25_000_000), (450, 22_500_000), False),  # back by 50 (< 100): a late packet
    ((120, 6_000_000), (30, 0), False),            # seq back by 90 (< 100): a late packet
    ((65535, 1_000_000), (0, 1_050_000), False),   # a seq wrap, time forward
    ((900, 2**32 - 20_000), (3, 4000), True),      # after an unwrap, t0 restarts below one period
    ((900, 2**32 - 20_000), (0, 30_000), False),   # a seq back with t0 wrapping forward: no restart
])
def test_what_a_restart_is(last, new, restart):
    r = Receiver()
    r.push(pkt(*last))
    r.push(pkt(*new))
    assert (r.epoch == 1) is restart and r.stats.restarts == int(restart)
    if restart:
        assert r.first_t_us == new[1] and r.stats.samples == 10 and r.stats.time_backwards == 0
