"""The live view a therapist can trust: NO DATA, loss, RSSI, a steady rate, 80 columns.

digi-xbee 0x80 frames (with RSSI) through a real pseudo-terminal and pyserial; the view
itself is drawn on another real pseudo-terminal of 80 columns.
"""

import fcntl
import os
import re
import struct
import termios
import threading

import numpy as np
from digi_frames import RecordingView, TimedBrace, brace_frames, still_then_moving

from elltio.capture.capture import capture_session
from elltio.capture.live import LiveView

SPEED = 2.0  # the brace clock runs twice the PC's: a 2 s outage lasts 1 s here
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class Tee:
    def __init__(self, *views):
        self.views = views

    def update(self, snap):
        for v in self.views:
            v.update(snap)

    def close(self, summary):
        for v in self.views:
            v.close(summary)


class Terminal:
    """A pseudo-terminal of 80 columns; what is drawn on it is kept in ``screen``."""

    def __init__(self, columns=80):
        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
        self.out = os.fdopen(slave, "w", encoding="utf-8")
        self.screen = bytearray()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            self.screen += data

    def close(self):
        self.out.close()
        self._thread.join(2.0)
        os.close(self.master)
        return self.screen.decode("utf-8", "replace")


def _outage_stream():
    """2.5 s still, 1.5 s moving, 2 s of radio outage (40 packets lost), 1 s moving; 0x80, RSSI -55 dBm."""
    counts = still_then_moving(250, 450)
    frames = brace_frames(counts, frame_type=0x80, rssi=55)
    out = [(due, f) for due, f in frames if not 4.0 <= due < 6.0]
    return out, len(frames) - len(out)


def test_no_data_within_half_a_second_loss_rssi_and_a_steady_rate(tmp_path):
    frames, lost_packets = _outage_stream()
    brace, rec, term = TimedBrace(frames, speed=SPEED), RecordingView(), Terminal()
    view = Tee(rec, LiveView(term.out, interval_s=0.05))
    try:
        capture_session(brace.port, tmp_path / "s", live=view, on_started=brace.start, stop=brace.drained,
                        extra_meta={"simulator": {"speed": SPEED}})
    finally:
        brace.stop()
    screen = term.close()
    snaps = rec.snaps
    for t, s in snaps:  # NO DATA within 0.5 s of the last packet, never while packets come
        if s["last_packet_s"] is not None and t - s["last_packet_s"] > 0.5:
            assert s["state"] == "no_data", (t - s["last_packet_s"], s["state"])
        if s["last_packet_s"] is not None and t - s["last_packet_s"] < 0.2:
            assert s["state"] != "no_data"
    outage = [s for _, s in snaps if s["state"] == "no_data" and s["last_packet_s"] is not None]
    assert len(outage) >= 5 and all(s["samples_per_s"] == 0.0 for s in outage)
    lost = [s["lost_samples"] for s in outage]
    assert lost[-1] > lost[0] > 0  # the lost count grows during the outage, not when the link returns
    assert outage[-1]["loss_pct_10s"] > 10 and 0 < outage[-1]["loss_pct_session"] <= outage[-1]["loss_pct_10s"]
    final = snaps[-1][1]
    assert final["lost_samples"] == lost_packets * 5 and final["rssi_dbm"] == -55
    assert final["source"] == "0013A20040A1B2C3" and final["epoch"] == 0
    steady = [s["samples_per_s"] for t, s in snaps if s["state"] == "recording" and s["samples_per_s"]
              and s["elapsed_s"] > 3.0 / SPEED]
    assert len(steady) > 10 and np.ptp(steady) < 1.0 and abs(np.median(steady) - 100.0) < 0.5
    states = [s["state"] for _, s in snaps]
    assert states.index("calibrating") < states.index("recording")
    text = ANSI.sub("", screen)
    lines = [line for chunk in text.split("\n") for line in chunk.split("\r")]
    panel = [line for line in lines if line[:1] in "╭│╰"]
    assert len(panel) > 20 and max(len(line) for line in panel) <= 80  # fits 80 columns: no wrapping
    assert max(len(line) for line in lines[lines.index(next(x for x in lines if x.startswith("session:"))) + 1:]) <= 80
    for word in ("NO DATA", "RECORDING", "CALIBRATING", "RSSI -55 dBm", "0013A20040A1B2C3", "(10 s)", "(session)"):
        assert word in text, word
