"""Checks of a reference (t, q_d, qd_d, qdd_d) before it drives the closed loop.

A reference whose derivatives are not those of its positions cannot be tracked
by the adaptive controller: a hard-clipped trajectory differentiated by finite
differences has acceleration impulses at every clip (a prototype's adaptive loop
diverged on one). Two tests refuse such input:

- *smoothness*: peak |qdd_d| and peak jerk |diff(qdd_d)| / dt against limits far
  above the smooth model's (``[verification.reference_checks]``);
- *consistency*: over every window of ``consistency_window_s``, the change of
  q_d equals the integral of qd_d (trapezoid) and the change of qd_d the
  integral of qdd_d, within ``consistency_tol_deg`` (deg, deg/s).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from elltio.export.errors import InputError, RoughReference

JOINT_NAMES = ("knee", "ankle")
DEFAULT_CHECKS = {
    "max_acceleration_deg_s2": 3000.0,
    "max_jerk_deg_s3": 100000.0,
    "consistency_window_s": 1.0,
    "consistency_tol_deg": 0.05,
}


def check_shapes(t: Any, q_d: Any, qd_d: Any, qdd_d: Any) -> tuple[np.ndarray, ...]:
    """Arrays as float, shapes (N,) and (N, 2), finite, uniform time steps; returns them and dt."""
    t = np.asarray(t, dtype=float)
    arrays = []
    if t.ndim != 1 or t.size < 10:
        raise InputError(f"reference: t must be a 1-D array of at least 10 times, got shape {t.shape}")
    for name, a in (("q_d", q_d), ("qd_d", qd_d), ("qdd_d", qdd_d)):
        a = np.asarray(a, dtype=float)
        if a.shape != (t.size, 2):
            raise InputError(
                f"reference: {name} must have shape ({t.size}, 2) [knee, ankle], got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise InputError(f"reference: {name} has non-finite values (NaN or inf)")
        arrays.append(a)
    if not np.all(np.isfinite(t)):
        raise InputError("reference: t has non-finite values")
    steps = np.diff(t)
    dt = float(steps[0])
    if not dt > 0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise InputError(
            f"reference: t must be uniformly spaced (the control rate); steps range from "
            f"{steps.min():.6g} to {steps.max():.6g} s"
        )
    if not 20.0 <= 1.0 / dt <= 100000.0:
        raise InputError(f"reference: sampling rate {1.0 / dt:.6g} Hz is outside [20, 100000] Hz")
    return (t, *arrays, np.float64(dt))


def _window_mismatch(x: np.ndarray, xdot: np.ndarray, dt: float, window: int) -> float:
    """Largest |change of x - integral of xdot| over windows of ``window`` samples."""
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (xdot[1:] + xdot[:-1]) * dt)))
    drift = x - x[0] - integral
    w = min(window, x.size - 1)
    return float(np.max(np.abs(drift[w:] - drift[:-w])))


def check_reference(
    t: np.ndarray,
    q_d: np.ndarray,
    qd_d: np.ndarray,
    qdd_d: np.ndarray,
    checks: Mapping[str, Any] | None = None,
) -> dict[str, dict[str, float]]:
    """Refuse a reference with inconsistent or impulsive derivatives.

    Returns
    -------
    dict
        Per joint: ``peak_acceleration_deg_s2``, ``peak_jerk_deg_s3``,
        ``q_mismatch_deg``, ``qd_mismatch_deg_s`` (what was measured).

    Raises
    ------
    InputError
        Naming the joint, the quantity, its value and the limit in force.
    """
    cfg = {**DEFAULT_CHECKS, **dict(checks or {})}
    dt = float(t[1] - t[0])
    window = max(2, int(round(float(cfg["consistency_window_s"]) / dt)))
    out: dict[str, dict[str, float]] = {}
    hint = (
        "the derivatives look like finite differences of a hard-clipped trajectory; "
        "use the smooth reference (elltio.fitting.model.evaluate) or an exported table"
    )
    where = "[verification.reference_checks]"
    for j, name in enumerate(JOINT_NAMES):
        acc = math.degrees(float(np.max(np.abs(qdd_d[:, j]))))
        jerk = math.degrees(float(np.max(np.abs(np.diff(qdd_d[:, j]))) / dt))
        mq = math.degrees(_window_mismatch(q_d[:, j], qd_d[:, j], dt, window))
        mqd = math.degrees(_window_mismatch(qd_d[:, j], qdd_d[:, j], dt, window))
        out[name] = {
            "peak_acceleration_deg_s2": acc,
            "peak_jerk_deg_s3": jerk,
            "q_mismatch_deg": mq,
            "qd_mismatch_deg_s": mqd,
        }
        if acc > float(cfg["max_acceleration_deg_s2"]):
            raise RoughReference(
                f"reference: {name} acceleration reaches {acc:.4g} deg/s^2, above "
                f"{where} max_acceleration_deg_s2 = {cfg['max_acceleration_deg_s2']}: {hint}",
                name, "acceleration", acc, float(cfg["max_acceleration_deg_s2"]))
        if jerk > float(cfg["max_jerk_deg_s3"]):
            raise RoughReference(
                f"reference: {name} jerk reaches {jerk:.4g} deg/s^3, above "
                f"{where} max_jerk_deg_s3 = {cfg['max_jerk_deg_s3']}: {hint}",
                name, "jerk", jerk, float(cfg["max_jerk_deg_s3"]))
        tol = float(cfg["consistency_tol_deg"])
        if mq > tol:
            raise RoughReference(
                f"reference: {name} q_d is not the integral of qd_d (mismatch {mq:.4g} deg over "
                f"{cfg['consistency_window_s']} s, {where} consistency_tol_deg = {tol})", name, "q_d", mq, tol)
        if mqd > tol:
            raise RoughReference(
                f"reference: {name} qd_d is not the integral of qdd_d (mismatch {mqd:.4g} deg/s over "
                f"{cfg['consistency_window_s']} s, {where} consistency_tol_deg = {tol})", name, "qd_d", mqd, tol)
    return out
