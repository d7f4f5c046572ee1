"""The ``--body KEY=VALUE`` option shared by capture, run, export, verify and batch."""

from __future__ import annotations

from typing import Any, Mapping

from elltio.capture.errors import ConfigError

BODY_HELP = ("Body parameter KEY=VALUE of the paper's Table 1, SI units (mass_kg=70, height_m=1.75, "
             "knee_height_m, hip_height_m, foot_length_m, foot_width_m, waist_diameter_m); repeat for each.")
#: run, export, verify, batch: the body is the recording's; --body only stands in for a missing one.
SIMULATED_BODY_HELP = BODY_HELP + (" For a recording without a body (a bare CSV, a session captured without "
                                   "--body); default: the paper's volunteer. Never replaces a recorded body.")


def parse_body(values: list[str]) -> dict[str, float]:
    """``["mass_kg=70", ...]`` -> ``{"mass_kg": 70.0}``.

    Raises
    ------
    ConfigError
        An item that is not ``KEY=VALUE`` with a number (exit status 2).
    elltio.capture.errors.SessionError
        An unknown key or an implausible value (:func:`elltio.capture.body.check_fields`).
    """
    from elltio.capture.body import check_fields  # the stage loads when a command runs

    out: dict[str, float] = {}
    for item in values:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--body {item!r}: expected KEY=VALUE, e.g. mass_kg=70")
        try:
            out[key.strip()] = float(value)
        except ValueError as exc:
            raise ConfigError(f"--body {item!r}: expected a number after '=', got {value!r}") from exc
    return check_fields(out, "--body")


def body_line(fields: Mapping[str, Any]) -> str:
    """The line naming the body simulated and its source, from ``{"body", "body_source", "body_defaults"}``."""
    from elltio.capture.body import Body

    defaults = tuple(fields.get("body_defaults") or ())
    return Body(dict(fields.get("body") or {}), str(fields.get("body_source")), defaults).describe()
