"""How long a routine may be, checked before anything is built.

A prescription (repetitions per set, sets, rest) is refused before the routine is built
when it leaves what the exoskeleton and a clinic can use:

- at most :data:`MAX_COUNT` sets and repetitions per set: ``trajectory.bin`` and the
  C program store them as 16-bit fields;
- one period must fit the firmware's table memory at the lowest table rate;
- at most :data:`MAX_ROUTINE_S` of repetitions and rests: a session a clinic prescribes.
  The paper's longest (exercise 1, 3 sets of 15 repetitions of 44 s with 30 s rests) lasts
  34 minutes; continuous-passive-motion sessions last 1 to 2 hours. The bound also keeps the
  firmware's tick counter (a signed 32-bit ``long``: 2^31 ticks, 24.8 days at 1 kHz) far
  from overflow, and the closed-loop verification, which simulates every control tick,
  bounded: a 2-hour routine (exercise 2, 1160 repetitions) exports in 60 s wall time
  (21 s CPU) and 1.75 GB peak memory on this project's 2-core machines.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from elltio.export.errors import InputError
from elltio.export.routine.motion import EXPORT_JOINTS, MotionLimits

#: Longest routine (repetitions and rests), seconds: 2 hours.
MAX_ROUTINE_S = 2 * 3600.0
#: Most sets, and most repetitions per set (16-bit fields of the table file and program).
MAX_COUNT = 65535
#: Bytes of table per sample: knee and ankle, q / qd / qdd, int16.
BYTES_PER_SAMPLE = len(EXPORT_JOINTS) * 3 * 2


def _count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_COUNT:
        raise InputError(f"routine: {name}: expected a whole number from 1 to {MAX_COUNT} "
                         f"(a 16-bit field of the firmware's program), got {value!r}")
    return value


def check_counts(repetitions: int, sets: int, rest_s: float) -> None:
    """The prescription's own bounds, before any fit: 16-bit counts, a rest of 0 to 2 h.

    Raises
    ------
    InputError
        Naming the field, the bound and what was given.
    """
    _count(repetitions, "repetitions per set")
    _count(sets, "sets")
    if not (isinstance(rest_s, (int, float)) and math.isfinite(rest_s) and 0 <= rest_s <= MAX_ROUTINE_S):
        raise InputError(f"routine: rest: expected seconds from 0 to {MAX_ROUTINE_S:.0f}, got {rest_s!r}")


def check_length(fit: Mapping[str, Any], limits: MotionLimits, *, repetitions: int, sets: int,
                 rest_s: float) -> float:
    """Refuse a prescription the exoskeleton cannot hold; return the seconds of repetitions and rests.

    Parameters
    ----------
    fit
        ``{"knee": TrajectoryParams, "ankle": ...}``: the period is the knee's (the builder
        makes the ankle share it).
    limits
        The motion limits (table rates, memory budget).
    repetitions, sets, rest_s
        The prescription.

    Raises
    ------
    InputError
        Naming the count, the period or the length, the limit and its reason.
    """
    check_counts(repetitions, sets, rest_s)
    omega = getattr(fit.get("knee"), "omega", None)
    if not (isinstance(omega, float) and math.isfinite(omega) and omega > 0):
        return 0.0  # the builder refuses it with its own message
    period = 2 * math.pi / omega
    need = math.ceil(period * limits.min_table_rate_hz) * BYTES_PER_SAMPLE
    if need > limits.memory_budget_bytes:
        raise InputError(f"routine: one period of {period:.4g} s needs {need} B of tables at the lowest table "
                         f"rate ({limits.min_table_rate_hz} Hz); the firmware holds {limits.memory_budget_bytes} B")
    length = sets * repetitions * period + (sets - 1) * rest_s
    if length > MAX_ROUTINE_S:
        raise InputError(
            f"routine: {sets} set(s) of {repetitions} repetition(s) of the {period:.4g} s period"
            + (f" with {rest_s:g} s rests" if sets > 1 else "")
            + f" last {length:.4g} s; at most {MAX_ROUTINE_S:.0f} s (2 h), a session a clinic prescribes "
            "(the paper's longest lasts 34 min), which also bounds the closed-loop verification of every tick")
    return length
