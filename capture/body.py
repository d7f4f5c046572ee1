"""The patient's body parameters (the paper's Table 1 fields) and where they come from.

The verification simulates the leg built from these (``export/plant/params.py``), so
the body travels with the recording: ``session.json`` -> the fit document (each session
entry: ``body``, ``body_source``, ``body_defaults``) -> the routine's provenance in
``trajectory.json`` -> the report. A recording without one (a bare CSV, a session
captured without ``--body``) is simulated as the paper's volunteer or as a body given on
the command line, never silently: :attr:`Body.source` says which, and
:meth:`Body.describe` is the line the commands print.

``--body`` is for a recording that has no body: it never replaces a recorded one (a
different value is refused; correct ``session.json`` instead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from elltio.capture.errors import SessionError
from elltio.capture.session import TABLE1_BODY

FROM_SESSION = "session.json"
FROM_COMMAND_LINE = "--body on the command line"
DEFAULT = "default: the paper's volunteer (Table 1), none recorded"
#: A fit document written by hand or before the source was recorded.
FROM_DOCUMENT = "the fit document"
#: Plausible ranges (SI), to catch a unit mistake (mm for m, g for kg) before it is simulated.
PLAUSIBLE = {
    "height_m": (0.8, 2.3),
    "mass_kg": (10.0, 250.0),
    "knee_height_m": (0.2, 0.8),
    "hip_height_m": (0.4, 1.4),
    "foot_length_m": (0.1, 0.4),
    "foot_width_m": (0.03, 0.2),
    "waist_diameter_m": (0.1, 2.5),
}
UNITS = {"mass_kg": "kg"}


def check_fields(body: Any, where: str) -> dict[str, float]:
    """Validate Table 1 fields: known keys, finite numbers in their plausible range.

    Raises
    ------
    SessionError
        Naming ``where``, the field, what was expected and what was found.
    """
    if not isinstance(body, Mapping):
        raise SessionError(f"{where}: expected a table of body parameters {list(TABLE1_BODY)}, found {body!r}")
    out: dict[str, float] = {}
    for key, value in body.items():
        if key not in TABLE1_BODY:
            raise SessionError(f"{where}.{key}: unknown body parameter; expected one of {list(TABLE1_BODY)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SessionError(f"{where}.{key}: expected a finite number (SI units), found {value!r}")
        lo, hi = PLAUSIBLE[key]
        if not lo <= value <= hi:
            raise SessionError(f"{where}.{key}: expected a value in [{lo:g}, {hi:g}] "
                               f"{UNITS.get(key, 'm')} (a unit mistake?), found {value!r}")
        out[key] = float(value)
    return out


@dataclass(frozen=True)
class Body:
    """The body simulated: all seven fields, where they came from, which were Table 1's.

    Attributes
    ----------
    values
        Every Table 1 field (SI units).
    source
        :data:`FROM_SESSION`, :data:`FROM_COMMAND_LINE`, :data:`DEFAULT` (or
        :data:`FROM_DOCUMENT` for a fit document that does not say).
    defaults
        The fields not given, taken from Table 1 (all of them for :data:`DEFAULT`).
    """

    values: dict[str, float]
    source: str
    defaults: tuple[str, ...] = ()

    @classmethod
    def of(cls, given: Mapping[str, float], source: str) -> "Body":
        """Complete ``given`` with Table 1 and record which fields were missing."""
        missing = tuple(k for k in TABLE1_BODY if k not in given)
        return cls({**TABLE1_BODY, **{k: float(v) for k, v in given.items()}}, source, missing)

    @property
    def is_default(self) -> bool:
        """True when nothing was recorded or given (the paper's volunteer)."""
        return self.source == DEFAULT

    def fields(self) -> dict[str, Any]:
        """``{"body", "body_source", "body_defaults"}``: what a fit entry and a provenance hold."""
        return {"body": dict(self.values), "body_source": self.source, "body_defaults": list(self.defaults)}

    def describe(self) -> str:
        """One line for people: the values simulated and where they come from."""
        v = self.values
        text = (f"body simulated ({self.source}): {v['mass_kg']:g} kg, height {v['height_m']:g} m, "
                f"knee height {v['knee_height_m']:g} m, foot length {v['foot_length_m']:g} m")
        partial = [k for k in self.defaults if not self.is_default]
        if partial:
            text += f"; Table 1 values for {', '.join(partial)}"
        return text


def volunteer() -> Body:
    """The paper's volunteer (Table 1), for a recording without a body: :data:`DEFAULT`."""
    return Body.of({}, DEFAULT)


def session_body(meta: Mapping[str, Any], where: str = "session.json") -> Body | None:
    """The body a ``session.json`` records (``None`` when it records none).

    Raises
    ------
    SessionError
        A malformed or implausible body.
    """
    body = meta.get("body")
    if body is None or body == {}:
        return None
    return Body.of(check_fields(body, f"{where}: body"), FROM_SESSION)


def recorded_body(entry: Mapping[str, Any], where: str) -> Body | None:
    """The body a fit entry or a provenance carries (``None`` when none or the default).

    Raises
    ------
    SessionError
        A malformed or implausible body.
    """
    body = entry.get("body")
    source = entry.get("body_source")
    if body is None or body == {} or source == DEFAULT:
        return None
    values = check_fields(body, f"{where}.body")
    defaults = entry.get("body_defaults")
    body_out = Body.of(values, str(source) if isinstance(source, str) and source else FROM_DOCUMENT)
    if isinstance(defaults, list) and all(isinstance(d, str) and d in TABLE1_BODY for d in defaults):
        body_out = Body(body_out.values, body_out.source, tuple(defaults))
    return body_out


def choose_body(recorded: Body | None, given: Mapping[str, Any] | None, where: str) -> Body:
    """The body to simulate: the recorded one, else ``--body``, else the paper's volunteer.

    Raises
    ------
    SessionError
        ``--body`` disagreeing with a recorded body (it would simulate another patient),
        or a malformed ``--body``.
    """
    values = check_fields(dict(given or {}), "--body") if given else {}
    if recorded is not None:
        differ = {k: v for k, v in values.items() if recorded.values.get(k) != v}
        if differ:
            shown = ", ".join(f"{k}={v:g}" for k, v in differ.items())
            known = ", ".join(f"{k}={recorded.values[k]:g}" for k in differ)
            raise SessionError(f"{where}: records a body ({recorded.source}: {known}); --body {shown} would "
                               "simulate another patient: --body is for a recording without a body "
                               "(correct session.json instead)")
        return recorded
    return Body.of(values, FROM_COMMAND_LINE) if values else volunteer()
