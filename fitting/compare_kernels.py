"""numba kernels of the model comparison: normal equations and their solves in one pass each.

The comparison (:mod:`elltio.fitting.compare`, :mod:`elltio.fitting.template`) scores
linear models on a few thousand samples. Done with numpy, its cost is the calls, not the
arithmetic: dozens of small temporaries and a dense solve per candidate. Here each model
is one compiled call:

- :func:`fourier_rss`: the design matrix of a Fourier series (harmonics by the same
  complex recurrence as the numpy form), its normal equations, one Cholesky
  factorisation, and the residual sum of squares of every K from the leading blocks
  of that one factor (the normal equations of K harmonics are the leading block of
  those of ``max_k``);
- :func:`template_rss`: the periodic piecewise-linear template's normal equations
  (two non-zeros per sample) for each resolution M, solved by a Cholesky that keeps to
  the matrix's envelope (tridiagonal, with the cyclic corner and the optional
  transient column as dense last rows): O(M), not O(M^3);
- :func:`scaled_template_fit`: the template with each cycle's offset and gain, the
  alternating least squares of :func:`elltio.fitting.template.scaled_template_score`.

A system whose Cholesky pivot is not clearly positive (singular or nearly so) is
solved as numpy would: LU, and least squares when LU finds it singular. The kernels
are compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: A Cholesky pivot below this fraction of its diagonal entry counts as singular.
PIVOT_RTOL = 1e-12
EPS = 2.220446049250313e-16


@njit(cache=True)
def _envelope_cholesky(G, first):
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
def _solve_rss(G, L, ok, first, b, yy, m):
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


@njit(cache=True)
def fourier_rss(t, q, omega, t_shift, trans, has_trans, max_k):
    """Residual sum of squares of the Fourier series with K = 1..``max_k`` harmonics.

    Columns: 1, the transient (when ``has_trans``), then ``cos(k phase), sin(k phase)``
    with ``phase = omega max(t + t_shift, 0)``.
    """
    n = t.size
    base = 2 if has_trans else 1
    p = base + 2 * max_k
    X = np.empty((p, n))
    for i in range(n):
        ph = omega * max(t[i] + t_shift, 0.0)
        z1 = complex(math.cos(ph), math.sin(ph))
        z = z1
        X[0, i] = 1.0
        if has_trans:
            X[1, i] = trans[i]
        for k in range(max_k):
            if k > 0:
                z = z * z1
            X[base + 2 * k, i] = z.real
            X[base + 2 * k + 1, i] = z.imag
    G = X @ X.T
    b = X @ q
    yy = np.dot(q, q)
    first = np.zeros(p, dtype=np.int64)
    L, ok = _envelope_cholesky(G, first)
    rss = np.zeros(max_k)
    for k in range(max_k):
        rss[k] = _solve_rss(G, L, ok, first, b, yy, base + 2 * (k + 1))[0]
    return rss


@njit(cache=True)
def warped_phase_kernel(t, crossings):
    """Phase 0..1 of each sample in its cycle and the cycle's index (as :func:`warped_phase`)."""
    n = t.size
    last = crossings.size - 2
    idx = np.searchsorted(crossings, t, side="right") - 1
    phi = np.empty(n)
    for i in range(n):
        c = min(max(idx[i], 0), last)
        idx[i] = c
        phi[i] = (t[i] - crossings[c]) / (crossings[c + 1] - crossings[c])
    return phi, idx


@njit(cache=True)
def _hats(phi, m):
    n = phi.size
    m0 = np.empty(n, dtype=np.int64)
    m1 = np.empty(n, dtype=np.int64)
    u = np.empty(n)
    w = np.empty(n)
    for i in range(n):
        pos = phi[i] * m
        fl = math.floor(pos)
        w[i] = pos - fl
        u[i] = 1.0 - w[i]
        j = int(fl) % m
        if j < 0:
            j += m
        m0[i] = j
        m1[i] = (j + 1) % m
    return m0, m1, u, w


@njit(cache=True)
def _template_envelope(m, has_trans):
    """Row envelope of the template's normal equations: tridiagonal, last node and transient dense."""
    size = m + (1 if has_trans else 0)
    first = np.empty(size, dtype=np.int64)
    for i in range(size):
        first[i] = max(i - 1, 0)
    first[m - 1] = 0
    if has_trans:
        first[m] = 0
    return first


@njit(cache=True)
def _hat_normal(m0, m1, u, w, y, m, trans, has_trans, gain, has_gain):
    """Normal equations of ``gain T(phi) (+ r trans)`` in the M node values (and r).

    Each sample weighs its two neighbouring nodes by ``1 - w`` and ``w`` (times its gain);
    the sums per node are kept apart per neighbour, as ``bincount`` would.
    """
    size = m + (1 if has_trans else 0)
    G = np.zeros((size, size))
    b = np.zeros(size)
    acc = np.zeros((7, m))  # u^2, w^2, u w, u y, w y, u trans, w trans
    for i in range(y.size):
        ui, wi = u[i], w[i]
        if has_gain:
            ui, wi = ui * gain[i], wi * gain[i]
        j0, j1 = m0[i], m1[i]
        acc[0, j0] += ui * ui
        acc[1, j1] += wi * wi
        acc[2, j0] += ui * wi
        acc[3, j0] += ui * y[i]
        acc[4, j1] += wi * y[i]
        if has_trans:
            acc[5, j0] += ui * trans[i]
            acc[6, j1] += wi * trans[i]
    for j in range(m):
        G[j, j] = acc[0, j] + acc[1, j]
        b[j] = acc[3, j] + acc[4, j]
    for j in range(m):
        k = (j + 1) % m
        G[j, k] += acc[2, j]
        G[k, j] += acc[2, j]
    if has_trans:
        for j in range(m):
            G[j, m] = acc[5, j] + acc[6, j]
            G[m, j] = G[j, m]
        G[m, m] = np.dot(trans, trans)
        b[m] = np.dot(trans, y)
    return G, b


@njit(cache=True)
def template_rss(t, q, crossings, trans, has_trans, nodes):
    """Residual sum of squares of the template at each resolution in ``nodes``."""
    phi, _ = warped_phase_kernel(t, crossings)
    yy = np.dot(q, q)
    rss = np.zeros(nodes.size)
    for a in range(nodes.size):
        m = nodes[a]
        m0, m1, u, w = _hats(phi, m)
        G, b = _hat_normal(m0, m1, u, w, q, m, trans, has_trans, u, False)
        first = _template_envelope(m, has_trans)
        L, ok = _envelope_cholesky(G, first)
        rss[a] = _solve_rss(G, L, ok, first, b, yy, G.shape[0])[0]
    return rss


@njit(cache=True)
def _per_cycle_line(idx, n, s, y):
    """Per-cycle least squares ``y = o + g s``: returns (o, g)."""
    acc = np.zeros((5, n))  # count, sum s, sum s^2, sum y, sum s y
    for i in range(idx.size):
        j = idx[i]
        acc[0, j] += 1.0
        acc[1, j] += s[i]
        acc[2, j] += s[i] * s[i]
        acc[3, j] += y[i]
        acc[4, j] += s[i] * y[i]
    c, S, SS, Y, SY = acc[0], acc[1], acc[2], acc[3], acc[4]
    o = np.empty(n)
    g = np.empty(n)
    for j in range(n):
        det = c[j] * SS[j] - S[j] * S[j]
        g[j] = (c[j] * SY[j] - S[j] * Y[j]) / det if det > 0 else 1.0
        o[j] = (Y[j] - g[j] * S[j]) / max(c[j], 1.0)
    return o, g


@njit(cache=True)
def scaled_template_fit(t, q, crossings, m, trans, has_trans, iterations):
    """``o_c + g_c T(phase) (+ r trans)`` by alternating least squares from unit gains.

    Returns ``(rss, gains)``; stops when the residual falls by less than 1e-9 of itself.
    """
    n_cycles = crossings.size - 1
    phi, idx = warped_phase_kernel(t, crossings)
    m0, m1, u, w = _hats(phi, m)
    n = t.size
    o = np.zeros(n_cycles)
    g = np.ones(n_cycles)
    first = _template_envelope(m, has_trans)
    y0 = np.empty(n)
    gain = np.empty(n)
    s = np.empty(n)
    y = np.empty(n)
    last = np.inf
    rss = 0.0
    for _ in range(iterations):
        for i in range(n):
            y0[i] = q[i] - o[idx[i]]
            gain[i] = g[idx[i]]
        G, b = _hat_normal(m0, m1, u, w, y0, m, trans, has_trans, gain, True)
        L, ok = _envelope_cholesky(G, first)
        coef = _solve_rss(G, L, ok, first, b, 0.0, G.shape[0])[1]
        r = coef[m] if has_trans else 0.0
        for i in range(n):
            s[i] = u[i] * coef[m0[i]] + w[i] * coef[m1[i]]
            y[i] = q[i] - r * trans[i] if has_trans else q[i]
        o, g = _per_cycle_line(idx, n_cycles, s, y)
        rss = 0.0
        for i in range(n):
            e = y[i] - o[idx[i]] - g[idx[i]] * s[i]
            rss += e * e
        if last - rss <= 1e-9 * rss:
            break
        last = rss
    return rss, g
