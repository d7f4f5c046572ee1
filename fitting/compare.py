"""How well does the paper's model explain a demonstration? Three models on the same data.

- ``paper``: the fitted trajectory (a single sine with the paper's ramps, clipped
  at the saturation levels); its parameters come from the fit.
- ``fourier``: a Fourier series of K harmonics of the fitted fundamental,
  ``a0 + sum_k a_k cos(k w tau) + b_k sin(k w tau)``, K = 1..10 chosen by BIC.
  It captures any fixed periodic shape (holds, asymmetric turns) but not drift.
- ``template``: a phase-normalised per-cycle template. Each cycle (from
  :mod:`elltio.fitting.cycles`) is time-warped to its own period, phase 0..1; the
  template is the average cycle over that phase (piecewise linear on M nodes,
  M chosen by BIC). It captures the therapist's period drift, cycle by cycle.
- ``template_scaled``: the same template with each cycle's own offset and
  gain, which also captures the amplitude drift (:mod:`elltio.fitting.template`).

Fourier and template also get the paper's offset ramp ``exp(-ramp_a tau^2)``
as a free regressor when the ramp is still visible in the window, so that the
start transient is not counted against them.

All are scored on the same samples (at most :data:`SCORED_TARGET_LEN`, evenly
spread): those inside the complete cycles after the warm-up (the template is not defined outside complete cycles, and the
cycles the paper's ramps shape are not repetitions of one shape). BIC = n ln(RSS/n) + k ln n, with k
the number of fitted parameters (for the template, the M nodes and the cycle
boundaries). The noise floor (:func:`elltio.fitting.cycles.noise_floor`) is reported
beside the RMSEs: it is the best any model can do.

The paper's model stays the default for export: the others only say how far it
is from what the therapist did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from elltio.fitting.cpm import warm_up_s
from elltio.fitting.cycles import DEFAULT_LSB_RAD, CycleAnalysis, analyse_cycles, analysis_copy, noise_and_variance
from elltio.fitting.model import TrajectoryParams, clipped, model_time
from elltio.fitting.compare_kernels import fourier_rss
from elltio.fitting.template import ModelScore, kernel_arrays, scaled_template_score, score_residual, score_rss, template_score

MAX_HARMONICS = 10
#: The models are scored on about this many samples of the window, evenly spread (every
#: k-th): the RMSEs are estimates within about 1.5 % (1 / sqrt(2 n)); the BICs are put back on
#: the window's size; the noise floor and the variance use every sample.
SCORED_TARGET_LEN = 2500
DEFAULT_MODEL = "paper"


def _deg(x_rad: float) -> str:
    """An angle for people: degrees, labelled."""
    return f"{math.degrees(x_rad):.3g} deg"


@dataclass
class Comparison:
    """The models' scores on one joint, and which explains the demonstration best."""

    window_s: tuple[float, float]
    n: int
    noise_floor_rad: float
    scores: dict[str, ModelScore]
    variance_rad2: float = 0.0
    n_scored: int = 0

    @property
    def best(self) -> str:
        """Name of the model with the lowest BIC."""
        return min(self.scores.values(), key=lambda s: s.bic).name

    def explanation(self) -> str:  # read by people: in degrees
        """One paragraph for the user: how far the paper's model is from the therapist."""
        paper, best = self.scores["paper"], self.scores[self.best]
        sigma = self.noise_floor_rad
        text = (
            f"The paper's model leaves {_deg(paper.rmse)} RMS where the noise floor is "
            f"{_deg(sigma)} ({paper.rmse / sigma:.1f}x)." if sigma > 0 else
            f"The paper's model leaves {_deg(paper.rmse)} RMS."
        )
        fourier = self.scores.get("fourier")
        if fourier is not None:
            text += (f" A fixed periodic shape (Fourier, K={fourier.detail['K']}) leaves "
                     f"{_deg(fourier.rmse)}.")
        template = self.scores.get("template")
        if template is not None:
            share = 1.0 - (template.rmse / paper.rmse) ** 2 if paper.rmse > 0 else 0.0
            text += f" Time-warping each cycle to its own period (template) leaves {_deg(template.rmse)}"
            text += (f": {100 * share:.0f} % of the paper model's residual variance is the therapist's "
                     "drift in period (phase), not noise." if share > 0 else
                     ": no better than the paper's model (the demonstration's period does not drift).")
        scaled = self.scores.get("template_scaled")
        if scaled is not None and template is not None and paper.rmse > 0 and scaled.rmse < template.rmse:
            share = (template.rmse**2 - scaled.rmse**2) / paper.rmse**2
            text += (f" Fitting each cycle's own amplitude too leaves {_deg(scaled.rmse)} "
                     f"(another {100 * share:.0f} %: amplitude drift, cycle-to-cycle CV "
                     f"{100 * (scaled.detail.get('gain_cv') or 0.0):.1f} %).")
        if self.best != "paper":
            text += (f" Best by BIC: {self.best} (delta BIC {best.bic - paper.bic:.4g} vs the paper's model).")
        else:
            text += " Best by BIC: the paper's model."
        return text + " The paper's model stays the default for export."

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready comparison."""
        paper = self.scores["paper"]
        best = self.scores[self.best]
        return {
            "window_s": list(self.window_s),
            "n": self.n,
            "noise_floor_rad": self.noise_floor_rad,
            "variance_rad2": self.variance_rad2,
            "n_scored": self.n_scored,
            "models": {name: s.to_dict(paper.bic) for name, s in self.scores.items()},
            "best": self.best,
            "delta_bic_best": best.bic - paper.bic,
            "rmse_ratio_paper_to_best": paper.rmse / best.rmse if best.rmse > 0 else None,
            "paper_rmse_over_noise": paper.rmse / self.noise_floor_rad if self.noise_floor_rad > 0 else None,
            "default_for_export": DEFAULT_MODEL,
            "explanation": self.explanation(),
        }


def _transient(t: np.ndarray, params: TrajectoryParams) -> np.ndarray | None:
    """The offset ramp ``exp(-ramp_a tau^2)`` on the samples, or None where it has died out (< 1e-3).

    Its largest value is at the earliest model time: when that one is below the cut
    (a window after the warm-up), the others are not computed.
    """
    if t.size and math.exp(-params.ramp_a * max(float(np.min(t)) + params.t_shift, 0.0) ** 2) < 1e-3 * (1 - 1e-9):
        return None  # (the margin: math.exp and numpy's may differ in the last bit)
    e = np.exp(-params.ramp_a * model_time(t, params.t_shift) ** 2)
    return e if float(e.max()) > 1e-3 else None


def fourier_score(
    t: np.ndarray, q: np.ndarray, params: TrajectoryParams, max_k: int = MAX_HARMONICS,
    trans: np.ndarray | None | bool = True,
) -> ModelScore:
    """Fourier series of the fitted fundamental, K = 1..``max_k`` chosen by BIC.

    ``trans`` is the transient regressor when the caller has it (``None``: none), by
    default :func:`_transient`'s. One kernel pass (:func:`elltio.fitting.compare_kernels.fourier_rss`)
    scores every K.
    """
    if trans is True:
        trans = _transient(t, params)
    base = 1 + (trans is not None)
    tt, qq, tr = kernel_arrays(t, q, trans)
    rss = fourier_rss(tt, qq, float(params.omega), float(params.t_shift), tr, trans is not None, max_k)
    scores = [score_rss("fourier", float(r), t.size, base + 2 * k, K=k) for k, r in enumerate(rss, 1)]
    best = min(scores, key=lambda sc: sc.bic)  # the first of equal BICs, as a loop with < keeps
    best.detail["bic_by_K"] = [sc.bic for sc in scores]
    return best


def fitted_cycles(
    t: np.ndarray, q: np.ndarray, p: TrajectoryParams, lsb_rad: float = DEFAULT_LSB_RAD
) -> CycleAnalysis:
    """The cycles of a fitted joint: the fitted period for the running centre line, holds at
    the fitted levels (the centre does not use the fitted ramp: a poor start-up fit would
    misplace the first cycles)."""
    t, q = analysis_copy(t, q, 2 * math.pi / abs(p.omega))
    return analyse_cycles(
        t, q, period_hint_s=2 * math.pi / abs(p.omega),
        sat_low=p.sat_low, sat_high=p.sat_high, lsb_rad=lsb_rad,
        settled_from_s=warm_up_end_s(p, lsb_rad),
    )


def warm_up_end_s(p: TrajectoryParams, lsb_rad: float = DEFAULT_LSB_RAD) -> float:
    """Recording time (s) at which the fitted ramps have settled within one LSB."""
    return max(0.0, warm_up_s(p, lsb_rad) - p.t_shift)


def compare_models(
    t: np.ndarray,
    q: np.ndarray,
    params: TrajectoryParams,
    *,
    cycles: CycleAnalysis | None = None,
    residuals: np.ndarray | None = None,
) -> Comparison:
    """Score the paper's model, a Fourier series and a per-cycle template on the same samples.

    Parameters
    ----------
    t, q
        The samples the fit used (s, rad).
    params
        The paper model's fitted parameters.
    cycles
        The joint's cycle analysis (default: :func:`fitted_cycles`).
    residuals
        The fit's residuals at ``t`` (``model - q``, :attr:`elltio.fitting.fit.JointFit.residuals`),
        when the caller has them; else the model is evaluated on the scored samples.

    Returns
    -------
    Comparison
        Scores on the samples inside the complete cycles after the warm-up
        (all complete cycles when fewer than two are settled; all samples
        when there are fewer than two cycles).
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if cycles is None:
        cycles = fitted_cycles(t, q, params)
    crossings = np.asarray(cycles.crossings_s, dtype=float)
    settled = [c.start_s for c in cycles.cycles if c.settled]
    if len(settled) >= 2:  # score the repetitions, not the warm-up the ramps shape
        crossings = crossings[crossings >= settled[0] - 1e-9]
    if crossings.size >= 3:  # t increases: the samples in [first, last crossing] are one slice
        window = slice(int(np.searchsorted(t, crossings[0], "left")), int(np.searchsorted(t, crossings[-1], "right")))
    else:
        window = slice(0, t.size)
    tw, qw = t[window], q[window]
    stride = max(1, tw.size // SCORED_TARGET_LEN)
    ts, qs = tw[::stride], qw[::stride]  # every model on the same evenly spread samples
    paper_k = 5 + (params.sat_low is not None) + (params.sat_high is not None)
    trans = _transient(ts, params)
    if residuals is not None and len(residuals) == t.size:
        paper_resid = np.asarray(residuals, dtype=float)[window][::stride]
    else:
        paper_resid = qs - clipped(ts, params)
    scores = {
        "paper": score_residual("paper", paper_resid, paper_k),
        "fourier": fourier_score(ts, qs, params, trans=trans),
    }
    if crossings.size >= 3:
        template = template_score(ts, qs, crossings, trans)
        if template is not None:
            scores["template"] = template
            scaled = scaled_template_score(ts, qs, crossings, template.detail["nodes"], trans)
            if scaled is not None:
                scores["template_scaled"] = scaled
    for score in scores.values():  # BIC on the window's size: n ln(RSS/n) + k ln n, RSS/n estimated
        score.bic = tw.size * math.log(max(score.rmse, 1e-150) ** 2) + score.k * math.log(tw.size)
    noise, variance = noise_and_variance(tw, qw)
    out = Comparison((float(tw[0]), float(tw[-1])), int(tw.size), noise, scores, variance)
    out.n_scored = int(ts.size)
    return out
