"""The smooth reference of one session of a fit document (the fitting stage's JSON).

``{"sessions": [{"source": ..., "exercise": ..., "joints": {"knee": {"B", "C", "Ci",
"omega", "t_shift", "sat_low", "sat_high", "form", ...}, "ankle": {...}}}]}``.

- The reference is always the routine that ``elltio export`` would build from the session
  (:func:`elltio.export.routine.build.build_routine`: approach from rest, warm-up,
  repetitions covering the duration, stop), in its continuous form at the controller's
  rate: what the exoskeleton would run. The paper's raw trajectory is not verified as such:
  for exercise 2 its warm-up takes the knee to -13 deg, outside the comfort range, and the
  routine does not run it.
- A joint given as ``{"static": true, "mean": ...}``, or missing from the session, is held as
  the routine holds it (at its recorded mean inside the comfort range, else at the nearest
  comfortable angle; missing: at its rest pose); a session where neither joint moves is refused.
- Duration: ``[verification] duration_s`` when positive, otherwise the paper's
  duration of the session's exercise (500 s / 100 s), otherwise 100 s.
- A demonstration the routine cannot be built from (the paper's model does not describe
  it, or no safe blend exists) raises the routine's :class:`elltio.export.errors.CheckFailure`.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from elltio.capture.body import Body, recorded_body
from elltio.export.errors import InputError
from elltio.export.routine.exercise import Demonstration
from elltio.export.routine.fitinput import demonstration_of
from elltio.export.routine.motion import motion_limits
from elltio.export.control.refcheck import JOINT_NAMES
from elltio.export.routine.build import build_routine
from elltio.fitting.model import EXERCISE_DURATION_S

DEFAULT_DURATION_S = 100.0


def _duration(session: Mapping[str, Any], vcfg: Mapping[str, Any]) -> float:
    d = float(vcfg.get("duration_s", 0.0) or 0.0)
    if d > 0:
        return d
    return float(EXERCISE_DURATION_S.get(str(session.get("exercise")), DEFAULT_DURATION_S))


def reference_from_fit(
    fit_json: Mapping[str, Any], session_index: int, config: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str], Body | None]:
    """``t, q_d, qd_d, qdd_d, notes, body`` for one session of a fit document.

    ``body`` is the body the session carries (:func:`elltio.capture.body.recorded_body`),
    ``None`` when it records none.

    Raises
    ------
    InputError
        No such session, no knee and no ankle moving, or a malformed joint entry.
    elltio.export.errors.CheckFailure
        A demonstration no routine can be built from.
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
    demo = demonstration_of(dict(session), src)
    if not demo.moving:
        raise InputError(f"{src}: neither knee nor ankle moves; nothing to verify")
    rate = float(config["controller"].get("rate_hz", 1000.0))
    duration = _duration(session, config["verification"])
    body = recorded_body(session, f"fit: sessions[{session_index}]")
    t, arrays, notes = _routine_reference(demo, duration, rate, config)
    return t, arrays[0], arrays[1], arrays[2], notes, body


def _routine_reference(
    demo: Demonstration, duration: float, rate: float, config: Mapping[str, Any]
) -> tuple[np.ndarray, list[np.ndarray], list[str]]:
    """The continuous routine ``elltio export`` builds, repetitions covering ``duration``."""
    omega = next(iter(demo.moving.values())).omega
    repetitions = max(2, math.ceil(duration * omega / (2 * math.pi)))
    routine = build_routine(demo, motion_limits(dict(config)), repetitions=repetitions, sets=1)
    t = np.arange(int(round(routine.duration_s * rate))) / rate
    values = routine.continuous(t)
    arrays = [np.stack([values[name][k] for name in JOINT_NAMES], axis=1) for k in range(3)]
    notes = [f"verified the routine elltio export builds: {repetitions} repetitions, "
             f"{routine.duration_s:.1f} s from rest to rest"]
    notes += list(routine.structure.get("adjustments", []))
    return t, arrays, notes
