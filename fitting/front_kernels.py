"""numba kernels of the fit's front end: the spectral start, the fundamental check, the start values.

Each replaces a chain of small numpy operations (one temporary array each) by
one pass over the samples; the arithmetic is that of the numpy code it replaces
(same formulas, same order where it matters), so results agree to rounding.
Companions of :mod:`elltio.fitting.lsq_kernels`; all compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.fitting.kernels import damped_step, normal_equations
from elltio.fitting.lsq_kernels import clipped_lsq, vp_cost


@njit(cache=True)
def max_step_deviation(t):
    """``max |diff(t) - mean step|`` (the mean step from the end points), in one pass."""
    n = t.shape[0]
    mean = (t[n - 1] - t[0]) / (n - 1)
    worst = 0.0
    total = 0.0  # NaN when a step is
    for i in range(1, n):
        d = abs((t[i] - t[i - 1]) - mean)
        worst = max(worst, d)
        total += d
    return worst if total == total else np.nan


@njit(cache=True)
def block_mean(q, stride, m):
    """Means of the ``m`` consecutive blocks of ``stride`` samples (a low-pass anti-alias)."""
    out = np.empty(m)
    for j in range(m):
        s = 0.0
        for k in range(j * stride, (j + 1) * stride):
            s += q[k]
        out[j] = s / stride
    return out


@njit(cache=True)
def interp_detrend(grid, t, q):
    """``np.interp(grid, t, q)`` (increasing ``grid`` inside ``[t[0], t[-1]]``), minus its
    least-squares straight line over ``grid - grid[0]``."""
    n, m = t.shape[0], grid.shape[0]
    x = np.empty(m)
    step = (t[n - 1] - t[0]) / (n - 1)
    for i in range(m):
        g = grid[i]
        # the interval t[j] <= g < t[j + 1] (j in 0 .. n - 2), guessed for an even grid, then walked to
        j = min(max(int((g - t[0]) / step), 0), n - 2) if step > 0.0 else 0
        while j > 0 and t[j] > g:
            j -= 1
        while j < n - 2 and t[j + 1] <= g:
            j += 1
        if g >= t[n - 1]:
            x[i] = q[n - 1]
        elif g == t[j]:
            x[i] = q[j]
        else:
            slope = (q[j + 1] - q[j]) / (t[j + 1] - t[j])
            x[i] = slope * (g - t[j]) + q[j]
    sg = sx = 0.0
    for i in range(m):
        sg += grid[i] - grid[0]
        sx += x[i]
    gm, xm = sg / m, sx / m
    sgg = sgx = 0.0
    for i in range(m):
        d = grid[i] - grid[0] - gm
        sgg += d * d
        sgx += d * (x[i] - xm)
    slope = sgx / sgg if sgg > 0.0 else 0.0
    for i in range(m):
        x[i] -= xm + slope * (grid[i] - grid[0] - gm)
    return x


@njit(cache=True, inline="always")
def _clamped(q, i):
    return q[min(max(i, 0), q.shape[0] - 1)]


@njit(cache=True, inline="always")
def _window_mean(q, i, before, after, size):
    tmp = 0.0
    for k in range(i - before, i + after + 1):
        tmp += _clamped(q, k)
    return tmp / size


@njit(cache=True, inline="always")
def _slide(q, i, before, after, size, tmp):
    return tmp + (_clamped(q, i + after) - _clamped(q, i - before - 1)) / size


@njit(cache=True)
def overlap_normalise(raw, x):
    """``raw[k] / sqrt(max(head_k tail_k, 1e-300))`` for lags ``k = 0 .. n // 2``, with
    ``head_k = sum x[:n - k]^2`` and ``tail_k = sum x[k:]^2`` from one running sum
    (the sums of ``np.cumsum(x * x)``)."""
    n = x.shape[0]
    e = np.empty(n + 1)
    e[0] = 0.0
    acc = 0.0
    for i in range(n):
        acc += x[i] * x[i]
        e[i + 1] = acc
    out = np.empty(n // 2 + 1)
    for k in range(n // 2 + 1):
        out[k] = raw[k] / math.sqrt(max(e[n - k] * (e[n] - e[k]), 1e-300))
    return out


@njit(cache=True)
def smoothed_ptp(q, size):
    """Peak-to-peak of the running mean of ``size`` samples (edges repeated), as
    ``np.ptp(scipy.ndimage.uniform_filter1d(q, size, mode="nearest"))`` (same window,
    same running sum) without storing the filtered signal. The signal is cut in four
    quarters whose sums run side by side (each starts from its own window sum), so the
    pass is not bound by one chain of additions. NaN when q holds one.
    """
    n = q.shape[0]
    if n == 0:
        return 0.0
    before = size // 2
    after = size - before - 1
    quarter = n // 4
    if quarter < 2 * size:
        starts = np.array([0, n, n, n])
    else:
        starts = np.array([0, quarter, 2 * quarter, 3 * quarter])
    t0 = _window_mean(q, starts[0], before, after, size)
    t1 = _window_mean(q, min(starts[1], n - 1), before, after, size)
    t2 = _window_mean(q, min(starts[2], n - 1), before, after, size)
    t3 = _window_mean(q, min(starts[3], n - 1), before, after, size)
    hi = lo = t0
    if starts[1] < n:
        hi, lo = max(max(hi, t1), max(t2, t3)), min(min(lo, t1), min(t2, t3))
    nan = t0 != t0 or t1 != t1 or t2 != t2 or t3 != t3
    length = quarter if starts[1] < n else n
    for k in range(1, length):
        t0 = _slide(q, k, before, after, size, t0)
        hi, lo = max(hi, t0), min(lo, t0)
        if starts[1] < n:
            t1 = _slide(q, starts[1] + k, before, after, size, t1)
            t2 = _slide(q, starts[2] + k, before, after, size, t2)
            t3 = _slide(q, starts[3] + k, before, after, size, t3)
            hi, lo = max(hi, max(t1, max(t2, t3))), min(lo, min(t1, min(t2, t3)))
        nan = nan or t0 != t0 or t1 != t1 or t2 != t2 or t3 != t3
    for i in range(starts[3] + length, n):  # the last quarter's remainder
        t3 = _slide(q, i, before, after, size, t3)
        hi, lo = max(hi, t3), min(lo, t3)
        nan = nan or t3 != t3
    return np.nan if nan else hi - lo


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
def ramp_columns(t, omega, ts, intended, a, b, ci_free):
    """The linear columns of the model at fixed omega and t_shift (see :func:`elltio.fitting.start._columns`).

    Intended form ``[1 - e1, e1, sine]`` (``[1, sine]`` with Ci fixed), paper form
    ``[1 - e1, 1, sine]`` (``[1 - e1, sine]``), ``sine = (1 - e2) sin(omega tau)``,
    ``tau = max(t + ts, 0)``.
    """
    n = t.shape[0]
    X = np.empty((n, 3 if ci_free else 2))
    for i in range(n):
        tau = max(t[i] + ts, 0.0)
        _fill_row(X, i, tau, math.sin(omega * tau), intended, a, b, ci_free)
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
    for i in range(t.shape[0]):
        X[i, 0], X[i, 1], X[i, 2] = 1.0, math.sin(omega * t[i]), math.cos(omega * t[i])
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
    sn = np.empty(n)
    free0 = np.empty(n, dtype=np.bool_)
    for i in range(n):
        sn[i] = math.sin(omega * max(t[i] + ts_last, 0.0))
        m = settled[0] + settled[1] * math.sin(omega * t[i]) + settled[2] * math.cos(omega * t[i])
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
    for i in range(t.shape[0]):
        tau = max(t[i] + ts, 0.0)
        _fill_row(row, 0, tau, math.sin(omega * tau), intended, a, b, True)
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
    """The model's top (``high``) or bottom 15 %: ``(span, threshold, count, mean residual)``,
    the residual ``q - m`` with its sign flipped for the bottom."""
    mx, mn = -np.inf, np.inf
    for v in m:
        mx = max(mx, v)
        mn = min(mn, v)
    span = mx - mn
    thr = mx - 0.15 * span if high else mn + 0.15 * span
    cnt = 0
    acc = 0.0
    for i in range(m.shape[0]):
        if (high and m[i] >= thr) or (not high and m[i] <= thr):
            cnt += 1
            acc += q[i] - m[i]
    mean = acc / cnt if cnt > 0 else np.nan
    return span, thr, cnt, mean if high else -mean


@njit(cache=True)
def _unit_sign(x):
    return -1.0 if x < 0.0 else 1.0  # np.sign(x) + (x == 0)


@njit(cache=True)
def vp_minimize(td, qd, ramp, uniform, x1, x2, xatol, maxfun=500):
    """The omega in ``[x1, x2]`` that minimises :func:`elltio.fitting.lsq_kernels.vp_cost`:
    scipy's bounded Brent search (``minimize_scalar(method="bounded")``, scipy 1.17)
    step for step, compiled with the cost so that no call crosses into Python."""
    w = np.empty(1)

    def f(x):
        w[0] = x
        return vp_cost(td, qd, ramp, w, uniform)[0]

    sqrt_eps = math.sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - math.sqrt(5.0))
    a, b = x1, x2
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = f(x)
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = True
        if abs(e) > tol1:  # parabolic fit
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r = e
            e = rat
            if abs(p) < abs(0.5 * q * r) and p > q * (a - xf) and p < q * (b - xf):
                rat = (p + 0.0) / q
                x = xf + rat
                if (x - a) < tol2 or (b - x) < tol2:
                    rat = tol1 * _unit_sign(xm - xf)
            else:
                golden = True
        if golden:
            e = a - xf if xf >= xm else b - xf
            rat = golden_mean * e
        x = xf + _unit_sign(rat) * max(abs(rat), tol1)
        fu = f(x)
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if fu <= fnfc or nfc == xf:
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif fu <= ffulc or fulc == xf or fulc == nfc:
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxfun:
            break
    return xf
