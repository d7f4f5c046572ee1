"""numba kernels of the cycle analysis (:mod:`elltio.fitting.cycles`): one pass each.

- :func:`second_difference_moments`: the noise floor's second differences and the
  signal's variance, with the spread of the time steps (to tell whether there are gaps);
- :func:`running_mid`: the running middle of the range, one pass;
- :func:`time_steps`: the time each sample covers, and the median step;
- :func:`upward_crossings`: the hysteresis crossings, one scan of the samples;
- :func:`measure_cycles`: every cycle's range and holds from its samples.

Each computes what the numpy form in :mod:`elltio.fitting.cycles` documents, with the
same formulas; only the order of the additions differs (rounding). Compiled with
``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath={"reassoc", "contract"})
def second_difference_moments(t, q):
    """``(std of q[i+2] - 2 q[i+1] + q[i], variance of q, smallest step, largest step)``.

    Two passes (the sums, then the squared deviations from the means), as numpy's std.
    """
    n = q.size
    dmin, dmax = np.inf, -np.inf
    for i in range(n - 1):
        d = t[i + 1] - t[i]
        dmin = min(dmin, d)
        dmax = max(dmax, d)
    m = n - 2
    s, qs = 0.0, q[0] + q[1]
    for i in range(m):
        s += q[i + 2] - 2 * q[i + 1] + q[i]
        qs += q[i + 2]
    mean, qmean = s / m, qs / n
    ss, qv = 0.0, (q[0] - qmean) ** 2 + (q[1] - qmean) ** 2
    for i in range(m):
        e = q[i + 2] - 2 * q[i + 1] + q[i] - mean
        ss += e * e
        qv += (q[i + 2] - qmean) ** 2
    return math.sqrt(ss / m), qv / n, dmin, dmax


@njit(cache=True)
def running_mid(q, size):
    """``(max + min) / 2`` of ``q`` over a window of ``size`` samples around each one.

    The window of sample i is ``i - size // 2 .. i - size // 2 + size - 1``, the ends
    padded with the end values: what ``scipy.ndimage.maximum_filter1d`` (``mode="nearest"``)
    and its minimum give. Van Herk / Gil-Werman: running extremes from the start and
    from the end of blocks of ``size`` samples, two of which make any window's.
    """
    n = q.size
    left = size // 2
    total = n + size - 1
    x = np.empty(total)
    for k in range(total):
        x[k] = q[min(max(k - left, 0), n - 1)]
    fmax, fmin = np.empty(total), np.empty(total)  # from each block's start
    bmax, bmin = np.empty(total), np.empty(total)  # to each block's end
    for k in range(total):
        if k % size == 0:
            fmax[k] = fmin[k] = x[k]
        else:
            fmax[k] = max(fmax[k - 1], x[k])
            fmin[k] = min(fmin[k - 1], x[k])
    for k in range(total - 1, -1, -1):
        if k == total - 1 or (k + 1) % size == 0:
            bmax[k] = bmin[k] = x[k]
        else:
            bmax[k] = max(bmax[k + 1], x[k])
            bmin[k] = min(bmin[k + 1], x[k])
    out = np.empty(n)
    for i in range(n):  # the window x[i .. i + size - 1]
        e = i + size - 1
        out[i] = 0.5 * (max(bmax[i], fmax[e]) + min(bmin[i], fmin[e]))
    return out


@njit(cache=True)
def time_steps(t):
    """The time each sample covers (its step to the next; gaps cut to 1.5 median steps) and the median step.

    The last sample covers the step before it. Without a second sample: its step 0, median 1 s.
    """
    n = t.size
    steps = np.zeros(n)
    if n < 2:
        return steps, 1.0
    dt = np.empty(n - 1)
    for i in range(n - 1):
        dt[i] = t[i + 1] - t[i]
        steps[i] = dt[i]
    steps[n - 1] = dt[n - 2]
    med = np.median(dt)
    if dt.max() > 1.5 * dt.min() and med > 0:  # gaps do not count as holding
        for i in range(n):
            steps[i] = min(steps[i], 1.5 * med)
    return steps, med


@njit(cache=True)
def upward_crossings(t, x, h):
    """Times where ``x`` rises through 0, having been below ``-h`` and reaching ``+h``.

    From the first sample below ``-h``: the crossing is interpolated between the last
    sample at or below 0 and the next before the signal passes ``+h``; then the scan
    waits for the signal to fall below ``-h`` again.
    """
    n = x.size
    out = []
    i = 0
    while i < n and not x[i] < -h:
        i += 1
    while i < n:
        k = i  # armed: the last sample at or below 0 so far
        j = i
        while j < n and not x[j] > h:
            if x[j] <= 0:
                k = j
            j += 1
        if j >= n:
            break
        x0, x1 = x[k], x[k + 1]
        frac = x0 / (x0 - x1) if x1 != x0 else 0.0
        out.append(t[k] + frac * (t[k + 1] - t[k]))
        while j < n and not x[j] < -h:
            j += 1
        i = j
    return np.array(out, dtype=np.float64)


@njit(cache=True)
def _dwell(steps, ss, level, above):
    total = 0.0
    for i in range(ss.size):
        if (ss[i] >= level) if above else (ss[i] <= level):
            total += steps[i]
    return total


@njit(cache=True)
def measure_cycles(steps, smooth, bounds, crossings, sat_low, has_low, sat_high, has_high, tol):
    """Per cycle (columns): lowest and highest smoothed angle, hold low, hold high (s).

    Cycle ``c`` has the samples ``bounds[c] .. bounds[c + 1] - 1``; see
    :func:`elltio.fitting.cycles.analyse_cycles` for the holds.
    """
    nc = crossings.size - 1
    out = np.empty((nc, 4))
    for c in range(nc):
        tt = steps[bounds[c]:bounds[c + 1]]
        ss = smooth[bounds[c]:bounds[c + 1]]
        lo, hi = ss.min(), ss.max()
        amp = 0.5 * (hi - lo)
        period = crossings[c + 1] - crossings[c]
        omega = 2 * math.pi / period
        turn = 2 * math.sqrt(2 * tol / amp) / omega if amp > tol else period
        if has_high:
            hold_high = _dwell(tt, ss, sat_high - tol, True)
        else:
            hold_high = max(0.0, _dwell(tt, ss, hi - tol, True) - turn)
        if has_low:
            hold_low = _dwell(tt, ss, sat_low + tol, False)
        else:
            hold_low = max(0.0, _dwell(tt, ss, lo + tol, False) - turn)
        out[c, 0], out[c, 1], out[c, 2], out[c, 3] = lo, hi, hold_low, hold_high
    return out
