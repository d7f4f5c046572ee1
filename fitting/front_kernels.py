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

from elltio.fitting.lsq_kernels import clipped_lsq


@njit(cache=True)
def max_step_deviation(t):
    """``max |diff(t) - mean step|`` (the mean step from the end points), in one pass."""
    n = t.shape[0]
    mean = (t[n - 1] - t[0]) / (n - 1)
    worst = 0.0
    for i in range(1, n):
        d = abs((t[i] - t[i - 1]) - mean)
        if d > worst or d != d:
            worst = d
    return worst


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
    j = 0
    for i in range(m):
        g = grid[i]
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


@njit(cache=True)
def smoothed_ptp(q, size):
    """Peak-to-peak of the running mean of ``size`` samples (edges repeated): the sums of
    ``scipy.ndimage.uniform_filter1d(q, size, mode="nearest")``, its output never stored."""
    n = q.shape[0]
    if n == 0:
        return 0.0
    before = size // 2
    after = size - before - 1

    def at(i):
        return q[min(max(i, 0), n - 1)]

    tmp = 0.0
    for k in range(-before, after + 1):
        tmp += at(k)
    tmp /= size
    hi = lo = tmp
    for i in range(1, n):
        tmp += (at(i + after) - at(i - before - 1)) / size
        if tmp != tmp:
            return np.nan  # as np.ptp of a filtered signal with a NaN
        hi = max(hi, tmp)
        lo = min(lo, tmp)
    return hi - lo if tmp == tmp else np.nan


@njit(cache=True)
def ramp_columns(t, omega, ts, intended, a, b, ci_free):
    """The linear columns of the model at fixed omega and t_shift (see :func:`elltio.fitting.start._columns`).

    Intended form ``[1 - e1, e1, sine]`` (``[1, sine]`` with Ci fixed), paper form
    ``[1 - e1, 1, sine]`` (``[1 - e1, sine]``), ``sine = (1 - e2) sin(omega tau)``,
    ``tau = max(t + ts, 0)``.
    """
    n = t.shape[0]
    p = 3 if ci_free else 2
    X = np.empty((n, p))
    for i in range(n):
        tau = max(t[i] + ts, 0.0)
        e1 = math.exp(-a * tau**2)
        sine = (1.0 - math.exp(-b * tau**3)) * math.sin(omega * tau)
        if intended:
            if ci_free:
                X[i, 0], X[i, 1], X[i, 2] = 1.0 - e1, e1, sine
            else:
                X[i, 0], X[i, 1] = 1.0, sine
        elif ci_free:
            X[i, 0], X[i, 1], X[i, 2] = 1.0 - e1, 1.0, sine
        else:
            X[i, 0], X[i, 1] = 1.0 - e1, sine
    return X


@njit(cache=True)
def candidate_fits(t, q, omega, shifts, seen, intended, a, b, has_hi, hi, has_lo, lo, iters, free0, hold_min):
    """Clipped linear fits (:func:`elltio.fitting.lsq_kernels.clipped_lsq`, levels as given,
    ``free0`` the first guess of the free samples) at each candidate t_shift.

    Returns
    -------
    (betas, sse)
        ``betas[k, :p]`` the coefficients of candidate ``k`` (``p = 3`` where ``seen[k]``,
        the ramp's Ci column included, else 2; the rest NaN) and its sum of squares.
    """
    nc = shifts.shape[0]
    betas = np.full((nc, 3), np.nan)
    sse = np.empty(nc)
    for k in range(nc):
        X = ramp_columns(t, omega, shifts[k], intended, a, b, seen[k])
        beta, _, cost, _, _, _ = clipped_lsq(X, q, has_hi, hi, has_lo, lo, iters, free0.copy(), hold_min)
        betas[k, : beta.shape[0]] = beta
        sse[k] = cost
    return betas, sse
