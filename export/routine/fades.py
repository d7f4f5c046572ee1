"""Fades: how the routine leaves and reaches a still pose without a jerk step.

A fade multiplies the model's motion about an anchor pose by a smooth step
``S(x) = 35 x^4 - 84 x^5 + 70 x^6 - 20 x^7`` (x = u / T), whose first three
derivatives vanish at both ends:

    fade in:   q(u) = anchor + (q_model(u0 + u) - anchor) S(u / T)
    fade out:  q(u) = anchor + (q_model(u0 + u) - anchor) (1 - S(u / T))

so q, qd, qdd and the jerk join the model and the still pose continuously. Being a
convex combination of the model and the anchor, a fade stays inside the comfort range
whenever both do. The approach fades the model in from the rest pose, the stop fades
it out to the rest pose, the rests between sets fade out to (and back in from) the
pose at the set boundary. Compared with a polynomial from state to state, a fade
neither undershoots a rest pose at a comfort limit nor overshoots when it starts
with the model's acceleration (measured with exercise 2: a quintic stop from the
bottom of the knee's cycle first rises 9 deg, and the closed loop's error in it
exceeded the verification's 0.01 deg re-convergence tolerance).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from elltio.export.errors import SafetyError
from elltio.export.routine.motion import MotionLimits, Piece

#: Longest fade (s).
MAX_FADE_S = 120.0
#: A fade may pass the exercise's own peaks by this factor, never a limit they keep: where the joints are
#: out of phase, a fade cannot start with every joint at a turning point, and it adds a little to
#: the motion it fades (exactly the exercise's peaks would need a fade of a minute or more).
PEAK_SLACK = 1.05


def smoothstep(x: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(x) and its first two derivatives with respect to u = x T."""
    x = np.clip(x, 0.0, 1.0)
    s = x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)
    s1 = 140 * x**3 * (1 - x) ** 3 / T
    s2 = 420 * x**2 * (1 - x) ** 2 * (1 - 2 * x) / T**2
    return s, s1, s2


def fade(model: Piece, u0: float, T: float, anchor: float, fade_in: bool) -> Piece:
    """A fade of ``model`` (a function of model time) starting at model time ``u0``."""

    def piece(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = np.clip(np.asarray(u, dtype=float), 0.0, T)
        q, qd, qdd = model(u0 + u)
        s, s1, s2 = smoothstep(u / T, T)
        if not fade_in:
            s, s1, s2 = 1.0 - s, -s1, -s2
        d = q - anchor
        return anchor + d * s, qd * s + d * s1, qdd * s + 2 * qd * s1 + d * s2

    return piece


def model_peaks(model: dict[str, Piece], u0: float, span: float, rate_hz: int) -> dict[str, np.ndarray]:
    """Peak |qd|, |qdd|, |jerk| of each joint's model over [u0, u0 + span] (1 ms grid)."""
    u = np.arange(u0, u0 + span, 1e-3)
    out = {}
    for joint, piece in model.items():
        _, qd, qdd = piece(u)
        out[joint] = np.array([np.max(np.abs(qd)), np.max(np.abs(qdd)), np.max(np.abs(np.diff(qdd))) * 1e3])
    return out


def fade_duration(make: dict[str, Callable[[float], Piece]], limits: MotionLimits, rate_hz: int, minimum: float,
                  peaks: dict[str, np.ndarray], what: str) -> float:
    """Shortest fade (whole samples, >= ``minimum``) within ``approach_fraction`` of every limit
    or within the exercise's own peaks (``peaks``, times :data:`PEAK_SLACK`, but not past a
    limit the exercise keeps). (A fade is inside the comfort range whenever the model and the
    anchor are; where the model is not, or its peaks pass a limit, the gate refuses.)

    ``make[joint](T)`` builds the joint's fade of duration T.

    Raises
    ------
    SafetyError
        When no duration up to :data:`MAX_FADE_S` does (naming the joint and the limit).
    """
    T = max(minimum, 2.0 / rate_hz)
    worst = ""
    while T <= MAX_FADE_S:
        T = math.ceil(T * rate_hz - 1e-9) / rate_hz
        u = np.arange(0.0, T + 5e-4, 1e-3)
        worst = ""
        for joint, build in make.items():
            lim = limits.joints[joint]
            _, qd, qdd = build(T)(u)
            got = np.array([np.max(np.abs(qd)), np.max(np.abs(qdd)), np.max(np.abs(np.diff(qdd))) * 1e3])
            full = np.array([lim.velocity, lim.acceleration, lim.jerk])
            own = peaks[joint] * PEAK_SLACK  # never past a limit the exercise itself keeps
            own = np.where(peaks[joint] <= full, np.minimum(own, full), own)
            allowed = np.maximum(limits.approach_fraction * full, own)
            bad = np.flatnonzero(got > allowed)
            if bad.size:
                name = ("velocity", "acceleration", "jerk")[bad[0]]
                worst = f"{joint} {name} {math.degrees(got[bad[0]]):.1f} deg/s^{bad[0] + 1} over {math.degrees(allowed[bad[0]]):.1f}"
        if not worst:
            return T
        T *= 1.1
    raise SafetyError(f"{what}: no fade up to {MAX_FADE_S:.0f} s stays inside the limits ({worst})")
