"""numba kernels of the phase-normalised templates (:mod:`elltio.fitting.template`).

- :func:`template_rss`: the periodic piecewise-linear template's normal equations
  (two non-zeros per sample) at the finest resolution, the coarser ones restricted
  from them, each solved by the envelope Cholesky of
  :mod:`elltio.fitting.compare_kernels` (O(M), not O(M^3));
- :func:`scaled_template_fit`: the template with each cycle's offset and gain, the
  alternating least squares of :func:`elltio.fitting.template.scaled_template_score`,
  its rounds on per-cycle sums (the samples are read once).

Compiled with ``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from elltio.fitting.compare_kernels import envelope_cholesky, solve_rss


@njit(cache=True)
def warped_phase_kernel(t, crossings):
    """Phase 0..1 of each sample in its cycle and the cycle's index (as :func:`warped_phase`).

    The cycle index is the last crossing at or before the sample (the first or the last
    cycle outside them), walked forward along increasing times.
    """
    n = t.size
    last = crossings.size - 2
    idx = np.empty(n, dtype=np.int64)
    phi = np.empty(n)
    c = 0
    for i in range(n):
        if i > 0 and t[i] < t[i - 1]:
            c = 0  # times not in order: walk again from the first cycle
        while c < last and t[i] >= crossings[c + 1]:
            c += 1
        idx[i] = c
        phi[i] = (t[i] - crossings[c]) / (crossings[c + 1] - crossings[c])
    return phi, idx


@njit(cache=True, inline="always")
def _hat(phi, m):
    """The two nodes around phase ``phi`` on ``m`` periodic nodes and their weights ``1 - w``, ``w``."""
    pos = phi * m
    fl = math.floor(pos)
    w = pos - fl
    j = int(fl)
    if j < 0 or j >= m:
        j %= m
        if j < 0:
            j += m
    return j, j + 1 if j + 1 < m else 0, 1.0 - w, w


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
def _hat_normal(phi, q, m, trans, has_trans, idx, o, g):
    """Normal equations of ``g_c T(phi) (+ r trans)`` fitted to ``q - o_c`` (c: each sample's cycle).

    Each sample weighs its two neighbouring nodes by ``1 - w`` and ``w`` (times its
    cycle's gain); the sums per node are kept apart per neighbour, as ``bincount`` would.
    """
    size = m + (1 if has_trans else 0)
    G = np.zeros((size, size))
    b = np.zeros(size)
    acc = np.zeros((7, m))  # u^2, w^2, u w, u y, w y, u trans, w trans
    for i in range(q.size):
        j0, j1, ui, wi = _hat(phi[i], m)
        gi = g[idx[i]]
        ui, wi = ui * gi, wi * gi
        y = q[i] - o[idx[i]]
        acc[0, j0] += ui * ui
        acc[1, j1] += wi * wi
        acc[2, j0] += ui * wi
        acc[3, j0] += ui * y
        acc[4, j1] += wi * y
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
        ty = 0.0
        for i in range(q.size):
            ty += trans[i] * (q[i] - o[idx[i]])
        for j in range(m):
            G[j, m] = acc[5, j] + acc[6, j]
            G[m, j] = G[j, m]
        G[m, m] = np.dot(trans, trans)
        b[m] = ty
    return G, b


@njit(cache=True)
def _restrict(G, b, fine, m, has_trans):
    """Normal equations on ``m`` nodes from those on ``fine`` nodes (``m`` divides ``fine``).

    A piecewise-linear function on the coarse nodes is one on the fine nodes too (its
    kinks are fine nodes): coarse hat ``a`` is ``sum_j P[j, a]`` fine hat ``j`` with
    ``P[j, a]`` its value at fine node ``j``, so ``G_m = P^T G P`` and ``b_m = P^T b``
    (the fine matrix is cyclic tridiagonal: a few terms per row).
    """
    r = fine // m
    size = m + (1 if has_trans else 0)
    Gc = np.zeros((size, size))
    bc = np.zeros(size)
    lo = np.empty(fine, dtype=np.int64)
    wt = np.empty(fine)  # fine node j = (1 - wt) coarse lo + wt coarse lo + 1
    for j in range(fine):
        lo[j] = j // r
        wt[j] = (j % r) / r
    for j in range(fine):
        aj, hj = lo[j], (lo[j] + 1) % m
        pj0, pj1 = 1.0 - wt[j], wt[j]
        bc[aj] += pj0 * b[j]
        bc[hj] += pj1 * b[j]
        if has_trans:
            Gc[aj, m] += pj0 * G[j, fine]
            Gc[hj, m] += pj1 * G[j, fine]
        for d in range(-1, 2):
            k = (j + d) % fine
            if (d == 1 and k == (j - 1) % fine) or (d != 0 and k == j):
                continue  # a ring of one or two nodes: an entry already counted
            g = G[j, k]
            ak, hk = lo[k], (lo[k] + 1) % m
            pk0, pk1 = 1.0 - wt[k], wt[k]
            Gc[aj, ak] += pj0 * g * pk0
            Gc[aj, hk] += pj0 * g * pk1
            Gc[hj, ak] += pj1 * g * pk0
            Gc[hj, hk] += pj1 * g * pk1
    if has_trans:
        for a in range(m):
            Gc[m, a] = Gc[a, m]
        Gc[m, m] = G[fine, fine]
        bc[m] = b[fine]
    return Gc, bc


@njit(cache=True)
def template_rss(t, q, crossings, trans, has_trans, nodes):
    """Residual sum of squares of the template at each resolution in ``nodes``.

    One pass over the samples for the finest resolution; a coarser one that divides it
    is restricted from it (:func:`_restrict`), any other gets its own pass.
    """
    phi, idx = warped_phase_kernel(t, crossings)
    offsets, gains = np.zeros(crossings.size - 1), np.ones(crossings.size - 1)  # exact: q - 0, u * 1
    yy = np.dot(q, q)
    rss = np.zeros(nodes.size)
    fine = nodes.max()
    Gf, bf = _hat_normal(phi, q, fine, trans, has_trans, idx, offsets, gains)
    for a in range(nodes.size):
        m = nodes[a]
        if m == fine:
            G, b = Gf, bf
        elif fine % m == 0:
            G, b = _restrict(Gf, bf, fine, m, has_trans)
        else:
            G, b = _hat_normal(phi, q, m, trans, has_trans, idx, offsets, gains)
        first = _template_envelope(m, has_trans)
        L, ok = envelope_cholesky(G, first)
        rss[a] = solve_rss(G, L, ok, first, b, yy, G.shape[0])[0]
    return rss


@njit(cache=True)
def _cycle_sums(phi, q, m, trans, has_trans, idx, n_cycles):
    """Per cycle, the sums the scaled template's rounds need (one pass over the samples).

    Node vectors (cycle, node): ``diag`` (sum of u^2 at the left node and w^2 at the
    right), ``off`` (u w, between a node and the next), ``hat`` (u, w), ``hq`` (u q,
    w q), ``he`` (u trans, w trans). Scalars (cycle, 6): count, sum q, sum q^2,
    sum trans, sum trans^2, sum q trans.
    """
    nodes = np.zeros((5, n_cycles, m))  # diag, off, hat, hq, he
    sums = np.zeros((n_cycles, 6))
    for i in range(q.size):
        j0, j1, u, w = _hat(phi[i], m)
        c = idx[i]
        e = trans[i] if has_trans else 0.0
        nodes[0, c, j0] += u * u
        nodes[0, c, j1] += w * w
        nodes[1, c, j0] += u * w
        nodes[2, c, j0] += u
        nodes[2, c, j1] += w
        nodes[3, c, j0] += u * q[i]
        nodes[3, c, j1] += w * q[i]
        nodes[4, c, j0] += u * e
        nodes[4, c, j1] += w * e
        sums[c, 0] += 1.0
        sums[c, 1] += q[i]
        sums[c, 2] += q[i] * q[i]
        sums[c, 3] += e
        sums[c, 4] += e * e
        sums[c, 5] += q[i] * e
    return nodes, sums


@njit(cache=True)
def _scaled_normal(nodes, sums, o, g, m, has_trans):
    """The template's normal equations given each cycle's offset ``o`` and gain ``g``."""
    size = m + (1 if has_trans else 0)
    G = np.zeros((size, size))
    b = np.zeros(size)
    for c in range(o.size):
        g2 = g[c] * g[c]
        for j in range(m):
            k = (j + 1) % m
            G[j, j] += g2 * nodes[0, c, j]
            G[j, k] += g2 * nodes[1, c, j]
            G[k, j] += g2 * nodes[1, c, j]
            b[j] += g[c] * (nodes[3, c, j] - o[c] * nodes[2, c, j])
            if has_trans:
                G[j, m] += g[c] * nodes[4, c, j]
        if has_trans:
            G[m, m] += sums[c, 4]
            b[m] += sums[c, 5] - o[c] * sums[c, 3]
    if has_trans:
        for j in range(m):
            G[m, j] = G[j, m]
    return G, b


@njit(cache=True)
def scaled_template_fit(t, q, crossings, m, trans, has_trans, iterations):
    """``o_c + g_c T(phase) (+ r trans)`` by alternating least squares from unit gains.

    Each round: the template given the cycles' offsets and gains, then each cycle's
    least-squares line ``y = o + g T`` given the template (``y = q - r trans``), and the
    residual sum of squares. Every round works on the per-cycle sums of
    :func:`_cycle_sums` (the samples are read once), its sums of ``T``, ``T^2``, ``y T``
    and the residual being quadratic forms in the template's node values.
    Returns ``(rss, gains)``; stops when the residual falls by less than 1e-9 of itself.
    """
    n_cycles = crossings.size - 1
    phi, idx = warped_phase_kernel(t, crossings)
    nodes, sums = _cycle_sums(phi, q, m, trans, has_trans, idx, n_cycles)
    o = np.zeros(n_cycles)
    g = np.ones(n_cycles)
    first = _template_envelope(m, has_trans)
    last = np.inf
    rss = 0.0
    for _ in range(iterations):
        G, b = _scaled_normal(nodes, sums, o, g, m, has_trans)
        L, ok = envelope_cholesky(G, first)
        coef = solve_rss(G, L, ok, first, b, 0.0, G.shape[0])[1]
        r = coef[m] if has_trans else 0.0
        rss = 0.0
        for c in range(n_cycles):
            S, SS, SY = 0.0, 0.0, 0.0  # sums over the cycle of T, T^2, y T
            for j in range(m):
                k = (j + 1) % m
                S += nodes[2, c, j] * coef[j]
                SS += nodes[0, c, j] * coef[j] * coef[j] + 2.0 * nodes[1, c, j] * coef[j] * coef[k]
                SY += (nodes[3, c, j] - r * nodes[4, c, j]) * coef[j]
            n_c = sums[c, 0]
            Y = sums[c, 1] - r * sums[c, 3]
            YY = sums[c, 2] - 2.0 * r * sums[c, 5] + r * r * sums[c, 4]
            det = n_c * SS - S * S
            g[c] = (n_c * SY - S * Y) / det if det > 0 else 1.0
            o[c] = (Y - g[c] * S) / max(n_c, 1.0)
            rss += (YY - 2.0 * o[c] * Y - 2.0 * g[c] * SY + n_c * o[c] * o[c]
                    + 2.0 * o[c] * g[c] * S + g[c] * g[c] * SS)
        rss = max(rss, 0.0)
        if last - rss <= 1e-9 * rss:
            break
        last = rss
    return rss, g
