"""A brace and its coordinator radio on a pseudo-terminal, for demos and tests.

:class:`BraceSimulator` opens a pty, exposes the slave path as :attr:`~BraceSimulator.port`
(open it with pyserial like a USB serial port) and streams a demonstration
exactly as the brace and the coordinator XBee would: samples payloads version 1
inside ``0x90`` (or ``0x80``/``0x81``) API frames, API mode 1 or 2, paced to the
baud rate (a pty never overruns, so the simulator paces itself at 10 bits a
byte) and to the brace clock scaled by a speed factor. It injects faults on
request and keeps an exact account of them in :attr:`~BraceSimulator.injected`,
and it answers AT command frames (``0x08``) for AP, BD and NP with ``0x88``
responses, like a real coordinator.

Faults (each a per-packet probability, seeded):

- ``drop``: the packet never reaches the PC (its seq is used: a gap);
- ``corrupt``: one frame-data byte of the payload altered (a bad checksum);
- ``truncate``: the frame cut short, the next frame follows at once;
- ``garbage``: 1 to 16 bytes of line noise (never 0x7E) before the frame;
- ``dup``: the frame sent twice;
- ``overflow``: the brace's buffer overflowed: the packet's samples are never
  sent, no seq is used, and the next packet carries flag bit 7 (the gap shows
  in ``t0_us`` only);
- ``disconnect_after_s``: after that much brace time the pty is closed (the
  port vanishes, as when the USB cable is pulled).
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import select
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from elltio.capture.errors import ConfigError, LinkError
from elltio.capture.frames import FrameDecoder
from elltio.capture.payload import encode_samples_payload
from elltio.capture.protocol import OtherFrame, checksum, encode_frame, encode_rx_frame, escape, unescape
from elltio.capture.ptyport import PtyPort
from elltio.capture.radio import RadioState
from elltio.capture.simoptions import (
    JOINTS,
    Encoder,
    Faults,
    SimulatorOptions,
    default_encoders,
    empty_injected,
)

__all__ = ["BraceSimulator", "Encoder", "Faults", "SimulatorOptions"]


@dataclass
class _Packet:
    index: int  # packet number from 0
    first: int  # first sample index
    n: int
    t0_us: int
    due_s: float  # brace time at which the packet leaves the brace (its last sample)


class BraceSimulator(PtyPort):
    """Stream a demonstration over a pseudo-terminal as the brace and coordinator would.

    Parameters
    ----------
    t
        Sample times of the motion in seconds, regular (the median spacing is
        the sample period). May be empty (an idle radio).
    angles
        Joint -> angles in radians, each the length of ``t``; missing joints are 0.
    options
        :class:`SimulatorOptions`; keyword arguments override its fields.

    Attributes
    ----------
    port : str
        The pty slave path, to open with pyserial.
    injected : dict
        Exact account of the injected faults (see the module docstring).
    sent : dict
        Packets, frames and bytes written, samples delivered intact.
    counts : ndarray
        (N, 3) int64 encoder counts of every sample the brace took (pre-roll included).
    sample_t_s : ndarray
        Brace time of every sample, seconds from the first (pre-roll included).
    """

    def __init__(
        self,
        t: np.ndarray,
        angles: dict[str, np.ndarray],
        options: SimulatorOptions | None = None,
        **overrides: Any,
    ) -> None:
        unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(SimulatorOptions)})
        if unknown:
            raise ConfigError(f"unknown simulator option(s) {unknown}")
        opts = dataclasses.replace(options or SimulatorOptions(), **overrides)
        opts.check()
        self.options = opts
        self.encoders = {**default_encoders(opts.seed), **(opts.encoders or {})}
        self.radio = RadioState(api_mode=opts.api_mode, baud=opts.baud)
        self._build_samples(np.asarray(t, dtype=float), angles)
        self._packets = self._plan_packets()
        self.injected = empty_injected()
        self.sent = {"packets": 0, "frames": 0, "bytes": 0, "samples": 0, "at_commands": 0}
        self.done = threading.Event()
        self._thread: threading.Thread | None = None
        self._rng = random.Random(opts.seed)
        self._next_seq = opts.seq_start
        #: seq -> packet number of every packet formed (see :meth:`packet_counts`).
        self.seq_index: dict[int, int] = {}
        super().__init__()  # the pty, and the stop event

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_exercise(
        cls, exercise: str = "exercise1", duration_s: float | None = None, **kwargs: Any
    ) -> "BraceSimulator":
        """Simulate the paper's exercise 1 or 2 as a therapist would demonstrate it."""
        from elltio.capture import demonstration

        rate = float(kwargs.pop("rate_hz", 100.0))
        seed = int(kwargs.get("seed", 0))
        t, angles = demonstration.generate(exercise, duration_s, rate, seed, lsb_rad=0.0)
        return cls(t, angles, **kwargs)

    @classmethod
    def from_csv(cls, path: str | Path, **kwargs: Any) -> "BraceSimulator":
        """Stream angles read from a session directory or samples CSV."""
        from elltio.capture.session import read_recording

        rec = read_recording(path)
        return cls(rec.t - rec.t[0], rec.angles, **kwargs)

    @classmethod
    def idle(cls, **kwargs: Any) -> "BraceSimulator":
        """A coordinator with a silent brace (answers AT commands only)."""
        kwargs.setdefault("preroll_s", 0.0)
        return cls(np.zeros(0), {}, **kwargs)

    def _build_samples(self, t: np.ndarray, angles: dict[str, np.ndarray]) -> None:
        opts = self.options
        unknown = sorted(set(angles) - set(JOINTS))
        if unknown:
            raise ConfigError(f"angles: unknown joint(s) {unknown}; expected some of {JOINTS}")
        for joint, values in angles.items():
            if len(values) != len(t):
                raise ConfigError(
                    f"angles[{joint!r}]: {len(values)} values for {len(t)} sample times"
                )
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
        if not 1e-4 <= dt <= 0.065:
            raise ConfigError(f"sample spacing {dt!r} s: expected 0.0001 to 0.065 s")
        self.period_us = int(round(dt * 1e6))
        n_pre = int(round(opts.preroll_s / dt)) if len(t) else 0
        cols = []
        for joint in JOINTS:
            pose = float(opts.reference_pose.get(joint, 0.0))
            motion = np.asarray(angles.get(joint, np.zeros(len(t))), dtype=float)
            cols.append(self.encoders[joint].counts(np.concatenate([np.full(n_pre, pose), motion])))
        self.counts = np.stack(cols, axis=1) if cols[0].size else np.zeros((0, 3), np.int64)
        # brace clock ticks of the samples: a gap in t (a recorded session's) stays a gap
        rel = (np.asarray(t) - t[0]) / (self.period_us * 1e-6) if len(t) else np.zeros(0)
        self._ticks = np.concatenate([np.arange(n_pre), n_pre + np.round(rel)]).astype(np.int64)
        self.sample_t_s = self._ticks * (self.period_us * 1e-6)

    def _plan_packets(self) -> list[_Packet]:
        """Group consecutive ticks into packets of at most ``samples_per_packet``."""
        opts, ticks = self.options, self._ticks
        breaks = set((np.flatnonzero(np.diff(ticks) != 1) + 1).tolist())
        packets, first = [], 0
        while first < len(ticks):
            n = 1
            while n < opts.samples_per_packet and first + n < len(ticks) and first + n not in breaks:
                n += 1
            t0 = (opts.t0_start_us + int(ticks[first]) * self.period_us) & 0xFFFFFFFF
            due = int(ticks[first + n - 1]) * self.period_us * 1e-6
            packets.append(_Packet(len(packets), first, n, t0, due))
            first += n
        return packets

    # ------------------------------------------------------------------ accounting

    @property
    def n_packets(self) -> int:
        """Packets the brace forms over the whole demonstration (fewer after an overflow)."""
        return len(self._packets)

    @property
    def lost_samples(self) -> int:
        """Samples that never reach the PC intact (dropped, corrupted, truncated, overflowed)."""
        inj = self.injected
        return (inj["dropped_samples"] + inj["corrupted_samples"] + inj["truncated_samples"]
                + inj["overflow_samples"])

    def line_limited_speed(self) -> float:
        """The fastest speed factor the baud rate allows (10 bits a byte; inf when unpaced)."""
        if not self.options.baud or not self._packets:
            return math.inf
        frame = encode_rx_frame(
            encode_samples_payload(0, 0, self.period_us, 0, [(0, 0, 0)] * self.options.samples_per_packet),
            self.options.frame_type, self.options.source64, self.options.source16,
            api_mode=self.options.api_mode,
        )
        packet_s = self.options.samples_per_packet * self.period_us * 1e-6
        return (self.options.baud / 10.0) / (len(frame) / packet_s)

    def packet_counts(self, packet_index: int) -> np.ndarray:
        """The (n, 3) counts of one packet, by packet number."""
        p = self._packets[packet_index]
        return self.counts[p.first : p.first + p.n]

    # ------------------------------------------------------------------ running

    def start(self) -> "BraceSimulator":
        """Start streaming (and answering AT commands) in a background thread.

        Open the port first: pyserial discards unread input when it opens a
        port, so bytes streamed before would be lost (as with a real radio).
        """
        if self._thread is not None:
            raise LinkError("simulator already started")
        self._thread = threading.Thread(target=self._run, name="brace-simulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop streaming and close the pty (the port vanishes)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5.0)
        self._close()

    def start_when_opened(self, timeout: float | None = None) -> threading.Thread:
        """Start streaming in the background as soon as a program opens the port."""

        def wait_then_start() -> None:
            if self.wait_for_reader(timeout):
                self.start()

        waiter = threading.Thread(target=wait_then_start, name="brace-simulator-wait", daemon=True)
        waiter.start()
        return waiter

    def join(self, timeout: float | None = None) -> bool:
        """Wait until every packet is written (or the port vanished); True when done."""
        return self.done.wait(timeout)

    def __enter__(self) -> "BraceSimulator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            self._loop()
        finally:
            self.done.set()

    def _loop(self) -> None:
        opts = self.options
        faults = opts.faults
        at_decoder = FrameDecoder(api_mode=self.radio.api_mode)
        out = bytearray()
        start = time.monotonic()
        line_free = last_write = start
        k = 0
        while not self._stop.is_set():
            now = time.monotonic()
            brace_s = (now - start) * opts.speed
            cut = faults.disconnect_after_s is not None and brace_s >= faults.disconnect_after_s
            if cut and not out and now - last_write >= _SETTLE_S:
                # the cable is pulled between two frames, every byte written delivered:
                # exact accounting
                self.injected["disconnected"] = True
                self.injected["disconnected_at_s"] = faults.disconnect_after_s
                self._close()
                return
            if not cut and not out and k < len(self._packets):
                pkt = self._packets[k]
                if pkt.due_s <= brace_s and line_free <= now:
                    out += self._packet_bytes(pkt)
                    self.sent["packets"] += 1
                    k += 1
                    if opts.baud:
                        line_free = max(line_free, now) + len(out) * 10.0 / self.radio.baud
            if k >= len(self._packets) and not out and now - last_write >= _SETTLE_S:
                self.done.set()  # (the pty moves written bytes to the slave side a bit later)
            free_at = max(line_free, last_write + _SETTLE_S) if cut else line_free
            timeout = self._next_wait(k, start, now, free_at, bool(out))
            rlist, wlist, _ = select.select(
                [self._master], [self._master] if out else [], [], timeout
            )
            if rlist:
                out += self._answer(at_decoder)
                if at_decoder.api_mode != self.radio.api_mode:
                    at_decoder = FrameDecoder(api_mode=self.radio.api_mode)
            if wlist and out:
                try:
                    written = os.write(self._master, out)
                except BlockingIOError:
                    written = 0
                del out[:written]
                self.sent["bytes"] += written
                last_write = time.monotonic()

    def _next_wait(self, k: int, start: float, now: float, line_free: float, busy: bool) -> float:
        """Seconds until something is due: the next packet, the disconnect (at most 50 ms)."""
        waits = [0.05]
        if not busy and k < len(self._packets):
            waits.append(max(start + self._packets[k].due_s / self.options.speed, line_free) - now)
        if not busy and self.options.faults.disconnect_after_s is not None:
            cut_at = start + self.options.faults.disconnect_after_s / self.options.speed
            waits.append(max(cut_at, line_free) - now)
        return max(0.0, min(waits))

    def _answer(self, decoder: FrameDecoder) -> bytes:
        try:
            data = os.read(self._master, 4096)
        except OSError:  # nothing to read after all, or the pty is closing
            return b""
        out = bytearray()
        for ev in decoder.feed(data):
            if isinstance(ev, OtherFrame) and ev.frame_type in (0x08, 0x09):
                self.sent["at_commands"] += 1
                out += encode_frame(self.radio.respond(ev.data), self.radio.api_mode)
                self.radio.apply_pending()
        return bytes(out)

    def _packet_bytes(self, pkt: _Packet) -> bytes:
        """The bytes on the line for one packet, faults applied and accounted."""
        opts, faults, rng, inj = self.options, self.options.faults, self._rng, self.injected
        if faults.overflow and rng.random() < faults.overflow:
            inj["overflow_events"] += 1
            inj["overflow_samples"] += pkt.n
            self._overflowed = True
            return b""
        seq, self._next_seq = self._next_seq, (self._next_seq + 1) & 0xFFFF
        self.seq_index[seq] = pkt.index
        flags = opts.flags | (0x80 if self._overflowed else 0)
        self._overflowed = False
        if faults.drop and rng.random() < faults.drop:
            inj["dropped_packets"] += 1
            inj["dropped_samples"] += pkt.n
            inj["lost_seqs"].append(seq)
            return b""
        payload = encode_samples_payload(
            seq, pkt.t0_us, self.period_us, flags, self.packet_counts(pkt.index).tolist()
        )
        frame = encode_rx_frame(
            payload, opts.frame_type, opts.source64, opts.source16, api_mode=self.radio.api_mode
        )
        out = bytearray()
        if faults.garbage and rng.random() < faults.garbage and not self._last_truncated:
            burst = bytes(rng.choice(_NOISE) for _ in range(rng.randint(1, 16)))
            inj["garbage_bursts"] += 1
            inj["garbage_bytes"] += len(burst)
            out += burst
        self._last_truncated = False
        if faults.corrupt and rng.random() < faults.corrupt:
            frame = self._corrupt(frame, payload, rng)
            inj["corrupted_frames"] += 1
            inj["corrupted_samples"] += pkt.n
            inj["lost_seqs"].append(seq)
        elif faults.truncate and rng.random() < faults.truncate:
            frame = frame[: rng.randint(1, len(frame) - 1)]
            inj["truncated_frames"] += 1
            inj["truncated_samples"] += pkt.n
            inj["lost_seqs"].append(seq)
            self._last_truncated = True
        else:
            self.sent["samples"] += pkt.n
            if faults.dup and rng.random() < faults.dup:
                inj["duplicates"] += 1
                out += frame
        out += frame
        self.sent["frames"] += 1
        return bytes(out)

    _last_truncated = False
    _overflowed = False

    def _corrupt(self, frame: bytes, payload: bytes, rng: random.Random) -> bytes:
        """Alter one payload byte (never the length) and keep the old checksum: it always fails."""
        mode = self.radio.api_mode
        body = unescape(frame[1:]) if mode == 2 else frame[1:]
        data = bytearray(body[2:-1])
        pos = len(data) - len(payload) + rng.randrange(len(payload))
        data[pos] ^= rng.randint(1, 255)
        bad = body[:2] + bytes(data) + bytes((checksum(body[2:-1]),))
        return b"\x7e" + (escape(bad) if mode == 2 else bad)


#: Seconds between the last write and ``done``: the kernel hands bytes written to
#: a pty master to the slave side asynchronously (a few ms, more on a busy machine).
_SETTLE_S = 0.1
#: Line-noise byte values: anything but the start delimiter (so the fault is exactly "garbage").
_NOISE = tuple(b for b in range(256) if b != 0x7E)
