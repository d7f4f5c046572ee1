"""The one pure path from port bytes to samples, shared by live capture and replay.

:class:`SampleStream` chains the frame decoder, the :class:`~elltio.capture.receiver.Receiver`
and the calibration. It depends only on the bytes (never on how they were
chunked, nor on any clock), so decoding a session's ``raw.bin`` again gives
bit for bit the same ``samples.csv`` as the live capture did: the live path
only adds the port reading and the PC arrival times (used for the drift
estimate, never for the samples).

Samples of the calibration window (the first ``still_s`` seconds of brace
time) are held back until the zero counts are known, then released with all
the others: every good sample is kept.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from elltio.capture.calibration import Calibration, CalibrationSettings, calibrate
from elltio.capture.errors import CalibrationError
from elltio.capture.protocol import FrameDecoder, PayloadError, RxFrame, decode_samples_payload
from elltio.capture.receiver import JOINTS, JointConfig, Receiver, counts_to_angles, joint_configs

CSV_HEADER = "t_s," + ",".join(f"{j}_rad" for j in JOINTS) + "\n"

#: A sample as written: (t_s from the first sample, hip_rad, knee_rad, ankle_rad).
Row = tuple[float, float, float, float]


def format_rows(rows: list[Row]) -> str:
    """CSV lines of samples (the only formatting of ``samples.csv``, live and replay)."""
    return "".join(f"{t:.6f},{a:.9g},{b:.9g},{c:.9g}\n" for t, a, b, c in rows)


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
        A calibration to use instead of calibrating from the first seconds.
    max_length
        Longest frame data accepted by the decoder.
    """

    def __init__(
        self,
        api_mode: int = 2,
        joints: dict[str, JointConfig] | None = None,
        settings: CalibrationSettings | None = None,
        calibration: Calibration | None = None,
        max_length: int = 256,
    ) -> None:
        self.decoder = FrameDecoder(api_mode=api_mode, max_length=max_length)
        self.receiver = Receiver()
        self.joints = joints if joints is not None else joint_configs()
        self.settings = settings or CalibrationSettings()
        self.calibration = calibration
        self._pending: list[tuple[int, int, int, int]] = []
        self.rows_out = 0
        self.last_row: Row | None = None

    @property
    def origin_us(self) -> int | None:
        """Brace time (unwrapped us) of the first sample: ``t_s`` counts from it."""
        return self.receiver.first_t_us

    def feed(self, data: bytes, pc_time: float | None = None) -> list[Row]:
        """Decode bytes; return the samples now ready (calibrated), in time order.

        Raises
        ------
        CalibrationError
            When the still window is complete and the leg moved during it.
        """
        return self._process(self.decoder.feed(data), pc_time)

    def _process(self, frames: list[Any], pc_time: float | None) -> list[Row]:
        fresh: list[tuple[int, int, int, int]] = []
        for frame in frames:
            if not isinstance(frame, RxFrame):
                continue
            try:
                packet = decode_samples_payload(frame.payload)
            except PayloadError as exc:
                self.receiver.reject(exc.reason)
                continue
            fresh.extend(self.receiver.push(packet, pc_time))
        if not fresh:
            return []
        if self.calibration is None:
            self._pending.extend(fresh)
            end = self.origin_us + int(round(self.settings.still_s * 1e6))
            if self._pending[-1][0] < end:
                return []
            window = [r for r in self._pending if r[0] < end]
            self._calibrate(window)
            fresh, self._pending = self._pending, []
        return self._convert(fresh)

    def finish(self) -> list[Row]:
        """End of stream: judge the decoder's held-back bytes, calibrate if the window never completed.

        Raises
        ------
        CalibrationError
            Too few samples or motion in the window.
        """
        rows = self._process(self.decoder.flush(), None)
        if self.calibration is not None or not self._pending:
            return rows
        self._calibrate(self._pending)
        fresh, self._pending = self._pending, []
        return self._convert(fresh)

    def _calibrate(self, window: list[tuple[int, int, int, int]]) -> None:
        arr = np.asarray(window, dtype=np.int64).reshape(-1, 4)
        t_s = (arr[:, 0] - self.origin_us) * 1e-6
        self.calibration = calibrate(t_s, arr[:, 1:], self.joints, self.settings)

    def _convert(self, rows: list[tuple[int, int, int, int]]) -> list[Row]:
        arr = np.asarray(rows, dtype=np.int64).reshape(-1, 4)
        angles = counts_to_angles(arr[:, 1:], self.joints, self.calibration.zero_count)
        t_s = (arr[:, 0] - self.origin_us) / 1e6
        out = [(float(t), float(a), float(b), float(c)) for t, (a, b, c) in zip(t_s, angles)]
        self.rows_out += len(out)
        self.last_row = out[-1]
        return out

    def stats(self) -> dict[str, Any]:
        """Decoder and receiver counters, JSON-ready."""
        return {
            "decoder": self.decoder.stats.as_dict(),
            "receiver": self.receiver.stats.as_dict(),
            "samples_out": self.rows_out,
            "samples_pending_calibration": len(self._pending),
        }

    def gaps(self) -> list[dict[str, Any]]:
        """Every gap, its time in ``t_s`` (relative to the first sample) and length."""
        origin = self.origin_us or 0
        return [
            {
                "t_s": (g.t_us - origin) / 1e6,
                "duration_s": g.duration_us / 1e6,
                "samples_missing": g.samples_missing,
                "packets_lost": g.packets_lost,
                "kind": g.kind,
            }
            for g in self.receiver.gaps
        ]


__all__ = ["SampleStream", "format_rows", "CSV_HEADER", "CalibrationError", "Row"]
