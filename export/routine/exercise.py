"""What a fit determines of an exercise, and the routine's joints, built from that alone.

Once the paper's ramps have settled, a recording determines, per joint, the settled offset,
the amplitude, the hold levels, the frequency and the phase of the sine; ``t_shift`` only
modulo the joint's period, and ``Ci`` only when the recording holds the onset
(:mod:`elltio.fitting.fit`). The routine therefore uses only:

- one common frequency: the joints' fitted frequencies weighted by their inverse variances
  (equal weights when a fit reports none). A frequency's uncertainty is the larger of the fit's
  standard error and the standard error of the mean from the cycle-to-cycle spread of the
  periods: a therapist's rhythm drifts, and the least-squares error alone does not see it;
- per joint, the settled offset (B; for the paper's printed reading A (1 + Ci)), the
  amplitude |C| and the hold levels;
- the phase between the joints: each joint's phase in the middle of the recording, relative
  to the reference joint's (the knee's; the ankle's when the knee is held), in (-180, 180] deg.

The approach from rest and the warm-up are the exporter's own design: every joint's warm-up is
the paper's ramps, started together from the rest pose (``Ci`` = the rest pose), the reference
joint's sine from phase 0 and the others at their phase to it::

    q_j(tau) = A_j (1 - exp(-0.02 tau^2)) + rest_j + C_j (1 - exp(-2 tau^3)) sin(omega tau + phi_j)

with ``A_j = B_j - rest_j`` (the paper's intended reading), smoothly saturated at the holds
(:func:`elltio.fitting.model.smooth_saturation`). Shifting a joint's ``t_shift`` by whole
periods changes none of it.

A joint the recording does not hold, or that did not move (``"static": true``), is held at
its recorded mean when that is inside the comfort range, else at the nearest comfortable
angle (``hold_margin`` inside the limit); when it was not recorded, at its rest pose. Its
warm-up is the paper's offset ramp from the rest pose to that angle.

Refused as a verdict (:class:`elltio.export.errors.ModelMismatch`, a failed check): a joint the
fitting stage judged "does not describe", and joints that disagree on the phase relation, that
is frequencies that differ by more than :data:`AGREEMENT_SIGMAS` standard errors of the fit (the
phase between the joints then drifts through the recording by more than the fit can tell apart
from nothing) or by more than ``omega_tolerance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from elltio.export.errors import InputError, ModelMismatch
from elltio.export.routine.motion import EXPORT_JOINTS, MotionLimits
from elltio.fitting.model import RAMP_A, RAMP_B, TrajectoryParams, smooth_saturation

#: Frequencies further apart than this many (combined) standard errors disagree.
AGREEMENT_SIGMAS = 3.0
#: The phase between the joints is kept to this resolution (rad): far below anything the
#: data determine, and it makes the routine independent of the rounding of t_shift.
PHASE_RESOLUTION = 1e-9
VERDICT_NOT_DESCRIBED = "does not describe"


@dataclass(frozen=True)
class StillJoint:
    """A joint that was not demonstrated (``mean`` None) or did not move."""

    mean: float | None
    std: float | None = None
    reason: str = ""


@dataclass
class Demonstration:
    """What a fit says of the exported joints (radians, seconds, the fit's clock).

    Attributes
    ----------
    moving
        Joint -> the fitted parameters, for the joints that move.
    stderr
        Joint -> the fit's standard errors (``omega``, ``t_shift``, ...), when reported.
    still
        Joint -> :class:`StillJoint`, for the joints held.
    span_s
        (start, end) of the fitted recording on the fit's clock, when known.
    time_origin_s
        The fit's clock origin on the recording's clock (the end of its calibration).
    verdicts
        Joint -> (verdict, reason) of the fitting stage, when reported.
    """

    moving: dict[str, TrajectoryParams]
    stderr: dict[str, dict[str, float | None]] = field(default_factory=dict)
    still: dict[str, StillJoint] = field(default_factory=dict)
    span_s: tuple[float, float] | None = None
    time_origin_s: float = 0.0
    verdicts: dict[str, tuple[str, str]] = field(default_factory=dict)

    @classmethod
    def of(cls, fit: "Demonstration | Mapping[str, TrajectoryParams]") -> "Demonstration":
        """A demonstration as given, or from bare parameters (a joint left out was not demonstrated)."""
        if isinstance(fit, Demonstration):
            return fit
        moving = {j: p for j, p in fit.items() if j in EXPORT_JOINTS}
        still = {j: StillJoint(None, None, "not in the fit") for j in EXPORT_JOINTS if j not in moving}
        return cls(moving=moving, still=still)


@dataclass(frozen=True)
class RoutineJoint:
    """One joint of the routine (radians, seconds; model time tau from the routine's onset).

    ``q = A (1 - exp(-ramp_a tau^2)) + Ci + C (1 - exp(-ramp_b tau^3)) sin(omega tau + phase)``,
    ``A = B - Ci``, smoothly saturated at ``sat_low`` / ``sat_high``; ``held`` joints have C = 0.
    """

    B: float
    C: float
    Ci: float
    omega: float
    phase: float = 0.0
    sat_low: float | None = None
    sat_high: float | None = None
    held: bool = False
    ramp_a: float = RAMP_A
    ramp_b: float = RAMP_B

    def with_(self, **changes: Any) -> "RoutineJoint":
        """A copy with some fields changed."""
        return replace(self, **changes)

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, dq/dtau, d2q/dtau2 at model times ``tau`` (before 0: still at ``Ci``)."""
        raw = np.asarray(tau, dtype=float)
        tau = np.maximum(raw, 0.0)
        a, b, w, A, C = self.ramp_a, self.ramp_b, self.omega, self.B - self.Ci, self.C
        e1, e2 = np.exp(-a * tau**2), np.exp(-b * tau**3)
        x = w * tau + self.phase
        s, c = np.sin(x), np.cos(x)
        r2 = 3 * b * tau**2 * e2
        q = A * (1.0 - e1) + self.Ci + C * (1.0 - e2) * s
        qd = A * 2 * a * tau * e1 + C * (r2 * s + (1.0 - e2) * w * c)
        qdd = (A * (2 * a - 4 * a * a * tau**2) * e1
               + C * ((6 * b * tau - 9 * b * b * tau**4) * e2 * s + 2 * r2 * w * c - (1.0 - e2) * w * w * s))
        before = raw < 0
        qd, qdd = np.where(before, 0.0, qd), np.where(before, 0.0, qdd)
        if self.sat_low is None and self.sat_high is None:
            return q, qd, qdd
        sat, d1, d2 = smooth_saturation(q, self.sat_low, self.sat_high)
        return sat, d1 * qd, d2 * qd * qd + d1 * qdd


@dataclass
class ExercisePlan:
    """The routine's joints and what they were derived from (for the JSON and the report)."""

    joints: dict[str, RoutineJoint]
    n_period: int
    reference: str
    notes: list[str]
    info: dict[str, Any]


def settled_offset(p: TrajectoryParams) -> float:
    """Where the fitted trajectory settles: B (intended reading) or A (1 + Ci) (as printed)."""
    return p.B if p.form == "intended" else (p.B - p.Ci) * (1.0 + p.Ci)


def _wrap(x: float) -> float:
    """An angle in (-pi, pi]."""
    y = math.remainder(x, 2 * math.pi)
    return math.pi if y == -math.pi else y


def recording_phase(p: TrajectoryParams, t: float) -> float:
    """Phase of a fitted joint's settled sine (positive amplitude) at time ``t`` of the fit's clock."""
    return p.omega * (t + p.t_shift) + (math.pi if p.C < 0 else 0.0)


def _sigma(demo: Demonstration, joint: str, key: str) -> float | None:
    """A standard error of the fit; for ``omega`` the larger of the fit's and the cycles' own."""
    keys = (key, "omega_cycles") if key == "omega" else (key,)
    found = [float(v) for k in keys if isinstance(v := demo.stderr.get(joint, {}).get(k), (int, float))
             and math.isfinite(v) and v > 0]
    return max(found) if found else None


def _check_frequencies(demo: Demonstration, tolerance: float) -> None:
    """Refuse moving joints whose frequencies, hence phase relation, disagree."""
    if not {"knee", "ankle"} <= set(demo.moving):
        return
    wk, wa = demo.moving["knee"].omega, demo.moving["ankle"].omega
    sk, sa = _sigma(demo, "knee", "omega"), _sigma(demo, "ankle", "omega")
    periods = (f"the knee repeats every {2 * math.pi / wk:.3g} s, the ankle every {2 * math.pi / wa:.3g} s"
               + (f" (ratio {max(wk, wa) / min(wk, wa):.2f})" if abs(wa / wk - 1) > 0.2 else ""))
    tail = "; the paper's model, both joints at one frequency, does not describe this demonstration"
    if abs(wa - wk) > tolerance * wk:
        raise ModelMismatch(f"knee and ankle do not move at one common rhythm: {periods}, more than the "
                            f"{tolerance:.0%} a common period allows ([motion] omega_tolerance){tail}")
    if sk is None or sa is None:
        return
    allowed = AGREEMENT_SIGMAS * math.hypot(sk, sa)
    if abs(wa - wk) <= allowed:
        return
    if demo.span_s is not None:
        T = demo.span_s[1] - demo.span_s[0]
        drift = (f"over the {T:.0f} s recording the ankle drifts {math.degrees(abs(wa - wk) * T):.0f} deg of "
                 f"its cycle against the knee, more than the fit's uncertainty "
                 f"({math.degrees(allowed * T):.0f} deg, {AGREEMENT_SIGMAS:g} standard errors)")
    else:
        drift = (f"the frequencies differ by {abs(wa - wk):.3g} rad/s, more than the fit's uncertainty "
                 f"({allowed:.3g} rad/s, {AGREEMENT_SIGMAS:g} standard errors)")
    raise ModelMismatch(f"knee and ankle do not keep one phase relation: {periods}; {drift}{tail}")


def common_omega(demo: Demonstration) -> float:
    """The moving joints' frequencies, weighted by their inverse variances (equal weights without them)."""
    sig = [_sigma(demo, j, "omega") for j in demo.moving]
    w = [1.0 / s**2 for s in sig] if all(s is not None for s in sig) else [1.0] * len(sig)  # type: ignore[operator]
    return sum(wi * p.omega for wi, p in zip(w, demo.moving.values())) / sum(w)


def _held_joint(joint: str, still: StillJoint, limits: MotionLimits, omega: float) -> tuple[RoutineJoint, str]:
    lim = limits.joints[joint]
    lo_deg, hi_deg = math.degrees(lim.q_min), math.degrees(lim.q_max)
    why = still.reason or "did not move"
    if still.mean is None:
        angle, note = lim.rest, f"{joint}: not demonstrated ({why}): held at its rest pose {math.degrees(lim.rest):.1f} deg"
    elif lim.q_min <= still.mean <= lim.q_max:
        angle, note = still.mean, f"{joint}: did not move ({why}): held at its recorded mean {math.degrees(still.mean):.1f} deg"
    else:
        m = limits.hold_margin
        angle = min(max(still.mean, lim.q_min + m), lim.q_max - m)
        note = (f"{joint}: did not move ({why}); its recorded mean {math.degrees(still.mean):.1f} deg is outside the "
                f"comfort range [{lo_deg:g}, {hi_deg:g}] deg: held at {math.degrees(angle):.1f} deg, the nearest "
                f"comfortable angle ({math.degrees(m):g} deg inside the limit)")
    return RoutineJoint(B=angle, C=0.0, Ci=lim.rest, omega=omega, held=True), note


def _check_verdicts(demo: Demonstration) -> None:
    """Refuse the joints the fitting stage judged "does not describe" (moving, or moving but not fitted)."""
    lines = []
    for joint, (verdict, reason) in demo.verdicts.items():
        if joint in EXPORT_JOINTS and verdict == VERDICT_NOT_DESCRIBED:
            said = "does not describe" in reason
            lines.append(f"{joint}: " + (reason if said else "the paper's model does not describe this demonstration"
                                         + (f": {reason}" if reason else "")))
    if lines:
        raise ModelMismatch(*lines)


def exercise_joints(fit: Demonstration | Mapping[str, TrajectoryParams], limits: MotionLimits,
                    rate_hz: int) -> ExercisePlan:
    """The routine's joints from the identifiable quantities of a fit.

    Raises
    ------
    InputError
        No exported joint moves, or a frequency that is not positive.
    ModelMismatch
        A joint the fit judged "does not describe", or joints that disagree on the phase relation.
    """
    demo = Demonstration.of(fit)
    for joint, p in demo.moving.items():
        if not (math.isfinite(p.omega) and p.omega > 0):
            raise InputError(f"fit: {joint}.omega must be a positive frequency, got {p.omega}")
    _check_verdicts(demo)
    if not demo.moving:
        raise InputError(f"fit: neither {' nor '.join(EXPORT_JOINTS)} moves; there is no exercise to export")
    _check_frequencies(demo, limits.omega_tolerance)
    omega_c = common_omega(demo)
    n_period = max(2, round(2 * math.pi / omega_c * rate_hz))
    omega = 2 * math.pi * rate_hz / n_period
    reference = next(j for j in EXPORT_JOINTS if j in demo.moving)
    t_ref = 0.5 * (demo.span_s[0] + demo.span_s[1]) if demo.span_s else 0.0
    theta_ref = recording_phase(demo.moving[reference], t_ref)
    joints: dict[str, RoutineJoint] = {}
    notes: list[str] = []
    phases: dict[str, float] = {}
    for joint in EXPORT_JOINTS:
        if joint in demo.moving:
            p = demo.moving[joint]
            phase = _wrap(recording_phase(p, t_ref) - theta_ref)
            phase = round(phase / PHASE_RESOLUTION) * PHASE_RESOLUTION
            phases[joint] = phase
            joints[joint] = RoutineJoint(B=settled_offset(p), C=abs(p.C), Ci=limits.joints[joint].rest,
                                         omega=omega, phase=phase, sat_low=p.sat_low, sat_high=p.sat_high)
        else:
            joints[joint], note = _held_joint(joint, demo.still.get(joint, StillJoint(None)), limits, omega)
            notes.append(note)
    info = {
        "reference_joint": reference,
        "omega_common": omega_c,
        "omega_fitted": {j: p.omega for j, p in demo.moving.items()},
        "phase_deg": {j: math.degrees(v) for j, v in phases.items()},
        "phase_s": {j: v / omega for j, v in phases.items()},
        "phase_reference_time_s": t_ref,
        "held": {j: {"angle_deg": math.degrees(joints[j].B),
                     "recorded_mean_deg": None if s.mean is None else math.degrees(s.mean), "reason": s.reason}
                 for j, s in demo.still.items() if j in joints and joints[j].held},
    }
    return ExercisePlan(joints, n_period, reference, notes, info)
