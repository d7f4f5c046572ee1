"""Phase-normalised per-cycle templates (and the scores the model comparison shares).

The template model: each complete cycle (between two upward crossings, from
:mod:`elltio.fitting.cycles`) is time-warped to phase 0..1 by its own period; the
template is a periodic piecewise-linear function of that phase on M nodes,
fitted by least squares to every cycle at once. The scaled variant also fits
each cycle's own offset and gain (``o_c + g_c T(phase)``, alternating least
squares), which separates the therapist's amplitude drift from the period drift.
Normal equations are accumulated with ``bincount`` (two non-zeros per row):
no n x M design matrix is formed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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


def solve_normal(G: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares coefficients from the normal equations (small, well-posed systems)."""
    try:
        return np.linalg.solve(G, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(G, b, rcond=None)[0]


def score_normal(name: str, G: np.ndarray, b: np.ndarray, yy: float, n: int, k: int,
                 **detail: Any) -> ModelScore:
    """Score a linear model from its normal equations (RSS = y.y - b.coef)."""
    coef = solve_normal(G, b)
    rss = max(yy - float(b @ coef), 0.0)
    return ModelScore(name, k, math.sqrt(rss / n), _bic(rss, n, k), detail)


def warped_phase(t: np.ndarray, crossings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phase 0..1 of each sample within its cycle, and the cycle's index."""
    idx = np.clip(np.searchsorted(crossings, t, side="right") - 1, 0, crossings.size - 2)
    return (t - crossings[idx]) / (crossings[idx + 1] - crossings[idx]), idx


def _hats(phi: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pos = phi * m
    fl = np.floor(pos)
    w = pos - fl
    m0 = fl.astype(int) % m
    return m0, (m0 + 1) % m, 1.0 - w, w


def _hat_normal(
    phi: np.ndarray, q: np.ndarray, m: int, trans: np.ndarray | None, gain: np.ndarray | None = None,
    hats: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Normal equations of ``gain * T(phi) (+ r trans)`` in the M node values (and r).

    Each sample weighs its two neighbouring nodes by ``1 - w`` and ``w`` (times its gain).
    """
    m0, m1, u, w = _hats(phi, m) if hats is None else hats
    if gain is not None:
        u, w = u * gain, w * gain
    size = m + (trans is not None)
    G = np.zeros((size, size))
    nodes = np.arange(m)
    G[nodes, nodes] = np.bincount(m0, u * u, m) + np.bincount(m1, w * w, m)
    off = np.bincount(m0, u * w, m)  # between node m0 and m0 + 1
    G[nodes, (nodes + 1) % m] += off
    G[(nodes + 1) % m, nodes] += off
    b = np.zeros(size)
    b[:m] = np.bincount(m0, u * q, m) + np.bincount(m1, w * q, m)
    if trans is not None:
        cross = np.bincount(m0, u * trans, m) + np.bincount(m1, w * trans, m)
        G[:m, m] = G[m, :m] = cross
        G[m, m] = float(trans @ trans)
        b[m] = float(trans @ q)
    return G, b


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
    phi, _ = warped_phase(t, crossings)
    yy = float(q @ q)
    best: ModelScore | None = None
    for m in TEMPLATE_NODES:
        if m > t.size / n_cycles / 2:
            break
        G, b = _hat_normal(phi, q, m, trans)
        score = score_normal("template", G, b, yy, t.size, G.shape[0] + n_cycles + 1,
                             nodes=m, n_cycles=n_cycles)
        if best is None or score.bic < best.bic:
            best = score
    return best


def _per_cycle_line(idx: np.ndarray, n: int, s: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-cycle least squares ``y = o + g s``: returns (o, g)."""
    c = np.bincount(idx, minlength=n).astype(float)
    S, SS = np.bincount(idx, s, n), np.bincount(idx, s * s, n)
    Y, SY = np.bincount(idx, y, n), np.bincount(idx, s * y, n)
    det = c * SS - S * S
    g = np.where(det > 0, (c * SY - S * Y) / np.where(det > 0, det, 1.0), 1.0)
    return (Y - g * S) / np.maximum(c, 1.0), g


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
    phi, idx = warped_phase(t, crossings)
    hats = _hats(phi, nodes)
    m0, m1, u, w = hats
    o, g = np.zeros(n_cycles), np.ones(n_cycles)
    last = math.inf
    for _ in range(SCALED_ITERATIONS):
        G, b = _hat_normal(phi, q - o[idx], nodes, trans, g[idx], hats)
        coef = solve_normal(G, b)
        r = float(coef[nodes]) if trans is not None else 0.0
        s = u * coef[m0] + w * coef[m1]
        y = q - r * trans if trans is not None else q
        o, g = _per_cycle_line(idx, n_cycles, s, y)
        resid = y - o[idx] - g[idx] * s
        rss = float(resid @ resid)
        if last - rss <= 1e-9 * rss:
            break
        last = rss
    k = nodes + (trans is not None) + 2 * n_cycles - 2 + n_cycles + 1
    gain_cv = float(np.std(g, ddof=1) / abs(np.mean(g))) if np.mean(g) != 0 else None
    return score_residual("template_scaled", resid, k, nodes=nodes, n_cycles=n_cycles, gain_cv=gain_cv)
