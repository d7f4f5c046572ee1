"""The comparison's kernels against least squares on the explicit design matrix."""

import math

import numpy as np
import pytest

from elltio.fitting.compare_kernels import fourier_rss
from elltio.fitting.template_kernels import scaled_template_fit, template_rss
from elltio.fitting.template import warped_phase


def _rss(X: np.ndarray, y: np.ndarray) -> float:
    coef = np.linalg.lstsq(X, y, rcond=None)[0]
    r = y - X @ coef
    return float(r @ r)


def _hat_design(phi: np.ndarray, m: int) -> np.ndarray:
    """The periodic piecewise-linear basis on m nodes, one column per node."""
    pos = phi * m
    j0 = np.floor(pos).astype(int) % m
    w = pos - np.floor(pos)
    X = np.zeros((phi.size, m))
    X[np.arange(phi.size), j0] += 1 - w
    X[np.arange(phi.size), (j0 + 1) % m] += w
    return X


@pytest.fixture(scope="module")
def warped():
    rng = np.random.default_rng(21)
    crossings = np.concatenate([[0.0], np.cumsum(4.0 * (1 + 0.05 * rng.uniform(-1, 1, 9)))])
    t = np.sort(rng.uniform(crossings[0], crossings[-1], 1500))
    phi, idx = warped_phase(t, crossings)
    trans = np.exp(-0.02 * (t + 5.0) ** 2)
    q = 0.3 * np.sin(2 * np.pi * phi) + 0.05 * np.cos(6 * np.pi * phi) + 0.2 * trans + rng.normal(0, 0.01, t.size)
    return t, q, crossings, phi, idx, trans


@pytest.mark.parametrize("with_trans", [False, True])
def test_template_rss_is_the_least_squares_residual(warped, with_trans):
    t, q, crossings, phi, _, trans = warped
    nodes = np.array([8, 16, 32, 64], dtype=np.int64)
    rss = template_rss(t, q, crossings, trans if with_trans else np.empty(0), with_trans, nodes)
    for m, r in zip(nodes, rss):
        X = _hat_design(phi, m)
        X = np.column_stack([X, trans]) if with_trans else X
        assert r == pytest.approx(_rss(X, q), rel=1e-9)


def test_a_singular_template_system_is_solved_by_least_squares(warped):
    # every sample in the first half of its cycle: the nodes of the second half see nothing
    t, q, crossings, phi, _, _ = warped
    half = phi < 0.45
    t, q, phi = t[half], q[half], phi[half]
    (r,) = template_rss(t, q, crossings, np.empty(0), False, np.array([16], dtype=np.int64))
    assert np.isfinite(r) and r == pytest.approx(_rss(_hat_design(phi, 16), q), rel=1e-9)


def test_fourier_rss_is_the_least_squares_residual_for_every_k(warped):
    t, q, _, _, _, trans = warped
    omega, t_shift = 2 * math.pi / 4.0, 5.0
    rss = fourier_rss(t, q, omega, t_shift, trans, True, 6)
    ph = omega * np.maximum(t + t_shift, 0.0)
    for k, r in enumerate(rss, 1):
        cols = [np.ones_like(t), trans] + [f(j * ph) for j in range(1, k + 1) for f in (np.cos, np.sin)]
        assert r == pytest.approx(_rss(np.column_stack(cols), q), rel=1e-9)


def test_scaled_template_never_does_worse_than_the_template_and_finds_the_gains(warped):
    t, q, crossings, phi, idx, _ = warped
    gains = 1 + 0.2 * np.sin(np.arange(crossings.size - 1))
    noise = np.random.default_rng(22).normal(0, 0.01, t.size)
    y = 0.1 + gains[idx] * (0.3 * np.sin(2 * np.pi * phi) + 0.05 * np.cos(6 * np.pi * phi)) + noise
    (plain,) = template_rss(t, y, crossings, np.empty(0), False, np.array([16], dtype=np.int64))
    rss, g = scaled_template_fit(t, y, crossings, 16, np.empty(0), False, 8)
    assert rss < 0.5 * plain
    assert np.corrcoef(g, gains)[0, 1] > 0.99
    # the gains are relative to the template's own scale: the spread is what is compared
    assert np.std(g) / np.mean(g) == pytest.approx(np.std(gains) / np.mean(gains), rel=0.05)


def _scaled_reference(phi, idx, q, m, trans, rounds):
    """The scaled template's alternating least squares on the explicit design matrix."""
    H = _hat_design(phi, m)
    n_cycles = idx.max() + 1
    o, g = np.zeros(n_cycles), np.ones(n_cycles)
    last = np.inf
    for _ in range(rounds):
        X = H * g[idx, None]
        X = np.column_stack([X, trans]) if trans is not None else X
        coef = np.linalg.lstsq(X, q - o[idx], rcond=None)[0]
        s = H @ coef[:m]
        y = q - coef[m] * trans if trans is not None else q
        for c in range(n_cycles):
            A = np.column_stack([np.ones((idx == c).sum()), s[idx == c]])
            o[c], g[c] = np.linalg.lstsq(A, y[idx == c], rcond=None)[0]
        r = y - o[idx] - g[idx] * s
        rss = float(r @ r)
        if last - rss <= 1e-9 * rss:
            break
        last = rss
    return rss, g


@pytest.mark.parametrize("with_trans", [False, True])
def test_scaled_template_rounds_are_those_on_the_design_matrix(warped, with_trans):
    t, q, crossings, phi, idx, trans = warped
    y = (1 + 0.1 * np.cos(np.arange(crossings.size - 1)))[idx] * q
    rss, g = scaled_template_fit(t, y, crossings, 16, trans if with_trans else np.empty(0), with_trans, 8)
    ref_rss, ref_g = _scaled_reference(phi, idx, y, 16, trans if with_trans else None, 8)
    assert rss == pytest.approx(ref_rss, rel=1e-8)
    assert np.allclose(g, ref_g, rtol=1e-7)


@pytest.mark.parametrize("nodes", [[1, 2, 4], [2, 6], [3, 12], [8, 16, 32, 64, 128]])
def test_coarse_templates_restricted_from_the_finest_are_the_direct_ones(warped, nodes):
    t, q, crossings, phi, _, trans = warped
    rss = template_rss(t, q, crossings, trans, True, np.array(nodes, dtype=np.int64))
    for m, r in zip(nodes, rss):
        X = np.column_stack([_hat_design(phi, m), trans])
        assert r == pytest.approx(_rss(X, q), rel=1e-9)
