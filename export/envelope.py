"""The safety envelope: hard limits that no configuration file can widen.

A clinic file may narrow every limit (a patient's knee range ending at 45 deg, a
tighter tracking threshold); it may never widen these. They are constants of the
code, not of ``data/``, so a configuration cannot turn the safety gate off. A
configuration beyond them is refused as bad input (exit status 2) before anything
is built, simulated or written.

- Comfort ranges: the paper's, which ELLTIO's mechanical brakes enforce (knee q1 in
  [0, 60] deg, ankle q2 in [-14, 2] deg).
- Motion: 1.5x the default velocity limit, 2.5x the acceleration, 5x the jerk.
- Holds: a fitted hold is moved to its limit from at most 0.5 deg beyond it, and a
  swing without a hold from at most 3 deg (``export/holds.py``).
- Verification: RMS at most 2 deg, maximum error at most 5 deg, limit tolerance at
  most 1 deg, no torque saturation, a non-negative torque margin, the reference
  checks no looser than the defaults, at least one Monte-Carlo patient and a mass
  change of at least 1 kg.
"""

from __future__ import annotations

from typing import Any, Mapping

from elltio.export.errors import InputError

COMFORT_DEG = {"knee": (0.0, 60.0), "ankle": (-14.0, 2.0)}
MOTION_MAX = {"max_velocity_deg_s": 60.0, "max_acceleration_deg_s2": 200.0, "max_jerk_deg_s3": 2000.0}
HOLDS_MAX = {"hold_snap_deg": 0.5, "comfort_snap_deg": 3.0}
VERIFICATION_MAX = {"rms_max_deg": 2.0, "max_error_deg": 5.0, "limit_tolerance_deg": 1.0}
REFERENCE_CHECKS_MAX = {"max_acceleration_deg_s2": 3000.0, "max_jerk_deg_s3": 100000.0, "consistency_tol_deg": 0.05}
WHY = "a clinic file may narrow the safety envelope, never widen it"


def _value(table: Mapping[str, Any], key: str, where: str) -> float | None:
    if key not in table:
        return None
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where} {key}: expected a number, got {value!r}")
    return float(value)


def _at_most(table: Mapping[str, Any], limits: Mapping[str, float], where: str, out: list[str]) -> None:
    for key, ceiling in limits.items():
        value = _value(table, key, where)
        if value is not None and value > ceiling:
            out.append(f"{where} {key} = {value:g} is beyond the safety envelope (at most {ceiling:g})")


def _comfort(limits: Mapping[str, Any], out: list[str]) -> None:
    comfort = limits.get("comfort", {})
    for joint, (lo, hi) in COMFORT_DEG.items():
        table = comfort.get(joint, {})
        where = f"limits: [comfort.{joint}]"
        low, high = _value(table, "min_deg", where), _value(table, "max_deg", where)
        if low is not None and low < lo:
            out.append(f"{where} min_deg = {low:g} is beyond the safety envelope (at least {lo:g} deg: "
                       "ELLTIO's mechanical brakes)")
        if high is not None and high > hi:
            out.append(f"{where} max_deg = {high:g} is beyond the safety envelope (at most {hi:g} deg: "
                       "ELLTIO's mechanical brakes)")


def _verification(v: Mapping[str, Any], out: list[str]) -> None:
    _at_most(v, VERIFICATION_MAX, "verification:", out)
    _at_most(v.get("reference_checks", {}), REFERENCE_CHECKS_MAX, "verification: [reference_checks]", out)
    if v.get("allow_saturation", False) is not False:
        out.append("verification: allow_saturation must be false (a table that saturates the actuators is unsafe)")
    margin = _value(v, "torque_margin_min_nm", "verification:")
    if margin is not None and margin < 0:
        out.append(f"verification: torque_margin_min_nm = {margin:g} is beyond the safety envelope (at least 0)")
    scenarios = v.get("scenarios", {})
    patients = _value(scenarios.get("monte_carlo", {}), "patients", "verification: [scenarios.monte_carlo]")
    if patients is not None and patients < 1:
        out.append("verification: [scenarios.monte_carlo] patients must be at least 1")
    deltas = scenarios.get("mass_change", {}).get("delta_kg", [1.0])
    if not isinstance(deltas, list) or not deltas or max(abs(float(d)) for d in deltas) < 1.0:
        out.append(f"verification: [scenarios.mass_change] delta_kg = {deltas!r} must include a change of "
                   "at least 1 kg (the paper's experiment)")


def check_envelope(config: Mapping[str, Any]) -> None:
    """Refuse a configuration that widens the safety envelope.

    Parameters
    ----------
    config
        The configuration in force (:func:`elltio.capture.config.load_config`).

    Raises
    ------
    InputError
        Naming every value beyond the envelope, with its ceiling.
    """
    out: list[str] = []
    limits = config.get("limits", {})
    _comfort(limits, out)
    motion = limits.get("motion", {})
    _at_most(motion, HOLDS_MAX, "limits: [motion]", out)
    hold_margin = _value(motion, "hold_margin_deg", "limits: [motion]")
    if hold_margin is not None and hold_margin < 0:
        out.append(f"limits: [motion] hold_margin_deg = {hold_margin:g} must not be negative")
    for joint in COMFORT_DEG:
        _at_most(motion.get(joint, {}), MOTION_MAX, f"limits: [motion.{joint}]", out)
    _verification(config.get("verification", {}), out)
    if out:
        raise InputError("; ".join(out) + f" ({WHY})")
