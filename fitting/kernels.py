"""numba kernels of the fit: the clipped model, its cost, normal equations and Jacobian.

One pass over the samples each, nothing materialised that the caller does not
ask for. The model and its partial derivatives are those documented in
:mod:`elltio.fitting.clipmodel` (``tests/test_fit.py`` checks them against central
differences, ``tests/test_spectral.py`` against :func:`elltio.fitting.model.clipped`).

Each pass has two parts. The samples where a ramp is still alive (model time
below ``max(cut1, cut2)``, the first 45 s of a recording from the onset) get the
full formulas with their exponentials; on the rest the model is the settled
clipped sine, computed branch-free so that the compiler vectorises it.

Trigonometry on an even grid: by angle addition in blocks of :data:`TRIG_BLOCK`
samples, ``sin(p0 + k w dt) = sin p0 cos(k w dt) + cos p0 sin(k w dt)`` with one
direct sin/cos per block and a table of the ``k w dt`` (exact to rounding, no
error accumulates). On uneven samples a block that is evenly spaced (a decimated
stretch) is rotated from its first sample (``(s, c) <- (s cd + c sd, c cd - s sd)``,
error below 1e-13 over a block); other blocks get direct calls.

Parameter vector ``p`` (float64, length 7) in the order of
:data:`elltio.fitting.clipmodel.NAMES`: B, C, Ci, omega, t_shift, sat_high, sat_low;
``has_hi`` / ``has_lo`` say whether a level exists (its slot is ignored otherwise).
A sample is held high when the unclipped model exceeds ``sat_high``, low when
it is below ``sat_low`` (low wins the value if both, as in
:func:`elltio.fitting.model.clipped`). The kernels are compiled with ``cache=True``: the
first process compiles them once (seconds), later ones load them from disk.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TRIG_BLOCK = 128  # samples per direct sin/cos on an even grid
_FM = {"reassoc", "contract", "nsz", "arcp"}  # no NaN/inf assumptions


@njit(cache=True)
def _tables(w: float, dt: float):
    k = np.arange(TRIG_BLOCK) * (w * dt)
    return np.cos(k), np.sin(k)


@njit(cache=True)
def _split(t, ts, cut1, cut2):
    """First sample whose model time is past both ramps."""
    return np.searchsorted(t, max(cut1, cut2) - ts)


@njit(cache=True, inline="always")
def _block_trig(t, b0, kmax, ts, w, uniform, cb, sb, ss, cc):
    """sin and cos of ``w (t + ts)`` on samples ``b0 .. b0 + kmax - 1`` into ``ss``, ``cc``.

    Filled before the block's loop, so that the loop itself has no branch on
    the grid (which would keep the compiler from vectorising it).
    """
    if uniform:
        ph = w * (t[b0] + ts)
        S0, C0 = math.sin(ph), math.cos(ph)
        for k in range(kmax):
            ss[k] = S0 * cb[k] + C0 * sb[k]
            cc[k] = C0 * cb[k] - S0 * sb[k]
    else:  # uneven overall; a block that is evenly spaced is rotated from its first sample
        h = t[b0 + 1] - t[b0] if kmax > 1 else 0.0
        even = h > 0.0
        for k in range(2, kmax):
            if abs(t[b0 + k] - t[b0] - k * h) > 1e-9 * h:
                even = False
                break
        if even:
            ph = w * (t[b0] + ts)
            s, c = math.sin(ph), math.cos(ph)
            cd, sd = math.cos(w * h), math.sin(w * h)
            for k in range(kmax):
                ss[k], cc[k] = s, c
                s, c = s * cd + c * sd, c * cd - s * sd
        else:
            for k in range(kmax):
                ph = w * (t[b0 + k] + ts)
                ss[k] = math.sin(ph)
                cc[k] = math.cos(ph)


@njit(cache=True, inline="always")
def _ramp_sample(x, a, b, cut1, cut2, s, c):
    """(tau, e1, e2, s, c) of one sample of the ramp part."""
    if x <= 0.0:
        return 0.0, 1.0, 1.0, 0.0, 1.0
    e1 = math.exp(-a * x * x) if x < cut1 else 0.0
    e2 = math.exp(-b * x * x * x) if x < cut2 else 0.0
    return x, e1, e2, s, c


@njit(cache=True, inline="always")
def _ramp_columns(tau, e1, e2, s, c, B, C, Ci, A, w, a, b, paper):
    """d model / d (B, C, Ci, omega, t_shift) of a free sample with its ramps (module docstring)."""
    u2 = 1.0 - e2
    j0 = 1.0 - e1 + Ci if paper else 1.0 - e1
    j2 = B - 2.0 * Ci - 1.0 + e1 if paper else e1
    j4 = 2.0 * a * tau * e1 * A + C * (3.0 * b * tau * tau * e2 * s + u2 * w * c)
    return j0, u2 * s, j2, C * u2 * tau * c, j4


@njit(cache=True, fastmath=_FM)
def _unpack(p, has_hi, has_lo, paper):
    """``B, C, Ci, w, t_shift, hi, lo, A, offset`` from the parameter vector (absent levels infinite)."""
    B, C, Ci = p[0], p[1], p[2]
    hi = p[5] if has_hi else np.inf
    lo = p[6] if has_lo else -np.inf
    A = B - Ci
    return B, C, Ci, p[3], p[4], hi, lo, A, (A * (1.0 + Ci) if paper else B)


@njit(cache=True, fastmath=_FM)
def evaluate(t, q, p, has_hi, has_lo, paper, uniform, dt, a, b, cut1, cut2, raw, mc, r):
    """Fill ``raw`` (unclipped model), ``mc`` (clipped model) and ``r = mc - q``; return the SSE."""
    B, C, Ci, w, ts, hi, lo, A, off = _unpack(p, has_hi, has_lo, paper)
    cb, sb = _tables(w, dt)
    ss, cc = np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK)
    n = t.shape[0]
    i1 = _split(t, ts, cut1, cut2)
    sse = 0.0
    for b0 in range(0, n, TRIG_BLOCK):
        kmax = min(TRIG_BLOCK, n - b0)
        _block_trig(t, b0, kmax, ts, w, uniform, cb, sb, ss, cc)
        if b0 < i1:
            for k in range(kmax):
                i = b0 + k
                s, c = ss[k], cc[k]
                tau, e1, e2, s, c = _ramp_sample(t[i] + ts, a, b, cut1, cut2, s, c)
                m = off + C * (1.0 - e2) * s - A * e1
                raw[i] = m
                mm = hi if m > hi else m
                mm = lo if m < lo else mm
                mc[i] = mm
                d = mm - q[i]
                r[i] = d
                sse += d * d
        else:
            for k in range(kmax):
                i = b0 + k
                s, c = ss[k], cc[k]
                m = off + C * s
                raw[i] = m
                mm = hi if m > hi else m
                mm = lo if m < lo else mm
                mc[i] = mm
                d = mm - q[i]
                r[i] = d
                sse += d * d
    return sse


@njit(cache=True, fastmath=_FM)
def normal_equations(t, q, p, has_hi, has_lo, paper, uniform, dt, a, b, cut1, cut2, H, g):
    """``H = J^T J`` (7 x 7) and ``g = J^T r`` over all seven columns; returns the SSE.

    The Jacobian is never stored. Free samples add to the 5 x 5 block of the
    trajectory parameters, held samples only to their level's entries. On the
    settled part the columns are ``c0, s, c2, C tau c, C w c`` (``c0 = 1``,
    ``c2 = 0`` intended; ``1 + Ci``, ``B - 2 Ci - 1`` paper), so ten sums of
    products of ``s``, ``c``, ``tau`` give the block.
    """
    B, C, Ci, w, ts, hi, lo, A, off = _unpack(p, has_hi, has_lo, paper)
    cb, sb = _tables(w, dt)
    ss, cc = np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK)
    n = t.shape[0]
    i1 = _split(t, ts, cut1, cut2)
    r00 = r01 = r02 = r03 = r04 = r11 = r12 = r13 = r14 = r22 = r23 = r24 = r33 = r34 = r44 = 0.0
    q0 = q1 = q2 = q3 = q4 = 0.0  # ramp-part sums
    n5 = n6 = n56 = g5 = g6 = 0.0
    # settled-part sums (f = 1 on free samples)
    sf = sfs = sftc = sfc = sfss = sfstc = sfsc = sfttcc = sftcc = sfcc = 0.0
    sfd = sfsd = sftcd = sfcd = 0.0
    sse = 0.0
    for b0 in range(0, n, TRIG_BLOCK):
        kmax = min(TRIG_BLOCK, n - b0)
        _block_trig(t, b0, kmax, ts, w, uniform, cb, sb, ss, cc)
        if b0 < i1:
            for k in range(kmax):
                i = b0 + k
                s, c = ss[k], cc[k]
                tau, e1, e2, s, c = _ramp_sample(t[i] + ts, a, b, cut1, cut2, s, c)
                u2 = 1.0 - e2
                m = off + C * u2 * s - A * e1
                held_hi = m > hi
                held_lo = m < lo
                if held_hi or held_lo:
                    d = (lo if held_lo else hi) - q[i]
                    sse += d * d
                    if held_hi:
                        n5 += 1.0
                        g5 += d
                    if held_lo:
                        n6 += 1.0
                        g6 += d
                    if held_hi and held_lo:
                        n56 += 1.0
                    continue
                d = m - q[i]
                sse += d * d
                j0, j1, j2, j3, j4 = _ramp_columns(tau, e1, e2, s, c, B, C, Ci, A, w, a, b, paper)
                r00 += j0 * j0
                r01 += j0 * j1
                r02 += j0 * j2
                r03 += j0 * j3
                r04 += j0 * j4
                r11 += j1 * j1
                r12 += j1 * j2
                r13 += j1 * j3
                r14 += j1 * j4
                r22 += j2 * j2
                r23 += j2 * j3
                r24 += j2 * j4
                r33 += j3 * j3
                r34 += j3 * j4
                r44 += j4 * j4
                q0 += j0 * d
                q1 += j1 * d
                q2 += j2 * d
                q3 += j3 * d
                q4 += j4 * d
        else:
            for k in range(kmax):
                i = b0 + k
                s, c = ss[k], cc[k]
                tau = t[i] + ts
                m = off + C * s
                fh = 1.0 if m > hi else 0.0
                fl = 1.0 if m < lo else 0.0
                mm = hi if m > hi else m
                mm = lo if m < lo else mm
                d = mm - q[i]
                sse += d * d
                f = (1.0 - fh) * (1.0 - fl)
                n5 += fh
                g5 += fh * d
                n6 += fl
                g6 += fl * d
                n56 += fh * fl
                fs = f * s
                ftc = f * tau * c
                fc = f * c
                sf += f
                sfs += fs
                sftc += ftc
                sfc += fc
                sfss += fs * s
                sfstc += fs * tau * c
                sfsc += fs * c
                sfttcc += ftc * tau * c
                sftcc += ftc * c
                sfcc += fc * c
                sfd += f * d
                sfsd += fs * d
                sftcd += ftc * d
                sfcd += fc * d
    c0 = 1.0 + Ci if paper else 1.0
    c2 = B - 2.0 * Ci - 1.0 if paper else 0.0
    Cw = C * w
    h00 = r00 + c0 * c0 * sf
    h01 = r01 + c0 * sfs
    h02 = r02 + c0 * c2 * sf
    h03 = r03 + c0 * C * sftc
    h04 = r04 + c0 * Cw * sfc
    h11 = r11 + sfss
    h12 = r12 + c2 * sfs
    h13 = r13 + C * sfstc
    h14 = r14 + Cw * sfsc
    h22 = r22 + c2 * c2 * sf
    h23 = r23 + c2 * C * sftc
    h24 = r24 + c2 * Cw * sfc
    h33 = r33 + C * C * sfttcc
    h34 = r34 + C * Cw * sftcc
    h44 = r44 + Cw * Cw * sfcc
    g0 = q0 + c0 * sfd
    g1 = q1 + sfsd
    g2 = q2 + c2 * sfd
    g3 = q3 + C * sftcd
    g4 = q4 + Cw * sfcd
    H[:, :] = 0.0
    H[0, 0], H[0, 1], H[0, 2], H[0, 3], H[0, 4] = h00, h01, h02, h03, h04
    H[1, 1], H[1, 2], H[1, 3], H[1, 4] = h11, h12, h13, h14
    H[2, 2], H[2, 3], H[2, 4] = h22, h23, h24
    H[3, 3], H[3, 4] = h33, h34
    H[4, 4] = h44
    for j in range(5):
        for k in range(j):
            H[j, k] = H[k, j]
    g[0], g[1], g[2], g[3], g[4] = g0, g1, g2, g3, g4
    H[5, 5], H[6, 6] = n5, n6
    H[5, 6] = H[6, 5] = n56
    g[5], g[6] = g5, g6
    return sse


@njit(cache=True, fastmath=_FM)
def jacobian(t, p, has_hi, has_lo, paper, uniform, dt, a, b, cut1, cut2, cols, scale, J):
    """Rows ``J[k] = scale[k] d residual / d p[cols[k]]`` (shape ``(len(cols), n)``; may be a
    transposed view)."""
    B, C, Ci, w, ts, hi, lo, A, off = _unpack(p, has_hi, has_lo, paper)
    c0 = 1.0 + Ci if paper else 1.0
    c2 = B - 2.0 * Ci - 1.0 if paper else 0.0
    Cw = C * w
    cb, sb = _tables(w, dt)
    ss, cc = np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK)
    fh, fl, fr = np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK), np.empty(TRIG_BLOCK)
    n = t.shape[0]
    i1 = _split(t, ts, cut1, cut2)
    v = np.zeros(7)
    nc = cols.shape[0]
    for b0 in range(0, n, TRIG_BLOCK):
        kmax = min(TRIG_BLOCK, n - b0)
        _block_trig(t, b0, kmax, ts, w, uniform, cb, sb, ss, cc)
        if b0 < i1:
            for k in range(kmax):
                i = b0 + k
                tau, e1, e2, s, c = _ramp_sample(t[i] + ts, a, b, cut1, cut2, ss[k], cc[k])
                u2 = 1.0 - e2
                m = off + C * u2 * s - A * e1
                held_hi = m > hi
                held_lo = m < lo
                if held_hi or held_lo:
                    for j in range(5):
                        v[j] = 0.0
                else:
                    v[0], v[1], v[2], v[3], v[4] = _ramp_columns(tau, e1, e2, s, c, B, C, Ci, A, w, a, b, paper)
                v[5] = 1.0 if held_hi else 0.0
                v[6] = 1.0 if held_lo else 0.0
                for r in range(nc):
                    J[r, i] = scale[r] * v[cols[r]]
            continue
        for k in range(kmax):
            m = off + C * ss[k]
            fh[k] = 1.0 if m > hi else 0.0
            fl[k] = 1.0 if m < lo else 0.0
            fr[k] = (1.0 - fh[k]) * (1.0 - fl[k])
        for r in range(nc):
            col = cols[r]
            sc = scale[r]
            row = J[r, b0:b0 + kmax]
            if col == 0:
                for k in range(kmax):
                    row[k] = sc * c0 * fr[k]
            elif col == 1:
                for k in range(kmax):
                    row[k] = sc * fr[k] * ss[k]
            elif col == 2:
                for k in range(kmax):
                    row[k] = sc * c2 * fr[k]
            elif col == 3:
                for k in range(kmax):
                    row[k] = sc * C * (t[b0 + k] + ts) * cc[k] * fr[k]
            elif col == 4:
                for k in range(kmax):
                    row[k] = sc * Cw * cc[k] * fr[k]
            elif col == 5:
                for k in range(kmax):
                    row[k] = sc * fh[k]
            else:
                for k in range(kmax):
                    row[k] = sc * fl[k]


@njit(cache=True)
def _solve_small(M, y):
    """Solve a small linear system by Gaussian elimination with partial pivoting; (x, ok)."""
    n = y.shape[0]
    A = M.copy()
    x = y.copy()
    for j in range(n):
        piv = j
        for i in range(j + 1, n):
            if abs(A[i, j]) > abs(A[piv, j]):
                piv = i
        if piv != j:
            for k in range(n):
                A[j, k], A[piv, k] = A[piv, k], A[j, k]
            x[j], x[piv] = x[piv], x[j]
        d = A[j, j]
        if d == 0.0:
            return x, False
        for i in range(j + 1, n):
            f = A[i, j] / d
            for k in range(j, n):
                A[i, k] -= f * A[j, k]
            x[i] -= f * x[j]
    for j in range(n - 1, -1, -1):
        acc = x[j]
        for k in range(j + 1, n):
            acc -= A[j, k] * x[k]
        x[j] = acc / A[j, j]
    return x, True


@njit(cache=True)
def damped_step(H7, g7, idx, lam, s2, tol):
    """One Levenberg-Marquardt step on the parameters ``idx`` of the 7 x 7 normal equations.

    Solves ``(H + lam diag(H)) step = -g``. Returns ``(step, ok, small, small10)``:
    ``ok`` False when the system is singular, ``small`` when every ``|step|`` is
    below ``tol`` times its uncorrelated standard error ``sqrt(s2 / H_jj)``,
    ``small10`` the same against ``10 tol``.
    """
    k = idx.shape[0]
    H = np.empty((k, k))
    g = np.empty(k)
    se = np.empty(k)
    for a in range(k):
        d = max(H7[idx[a], idx[a]], 1e-300)
        se[a] = math.sqrt(s2 / d)
        g[a] = -g7[idx[a]]
        for b in range(k):
            H[a, b] = H7[idx[a], idx[b]]
        H[a, a] += lam * d
    step, ok = _solve_small(H, g)
    small = small10 = ok
    for a in range(k):
        if not abs(step[a]) < tol * se[a]:
            small = False
        if not abs(step[a]) < 10.0 * tol * se[a]:
            small10 = False
    return step, ok, small, small10
