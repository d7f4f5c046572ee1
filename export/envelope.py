"""The safety envelope: hard limits that no configuration file can widen.

A clinic file may narrow every limit (a patient's knee range ending at 45 deg, a
tighter tracking threshold, a weaker motor force); it may never widen these. They are
constants of the code, not of ``data/``, so a configuration cannot turn the safety gate
off. A configuration beyond them is refused as bad input (exit status 2) before anything
is built, simulated or written. :func:`check_envelope` first checks the configuration
against its schema (:mod:`elltio.capture.config_check`: every key known, every value
typed, finite, in its physical range), so NaN, which every comparison lets through,
never reaches the comparisons below.

- Comfort ranges: the paper's, which ELLTIO's mechanical brakes enforce (knee q1 in
  [0, 60] deg, ankle q2 in [-14, 2] deg).
- Actuators: the hardware's rating (:data:`ACTUATORS_RATED`, the values of
  ``data/exoskeleton.toml``). A clinic file may lower a motor force or a lever arm, or
  raise a nut mass or the knee's lever angle beta, each of which lowers the torque the
  verification allows (eqs. 12-13: ``fa = fm ml / (ml + mn)``, ``tau_knee = fa OA
  cos(beta)``, ``tau_ankle = fa d1``); never the other way.
- Motion: 1.5x the default velocity limit, 2.5x the acceleration, 5x the jerk.
- Holds: a fitted hold is moved to its limit from at most 0.5 deg beyond it, and a
  swing without a hold from at most 3 deg (``export/routine/holds.py``).
- Verification: RMS at most 2 deg, maximum error at most 5 deg, limit tolerance at
  most 1 deg, no torque saturation, a non-negative torque margin, the reference
  checks no looser than the defaults, at least one Monte-Carlo patient and a mass
  change of at least 1 kg, made between a quarter and three quarters of the run, and
  re-convergence within 0.1 deg over at least the last 10 % of the run after it.
- The RMS window: the adaptation transient left out of the RMS lasts at most 60 s and
  at most half of the run, so the RMS always covers at least half of it.

:func:`config_number` is the one reader of a configured number the rooms keep as a
second guard after the schema (a table built in code, a test's configuration).
"""

from __future__ import annotations

import math

from pathlib import Path
from typing import Any, Mapping

from elltio.capture.config import load_config, origin_of
from elltio.capture.config_check import Origin, problem, refusal, validate_config
from elltio.export.errors import InputError

COMFORT_DEG = {"knee": (0.0, 60.0), "ankle": (-14.0, 2.0)}
MOTION_MAX = {"max_velocity_deg_s": 60.0, "max_acceleration_deg_s2": 200.0, "max_jerk_deg_s3": 2000.0}
HOLDS_MAX = {"hold_snap_deg": 0.5, "comfort_snap_deg": 3.0}
VERIFICATION_MAX = {"rms_max_deg": 2.0, "max_error_deg": 5.0, "limit_tolerance_deg": 1.0,
                    "transient_s": 60.0, "max_transient_fraction": 0.5, "reconverge_tol_deg": 0.1}
VERIFICATION_MIN = {"torque_margin_min_nm": 0.0, "settle_fraction": 0.1}
REFERENCE_CHECKS_MAX = {"max_acceleration_deg_s2": 3000.0, "max_jerk_deg_s3": 100000.0, "consistency_tol_deg": 0.05}
MASS_CHANGE_AT = (0.25, 0.75)
#: The actuators' rated values (the hardware of ``data/exoskeleton.toml``): the torque a
#: verification may allow rises with the first list of keys and falls with the second.
ACTUATORS_RATED = {
    "knee": {"max_motor_force_n": 250.0, "lever_oa_m": 0.075, "nut_mass_kg": 0.08, "beta_deg": 15.0},
    "ankle": {"max_motor_force_n": 200.0, "lever_d1_m": 0.05, "nut_mass_kg": 0.08},
}
RAISE_TORQUE = ("max_motor_force_n", "lever_oa_m", "lever_d1_m")
LOWER_TORQUE = ("nut_mass_kg", "beta_deg")
WHY = "the safety envelope: a clinic file may narrow it, never widen it"

class _Checker:
    """Collects one line per value beyond the envelope."""

    def __init__(self, config: Mapping[str, Any], origin: Origin) -> None:
        self.config, self.origin, self.lines = config, origin, []

    def table(self, *path: str) -> Mapping[str, Any]:
        out: Any = self.config
        for key in path:
            out = out.get(key, {}) if isinstance(out, Mapping) else {}
        return out if isinstance(out, Mapping) else {}

    def say(self, path: tuple[str, ...], expected: str, found: Any) -> None:
        self.lines.append(problem(self.origin, path, f"{expected} ({WHY})", f"{found:g}" if isinstance(found, float) else repr(found)))

    def at_most(self, path: tuple[str, ...], ceilings: Mapping[str, float], why: str = "") -> None:
        table = self.table(*path)
        for key, ceiling in ceilings.items():
            if key in table and float(table[key]) > ceiling:
                self.say((*path, key), f"at most {ceiling:g}{why}", float(table[key]))

    def at_least(self, path: tuple[str, ...], floors: Mapping[str, float], why: str = "") -> None:
        table = self.table(*path)
        for key, floor in floors.items():
            if key in table and float(table[key]) < floor:
                self.say((*path, key), f"at least {floor:g}{why}", float(table[key]))


def _comfort(c: _Checker) -> None:
    brakes = " deg, ELLTIO's mechanical brakes"
    for joint, (lo, hi) in COMFORT_DEG.items():
        c.at_least(("limits", "comfort", joint), {"min_deg": lo}, brakes)
        c.at_most(("limits", "comfort", joint), {"max_deg": hi}, brakes)


def _actuators(c: _Checker) -> None:
    rated = ", the actuator's rating"
    for joint, values in ACTUATORS_RATED.items():
        path = ("exoskeleton", "sea", joint)
        c.at_most(path, {k: v for k, v in values.items() if k in RAISE_TORQUE}, rated)
        c.at_least(path, {k: v for k, v in values.items() if k in LOWER_TORQUE}, rated)


def _verification(c: _Checker) -> None:
    v = c.table("verification")
    c.at_most(("verification",), VERIFICATION_MAX)
    c.at_least(("verification",), VERIFICATION_MIN)
    c.at_most(("verification", "reference_checks"), REFERENCE_CHECKS_MAX)
    if v.get("allow_saturation", False) is not False:
        c.say(("verification", "allow_saturation"), "false (a table that saturates the actuators is unsafe)",
              v.get("allow_saturation"))
    c.at_least(("verification", "scenarios", "monte_carlo"), {"patients": 1}, " simulated patient")
    mass = c.table("verification", "scenarios", "mass_change")
    deltas = mass.get("delta_kg", [1.0])
    if not deltas or max(abs(float(d)) for d in deltas) < 1.0:
        c.say(("verification", "scenarios", "mass_change", "delta_kg"),
              "a change of at least 1 kg among them (the paper's experiment)", deltas)
    c.at_least(("verification", "scenarios", "mass_change"), {"at_fraction": MASS_CHANGE_AT[0]}, " of the run")
    c.at_most(("verification", "scenarios", "mass_change"), {"at_fraction": MASS_CHANGE_AT[1]}, " of the run")


def check_envelope(config: Mapping[str, Any], origin: Origin | None = None) -> None:
    """Refuse a configuration that breaks its schema or widens the safety envelope.

    Parameters
    ----------
    config
        The configuration in force (:func:`elltio.capture.config.load_config`).
    origin
        Names the file a key comes from (:func:`elltio.capture.config.origin_of`).

    Raises
    ------
    elltio.capture.errors.ConfigError
        The schema's problems (:func:`elltio.capture.config_check.validate_config`).
    InputError
        Every value beyond the envelope, one line each: file, key, expected, found.
    """
    name = origin or (lambda _path: "configuration")
    validate_config(dict(config), name)
    c = _Checker(config, name)
    _comfort(c)
    _actuators(c)
    c.at_most(("limits", "motion"), HOLDS_MAX, " deg")
    for joint in COMFORT_DEG:
        c.at_most(("limits", "motion", joint), MOTION_MAX)
    _verification(c)
    if c.lines:
        raise InputError(refusal(c.lines, "value beyond the safety envelope", "values beyond the safety envelope"))


def load_checked_config(clinic_file: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """The configuration in force, checked against the schema and the envelope.

    Every command that reads a configuration loads it through this before any work.

    Raises
    ------
    elltio.capture.errors.ConfigError, InputError
        One line per problem, naming the file (the clinic file or ``data/<section>.toml``).
    """
    config = load_config(clinic_file)
    check_envelope(config, origin_of(clinic_file))
    return config


def config_number(table: Mapping[str, Any], key: str, where: str, *, at_least: float | None = None,
                  above: float | None = None) -> float:
    """``table[key]`` as a finite float, ``>= at_least`` and ``> above`` when given.

    ``where`` names the table for the message, e.g. ``"exoskeleton: [links.shank]"``.

    Raises
    ------
    InputError
        The key is missing, not a number, not finite or out of its bound (naming each).
    """
    try:
        value = float(table[key])
    except KeyError as exc:
        raise InputError(f"{where} needs {key!r}") from exc
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where} {key} must be a number, got {table[key]!r}") from exc
    if not math.isfinite(value):
        raise InputError(f"{where} {key} must be a finite number, got {value!r}")
    if at_least is not None and value < at_least:
        raise InputError(f"{where} {key} must be >= {at_least:g}, got {value!r}")
    if above is not None and value <= above:
        raise InputError(f"{where} {key} must be > {above:g}, got {value!r}")
    return value
