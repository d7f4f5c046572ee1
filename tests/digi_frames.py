"""Receive frames built by Digi's own library (digi-xbee), independently of our encoder."""

import os
import select
import threading
import time

from digi.xbee.models.address import XBee16BitAddress, XBee64BitAddress
from digi.xbee.models.mode import OperatingMode
from digi.xbee.packets.common import ReceivePacket
from digi.xbee.packets.raw import RX16Packet, RX64Packet

from elltio.capture.payload import encode_samples_payload
from elltio.capture.ptyport import PtyPort

ADDR64 = 0x0013A20040A1B2C3
ADDR16 = 0x1A2B


def digi_frame(payload, frame_type=0x90, source64=ADDR64, source16=ADDR16, rssi=40, api_mode=2, options=0x01):
    """The API frame a coordinator hands the PC for an RF payload, as digi-xbee builds it."""
    mode = OperatingMode.ESCAPED_API_MODE if api_mode == 2 else OperatingMode.API_MODE
    a64 = XBee64BitAddress(source64.to_bytes(8, "big"))
    a16 = XBee16BitAddress(source16.to_bytes(2, "big"))
    if frame_type == 0x90:
        packet = ReceivePacket(a64, XBee16BitAddress.from_hex_string("FFFE"), options, rf_data=payload, op_mode=mode)
    elif frame_type == 0x80:
        packet = RX64Packet(a64, rssi, options, rf_data=payload, op_mode=mode)
    else:
        packet = RX16Packet(a16, rssi, options, rf_data=payload, op_mode=mode)
    return bytes(packet.output(escaped=api_mode == 2))


def samples_frame(seq, t0_us, counts, period_us=10000, flags=0, **kw):
    """A samples packet (our payload: the spec's layout) inside a digi-xbee receive frame."""
    return digi_frame(encode_samples_payload(seq, t0_us, period_us, flags, counts), **kw)


def brace_frames(counts, *, t0_us=0, seq0=0, period_us=10000, per_packet=5, start_s=0.0, **frame_kw):
    """A brace's packets of (N, 3) counts as [(brace time the packet leaves, frame bytes)].

    ``start_s`` places the first sample on the test's timeline (a brace that starts later).
    """
    out = []
    for k in range(0, len(counts), per_packet):
        rows = [tuple(int(c) for c in r) for r in counts[k : k + per_packet]]
        t0 = (t0_us + k * period_us) & 0xFFFFFFFF
        seq = (seq0 + k // per_packet) & 0xFFFF
        due = start_s + (k + len(rows) - 1) * period_us * 1e-6
        out.append((due, samples_frame(seq, t0, rows, period_us, **frame_kw)))
    return out


class TimedBrace(PtyPort):
    """A pty on whose master side timed digi-xbee frames are written, paced by brace time x ``speed``.

    Start it once the capture has opened the port (``on_started=brace.start``):
    pyserial discards what waits in a port when it opens it.
    """

    def __init__(self, frames, speed=1.0):
        super().__init__()
        self.frames = sorted(frames, key=lambda f: f[0])
        self.speed = speed
        self.done = threading.Event()
        self.sent = 0

    def start(self):
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        t_start = time.monotonic()
        try:
            for due, data in self.frames:
                wait = t_start + due / self.speed - time.monotonic()
                if self._stop.is_set() or (wait > 0 and self._stop.wait(wait)):
                    return
                view = memoryview(data)
                while view and not self._stop.is_set():
                    select.select([], [self._master], [], 0.1)
                    try:
                        view = view[os.write(self._master, view):]
                    except BlockingIOError:
                        continue
                self.sent += 1
        finally:
            self._done_at = time.monotonic()
            self.done.set()

    def drained(self):
        """Everything written and read by the port's reader.

        The kernel hands what the master side wrote to the slave side a little
        later (more on a busy machine): 0.2 s after the last write, nothing waits.
        """
        return self.done.is_set() and time.monotonic() - self._done_at >= 0.2 and self.unread_bytes() == 0

    def stop(self):
        """Stop writing, then close the pty (never the other way: its fd numbers get reused)."""
        self._stop.set()
        thread = getattr(self, "_thread", None)
        if thread is not None:
            thread.join(5.0)
        self._close()


def still_then_moving(n_still, n_move, base=(100, 200, 300), step=(0, 1, -1), every=3):
    """(N, 3) counts: the leg held still, then moving steadily (one count every ``every`` samples)."""
    import numpy as np

    still = np.tile(base, (n_still, 1))
    ramp = np.arange(1, n_move + 1)[:, None] // every * np.asarray(step)
    return np.vstack([still, np.asarray(base) + ramp]).astype(np.int64)


def start_when_opened(brace, timeout=30.0):
    """Start a :class:`TimedBrace` as soon as a program opens its port."""

    def wait_then_start():
        if brace.wait_for_reader(timeout):
            brace.start()

    threading.Thread(target=wait_then_start, daemon=True).start()


class RecordingView:
    """A view that keeps every snapshot it is given (what a screen would show), and the summary."""

    def __init__(self):
        self.snaps = []
        self.summary = None

    def update(self, snap):
        self.snaps.append((time.monotonic(), {k: v for k, v in snap.items() if k != "meta"}))

    def close(self, summary):
        self.summary = summary
