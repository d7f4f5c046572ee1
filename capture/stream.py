"""The one pure path from port bytes to samples, shared by live capture and replay.

:class:`SampleStream` chains the frame decoder, the brace binding
(:class:`~elltio.capture.sources.SourceBook`: one brace per session), the
:class:`~elltio.capture.receiver.Receiver` and the calibration of each brace
epoch (:class:`~elltio.capture.epochs.Epoch`). It depends only on the bytes
and on the PC arrival time given with each chunk, never on how the chunks
were cut nor on any clock, so decoding a session's ``raw.bin`` again with
its ``arrivals.csv`` gives bit for bit the same ``samples.csv`` as the live
capture did. PC times place a brace restart on the session clock (the brace
clock restarted); everything else is timed by the brace clock.

Samples of a calibration window are held back until the zero counts are
known, then released with all the others: every good sample of a calibrated
epoch is kept. After a restart the samples before the new still window are
never written (a gap of kind ``uncalibrated``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from elltio.capture.calibration import Calibration, CalibrationSettings
from elltio.capture.epochs import Epoch, RawRow
from elltio.capture.errors import CalibrationError
from elltio.capture.protocol import FrameDecoder, PayloadError, RxFrame, decode_samples_payload
from elltio.capture.receiver import JOINTS, JointConfig, Receiver, counts_to_angles, joint_configs
from elltio.capture.sources import SourceBook, source_address

CSV_HEADER = "t_s," + ",".join(f"{j}_rad" for j in JOINTS) + "\n"

#: A sample as written: (t_s on the session clock, hip_rad, knee_rad, ankle_rad).
Row = tuple[float, float, float, float]


def format_rows(rows: list[Row]) -> str:
    """CSV lines of samples (the only formatting of ``samples.csv``, live and replay)."""
    return "".join(f"{t:.6f},{a:.9g},{b:.9g},{c:.9g}\n" for t, a, b, c in rows)


def _us(pc_s: float | None) -> int | None:
    return None if pc_s is None else int(round(pc_s * 1e6))


class SampleStream:
    """Bytes in, calibrated samples out (pure; see the module doc).

    Parameters
    ----------
    api_mode
        1 or 2.
    joints
        Per-joint conversion (default: the brace configuration's).
    settings
        Calibration settings (still window, motion threshold, reference pose).
    calibration
        A calibration to use for the first epoch instead of its first seconds.
    max_length
        Longest frame data accepted by the decoder.
    brace
        The source address to record (``--brace``); default: the first valid samples packet's.
    pc_scale
        Brace seconds per PC second (1; a simulator's speed factor), to place restarts.
    """

    def __init__(
        self,
        api_mode: int = 2,
        joints: dict[str, JointConfig] | None = None,
        settings: CalibrationSettings | None = None,
        calibration: Calibration | None = None,
        max_length: int = 256,
        brace: str | None = None,
        pc_scale: float = 1.0,
    ) -> None:
        self.decoder = FrameDecoder(api_mode=api_mode, max_length=max_length)
        self.receiver = Receiver()
        self.sources = SourceBook(brace)
        self.joints = joints if joints is not None else joint_configs()
        self.settings = settings or CalibrationSettings()
        self._given = calibration
        self.pc_scale = float(pc_scale)
        self.epochs: list[Epoch] = []
        self.restart_gaps: list[dict[str, Any]] = []
        self.rows_out = 0
        self.last_row: Row | None = None
        self.last_rssi: int | None = None  # -dBm of the bound brace's last packet (0x80/0x81)
        self.packets = 0  # samples packets accepted from the bound brace
        self._last_pc_us: int | None = None

    # ---------------------------------------------------------------- state
    @property
    def calibration(self) -> Calibration | None:
        """The first epoch's calibration (the session's), once known."""
        return self.epochs[0].calibration if self.epochs else self._given

    @property
    def epoch(self) -> Epoch | None:
        """The current brace epoch (None before the first sample)."""
        return self.epochs[-1] if self.epochs else None

    @property
    def origin_us(self) -> int | None:
        """Brace time (unwrapped us) of the first sample: ``t_s`` counts from it."""
        return self.epochs[0].origin_us if self.epochs else None

    @property
    def state(self) -> str:
        """``calibrating`` (first epoch), ``recalibrating`` (after a restart) or ``recording``."""
        ep = self.epoch
        if ep is None or ep.calibration is None:
            return "recalibrating" if ep is not None and ep.index else "calibrating"
        return "recording"

    @property
    def window_open(self) -> bool:
        """Whether the session's calibration window is still running (for the one-brace rule)."""
        ep = self.epoch
        return ep is None or (ep.index == 0 and ep.last_us - ep.origin_us < ep.window_us())

    @property
    def last_t_us(self) -> int | None:
        """Session time (us) of the last sample received from the bound brace."""
        ep = self.epoch
        return None if ep is None else ep.session_us(ep.last_us)

    # ---------------------------------------------------------------- decoding
    def feed(self, data: bytes, pc_time: float | None = None) -> list[Row]:
        """Decode bytes (arrived at PC time ``pc_time`` s); return the samples now ready, in order.

        Raises
        ------
        CalibrationError
            The still window of the first epoch is complete and the leg moved during it.
        BraceConflictError
            Two braces during the calibration window, none named.
        """
        return self._process(self.decoder.feed(data), _us(pc_time))

    def _process(self, frames: list[Any], pc_us: int | None) -> list[Row]:
        out: list[Row] = []
        pc_s = None if pc_us is None else pc_us / 1e6
        for frame in frames:
            if type(frame) is not RxFrame:
                continue
            address = source_address(frame)
            self.sources.frame(address, pc_s)
            try:
                packet = decode_samples_payload(frame.payload)
            except PayloadError as exc:
                if self.sources.bound in (None, address):
                    self.receiver.reject(exc.reason)
                continue
            if not self.sources.packet(address, self.window_open):
                continue
            out += self._packet(packet, frame.rssi_dbm, pc_us)
        return out

    def _packet(self, packet: Any, rssi: int | None, pc_us: int | None) -> list[Row]:
        rows = self.receiver.push(packet, None if pc_us is None else pc_us / 1e6)
        if not rows:
            return []
        self.packets += 1
        self.last_rssi = rssi
        if not self.epochs:
            self.epochs.append(Epoch(0, rows[0][0], 0, self._given, self.settings, self.joints))
        elif self.receiver.epoch > self.epoch.index:
            self._restart(rows, packet.period_us, pc_us)
        self._last_pc_us = pc_us
        return self._convert(self.epoch, self.epoch.add(rows, packet.period_us))

    def _restart(self, rows: list[RawRow], period_us: int, pc_us: int | None) -> None:
        """A brace restart: close the epoch, place the new one on the session clock by PC times."""
        old = self.epoch
        old.close(final=False)
        last = old.session_us(old.last_us)
        earliest = last + max(old.period_us, 1)
        if pc_us is not None and self._last_pc_us is not None:
            since = int(round((pc_us - self._last_pc_us) * self.pc_scale))
            offset, how = max(earliest, last + since - (rows[-1][0] - rows[0][0])), "pc_arrival"
        else:
            offset, how = earliest, "no_pc_time"
        new = Epoch(old.index + 1, rows[0][0], offset, None, self.settings, self.joints, how)
        self.epochs.append(new)
        duration = offset - earliest
        self.restart_gaps.append({
            "t_s": earliest / 1e6, "duration_s": duration / 1e6,
            "samples_missing": int(round(duration / period_us)) if period_us else 0,
            "packets_lost": 0, "kind": "brace_restart", "epoch": new.index, "placed_by": how,
        })

    def finish(self) -> list[Row]:
        """End of stream: judge the decoder's held-back bytes; close the current epoch.

        Raises
        ------
        CalibrationError
            The stream ended inside the first epoch's still window, or the leg moved in it.
        """
        rows = self._process(self.decoder.flush(), None)
        if self.epoch is not None:
            self.epoch.close(final=True)
        return rows

    def _convert(self, epoch: Epoch, rows: list[RawRow]) -> list[Row]:
        if not rows:
            return []
        arr = np.asarray(rows, dtype=np.int64).reshape(-1, 4)
        angles = counts_to_angles(arr[:, 1:], self.joints, epoch.calibration.zero_count)
        t_s = (epoch.offset_us + (arr[:, 0] - epoch.origin_us)) / 1e6
        out = [(float(t), float(a), float(b), float(c)) for t, (a, b, c) in zip(t_s, angles)]
        self.rows_out += len(out)
        self.last_row = out[-1]
        return out

    # ---------------------------------------------------------------- reporting
    def stats(self) -> dict[str, Any]:
        """Decoder and receiver counters, per-source counts, JSON-ready."""
        return {
            "decoder": self.decoder.stats.as_dict(),
            "receiver": self.receiver.stats.as_dict(),
            "sources": self.sources.as_dict(),
            "samples_out": self.rows_out,
            "samples_pending_calibration": 0 if self.epoch is None else len(self.epoch.pending),
        }

    def gaps(self) -> list[dict[str, Any]]:
        """Every gap on the session clock (``t_s``), its length, the samples missing, its kind."""
        out = []
        for g in self.receiver.gaps:
            ep = self.epochs[g.epoch]
            out.append({
                "t_s": ep.session_us(g.t_us) / 1e6, "duration_s": g.duration_us / 1e6,
                "samples_missing": g.samples_missing, "packets_lost": g.packets_lost, "kind": g.kind,
                "epoch": g.epoch,
            })
        out += [dict(g) for g in self.restart_gaps]
        out += [g for g in (ep.gap() for ep in self.epochs) if g is not None]
        return sorted(out, key=lambda g: g["t_s"])

    def epochs_meta(self) -> list[dict[str, Any]]:
        """The brace epochs as ``session.json`` lists them."""
        return [ep.meta() for ep in self.epochs]


def stream_meta(stream: SampleStream) -> dict[str, Any]:
    """What a stream adds to ``session.json``: brace address, link stats, gaps, calibration, epochs."""
    cal = stream.calibration
    return {
        "brace_address": stream.sources.bound,
        "link_stats": stream.stats(),
        "gaps": stream.gaps(),
        "calibration": None if cal is None else cal.to_dict(),
        "epochs": stream.epochs_meta(),
    }


__all__ = ["SampleStream", "format_rows", "stream_meta", "CSV_HEADER", "CalibrationError", "Row"]
