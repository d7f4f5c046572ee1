"""Motion limits of the exported routine.

The limits live in ``data/limits.toml`` (``[motion]``, ``[motion.<joint>]``,
``[firmware]``), in degrees because a clinician reads and types them; they are
converted to radians here (the fades that use them are in :mod:`elltio.export.routine.fades`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from elltio.capture.config import comfort_limits, load_config
from elltio.export.envelope import config_number
from elltio.export.errors import InputError

#: The actuated joints of the exoskeleton, in table order (the hip is not actuated).
EXPORT_JOINTS = ("knee", "ankle")

Piece = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class JointLimits:
    """Limits of one joint (radians, seconds)."""

    q_min: float
    q_max: float
    velocity: float
    acceleration: float
    jerk: float
    rest: float


@dataclass(frozen=True)
class MotionLimits:
    """Everything the routine builder and the safety gate need from the configuration.

    Attributes
    ----------
    joints
        Joint name -> :class:`JointLimits`.
    approach_fraction
        Fraction of each limit the approach, the stop and the rest fades may use (or
        as much as the exercise itself needs).
    min_blend_s, rest_blend_s
        Shortest approach/stop fade, shortest fade into/out of a rest hold (s).
    table_rate_hz, min_table_rate_hz, control_rate_hz
        Preferred and lowest table rates, control rate (Hz, integers).
    memory_budget_bytes
        Size the tables may take in the firmware.
    omega_tolerance
        Largest relative difference between the knee's and the ankle's fitted frequency.
    final_hold_s
        Time the routine holds the rest pose at its end (s).
    hold_margin, hold_snap
        A hold level less than ``hold_margin`` inside or ``hold_snap`` beyond its comfort
        limit is placed ``hold_margin`` inside it (rad).
    comfort_snap
        A fitted end without a hold that passes its comfort limit by at most this much
        gets a hold ``hold_margin`` inside the limit (rad); see :func:`elltio.export.routine.build.hold_levels`.
    raw
        The ``limits`` section as read (for provenance).
    """

    joints: dict[str, JointLimits]
    approach_fraction: float
    min_blend_s: float
    rest_blend_s: float
    table_rate_hz: int
    min_table_rate_hz: int
    control_rate_hz: int
    memory_budget_bytes: int
    omega_tolerance: float
    hold_margin: float
    hold_snap: float
    comfort_snap: float
    final_hold_s: float
    raw: dict[str, Any]


def _number(table: dict[str, Any], key: str, where: str, positive: bool = True) -> float:
    return config_number(table, key, f"limits: [{where}]", above=0.0 if positive else None)


def motion_limits(config: dict[str, dict[str, Any]] | None = None) -> MotionLimits:
    """Read the motion and firmware limits from the configuration in force.

    Parameters
    ----------
    config
        The configuration (:func:`elltio.capture.config.load_config`); default: the defaults.

    Raises
    ------
    InputError
        When a limit is missing or not a positive number, or a rest pose is outside
        the comfort range.
    """
    config = load_config() if config is None else config
    limits = config.get("limits", {})
    comfort = comfort_limits(limits)
    motion = limits.get("motion", {})
    firmware = limits.get("firmware", {})
    joints: dict[str, JointLimits] = {}
    for joint in EXPORT_JOINTS:
        table = motion.get(joint, {})
        rng = comfort.get(joint)
        if rng is None:
            raise InputError(f"limits: [comfort.{joint}] is required to export a routine")
        rest = math.radians(_number(table, "rest_deg", f"motion.{joint}", positive=False))
        if not rng[0] <= rest <= rng[1]:
            raise InputError(
                f"limits: [motion.{joint}] rest_deg = {math.degrees(rest):g} is outside the "
                f"comfort range [{math.degrees(rng[0]):g}, {math.degrees(rng[1]):g}] deg"
            )
        joints[joint] = JointLimits(
            q_min=rng[0], q_max=rng[1], rest=rest,
            velocity=math.radians(_number(table, "max_velocity_deg_s", f"motion.{joint}")),
            acceleration=math.radians(_number(table, "max_acceleration_deg_s2", f"motion.{joint}")),
            jerk=math.radians(_number(table, "max_jerk_deg_s3", f"motion.{joint}")),
        )
    rates = {k: _number(firmware, k, "firmware") for k in ("table_rate_hz", "min_table_rate_hz", "control_rate_hz")}
    for key, value in rates.items():
        if value != int(value):
            raise InputError(f"limits: [firmware] {key} must be a whole number of Hz, got {value!r}")
    fraction = _number(motion, "approach_fraction", "motion")
    if fraction > 1:
        raise InputError(f"limits: [motion] approach_fraction must be in (0, 1], got {fraction}")
    return MotionLimits(
        joints=joints,
        approach_fraction=fraction,
        min_blend_s=_number(motion, "min_approach_s", "motion"),
        rest_blend_s=_number(motion, "rest_blend_s", "motion"),
        table_rate_hz=int(rates["table_rate_hz"]),
        min_table_rate_hz=int(rates["min_table_rate_hz"]),
        control_rate_hz=int(rates["control_rate_hz"]),
        memory_budget_bytes=int(_number(firmware, "memory_budget_kib", "firmware") * 1024),
        omega_tolerance=_number(motion, "omega_tolerance", "motion"),
        hold_margin=math.radians(_number(motion, "hold_margin_deg", "motion", positive=False)),
        hold_snap=math.radians(_number(motion, "hold_snap_deg", "motion", positive=False)),
        comfort_snap=math.radians(_number(motion, "comfort_snap_deg", "motion", positive=False)),
        final_hold_s=_number(motion, "final_hold_s", "motion", positive=False),
        raw=limits,
    )
