"""Does the paper's model describe this demonstration? Numbers, a verdict, one plain sentence.

Per joint, on the comparison window (the settled complete cycles, the recording's
phase clock when the tempo drift was taken out):

- ``rmse_rad`` against ``noise_floor_rad`` (the recording's own white noise,
  :func:`elltio.fitting.cycles.noise_floor`): how far the model is beyond what any
  model could do;
- ``variance_explained``: the share of the motion's variance the paper's model
  explains (1 - RMSE^2 / variance);
- ``best_shape_variance_explained``: the same for a fixed periodic shape of the same
  fundamental (the Fourier series of :mod:`elltio.fitting.compare`); the gap,
  ``shape_variance_lost``, is motion the clipped sine cannot make (a second bump per
  cycle, uneven turns);
- what a human adds that a routine at one tempo and one size drops: the tempo drift
  (:mod:`elltio.fitting.drift`) and the cycle-to-cycle amplitude spread (the scaled
  template's gains).

Verdict:

``good``
    explains at least 98 % of the variance, loses at most 1 % to shape, RMSE within
    3 noise floors (or 1 deg), no tempo drift taken out;
``does not describe``
    explains less than 80 %, or loses more than 5 % of the variance to shape: the
    routine would not be what the therapist did;
``approximate``
    otherwise: usable, and the sentence says what is lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from elltio.fitting.compare import Comparison

GOOD_EXPLAINED = 0.98
GOOD_SHAPE_LOST = 0.01
GOOD_NOISE_RATIO = 3.0
GOOD_RMSE_RAD = math.radians(1.0)
USABLE_EXPLAINED = 0.80
USABLE_SHAPE_LOST = 0.05
VERDICTS = ("good", "approximate", "does not describe")


def _deg(x: float) -> str:
    return f"{math.degrees(x):.2g} deg"


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


@dataclass
class Verdict:
    """How well the paper's model describes one joint's demonstration."""

    verdict: str
    reason: str
    numbers: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """``{"verdict", "verdict_reason", "model_fit": {...}}`` (merged into the joint's dict)."""
        return {"verdict": self.verdict, "verdict_reason": self.reason, "model_fit": dict(self.numbers)}


def _numbers(comparison: Comparison, drift: dict[str, Any]) -> dict[str, Any]:
    var = max(comparison.variance_rad2, 1e-300)
    paper = comparison.scores["paper"]
    shape = comparison.scores.get("fourier")
    scaled = comparison.scores.get("template_scaled")
    explained = 1.0 - paper.rmse**2 / var
    shape_explained = 1.0 - shape.rmse**2 / var if shape is not None else explained
    noise = comparison.noise_floor_rad
    return {
        "rmse_rad": paper.rmse,
        "noise_floor_rad": noise,
        "rmse_over_noise": paper.rmse / noise if noise > 0 else None,
        "variance_explained": explained,
        "best_shape": f"fourier K={shape.detail['K']}" if shape is not None else None,
        "best_shape_rmse_rad": shape.rmse if shape is not None else None,
        "best_shape_variance_explained": shape_explained,
        "shape_variance_lost": max(0.0, shape_explained - explained),
        "best_model": comparison.best,
        "tempo_drift_taken_out": bool(drift.get("applied")),
        "period_range_s": drift.get("period_range_s") if drift.get("applied") else None,
        "amplitude_cv": (scaled.detail.get("gain_cv") if scaled is not None else drift.get("amplitude_cv")),
        "window_s": list(comparison.window_s),
    }


def _losses(n: dict[str, Any], joint: str) -> list[str]:
    lost = []
    if n["tempo_drift_taken_out"] and n["period_range_s"]:
        lo, hi = n["period_range_s"]
        lost.append(f"the tempo drift (cycles of {lo:.3g} to {hi:.3g} s; the routine keeps one period)")
    if n["amplitude_cv"] is not None and n["amplitude_cv"] > 0.03:
        lost.append(f"the cycle-to-cycle size changes (CV {_pct(n['amplitude_cv'])}; the routine keeps the average)")
    if n["shape_variance_lost"] > GOOD_SHAPE_LOST:
        lost.append(f"{_pct(n['shape_variance_lost'])} of the {joint}'s variance in a shape the clipped sine cannot "
                    f"make (a fixed periodic shape leaves {_deg(n['best_shape_rmse_rad'])})")
    return lost


def judge(joint: str, comparison: Comparison, drift: dict[str, Any]) -> Verdict:
    """The verdict on one joint from its model comparison and its drift (see the module docstring)."""
    n = _numbers(comparison, drift)
    explained, lost_shape = n["variance_explained"], n["shape_variance_lost"]
    fit_text = (f"{_pct(explained)} of its variance, {_deg(n['rmse_rad'])} RMS against a noise floor of "
                f"{_deg(n['noise_floor_rad'])}")
    if explained < USABLE_EXPLAINED or lost_shape > USABLE_SHAPE_LOST:
        better = (f"; a fixed periodic shape of the same period explains {_pct(n['best_shape_variance_explained'])}"
                  " (two bumps per cycle, or turns a sine cannot make)" if lost_shape > USABLE_SHAPE_LOST else "")
        return Verdict("does not describe", f"The paper's model does not describe this {joint}: it explains only "
                       f"{fit_text}{better}, so the routine would not be what the therapist did.", n)
    close = n["rmse_rad"] <= max(GOOD_NOISE_RATIO * n["noise_floor_rad"], GOOD_RMSE_RAD)
    if explained >= GOOD_EXPLAINED and lost_shape <= GOOD_SHAPE_LOST and close and not n["tempo_drift_taken_out"]:
        return Verdict("good", f"The paper's model describes this {joint}: it explains {fit_text}.", n)
    lost = _losses(n, joint) or [f"{_deg(n['rmse_rad'])} RMS of detail"]
    return Verdict("approximate", f"Usable: the paper's model explains {fit_text}; lost: {'; '.join(lost)}.", n)
