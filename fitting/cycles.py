"""Segment a demonstration into repetitions and measure how consistent the therapist was.

A human therapist does not repeat a motion like a sine generator: the period
drifts, the amplitude drifts, the holds vary. This module cuts a recording into
cycles at the upward crossings of the signal through a centre line, with
hysteresis so that noise near the line does not create false cycles, and
measures per cycle:

- ``start_s`` and ``period_s`` (time to the next upward crossing);
- ``amplitude_rad``: half the peak-to-peak range of the lightly smoothed signal;
- ``hold_low_s`` / ``hold_high_s``: time spent held at each end.

Hold time. At an end where the joint saturates (a known level, from the fit),
the hold is the time the smoothed signal stays within ``tol`` of that level. At
an end with no saturation, a smooth turn also dwells near its extreme (a sine
of amplitude C spends ``2 sqrt(2 tol / C) / omega`` within ``tol`` of its
peak); there the hold is the dwell in excess of that turn, so an unheld sine
reports about 0 s and a genuine pause reports its length.

The session's consistency is the mean, standard deviation and coefficient of
variation (std / mean) of each per-cycle quantity.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.ndimage import uniform_filter1d

from elltio.fitting.cycle_kernels import (measure_cycles, running_mid, second_difference_moments, time_steps,
                                          upward_crossings)

DEFAULT_LSB_RAD = 2 * math.pi / 512
#: The cycle analysis of a fit runs on every k-th sample: at most this many samples, and
#: never fewer than :data:`ANALYSIS_PER_PERIOD` per period (holds are timed to one step).
ANALYSIS_TARGET_LEN = 5000
ANALYSIS_PER_PERIOD = 200
#: Smoothing window for amplitudes and holds, as a fraction of the period.
SMOOTH_FRACTION = 1.0 / 25.0


def analysis_copy(t: np.ndarray, q: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Every k-th sample, k chosen by :data:`ANALYSIS_TARGET_LEN` and :data:`ANALYSIS_PER_PERIOD`.

    A long, densely sampled recording (500 s at 100 Hz: 44 s cycles of 4400 samples)
    has far more samples than its cycles need to be cut and timed.
    """
    n = len(t)
    per_period = period_s * (n - 1) / float(t[-1] - t[0]) if n > 1 else 1.0
    k = int(max(1, min(n // ANALYSIS_TARGET_LEN, per_period // ANALYSIS_PER_PERIOD)))
    return (t, q) if k == 1 else (np.ascontiguousarray(t[::k]), np.ascontiguousarray(q[::k]))


def noise_floor(t: np.ndarray, q: np.ndarray) -> float:
    """Standard deviation of the white measurement noise (rad), model-free.

    Uses second differences: for white noise of variance s^2 the second
    difference has variance 6 s^2, while a slow motion sampled at 100 Hz adds
    almost nothing to it (far less than to first differences, whose
    ``std(diff)/sqrt(2)`` the quick estimate uses). Differences across gaps
    (steps longer than 1.5 median steps) are left out. Quantisation counts as
    noise (LSB^2/12), as it does in the fit's residuals.

    Parameters
    ----------
    t, q
        Times (s) and angles (rad).

    Returns
    -------
    float
        Noise standard deviation (rad); 0 for fewer than 3 samples.
    """
    return noise_and_variance(t, q)[0]


def noise_and_variance(t: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """:func:`noise_floor` and the variance of ``q`` (rad^2), in one pass when the steps are even."""
    t = np.ascontiguousarray(t, dtype=float)
    q = np.ascontiguousarray(q, dtype=float)
    if q.size < 3:
        return 0.0, float(np.var(q)) if q.size else 0.0
    std_d2, var, dmin, dmax = second_difference_moments(t, q)
    if dmax > 1.5 * dmin:  # some steps differ: leave out the gaps
        dt = np.diff(t)
        d2 = q[2:] - 2 * q[1:-1] + q[:-2]
        regular = dt <= 1.5 * float(np.median(dt))
        ok = regular[1:] & regular[:-1]
        std_d2 = float(np.std(d2[ok] if ok.any() else d2))
    return float(std_d2 / math.sqrt(6.0)), float(var)


@dataclass
class Cycle:
    """One repetition: times in seconds, angles in radians."""

    index: int
    start_s: float
    period_s: float
    amplitude_rad: float
    min_rad: float
    max_rad: float
    hold_low_s: float
    hold_high_s: float
    settled: bool = True


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "std": None, "cv": None}
    n = len(values)  # a few dozen numbers: plain floats, no arrays
    mean = math.fsum(values) / n
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    cv = std / abs(mean) if mean != 0 else None
    return {"mean": mean, "std": std, "cv": cv}


@dataclass
class CycleAnalysis:
    """The cycles of one joint's recording and their consistency.

    Attributes
    ----------
    cycles
        Complete cycles, in order (partial cycles at the ends are left out).
    crossings_s
        Times of the upward crossings that bound them.
    hysteresis_rad, hold_tol_rad, noise_rad
        Thresholds used and the noise floor estimated from the data.
    consistency
        Mean, std and CV of each per-cycle quantity over the settled cycles
        (over all when fewer than two are settled).
    """

    cycles: list[Cycle]
    crossings_s: list[float]
    hysteresis_rad: float
    hold_tol_rad: float
    noise_rad: float
    consistency: dict[str, dict[str, float | None]] = field(default_factory=dict)
    #: The warm-up end the cycles were last settled at (:func:`settle`), as a 1-tuple; () before.
    settled_at: tuple = field(default=(), repr=False, compare=False)

    @property
    def n_cycles(self) -> int:
        """Number of complete cycles."""
        return len(self.cycles)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: per-cycle lists and their mean / std / CV."""
        return {
            "n_cycles": self.n_cycles,
            "n_settled": sum(c.settled for c in self.cycles),
            "start_s": [c.start_s for c in self.cycles],
            "period_s": [c.period_s for c in self.cycles],
            "amplitude_rad": [c.amplitude_rad for c in self.cycles],
            "hold_low_s": [c.hold_low_s for c in self.cycles],
            "hold_high_s": [c.hold_high_s for c in self.cycles],
            "settled": [c.settled for c in self.cycles],
            "consistency": self.consistency,
            "hysteresis_rad": self.hysteresis_rad,
            "hold_tol_rad": self.hold_tol_rad,
            "noise_rad": self.noise_rad,
        }

    def table(self) -> list[dict[str, Any]]:
        """One dict per cycle (for tables and reports)."""
        return [asdict(c) for c in self.cycles]


def running_mid_range(q: np.ndarray, window: float) -> np.ndarray:
    """Middle of the range reached within one period around each sample.

    A centre line that follows the paper's offset ramp (or any slow drift of
    the therapist's mid-point) without a model, and stays inside the
    excursion however long the joint holds at one end.
    """
    return running_mid(np.ascontiguousarray(q, dtype=float), max(1, int(round(window))))


def _range_percentiles(q: np.ndarray) -> tuple[float, float]:
    """The 0.5th and 99.5th percentiles of ``q``, as ``np.percentile`` (linear) computes them.

    Two partitions' worth of work instead of numpy's general machinery.
    """
    n = q.size
    where = []
    for quantile in (0.5 / 100, 99.5 / 100):
        virtual = (n - 1) * quantile  # numpy's virtual index for the linear method
        below = min(max(math.floor(virtual), 0), n - 1)
        where.append((below, min(below + 1, n - 1), virtual - math.floor(virtual)))
    part = np.partition(q, sorted({i for w in where for i in w[:2]}))
    out = []
    for below, above, gamma in where:
        a, b = float(part[below]), float(part[above])
        diff = b - a
        out.append(b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma)  # numpy's _lerp
    return out[0], out[1]


def analyse_cycles(
    t: np.ndarray,
    q: np.ndarray,
    *,
    center: float | np.ndarray | None = None,
    period_hint_s: float | None = None,
    sat_low: float | None = None,
    sat_high: float | None = None,
    lsb_rad: float = DEFAULT_LSB_RAD,
    hysteresis_rad: float | None = None,
    hold_tol_rad: float | None = None,
    settled_from_s: float | None = None,
) -> CycleAnalysis:
    """Cut a joint's recording into cycles and measure each.

    Parameters
    ----------
    t, q
        Times (s, increasing) and angles (rad).
    center
        Centre line (rad), a constant or one value per sample. Default: with
        ``period_hint_s``, the running middle of the range over one period
        (:func:`running_mid_range`, which follows the offset ramp); without,
        the middle of the range over the whole recording.
    period_hint_s
        Expected period (s), for the centre line and the smoothing window;
        estimated from the crossings when not given.
    sat_low, sat_high
        Saturation levels (rad) where the joint is held, when known.
    lsb_rad
        Quantisation step (rad).
    hysteresis_rad, hold_tol_rad
        Override the thresholds (default: from the noise floor and ``lsb_rad``).
    settled_from_s
        End of the warm-up (s): cycles that start earlier are marked
        ``settled=False`` and left out of the consistency statistics (the
        offset ramp, not the therapist, shapes them), unless fewer than two
        settled cycles remain.

    Returns
    -------
    CycleAnalysis
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    sigma = noise_floor(t, q)
    steps, dt = time_steps(np.ascontiguousarray(t))
    lo_r, hi_r = _range_percentiles(q) if q.size else (0.0, 0.0)
    half_range = 0.5 * float(hi_r - lo_r)
    pre_q = uniform_filter1d(q, size=max(1, int(round(0.2 / dt))), mode="nearest")
    if center is None:
        center = running_mid_range(pre_q, period_hint_s / dt) if period_hint_s else 0.5 * float(hi_r + lo_r)
    center = np.asarray(center, dtype=float)
    h = hysteresis_rad if hysteresis_rad is not None else max(4 * sigma, lsb_rad, 0.1 * half_range)
    pre = pre_q - center
    crossings = upward_crossings(t, np.ascontiguousarray(pre), float(h)).tolist()
    if period_hint_s:
        crossings = _one_per_cycle(crossings, REFRACTORY_FRACTION * period_hint_s)
    period = period_hint_s
    if period is None and len(crossings) > 1:
        period = float(np.median(np.diff(crossings)))
    width = max(1, int(round((period or 1.0) * SMOOTH_FRACTION / dt)))
    smooth = uniform_filter1d(q, size=width, mode="nearest")
    tol = hold_tol_rad if hold_tol_rad is not None else max(lsb_rad, 4 * sigma / math.sqrt(width))
    cycles = _measure(t, steps, smooth, crossings, sat_low, sat_high, tol)
    return settle(CycleAnalysis(cycles, crossings, float(h), float(tol), sigma), settled_from_s)


#: With a known period, an upward crossing within this fraction of a period of the last one
#: kept is the same cycle's second bump (a walking ankle or knee), not a new cycle.
REFRACTORY_FRACTION = 0.7


def _one_per_cycle(crossings: list[float], min_gap_s: float) -> list[float]:
    """The crossings at least ``min_gap_s`` after the last one kept (the first is kept).

    A shape with two bumps per cycle crosses the centre line upwards twice per cycle;
    cut there, its cycles would be half-cycles of alternating shapes, and their mean
    period half the fundamental (the drift's clock would then be a harmonic). A tempo
    drift of even +-20 % keeps true cycles more than 0.8 periods apart.
    """
    out: list[float] = []
    for c in crossings:
        if not out or c - out[-1] >= min_gap_s:
            out.append(c)
    return out


def settle(analysis: CycleAnalysis, settled_from_s: float | None) -> CycleAnalysis:
    """Mark the cycles that start before ``settled_from_s`` unsettled and compute the consistency.

    Returns the same analysis (changed in place), so that one cut into cycles serves
    several warm-up ends; settling again at the same end changes nothing and costs nothing.
    """
    if analysis.settled_at == (settled_from_s,):
        return analysis
    cycles = analysis.cycles
    for c in cycles:
        c.settled = settled_from_s is None or c.start_s >= settled_from_s
    steady = [c for c in cycles if c.settled]
    if len(steady) < 2:
        steady = cycles
    analysis.consistency = {
        name: _stats([getattr(c, name) for c in steady])
        for name in ("period_s", "amplitude_rad", "hold_low_s", "hold_high_s")
    }
    analysis.settled_at = (settled_from_s,)
    return analysis


def _measure(
    t: np.ndarray,
    steps: np.ndarray,
    smooth: np.ndarray,
    crossings: list[float],
    sat_low: float | None,
    sat_high: float | None,
    tol: float,
) -> list[Cycle]:
    """The cycles between consecutive crossings, from the samples' steps (:func:`~elltio.fitting.cycle_kernels.time_steps`) and smoothed angles.

    A sample is in a cycle when start <= t < end. The hold at a saturated end is the
    time within ``tol`` of the level; at an unsaturated one, the dwell within ``tol``
    of the extreme less a sine's turn there (:func:`elltio.fitting.cycle_kernels.measure_cycles`).
    """
    if len(crossings) < 2:
        return []
    c = np.asarray(crossings, dtype=float)
    bounds = np.searchsorted(t, c, side="left")
    m = measure_cycles(steps, np.ascontiguousarray(smooth), bounds, c, 0.0 if sat_low is None else float(sat_low),
                       sat_low is not None, 0.0 if sat_high is None else float(sat_high), sat_high is not None,
                       float(tol)).tolist()
    return [Cycle(i, crossings[i], crossings[i + 1] - crossings[i], 0.5 * (hi - lo), lo, hi, hold_lo, hold_hi)
            for i, (lo, hi, hold_lo, hold_hi) in enumerate(m)]
