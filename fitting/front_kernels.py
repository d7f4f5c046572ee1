"""numba kernels of the fit's front end: the input passes, the spectral start, the fundamental check.

Each replaces a chain of small numpy operations (one temporary array each) by
one pass over the samples; the arithmetic is that of the numpy code it replaces
(same formulas, same order where it matters), so results agree to rounding.
Companions of :mod:`elltio.fitting.lsq_kernels` (the start values' kernels are in
:mod:`elltio.fitting.start_kernels`); all compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.fitting.lsq_kernels import vp_cost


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
def overlap_normalise(raw, x, max_lag):
    """``raw[k] / sqrt(max(head_k tail_k, 1e-300))`` for lags ``k = 0 .. max_lag``, with
    ``head_k = sum x[:n - k]^2`` and ``tail_k = sum x[k:]^2`` from one running sum
    (the sums of ``np.cumsum(x * x)``)."""
    n = x.shape[0]
    e = np.empty(n + 1)
    e[0] = 0.0
    acc = 0.0
    for i in range(n):
        acc += x[i] * x[i]
        e[i + 1] = acc
    out = np.empty(max_lag + 1)
    for k in range(max_lag + 1):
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
