"""Motion limits of the exported routine and the quintic (minimum-jerk) blends.

The limits live in ``data/limits.toml`` (``[motion]``, ``[motion.<joint>]``,
``[firmware]``), in degrees because a clinician reads and types them; they are
converted to radians here. :func:`quintic` gives the fifth-degree polynomial
joining two states (position, velocity, acceleration) used for the approach,
the stop and the blends into and out of a rest hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from capture.config import comfort_limits, load_config
from export.errors import InputError, SafetyError

#: The actuated joints of the exoskeleton, in table order (the hip is not actuated).
EXPORT_JOINTS = ("knee", "ankle")

State = tuple[float, float, float]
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
        Fraction of each limit the approach, the stop and the rest blends may use.
    min_blend_s, rest_blend_s
        Shortest approach/stop duration, duration of a blend into/out of a rest hold.
    table_rate_hz, min_table_rate_hz, control_rate_hz
        Preferred and lowest table rates, control rate (Hz, integers).
    memory_budget_bytes
        Size the tables may take in the firmware.
    omega_tolerance
        Largest relative difference between the knee's and the ankle's fitted frequency.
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
    raw: dict[str, Any]


def _number(table: dict[str, Any], key: str, where: str, positive: bool = True) -> float:
    try:
        value = float(table[key])
    except KeyError as exc:
        raise InputError(f"limits: [{where}] needs {key}") from exc
    except (TypeError, ValueError) as exc:
        raise InputError(f"limits: [{where}] {key} must be a number, got {table[key]!r}") from exc
    if not math.isfinite(value) or (positive and value <= 0):
        raise InputError(f"limits: [{where}] {key} must be a positive number, got {value!r}")
    return value


def motion_limits(config: dict[str, dict[str, Any]] | None = None) -> MotionLimits:
    """Read the motion and firmware limits from the configuration in force.

    Parameters
    ----------
    config
        The configuration (:func:`capture.config.load_config`); default: the defaults.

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
        raw=limits,
    )


def quintic(start: State, end: State, duration: float) -> Piece:
    """The quintic polynomial from ``start`` to ``end`` (q, qd, qdd) over ``duration`` s.

    Returns a function of the local time u (s) giving q, qd, qdd; beyond the ends it
    is extended by the end states (constant position with the end velocity ignored:
    callers only evaluate inside [0, duration]).
    """
    if duration <= 0:
        raise InputError(f"quintic: duration must be positive, got {duration}")
    T = duration
    q0, v0, a0 = start
    q1, v1, a1 = end
    d = q1 - q0 - v0 * T - 0.5 * a0 * T * T
    e = v1 - v0 - a0 * T
    f = a1 - a0
    c3 = (20 * d - 8 * e * T + f * T * T) / (2 * T**3)
    c4 = (-30 * d + 14 * e * T - 2 * f * T * T) / (2 * T**4)
    c5 = (12 * d - 6 * e * T + f * T * T) / (2 * T**5)
    coeffs = np.array([q0, v0, 0.5 * a0, c3, c4, c5])

    def piece(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = np.clip(np.asarray(u, dtype=float), 0.0, T)
        q = np.polynomial.polynomial.polyval(u, coeffs)
        qd = np.polynomial.polynomial.polyval(u, np.polynomial.polynomial.polyder(coeffs))
        qdd = np.polynomial.polynomial.polyval(u, np.polynomial.polynomial.polyder(coeffs, 2))
        return q, qd, qdd

    piece.jerk = lambda u: np.polynomial.polynomial.polyval(  # type: ignore[attr-defined]
        np.clip(np.asarray(u, dtype=float), 0.0, T), np.polynomial.polynomial.polyder(coeffs, 3)
    )
    return piece


def blend_duration(
    starts: dict[str, State], ends: dict[str, State], limits: MotionLimits, rate_hz: int,
    minimum: float,
) -> float:
    """Shortest duration (a whole number of table samples, >= ``minimum``) whose quintics
    from ``starts`` to ``ends`` keep every joint within ``approach_fraction`` of its
    velocity, acceleration and jerk limits and inside its comfort range."""
    frac = limits.approach_fraction
    T = max(minimum, 1.0 / rate_hz)
    while True:
        T = math.ceil(T * rate_hz - 1e-9) / rate_hz
        if _blend_ok(starts, ends, limits, T, frac):
            return T
        if T >= MAX_BLEND_S:
            raise SafetyError(_blend_failure(starts, ends, limits, frac))
        T *= 1.05


def _blend_failure(starts: dict[str, State], ends: dict[str, State], limits: MotionLimits, frac: float) -> str:
    problems = []
    for joint, start in starts.items():
        lim = limits.joints[joint]
        for name, state in (("start", start), ("end", ends[joint])):
            for k, label, key, limit, unit in (
                    (1, "velocity", "max_velocity_deg_s", lim.velocity, "deg/s"),
                    (2, "acceleration", "max_acceleration_deg_s2", lim.acceleration, "deg/s^2")):
                if abs(state[k]) > frac * limit:
                    problems.append(
                        f"{joint} {label} {math.degrees(abs(state[k])):.1f} {unit} at the blend's {name} exceeds "
                        f"{frac:g} x [motion.{joint}] {key} = {math.degrees(limit):g}"
                    )
    detail = "; ".join(problems) or "no duration up to the maximum keeps it inside the limits"
    return f"blend: no smooth blend between the routine's states within {MAX_BLEND_S:.0f} s: {detail}"


#: Longest approach, stop or rest blend (s).
MAX_BLEND_S = 60.0


def _blend_ok(starts: dict[str, State], ends: dict[str, State], limits: MotionLimits, T: float,
              frac: float) -> bool:
    """Whether every joint's quintic keeps within ``frac`` of its limits (those the end states
    themselves respect: an end state beyond a limit is the gate's to report)."""
    u = np.linspace(0.0, T, 2001)
    for joint, start in starts.items():
        lim = limits.joints[joint]
        end = ends[joint]
        piece = quintic(start, end, T)
        q, qd, qdd = piece(u)
        jerk = piece.jerk(u)  # type: ignore[attr-defined]
        for values, limit, ends_value in ((qd, lim.velocity, max(abs(start[1]), abs(end[1]))),
                                          (qdd, lim.acceleration, max(abs(start[2]), abs(end[2]))),
                                          (jerk, lim.jerk, 0.0)):
            if ends_value <= frac * limit and np.max(np.abs(values)) > frac * limit:
                return False
        inside = all(lim.q_min <= x <= lim.q_max for x in (start[0], end[0]))
        if inside and (q.min() < lim.q_min or q.max() > lim.q_max):
            return False
    return True
