"""Tests of the fitter's start: spectral peak (FFT / Lomb-Scargle) and the 1-D omega search."""

from __future__ import annotations

import numpy as np
import pytest

from elltio.fitting.clipmodel import ClippedModel
from elltio.fitting.model import PAPER_EXERCISES, TrajectoryParams, clipped
from elltio.fitting.spectral import is_uniform, project_sinusoid, refine_omega, spectral_omega, spectral_peak
from elltio.fitting.start import start_values

LSB = 2 * np.pi / 512


def noisy(p: TrajectoryParams, t: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round((clipped(t, p) + rng.normal(0.0, 0.01, t.size)) / LSB) * LSB


def test_uniformity_detection() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    assert is_uniform(t)
    jitter = t + np.random.default_rng(0).uniform(-1e-4, 1e-4, t.size)
    assert is_uniform(jitter)  # 1 % timestamp jitter is still an even grid for a start value
    gap = np.concatenate([t[:300], t[400:]])
    assert not is_uniform(gap)


@pytest.mark.parametrize("period", [3.0, 6.155, 17.0, 44.0, 90.0])
def test_fft_peak_within_a_fraction_of_a_bin(period: float) -> None:
    duration = max(500.0, 5 * period)
    t = np.arange(0.0, duration, 0.01)
    p = TrajectoryParams(B=0.6, C=0.4, Ci=0.6, omega=2 * np.pi / period, t_shift=0.8, sat_high=0.9)
    w = spectral_omega(t, noisy(p, t, 1))
    bin_w = 2 * np.pi / duration
    assert abs(w - p.omega) < 0.5 * bin_w


def test_lomb_scargle_on_gaps() -> None:
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0.0, 200.0, 8000))
    t = t[~((t > 50) & (t < 80))]
    p = PAPER_EXERCISES["exercise2"]["knee"]
    peak = spectral_peak(t, noisy(p, t, 3))
    assert peak.method == "lomb-scargle"
    assert abs(peak.omega - p.omega) < 0.5 * 2 * np.pi / 200.0


def test_refine_reaches_the_least_squares_convergence_radius() -> None:
    # plain least squares converges within +-4-6 % of omega: the search must land well inside
    for ex, duration in (("exercise1", 500.0), ("exercise2", 100.0)):
        for joint, p in PAPER_EXERCISES[ex].items():
            t = np.arange(0.0, duration, 0.01)
            q = noisy(p, t, 4)
            w0 = spectral_omega(t, q)
            w = refine_omega(t, q, w0, p.ramp_a)
            assert abs(w / p.omega - 1) < 0.005, (ex, joint, w0, w)


def test_refine_from_an_offset_start() -> None:
    t = np.arange(0.0, 100.0, 0.01)
    p = PAPER_EXERCISES["exercise2"]["knee"]
    q = noisy(p, t, 5)
    bin_w = 2 * np.pi / 100.0
    for off in (-1.5, -0.7, 0.6, 1.4):  # starts up to 1.5 FFT bins away
        w = refine_omega(t, q, p.omega + off * bin_w, p.ramp_a)
        assert abs(w / p.omega - 1) < 0.003


def test_project_sinusoid_recovers_amplitude_phase_offset() -> None:
    t = np.arange(0.0, 60.0, 0.01)
    q = 0.3 + 0.5 * np.sin(1.3 * t + 0.7)
    amp, phase, off = project_sinusoid(t, q, 1.3)
    assert (amp, phase, off) == pytest.approx((0.5, 0.7, 0.3), abs=1e-9)


def test_start_values_find_the_hold_and_the_onset() -> None:
    t = np.arange(0.0, 500.0, 0.01)
    p = PAPER_EXERCISES["exercise1"]["knee"].with_(Ci=0.3, t_shift=1.5)
    q = noisy(p, t, 6)
    s = start_values(t, q, p.omega * 1.002, "intended", p.ramp_a, p.ramp_b)
    assert s.sat_high == pytest.approx(p.sat_high, abs=0.005)
    assert s.sat_low is None
    assert s.ci_free and s.Ci == pytest.approx(0.3, abs=0.05)
    assert s.t_shift == pytest.approx(1.5, abs=0.5)
    assert s.C == pytest.approx(p.C, rel=0.02) and s.B == pytest.approx(p.B, abs=0.02)


def test_start_values_without_holds() -> None:
    t = np.arange(0.0, 100.0, 0.01)
    p = TrajectoryParams(B=0.5, C=0.3, Ci=0.5, omega=2 * np.pi / 7.0, t_shift=20.0)
    s = start_values(t, noisy(p, t, 7), p.omega, "intended", p.ramp_a, p.ramp_b)
    assert s.sat_high is None and s.sat_low is None


def test_kernel_model_matches_numpy_on_even_and_uneven_grids() -> None:
    """The numba kernels (block angle addition, split ramp/settled parts) against elltio.fitting.model.clipped."""
    rng = np.random.default_rng(3)
    grids = (np.arange(0.0, 500.0, 0.01), np.sort(rng.uniform(2.0, 300.0, 5000)),
             np.concatenate([np.arange(0.0, 5.0, 0.01), np.arange(5.0, 300.0, 0.37)]))  # evenly spaced stretches
    for t in grids:
        q = rng.normal(0.0, 0.01, t.size)
        for form in ("intended", "paper"):
            for w, ts, hi, lo in ((0.1428, 3.0, 1.05, None), (1.02, -7.5, 0.95, 0.25), (0.3, 60.0, None, None)):
                p = TrajectoryParams(B=0.7, C=0.45, Ci=0.2, omega=w, t_shift=ts, sat_high=hi, sat_low=lo, form=form)
                m = ClippedModel(t, q, form, p.ramp_a, p.ramp_b)
                v = {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": w, "t_shift": ts, "sat_high": hi, "sat_low": lo}
                r = m.residual(v)
                assert np.max(np.abs(r - (clipped(t, p) - q))) < 1e-12
                assert m.sse == pytest.approx(float(r @ r), rel=1e-12)
                names = [k for k in v if v[k] is not None]
                J = m.jacobian(v, names)
                sc = np.arange(1.0, len(names) + 1.0)
                np.testing.assert_allclose(m.jacobian(v, names, sc, rows_last=True), (J * sc[:, None]).T)
                sse, H, g = m.normal_equations(v)
                idx = [list(v).index(k) for k in names]
                assert sse == pytest.approx(float(r @ r), rel=1e-12)
                np.testing.assert_allclose(H[np.ix_(idx, idx)], J @ J.T, rtol=1e-10, atol=1e-9)
                np.testing.assert_allclose(g[idx], J @ r, rtol=1e-8, atol=1e-9)
