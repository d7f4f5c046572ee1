"""numba kernels of the cycle analysis (:mod:`elltio.fitting.cycles`): one pass each.

- :func:`second_difference_moments`: the noise floor's second differences and the
  signal's variance, with the spread of the time steps (to tell whether there are gaps);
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
