"""The paper's joint trajectory, its two readings, saturation and analytic derivatives.

The paper (eq. after Table 1) prints

    q_d = A (1 - exp(-0.02 t^2) + Ci) + C (1 - exp(-2 t^3)) sin(w t),   A = B - Ci.

Read literally ("paper" form) the offset term is ``A * Ci``: q(0) = (B - Ci) Ci,
and the trajectory settles at A (1 + Ci), not at B, which defeats the stated
A = B - Ci. The bracket is misplaced: the intended form is

    q_d = A (1 - exp(-0.02 t^2)) + Ci + C (1 - exp(-2 t^3)) sin(w t),

which starts at Ci (q(0) = Ci, both ramps vanish at t = 0) and settles at
A + Ci = B, the mid-range the paper gives for each exercise. ``tests/test_model.py``
checks both properties. The intended form is the default; the printed one is
kept, as ``form="paper"``, to reproduce the paper's figures.

Model time is ``tau = max(t + t_shift, 0)``: ``t_shift > 0`` when the recording
starts after the motion's onset, ``< 0`` when it starts before (the joint rests
at its start value until the onset). All angles in radians, times in seconds.

Saturation: the paper's trajectories are held at the comfort limits. Fitting
uses a hard clip; everything that needs derivatives uses
:func:`smooth_saturation`, a C-infinity softplus saturation that never reaches
the limit (so the smooth reference stays inside the comfort range).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from elltio.fitting.errors import InputError

Form = Literal["intended", "paper"]
RAMP_A = 0.02  # the paper's offset ramp constant (1/s^2)
RAMP_B = 2.0  # the paper's amplitude ramp constant (1/s^3)
DEFAULT_SMOOTH_WIDTH = 0.02  # rad, width of the smooth saturation knee (about 1.1 deg)


@dataclass(frozen=True)
class TrajectoryParams:
    """Parameters of one joint's trajectory (radians, seconds).

    Attributes
    ----------
    B, C, Ci, omega
        Settling offset, amplitude, start value and angular frequency (rad/s).
    t_shift
        Model time at the recording's t = 0 (s).
    sat_low, sat_high
        Levels where the joint is held (rad), ``None`` when it never holds there.
    ramp_a, ramp_b
        The paper's ramp constants 0.02 and 2, fixed by default.
    form
        ``"intended"`` (default) or ``"paper"`` (the bracket as printed).
    """

    B: float
    C: float
    Ci: float
    omega: float
    t_shift: float = 0.0
    sat_low: float | None = None
    sat_high: float | None = None
    ramp_a: float = RAMP_A
    ramp_b: float = RAMP_B
    form: Form = "intended"

    @property
    def A(self) -> float:
        """The paper's A = B - Ci."""
        return self.B - self.Ci

    def with_(self, **changes: object) -> "TrajectoryParams":
        """A copy with some fields changed."""
        return replace(self, **changes)


def _offset_const(B: float, Ci: float, form: Form) -> float:
    if form == "intended":
        return Ci
    if form == "paper":
        return (B - Ci) * Ci
    raise InputError(f"form: expected 'intended' or 'paper', got {form!r}")


def model_time(t: np.ndarray, t_shift: float) -> np.ndarray:
    """Model time ``max(t + t_shift, 0)``."""
    return np.maximum(np.asarray(t, dtype=float) + t_shift, 0.0)


def paper_trajectory(
    t: np.ndarray,
    B: float,
    C: float,
    Ci: float,
    omega: float,
    t_shift: float = 0.0,
    ramp_a: float = RAMP_A,
    ramp_b: float = RAMP_B,
    form: Form = "intended",
) -> np.ndarray:
    """The paper's trajectory without saturation (a pure model function, lmfit style).

    Parameters
    ----------
    t
        Times (s).
    B, C, Ci, omega, t_shift, ramp_a, ramp_b, form
        See :class:`TrajectoryParams`.

    Returns
    -------
    numpy.ndarray
        q(t) in radians.
    """
    tau = model_time(t, t_shift)
    A = B - Ci
    ramp_off = 1.0 - np.exp(-ramp_a * tau**2)
    ramp_amp = 1.0 - np.exp(-ramp_b * tau**3)
    return A * ramp_off + _offset_const(B, Ci, form) + C * ramp_amp * np.sin(omega * tau)


def trajectory_derivatives(
    t: np.ndarray, p: TrajectoryParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unsaturated q, dq/dt and d2q/dt2, analytically (tested against central differences).

    Before the onset (``t + t_shift < 0``) the joint rests: derivatives are 0.
    """
    raw = np.asarray(t, dtype=float) + p.t_shift
    tau = np.maximum(raw, 0.0)
    a, b, w, A, C = p.ramp_a, p.ramp_b, p.omega, p.A, p.C
    e1 = np.exp(-a * tau**2)
    e2 = np.exp(-b * tau**3)
    s, c = np.sin(w * tau), np.cos(w * tau)
    q = A * (1.0 - e1) + _offset_const(p.B, p.Ci, p.form) + C * (1.0 - e2) * s
    r1 = 2 * a * tau * e1  # d/dtau (1 - e1)
    r1d = (2 * a - 4 * a * a * tau**2) * e1
    r2 = 3 * b * tau**2 * e2  # d/dtau (1 - e2)
    r2d = (6 * b * tau - 9 * b * b * tau**4) * e2
    qd = A * r1 + C * (r2 * s + (1.0 - e2) * w * c)
    qdd = A * r1d + C * (r2d * s + 2 * r2 * w * c - (1.0 - e2) * w * w * s)
    before = raw < 0
    if np.any(before):
        qd = np.where(before, 0.0, qd)
        qdd = np.where(before, 0.0, qdd)
    return q, qd, qdd


def hard_clip(q: np.ndarray, lo: float | None, hi: float | None) -> np.ndarray:
    """Clip at the saturation levels that exist (the model used for fitting)."""
    lo_v = -np.inf if lo is None else lo
    hi_v = np.inf if hi is None else hi
    return np.clip(q, lo_v, hi_v)


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def smooth_saturation(
    q: np.ndarray,
    lo: float | None,
    hi: float | None,
    width: float = DEFAULT_SMOOTH_WIDTH,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth (C-infinity) saturation and its first two derivatives with respect to q.

    ``s(q) = q - w softplus((q - hi)/w) + w softplus((lo - q)/w)``. It never
    exceeds ``hi`` nor falls below ``lo`` (softplus(x) > x; equality only by
    rounding, far outside), deviates from the hard clip by at most ``w ln 2``
    (at a limit) and from the identity by less than ``0.05 w`` three widths inside.

    Returns
    -------
    s, ds/dq, d2s/dq2
    """
    if width <= 0:
        raise InputError(f"width: expected a positive number of radians, got {width!r}")
    q = np.asarray(q, dtype=float)
    s = q.copy()
    d1 = np.ones_like(q)
    d2 = np.zeros_like(q)
    if hi is not None:
        x = (q - hi) / width
        sig = _sigmoid(x)
        s -= width * _softplus(x)
        d1 -= sig
        d2 -= sig * (1.0 - sig) / width
    if lo is not None:
        x = (lo - q) / width
        sig = _sigmoid(x)
        s += width * _softplus(x)
        d1 -= sig
        d2 += sig * (1.0 - sig) / width
    # Far outside, q - w softplus(x) rounds to a value one ulp past the limit:
    # clip it (a no-op mathematically, so the derivatives stand).
    s = hard_clip(s, lo, hi)
    return s, d1, d2


def evaluate(
    t: np.ndarray, p: TrajectoryParams, width: float = DEFAULT_SMOOTH_WIDTH
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothly saturated reference q, dq/dt, d2q/dt2 (for control and export).

    Chain rule: s' q' and s'' q'^2 + s' q''.
    """
    q, qd, qdd = trajectory_derivatives(t, p)
    if p.sat_low is None and p.sat_high is None:
        return q, qd, qdd
    s, d1, d2 = smooth_saturation(q, p.sat_low, p.sat_high, width)
    return s, d1 * qd, d2 * qd * qd + d1 * qdd


def clipped(t: np.ndarray, p: TrajectoryParams) -> np.ndarray:
    """Hard-clipped trajectory (the model fitted to recordings)."""
    q = paper_trajectory(t, p.B, p.C, p.Ci, p.omega, p.t_shift, p.ramp_a, p.ramp_b, p.form)
    return hard_clip(q, p.sat_low, p.sat_high)


#: The paper's exercises (intended form). Ci is not printed in the paper: both
#: exercises start from rest (Ci = 0: the shank hanging, the foot neutral), as a
#: sitting patient does. With Ci = 0 the printed and the intended readings give
#: the same trajectory, which is perhaps why the misprinted bracket went unnoticed;
#: tests of the two readings therefore use Ci != 0.
PAPER_EXERCISES: dict[str, dict[str, TrajectoryParams]] = {
    "exercise1": {
        "knee": TrajectoryParams(B=0.8, C=0.6, Ci=0.0, omega=2 * np.pi / 44.0, sat_high=np.radians(60.0)),
        "ankle": TrajectoryParams(B=0.0, C=0.2, Ci=0.0, omega=2 * np.pi / 44.0, sat_high=np.radians(2.0)),
    },
    "exercise2": {
        "knee": TrajectoryParams(B=0.65, C=0.45, Ci=0.0, omega=2 * np.pi / 6.155, sat_high=np.radians(60.0)),
        "ankle": TrajectoryParams(B=0.05, C=0.25, Ci=0.0, omega=2 * np.pi / 6.155, sat_high=np.radians(2.0)),
    },
}
EXERCISE_DURATION_S = {"exercise1": 500.0, "exercise2": 100.0}
