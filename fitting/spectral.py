"""Start values for the trajectory fit: the spectral peak and a 1-D search of omega.

Least squares on the paper's model converges only when the starting omega is
within about 4-6 % of the truth, so the fit starts here:

1. :func:`spectral_peak`: the fundamental's frequency from a Hann-windowed,
   zero-padded FFT with parabolic interpolation of the log-magnitude peak
   (evenly sampled data, block-averaged to a few thousand samples first), or
   from a Lomb-Scargle periodogram (uneven samples or gaps).
2. :func:`refine_omega`: variable projection. For a fixed omega the settled
   model ``B + a sin(wt) + b cos(wt)`` (plus an offset-ramp column) is linear,
   so the residual sum of squares is a function of omega alone. It is scanned
   on a grid of +-2 FFT bins (one numba pass per grid point) and polished with a
   bounded scalar search. Clipping keeps a signal periodic with the same
   period, so this stage needs no clip model (the estimator adds it next).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy.signal import lombscargle

from elltio.fitting.front_kernels import block_mean, max_step_deviation, vp_minimize
from elltio.fitting.lsq_kernels import vp_cost

FFT_TARGET_LEN = 4096  # evenly sampled data are block-averaged to about this many samples
LS_TARGET_LEN = 1000  # uneven data: Lomb-Scargle on about this many samples
LS_MAX_OMEGA = 2 * np.pi * 2.0  # rad/s: motions faster than 2 Hz are not exercises
SEARCH_TARGET_LEN = 1200  # samples kept for the 1-D omega search
MIN_DECIMATED_RATE_HZ = 5.0  # decimation never goes below this rate
SEARCH_HALF_WIDTH_BINS = 2.0
SEARCH_STEP_BINS = 0.2


@dataclass(frozen=True)
class SpectralPeak:
    """The fundamental found in a recording.

    Attributes
    ----------
    omega
        Angular frequency (rad/s).
    amplitude, phase, offset
        ``offset + amplitude * sin(omega * t + phase)`` fitted by least squares at ``omega``.
    method
        ``"fft"`` or ``"lomb-scargle"``.
    """

    omega: float
    amplitude: float
    phase: float
    offset: float
    method: str


def is_uniform(t: np.ndarray, tol: float = 0.05) -> bool:
    """True when every sample step is within ``tol`` (relative) of the median step."""
    t = np.ascontiguousarray(t, dtype=float)
    mean = float(t[-1] - t[0]) / (len(t) - 1)
    return bool(max_step_deviation(t) <= tol * mean)  # one pass, no temporaries


def decimation_stride(t: np.ndarray, target: int) -> int:
    """Stride that keeps about ``target`` samples and a rate of at least 5 Hz."""
    n = len(t)
    rate = (n - 1) / float(t[-1] - t[0])
    return int(max(1, min(n // target, rate // MIN_DECIMATED_RATE_HZ)))


def project_sinusoid(t: np.ndarray, q: np.ndarray, omega: float) -> tuple[float, float, float]:
    """Least-squares ``offset + amplitude sin(omega t + phase)``; returns (amplitude, phase, offset)."""
    X = np.column_stack([np.ones_like(t), np.sin(omega * t), np.cos(omega * t)])
    (off, a, b), *_ = np.linalg.lstsq(X, q, rcond=None)
    return float(np.hypot(a, b)), float(np.arctan2(b, a)), float(off)


def _parabolic(y: np.ndarray, k: int) -> float:
    """Vertex offset (in samples, within +-0.5) of the parabola through y[k-1..k+1]."""
    if k <= 0 or k >= len(y) - 1:
        return 0.0
    den = y[k - 1] - 2.0 * y[k] + y[k + 1]
    return 0.0 if den >= 0 else float(np.clip(0.5 * (y[k - 1] - y[k + 1]) / den, -0.5, 0.5))


@functools.lru_cache(maxsize=8)
def _hann(m: int) -> tuple[np.ndarray, float]:
    """The Hann window of ``m`` samples (read-only) and its sum: recordings share lengths."""
    w = np.hanning(m)
    w.flags.writeable = False
    return w, float(w.sum())


def _fft_peak(t: np.ndarray, q: np.ndarray) -> float:
    stride = decimation_stride(t, FFT_TARGET_LEN)
    m = len(q) // stride
    x = block_mean(np.ascontiguousarray(q, dtype=float), stride, m)  # block average: a low-pass anti-alias
    dt = float(t[stride] - t[0]) if m > 1 else float(t[1] - t[0])
    w, w_sum = _hann(m)
    x = (x - np.dot(w, x) / w_sum) * w
    pad = 4
    nfft = sfft.next_fast_len(pad * m, real=True)
    mag = np.abs(sfft.rfft(x, nfft))
    k_min = max(1, int(np.ceil(nfft / m)))  # at least one cycle in the record
    k = k_min + int(np.argmax(mag[k_min:]))
    if 0 < k < len(mag) - 1:  # the log-magnitude is needed at the peak and its neighbours only
        frac = _parabolic(np.log(mag[k - 1:k + 2] + 1e-300), 1)
    else:
        frac = 0.0
    return 2.0 * np.pi * (k + frac) / (nfft * dt)


def _lomb_peak(t: np.ndarray, q: np.ndarray) -> float:
    """Lomb-Scargle peak on a decimated copy, grid of half a bin up to min(Nyquist, 2 Hz)."""
    stride = max(1, len(t) // LS_TARGET_LEN)
    td, qd = t[::stride], q[::stride]
    T = float(td[-1] - td[0])
    bin_w = 2.0 * np.pi / T
    w_max = min(np.pi / float(np.median(np.diff(td))), LS_MAX_OMEGA)
    n_grid = int(min(4000, max(64, (w_max - bin_w) / (0.5 * bin_w))))
    grid = np.linspace(bin_w, w_max, n_grid)
    x = qd - np.polyval(np.polyfit(td - td[0], qd, 1), td - td[0])
    power = lombscargle(td, x, grid)
    k = int(np.argmax(power))
    step = grid[1] - grid[0]
    return float(grid[k] + _parabolic(np.log(power + 1e-300), k) * step)


def spectral_omega(t: np.ndarray, q: np.ndarray) -> float:
    """The fundamental's angular frequency (rad/s): FFT for even sampling, Lomb-Scargle otherwise.

    Parameters
    ----------
    t
        Strictly increasing times (s).
    q
        Joint angle (rad).
    """
    return _fft_peak(t, q) if is_uniform(t) else _lomb_peak(t, q)


def spectral_peak(t: np.ndarray, q: np.ndarray) -> SpectralPeak:
    """:func:`spectral_omega` plus the sinusoid fitted there (amplitude, phase, offset)."""
    uniform = is_uniform(t)
    omega = _fft_peak(t, q) if uniform else _lomb_peak(t, q)
    amp, phase, off = project_sinusoid(t, q, omega)
    return SpectralPeak(omega, amp, phase, off, "fft" if uniform else "lomb-scargle")


def _vp_cost(td: np.ndarray, qd: np.ndarray, ramp: np.ndarray, omegas: np.ndarray, uniform: bool) -> np.ndarray:
    """Residual sum of squares of [1, ramp, sin, cos] fitted at each omega.

    The 4 x 4 normal equations of every grid point are accumulated in one
    numba pass over the samples (:func:`elltio.fitting.lsq_kernels.vp_cost`; sines and
    cosines by block angle addition on an even grid).
    """
    return vp_cost(td, qd, ramp, np.ascontiguousarray(omegas, dtype=float), uniform)


def refine_omega(t: np.ndarray, q: np.ndarray, omega0: float, ramp_a: float) -> float:
    """Minimise the variable-projection residual over omega around ``omega0``.

    The grid spans +-2 bins of ``2 pi / T`` (never below one cycle per record);
    the best grid cell is polished by a bounded Brent search.

    Parameters
    ----------
    t, q
        Samples (s, rad).
    omega0
        Spectral start (rad/s).
    ramp_a
        The offset-ramp constant: a column ``exp(-ramp_a (t - t0)^2)`` absorbs
        the settling offset of a recording that starts at the onset.
    """
    per_period = 2.0 * np.pi / omega0 * (len(t) - 1) / float(t[-1] - t[0])  # samples per period
    stride = int(max(1, min(len(t) // SEARCH_TARGET_LEN, per_period // 12)))
    td, qd = np.ascontiguousarray(t[::stride]), np.ascontiguousarray(q[::stride])
    ramp = np.exp(-ramp_a * (td - td[0]) ** 2)
    uniform = is_uniform(td, 1e-9)
    bin_w = 2.0 * np.pi / float(t[-1] - t[0])
    lo = max(omega0 - SEARCH_HALF_WIDTH_BINS * bin_w, 0.5 * bin_w)
    hi = omega0 + SEARCH_HALF_WIDTH_BINS * bin_w
    grid = np.arange(lo, hi + 1e-12, SEARCH_STEP_BINS * bin_w)
    cost = _vp_cost(td, qd, ramp, grid, uniform)
    k = int(np.argmin(cost))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    if b <= a:
        return float(grid[k])
    # scipy's bounded Brent (minimize_scalar, xatol 1e-4 bin), compiled with the cost
    return float(vp_minimize(td, qd, ramp, uniform, float(a), float(b), 1e-4 * bin_w))
