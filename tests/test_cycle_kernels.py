"""The cycle analysis's kernels against the numpy and scipy forms they replace."""

import math

import numpy as np
import pytest
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from elltio.fitting.cycle_kernels import time_steps, upward_crossings
from elltio.fitting.cycles import _range_percentiles, noise_and_variance, running_mid_range


@pytest.mark.parametrize("n", [1, 2, 7, 500, 5001])
@pytest.mark.parametrize("window", [1, 2, 5, 8.4, 440.6, 6000])
def test_running_mid_range_is_scipys_max_and_min_filters(n, window):
    q = np.round(np.random.default_rng(n).normal(size=n) * 3) / 3  # ties too
    size = max(1, int(round(window)))
    ref = 0.5 * (maximum_filter1d(q, size=size, mode="nearest") + minimum_filter1d(q, size=size, mode="nearest"))
    assert np.array_equal(running_mid_range(q, window), ref)


@pytest.mark.parametrize("n", [1, 2, 3, 58, 199, 200, 201, 5000])
def test_range_percentiles_are_numpys(n):
    q = np.random.default_rng(n).normal(size=n)
    assert _range_percentiles(q) == tuple(np.percentile(q, [0.5, 99.5]))


def test_time_steps_cut_the_gaps_and_give_the_median():
    t = np.concatenate([np.arange(0, 1, 0.01), 3 + np.arange(0, 1, 0.01)])
    steps, med = time_steps(t)
    dt = np.diff(t)
    assert med == np.median(dt)
    assert np.array_equal(steps, np.minimum(np.append(dt, dt[-1]), 1.5 * med))
    even = np.arange(0, 2, 0.01)
    assert np.array_equal(time_steps(even)[0], np.append(np.diff(even), np.diff(even)[-1]))


def test_upward_crossings_of_a_noisy_sine_with_hysteresis():
    t = np.arange(0, 20, 0.01)
    x = np.sin(2 * math.pi * t / 4) + 0.05 * np.random.default_rng(1).normal(size=t.size)
    c = upward_crossings(t, x, 0.3)
    assert c.size == 4  # at 4, 8, 12, 16 s: the start is not below -h yet, chatter does not count
    assert np.allclose(c, [4, 8, 12, 16], atol=0.1)  # the last sample at or below 0: noise moves it
    assert upward_crossings(t, np.abs(x) + 1, 0.3).size == 0  # never below -h


def test_noise_and_variance_on_even_and_gapped_samples():
    rng = np.random.default_rng(2)
    t = np.arange(0, 100, 0.01)
    q = np.sin(t) + rng.normal(0, 0.01, t.size)
    noise, var = noise_and_variance(t, q)
    assert noise == pytest.approx(np.std(np.diff(q, 2)) / math.sqrt(6), rel=1e-12)
    assert var == pytest.approx(np.var(q), rel=1e-12)
    keep = (t < 40) | (t > 60)
    assert noise_and_variance(t[keep], q[keep])[0] == pytest.approx(0.01, rel=0.05)
