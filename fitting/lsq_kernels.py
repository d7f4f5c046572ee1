"""numba kernels of the fit's small stages: input checks, the omega search, clipped linear fits.

Companions of :mod:`elltio.fitting.kernels` (the clipped model's passes over the
samples), split off to keep each module short. All compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.fitting.kernels import _FM, TRIG_BLOCK, _block_trig, _solve_small, _tables


@njit(cache=True, inline="always")
def _clean_step(t, q, i, lo, hi, d2):
    ti, qi = t[i], q[i]
    e = qi - 2.0 * q[i - 1] + q[i - 2]
    return (ti - ti) + (qi - qi), ti > t[i - 1], min(lo, qi), max(hi, qi), d2 + e * e


@njit(cache=True)
def _clean_stats(t, q):
    """``(clean, q_min, q_max, sum_d2)``: ``clean`` when every value is finite and t increases.
    Four independent chains (samples by index mod 4), so that the pass is not latency bound."""
    n = t.shape[0]
    bad = (t[0] - t[0]) + (q[0] - q[0]) + (t[1] - t[1]) + (q[1] - q[1])  # x - x: 0 if finite, else NaN
    inc = t[1] > t[0]
    lo0 = lo1 = lo2 = lo3 = min(q[0], q[1])
    hi0 = hi1 = hi2 = hi3 = max(q[0], q[1])
    d0 = d1 = d2 = d3 = 0.0
    b0 = b1 = b2 = b3 = 0.0
    i = 2
    while i + 3 < n:
        f, ok0, lo0, hi0, d0 = _clean_step(t, q, i, lo0, hi0, d0)
        b0 += f
        f, ok1, lo1, hi1, d1 = _clean_step(t, q, i + 1, lo1, hi1, d1)
        b1 += f
        f, ok2, lo2, hi2, d2 = _clean_step(t, q, i + 2, lo2, hi2, d2)
        b2 += f
        f, ok3, lo3, hi3, d3 = _clean_step(t, q, i + 3, lo3, hi3, d3)
        b3 += f
        inc &= ok0 & ok1 & ok2 & ok3
        i += 4
    while i < n:
        f, ok0, lo0, hi0, d0 = _clean_step(t, q, i, lo0, hi0, d0)
        b0 += f
        inc &= ok0
        i += 1
    bad += (b0 + b1) + (b2 + b3)
    return bad == 0.0 and inc, min(min(lo0, lo1), min(lo2, lo3)), max(max(hi0, hi1), max(hi2, hi3)), \
        (d0 + d1) + (d2 + d3)


@njit(cache=True)
def check_stats(t, q):
    """One pass of the input checks (a fast pass when the samples are clean).

    Returns
    -------
    (n_bad_t, first_bad_t, n_bad_q, first_bad_q, first_not_increasing, q_min, q_max, sum_d2)
        counts and first indices of non-finite values (-1 when none), the first
        ``i`` with ``not t[i] > t[i - 1]`` (-1 when none), the range of q and the
        sum of squared second differences of q.
    """
    n = t.shape[0]
    if n >= 2:
        clean, qmin, qmax, d2 = _clean_stats(t, q)
        if clean:
            return 0, -1, 0, -1, -1, qmin, qmax, d2
    nbt = nbq = 0
    fbt = fbq = fni = -1
    qmin, qmax = np.inf, -np.inf
    d2 = 0.0
    for i in range(n):
        ti, qi = t[i], q[i]
        if not math.isfinite(ti):
            nbt += 1
            if fbt < 0:
                fbt = i
        if not math.isfinite(qi):
            nbq += 1
            if fbq < 0:
                fbq = i
        if i > 0 and fni < 0 and not ti > t[i - 1]:
            fni = i
        qmin = min(qmin, qi)
        qmax = max(qmax, qi)
        if i > 1:
            e = qi - 2.0 * q[i - 1] + q[i - 2]
            d2 += e * e
    return nbt, fbt, nbq, fbq, fni, qmin, qmax, d2


@njit(cache=True, fastmath=_FM)
def vp_cost(td, qd, ramp, omegas, uniform):
    """Residual sum of squares of ``[1, ramp, sin, cos]`` least squares at each omega.

    The 4 x 4 normal equations (regularised by ``1e-12`` of their mean diagonal,
    a guard against a singular grid point) are accumulated in one pass per omega.
    """
    n = td.shape[0]
    out = np.empty(omegas.shape[0])
    sum_r = sum_rr = sum_q = sum_rq = sum_qq = 0.0
    for i in range(n):
        sum_r += ramp[i]
        sum_rr += ramp[i] * ramp[i]
        sum_q += qd[i]
        sum_rq += ramp[i] * qd[i]
        sum_qq += qd[i] * qd[i]
    dt = (td[n - 1] - td[0]) / (n - 1) if n > 1 else 0.0
    M = np.empty((4, 4))
    y = np.empty(4)
    sn, cs = np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK)
    for gi in range(omegas.shape[0]):
        w = omegas[gi]
        cb, sb = _tables(w, dt)
        ss = s1 = c1 = sr = cr = sq = cq = sc = 0.0
        for b0 in range(0, n, TRIG_BLOCK):
            kmax = min(TRIG_BLOCK, n - b0)
            _block_trig(td, b0, kmax, 0.0, w, uniform, cb, sb, sn, cs)
            for k in range(kmax):
                i = b0 + k
                s, c = sn[k], cs[k]
                s1 += s
                c1 += c
                ss += s * s
                sc += s * c
                sr += s * ramp[i]
                cr += c * ramp[i]
                sq += s * qd[i]
                cq += c * qd[i]
        M[0, 0], M[0, 1], M[0, 2], M[0, 3] = n, sum_r, s1, c1
        M[1, 1], M[1, 2], M[1, 3] = sum_rr, sr, cr
        M[2, 2], M[2, 3], M[3, 3] = ss, sc, n - ss
        for j in range(4):
            for k in range(j):
                M[j, k] = M[k, j]
        reg = 1e-12 * (M[0, 0] + M[1, 1] + M[2, 2] + M[3, 3]) / 4.0
        for j in range(4):
            M[j, j] += reg
        y[0], y[1], y[2], y[3] = sum_q, sum_rq, sq, cq
        beta, ok = _solve_small(M, y)
        if ok:
            out[gi] = sum_qq - (beta[0] * y[0] + beta[1] * y[1] + beta[2] * y[2] + beta[3] * y[3])
        else:
            out[gi] = np.inf
    return out


@njit(cache=True, inline="always")
def _row_dot(X, i, beta, p):
    """``sum_j X[i, j] beta[j]`` from 0.0 in column order (unrolled for 2 and 3 columns)."""
    if p == 3:
        return ((0.0 + X[i, 0] * beta[0]) + X[i, 1] * beta[1]) + X[i, 2] * beta[2]
    if p == 2:
        return (0.0 + X[i, 0] * beta[0]) + X[i, 1] * beta[1]
    v = 0.0
    for j in range(p):
        v += X[i, j] * beta[j]
    return v


@njit(cache=True, inline="always")
def _add_row3(X, q, i, s, p):
    """Row ``i`` of two or three columns (``p``) added to the sums
    ``s = (m00, m01, m02, m11, m12, m22, y0, y1, y2)`` (a third column of zeros when ``p == 2``)."""
    x0, x1, qi = X[i, 0], X[i, 1], q[i]
    x2 = X[i, 2] if p == 3 else 0.0
    return (s[0] + x0 * x0, s[1] + x0 * x1, s[2] + x0 * x2, s[3] + x1 * x1, s[4] + x1 * x2, s[5] + x2 * x2,
            s[6] + x0 * qi, s[7] + x1 * qi, s[8] + x2 * qi)


@njit(cache=True, inline="always")
def _unpack3(s, M, y, p):
    """The ``p x p`` normal equations (``p`` = 2 or 3) from the sums of :func:`_add_row3`."""
    M[0, 0], M[0, 1], M[1, 0], M[1, 1] = s[0], s[1], s[1], s[3]
    y[0], y[1] = s[6], s[7]
    if p == 3:
        M[0, 2], M[1, 2], M[2, 2], M[2, 0], M[2, 1] = s[2], s[4], s[5], s[2], s[4]
        y[2] = s[8]


@njit(cache=True)
def _normal3(X, q, free):
    """The normal equations of two or three columns on the rows ``free`` (scalar accumulators)."""
    p = X.shape[1]
    s = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    nf = 0
    for i in range(X.shape[0]):
        if free[i]:
            nf += 1
            s = _add_row3(X, q, i, s, p)
    M, y = np.empty((p, p)), np.empty(p)
    _unpack3(s, M, y, p)
    return M, y, nf


@njit(cache=True)
def _lsq_rows(X, q, free):
    """Least squares of ``X beta = q`` on the rows ``free`` (normal equations; lstsq if singular)."""
    p = X.shape[1]
    if p == 2 or p == 3:
        M, y, nf = _normal3(X, q, free)
        return _free_solution(X, q, free, M, y, nf)
    M = np.zeros((p, p))
    y = np.zeros(p)
    nf = 0
    for i in range(X.shape[0]):
        if free[i]:
            nf += 1
            _add_row(X, q, i, p, M, y)
    _mirror(M, p)
    return _free_solution(X, q, free, M, y, nf)


@njit(cache=True, inline="always")
def _add_row(X, q, i, p, M, y):
    """Row ``i``'s terms of the normal equations: ``M += x x^T`` (upper triangle), ``y += x q``."""
    for a in range(p):
        xa = X[i, a]
        y[a] += xa * q[i]
        for b in range(a, p):
            M[a, b] += xa * X[i, b]


@njit(cache=True, inline="always")
def _mirror(M, p):
    """The lower triangle from the upper one."""
    for a in range(p):
        for b in range(a):
            M[a, b] = M[b, a]


@njit(cache=True)
def _free_solution(X, q, free, M, y, nf):
    """The least squares on the rows ``free`` from their normal equations ``M``, ``y``
    (``nf`` rows); ``lstsq`` on those rows when the equations are singular or too few."""
    beta, ok = _solve_small(M, y)
    if ok and nf >= X.shape[1]:
        return beta
    rows = np.flatnonzero(free)
    return np.linalg.lstsq(X[rows], q[rows])[0]


@njit(cache=True)
def _clip_cost(X, q, beta, has_hi, hi, has_lo, lo, m):
    """``m = clip(X beta)`` (low wins) and its sum of squared residuals (as :func:`_clip_pass`)."""
    sse = 0.0
    p = X.shape[1]
    for i in range(X.shape[0]):
        v = _row_dot(X, i, beta, p)
        if has_hi and v > hi:
            v = hi
        if has_lo and v < lo:
            v = lo
        m[i] = v
        d = v - q[i]
        sse += d * d
    return sse


@njit(cache=True)
def _count(mask):
    k = 0
    for v in mask:
        k += 1 if v else 0
    return k


@njit(cache=True, inline="always")
def _clip_sample(X, q, i, beta, p, has_hi, hi, has_lo, lo, m, free, acc):
    """``m[i] = clip(X[i] beta)`` and ``free[i]``; ``acc = (sse, n_hi, sum_hi, n_lo, sum_lo)``
    updated with sample ``i``. Returns ``(acc, free[i])``."""
    raw = _row_dot(X, i, beta, p)
    h = has_hi and raw > hi
    lw = has_lo and raw < lo
    v = hi if h else raw
    if lw:
        v = lo
    m[i] = v
    free[i] = not (h or lw)
    d, qi = v - q[i], q[i]
    sse, nh, sh, nl, sl = acc
    return (sse + d * d, nh + int(h), sh + (qi if h else 0.0), nl + int(lw), sl + (qi if lw else 0.0)), free[i]


@njit(cache=True, inline="always")
def _clip_pass_small(X, q, beta, has_hi, hi, has_lo, lo, m, free, M, y, p):
    """:func:`_clip_pass` for ``p`` = 2 or 3 columns (scalar accumulators; ``p`` a constant
    where it is inlined, so that the loop is compiled for it)."""
    acc = (0.0, 0, 0.0, 0, 0.0)
    nf = 0
    s = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for i in range(X.shape[0]):
        acc, ok = _clip_sample(X, q, i, beta, p, has_hi, hi, has_lo, lo, m, free, acc)
        if ok:
            nf += 1
            s = _add_row3(X, q, i, s, p)
    _unpack3(s, M, y, p)
    return acc + (nf,)


@njit(cache=True)
def _clip_pass(X, q, beta, has_hi, hi, has_lo, lo, m, free, M, y):
    """One pass at ``beta``: ``m = clip(X beta)`` and its SSE, the free samples (``free``), the
    held counts and data sums, and the normal equations of the free rows (``M``, ``y``).

    Returns ``(sse, n_hi, sum_hi, n_lo, sum_lo, n_free)``. Every sum runs over the samples in
    order, as a pass of the model's cost and one of :func:`_lsq_rows` would.
    """
    p = X.shape[1]
    if p == 3:
        return _clip_pass_small(X, q, beta, has_hi, hi, has_lo, lo, m, free, M, y, 3)
    if p == 2:
        return _clip_pass_small(X, q, beta, has_hi, hi, has_lo, lo, m, free, M, y, 2)
    acc = (0.0, 0, 0.0, 0, 0.0)
    nf = 0
    M[:, :] = 0.0
    y[:] = 0.0
    for i in range(X.shape[0]):
        acc, ok = _clip_sample(X, q, i, beta, p, has_hi, hi, has_lo, lo, m, free, acc)
        if ok:
            nf += 1
            _add_row(X, q, i, p, M, y)
    _mirror(M, p)
    return acc + (nf,)


@njit(cache=True)
def clipped_lsq(X, q, has_hi, hi, has_lo, lo, iters, free, hold_min):
    """Least squares of the clipped linear model ``clip(X beta)`` (see :func:`elltio.fitting.start._solve`).

    Each accepted step's pass (:func:`_clip_pass`) also gives the next step's free samples,
    levels and normal equations, so that a full step costs one pass over the samples (a
    shortened one is first priced by :func:`_clip_cost`).

    Returns
    -------
    (beta, model, sse, hi, lo, n_held)
    """
    n, p = X.shape
    if _count(free) < p:  # levels that hold (nearly) every sample determine nothing:
        free[:] = True  # start from the unclipped fit instead
    beta = _lsq_rows(X, q, free)
    m, mt = np.empty(n), np.empty(n)
    cur, trial_free = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    M, y, Mt, yt = np.empty((p, p)), np.empty(p), np.empty((p, p)), np.empty(p)
    cost, nh, sh, nl, sl, nf = _clip_pass(X, q, beta, has_hi, hi, has_lo, lo, m, cur, M, y)
    prev = np.zeros(n, dtype=np.bool_)
    have_prev = False
    for _ in range(iters):
        if n - nh - nl < p:
            break  # the model would hold every sample: no step is defined, keep beta
        same = have_prev and np.array_equal(cur, prev)
        prev[:] = cur
        have_prev = True
        new_hi = sh / nh if nh >= hold_min else hi
        new_lo = sl / nl if nl >= hold_min else lo
        target = _free_solution(X, q, cur, M, y, nf)
        lam, accepted = 1.0, False
        while lam > 0.05:
            trial = beta + lam * (target - beta)
            if lam < 1.0:  # a shortened step is often refused: its cost alone first
                c = _clip_cost(X, q, trial, has_hi, new_hi, has_lo, new_lo, mt)
                if not c <= cost:
                    lam *= 0.5
                    continue
            c, th, tsh, tl, tsl, tf = _clip_pass(X, q, trial, has_hi, new_hi, has_lo, new_lo, mt, trial_free, Mt, yt)
            if c <= cost:
                beta, cost, hi, lo, accepted = trial, c, new_hi, new_lo, True
                nh, sh, nl, sl, nf = th, tsh, tl, tsl, tf
                m, mt = mt, m
                cur, trial_free = trial_free, cur
                M, Mt = Mt, M
                y, yt = yt, y
                break
            lam *= 0.5
        if not accepted or (lam == 1.0 and same):
            break
    free[:] = cur
    return beta, m, cost, hi, lo, nh + nl


@njit(cache=True)
def flattened_tstat(m, r, t, ts, tau_min, high):
    """t-statistic of the residuals regressed on the depth into the model's top (bottom) 5 %.

    Only samples with ``t + ts > tau_min`` count (all of them when fewer than
    10 do). Returns ``(slope / sqrt(1 / sxx), n_band)`` for unit noise variance
    (divide by the noise sigma), with the residual sign flipped for the bottom;
    ``(-inf, n_band)`` when the band holds fewer than 10 samples or no spread.
    """
    n = m.shape[0]
    cnt = 0
    for i in range(n):
        if t[i] + ts > tau_min:
            cnt += 1
    every = cnt < 10
    mx, mn = -np.inf, np.inf
    for i in range(n):
        if every or t[i] + ts > tau_min:
            mx = max(mx, m[i])
            mn = min(mn, m[i])
    span = mx - mn
    ref = mx - 0.05 * span if high else mn + 0.05 * span
    sign = 1.0 if high else -1.0
    nb = 0
    sx = sxx = sr = sxr = 0.0
    for i in range(n):
        if not (every or t[i] + ts > tau_min):
            continue
        x = m[i] - ref if high else ref - m[i]
        if x > 0.0:
            rb = r[i] * sign
            nb += 1
            sx += x
            sxx += x * x
            sr += rb
            sxr += x * rb
    if nb < 10:
        return -np.inf, nb
    cxx = sxx - sx * sx / nb
    if cxx <= 0.0:
        return -np.inf, nb
    slope = (sxr - sx * sr / nb) / cxx
    return slope * math.sqrt(cxx), nb
