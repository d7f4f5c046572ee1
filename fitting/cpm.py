"""The fitted exercise in the terms a therapist sets on a continuous-passive-motion machine.

A CPM machine is programmed with a range of motion (degrees), a speed
(degrees per minute), a pause at each end (seconds) and, on some, a warm-up.
From the fitted trajectory (settled, after the paper's ramps):

- range of motion: ``max(B - |C|, sat_low)`` to ``min(B + |C|, sat_high)``;
- pause at each end: the time per period the unclipped sine spends beyond a
  saturation level, ``(pi - 2 asin(x)) / omega`` with ``x`` the level's
  distance from the centre in units of ``|C|``;
- speed: the mean angular speed while moving, ``2 span / (period - pauses)``;
- warm-up: the time from the motion's onset until both of the paper's ramps
  have settled within one quantisation step (``|A| exp(-ramp_a tau^2)`` and
  ``|C| exp(-ramp_b tau^3)`` below one LSB);
- cycles per minute: ``60 omega / 2 pi``.

Beside each model value, the same quantity measured on the recorded cycles
(means over the settled cycles of :mod:`elltio.fitting.cycles`), so the user sees
what the therapist did.
Degrees only here, where a person reads them, and in keys ending ``_deg``.
"""

from __future__ import annotations

import math
from typing import Any


from elltio.fitting.cycles import DEFAULT_LSB_RAD, CycleAnalysis
from elltio.fitting.model import TrajectoryParams, paper_trajectory


def settled_center(p: TrajectoryParams) -> float:
    """The offset the trajectory settles at (rad): B in the intended form, A (1 + Ci) as printed."""
    return float(paper_trajectory(1e4, p.B, 0.0, p.Ci, p.omega, 0.0, p.ramp_a, p.ramp_b, p.form))


def settled_range(p: TrajectoryParams, mid: float | None = None) -> tuple[float, float]:
    """Lowest and highest angle (rad) of a settled cycle, saturation included (``mid``: the
    :func:`settled_center`, when the caller has it)."""
    mid, c = settled_center(p) if mid is None else mid, abs(p.C)
    lo, hi = mid - c, mid + c
    if p.sat_low is not None:
        lo = max(lo, p.sat_low)
    if p.sat_high is not None:
        hi = min(hi, p.sat_high)
    return lo, hi


def _pause(distance: float, c: float, omega: float) -> float:
    """Time per period beyond a level ``distance`` above the centre (toward the peak)."""
    if c <= 0 or omega <= 0:
        return 0.0
    x = distance / c
    if x >= 1.0:
        return 0.0
    x = max(x, -1.0)
    return (math.pi - 2.0 * math.asin(x)) / omega


def warm_up_s(p: TrajectoryParams, lsb_rad: float = DEFAULT_LSB_RAD) -> float:
    """Seconds from the onset until both ramps are within one quantisation step of settled."""
    times = [0.0]
    if abs(p.A) > lsb_rad:
        times.append(math.sqrt(math.log(abs(p.A) / lsb_rad) / p.ramp_a))
    if abs(p.C) > lsb_rad:
        times.append((math.log(abs(p.C) / lsb_rad) / p.ramp_b) ** (1.0 / 3.0))
    return max(times)


def _steady(cycles: CycleAnalysis | None) -> list:
    """The settled cycles (all of them when fewer than two are settled)."""
    if cycles is None:
        return []
    steady = [c for c in cycles.cycles if c.settled]
    return steady if len(steady) >= 2 else list(cycles.cycles)


def _mean(cycles: CycleAnalysis | None, name: str) -> float | None:
    steady = _steady(cycles)
    if not steady:
        return None
    return math.fsum(getattr(c, name) for c in steady) / len(steady)  # a few dozen floats: no array


def _deg(x: float | None) -> float | None:
    return None if x is None else math.degrees(x)


def measured_speed_deg_min(cycles: CycleAnalysis | None) -> float | None:
    """Mean over cycles of 2 x range / (period - pauses), in deg/min."""
    speeds = []
    for c in _steady(cycles):
        moving = c.period_s - c.hold_low_s - c.hold_high_s
        if moving > 0:
            speeds.append(2.0 * (c.max_rad - c.min_rad) / moving)
    return math.degrees(math.fsum(speeds) / len(speeds)) * 60.0 if speeds else None


def cpm_summary(
    p: TrajectoryParams, cycles: CycleAnalysis | None = None, lsb_rad: float = DEFAULT_LSB_RAD
) -> dict[str, Any]:
    """The fit (and the recorded cycles) as CPM machine settings.

    Parameters
    ----------
    p
        Fitted trajectory parameters.
    cycles
        The joint's cycles, for the measured values (``None``: model values only).
    lsb_rad
        Quantisation step, the settling tolerance of the warm-up.

    Returns
    -------
    dict
        JSON-ready: ``rom_min_deg``, ``rom_max_deg``, ``rom_span_deg``,
        ``speed_deg_min``, ``pause_low_s``, ``pause_high_s``, ``warm_up_s``,
        ``cycles_per_min``, ``period_s``, and ``measured`` (same keys from the cycles).
    """
    mid, c, w = settled_center(p), abs(p.C), abs(p.omega)
    lo, hi = settled_range(p, mid)
    period = 2 * math.pi / w if w > 0 else math.inf
    pause_high = _pause(p.sat_high - mid, c, w) if p.sat_high is not None else 0.0
    pause_low = _pause(mid - p.sat_low, c, w) if p.sat_low is not None else 0.0
    moving = period - pause_high - pause_low
    speed = 2.0 * (hi - lo) / moving if moving > 0 else 0.0
    model = {
        "rom_min_deg": math.degrees(lo),
        "rom_max_deg": math.degrees(hi),
        "rom_span_deg": math.degrees(hi - lo),
        "speed_deg_min": math.degrees(speed) * 60.0,
        "pause_low_s": pause_low,
        "pause_high_s": pause_high,
        "warm_up_s": warm_up_s(p, lsb_rad),
        "cycles_per_min": 60.0 / period,
        "period_s": period,
    }
    mean_period = _mean(cycles, "period_s")
    lo_m, hi_m = _mean(cycles, "min_rad"), _mean(cycles, "max_rad")
    model["measured"] = {
        "rom_min_deg": _deg(lo_m),
        "rom_max_deg": _deg(hi_m),
        "rom_span_deg": _deg(hi_m - lo_m) if lo_m is not None and hi_m is not None else None,
        "speed_deg_min": measured_speed_deg_min(cycles),
        "pause_low_s": _mean(cycles, "hold_low_s"),
        "pause_high_s": _mean(cycles, "hold_high_s"),
        "cycles_per_min": 60.0 / mean_period if mean_period else None,
        "period_s": mean_period,
    }
    return model
