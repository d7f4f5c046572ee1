"""The smooth reference of one session of a fit document (the fitting stage's JSON).

``{"sessions": [{"source": ..., "exercise": ..., "joints": {"knee": {"B", "C", "Ci",
"omega", "t_shift", "sat_low", "sat_high", "form", ...}, "ankle": {...}}}]}``.

- A joint given as ``{"static": true, "mean": ...}`` is held at its mean.
- A joint missing from the session is held at 0 rad (noted in the result); a
  session without either joint is refused.
- Duration: ``[verification] duration_s`` when positive, otherwise the paper's
  duration of the session's exercise (500 s / 100 s), otherwise 100 s.
- When both the knee and the ankle are fitted, the reference is the routine that
  ``elltio export`` would build from the session (:func:`elltio.export.routine.build.build_routine`:
  approach from rest, warm-up, repetitions covering the duration, stop), in its
  continuous form at the controller's rate: what the exoskeleton would run. The
  paper's raw trajectory is not verified as such: for exercise 2 its warm-up takes
  the knee to -13 deg, outside the comfort range, and the routine does not run it.
- Otherwise (a joint static or missing) it is :func:`elltio.fitting.model.evaluate` of each
  fitted joint at the controller's rate.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from elltio.export.errors import InputError
from elltio.export.routine.fitinput import params_from_entry
from elltio.export.routine.motion import motion_limits
from elltio.export.control.refcheck import JOINT_NAMES
from elltio.export.routine.build import build_routine
from elltio.fitting.model import EXERCISE_DURATION_S, TrajectoryParams, evaluate

DEFAULT_DURATION_S = 100.0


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
    if not isinstance(session, Mapping):
        raise InputError(f"fit: sessions[{session_index}]: expected an object with 'joints', got {session!r}")
    src = f"fit: session {session_index} ({session.get('source', '?')})"
    joints = session.get("joints")
    if not isinstance(joints, Mapping) or not any(j in joints for j in JOINT_NAMES):
        raise InputError(f"{src}: no 'knee' or 'ankle' in 'joints'; nothing to verify")
    rate = float(config["controller"].get("rate_hz", 1000.0))
    duration = _duration(session, config["verification"])
    body = session.get("body") if isinstance(session.get("body"), Mapping) else None
    held: dict[str, float] = {}
    notes: list[str] = []
    params: dict[str, TrajectoryParams] = {}
    for name in JOINT_NAMES:
        entry = joints.get(name)
        if entry is None:
            held[name] = 0.0
            notes.append(f"{name}: not in the fit, held at 0 rad")
        elif not isinstance(entry, Mapping):
            raise InputError(f"{src}: joint {name!r} must be an object, got {entry!r}")
        elif entry.get("static"):
            held[name] = float(entry.get("mean", 0.0))
            notes.append(f"{name}: static in the fit, held at its mean")
        else:
            params[name] = params_from_entry(entry, f"{src}: joint {name!r}")
    if not held:
        t, arrays, more = _routine_reference(params, duration, rate, config)
        return t, arrays[0], arrays[1], arrays[2], notes + more, body
    t = np.arange(int(round(duration * rate))) / rate
    arrays = [np.zeros((t.size, 2)) for _ in range(3)]
    for j, name in enumerate(JOINT_NAMES):
        if name in held:
            arrays[0][:, j] = held[name]
        else:
            arrays[0][:, j], arrays[1][:, j], arrays[2][:, j] = evaluate(t, params[name])
    return t, arrays[0], arrays[1], arrays[2], notes, body


def _routine_reference(
    params: dict[str, TrajectoryParams], duration: float, rate: float, config: Mapping[str, Any]
) -> tuple[np.ndarray, list[np.ndarray], list[str]]:
    """The continuous routine ``elltio export`` builds, repetitions covering ``duration``."""
    repetitions = max(2, math.ceil(duration * params["knee"].omega / (2 * math.pi)))
    routine = build_routine(params, motion_limits(dict(config)), repetitions=repetitions, sets=1)
    t = np.arange(int(round(routine.duration_s * rate))) / rate
    values = routine.continuous(t)
    arrays = [np.stack([values[name][k] for name in JOINT_NAMES], axis=1) for k in range(3)]
    notes = [f"verified the routine elltio export builds: {repetitions} repetitions, "
             f"{routine.duration_s:.1f} s from rest to rest"]
    notes += list(routine.structure.get("adjustments", []))
    return t, arrays, notes
