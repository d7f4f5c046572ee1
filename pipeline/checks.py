"""The checks of one session: the export's safety gate (with its closed-loop verification
of the table itself) and the routine to draw in the report.

Used by :mod:`elltio.pipeline.run`; the stages are imported inside the functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np


#: The paper's prescriptions (repetitions per set, sets, rest between sets in s). Exercise 1:
#: "3 sets of 15 repetitions and resting 30 seconds between each set"; exercise 2: "3 set of
#: 20 seconds each one and resting 10 seconds", i.e. 3 repetitions of its 6.155 s period.
PRESCRIPTIONS: dict[str, tuple[int, int, float]] = {"exercise1": (15, 3, 30.0), "exercise2": (3, 3, 10.0)}
#: Without a prescription: the exporter's defaults (10 repetitions, one set).
DEFAULT_PRESCRIPTION = (10, 1, 30.0)


def prescription_for(exercise: str | None, given: tuple[int, int, float] | None = None) -> tuple[int, int, float]:
    """(repetitions, sets, rest_s): as given, else the paper's for the exercise, else the exporter's."""
    if given is not None:
        return given
    return PRESCRIPTIONS.get(str(exercise), DEFAULT_PRESCRIPTION)


@dataclass
class Checked:
    """Outcome of :func:`export_and_verify`.

    Attributes
    ----------
    export_dir
        The written table directory (``None`` when the gate refused).
    gate
        The gate's report as JSON (``None`` when it could not run).
    verification
        The closed-loop verification (:class:`elltio.export.control.verify.VerificationResult`).
    reasons
        Why it failed (empty when it passed).
    verified_on
        What the verification simulated: the exported table or the fitted reference.
    exported
        The export's result (routine, tables, document) when written, else ``None``.
    """

    export_dir: Path | None
    gate: dict[str, Any] | None
    verification: Any
    reasons: list[str]
    verified_on: str
    exported: Any = None  # elltio.export.exporter.ExportResult

    @property
    def passed(self) -> bool:
        """Exported (the gate passed, verification included) and nothing else failed."""
        return self.export_dir is not None and not self.reasons


def export_and_verify(fit: Mapping[str, Any], export_dir: Path, config: Mapping[str, Any],
                      prescription: tuple[int, int, float] = DEFAULT_PRESCRIPTION,
                      fit_file: Path | None = None) -> Checked:
    """Export a session's fit through the safety gate, keeping the gate's closed-loop verification.

    ``fit`` is the fitting stage's result for the session (``SessionFit.to_dict()``) and
    ``config`` the configuration in force: both are handed over as objects (``fit_file``,
    where the pipeline saved the fit for the user, is only recorded in the provenance).
    The gate verifies the table itself, evaluated as the firmware will; that result
    (with its signals, for the paper's Figures 8 and 9) is the session's verification.
    When an earlier check of the gate fails, the verification is not reached there, so
    the fit's smooth reference is verified instead (:func:`elltio.export.control.verify.verify_fit`),
    for the report. ``prescription`` is (repetitions per set, sets, rest between sets in s).
    """
    from elltio.export.control.verify import verify_fit
    from elltio.export.errors import SafetyError
    from elltio.export.exporter import export_fit

    result = None
    try:
        reps, sets, rest = prescription
        result = export_fit(fit, export_dir, config=config, repetitions=reps, sets=sets, rest_s=rest,
                            fit_file=fit_file)
        report, reasons, exported = result.report, [], Path(result.out_dir)
    except SafetyError as exc:
        report = getattr(exc, "report", None)
        reasons = list(report.failures) if report is not None else [str(exc)]
        reasons = [f"safety gate: {r}" for r in reasons]
        exported = None
    gate = report.to_json() if report is not None else None
    if report is not None and report.verification_result is not None:
        return Checked(exported, gate, report.verification_result, reasons, "the exported table", result)
    res = verify_fit({"sessions": [dict(fit)]}, session_index=0, config=config)
    reasons += [f"closed-loop verification (fitted reference): {r}" for r in res.reasons]
    return Checked(exported, gate, res, reasons, "the fitted reference (the gate stopped before it)", result)


def routine_of(tables: Any, every_s: float = 0.05) -> dict[str, dict[str, np.ndarray]]:
    """The exported routine per joint (``{"knee": {"t", "q"}}``), as the firmware evaluates it.

    ``tables`` are the export's :class:`elltio.export.firmware.tables.Tables` (they carry
    their control rate); evaluated with the firmware's integer arithmetic
    (:func:`elltio.export.firmware.tables.reference`) and thinned to one point every
    ``every_s`` seconds for plotting.
    """
    if tables is None:
        return {}
    from elltio.export.firmware.tables import reference

    t, q_d, _qd, _qdd = reference(tables)
    step = max(1, int(round(every_s * tables.control_rate_hz)))
    q_d = np.asarray(q_d, dtype=float)
    return {joint: {"t": np.asarray(t)[::step], "q": q_d[::step, i]} for i, joint in enumerate(("knee", "ankle"))}


def refused_routine(fit: Mapping[str, Any], config: Mapping[str, Any],
                    prescription: tuple[int, int, float] = DEFAULT_PRESCRIPTION,
                    every_s: float = 0.05) -> dict[str, dict[str, np.ndarray]]:
    """The routine the safety gate refused, evaluated continuously, for the report's figure.

    Nothing was written, so there is no table: the routine is rebuilt from the session's
    fit as the exporter builds it (same prescription, same configuration) and drawn where
    it leaves the limits. Empty when it cannot even be built.
    """
    from elltio.export.errors import ExportError
    from elltio.export.routine.build import build_routine
    from elltio.export.routine.fitinput import fit_from_session
    from elltio.export.routine.motion import motion_limits

    try:
        params, _provenance = fit_from_session(fit)
        reps, sets, rest = prescription
        routine = build_routine(params, motion_limits(dict(config)), repetitions=reps, sets=sets, rest_s=rest)
    except ExportError:
        return {}
    t = np.arange(0.0, routine.duration_s, every_s)
    return {joint: {"t": t, "q": values[0]} for joint, values in routine.continuous(t).items()}


def verify_session(fit_json: dict[str, Any], config: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], bool, list[str]]:
    """Closed-loop verification of a fit's smooth reference: (JSON, signals, passed, reasons)."""
    from elltio.export.control.verify import verify_fit

    res = verify_fit(fit_json, session_index=0, config=config)
    return res.to_json(), dict(res.signals or {}), bool(res.passed), [str(r) for r in res.reasons]
