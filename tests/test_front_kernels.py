"""The fit front end's numba kernels (input passes, omega search) against the numpy / scipy code they stand for."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d
from scipy.optimize import minimize_scalar

from elltio.fitting.front_kernels import interp_detrend, max_step_deviation, overlap_normalise, smoothed_ptp, vp_minimize
from elltio.fitting.lsq_kernels import check_stats, vp_cost
from elltio.fitting.model import PAPER_EXERCISES, clipped

RNG = np.random.default_rng(11)


def _knee(duration: float = 120.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, duration, 0.01)
    return t, clipped(t, PAPER_EXERCISES["exercise1"]["knee"]) + RNG.normal(0.0, 0.01, t.size)


@pytest.mark.parametrize("size", [1, 2, 7, 50, 51])
@pytest.mark.parametrize("n", [1, 3, 60, 997, 20000])
def test_smoothed_ptp_is_the_range_of_uniform_filter1d(size: int, n: int) -> None:
    q = np.cumsum(RNG.normal(size=n))
    want = float(np.ptp(uniform_filter1d(q, size=size, mode="nearest")))
    assert smoothed_ptp(q, size) == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_smoothed_ptp_keeps_a_nan() -> None:
    q = np.sin(np.arange(5000) * 0.01)
    q[3000] = np.nan
    assert np.isnan(smoothed_ptp(q, 50))


def test_interp_detrend_is_interp_minus_its_line() -> None:
    t = np.cumsum(RNG.uniform(0.005, 0.02, 4000))  # uneven
    q = np.sin(t) + 0.3 * t
    for grid in (np.arange(t[0], t[-1], 0.125), t[::7].copy()):
        x = np.interp(grid, t, q)
        want = x - np.polyval(np.polyfit(grid - grid[0], x, 1), grid - grid[0])
        np.testing.assert_allclose(interp_detrend(grid, t, q), want, rtol=0, atol=1e-12)


def test_step_deviation_and_its_nan() -> None:
    t = np.arange(100) * 0.1 + RNG.uniform(-1e-3, 1e-3, 100)
    want = np.max(np.abs(np.diff(t) - (t[-1] - t[0]) / 99))
    assert max_step_deviation(t) == want
    t[40] = np.nan
    assert np.isnan(max_step_deviation(t))


def test_overlap_normalise_matches_the_cumulative_sums() -> None:
    x = RNG.normal(size=1001)
    raw = RNG.normal(size=1600)
    e = np.concatenate([[0.0], np.cumsum(x * x)])
    lags = np.arange(501)
    want = raw[:501] / np.sqrt(np.maximum(e[1001 - lags] * (e[1001] - e[lags]), 1e-300))
    np.testing.assert_array_equal(overlap_normalise(raw, x, 500), want)
    np.testing.assert_array_equal(overlap_normalise(raw, x, 20), want[:21])


def test_vp_minimize_is_scipys_bounded_brent() -> None:
    t, q = _knee()
    td, qd = np.ascontiguousarray(t[::10]), np.ascontiguousarray(q[::10])
    ramp = np.exp(-0.02 * (td - td[0]) ** 2)
    w = PAPER_EXERCISES["exercise1"]["knee"].omega
    lo, hi, tol = 0.97 * w, 1.02 * w, 1e-6
    want = minimize_scalar(lambda x: float(vp_cost(td, qd, ramp, np.array([x]), True)[0]),
                           bounds=(lo, hi), method="bounded", options={"xatol": tol}).x
    assert vp_minimize(td, qd, ramp, True, lo, hi, tol) == want


def test_check_stats_fast_pass_agrees_with_the_counting_pass() -> None:
    t, q = _knee(30.0)
    clean = check_stats(t, q)
    assert clean[:5] == (0, -1, 0, -1, -1)
    assert clean[5:7] == (q.min(), q.max())
    assert clean[7] == pytest.approx(float(np.sum(np.diff(q, 2) ** 2)), rel=1e-12)
    bad_q, bad_t, flat_t = q.copy(), t.copy(), t.copy()
    bad_q[[100, 2000]] = [np.inf, np.nan]
    bad_t[7] = np.nan
    flat_t[50] = flat_t[49]
    assert check_stats(t, bad_q)[2:4] == (2, 100)
    assert check_stats(bad_t, q)[:2] == (1, 7)
    assert check_stats(flat_t, q)[4] == 50
