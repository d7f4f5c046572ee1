"""A synthetic therapist: the paper's exercises as a human would demonstrate them.

No recording of the paper's volunteer is available, so the brace simulator and
the example sessions use this model of a human demonstration:

- the paper's trajectory (intended reading: ramps 0.02 and 2, offset B, start Ci,
  amplitude C, frequency w), but with a frequency that drifts by up to
  ``freq_drift`` (default +-5 %) and an amplitude by up to ``amp_drift``
  (default +-10 %) over the session, slowly and smoothly (a sum of three slow
  sinusoids with random phases, normalised to [-1, 1]);
- the joint held where the motion would leave its comfort range (a hard clip
  at the limits: the therapist holds the leg there);
- white measurement noise (``noise_rad``) and encoder quantisation
  (``lsb_rad``, 2 pi / 512 by default; 0 leaves it to the encoder model);
- a still pre-roll at the reference pose (``preroll_s``), for calibration;
- the hip static (the patient sits or stands still).

This module deliberately does not import the fitting stage (imports go one way);
it evaluates the paper's formula itself.
"""

from __future__ import annotations

import math

import numpy as np

from elltio.capture.config import comfort_limits
from elltio.capture.errors import ConfigError

LSB_RAD = 2 * math.pi / 512
#: (B, C, Ci, period_s) per joint and the session length, from the paper (Ci = 0: from rest).
EXERCISES: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "exercise1": {"knee": (0.8, 0.6, 0.0, 44.0), "ankle": (0.0, 0.2, 0.0, 44.0)},
    "exercise2": {"knee": (0.65, 0.45, 0.0, 6.155), "ankle": (0.05, 0.25, 0.0, 6.155)},
}
DURATION_S = {"exercise1": 500.0, "exercise2": 100.0}


def _slow_process(t: np.ndarray, duration: float, rng: np.random.Generator) -> np.ndarray:
    """A smooth random signal in [-1, 1] varying over the session's length."""
    out = np.zeros_like(t)
    for k in (1.0, 2.3, 3.7):
        out += np.sin(
            2 * math.pi * k * t / max(duration, 1.0) + rng.uniform(0, 2 * math.pi)
        ) / k
    peak = float(np.max(np.abs(out))) or 1.0
    return out / peak


def _ramped(tau: np.ndarray, B: float, C: float, Ci: float, phase: np.ndarray, amp: np.ndarray) -> np.ndarray:
    A = B - Ci
    return A * (1 - np.exp(-0.02 * tau**2)) + Ci + C * amp * (1 - np.exp(-2 * tau**3)) * np.sin(phase)


def generate(
    exercise: str = "exercise1",
    duration_s: float | None = None,
    rate_hz: float = 100.0,
    seed: int = 0,
    *,
    preroll_s: float = 0.0,
    freq_drift: float = 0.05,
    amp_drift: float = 0.10,
    noise_rad: float = 0.01,
    lsb_rad: float = LSB_RAD,
    clip: bool = True,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Simulate a therapist's demonstration of one of the paper's exercises.

    Parameters
    ----------
    exercise
        ``"exercise1"`` (knee extension with a hold, period 44 s) or
        ``"exercise2"`` (period 6.155 s).
    duration_s
        Length of the motion after the pre-roll; the paper's 500 s / 100 s by default.
    rate_hz
        Sample rate.
    seed
        Seed of the human variability and the noise.
    preroll_s
        Seconds held still at the reference pose (0 rad) before the motion.
    freq_drift, amp_drift
        Largest relative drift of the frequency and of the amplitude.
    noise_rad, lsb_rad
        White noise (rad, standard deviation) and quantisation step (0: none).
    clip
        Hold the joints at their comfort limits (the default limits of ``data/limits.toml``).

    Returns
    -------
    t, angles
        Times (s) from 0, and ``{"hip", "knee", "ankle"}`` angles in radians.
    """
    if exercise not in EXERCISES:
        raise ConfigError(f"exercise: expected one of {sorted(EXERCISES)}, got {exercise!r}")
    duration = DURATION_S[exercise] if duration_s is None else float(duration_s)
    if not duration > 0:
        raise ConfigError(f"duration: expected a positive number of seconds, got {duration_s!r}")
    rng = np.random.default_rng(seed)
    n = int(round((preroll_s + duration) * rate_hz))
    t = np.arange(n) / rate_hz
    tau = np.maximum(t - preroll_s, 0.0)
    freq = 1.0 + freq_drift * _slow_process(tau, duration, rng)
    limits = comfort_limits()
    angles: dict[str, np.ndarray] = {"hip": np.zeros(n)}
    phase = None
    for joint, (B, C, Ci, period) in EXERCISES[exercise].items():
        if phase is None:  # one therapist, one rhythm: both joints share the phase
            omega = 2 * math.pi / period
            phase = np.concatenate([[0.0], np.cumsum(omega * 0.5 * (freq[1:] + freq[:-1]) * np.diff(tau))])
        amp = 1.0 + amp_drift * _slow_process(tau, duration, rng)
        q = _ramped(tau, B, C, Ci, phase, amp)
        rng_lim = limits.get(joint)
        if clip and rng_lim is not None:
            q = np.clip(q, rng_lim[0], rng_lim[1])
        angles[joint] = q
    for joint in angles:
        noisy = angles[joint] + rng.normal(0.0, noise_rad, n) if noise_rad > 0 else angles[joint]
        angles[joint] = np.round(noisy / lsb_rad) * lsb_rad if lsb_rad > 0 else noisy
    return t, angles
