"""numba kernels of the model comparison: the Fourier score and the solves the template's share.

The comparison (:mod:`elltio.fitting.compare`, :mod:`elltio.fitting.template`) scores
linear models on a few thousand samples. Done with numpy, its cost is the calls, not the
arithmetic: dozens of small temporaries and a dense solve per candidate. Here each model
is one compiled call:

- :func:`fourier_rss`: the normal equations of a Fourier series from sums of the
  powers of ``exp(i phase)`` (no design matrix), one Cholesky factorisation, and the
  residual sum of squares of every K from the leading blocks of that one factor (the
  normal equations of K harmonics are the leading block of those of ``max_k``);
- :func:`envelope_cholesky`, :func:`solve_rss`: a Cholesky factorisation that keeps
  to a matrix's envelope (the templates' normal equations,
  :mod:`elltio.fitting.template_kernels`, are tridiagonal with dense last rows: O(M)),
  and the residual of a leading block's least squares from it.

A system whose Cholesky pivot is not clearly positive (singular or nearly so) is
solved as numpy would: LU, and least squares when LU finds it singular. The kernels
are compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.fitting.kernels import TRIG_BLOCK, _block_trig

#: A Cholesky pivot below this fraction of its diagonal entry counts as singular.
PIVOT_RTOL = 1e-12
EPS = 2.220446049250313e-16


@njit(cache=True)
def envelope_cholesky(G, first):
    """Cholesky factor L (G = L L^T) of a symmetric matrix whose row i is zero left of ``first[i]``.

    Returns ``(L, ok)``; ``ok`` is False when a pivot is not positive (beyond rounding).
    """
    n = G.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(first[i], i + 1):
            s = G[i, j]
            for k in range(max(first[i], first[j]), j):
                s -= L[i, k] * L[j, k]
            if j < i:
                L[i, j] = s / L[j, j]
            elif s > PIVOT_RTOL * abs(G[i, i]) and s > 0.0:
                L[i, i] = math.sqrt(s)
            else:
                return L, False
    return L, True


@njit(cache=True)
def _dense_solve(G, b):
    """LU solve, least squares (numpy's default cut-off) when G is singular."""
    try:
        return np.linalg.solve(G, b)
    except Exception:  # numpy.linalg.LinAlgError: singular
        return np.linalg.lstsq(G, b, rcond=EPS * G.shape[0])[0]


@njit(cache=True)
def solve_rss(G, L, ok, first, b, yy, m):
    """``(max(yy - b.coef, 0), coef)``, ``coef`` solving the leading ``m`` x ``m`` block of G.

    By the Cholesky factor ``L`` of G when ``ok``, else by :func:`_dense_solve`.
    """
    if not ok:
        coef = _dense_solve(np.ascontiguousarray(G[:m, :m]), np.ascontiguousarray(b[:m]))
        return max(yy - np.dot(b[:m], coef), 0.0), coef
    y = np.empty(m)
    for i in range(m):
        s = b[i]
        for k in range(first[i], i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    coef = np.empty(m)
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            if first[k] <= i:
                s -= L[k, i] * coef[k]
        coef[i] = s / L[i, i]
    return max(yy - np.dot(b[:m], coef), 0.0), coef


@njit(cache=True, fastmath={"reassoc", "contract"})
def _fourier_sums(t, q, omega, t_shift, trans, has_trans, max_k):
    """Sums over the samples of ``z^n`` (n = 0..2 max_k), ``e z^k``, ``q z^k`` (k = 0..max_k).

    ``z = exp(i phase)``, ``e`` the transient. Rows: real and imaginary parts of
    ``z^n``; of ``e z^k``; of ``q z^k``; then ``sum e^2`` and ``sum e q`` in ``extra``.
    """
    n = t.size
    zr = np.empty(n)
    zi = np.empty(n)
    cb, sb = np.empty(0), np.empty(0)  # no table: the blocks are rotated when they are even
    for b0 in range(0, n, TRIG_BLOCK):  # the fit's trigonometry (an evenly spaced block by rotation)
        kmax = min(TRIG_BLOCK, n - b0)
        _block_trig(t, b0, kmax, t_shift, omega, False, cb, sb, zi[b0:b0 + kmax], zr[b0:b0 + kmax])
    for i in range(n):
        if t[i] + t_shift < 0.0:  # model time max(t + t_shift, 0): phase 0 before the onset
            zr[i], zi[i] = 1.0, 0.0
    pr = zr.copy()
    pi = zi.copy()
    S = np.zeros((2, 2 * max_k + 1))
    E = np.zeros((2, max_k + 1))
    Q = np.zeros((2, max_k + 1))
    S[0, 0] = n
    for i in range(n):
        Q[0, 0] += q[i]
        if has_trans:
            E[0, 0] += trans[i]
    for p in range(1, 2 * max_k + 1):
        if p > 1:  # z^p = z^(p-1) z, the recurrence the numpy form used
            for i in range(n):
                a, b = pr[i], pi[i]
                pr[i] = a * zr[i] - b * zi[i]
                pi[i] = a * zi[i] + b * zr[i]
        sr, si = 0.0, 0.0
        for i in range(n):
            sr += pr[i]
            si += pi[i]
        S[0, p], S[1, p] = sr, si
        if p <= max_k:
            qr, qi, er, ei = 0.0, 0.0, 0.0, 0.0
            for i in range(n):
                qr += q[i] * pr[i]
                qi += q[i] * pi[i]
                if has_trans:
                    er += trans[i] * pr[i]
                    ei += trans[i] * pi[i]
            Q[0, p], Q[1, p], E[0, p], E[1, p] = qr, qi, er, ei
    ee, eq = 0.0, 0.0
    if has_trans:
        for i in range(n):
            ee += trans[i] * trans[i]
            eq += trans[i] * q[i]
    return S, E, Q, ee, eq


@njit(cache=True)
def fourier_rss(t, q, omega, t_shift, trans, has_trans, max_k):
    """Residual sum of squares of the Fourier series with K = 1..``max_k`` harmonics.

    Columns: 1, the transient (when ``has_trans``), then ``cos(k phase), sin(k phase)``
    with ``phase = omega max(t + t_shift, 0)``. The normal equations come from sums of
    powers of ``exp(i phase)`` (products of harmonics are harmonics:
    ``2 cos(j x) cos(k x) = cos((j - k) x) + cos((j + k) x)`` and the like), one pass
    per power, no design matrix.
    """
    S, E, Q, ee, eq = _fourier_sums(t, q, omega, t_shift, trans, has_trans, max_k)
    base = 2 if has_trans else 1
    p = base + 2 * max_k
    G = np.zeros((p, p))
    b = np.zeros(p)
    G[0, 0] = S[0, 0]
    b[0] = Q[0, 0]
    if has_trans:
        G[0, 1] = G[1, 0] = E[0, 0]
        G[1, 1] = ee
        b[1] = eq
    for j in range(1, max_k + 1):
        cj, sj = base + 2 * (j - 1), base + 2 * (j - 1) + 1
        b[cj], b[sj] = Q[0, j], Q[1, j]
        G[0, cj] = G[cj, 0] = S[0, j]
        G[0, sj] = G[sj, 0] = S[1, j]
        if has_trans:
            G[1, cj] = G[cj, 1] = E[0, j]
            G[1, sj] = G[sj, 1] = E[1, j]
        for k in range(1, max_k + 1):
            ck, sk = base + 2 * (k - 1), base + 2 * (k - 1) + 1
            d = abs(j - k)
            sd = S[1, d] if j >= k else -S[1, d]  # sin((j - k) x)
            G[cj, ck] = 0.5 * (S[0, d] + S[0, j + k])
            G[sj, sk] = 0.5 * (S[0, d] - S[0, j + k])
            G[cj, sk] = 0.5 * (S[1, j + k] - sd)  # cos(j x) sin(k x)
            G[sk, cj] = G[cj, sk]
    yy = np.dot(q, q)
    first = np.zeros(p, dtype=np.int64)
    L, ok = envelope_cholesky(G, first)
    rss = np.zeros(max_k)
    for k in range(max_k):
        rss[k] = solve_rss(G, L, ok, first, b, yy, base + 2 * (k + 1))[0]
    return rss
