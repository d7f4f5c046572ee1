"""Start values at a fixed omega: holds, time shift, and the linear parameters.

At fixed omega and t_shift the unclipped model is linear in its other
parameters (intended form: B, Ci, C on the columns ``1 - e1``, ``e1``,
``(1 - e2) sin``; paper form: A, A Ci, C on ``1 - e1``, ``1``, ``(1 - e2) sin``).
Holds are handled by alternation: samples the current model puts beyond a level
are excluded from the linear solve and the level is the mean of the data there.
A hold is kept only when it lowers the residual sum of squares by far more than
one extra parameter explains (BIC-like), so an unclipped peak is never clipped.

t_shift is known from the phase only modulo the period; the ramps pick the
multiple. Candidates ``ts0 + k P`` are compared; when the recording starts after
the ramps have settled they tie, and the smallest |t_shift| is kept. Ci is then
not identifiable and is fixed by convention (see :data:`CI_UNIDENTIFIED_STD`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from elltio.fitting.clipmodel import _EXP_CUT as EXP_CUT
from elltio.fitting.clipmodel import COST_TOL, NAMES, STEP_TOL
from elltio.fitting.lsq_kernels import clipped_lsq
from elltio.fitting.model import Form
from elltio.fitting.start_kernels import (candidate_fits, free_normal, gauss_newton, hold_screen, on_grid, ramp_columns,
                                          sine_columns)

START_TARGET_LEN = 1500
SETTLED_TARGET_LEN = 4000
EARLY_REST_LEN = 800
LOCAL_GN_ITER = 3  # Gauss-Newton steps per onset candidate
LOCAL_GN_CANDIDATES = 2  # onset candidates refined (the best by the linear fit), besides the settled one  # samples after the first seconds when comparing onsets  # samples of the settled-part Gauss-Newton
CI_UNIDENTIFIED_STD = 0.25  # rad: Ci is fixed when its standard error would exceed this
HOLD_MIN_SAMPLES = 3
ONSET_MIN_GAIN = 25.0  # noise variances a ramp must explain (early window) to count as an observed onset
ONSET_AMBIGUOUS_GAIN = 5.0  # between this and ONSET_MIN_GAIN: decided on a recording-wide copy
ONSET_FULL_GAIN = 12.0  # ... where the onset must win by this many noise variances (about ln N)
ONSET_CHECK_LEN = 6000  # samples of that copy besides the first seconds
ONSET_DENSE_S = 5.0  # s: the first seconds are kept undecimated when comparing onsets
SETTLE_TAU = 45.0  # s: e1 < exp(-40) after this (a = 0.02)


@dataclass
class Start:
    """Start values for the final fit."""

    B: float
    C: float
    Ci: float
    omega: float
    t_shift: float
    sat_high: float | None
    sat_low: float | None
    ci_free: bool
    sigma: float


def _columns(t: np.ndarray, omega: float, ts: float, form: Form, a: float, b: float, ci_free: bool) -> np.ndarray:
    """The linear columns at fixed omega and t_shift (one numba pass, :func:`~elltio.fitting.start_kernels.ramp_columns`)."""
    return ramp_columns(np.ascontiguousarray(t, dtype=float), float(omega), float(ts), form == "intended",
                        float(a), float(b), bool(ci_free))


def _unpack(beta: np.ndarray, form: Form, ci_free: bool) -> tuple[float, float, float]:
    """(B, Ci, C) from the linear coefficients."""
    if not ci_free:
        B, C = beta
        return float(B), (float(B) if form == "intended" else 0.0), float(C)
    if form == "intended":
        B, Ci, C = beta
        return float(B), float(Ci), float(C)
    A, D, C = beta
    Ci = float(D / A) if abs(A) > 1e-9 else 0.0
    return float(A + Ci), Ci, float(C)


@dataclass
class _Lin:
    beta: np.ndarray
    model: np.ndarray
    sse: float
    hi: float | None
    lo: float | None
    n_held: int


def _solve(
    X: np.ndarray, q: np.ndarray, hi: float | None, lo: float | None, iters: int,
    free: np.ndarray | None = None,
) -> _Lin:
    """Least squares of the clipped linear model ``clip(X beta)``.

    Gauss-Newton on the piecewise-linear problem: solve on the samples the
    current model leaves free, set each level to the mean of the data it holds,
    and accept the step only with a line search on the clipped cost (plain
    alternation can oscillate when a column lives only on held samples). One
    numba call (:func:`elltio.fitting.lsq_kernels.clipped_lsq`).
    """
    q = np.ascontiguousarray(q, dtype=float)
    if free is None:  # first guess of the free samples: from the data
        free = np.ones(len(q), dtype=bool)
        if hi is not None:
            free &= q < hi
        if lo is not None:
            free &= q > lo
    else:
        free = free.copy()
    beta, m, sse, new_hi, new_lo, n_held = clipped_lsq(
        np.ascontiguousarray(X, dtype=float), q, hi is not None, 0.0 if hi is None else float(hi),
        lo is not None, 0.0 if lo is None else float(lo), iters, free, HOLD_MIN_SAMPLES,
    )
    return _Lin(beta, m, float(sse), None if hi is None else float(new_hi),
                None if lo is None else float(new_lo), int(n_held))


def _detect_hold(X, q, base: _Lin, side: str, other: float | None, prior: float | None) -> _Lin | None:
    """The clipped fit with a hold at one end (``"high"`` or ``"low"``), or None.

    Cheap screen first: where the unclipped fit is in the top (bottom) 15 % of
    its range, a hold leaves the data below (above) the model on average; an
    unheld peak leaves no mean residual. Then the start level is the median of
    the data there (a comfort limit near the data's extreme replaces it), and
    the hold is kept when the clipped fit's cost gain is far above what one
    extra parameter buys.
    """
    m = base.model
    high = side == "high"
    span, n_sel, mean_r, level0 = hold_screen(m, q, high)  # one pass
    s2 = base.sse / max(len(q) - X.shape[1], 1)
    if not mean_r < -3.0 * np.sqrt(s2 / max(n_sel, 1)):
        return None
    extreme = q.max() if high else q.min()
    if prior is not None and abs(prior - extreme) < 0.05 * span:
        level0 = prior
    fit = _solve(X, q, level0, other, 8) if high else _solve(X, q, other, level0, 8)
    held = fit.n_held - base.n_held
    s2 = fit.sse / max(len(q) - X.shape[1] - 2, 1)
    gain = (base.sse - fit.sse) / s2
    if held >= HOLD_MIN_SAMPLES and gain > max(25.0, 3.0 * np.log(len(q))):
        return fit
    return None


def _settled_fit(t, q, omega, beta, hi, lo, form, a, b):
    """Gauss-Newton of the settled clipped sine on a decimated copy of the settled part.

    The omega of the 1-D search is good enough for the final fit but not for
    comparing onsets: it can be off by 1e-3 relative on a heavily held joint
    (an unclipped sine fitted to clipped data), i.e. a phase error of several
    hundredths of a radian at the recording's start.

    Parameters
    ----------
    beta
        ``(offset, a, b)`` of ``offset + a sin(omega t) + b cos(omega t)`` (the start).

    Returns
    -------
    omega, ts0 (the phase as a time shift in (-P/2, P/2]), hi, lo, beta (refined)
    """
    offset, sa, ca = (float(x) for x in beta)
    amp = float(np.hypot(sa, ca))
    period = 2.0 * np.pi / omega
    shift = float(np.arctan2(ca, sa)) / omega
    fallback = (omega, shift, hi, lo, np.asarray(beta, dtype=float))
    i0 = int(np.searchsorted(t, t[0] + np.sqrt(12.0 / a), side="right"))  # t increases
    if len(t) - i0 < 16 or t[-1] - t[i0] < 2.0 * period:
        i0 = 0
    sel = slice(i0, None, max(1, (len(t) - i0) // SETTLED_TARGET_LEN))
    shift += period * np.ceil((SETTLE_TAU - t[0] - shift) / period)  # ramps invisible
    v = {"B": offset, "C": amp, "Ci": offset if form == "intended" else 0.0, "omega": omega,
         "t_shift": shift, "sat_high": hi, "sat_low": lo}
    if form == "paper":
        v["B"] = offset  # Ci = 0: the paper form settles at A (1 + Ci) = B
    names = ["B", "C", "omega", "t_shift"] + [k for k in ("sat_high", "sat_low") if v[k] is not None]
    model = _window(t[sel], q[sel], form, a, b)
    v, ok, _ = _gauss_newton(model, v, names, 30)
    if not ok or not (0.9 * omega < v["omega"] < 1.1 * omega) or v["C"] <= 0:
        return fallback
    w, c = float(v["omega"]), float(v["C"])
    per = 2.0 * np.pi / w
    ts0 = (float(v["t_shift"]) + per / 2) % per - per / 2
    new_beta = np.array([float(v["B"]), c * np.cos(w * ts0), c * np.sin(w * ts0)])
    return w, ts0, v["sat_high"], v["sat_low"], new_beta


def start_values(
    t: np.ndarray,
    q: np.ndarray,
    omega: float,
    form: Form,
    ramp_a: float,
    ramp_b: float,
    comfort: tuple[float, float] | None = None,
) -> Start:
    """Holds, t_shift and linear parameters at a fixed omega (on a decimated copy).

    Parameters
    ----------
    t, q
        Samples (s, rad).
    omega
        Refined angular frequency (rad/s).
    form
        Trajectory reading.
    ramp_a, ramp_b
        Ramp constants.
    comfort
        Optional comfort range (rad), used only as starting levels for holds.
    """
    stride = max(1, len(t) // START_TARGET_LEN)
    td, qd = t[::stride], q[::stride]
    period = 2.0 * np.pi / omega
    X1 = sine_columns(np.ascontiguousarray(td), float(omega))
    # holds are found on the settled part (the ramps over), where the model is linear
    i0 = int(np.searchsorted(td, td[0] + np.sqrt(12.0 / ramp_a), side="right"))  # as if the onset were at t[0]
    if len(td) - i0 < 3 or td[-1] - td[min(i0, len(td) - 1)] < 2.0 * period:
        i0 = 0
    Xs = X1[i0:]
    qs = qd[i0:]
    short = i0 == 0
    if short:  # no settled part: a column for the settling offset (onset at the first sample)
        Xs = np.column_stack([X1, np.exp(-ramp_a * (td - td[0]) ** 2)])
    base = _solve(Xs, qs, None, None, 0)
    prior_lo, prior_hi = comfort if comfort is not None else (None, None)
    hold = _detect_hold(Xs, qs, base, "high", None, prior_hi)
    if hold is not None:
        base = hold
    hi = base.hi
    hold = _detect_hold(Xs, qs, base, "low", hi, prior_lo)
    if hold is not None:
        base = hold
    hi, lo = base.hi, base.lo
    sine_beta = np.array(base.beta[:3], dtype=float)  # offset, sin, cos
    if short:  # the settling column is nearly a constant over a short record: fold its mean in
        sine_beta[0] += float(base.beta[3]) * float(np.mean(Xs[:, 3]))
    omega, ts0, hi, lo, settled_beta = _settled_fit(t, q, omega, sine_beta, hi, lo, form, ramp_a, ramp_b)
    period = 2.0 * np.pi / omega
    ts, ci_free = _pick_shift(t, q, omega, ts0, period, form, ramp_a, ramp_b, hi, lo, settled_beta)
    X = _columns(td, omega, ts, form, ramp_a, ramp_b, ci_free)
    fit = _solve(X, qd, hi, lo, 8 if (hi is not None or lo is not None) else 0)
    B, Ci, C = _unpack(fit.beta, form, ci_free)
    sigma = float(np.sqrt(fit.sse / max(len(qd) - X.shape[1], 1)))
    return Start(B, C, Ci, omega, ts, fit.hi, fit.lo, ci_free, sigma)


def _pick_shift(t, q, omega, ts0, period, form, a, b, hi, lo, beta) -> tuple[float, bool]:
    """The multiple of the period that the ramps prefer, and whether Ci is identifiable.

    Candidates ``ts0 + k P`` share the sine and differ only in the ramps, so
    they are compared on the recording's first minute or so (every sample of
    the first seconds, then decimated). Each starts from a clipped linear fit
    (levels fixed) and gets a few Gauss-Newton steps of omega, phase, offset,
    amplitude (and Ci) on that window (:func:`_local_cost`). The last candidate starts the recording after the
    ramps have settled (Ci has no effect there). A ramp candidate must beat it
    by :data:`ONSET_MIN_GAIN` noise variances (a column that fits noise gains
    about 1, the best of a dozen a few; a real ramp of 0.05 rad gains
    hundreds); otherwise the recording holds no trace of the onset: t_shift is
    the first settled candidate and Ci is fixed. Ties between ramp candidates
    (within 2 noise variances) go to the smallest |t_shift|.
    """
    T = float(t[-1] - t[0])
    rest_max = min(0.5 * T, max(2.0 * period, 20.0))  # the longest rest before the onset considered
    k_min = int(np.ceil((-t[0] - rest_max - ts0) / period))  # model time at t[0] >= -rest_max
    k_set = int(np.ceil((SETTLE_TAU - t[0] - ts0) / period))  # model time at t[0] >= SETTLE_TAU
    ks = np.arange(min(k_min, k_set), k_set + 1)
    n_early = int(np.searchsorted(t, t[0] + SETTLE_TAU + max(2.0 * period, rest_max) + 15.0))  # t increases
    n_first = min(int(np.searchsorted(t, t[0] + ONSET_DENSE_S)), n_early)
    first = slice(0, n_first, max(1, n_first // 1000))  # the amplitude ramp lives here: every sample
    rest = slice(n_first, n_early, max(1, (n_early - n_first) // EARLY_REST_LEN))
    te, qe = np.concatenate([t[first], t[rest]]), np.concatenate([q[first], q[rest]])
    early_model = _window(te, qe, form, a, b)
    shifts_k = ts0 + ks * period
    seen_k = (ks != k_set) & (a * np.maximum(te[0] + shifts_k, 0.0) ** 2 < 30.0)  # e1 > 1e-13 somewhere
    betas, sse_k = candidate_fits(  # the clipped linear fit of every candidate, one numba call
        te, qe, float(omega), shifts_k, seen_k, form == "intended", float(a), float(b), hi is not None,
        0.0 if hi is None else float(hi), lo is not None, 0.0 if lo is None else float(lo), 3,
        np.asarray(beta, dtype=float), HOLD_MIN_SAMPLES)  # each from the samples the settled fit leaves free
    fits = [(betas[i, : 3 if seen_k[i] else 2], float(shifts_k[i]), bool(seen_k[i])) for i in range(len(ks))]
    linear = np.where(np.array([f[-1] > 0 for f, _, _ in fits]), sse_k, np.inf)  # unfitted: inf
    costs = np.full(len(ks), np.inf)
    seen = [i for i in range(len(ks) - 1) if fits[i][2]]  # the others equal the settled candidate
    refine = {seen[j] for j in np.argsort(linear[seen])[:LOCAL_GN_CANDIDATES]} | {len(ks) - 1}
    for i in refine:  # the best few by the linear fit, and the settled one
        beta_i, ts_k, ramp_seen = fits[i]
        costs[i] = _local_cost(early_model, beta_i, omega, ts_k, form, ramp_seen, hi, lo)
    settled = float(costs[-1])
    s2 = float(np.min(costs)) / max(len(qe) - 4, 1)
    ramp = costs[:-1]
    ts_settled = float(ts0 + k_set * period)
    if len(ramp) == 0 or not np.isfinite(np.min(ramp)):
        return ts_settled, False
    gain = (settled - float(np.min(ramp))) / s2
    tied = np.flatnonzero(ramp <= np.min(ramp) + 2.0 * s2)
    i_ts = int(tied[np.argmin(np.abs(shifts_k[tied]))])
    ts = float(shifts_k[i_ts])
    if gain < ONSET_MIN_GAIN:
        if gain < ONSET_AMBIGUOUS_GAIN:
            return ts_settled, False
        # ambiguous on the early window: there the settled candidate can bend its phase
        # towards the onset; decide on a copy spanning the recording, which pins the phase
        i_best = int(np.argmin(ramp))
        if not _onset_wins(t, q, fits[i_best][0], omega, ts, ts_settled, form, a, b, hi, lo):
            return ts_settled, False
    return ts, _ci_identifiable(te, omega, ts, form, a, b, s2, hi, lo, fits[i_ts][0])


def _onset_wins(t, q, beta, omega, ts, ts_settled, form, a, b, hi, lo) -> bool:
    """Onset candidate against the settled one on every sample of the first seconds
    plus a decimated copy of the whole recording (Gauss-Newton for both); the onset
    must lower the cost by :data:`ONSET_FULL_GAIN` noise variances."""
    n_dense = int(np.searchsorted(t, t[0] + ONSET_DENSE_S))  # t increases
    rest = slice(n_dense, None, max(1, (len(t) - n_dense) // ONSET_CHECK_LEN))
    model = _window(np.concatenate([t[:n_dense], t[rest]]), np.concatenate([q[:n_dense], q[rest]]), form, a, b)
    c_onset = _local_cost(model, beta, omega, ts, form, True, hi, lo)
    B, _, C = _unpack(beta, form, True)
    flat = np.array([B, C])
    c_settled = _local_cost(model, flat, omega, ts_settled, form, False, hi, lo)
    s2 = min(c_onset, c_settled) / max(len(model.t) - 5, 1)
    return bool(c_onset + ONSET_FULL_GAIN * s2 < c_settled)


def _local_cost(model, beta, omega, ts, form, ramp_seen, hi, lo) -> float:
    """Cost of a candidate onset after a few Gauss-Newton steps on the early window.

    The linear fit keeps omega and the phase of the settled part; a human
    demonstration drifts in both, so each candidate gets its own omega, phase,
    offset and amplitude before the candidates are compared.
    """
    B, Ci, C = _unpack(beta, form, ramp_seen)
    if not C > 0:
        return np.inf
    v = {"B": B, "C": C, "Ci": Ci, "omega": omega, "t_shift": ts, "sat_high": hi, "sat_low": lo}
    names = ["B", "C", "omega", "t_shift"] + (["Ci"] if ramp_seen else [])
    return _gauss_newton(model, v, names, LOCAL_GN_ITER)[2]


class _Window(NamedTuple):
    """A window of samples as the clipped model's kernels take it (the fields of
    :class:`~elltio.fitting.clipmodel.ClippedModel` they read, without its buffers)."""

    t: np.ndarray
    q: np.ndarray
    form: Form
    uniform: bool
    dt: float
    a: float
    b: float
    cut1: float
    cut2: float


def _window(t: np.ndarray, q: np.ndarray, form: Form, a: float, b: float) -> _Window:
    t = np.ascontiguousarray(t, dtype=float)
    dt = float(t[-1] - t[0]) / (len(t) - 1)
    return _Window(t, np.ascontiguousarray(q, dtype=float), form, bool(on_grid(t, dt)), dt, float(a), float(b),
                   float(np.sqrt(EXP_CUT / a)), float((EXP_CUT / b) ** (1.0 / 3.0)))


def _gauss_newton(model: _Window, v: dict, names: list[str], max_iter: int) -> tuple[dict, bool, float]:
    """:meth:`~elltio.fitting.clipmodel.ClippedModel.gauss_newton` on a window in one compiled
    call (:func:`elltio.fitting.start_kernels.gauss_newton`); also returns the cost at the result."""
    hi, lo = v.get("sat_high"), v.get("sat_low")
    p0 = np.array([float(v[k]) for k in NAMES[:5]] + [0.0 if hi is None else float(hi), 0.0 if lo is None else float(lo)])
    idx = np.array([NAMES.index(k) for k in names], dtype=np.int64)
    p, ok, sse = gauss_newton(model.t, model.q, p0, idx, hi is not None, lo is not None, model.form == "paper",
                              model.uniform, model.dt, model.a, model.b, model.cut1, model.cut2, max_iter,
                              STEP_TOL, COST_TOL)
    out = dict(v)
    for k in names:
        out[k] = float(p[NAMES.index(k)])
    return out, bool(ok), float(sse)


def _ci_identifiable(te, omega, ts, form, a, b, s2, hi, lo, beta) -> bool:
    """Ci's standard error from the early window's linear fit ``beta`` at ``ts`` (delta method
    for the paper form).

    Only the first minute carries information on Ci, so the early window's
    (decimated) samples understate it by at most the decimation: conservative.
    """
    M = free_normal(te, float(omega), float(ts), form == "intended", float(a), float(b), beta, hi is not None,
                    0.0 if hi is None else float(hi), lo is not None, 0.0 if lo is None else float(lo))
    try:
        cov = np.linalg.inv(M) * s2
    except np.linalg.LinAlgError:
        return False
    if form == "intended":
        var = cov[1, 1]
    else:
        A, D = beta[0], beta[1]
        if abs(A) < 10.0 * np.sqrt(max(cov[0, 0], 0.0)):
            return False  # A = B - Ci near 0: the paper form is degenerate in (B, Ci)
        g = np.array([-D / A**2, 1.0 / A])
        var = g @ cov[:2, :2] @ g
    return bool(np.isfinite(var) and np.sqrt(max(var, 0.0)) < CI_UNIDENTIFIED_STD)
