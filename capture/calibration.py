"""Zero counts from the leg held still at the reference pose.

The encoders have no index channel, so each session begins with the leg held
still at the reference pose (the angles the configuration names, 0 by
default). The zero count of each joint is the mean count over that window,
shifted by the reference angle:

``zero_count = mean_count - reference_rad * counts_per_rev * gear_ratio / (2 pi sign)``

so that the reference pose maps to its configured angle. Stillness is the
peak-to-peak range of a short moving average of the angle (0.2 s by default):
encoder quantisation and noise (about one count) are averaged out, a real
motion is not. A calibration during which a joint moved more than
``max_motion_deg`` is refused, naming the joint and by how much.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from elltio.capture.errors import CalibrationError, SessionError
from elltio.capture.files import read_json
from elltio.capture.receiver import JOINTS, JointConfig
from elltio.capture.session import atomic_write_text

CALIBRATION_FORMAT = "elltio-calibration"
CALIBRATION_VERSION = 1
#: Fewest samples a calibration accepts.
MIN_SAMPLES = 10


@dataclass
class CalibrationSettings:
    """How to calibrate: from ``[calibration]`` of the brace configuration."""

    still_s: float = 2.0
    max_motion_deg: float = 1.5
    reference_pose_deg: dict[str, float] = field(default_factory=lambda: {j: 0.0 for j in JOINTS})
    smooth_s: float = 0.2

    @classmethod
    def from_config(cls, brace: dict[str, Any], still_s: float | None = None) -> "CalibrationSettings":
        """Settings from the ``brace`` section, ``still_s`` overriding ``still_seconds``."""
        table = brace.get("calibration", {})
        pose = table.get("reference_pose_deg", {})
        try:
            out = cls(
                float(table.get("still_seconds", 2.0) if still_s is None else still_s),
                float(table.get("max_motion_deg", 1.5)),
                {j: float(pose.get(j, 0.0)) for j in JOINTS},
                float(table.get("smooth_seconds", 0.2)),
            )
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"brace: [calibration] expected numbers, got {table!r}") from exc
        if not out.still_s > 0:
            raise CalibrationError(f"calibration: still seconds must be > 0, got {out.still_s}")
        return out


@dataclass
class Calibration:
    """Zero counts of the three joints, and how they were obtained."""

    zero_count: dict[str, float]
    reference_pose_deg: dict[str, float]
    motion_deg: dict[str, float]
    still_s: float
    n_samples: int
    source: str = "capture"
    created_utc: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (the calibration file's and session.json's content)."""
        return {"format": CALIBRATION_FORMAT, "version": CALIBRATION_VERSION, **asdict(self)}


def _moving_average(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or x.shape[0] <= width:
        return x if width <= 1 else x.mean(axis=0, keepdims=True)
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    return (c[width:] - c[:-width]) / width


def calibrate(
    t_s: np.ndarray,
    counts: np.ndarray,
    joints: dict[str, JointConfig],
    settings: CalibrationSettings,
    source: str = "capture",
) -> Calibration:
    """Zero counts from samples of the leg held still at the reference pose.

    Parameters
    ----------
    t_s
        Sample times (s), increasing.
    counts
        Shape (N, 3): hip, knee, ankle counts over the still window.
    joints
        Counts-to-angle conversion per joint (the zero counts are ignored).
    settings
        Reference pose, motion threshold and smoothing window.

    Raises
    ------
    CalibrationError
        Fewer than :data:`MIN_SAMPLES` samples, or a joint that moved more than
        ``settings.max_motion_deg`` (the message names the joint and the motion in degrees).
    """
    counts = np.asarray(counts, dtype=np.float64).reshape(-1, 3)
    t_s = np.asarray(t_s, dtype=np.float64)
    if counts.shape[0] < MIN_SAMPLES:
        raise CalibrationError(
            f"calibration: {counts.shape[0]} samples, expected at least {MIN_SAMPLES} "
            f"(hold the leg still for {settings.still_s:g} s at the start)"
        )
    span = float(t_s[-1] - t_s[0]) if t_s.size > 1 else 0.0
    rate = (t_s.size - 1) / span if span > 0 else 1.0
    width = max(1, int(round(settings.smooth_s * rate)))
    smooth = _moving_average(counts, width)
    motion: dict[str, float] = {}
    zero: dict[str, float] = {}
    for k, joint in enumerate(JOINTS):
        cfg = joints[joint]
        deg_per_count = abs(math.degrees(cfg.rad_per_count))
        motion[joint] = float(np.ptp(smooth[:, k]) * deg_per_count)
        ref_rad = math.radians(settings.reference_pose_deg[joint])
        zero[joint] = float(counts[:, k].mean()) - ref_rad / cfg.rad_per_count
    moved = {j: m for j, m in motion.items() if m > settings.max_motion_deg}
    if moved:
        what = ", ".join(f"{j} by {m:.2f} deg" for j, m in moved.items())
        raise CalibrationError(
            f"calibration refused: the leg moved during the {span:.2f} s still window "
            f"({what}; at most {settings.max_motion_deg:g} deg allowed). Hold the leg still "
            "at the reference pose and start again"
        )
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return Calibration(zero, dict(settings.reference_pose_deg), motion, span, int(counts.shape[0]), source, stamp)


def save_calibration(path: str | Path, calibration: Calibration) -> Path:
    """Write a calibration file (JSON, atomically)."""
    path = Path(path)
    atomic_write_text(path, json.dumps(calibration.to_dict(), indent=2) + "\n")
    return path


def calibration_from_dict(data: Any, where: str) -> Calibration:
    """Validate a calibration dictionary (from a file or a session.json).

    Raises
    ------
    CalibrationError
        Wrong format tag or version, or a missing/non-numeric zero count.
    """
    if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
        raise CalibrationError(f"{where}: not an elltio calibration (expected \"format\": \"{CALIBRATION_FORMAT}\")")
    if data.get("version") != CALIBRATION_VERSION:
        raise CalibrationError(f"{where}: calibration version {data.get('version')!r}, expected {CALIBRATION_VERSION}")
    try:
        zero = {j: float(data["zero_count"][j]) for j in JOINTS}
        pose = {j: float(data.get("reference_pose_deg", {}).get(j, 0.0)) for j in JOINTS}
        motion = {j: float(data.get("motion_deg", {}).get(j, 0.0)) for j in JOINTS}
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(
            f"{where}: field zero_count: expected numbers for {list(JOINTS)}, got {data.get('zero_count')!r}"
        ) from exc
    if not all(map(math.isfinite, zero.values())):
        raise CalibrationError(f"{where}: field zero_count: expected finite numbers, got {zero}")
    return Calibration(
        zero, pose, motion, float(data.get("still_s", 0.0)), int(data.get("n_samples", 0)),
        str(data.get("source", "file")), str(data.get("created_utc", "")),
    )


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file written by :func:`save_calibration` (``elltio calibrate``).

    Raises
    ------
    CalibrationError
        Missing file, not JSON, or not a valid calibration.
    """
    path = Path(path)
    try:
        data = read_json(path, "calibration file")
    except FileNotFoundError as exc:
        raise CalibrationError(f"{path}: calibration file not found") from exc
    except SessionError as exc:
        raise CalibrationError(str(exc)) from None
    cal = calibration_from_dict(data, str(path))
    cal.source = str(path.name)
    return cal
