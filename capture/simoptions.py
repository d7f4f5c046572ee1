"""Options of the brace simulator: encoders, faults, packets and pacing.

Kept apart from :mod:`elltio.capture.simulator` (which re-exports them) so that the
simulator module stays readable; see :class:`elltio.capture.simulator.BraceSimulator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.capture.errors import ConfigError
from elltio.capture.payload import MAX_SAMPLES

JOINTS = ("hip", "knee", "ankle")


def check_speed(speed: object) -> float:
    """The simulator's speed factor, checked: finite and above 0 (1: real time).

    Raises
    ------
    ConfigError
        For NaN, infinity, zero or a negative factor (which would stream nothing, or hang).
    """
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed: expected a finite factor above 0 (1: real time, 20: twenty times faster), "
                          f"got {speed!r}")
    return float(speed)


@dataclass
class Faults:
    """Fault probabilities per packet (0..1) and the brace time after which the port vanishes."""

    drop: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    garbage: float = 0.0
    dup: float = 0.0
    disconnect_after_s: float | None = None
    overflow: float = 0.0

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "truncate", "garbage", "dup", "overflow"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"fault probability {name}: expected 0..1, got {value!r}")
        if self.disconnect_after_s is not None and self.disconnect_after_s < 0:
            raise ConfigError(
                f"disconnect_after_s: expected >= 0 seconds, got {self.disconnect_after_s!r}"
            )


@dataclass
class Encoder:
    """One incremental encoder: counts = zero_count + round(angle * counts_per_rev * gear / 2pi * sign)."""

    counts_per_rev: int = 512
    gear_ratio: float = 1.0
    sign: int = 1
    zero_count: int = 0

    def counts(self, angle_rad: np.ndarray) -> np.ndarray:
        """Encoder counts of angles in radians (int64)."""
        scale = self.counts_per_rev * self.gear_ratio / (2 * math.pi) * self.sign
        return self.zero_count + np.round(np.asarray(angle_rad) * scale).astype(np.int64)


def empty_injected() -> dict[str, Any]:
    """A fresh account of injected faults (all zero)."""
    counters = ("dropped_packets", "dropped_samples", "corrupted_frames", "corrupted_samples",
                "truncated_frames", "truncated_samples", "garbage_bursts", "garbage_bytes",
                "duplicates", "overflow_events", "overflow_samples")
    return {**dict.fromkeys(counters, 0), "lost_seqs": [], "disconnected": False,
            "disconnected_at_s": None}



@dataclass
class SimulatorOptions:
    """How the simulated brace and coordinator behave (see :class:`BraceSimulator`)."""

    samples_per_packet: int = 5
    frame_type: int = 0x90
    api_mode: int = 2
    baud: int = 115200
    speed: float = 1.0
    preroll_s: float = 3.0
    reference_pose: dict[str, float] = field(default_factory=dict)
    seq_start: int = 0
    t0_start_us: int = 0
    flags: int = 0
    seed: int = 0
    source64: int = 0x0013A20040A1B2C3
    source16: int = 0x1A2B
    faults: Faults = field(default_factory=Faults)
    encoders: dict[str, Encoder] | None = None

    def check(self) -> None:
        """Raise ConfigError naming the first option out of range."""
        if not 1 <= self.samples_per_packet <= MAX_SAMPLES:
            raise ConfigError(
                f"samples_per_packet: expected 1..{MAX_SAMPLES}, got {self.samples_per_packet!r}"
            )
        if self.frame_type not in (0x90, 0x80, 0x81):
            raise ConfigError(f"frame_type: expected 0x90, 0x80 or 0x81, got {self.frame_type!r}")
        if self.api_mode not in (1, 2):
            raise ConfigError(f"api_mode: expected 1 or 2, got {self.api_mode!r}")
        check_speed(self.speed)
        if self.baud < 0 or self.preroll_s < 0:
            raise ConfigError(
                f"baud >= 0 (0: unpaced), speed > 0 and preroll_s >= 0 expected, got "
                f"baud={self.baud!r}, speed={self.speed!r}, preroll_s={self.preroll_s!r}"
            )
        if not 0 <= self.seq_start <= 0xFFFF or not 0 <= self.t0_start_us <= 0xFFFFFFFF:
            raise ConfigError(
                f"seq_start 0..65535 and t0_start_us 0..2^32-1 expected, got "
                f"{self.seq_start!r} and {self.t0_start_us!r}"
            )


def default_encoders(seed: int) -> dict[str, Encoder]:
    """Encoders with an unknown zero, like incremental encoders at power-up."""
    rng = np.random.default_rng(seed + 7919)
    return {j: Encoder(zero_count=int(rng.integers(-50_000, 50_000))) for j in JOINTS}

