"""From samples packets to samples: sequence and time unwrapping, gaps, counts to angles.

The :class:`Receiver` is pure (no I/O, no clock): it gets the decoded
:class:`~elltio.capture.protocol.SamplesPacket` objects in arrival order and returns
the samples they carry, each at its brace time (``t0_us`` unwrapped, in
microseconds), with the damage counted:

- ``seq`` jumps by k > 1: k - 1 packets lost. The number of samples missing
  comes from the brace clock (the expected time of the next sample against
  the packet's ``t0_us``), so it is exact whatever the lost packets held; a
  :class:`Gap` is recorded. Nothing is interpolated.
- ``seq`` repeats: a duplicate; ``seq`` back by less than 100: a late packet.
  Both are dropped and counted.
- The overflow flag (bit 7): the brace itself dropped samples; the time jump
  is recorded as a gap of kind ``"overflow"``.
- A brace restart (spec 1.1): ``seq`` back by 100 or more together with
  ``t0_us`` going back (or restarting below one period) starts a new epoch
  (:attr:`Receiver.epoch` + 1): the brace clock and the seq start again, and
  the packet is kept. Times are unwrapped within an epoch.
- Any other packet whose ``t0_us`` lies before the last sample kept is dropped
  and counted (``time_backwards``): brace time never goes back in an epoch.

The PC arrival time of each packet may be given beside it; the receiver keeps
running sums to estimate the brace clock's drift against the PC clock, with
its standard error (one line per epoch, one common slope).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from elltio.capture.errors import ConfigError

JOINTS = ("hip", "knee", "ankle")
SEQ_MOD = 1 << 16
T0_MOD = 1 << 32
#: A seq going back by less than this is a late (or duplicate) packet.
LATE_WINDOW = 100


@dataclass(frozen=True)
class JointConfig:
    """Counts-to-angle conversion of one joint (see the brace protocol, "From counts to angles")."""

    counts_per_rev: int = 512
    gear_ratio: float = 1.0
    sign: int = 1
    zero_count: float = 0.0

    @property
    def rad_per_count(self) -> float:
        """Angle of one count, signed (rad)."""
        return self.sign * 2 * math.pi / (self.counts_per_rev * self.gear_ratio)


def joint_configs(brace: dict[str, Any] | None = None) -> dict[str, JointConfig]:
    """Read the ``[joints.*]`` tables of the brace configuration.

    Parameters
    ----------
    brace
        The ``brace`` section of :func:`elltio.capture.config.load_config` (its default if None).

    Raises
    ------
    ConfigError
        A missing joint, a non-positive counts_per_rev or gear_ratio, a sign other than +-1.
    """
    if brace is None:
        from elltio.capture.config import load_config

        brace = load_config()["brace"]
    tables = brace.get("joints", {})
    out: dict[str, JointConfig] = {}
    for joint in JOINTS:
        t = tables.get(joint)
        if not isinstance(t, dict):
            raise ConfigError(f"brace: missing table [joints.{joint}]")
        try:
            cfg = JointConfig(
                int(t.get("counts_per_rev", 512)),
                float(t.get("gear_ratio", 1.0)),
                int(t.get("sign", 1)),
                float(t.get("zero_count", 0.0)),
            )
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"brace: [joints.{joint}] expected numbers, got {t!r}") from exc
        if cfg.counts_per_rev <= 0 or not cfg.gear_ratio > 0:
            raise ConfigError(
                f"brace: [joints.{joint}] counts_per_rev and gear_ratio must be > 0, "
                f"got {cfg.counts_per_rev} and {cfg.gear_ratio}"
            )
        if cfg.sign not in (1, -1):
            raise ConfigError(f"brace: [joints.{joint}] sign must be 1 or -1, got {cfg.sign}")
        out[joint] = cfg
    return out


def counts_to_angles(
    counts: np.ndarray, joints: dict[str, JointConfig], zero: dict[str, float] | None = None
) -> np.ndarray:
    """Encoder counts to joint angles (rad).

    ``angle_rad = sign * 2 pi * (count - zero_count) / (counts_per_rev * gear_ratio)``

    Parameters
    ----------
    counts
        Shape (N, 3): hip, knee, ankle counts.
    joints
        Per-joint conversion (:func:`joint_configs`).
    zero
        Zero counts overriding those of ``joints`` (a calibration's).
    """
    counts = np.asarray(counts, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(counts)
    for k, joint in enumerate(JOINTS):
        cfg = joints[joint]
        z = cfg.zero_count if zero is None else float(zero[joint])
        out[:, k] = cfg.sign * 2 * math.pi * (counts[:, k] - z) / (cfg.counts_per_rev * cfg.gear_ratio)
    return out


@dataclass
class Gap:
    """Samples missing from the stream.

    ``t_us`` is the (unwrapped) brace time of the first missing sample,
    ``samples_missing`` how many sample periods are missing, ``packets_lost``
    how many packets the seq says were lost (0 for a brace overflow).
    """

    t_us: int
    duration_us: int
    samples_missing: int
    packets_lost: int
    kind: str
    epoch: int = 0


@dataclass
class ReceiverStats:
    """Counters of a :class:`Receiver`."""

    packets_ok: int = 0
    samples: int = 0
    duplicates: int = 0
    late: int = 0
    packets_lost: int = 0
    samples_lost: int = 0
    overflow_packets: int = 0
    rejected_payloads: dict[str, int] = field(default_factory=dict)
    time_backwards: int = 0
    restarts: int = 0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy."""
        return asdict(self)


class Receiver:
    """Turn samples packets into samples at unwrapped brace times (pure, see the module doc).

    Attributes
    ----------
    epoch : int
        Brace epochs so far minus one (0 until the first restart).
    first_t_us : int or None
        Brace time of the first sample of the current epoch.
    """

    def __init__(self) -> None:
        self.stats = ReceiverStats()
        self.gaps: list[Gap] = []
        self.epoch = 0
        self._seq: int | None = None  # last accepted seq (wrapped)
        self._t0_raw: int | None = None  # last accepted t0_us (wrapped)
        self._t0: int = 0  # last accepted t0_us (unwrapped)
        self._next_t: int | None = None  # expected time of the next sample (unwrapped)
        self._period = 0
        self.first_t_us: int | None = None
        self._drift = _DriftFit()

    def reject(self, reason: str) -> None:
        """Count a payload that could not be decoded (``reason`` as the decoder names it)."""
        self.stats.rejected_payloads[reason] = self.stats.rejected_payloads.get(reason, 0) + 1

    def is_restart(self, packet: Any) -> bool:
        """Whether a packet starts a new brace epoch (spec 1.1, "Brace restart")."""
        if self._seq is None or self._seq - packet.seq < LATE_WINDOW:
            return False
        back = (packet.t0_us - self._t0_raw) % T0_MOD >= T0_MOD // 2
        return back or packet.t0_us < packet.period_us

    def push(self, packet: Any, pc_time: float | None = None) -> list[tuple[int, int, int, int]]:
        """Accept one packet; return its new samples as ``(t_us, hip, knee, ankle)`` rows.

        Parameters
        ----------
        packet
            A :class:`~elltio.capture.protocol.SamplesPacket`.
        pc_time
            When the PC received it (s, any monotonic clock), for the drift estimate.
        """
        seq, t0_raw = packet.seq, packet.t0_us
        lost = 0
        if self.is_restart(packet):
            self._new_epoch()
        if self._seq is not None:
            dseq = (seq - self._seq) % SEQ_MOD
            if dseq == 0:
                self.stats.duplicates += 1
                return []
            if dseq > SEQ_MOD - LATE_WINDOW:
                self.stats.late += 1
                return []
            dt = (t0_raw - self._t0_raw) % T0_MOD
            if dt >= T0_MOD // 2 or self._t0 + dt < (self._next_t or 0) - self._period // 2:
                self.stats.time_backwards += 1
                return []
            t0 = self._t0 + dt
            lost = dseq - 1
        else:
            t0 = t0_raw
            self.first_t_us = t0
        self._account_gap(t0, lost, packet)
        self._seq, self._t0_raw, self._t0 = seq, t0_raw, t0
        period = packet.period_us
        self._period = period
        n = len(packet.counts)
        self._next_t = t0 + n * period
        self.stats.packets_ok += 1
        self.stats.samples += n
        if pc_time is not None:
            self._drift.add((t0 - self.first_t_us) * 1e-6, pc_time)
        return [(t0 + k * period, *row) for k, row in enumerate(packet.counts)]

    def _new_epoch(self) -> None:
        self.epoch += 1
        self.stats.restarts += 1
        self._seq = self._t0_raw = self._next_t = None
        self._t0 = self._period = 0
        self._drift.new_segment()

    def _account_gap(self, t0: int, lost: int, packet: Any) -> None:
        if packet.overflow:
            self.stats.overflow_packets += 1
        self.stats.packets_lost += lost
        if self._next_t is None:
            return
        missing_us = t0 - self._next_t
        period = self._period or packet.period_us
        missing = int(round(missing_us / period)) if period else 0
        if missing > 0 or lost > 0:
            kind = "lost" if lost > 0 else ("overflow" if packet.overflow else "time_jump")
            self.gaps.append(Gap(self._next_t, missing_us, max(missing, 0), lost, kind, self.epoch))
            self.stats.samples_lost += max(missing, 0)

    def drift(self) -> dict[str, float | None]:
        """Brace clock against PC clock: slope (PC s per brace s), drift in ppm and its standard error.

        A least-squares line through the earliest PC arrival of each brace
        second (the lower envelope: arrival delays jitter upwards only), one
        intercept per epoch; ``None`` until three seconds are covered.
        """
        return self._drift.result()


class _DriftFit:
    """Running fit of PC arrival time against brace time, through the lower envelope.

    PC arrival times jitter by tens of milliseconds (the USB and the OS add
    delay, never remove it), so each ``window_s`` of brace time contributes
    only its earliest arrival (smallest delay), and a least-squares line goes
    through those minima: one slope, one intercept per segment (brace epoch).
    The standard error of the slope comes from the scatter of the minima
    about the line. Memory is O(1).
    """

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self.packets = 0
        self._done = [0, 0.0, 0.0, 0.0, 0.0]  # closed segments: n, Sxx, Sxy, Syy (centred), span
        self._segments = 0
        self._new_sums()

    def _new_sums(self) -> None:
        self.n = 0
        self.sx = self.sy = self.sxx = self.sxy = self.syy = 0.0
        self.x0: float | None = None
        self.y0 = 0.0
        self._win: int | None = None
        self._best: tuple[float, float] | None = None  # (x, y) of the earliest arrival in the window
        self._xmax = 0.0

    def new_segment(self) -> None:
        """The brace clock restarted: same slope, a new intercept."""
        n, sxx, sxy, syy = self._centred(*self._sums())
        self._done = [self._done[0] + n, self._done[1] + sxx, self._done[2] + sxy, self._done[3] + syy,
                      self._done[4] + self._xmax]
        self._segments += 1 if n else 0
        self._new_sums()

    def add(self, x: float, y: float) -> None:
        self.packets += 1
        if self.x0 is None:
            self.x0, self.y0 = x, y
        x, y = x - self.x0, y - self.y0
        self._xmax = max(self._xmax, x)
        win = int(x // self.window_s)
        if win != self._win:
            self._commit()
            self._win, self._best = win, (x, y)
        elif y - x < self._best[1] - self._best[0]:
            self._best = (x, y)

    def _commit(self) -> None:
        if self._best is not None:
            x, y = self._best
            self.n += 1
            self.sx += x
            self.sy += y
            self.sxx += x * x
            self.sxy += x * y
            self.syy += y * y
            self._best = None

    def _sums(self) -> tuple[int, float, float, float, float, float]:
        n, sx, sy, sxx, sxy, syy = self.n, self.sx, self.sy, self.sxx, self.sxy, self.syy
        if self._best is not None:  # the window in progress counts too
            x, y = self._best
            n, sx, sy, sxx, sxy, syy = n + 1, sx + x, sy + y, sxx + x * x, sxy + x * y, syy + y * y
        return n, sx, sy, sxx, sxy, syy

    @staticmethod
    def _centred(n: int, sx: float, sy: float, sxx: float, sxy: float, syy: float) -> tuple[int, float, float, float]:
        if n == 0:
            return 0, 0.0, 0.0, 0.0
        return n, sxx - sx * sx / n, sxy - sx * sy / n, syy - sy * sy / n

    def result(self) -> dict[str, float | None]:
        n, sxx, sxy, syy = self._centred(*self._sums())
        segments = self._segments + (1 if n else 0)
        n, sxx, sxy, syy = n + self._done[0], sxx + self._done[1], sxy + self._done[2], syy + self._done[3]
        out: dict[str, float | None] = {
            "pc_s_per_brace_s": None, "drift_ppm": None, "drift_ppm_stderr": None,
            "windows": n, "packets": self.packets, "brace_s": self._done[4] + self._xmax,
        }
        dof = n - segments - 1
        if dof < 1 or sxx <= 0:
            return out
        slope = sxy / sxx
        resid = max(syy - slope * sxy, 0.0)
        out.update(pc_s_per_brace_s=slope, drift_ppm=(slope - 1.0) * 1e6,
                   drift_ppm_stderr=math.sqrt(resid / dof / sxx) * 1e6)
        return out
