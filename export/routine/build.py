"""The whole routine the exoskeleton runs: approach, warm-up, repetitions, rests, stop.

The routine is built from what the demonstration determines only: the common frequency,
each joint's settled offset, amplitude and holds, and the phase between the joints
(:mod:`elltio.export.routine.exercise`, which also holds a joint that was not demonstrated
or did not move). The approach from rest and the warm-up are the exporter's own: the same
whatever multiple of the period the fit reported in ``t_shift``.

Layout (one time base for both joints, table samples every ``h = 1/rate`` s):

``approach``
    The model faded in from the rest pose (:mod:`elltio.export.routine.fades`: q, qd, qdd and jerk
    continuous), over the shortest whole number of samples that keeps velocity,
    acceleration and jerk within ``approach_fraction`` of their limits (or within the
    exercise's own peaks).
``warmup``
    The model (the paper's ramps from the rest pose, smooth saturation) for tau in [0, tau_s): tau_s is the
    first sample after which the remaining ramp (model minus its settled periodic
    form) is below half a quantisation step in q, qd and qdd.
``period``
    One period of the settled trajectory, stored from the "bottom" phase T_b (the
    phase of the cycle nearest the rest pose, where the velocity is about zero), so
    that every repetition, rest and the stop start and end there. The period is
    made a whole number of samples, ``n_P = round(2 pi / omega / h)``; the frequency
    used is ``omega' = 2 pi / (n_P h)`` for both joints (recorded next to the fitted
    one). The warm-up flows into the period's tail (samples ``n_P - m .. n_P`` with
    ``T_b = tau_s + m h``), so no second copy of a period is stored.
``rest_in, hold, rest_out``
    Between sets: the model faded out to the pose at the bottom phase, a hold (one
    sample repeated), and the model faded back in, arriving at the bottom phase.
``stop, final``
    The model faded out to the rest pose, then the rest pose held for
    ``final_hold_s`` (the controller settles there; the firmware holds it after the end).

Every boundary is continuous in q and qd (and qdd): the firmware interpolates from a
run's last sample to the next run's first (:mod:`elltio.export.firmware.tables`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from elltio.export.errors import InputError
from elltio.export.routine.exercise import Demonstration, RoutineJoint, exercise_joints
from elltio.export.routine.length import check_length
from elltio.export.routine.fades import fade, fade_duration, model_peaks
from elltio.export.routine.motion import EXPORT_JOINTS, MotionLimits, Piece
from elltio.export.routine.holds import SETTLED_AT_S, hold_levels
from elltio.fitting.model import TrajectoryParams

#: Scan this long (model time) for the ramps to settle before giving up.
MAX_SETTLE_S = 600.0
# The ramps count as settled once q, qd and qdd are within half a step of the
# firmware's fixed-point scales (2^-14 rad, 2^-13 rad/s, 2^-12 rad/s^2; see
# elltio.export.firmware.tables.SCALES, and tests/test_routine.py, which checks
# that the two agree). Stated here because the routine sits below the firmware.
SETTLE_THRESHOLDS: tuple[float, float, float] = (2.0**-15, 2.0**-14, 2.0**-13)


@dataclass(frozen=True)
class Segment:
    """One run of the firmware program: ``length`` samples from ``start``, ``repeats`` times.

    ``piece`` names the continuous function the samples come from and ``u0`` the
    local time (s) of the run's first sample in it (repetition r adds ``r*length*h``).
    """

    kind: str
    start: int
    length: int
    repeats: int
    piece: str
    u0: float


@dataclass
class Routine:
    """A routine: continuous pieces, the table samples and the program over them.

    Attributes
    ----------
    rate_hz
        Table rate (samples per second).
    joints
        Joint names, in table order.
    samples
        Joint -> array (n_samples, 3) of the continuous q, qd, qdd at the table samples.
    segments
        The program, in order.
    pieces
        Piece name -> joint -> function of local time giving (q, qd, qdd).
    structure
        Sets, repetitions, durations, frequencies (for the JSON and the report).
    params
        Joint -> the routine's joint model (tau from 0, omega').
    demonstration
        What the routine was built from (for locating a refusal on the demonstration's clock).
    """

    rate_hz: int
    joints: tuple[str, ...]
    samples: dict[str, np.ndarray]
    segments: list[Segment]
    pieces: dict[str, dict[str, Piece]]
    structure: dict[str, Any] = field(default_factory=dict)
    params: dict[str, RoutineJoint] = field(default_factory=dict)
    demonstration: Demonstration | None = None

    @property
    def n_samples(self) -> int:
        """Samples per joint in the tables."""
        return len(next(iter(self.samples.values())))

    @property
    def duration_s(self) -> float:
        """Length of the whole routine (s)."""
        return sum(s.length * s.repeats for s in self.segments) / self.rate_hz

    def continuous(self, t: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The continuous routine (before quantisation) at times ``t`` (s from the start).

        Past the end the final pose is held.
        """
        t = np.asarray(t, dtype=float)
        h = 1.0 / self.rate_hz
        out = {j: tuple(np.zeros_like(t) for _ in range(3)) for j in self.joints}
        t0 = 0.0
        for k, seg in enumerate(self.segments):
            span = seg.length * seg.repeats * h
            last = k == len(self.segments) - 1
            mask = (t >= t0) & ((t < t0 + span) | last)
            if np.any(mask):
                u = seg.u0 + (t[mask] - t0)
                if seg.kind == "hold" or seg.kind == "final":
                    u = np.full_like(u, seg.u0)
                for joint in self.joints:
                    vals = self.pieces[seg.piece][joint](u)
                    for arr, v in zip(out[joint], vals):
                        arr[mask] = v
            t0 += span
        return out


def _model_piece(p: RoutineJoint) -> Piece:
    def piece(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return p.evaluate(u)

    return piece


def _const_piece(q: float) -> Piece:
    def piece(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u = np.asarray(u, dtype=float)
        return np.full_like(u, q), np.zeros_like(u), np.zeros_like(u)

    return piece


def settle_time(params: dict[str, RoutineJoint], n_period: int, rate_hz: int,
                thresholds: tuple[float, float, float]) -> float:
    """First table sample after which the ramps' remainder is below ``thresholds``
    (q, qd, qdd; half a quantisation step each) for every joint."""
    h = 1.0 / rate_hz
    period = n_period * h
    shift = math.ceil(SETTLED_AT_S / period) * period
    tau = np.arange(0.0, MAX_SETTLE_S, h)
    last_bad = -1
    for p in params.values():
        now = p.evaluate(tau)
        settled = p.evaluate(tau + shift)
        bad = np.zeros(tau.shape, dtype=bool)
        for a, b, thr in zip(now, settled, thresholds):
            bad |= np.abs(a - b) >= thr
        idx = np.flatnonzero(bad)
        if idx.size:
            if idx[-1] >= tau.size - 1:
                raise InputError(f"fit: the ramps do not settle within {MAX_SETTLE_S:.0f} s")
            last_bad = max(last_bad, int(idx[-1]))
    return (last_bad + 1) * h


def _bottom_offset(params: dict[str, RoutineJoint], limits: MotionLimits, tau_s: float,
                   n_period: int, rate_hz: int) -> int:
    """Samples from tau_s to the phase nearest the rest pose (summed over the joints)."""
    h = 1.0 / rate_hz
    tau = tau_s + np.arange(n_period) * h
    dist = np.zeros(n_period)
    for joint, p in params.items():
        q, qd, _ = p.evaluate(tau)
        dist += np.abs(q - limits.joints[joint].rest) + 0.2 * np.abs(qd)
    return int(np.argmin(dist))


def start_sample(params: dict[str, RoutineJoint], limits: MotionLimits, n_w: int, n_p: int,
                 rate_hz: int, reference: str = "knee") -> int:
    """Table sample of model time where the routine joins the model (0 unless the early warm-up is unsafe).

    The paper's amplitude ramp (about 1 s) is much faster than its offset ramp (about 7 s):
    with the paper's exercise 2 (Ci = 0) the knee's first trough reaches -13.6 deg at
    tau = 4.45 s, outside the comfort range [0, 60] deg, and the ramp's jerk exceeds the
    limits. Where the warm-up breaks the range or a limit at a moment the settled motion (the
    same phase, whole periods later) does not, the approach goes instead to the reference
    joint's first turning point (velocity about zero) after the last such moment, and the
    warm-up runs from there: what follows is the paper's warm-up unchanged. A violation of the
    settled motion itself is left for the safety gate to refuse (and is then all it refuses).
    """
    h = 1.0 / rate_hz
    tau = np.arange(n_w + n_p) * h
    shift = math.ceil(SETTLED_AT_S / (n_p * h)) * n_p * h
    own = np.zeros(tau.shape, dtype=bool)
    for joint, p in params.items():
        lim = limits.joints[joint]
        flags = []
        for at in (tau, tau + shift):
            q, qd, qdd = p.evaluate(at)
            jerk = np.gradient(qdd, h)
            flags.append(np.stack([q < lim.q_min - 1e-9, q > lim.q_max + 1e-9, np.abs(qd) > lim.velocity,
                                   np.abs(qdd) > lim.acceleration, np.abs(jerk) > lim.jerk]))
        own |= np.any(flags[0] & ~flags[1], axis=0)  # a limit the settled motion keeps there
    idx = np.flatnonzero(own)
    if idx.size == 0 or idx[-1] >= n_w - 2:
        return 0
    qd_ref = params[reference].evaluate(tau)[1]
    for i in range(int(idx[-1]) + 1, n_w - 1):
        if qd_ref[i] * qd_ref[i + 1] <= 0:
            return i if abs(qd_ref[i]) <= abs(qd_ref[i + 1]) else i + 1
    return int(idx[-1]) + 1


def routine_joints(fit: Demonstration | Mapping[str, TrajectoryParams], limits: MotionLimits,
                   rate_hz: int) -> dict[str, RoutineJoint]:
    """The joints a routine would be built from, holds placed (for the checks of one that cannot be built)."""
    return hold_levels(exercise_joints(fit, limits, rate_hz).joints, limits)[0]


def build_routine(
    fit: Demonstration | Mapping[str, TrajectoryParams],
    limits: MotionLimits,
    *,
    repetitions: int = 10,
    sets: int = 1,
    rest_s: float = 30.0,
    rate_hz: int | None = None,
    thresholds: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Routine:
    """Build the whole routine from a fit.

    Parameters
    ----------
    fit
        The demonstration (:class:`elltio.export.routine.exercise.Demonstration`), or bare
        parameters ``{"knee": TrajectoryParams, "ankle": TrajectoryParams}`` (radians,
        seconds; a joint left out is held). Only what the data determine is used
        (:func:`elltio.export.routine.exercise.exercise_joints`).
    limits
        The motion limits (:func:`elltio.export.routine.motion.motion_limits`).
    repetitions, sets, rest_s
        Repetitions per set, number of sets, rest between sets (s).
    rate_hz
        Table rate (default: ``limits.table_rate_hz``).
    thresholds
        Remaining ramp allowed at the end of the warm-up (q, qd, qdd); default half a
        quantisation step of :mod:`elltio.export.firmware.tables`' scales.

    Raises
    ------
    InputError
        For a non-positive count or a rest too short for its blends.
    ModelMismatch
        For a demonstration the paper's model does not describe (joints that disagree on
        their phase relation, or judged so by the fitting stage).
    """
    rate = limits.table_rate_hz if rate_hz is None else int(rate_hz)
    check_length(Demonstration.of(fit).moving, limits, repetitions=repetitions, sets=sets,
                 rest_s=rest_s)  # before any array
    if not any(thresholds):
        thresholds = SETTLE_THRESHOLDS
    h = 1.0 / rate
    demo = Demonstration.of(fit)
    plan = exercise_joints(demo, limits, rate)
    params, n_p = plan.joints, plan.n_period
    params, notes = hold_levels(params, limits)
    notes = plan.notes + notes
    tau_s = settle_time(params, n_p, rate, thresholds)
    n_w = round(tau_s * rate)
    i0 = start_sample(params, limits, n_w, n_p, rate, plan.reference)
    model = {j: _model_piece(p) for j, p in params.items()}
    peaks = model_peaks(model, n_w * h, n_p * h, rate)  # the settled exercise's own peaks
    rest = {j: limits.joints[j].rest for j in EXPORT_JOINTS}

    def fades(u0: float, anchor: dict[str, float], fade_in: bool) -> dict:
        return {j: (lambda T, j=j: fade(model[j], u0, T, anchor[j], fade_in)) for j in EXPORT_JOINTS}

    t_app = fade_duration(fades(i0 * h, rest, True), limits, rate, limits.min_blend_s, peaks, "approach")
    n_a = round(t_app * rate)
    n_w = max(n_w, i0 + n_a)  # the warm-up goes on from the approach's end
    m = _bottom_offset(params, limits, n_w * h, n_p, rate)
    t_b = (n_w + m) * h
    t_stop = fade_duration(fades(t_b, rest, False), limits, rate, limits.min_blend_s, peaks, "stop")
    pieces: dict[str, dict[str, Piece]] = {
        "approach": {j: f(t_app) for j, f in fades(i0 * h, rest, True).items()},
        "model": model,
        "stop": {j: f(t_stop) for j, f in fades(t_b, rest, False).items()},
        "final": {j: _const_piece(rest[j]) for j in EXPORT_JOINTS},
    }
    n_hold = n_blend = 0
    if sets > 1 and rest_s > 0:
        still = {j: float(model[j](np.array([t_b]))[0][0]) for j in EXPORT_JOINTS}
        t_blend = fade_duration(fades(t_b, still, False), limits, rate, min(limits.rest_blend_s, rest_s / 3),
                                peaks, "rest")
        n_blend = round(t_blend * rate)
        n_hold = round(rest_s * rate) - 2 * n_blend
        if n_blend < 1 or n_hold < 1:
            raise InputError(f"routine: a rest of {rest_s} s is too short for its blends ({2 * t_blend:.2f} s)")
        pieces["rest_in"] = {j: f(t_blend) for j, f in fades(t_b, still, False).items()}
        pieces["rest_out"] = {j: f(t_blend) for j, f in fades(t_b - t_blend, still, True).items()}
        pieces["hold"] = {j: _const_piece(still[j]) for j in EXPORT_JOINTS}
    segments: list[Segment] = []
    index = {"approach": 0}
    cursor = 0
    # Stored blocks, in table order.
    blocks = [("approach", "approach", 0.0, n_a), ("warmup", "model", (i0 + n_a) * h, n_w - i0 - n_a),
              ("period", "model", t_b, n_p)]
    if sets > 1 and rest_s > 0:
        blocks += [("rest_in", "rest_in", 0.0, n_blend), ("hold", "hold", 0.0, 1),
                   ("rest_out", "rest_out", 0.0, n_blend)]
    blocks += [("stop", "stop", 0.0, round(t_stop * rate)), ("final", "final", 0.0, 1)]
    samples: dict[str, list[np.ndarray]] = {j: [] for j in EXPORT_JOINTS}
    for kind, piece, u0, n in blocks:
        index[kind] = cursor
        u = u0 + np.arange(n) * h
        for j in EXPORT_JOINTS:
            samples[j].append(np.column_stack(pieces[piece][j](u)))
        cursor += n
    period = n_p * h

    def seg(kind: str, piece: str, u0: float, start: int, n: int, repeats: int = 1) -> None:
        if n > 0:
            segments.append(Segment(kind, start, n, repeats, piece, u0))

    seg("approach", "approach", 0.0, index["approach"], n_a)
    seg("warmup", "model", (i0 + n_a) * h, index["warmup"], n_w - i0 - n_a)
    if m > 0:  # the warm-up flows into the period's tail, up to the bottom phase
        seg("period_tail", "model", t_b - m * h, index["period"] + n_p - m, m)
    for s in range(sets):
        seg("period", "model", t_b + s * repetitions * period, index["period"], n_p, repetitions)
        if s < sets - 1 and n_hold:
            seg("rest_in", "rest_in", 0.0, index["rest_in"], n_blend)
            seg("hold", "hold", 0.0, index["hold"], 1, n_hold)
            seg("rest_out", "rest_out", 0.0, index["rest_out"], n_blend)
    seg("stop", "stop", 0.0, index["stop"], round(t_stop * rate))
    seg("final", "final", 0.0, index["final"], 1, max(1, round(limits.final_hold_s * rate)))
    routine = Routine(
        rate_hz=rate, joints=EXPORT_JOINTS,
        samples={j: np.vstack(v) for j, v in samples.items()},
        segments=segments, pieces=pieces, params=params, demonstration=demo,
    )
    routine.structure = {
        "sets": sets, "repetitions_per_set": repetitions,
        "rest_s": (2 * n_blend + n_hold) * h,
        "approach_s": t_app, "warmup_start_tau_s": i0 * h, "warmup_s": (n_w - i0 - n_a) * h, "period_tail_s": m * h,
        "period_s": period, "stop_s": t_stop, "final_hold_s": max(1, round(limits.final_hold_s * rate)) * h,
        "duration_s": routine.duration_s,
        "omega_used": params[plan.reference].omega,
        **plan.info,
        "bottom_time_s": t_b,
        "adjustments": notes + ([f"warm-up joined at tau = {i0 * h:.2f} s: the paper's warm-up before it leaves "
                                 "the comfort range or a motion limit"] if i0 else []),
    }
    return routine
