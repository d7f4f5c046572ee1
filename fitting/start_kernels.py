"""numba kernels of the start values (:mod:`elltio.fitting.start`): columns, candidate onsets, window fits.

Each replaces a loop of small numpy operations or Python calls by one compiled call; the
arithmetic is that of the code it replaces, so results agree to rounding. Compiled with
``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.fitting.kernels import TRIG_BLOCK, _block_trig, _tables, damped_step, normal_equations
from elltio.fitting.lsq_kernels import clipped_lsq

_EXP_ZERO = 746.0  # exp(-x) is exactly 0.0 in double precision beyond this


@njit(cache=True, inline="always")
def _fill_row(X, i, tau, sn, intended, a, b, ci_free):
    """Row ``i`` of the columns at model time ``tau`` (>= 0) with ``sn = sin(omega tau)``."""
    e1 = math.exp(-a * tau * tau)
    bt = b * tau * tau * tau
    sine = (1.0 - math.exp(-bt)) * sn if bt < _EXP_ZERO else sn
    if intended:
        if ci_free:
            X[i, 0], X[i, 1], X[i, 2] = 1.0 - e1, e1, sine
        else:
            X[i, 0], X[i, 1] = 1.0, sine
    elif ci_free:
        X[i, 0], X[i, 1], X[i, 2] = 1.0 - e1, 1.0, sine
    else:
        X[i, 0], X[i, 1] = 1.0 - e1, sine


@njit(cache=True)
def block_sincos(t, ts, omega):
    """``sin`` and ``cos`` of ``omega (t + ts)``, by blocks as the model's kernels do
    (:func:`elltio.fitting.kernels._block_trig`: an evenly spaced block is rotated from its
    first sample, one direct call per block; others sample by sample)."""
    n = t.shape[0]
    s, c = np.empty(n), np.empty(n)
    ss, cc = np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK)
    cb, sb = _tables(omega, 0.0)  # not read: blocks are tested for even spacing one by one
    for b0 in range(0, n, TRIG_BLOCK):
        kmax = min(TRIG_BLOCK, n - b0)
        _block_trig(t, b0, kmax, ts, omega, False, cb, sb, ss, cc)
        s[b0:b0 + kmax] = ss[:kmax]
        c[b0:b0 + kmax] = cc[:kmax]
    return s, c


@njit(cache=True)
def ramp_columns(t, omega, ts, intended, a, b, ci_free):
    """The linear columns of the model at fixed omega and t_shift (see :func:`elltio.fitting.start._columns`).

    Intended form ``[1 - e1, e1, sine]`` (``[1, sine]`` with Ci fixed), paper form
    ``[1 - e1, 1, sine]`` (``[1 - e1, sine]``), ``sine = (1 - e2) sin(omega tau)``,
    ``tau = max(t + ts, 0)``.
    """
    n = t.shape[0]
    X = np.empty((n, 3 if ci_free else 2))
    sn = block_sincos(t, ts, omega)[0]
    for i in range(n):
        tau = t[i] + ts
        if tau > 0.0:
            _fill_row(X, i, tau, sn[i], intended, a, b, ci_free)
        else:
            _fill_row(X, i, 0.0, 0.0, intended, a, b, ci_free)
    return X


@njit(cache=True)
def on_grid(t, dt):
    """True when every ``t[i]`` is within ``1e-9 dt`` of ``t[0] + i dt`` (as
    :class:`elltio.fitting.clipmodel.ClippedModel` decides it)."""
    worst = 0.0
    for i in range(t.shape[0]):
        d = abs(t[i] - (t[0] + dt * i))
        if d > worst or d != d:
            worst = d
    return worst <= 1e-9 * dt


@njit(cache=True)
def sine_columns(t, omega):
    """``[1, sin(omega t), cos(omega t)]`` as an ``(n, 3)`` array."""
    X = np.empty((t.shape[0], 3))
    sn, cs = block_sincos(t, 0.0, omega)
    for i in range(t.shape[0]):
        X[i, 0], X[i, 1], X[i, 2] = 1.0, sn[i], cs[i]
    return X


@njit(cache=True)
def candidate_fits(t, q, omega, shifts, seen, intended, a, b, has_hi, hi, has_lo, lo, iters, settled, hold_min):
    """Clipped linear fits (:func:`elltio.fitting.lsq_kernels.clipped_lsq`, levels as given)
    at the candidate t_shifts ``shifts``, each from the samples that the settled sine
    ``settled = (offset, a, b)`` of ``offset + a sin(omega t) + b cos(omega t)`` leaves free.

    The candidates differ by whole periods, so they share one sine, that of the last
    (``sin(omega (t + ts_k)) = sin(omega (t + ts_last))`` to rounding; zero where the
    model time is clamped at 0). Only the candidates whose ramp is ``seen`` and the
    last are fitted: the others are the last one again.

    Returns
    -------
    (betas, sse)
        ``betas[k, :p]`` the coefficients of candidate ``k`` (``p = 3`` where ``seen[k]``,
        the ramp's Ci column included, else 2; the rest NaN) and its sum of squares
        (infinite for the candidates not fitted).
    """
    nc, n = shifts.shape[0], t.shape[0]
    betas = np.full((nc, 3), np.nan)
    sse = np.full(nc, np.inf)
    ts_last = shifts[nc - 1]
    sn = block_sincos(t, ts_last, omega)[0]  # used only where t + ts > 0
    s0, c0 = block_sincos(t, 0.0, omega)
    free0 = np.empty(n, dtype=np.bool_)
    for i in range(n):
        m = settled[0] + settled[1] * s0[i] + settled[2] * c0[i]
        free0[i] = not ((has_hi and not m < hi) or (has_lo and not m > lo))
    for k in range(nc):
        if not (seen[k] or k == nc - 1):
            continue
        X = np.empty((n, 3 if seen[k] else 2))
        for i in range(n):
            tau = t[i] + shifts[k]
            if tau > 0.0:
                _fill_row(X, i, tau, sn[i], intended, a, b, seen[k])
            else:
                _fill_row(X, i, 0.0, 0.0, intended, a, b, seen[k])
        beta, _, cost, _, _, _ = clipped_lsq(X, q, has_hi, hi, has_lo, lo, iters, free0.copy(), hold_min)
        betas[k, : beta.shape[0]] = beta
        sse[k] = cost
    return betas, sse


@njit(cache=True)
def gauss_newton(t, q, p0, idx, has_hi, has_lo, paper, uniform, dt, a, b, cut1, cut2, max_iter, step_tol, cost_tol):
    """:meth:`elltio.fitting.clipmodel.ClippedModel.gauss_newton` as one compiled loop (same
    steps, same tests, same arithmetic), for the start's many short fits on small windows.

    ``p0`` is the parameter vector of :mod:`elltio.fitting.kernels`, ``idx`` the varying
    entries. Returns ``(p, converged, sse)``, the SSE at ``p`` (from the pass that gave ``p``).
    """
    H7, g7 = np.empty((7, 7)), np.empty(7)
    Ht, gt = np.empty((7, 7)), np.empty(7)
    p = p0.copy()
    cost = normal_equations(t, q, p, has_hi, has_lo, paper, uniform, dt, a, b, cut1, cut2, H7, g7)
    dof = max(t.shape[0] - idx.shape[0], 1)
    lam = 1e-4
    converged = False
    for _ in range(max_iter):
        s2 = cost / dof
        done = False
        while True:
            step, ok, small, small10 = damped_step(H7, g7, idx, lam, s2, step_tol)
            if not ok or small:
                converged, done = ok, True
                break
            trial = p.copy()
            for k in range(idx.shape[0]):
                trial[idx[k]] = p[idx[k]] + step[k]
            ct = normal_equations(t, q, trial, has_hi, has_lo, paper, uniform, dt, a, b, cut1, cut2, Ht, gt)
            if ct < cost:
                break
            lam *= 10.0
            if lam > 1e10:
                converged, done = small10, True
                break
        if done:
            break
        gain = cost - ct
        p, cost, lam = trial, ct, max(lam * 0.1, 1e-12)
        H7, Ht = Ht, H7
        g7, gt = gt, g7
        if gain < cost_tol * cost / dof and small10:
            converged = True
            break
    return p, converged, cost


@njit(cache=True)
def free_normal(t, omega, ts, intended, a, b, beta, has_hi, hi, has_lo, lo):
    """``X_f^T X_f`` of the three ramp columns (:func:`ramp_columns` with Ci free) over the
    samples that ``clip(X beta)`` leaves free (unclipped model strictly inside the levels)."""
    M = np.zeros((3, 3))
    row = np.empty((1, 3))
    sn = block_sincos(t, ts, omega)[0]
    for i in range(t.shape[0]):
        tau = t[i] + ts
        if tau > 0.0:
            _fill_row(row, 0, tau, sn[i], intended, a, b, True)
        else:
            _fill_row(row, 0, 0.0, 0.0, intended, a, b, True)
        x0, x1, x2 = row[0, 0], row[0, 1], row[0, 2]
        v = ((0.0 + x0 * beta[0]) + x1 * beta[1]) + x2 * beta[2]
        if (has_hi and not v < hi) or (has_lo and not v > lo):
            continue
        M[0, 0] += x0 * x0
        M[0, 1] += x0 * x1
        M[0, 2] += x0 * x2
        M[1, 1] += x1 * x1
        M[1, 2] += x1 * x2
        M[2, 2] += x2 * x2
    M[1, 0], M[2, 0], M[2, 1] = M[0, 1], M[0, 2], M[1, 2]
    return M


@njit(cache=True)
def hold_screen(m, q, high):
    """The model's top (``high``) or bottom 15 %: ``(span, count, mean residual, median of q)``
    there, the residual ``q - m`` with its sign flipped for the bottom."""
    mx, mn = -np.inf, np.inf
    for v in m:
        mx = max(mx, v)
        mn = min(mn, v)
    span = mx - mn
    thr = mx - 0.15 * span if high else mn + 0.15 * span
    cnt = 0
    acc = 0.0
    band = np.empty(m.shape[0])
    for i in range(m.shape[0]):
        if (high and m[i] >= thr) or (not high and m[i] <= thr):
            band[cnt] = q[i]
            cnt += 1
            acc += q[i] - m[i]
    mean = acc / cnt if cnt > 0 else np.nan
    median = np.median(band[:cnt]) if cnt > 0 else np.nan
    return span, cnt, mean if high else -mean, median
