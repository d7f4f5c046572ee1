"""Phase-normalised per-cycle templates (and the scores the model comparison shares).

The template model: each complete cycle (between two upward crossings, from
:mod:`elltio.fitting.cycles`) is time-warped to phase 0..1 by its own period; the
template is a periodic piecewise-linear function of that phase on M nodes,
fitted by least squares to every cycle at once. The scaled variant also fits
each cycle's own offset and gain (``o_c + g_c T(phase)``, alternating least
squares), which separates the therapist's amplitude drift from the period drift.
The normal equations (two non-zeros per sample: no n x M design matrix) and
their solves are numba kernels (:mod:`elltio.fitting.template_kernels`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.fitting.template_kernels import scaled_template_fit, template_rss, warped_phase_kernel

#: Template resolutions tried (chosen by BIC), nodes per cycle.
TEMPLATE_NODES = (8, 16, 32, 64, 128)
SCALED_ITERATIONS = 8


@dataclass
class ModelScore:
    """One model's score on the comparison window."""

    name: str
    k: int
    rmse: float
    bic: float
    detail: dict[str, Any] = field(default_factory=dict)

    def to_dict(self, paper_bic: float) -> dict[str, Any]:
        """JSON-ready, with ``delta_bic`` = this BIC minus the paper model's."""
        return {"k": self.k, "rmse": self.rmse, "bic": self.bic,
                "delta_bic": self.bic - paper_bic, **self.detail}


def _bic(rss: float, n: int, k: int) -> float:
    return n * math.log(max(rss, 1e-300) / n) + k * math.log(n)


def score_residual(name: str, resid: np.ndarray, k: int, **detail: Any) -> ModelScore:
    """Score a model from its residuals: RMSE and BIC = n ln(RSS/n) + k ln n."""
    n = resid.size
    rss = float(resid @ resid)
    return ModelScore(name, k, math.sqrt(rss / n), _bic(rss, n, k), detail)


def score_rss(name: str, rss: float, n: int, k: int, **detail: Any) -> ModelScore:
    """Score a model from its residual sum of squares: RMSE and BIC = n ln(RSS/n) + k ln n."""
    return ModelScore(name, k, math.sqrt(rss / n), _bic(rss, n, k), detail)


def kernel_arrays(*arrays: np.ndarray | None) -> list[np.ndarray]:
    """Contiguous float64 copies for the kernels (an empty array for a missing one)."""
    return [np.ascontiguousarray(a, dtype=float) if a is not None else np.empty(0) for a in arrays]


def warped_phase(t: np.ndarray, crossings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phase 0..1 of each sample within its cycle, and the cycle's index."""
    return warped_phase_kernel(*kernel_arrays(t, crossings))


def template_score(
    t: np.ndarray, q: np.ndarray, crossings: np.ndarray, trans: np.ndarray | None = None
) -> ModelScore | None:
    """Average cycle over normalised phase, each cycle warped to its own period.

    Parameters
    ----------
    t, q
        Samples inside ``[crossings[0], crossings[-1]]``.
    crossings
        Cycle boundaries (s).
    trans
        Optional transient regressor (the offset ramp), one value per sample.

    Returns
    -------
    ModelScore or None
        The best M by BIC (k = M nodes + the cycle boundaries); ``None`` with
        fewer than two complete cycles.
    """
    n_cycles = crossings.size - 1
    if n_cycles < 2:
        return None
    nodes = np.array([m for m in TEMPLATE_NODES if m <= t.size / n_cycles / 2], dtype=np.int64)
    if nodes.size == 0:  # not even the coarsest resolution fits two samples per node
        return None
    tt, qq, cc, tr = kernel_arrays(t, q, crossings, trans)
    rss = template_rss(tt, qq, cc, tr, trans is not None, nodes)
    best: ModelScore | None = None
    for m, r in zip(nodes.tolist(), rss.tolist()):
        score = score_rss("template", r, t.size, m + (trans is not None) + n_cycles + 1,
                          nodes=m, n_cycles=n_cycles)
        if best is None or score.bic < best.bic:
            best = score
    return best


def scaled_template_score(
    t: np.ndarray, q: np.ndarray, crossings: np.ndarray, nodes: int, trans: np.ndarray | None = None
) -> ModelScore | None:
    """The template with each cycle's own offset and gain: ``o_c + g_c T(phase) (+ r trans)``.

    Alternating least squares (template given the gains, gains given the
    template) from unit gains, until the residual stops falling (relative
    change below 1e-9; it converges in two or three rounds) or after
    :data:`SCALED_ITERATIONS` rounds. k counts the
    nodes, two per cycle less the two the template's own offset and scale
    absorb, and the cycle boundaries. ``detail["gain_cv"]`` is the spread of
    the cycles' amplitudes.
    """
    n_cycles = crossings.size - 1
    if n_cycles < 2:
        return None
    tt, qq, cc, tr = kernel_arrays(t, q, crossings, trans)
    rss, g = scaled_template_fit(tt, qq, cc, int(nodes), tr, trans is not None, SCALED_ITERATIONS)
    k = nodes + (trans is not None) + 2 * n_cycles - 2 + n_cycles + 1
    gain_cv = float(np.std(g, ddof=1) / abs(np.mean(g))) if np.mean(g) != 0 else None
    return score_rss("template_scaled", rss, t.size, k, nodes=nodes, n_cycles=n_cycles, gain_cv=gain_cv)
