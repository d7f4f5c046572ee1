"""The fundamental: the period a recording repeats with, never one of its harmonics.

The spectrum's highest peak is not always the fundamental. A walking knee bends
twice per stride (the stance bump and the swing), a walking ankle too, and their
second harmonic can carry more power than the stride's own frequency: a fit started
there locks on half the stride. The check here asks the data themselves: a signal
repeats with its period, so its autocorrelation at a lag of one period is close to
1, and at half a period it is not (a stride shifted by half a stride does not match
itself).

Candidates ``P/2, P, 2P, 3P`` around the spectral period ``P`` are scored by the
largest autocorrelation (of the detrended, decimated copy, each lag normalised by its overlap) within +-10 % of each lag, a
lag being a candidate only when the recording holds at least two of it. The
fundamental is the shortest candidate that repeats (autocorrelation at least
:data:`REPEATS_ACF`) as well as the best one does (within :data:`TIE_ACF`): a
harmonic fails at its own lag, a subharmonic ties with the fundamental and the
shorter wins. A recording in which no candidate repeats (fewer than two similar
cycles) has no fundamental to fit: :class:`~elltio.fitting.errors.NotFittable`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import fft as sfft

from elltio.fitting.errors import NotFittable
from elltio.fitting.front_kernels import interp_detrend, overlap_normalise
from elltio.fitting.spectral import refine_omega, spectral_omega

MULTIPLES = (0.5, 1.0, 2.0, 3.0)
#: A lag at which the signal's autocorrelation reaches this repeats it.
REPEATS_ACF = 0.6
#: Candidates within this much of the best autocorrelation tie (the shortest wins).
TIE_ACF = 0.1
#: Below this nothing repeats: the recording holds no two alike cycles.
NO_REPEAT_ACF = 0.3
SEARCH_WIDTH = 0.10
TARGET_LEN = 4000
SAMPLES_PER_SHORTEST = 16


@dataclass
class Fundamental:
    """The outcome of the check.

    Attributes
    ----------
    period_s
        The fundamental period (s): the lag where the chosen candidate's
        autocorrelation peaks.
    acf
        The autocorrelation there.
    spectral_period_s
        The spectrum's period the check started from.
    candidates
        ``{multiple: (lag_s, acf)}`` for each candidate the recording is long enough for.
    """

    period_s: float
    acf: float
    spectral_period_s: float
    candidates: dict[float, tuple[float, float]] = field(default_factory=dict)

    @property
    def changed(self) -> bool:
        """True when the spectral peak was a harmonic (or subharmonic) of the fundamental."""
        return abs(self.period_s / self.spectral_period_s - 1.0) > 0.25

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the period, its autocorrelation, the candidates, what the spectrum said."""
        return {
            "period_s": self.period_s,
            "acf": self.acf,
            "spectral_period_s": self.spectral_period_s,
            "changed": self.changed,
            "candidates": [{"multiple": m, "lag_s": lag, "acf": a} for m, (lag, a) in sorted(self.candidates.items())],
            "method": "autocorrelation at P/2, P, 2P, 3P of the spectral period P",
        }


def _uniform_copy(t: np.ndarray, q: np.ndarray, shortest_s: float) -> tuple[np.ndarray, float]:
    """An evenly sampled, block-averaged copy (linear interpolation over gaps)."""
    dt = float(t[-1] - t[0]) / (len(t) - 1)
    step = max(dt, float(t[-1] - t[0]) / TARGET_LEN)
    step = min(step, max(dt, shortest_s / SAMPLES_PER_SHORTEST))
    grid = np.arange(t[0], t[-1], step)
    return interp_detrend(grid, np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(q, dtype=float)), step


def _acf(x: np.ndarray, max_lag: int | None = None) -> np.ndarray:
    """Autocorrelation at every lag up to ``max_lag`` (at most, and by default, half the length;
    one FFT), each lag normalised by the energies of its two overlapping stretches (a
    correlation coefficient of detrended data)."""
    n = len(x)
    max_lag = n // 2 if max_lag is None else min(max_lag, n // 2)
    size = sfft.next_fast_len(n + max_lag + 1, real=True)  # zero padding: no wrap-around up to max_lag
    spec = sfft.rfft(x, size)
    raw = sfft.irfft(spec.real**2 + spec.imag**2, size)
    return overlap_normalise(raw, x, max_lag)  # lag k over sqrt(sum x[:n-k]^2 * sum x[k:]^2)


def _acf_near(acf: np.ndarray, step: float, lag_s: float) -> tuple[float, float]:
    """Largest autocorrelation at lags within +-10 % of ``lag_s``: (lag_s, acf)."""
    lo = max(1, int(np.floor(lag_s * (1 - SEARCH_WIDTH) / step)))
    hi = min(len(acf) - 1, int(np.ceil(lag_s * (1 + SEARCH_WIDTH) / step)))
    if hi < lo:
        return lag_s, -1.0
    k = lo + int(np.argmax(acf[lo : hi + 1]))
    return k * step, float(acf[k])


def find_fundamental(t: np.ndarray, q: np.ndarray, omega: float) -> Fundamental:
    """Check a spectral frequency against the recording's own repetition.

    Parameters
    ----------
    t, q
        Samples (s, rad), checked already (finite, increasing).
    omega
        The spectral estimate (rad/s).

    Returns
    -------
    Fundamental

    Raises
    ------
    NotFittable
        When no candidate repeats (autocorrelation below :data:`NO_REPEAT_ACF`).
    """
    period = 2.0 * np.pi / omega
    duration = float(t[-1] - t[0])
    x, step = _uniform_copy(t, q, MULTIPLES[0] * period)
    acf = _acf(x, int(np.ceil(max(MULTIPLES) * period * (1 + SEARCH_WIDTH) / step)))  # the lags searched
    cands: dict[float, tuple[float, float]] = {}
    for m in MULTIPLES:
        lag = m * period
        if lag * (1 - SEARCH_WIDTH) <= duration / 2 and lag > 2 * step:
            cands[m] = _acf_near(acf, step, lag)
    if not cands:
        raise NotFittable(f"the recording ({duration:.3g} s) is shorter than two periods of {period:.3g} s")
    best = max(a for _, a in cands.values())
    if best < NO_REPEAT_ACF:
        listing = ", ".join(f"{lag:.3g} s: {a:.2f}" for _, (lag, a) in sorted(cands.items()))
        raise NotFittable(
            f"the motion does not repeat within the recording ({duration:.3g} s): autocorrelation at most "
            f"{best:.2f} at the candidate periods ({listing}); a fit needs at least two alike cycles"
        )
    ok = [m for m, (_, a) in sorted(cands.items()) if a >= max(REPEATS_ACF, best - TIE_ACF)]
    chosen = ok[0] if ok else max(cands, key=lambda m: cands[m][1])
    lag, acf = cands[chosen]
    return Fundamental(float(lag), float(acf), float(period), cands)


def fundamental_omega(t: np.ndarray, q: np.ndarray, ramp_a: float, min_cycles: float,
                      omega_hint: float | None = None) -> tuple[float, Fundamental]:
    """The fit's starting omega: spectral peak, 1-D search, then the fundamental check.

    When the spectral peak is a harmonic, the 1-D search (:func:`elltio.fitting.spectral.refine_omega`)
    is redone from the fundamental the autocorrelation found. ``omega_hint`` replaces the
    spectral peak as the start (the rhythm another joint of the recording shows).

    Raises
    ------
    NotFittable
        Fewer than ``min_cycles`` cycles of the fundamental, or no repetition at all.
    """
    duration = float(t[-1] - t[0])
    omega = refine_omega(t, q, spectral_omega(t, q) if omega_hint is None else omega_hint, ramp_a)
    _enough(omega, duration, min_cycles)
    check = find_fundamental(t, q, omega)
    if check.changed:
        w0 = 2.0 * np.pi / check.period_s
        _enough(w0, duration, min_cycles, " of the fundamental (the spectrum's peak is a harmonic)")
        w = refine_omega(t, q, w0, ramp_a)
        omega = w if abs(w / w0 - 1.0) < SEARCH_WIDTH else w0
    return omega, check


def _enough(omega: float, duration: float, min_cycles: float, what: str = "") -> None:
    cycles = omega * duration / (2.0 * np.pi)
    if cycles < min_cycles:
        raise NotFittable(f"found {cycles:.1f} cycles{what} over {duration:.1f} s, need at least {min_cycles:g}",
                          2.0 * np.pi / omega)
