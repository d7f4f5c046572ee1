"""Holds the start missed or the fit emptied: removed, or looked for again (shallow holds)."""

from __future__ import annotations

import numpy as np

from elltio.fitting.clipmodel import ClippedModel
from elltio.fitting.lsq import GN_DECIMATED_LEN, Result, least_squares, values_of
from elltio.fitting.lsq_kernels import flattened_tstat
from elltio.fitting.model import Form
from elltio.fitting.start import Start

RAMPS_OVER_TAU = 15.0  # s of model time: the offset ramp below 1 % (exp(-0.02 tau^2)), the amplitude ramp long over
HOLD_MIN_FRACTION = 0.01  # a hold found late must hold this fraction of the settled samples


def drop_empty_holds(res: Result, model: ClippedModel, s: Start) -> bool:
    """Remove a fitted hold that holds no sample; True when the start was changed."""
    changed = False
    v = values_of(res.params)
    model.residual(v)
    held_hi, held_lo = model.held_hi, model.held_lo
    if s.sat_high is not None and int(np.sum(held_hi)) < 1:
        s.sat_high, changed = None, True
    if s.sat_low is not None and int(np.sum(held_lo)) < 1:
        s.sat_low, changed = None, True
    if changed:
        for k in ("B", "C", "Ci", "omega", "t_shift"):
            setattr(s, k, float(res.params[k].value))
    return changed


def _flattened(model: ClippedModel, r: np.ndarray, ts: float, high: bool, s2: float) -> bool:
    """Screen for a shallow hold: near the model's extreme, do the residuals fall with the model?

    Residuals (model - data) regressed on the model's depth into its top
    (bottom) 5 %, on the periodic part (model time past :data:`RAMPS_OVER_TAU`):
    a flattened extreme leaves the data ever further inside the model towards
    the extreme (t-statistic beyond 5); a pure sine leaves none. One numba pass
    (:func:`elltio.fitting.lsq_kernels.flattened_tstat`).
    """
    tstat, _ = flattened_tstat(model.model, r, model.t, ts, RAMPS_OVER_TAU, high)
    return tstat / np.sqrt(s2) > 5.0  # r = model - data grows towards the extreme


def recheck_hold(model: ClippedModel, res, s: Start, form: Form, side: str):
    """Look again for a shallow hold the start missed (a top flattened by a few percent).

    A shallow hold is absorbed by a smaller amplitude, so no residual mean
    betrays it. A trial level is put just inside the fitted extreme and fitted
    by Gauss-Newton on a decimated copy; only when that lowers the cost by more
    than one parameter's worth (``max(25, 3 ln n)`` noise variances, scaled to
    the full data) is the full fit redone with the hold, and kept if it wins there
    too and holds at least :data:`HOLD_MIN_FRACTION` of the samples after the ramps
    (a level that only clips the onset, e.g. a rest at a limit, is not a hold).
    """
    if getattr(s, side) is not None:
        return res
    v0 = values_of(res.params)
    r = model.residual(v0)
    sse, n = float(r @ r), len(r)
    s2 = sse / max(n - res.nvarys, 1)
    thr = max(25.0, 3.0 * np.log(n))
    high = side == "sat_high"
    if not _flattened(model, r, float(v0["t_shift"]), high, s2):
        return res
    v = dict(v0)
    v[side] = float(model.model.max() - 2 * np.sqrt(s2)) if high else float(model.model.min() + 2 * np.sqrt(s2))
    base_names = [k for k in res.params if res.params[k].vary]
    stride = max(1, n // GN_DECIMATED_LEN)
    coarse = model.decimated(stride)
    v_base, _ = coarse.gauss_newton(v0, base_names)  # both sides at their optimum on the copy
    rc0 = coarse.residual(v_base)
    v, _ = coarse.gauss_newton(v, base_names + [side])
    rc = coarse.residual(v)
    held = coarse.held_hi if high else coarse.held_lo
    if held is None or int(held.sum()) < 3 or (float(rc0 @ rc0) - float(rc @ rc)) * stride / s2 < thr:
        model.residual(v0)
        return res
    trial = Start(**{**s.__dict__})
    for k in ("B", "C", "Ci", "omega", "t_shift", side):
        setattr(trial, k, float(v[k]))
    res2 = least_squares(model, trial, form)
    v2 = values_of(res2.params)
    r2 = model.residual(v2)
    held = model.held_hi if high else model.held_lo
    if held is not None:  # a hold belongs to the periodic motion: count it after the ramps only
        settled = model.t + float(v2["t_shift"]) > RAMPS_OVER_TAU
        if int(settled.sum()) < 10:
            settled = np.ones(n, dtype=bool)
        held = held & settled
        enough = int(held.sum()) >= max(3, int(HOLD_MIN_FRACTION * int(settled.sum())))
    if held is not None and enough and (sse - float(r2 @ r2)) / s2 > thr:
        setattr(s, side, float(res2.params[side].value))
        return res2
    model.residual(v0)
    return res
