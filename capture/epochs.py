"""Brace epochs: the stretches between brace restarts, each with its own zero counts.

A brace that restarts (spec 1.1, "Brace restart") counts again from the pose
the leg is in, so every epoch needs its own calibration. An :class:`Epoch`
holds its samples back until then:

- the first epoch calibrates on the first ``still_s`` seconds, as the session
  always has (the leg moved: :class:`~elltio.capture.errors.CalibrationError`),
  unless a calibration was given;
- a later epoch (after a restart) waits for a still window of ``still_s``
  seconds: the therapist, told by the live view, brings the leg to the
  reference posture and holds it there. Windows are tried every
  :data:`RECAL_STEP_S` from the epoch's first sample; the samples before the
  first still one are never written (a gap of kind ``uncalibrated``).

Times: within an epoch, brace time (unwrapped, us); on the session clock an
epoch starts at ``offset_us`` (0 for the first; later ones are placed by the
PC arrival times, the brace clock having restarted). Pure: no I/O, no clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from elltio.capture.calibration import Calibration, CalibrationSettings, calibrate
from elltio.capture.errors import CalibrationError
from elltio.capture.receiver import JointConfig

#: Seconds between two still windows tried after a restart.
RECAL_STEP_S = 0.25

RawRow = tuple[int, int, int, int]


class Epoch:
    """One brace epoch: its clock's origin, its place on the session clock, its calibration.

    Parameters
    ----------
    index
        0 for the session's first epoch.
    origin_us
        Brace time (unwrapped, us) of its first sample.
    offset_us
        Session time (us) of its first sample.
    calibration
        Zero counts given for it (only the first epoch may have them).
    placed_by
        How ``offset_us`` was found: ``"start"``, ``"pc_arrival"`` or ``"no_pc_time"``.
    """

    def __init__(self, index: int, origin_us: int, offset_us: int, calibration: Calibration | None,
                 settings: CalibrationSettings, joints: dict[str, JointConfig], placed_by: str = "start") -> None:
        self.index, self.origin_us, self.offset_us = index, origin_us, offset_us
        self.calibration, self.settings, self.joints = calibration, settings, joints
        self.placed_by = placed_by
        self.pending: list[RawRow] = []
        self.written = 0
        self.uncalibrated = 0  # samples never written: no zero counts for them
        self.first_written_us: int | None = None
        self.last_us = origin_us  # brace time of the last sample received
        self.period_us = 0

    @property
    def strict(self) -> bool:
        """The first epoch calibrates on its first window, or refuses."""
        return self.index == 0

    def session_us(self, t_us: int) -> int:
        """Session time (us) of a brace time of this epoch."""
        return self.offset_us + t_us - self.origin_us

    def add(self, rows: list[RawRow], period_us: int) -> list[RawRow]:
        """New samples; return those ready to write (calibrated), in order.

        Raises
        ------
        CalibrationError
            First epoch only: the leg moved during the still window.
        """
        if not rows:
            return []
        self.last_us, self.period_us = rows[-1][0], period_us
        if self.calibration is None:
            self.pending.extend(rows)
            rows = self._calibrate_strict() if self.strict else self._calibrate_sliding()
        return self._out(rows)

    def _out(self, rows: list[RawRow]) -> list[RawRow]:
        if rows:
            if self.first_written_us is None:
                self.first_written_us = rows[0][0]
            self.written += len(rows)
        return rows

    def window_us(self) -> int:
        """Length of the still window (us)."""
        return int(round(self.settings.still_s * 1e6))

    def _calibrate(self, window: list[RawRow]) -> Calibration:
        arr = np.asarray(window, dtype=np.int64).reshape(-1, 4)
        return calibrate((arr[:, 0] - self.origin_us) * 1e-6, arr[:, 1:], self.joints, self.settings)

    def _calibrate_strict(self) -> list[RawRow]:
        end = self.origin_us + self.window_us()
        if self.pending[-1][0] < end:
            return []
        self.calibration = self._calibrate([r for r in self.pending if r[0] < end])
        ready, self.pending = self.pending, []
        return ready

    def _calibrate_sliding(self) -> list[RawRow]:
        step = int(round(RECAL_STEP_S * 1e6))
        while self.pending:
            start = self.pending[0][0]
            end = start + self.window_us()
            if self.pending[-1][0] < end:
                return []
            try:
                self.calibration = self._calibrate([r for r in self.pending if r[0] < end])
            except CalibrationError:  # not still (or too few samples): try the next window
                cut = next((k for k, r in enumerate(self.pending) if r[0] >= start + step), len(self.pending))
                self.uncalibrated += cut
                del self.pending[:cut]
                continue
            ready, self.pending = self.pending, []
            return ready
        return []

    def close(self, final: bool) -> None:
        """The epoch ends (a restart, or the end of the stream): what still waits is never written.

        Raises
        ------
        CalibrationError
            ``final`` and the first epoch stopped inside its still window: no
            calibration is made from a shorter window.
        """
        if self.calibration is not None or not self.pending:
            return
        if final and self.strict:
            got = (self.pending[-1][0] - self.origin_us) / 1e6
            raise CalibrationError(
                f"calibration: the capture stopped {got:.2f} s into the {self.settings.still_s:g} s still "
                "window, so no zero counts and no angles were written (raw.bin keeps every byte: "
                "replay it with --calibration FILE, or capture again holding the leg still)"
            )
        self.uncalibrated += len(self.pending)
        self.pending = []

    def gap(self) -> dict[str, Any] | None:
        """The ``uncalibrated`` gap of this epoch (its samples before its calibration), if any."""
        if not self.uncalibrated:
            return None
        end = self.first_written_us if self.first_written_us is not None else self.last_us + self.period_us
        return {
            "t_s": self.offset_us / 1e6, "duration_s": (end - self.origin_us) / 1e6,
            "samples_missing": self.uncalibrated, "packets_lost": 0, "kind": "uncalibrated", "epoch": self.index,
        }

    def meta(self) -> dict[str, Any]:
        """The epoch as ``session.json`` lists it."""
        return {
            "epoch": self.index,
            "start_s": self.offset_us / 1e6,
            "placed_by": self.placed_by,
            "calibration": None if self.calibration is None else self.calibration.to_dict(),
            "samples_written": self.written,
            "samples_uncalibrated": self.uncalibrated,
            "first_written_s": None if self.first_written_us is None
            else self.session_us(self.first_written_us) / 1e6,
        }
