"""The smooth reference of one session of a fit document (the fitting stage's JSON).

``{"sessions": [{"source": ..., "exercise": ..., "joints": {"knee": {"B", "C", "Ci",
"omega", "t_shift", "sat_low", "sat_high", "form", ...}, "ankle": {...}}}]}``.

- A joint given as ``{"static": true, "mean": ...}`` is held at its mean.
- A joint missing from the session is held at 0 rad (noted in the result); a
  session without either joint is refused.
- Duration: ``[verification] duration_s`` when positive, otherwise the paper's
  duration of the session's exercise (500 s / 100 s), otherwise 100 s.
- The reference is :func:`fitting.model.evaluate` at the controller's rate.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from export.errors import InputError
from export.refcheck import JOINT_NAMES
from fitting.model import EXERCISE_DURATION_S, TrajectoryParams, evaluate

DEFAULT_DURATION_S = 100.0
_REQUIRED = ("B", "C", "Ci", "omega")


def _optional_float(value: Any, where: str, key: str) -> float | None:
    if value is None:
        return None
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: field {key!r} must be a number or null, got {value!r}") from exc


def joint_params(joint: Mapping[str, Any], where: str) -> TrajectoryParams:
    """:class:`TrajectoryParams` from a fit's joint entry (radians, seconds)."""
    missing = [k for k in _REQUIRED if k not in joint]
    if missing:
        raise InputError(f"{where}: missing field(s) {missing}; expected {list(_REQUIRED)} (radians, rad/s)")
    values = {}
    for key in _REQUIRED + ("t_shift",):
        v = _optional_float(joint.get(key, 0.0), where, key)
        values[key] = 0.0 if v is None else v
    form = str(joint.get("form", "intended"))
    if form not in ("intended", "paper"):
        raise InputError(f"{where}: field 'form' must be 'intended' or 'paper', got {form!r}")
    if not values["omega"] > 0:
        raise InputError(f"{where}: field 'omega' must be > 0 rad/s, got {values['omega']!r}")
    return TrajectoryParams(
        B=values["B"], C=values["C"], Ci=values["Ci"], omega=values["omega"], t_shift=values["t_shift"],
        sat_low=_optional_float(joint.get("sat_low"), where, "sat_low"),
        sat_high=_optional_float(joint.get("sat_high"), where, "sat_high"),
        form=form,  # type: ignore[arg-type]
    )


def _duration(session: Mapping[str, Any], vcfg: Mapping[str, Any]) -> float:
    d = float(vcfg.get("duration_s", 0.0) or 0.0)
    if d > 0:
        return d
    return float(EXERCISE_DURATION_S.get(str(session.get("exercise")), DEFAULT_DURATION_S))


def reference_from_fit(
    fit_json: Mapping[str, Any], session_index: int, config: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str], dict[str, Any] | None]:
    """``t, q_d, qd_d, qdd_d, notes, body`` for one session of a fit document.

    Raises
    ------
    InputError
        No such session, no knee and no ankle, or a malformed joint entry.
    """
    sessions = fit_json.get("sessions") if isinstance(fit_json, Mapping) else None
    if not isinstance(sessions, list) or not sessions:
        raise InputError("fit: expected {'sessions': [...]} with at least one session")
    if not 0 <= session_index < len(sessions):
        raise InputError(f"fit: session index {session_index} out of range (0..{len(sessions) - 1})")
    session = sessions[session_index]
    src = f"fit: session {session_index} ({session.get('source', '?')})"
    joints = session.get("joints")
    if not isinstance(joints, Mapping) or not any(j in joints for j in JOINT_NAMES):
        raise InputError(f"{src}: no 'knee' or 'ankle' in 'joints'; nothing to verify")
    rate = float(config["controller"].get("rate_hz", 1000.0))
    duration = _duration(session, config["verification"])
    t = np.arange(int(round(duration * rate))) / rate
    arrays = [np.zeros((t.size, 2)) for _ in range(3)]
    notes: list[str] = []
    for j, name in enumerate(JOINT_NAMES):
        entry = joints.get(name)
        if entry is None:
            notes.append(f"{name}: not in the fit, held at 0 rad")
            continue
        if not isinstance(entry, Mapping):
            raise InputError(f"{src}: joint {name!r} must be an object, got {entry!r}")
        if entry.get("static"):
            arrays[0][:, j] = float(entry.get("mean", 0.0))
            notes.append(f"{name}: static in the fit, held at its mean")
            continue
        q, qd, qdd = evaluate(t, joint_params(entry, f"{src}: joint {name!r}"))
        arrays[0][:, j], arrays[1][:, j], arrays[2][:, j] = q, qd, qdd
    body = session.get("body") if isinstance(session.get("body"), Mapping) else None
    return t, arrays[0], arrays[1], arrays[2], notes, body
