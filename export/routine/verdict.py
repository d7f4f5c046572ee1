"""A refusal as a clinician reads it: which limit, by how much, where in the demonstration, what would pass.

The safety gate measures the routine as the firmware evaluates it and lists every breach
(:class:`Breach`). This module turns them into at most one line per joint and kind (its
range, its speed), each with the amount in degrees (or deg/s), where in the demonstration,
on the recording's own clock, the fitted demonstration first passes the limit, and what
would make it pass: the range reduced to what the comfort range allows, or the same motion
x times slower (velocity scales with 1/x, acceleration 1/x^2, jerk 1/x^3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elltio.export.routine.exercise import Demonstration, RoutineJoint
from elltio.export.routine.motion import MotionLimits
from elltio.fitting.model import clipped, evaluate

#: Breach kinds, and the power of the time scale each derivative goes with.
SPEED_KINDS = {"velocity": 1, "acceleration": 2, "jerk": 3}
UNITS = {"velocity": "deg/s", "acceleration": "deg/s^2", "jerk": "deg/s^3"}
#: Without a known span, look this many periods into the demonstration.
SEARCH_PERIODS = 20


@dataclass(frozen=True)
class Breach:
    """One limit the routine passes: ``value`` and ``limit`` in rad (rad/s, ...), ``t`` routine time (s).

    ``kind`` is ``"range_low"``, ``"range_high"``, ``"velocity"``, ``"acceleration"`` or ``"jerk"``.
    """

    joint: str
    kind: str
    value: float
    limit: float
    t: float


def _demo_times(demo: Demonstration, joint: str) -> np.ndarray | None:
    p = demo.moving.get(joint)
    if p is None:
        return None
    lo, hi = demo.span_s if demo.span_s else (0.0, SEARCH_PERIODS * 2 * math.pi / p.omega)
    return np.arange(lo, hi, min(0.01, 0.01 * 2 * math.pi / p.omega))


def first_time(demo: Demonstration | None, joint: str, kind: str, limit: float) -> float | None:
    """First time (s, the recording's clock) the fitted demonstration passes ``limit``, or None."""
    if demo is None or (t := _demo_times(demo, joint)) is None:
        return None
    p = demo.moving[joint]
    if kind == "range_high":
        bad = clipped(t, p) > limit
    elif kind == "range_low":
        bad = clipped(t, p) < limit
    else:
        q, qd, qdd = evaluate(t, p)
        values = {"velocity": qd, "acceleration": qdd, "jerk": np.gradient(qdd, t)}[kind]
        bad = np.abs(values) > limit
    idx = np.flatnonzero(bad)
    return float(t[idx[0]]) + demo.time_origin_s if idx.size else None


def _where(demo: Demonstration | None, breach: Breach, limit: float) -> str:
    t = first_time(demo, breach.joint, breach.kind, limit)
    if t is not None:
        return f"first at {t:.1f} s of the demonstration"
    return f"at {breach.t:.1f} s of the routine (in what the exporter adds, not in the demonstration)"


def range_line(joint: str, breaches: list[Breach], p: RoutineJoint, limits: MotionLimits,
               demo: Demonstration | None) -> str:
    """One line for a joint that leaves its comfort range (the demonstration's breach first)."""
    lim = limits.joints[joint]
    shown = [b for b in breaches if first_time(demo, joint, b.kind, b.limit) is not None] or breaches
    worst = max(shown, key=lambda b: abs(b.value - b.limit))
    side = "above" if worst.kind == "range_high" else "below"
    lo = max(p.B - p.C, p.sat_low) if p.sat_low is not None else p.B - p.C
    hi = min(p.B + p.C, p.sat_high) if p.sat_high is not None else p.B + p.C
    new_lo, new_hi = max(lo, lim.q_min), min(hi, lim.q_max)
    demonstrated = f"(demonstrated {math.degrees(lo):.0f} to {math.degrees(hi):.0f} deg)"
    if new_hi - new_lo >= math.radians(1.0):
        remedy = f"would pass with the range reduced to {math.degrees(new_lo):.0f} to {math.degrees(new_hi):.0f} deg"
    else:
        remedy = (f"would pass only moved into its comfort range, {math.degrees(lim.q_min):g} to "
                  f"{math.degrees(lim.q_max):g} deg")
    return (f"{joint} range: reaches {math.degrees(worst.value):.1f} deg, "
            f"{abs(math.degrees(worst.value - worst.limit)):.1f} deg {side} its comfort limit of "
            f"{math.degrees(worst.limit):g} deg, {_where(demo, worst, worst.limit)}; {remedy} {demonstrated}")


def slower_factor(breaches: list[Breach]) -> float:
    """How many times slower the same motion keeps every speed limit (rounded up to a tenth)."""
    x = max((abs(b.value) / b.limit) ** (1.0 / SPEED_KINDS[b.kind]) for b in breaches)
    return math.ceil(x * 10 - 1e-9) / 10


def speed_line(joint: str, breaches: list[Breach], p: RoutineJoint, demo: Demonstration | None) -> str:
    """One line for a joint that moves too fast (velocity, acceleration or jerk)."""
    by_kind = {b.kind: b for b in breaches}
    main = by_kind.get("velocity") or max(breaches, key=lambda b: abs(b.value) / b.limit)
    unit = UNITS[main.kind]
    verb = {"velocity": "moves at", "acceleration": "accelerates at", "jerk": "jerks at"}[main.kind]
    others = [f"{k} {math.degrees(abs(b.value)):.0f} against {math.degrees(b.limit):g} {UNITS[k]}"
              for k, b in by_kind.items() if b is not main]
    x = slower_factor(breaches)
    period = 2 * math.pi / p.omega
    return (f"{joint} speed: {verb} {math.degrees(abs(main.value)):.0f} {unit} against its limit of "
            f"{math.degrees(main.limit):g} {unit}" + (f" ({'; '.join(others)})" if others else "")
            + f", {_where(demo, main, main.limit)}; would pass about {x:g} times slower "
            f"(a period of {period * x:.1f} s instead of {period:.1f} s)")


def limit_lines(breaches: list[Breach], params: dict[str, RoutineJoint], limits: MotionLimits,
                demo: Demonstration | None) -> list[str]:
    """The breaches as lines, per joint its range first, then its speed."""
    lines = []
    for joint in dict.fromkeys(b.joint for b in breaches):
        mine = [b for b in breaches if b.joint == joint]
        ranges = [b for b in mine if b.kind.startswith("range")]
        speeds = [b for b in mine if b.kind in SPEED_KINDS]
        if ranges:
            lines.append(range_line(joint, ranges, params[joint], limits, demo))
        if speeds:
            lines.append(speed_line(joint, speeds, params[joint], demo))
    return lines
