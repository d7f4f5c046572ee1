"""The safety gate: nothing is written unless the table, as the firmware evaluates it, is safe.

Checks, in order: table range (int16 at the stated scales, :func:`elltio.export.firmware.tables.quantise`),
then on the firmware reference at every control tick (:func:`elltio.export.firmware.tables.reference`):
range of motion (the comfort range), velocity, acceleration, jerk (the slope of the
firmware's linear qdd, per table interval), the memory budget, and finally the
closed-loop verification (:func:`elltio.export.control.verify.verify_reference`) on that same
reference. Every failure names the limit, the joint, the time and the excess.

A limit counts as broken when the firmware's reference passes it by more than the table's stated
quantisation bound (:func:`elltio.export.firmware.tables.quantisation_bound`): what lies within it
is rounding (a knee resting at 0 deg, the comfort range's lower end, is not refused for
-0.000 deg). The refusal leads with a verdict a clinician reads (:attr:`GateReport.verdict`,
:mod:`elltio.export.routine.verdict`): at most four lines, each limit with its joint, the amount,
where in the demonstration and what would pass; every failure follows as the details.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.export.errors import ExportError, RoughReference, SafetyError
from elltio.export.routine.exercise import RoutineJoint
from elltio.export.routine.motion import MotionLimits
from elltio.export.routine.build import Routine
from elltio.export.routine.verdict import Breach, limit_lines
from elltio.export.firmware.tables import SCALES, Tables, quantisation_bound, quantise, reference, tick_indices
from elltio.export.control.verify import verify_reference

#: Model time (s) by which the paper's ramps are over (exp(-0.02 t^2) < 1e-30).
SETTLED_TAU_S = 60.0
#: What rounding alone can add to the continuous routine's q, qd, qdd, jerk (rad, ...): half a
#: table step (the checks on the continuous routine, when no table can be made).
CONTINUOUS_TOL = (0.5 * SCALES.lsb[0], 0.5 * SCALES.lsb[1], 0.5 * SCALES.lsb[2], 0.0)
#: At most this many verdict lines lead a refusal (then the details).
VERDICT_LINES = 4
#: A simulated joint this far off its reference (deg), or asking this many times its actuator's
#: torque, is not tracking at all: the loop diverged.
DIVERGED_ERROR_DEG = 30.0
DIVERGED_TORQUE_FACTOR = 10.0


class GateFailure(SafetyError):
    """The gate refused a routine; ``report`` holds the verdict and every failed check."""

    def __init__(self, report: "GateReport") -> None:
        super().__init__("; ".join([report.headline, *report.verdict]))
        self.report = report


@dataclass
class GateReport:
    """Result of the gate: ``passed``, the verdict, the failure messages, the measured peaks and timings.

    ``headline`` and ``verdict`` (at most :data:`VERDICT_LINES` lines) are what a clinician reads
    first; ``failures`` are the details; ``described`` is False when the paper's model does not
    describe the demonstration (no routine was built).
    """

    passed: bool
    failures: list[str] = field(default_factory=list)
    checks: dict[str, Any] = field(default_factory=dict)
    verification: dict[str, Any] | None = None
    timing_s: dict[str, float] = field(default_factory=dict)
    #: The verification's full result (signals for the paper's Figures 8 and 9), when it ran.
    verification_result: Any = field(default=None, repr=False, compare=False)
    breaches: list[Breach] = field(default_factory=list)
    verdict: list[str] = field(default_factory=list)
    headline: str = ""
    described: bool = True

    def to_json(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"pass": self.passed, "headline": self.headline, "verdict": list(self.verdict),
                "described": self.described, "failures": list(self.failures), "checks": self.checks,
                "verification": self.verification, "timing_s": self.timing_s}

    def conclude(self, routine: Routine | None, limits: MotionLimits) -> "GateReport":
        """Set ``headline`` and ``verdict`` from the breaches and failures; returns self."""
        if self.passed:
            self.headline, self.verdict = "every check passed", []
            return self
        lines = limit_lines(self.breaches, routine.params, limits, routine.demonstration) if routine else []
        # with breaches found, these are their consequences or repeat them (they stay in the details)
        known = ("range of motion:", "velocity:", "acceleration:", "jerk:", "model: ", "table range:",
                 "routine:", "closed-loop verification: not run")
        lines += [f for f in self.failures if not (self.breaches and f.startswith(known))]
        if len(lines) > VERDICT_LINES:
            lines = lines[:VERDICT_LINES - 1] + [f"and {len(lines) - VERDICT_LINES + 1} more (see the details)"]
        self.verdict = lines
        if not self.described:
            self.headline = "export refused, nothing written: the paper's model does not describe this demonstration"
        elif self.breaches:
            n = len({(b.joint, b.kind.startswith("range")) for b in self.breaches})
            self.headline = (f"export refused, nothing written: the exoskeleton must not reproduce this "
                             f"demonstration ({n} limit{'s' if n > 1 else ''} broken)")
        else:
            self.headline = "export refused, nothing written: the routine fails the safety gate"
        return self


def _worst(values: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(np.abs(values)))
    return float(values[i]), float(t[i])


def _limit_failures(joint: str, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                    jerk: tuple[np.ndarray, np.ndarray], limits: MotionLimits, checks: dict,
                    tol: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
                    breaches: list[Breach] | None = None) -> list[str]:
    """Messages for every limit passed by more than ``tol`` (q, qd, qdd, jerk), and the breaches."""
    lim = limits.joints[joint]
    out = []
    found = [] if breaches is None else breaches
    i_lo, i_hi = int(np.argmin(q)), int(np.argmax(q))
    checks["q_min_deg"], checks["q_max_deg"] = math.degrees(q[i_lo]), math.degrees(q[i_hi])
    if q[i_lo] < lim.q_min - tol[0]:
        out.append(f"range of motion: {joint} q_d = {math.degrees(q[i_lo]):.3f} deg at t = {t[i_lo]:.3f} s is below "
                   f"[comfort.{joint}] min_deg = {math.degrees(lim.q_min):g} by {math.degrees(lim.q_min - q[i_lo]):.3f} deg")
        found.append(Breach(joint, "range_low", float(q[i_lo]), lim.q_min, float(t[i_lo])))
    if q[i_hi] > lim.q_max + tol[0]:
        out.append(f"range of motion: {joint} q_d = {math.degrees(q[i_hi]):.3f} deg at t = {t[i_hi]:.3f} s is above "
                   f"[comfort.{joint}] max_deg = {math.degrees(lim.q_max):g} by {math.degrees(q[i_hi] - lim.q_max):.3f} deg")
        found.append(Breach(joint, "range_high", float(q[i_hi]), lim.q_max, float(t[i_hi])))
    for k, (name, sym, key, unit, values, times, limit) in enumerate((
        ("velocity", "qd_d", "max_velocity_deg_s", "deg/s", qd, t, lim.velocity),
        ("acceleration", "qdd_d", "max_acceleration_deg_s2", "deg/s^2", qdd, t, lim.acceleration),
        ("jerk", "jerk", "max_jerk_deg_s3", "deg/s^3", jerk[0], jerk[1], lim.jerk),
    ), start=1):
        value, when = _worst(values, times)
        checks[f"peak_{name}_{unit.replace('/', '_').replace('^', '')}"] = abs(math.degrees(value))
        checks[f"margin_{name}"] = limit / abs(value) if value else math.inf
        if abs(value) > limit + tol[k]:
            out.append(f"{name}: {joint} |{sym}| = {abs(math.degrees(value)):.3f} {unit} at t = {when:.3f} s "
                       f"exceeds [motion.{joint}] {key} = {math.degrees(limit):g} by "
                       f"{abs(math.degrees(value)) - math.degrees(limit):.3f} {unit}")
            found.append(Breach(joint, name, value, limit, when))
    return out


def table_jerk(tables: Tables, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Jerk the firmware commands (rad/s^3) on every table interval played, and its start time."""
    D = tables.decimation
    ticks = np.arange(0, tables.total_ticks + 1, D, dtype=np.int64)
    i0, i1, _ = tick_indices(tables, ticks)
    qdd = tables.data[joint, 2].astype(np.int64)
    jerk = (qdd[i1] - qdd[i0]) * tables.scales.lsb[2] * tables.table_rate_hz
    return jerk, ticks / float(tables.control_rate_hz)


def _continuous_diagnostics(routine: Routine, limits: MotionLimits, rate_hz: int,
                            breaches: list[Breach]) -> list[str]:
    """The same limit checks on the continuous routine (when the table cannot be made)."""
    t = np.arange(0.0, routine.duration_s, 1.0 / rate_hz)
    out = []
    cont = routine.continuous(t)
    for joint in routine.joints:
        q, qd, qdd = cont[joint]
        jerk = np.diff(qdd) * rate_hz
        out += _limit_failures(joint, t, q, qd, qdd, (jerk, t[:-1]), limits, {}, CONTINUOUS_TOL, breaches)
    return out


def model_diagnostics(params: dict[str, RoutineJoint], limits: MotionLimits, periods: float = 2.0,
                      rate_hz: int = 1000, breaches: list[Breach] | None = None) -> list[str]:
    """Limit checks of the routine's settled motion (``periods`` periods once the paper's ramps are
    over; times are model times), for a routine that cannot be built. The warm-up is left out:
    the routine joins it where it is safe (:func:`elltio.export.routine.build.start_sample`)."""
    omega = next(iter(params.values())).omega
    t = SETTLED_TAU_S + np.arange(0.0, periods * 2 * math.pi / omega, 1.0 / rate_hz)
    out = []
    for joint, p in params.items():
        if joint not in limits.joints:
            continue
        q, qd, qdd = p.evaluate(t)
        jerk = np.diff(qdd) * rate_hz
        out += [f"model: {m}" for m in _limit_failures(joint, t, q, qd, qdd, (jerk, t[:-1]), limits, {},
                                                       CONTINUOUS_TOL, breaches)]
    return out


def _tolerances(routine: Routine, tables: Tables) -> dict[str, tuple[float, float, float, float]]:
    """Per joint, what rounding alone can add to q, qd, qdd and the jerk: the stated bound."""
    bound = quantisation_bound(routine, tables)
    step = tables.scales.lsb[2] * tables.table_rate_hz  # one qdd step per table interval
    return {j: (b["q_rad"], b["qd_rad_s"], b["qdd_rad_s2"], 2 * step) for j, b in bound.items()}


def untrackable(exc: Exception) -> str:
    """A reference the closed loop refused, in words (the routine is ours: no hint about finite differences)."""
    if isinstance(exc, RoughReference) and exc.quantity in ("acceleration", "jerk"):
        unit = "deg/s^2" if exc.quantity == "acceleration" else "deg/s^3"
        return (f"closed loop: the controller cannot track this routine: it asks the {exc.joint} for "
                f"{exc.value:.0f} {unit} of {exc.quantity}, where the controller follows at most {exc.limit:g} {unit}")
    return f"closed loop: the controller cannot track this routine ({exc})"


def closed_loop_lines(result: Any) -> list[str]:
    """The closed-loop verification's failure in words: a loop that diverged cannot track the routine."""
    if result.passed:
        return []
    joints = {j: v for j, v in (result.joints or {}).items() if isinstance(v, dict)}
    finite = not any("non-finite" in r for r in result.reasons)
    lost = [j for j, v in joints.items()
            if not (v.get("max_deg", 0.0) <= DIVERGED_ERROR_DEG)
            or not (v.get("peak_torque_nm", 0.0) <= DIVERGED_TORQUE_FACTOR * v.get("torque_limit_nm", math.inf))]
    if not finite or lost:
        worst = max(lost or list(joints), key=lambda j: joints[j].get("max_deg", 0.0) if finite else 0.0)
        how = ("the simulation diverged" if not finite else
               f"in simulation the {worst} ends up {min(joints[worst].get('max_deg', 0.0), 999.0):.0f} deg off "
               "its reference, asking for far more torque than its actuator gives")
        return [f"closed loop: the controller cannot track this routine ({how})"]
    return [f"closed loop: {r}" for r in (result.reasons or ["failed"])]


def run_gate(
    routine: Routine,
    limits: MotionLimits,
    *,
    config: dict[str, Any] | None = None,
    leg: Any = None,
    body: dict[str, Any] | None = None,
) -> tuple[GateReport, Tables | None]:
    """Check a routine; return the report and (when the table could be made) the tables.

    Parameters
    ----------
    routine
        The routine (:func:`elltio.export.routine.build.build_routine`).
    limits
        Motion and firmware limits.
    config
        The configuration in force (passed to the verification).
    leg
        Leg parameters for the verification (default: the verification's own).
    body
        The session's body parameters (the paper's Table 1 fields), when the fit has them.
    """
    report = GateReport(passed=False)
    t0 = time.perf_counter()
    try:
        ranges = {j: (lim.q_min, lim.q_max) for j, lim in limits.joints.items()}
        tables = quantise(routine, limits.control_rate_hz, ranges=ranges)
    except SafetyError as exc:
        report.failures.append(str(exc))
        report.failures += _continuous_diagnostics(routine, limits, limits.control_rate_hz, report.breaches)
        return report.conclude(routine, limits), None
    t, q, qd, qdd = reference(tables)
    report.timing_s["evaluate"] = time.perf_counter() - t0
    tol = _tolerances(routine, tables)
    for k, joint in enumerate(tables.joints):
        checks: dict[str, Any] = {}
        report.failures += _limit_failures(joint, t, q[:, k], qd[:, k], qdd[:, k], table_jerk(tables, k), limits,
                                           checks, tol[joint], report.breaches)
        report.checks[joint] = checks
    mem = tables.memory_bytes()
    report.checks["memory"] = dict(mem, budget=limits.memory_budget_bytes)
    if mem["total"] > limits.memory_budget_bytes:
        report.failures.append(
            f"memory: the tables take {mem['total']} B at {tables.table_rate_hz} Hz, over the budget of "
            f"{limits.memory_budget_bytes} B ([firmware] memory_budget_kib, or the --target's budget) by {mem['total'] - limits.memory_budget_bytes} B"
        )
    report.timing_s["limits"] = time.perf_counter() - t0
    if report.failures:
        report.failures.append("closed-loop verification: not run (earlier checks failed)")
        return report.conclude(routine, limits), tables
    t1 = time.perf_counter()
    report.failures += _verification(report, t, q, qd, qdd, config, leg, body)
    report.timing_s["verification"] = time.perf_counter() - t1
    report.passed = not report.failures
    return report.conclude(routine, limits), tables


def _verification(report: GateReport, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                  config: Any, leg: Any, body: Any = None) -> list[str]:
    """Run :func:`elltio.export.control.verify.verify_reference` on the table as the firmware evaluates it.

    It is not replaceable: no caller can substitute another check for it.
    """
    try:
        extra = {"body": body} if body is not None else {}
        result = verify_reference(t, q, qd, qdd, leg=leg, config=config, **extra)
    except ExportError as exc:
        return [untrackable(exc)]
    report.verification = result.to_json()
    report.verification_result = result
    return closed_loop_lines(result)
