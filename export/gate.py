"""The safety gate: nothing is written unless the table, as the firmware evaluates it, is safe.

Checks, in order: table range (int16 at the stated scales, :func:`elltio.export.firmware.tables.quantise`),
then on the firmware reference at every control tick (:func:`elltio.export.firmware.tables.reference`):
range of motion (the comfort range), velocity, acceleration, jerk (the slope of the
firmware's linear qdd, per table interval), the memory budget, and finally the
closed-loop verification (:func:`elltio.export.control.verify.verify_reference`) on that same
reference. Every failure names the limit, the joint, the time and the excess.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.export.errors import ExportError, SafetyError
from elltio.fitting.model import evaluate
from elltio.export.routine.motion import MotionLimits
from elltio.export.routine.build import Routine
from elltio.export.firmware.tables import Tables, quantise, reference, tick_indices
from elltio.export.control.verify import verify_reference



class GateFailure(SafetyError):
    """The gate refused a routine; ``report`` holds every failed check."""

    def __init__(self, report: "GateReport") -> None:
        super().__init__("safety gate failed: " + "; ".join(report.failures))
        self.report = report


@dataclass
class GateReport:
    """Result of the gate: ``passed``, the failure messages, the measured peaks and timings."""

    passed: bool
    failures: list[str] = field(default_factory=list)
    checks: dict[str, Any] = field(default_factory=dict)
    verification: dict[str, Any] | None = None
    timing_s: dict[str, float] = field(default_factory=dict)
    #: The verification's full result (signals for the paper's Figures 8 and 9), when it ran.
    verification_result: Any = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"pass": self.passed, "failures": list(self.failures), "checks": self.checks,
                "verification": self.verification, "timing_s": self.timing_s}


def _worst(values: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    i = int(np.argmax(np.abs(values)))
    return float(values[i]), float(t[i])


def _limit_failures(joint: str, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                    jerk: tuple[np.ndarray, np.ndarray], limits: MotionLimits, checks: dict) -> list[str]:
    lim = limits.joints[joint]
    out = []
    i_lo, i_hi = int(np.argmin(q)), int(np.argmax(q))
    checks["q_min_deg"], checks["q_max_deg"] = math.degrees(q[i_lo]), math.degrees(q[i_hi])
    if q[i_lo] < lim.q_min:
        out.append(f"range of motion: {joint} q_d = {math.degrees(q[i_lo]):.3f} deg at t = {t[i_lo]:.3f} s is below "
                   f"[comfort.{joint}] min_deg = {math.degrees(lim.q_min):g} by {math.degrees(lim.q_min - q[i_lo]):.3f} deg")
    if q[i_hi] > lim.q_max:
        out.append(f"range of motion: {joint} q_d = {math.degrees(q[i_hi]):.3f} deg at t = {t[i_hi]:.3f} s is above "
                   f"[comfort.{joint}] max_deg = {math.degrees(lim.q_max):g} by {math.degrees(q[i_hi] - lim.q_max):.3f} deg")
    for name, sym, key, unit, values, times, limit in (
        ("velocity", "qd_d", "max_velocity_deg_s", "deg/s", qd, t, lim.velocity),
        ("acceleration", "qdd_d", "max_acceleration_deg_s2", "deg/s^2", qdd, t, lim.acceleration),
        ("jerk", "jerk", "max_jerk_deg_s3", "deg/s^3", jerk[0], jerk[1], lim.jerk),
    ):
        value, when = _worst(values, times)
        checks[f"peak_{name}_{unit.replace('/', '_').replace('^', '')}"] = abs(math.degrees(value))
        checks[f"margin_{name}"] = limit / abs(value) if value else math.inf
        if abs(value) > limit:
            out.append(f"{name}: {joint} |{sym}| = {abs(math.degrees(value)):.3f} {unit} at t = {when:.3f} s "
                       f"exceeds [motion.{joint}] {key} = {math.degrees(limit):g} by "
                       f"{abs(math.degrees(value)) - math.degrees(limit):.3f} {unit}")
    return out


def table_jerk(tables: Tables, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Jerk the firmware commands (rad/s^3) on every table interval played, and its start time."""
    D = tables.decimation
    ticks = np.arange(0, tables.total_ticks + 1, D, dtype=np.int64)
    i0, i1, _ = tick_indices(tables, ticks)
    qdd = tables.data[joint, 2].astype(np.int64)
    jerk = (qdd[i1] - qdd[i0]) * tables.scales.lsb[2] * tables.table_rate_hz
    return jerk, ticks / float(tables.control_rate_hz)


def _continuous_diagnostics(routine: Routine, limits: MotionLimits, rate_hz: int) -> list[str]:
    """The same limit checks on the continuous routine (when the table cannot be made)."""
    t = np.arange(0.0, routine.duration_s, 1.0 / rate_hz)
    out = []
    cont = routine.continuous(t)
    for joint in routine.joints:
        q, qd, qdd = cont[joint]
        jerk = np.diff(qdd) * rate_hz
        out += _limit_failures(joint, t, q, qd, qdd, (jerk, t[:-1]), limits, {})
    return out


def model_diagnostics(params: dict[str, Any], limits: MotionLimits, duration_s: float = 60.0,
                      rate_hz: int = 1000) -> list[str]:
    """Limit checks of the bare model (times are model times), for a routine that cannot be built."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    out = []
    for joint, p in params.items():
        if joint not in limits.joints:
            continue
        q, qd, qdd = evaluate(t, p.with_(t_shift=0.0))
        jerk = np.diff(qdd) * rate_hz
        out += [f"model: {m}" for m in _limit_failures(joint, t, q, qd, qdd, (jerk, t[:-1]), limits, {})]
    return out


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
        report.failures += _continuous_diagnostics(routine, limits, limits.control_rate_hz)
        return report, None
    t, q, qd, qdd = reference(tables)
    report.timing_s["evaluate"] = time.perf_counter() - t0
    for k, joint in enumerate(tables.joints):
        checks: dict[str, Any] = {}
        report.failures += _limit_failures(joint, t, q[:, k], qd[:, k], qdd[:, k], table_jerk(tables, k), limits, checks)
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
        return report, tables
    t1 = time.perf_counter()
    report.failures += _verification(report, t, q, qd, qdd, config, leg, body)
    report.timing_s["verification"] = time.perf_counter() - t1
    report.passed = not report.failures
    return report, tables


def _verification(report: GateReport, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                  config: Any, leg: Any, body: Any = None) -> list[str]:
    """Run :func:`elltio.export.control.verify.verify_reference` on the table as the firmware evaluates it.

    It is not replaceable: no caller can substitute another check for it.
    """
    try:
        extra = {"body": body} if body is not None else {}
        result = verify_reference(t, q, qd, qdd, leg=leg, config=config, **extra)
    except ExportError as exc:
        return [f"closed-loop verification refused the reference: {exc}"]
    report.verification = result.to_json()
    report.verification_result = result
    if result.passed:
        return []
    return [f"closed-loop verification: {r}" for r in (result.reasons or ["failed"])]
