"""A human's tempo drift: measured from the cycles, and taken out before the average cycle is fitted.

A therapist does not keep a metronome's tempo: over a session the period drifts
by several percent. A sine of constant frequency fitted to such a recording
slides in and out of phase with the cycles, and least squares answers with a
smaller amplitude and no hold (the plateaus no longer line up). The fit of the
average cycle therefore runs on the recording's own phase clock:

1. the cycles' upward crossings (:func:`elltio.fitting.cycles.analyse_cycles`)
   are regressed on their index: the slope is the mean period, the residuals
   ``d_k`` are how early or late each cycle started;
2. when the phase wanders by more than :data:`DRIFT_MIN_PHASE_RAD` (a tenth of a
   second on a 4 s cycle; clean and generator-made recordings stay far below it),
   the samples are re-timed, ``t_w = t - d(t)`` with ``d`` interpolated linearly
   between the crossings (constant before the first and after the last), so every
   cycle starts where the mean period puts it. ``t_w`` increases (its slope in a
   cycle is the mean period over that cycle's);
3. the paper's model is fitted on ``t_w``: its frequency is the mean tempo, its
   amplitude, offsets and holds those of the average cycle.

The drift itself is reported beside the parameters (:meth:`Drift.to_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from elltio.fitting.cycles import DEFAULT_LSB_RAD, CycleAnalysis, analyse_cycles, analysis_copy

#: Largest phase wander (rad) of the cycles' starts that still counts as steady.
DRIFT_MIN_PHASE_RAD = 0.15
MIN_CROSSINGS = 5


@dataclass
class Drift:
    """The tempo drift of a recording.

    Attributes
    ----------
    crossings_s
        Start times of the cycles (upward crossings), s.
    deviation_s
        How late each start is against the mean period's clock, s.
    period_s
        The mean period (slope of the starts on their index), s.
    amplitude_rad
        Each cycle's amplitude (half its peak-to-peak), rad.
    """

    crossings_s: np.ndarray
    deviation_s: np.ndarray
    period_s: float
    amplitude_rad: np.ndarray

    @property
    def phase_wander_rad(self) -> float:
        """Largest phase deviation of a cycle's start from the mean tempo (rad)."""
        return float(2.0 * np.pi * np.max(np.abs(self.deviation_s)) / self.period_s)

    decision_wander_rad: float | None = None
    #: Each start's cycle number: consecutive, except across a cycle whose crossing was
    #: not seen (a gap of about two periods counts two).
    index: np.ndarray | None = None

    @property
    def material(self) -> bool:
        """True when the settled cycles' wander is larger than :data:`DRIFT_MIN_PHASE_RAD`.

        The settled cycles (after the warm-up) decide: the paper's offset ramp shifts
        the first crossings of a steady recording too. The re-timing, when made, uses
        every cycle's start.
        """
        wander = self.phase_wander_rad if self.decision_wander_rad is None else self.decision_wander_rad
        return wander > DRIFT_MIN_PHASE_RAD

    def warp(self, t: np.ndarray) -> np.ndarray:
        """The recording's times on the mean tempo's clock."""
        return t - np.interp(t, self.crossings_s, self.deviation_s)

    def to_dict(self, applied: bool) -> dict[str, Any]:
        """JSON-ready: the tempo's and the amplitude's spread, and whether the fit took it out."""
        periods = np.diff(self.crossings_s)
        if self.index is not None:
            periods = periods / np.diff(self.index)
        amp = self.amplitude_rad
        return {
            "applied": applied,
            "mean_period_s": self.period_s,
            "period_cv": float(np.std(periods, ddof=1) / np.mean(periods)) if periods.size > 1 else None,
            "period_range_s": [float(periods.min()), float(periods.max())],
            "tempo_range_rel": [float(self.period_s / periods.max() - 1.0), float(self.period_s / periods.min() - 1.0)],
            "phase_wander_rad": self.phase_wander_rad,
            "phase_wander_settled_rad": self.decision_wander_rad if self.decision_wander_rad is not None
            else self.phase_wander_rad,
            "amplitude_cv": float(np.std(amp, ddof=1) / np.mean(amp)) if amp.size > 1 and np.mean(amp) > 0 else None,
            "n_cycles": int(periods.size),
        }


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares line ``y = slope x + intercept`` (centred sums: no Vandermonde solve)."""
    xm, ym = float(np.mean(x)), float(np.mean(y))
    dx = x - xm
    slope = float(dx @ (y - ym)) / float(dx @ dx)
    return slope, ym - slope * xm


def cycle_numbers(crossings: np.ndarray, period: float) -> np.ndarray:
    """Each crossing's cycle number (float): one more per period between crossings.

    Consecutive crossings are one cycle apart, except where a cycle's crossing was not
    seen (a stride whose swing stayed inside the hysteresis): a gap of about two periods
    is two cycles. Numbered 0, 1, 2, ... regardless, such a gap made the regressed mean
    period 5 % long on a 20-cycle treadmill walk (and the fit on that clock with it).
    """
    steps = np.maximum(1.0, np.round(np.diff(crossings) / period))
    return np.concatenate([[0.0], np.cumsum(steps)])


def measure_drift(
    t: np.ndarray, q: np.ndarray, omega: float, sat_low: float | None, sat_high: float | None,
    lsb_rad: float = DEFAULT_LSB_RAD, settled_from_s: float | None = None,
) -> tuple[Drift | None, CycleAnalysis]:
    """The tempo drift from the cycles at a fitted frequency (None with fewer than 5 crossings),
    and the cycle analysis it came from (on :func:`elltio.fitting.cycles.analysis_copy`,
    settled at ``settled_from_s``).

    Whether the drift is material is decided on the cycles that start after
    ``settled_from_s`` (the end of the warm-up the paper's ramps shape): the warm-up's
    first cycles are shaped by the offset ramp, not by the therapist's tempo.
    """
    period = 2.0 * np.pi / omega
    ta, qa = analysis_copy(t, q, period)
    cycles = analyse_cycles(ta, qa, period_hint_s=period, sat_low=sat_low, sat_high=sat_high, lsb_rad=lsb_rad,
                            settled_from_s=settled_from_s)
    c = np.asarray(cycles.crossings_s, dtype=float)
    if c.size < MIN_CROSSINGS:
        return None, cycles
    k = cycle_numbers(c, period)
    slope, icpt = _line(k, c)
    if not slope > 0:
        return None, cycles
    amp = np.array([cy.amplitude_rad for cy in cycles.cycles], dtype=float)
    drift = Drift(c, c - (icpt + slope * k), float(slope), amp, index=k)
    settled = c >= settled_from_s if settled_from_s is not None else np.ones(c.size, dtype=bool)
    if MIN_CROSSINGS <= int(settled.sum()) < c.size:  # decide on the settled cycles' own line
        s_slope, s_icpt = _line(k[settled], c[settled])
        dev = c[settled] - (s_icpt + s_slope * k[settled])
        drift.decision_wander_rad = float(2.0 * np.pi * np.max(np.abs(dev)) / s_slope)
    return drift, cycles
