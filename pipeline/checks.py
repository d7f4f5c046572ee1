"""The checks of one session: the export's safety gate (with its closed-loop verification
of the table itself) and the routine to draw in the report.

Used by :mod:`elltio.pipeline.run`; the stages are imported inside the functions.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from elltio.capture.config import load_config
from elltio.pipeline.errors import PipelineError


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


def check_new_out(out_dir: str | Path) -> Path:
    """Check that a run's ``--out`` is new: missing or an empty directory (nothing is created).

    A run never writes into a used directory: earlier tables there would stay beside a
    refusal and still pass ``elltio verify``. Raises :class:`PipelineError` (exit status 2).
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        what = "a directory that is not empty" if out.is_dir() else "not a directory"
        raise PipelineError(f"{out}: --out is {what}; a run writes into a new directory "
                            "(nothing is overwritten): choose another --out")
    return out


def check_prescription_counts(prescription: tuple[int, int, float] | None) -> None:
    """Refuse counts the firmware cannot hold before anything is recorded or fitted."""
    if prescription is not None:
        from elltio.export.routine.length import check_counts

        check_counts(*prescription)


def drop_refused_tables(checked: Checked) -> Checked:
    """A failed session keeps no table: tables written before a later check failed are removed."""
    if checked.reasons and checked.export_dir is not None and Path(checked.export_dir).is_dir():
        shutil.rmtree(checked.export_dir)
        checked.reasons.append(f"the tables written to {checked.export_dir} were removed: a failed session keeps none")
        checked.export_dir = None
    return checked


@dataclass
class Checked:
    """Outcome of :func:`export_and_verify`."""

    export_dir: Path | None
    gate: dict[str, Any] | None
    verification: Any  # elltio.export.control.verify.VerificationResult, or None
    reasons: list[str]
    verified_on: str

    @property
    def passed(self) -> bool:
        """Exported (the gate passed, verification included) and nothing else failed."""
        return self.export_dir is not None and not self.reasons


def export_and_verify(fit_file: Path, export_dir: Path, config: dict[str, Any],
                      config_file: str | Path | None,
                      prescription: tuple[int, int, float] = DEFAULT_PRESCRIPTION,
                      progress: Any = None) -> Checked:
    """Export the fit through the safety gate, keeping the gate's closed-loop verification.

    The gate verifies the table itself, evaluated as the firmware will; that result
    (with its signals, for the paper's Figures 8 and 9) is the session's verification.
    When an earlier check of the gate fails, the verification is not reached there, so
    the fit's smooth reference is verified instead (:func:`elltio.export.control.verify.verify_fit`),
    for the report. ``prescription`` is (repetitions per set, sets, rest between sets in s);
    ``progress(text)`` is told each step of the export as it starts.
    """
    from elltio.export.errors import SafetyError
    from elltio.export.exporter import export_routine
    from elltio.export.control.verify import verify_fit

    try:
        reps, sets, rest = prescription
        result = export_routine(fit_file, export_dir, repetitions=reps, sets=sets, rest_s=rest,
                                config_file=config_file, progress=progress)
        report, reasons, exported = result.report, [], Path(result.out_dir)
    except SafetyError as exc:
        report = getattr(exc, "report", None)
        reasons = list(report.failures) if report is not None else [str(exc)]
        reasons = [f"safety gate: {r}" for r in reasons]
        exported = None
    gate = report.to_json() if report is not None else None
    if report is not None and report.verification_result is not None:
        return Checked(exported, gate, report.verification_result, reasons, "the exported table")
    fit_json = json.loads(Path(fit_file).read_text(encoding="utf-8"))
    res = verify_fit(fit_json, session_index=0, config=config)
    reasons += [f"closed-loop verification (fitted reference): {r}" for r in res.reasons]
    return Checked(exported, gate, res, reasons, "the fitted reference (the gate stopped before it)")


def routine_of(export_dir: Path | None, control_rate_hz: float = 1000.0,
               every_s: float = 0.05) -> dict[str, dict[str, np.ndarray]]:
    """The exported routine per joint (``{"knee": {"t", "q"}}``), as the firmware evaluates it.

    Read back from ``trajectory.bin`` (:func:`elltio.export.firmware.binfmt.load_table_reference`) and
    thinned to one point every ``every_s`` seconds for plotting.
    """
    if export_dir is None:
        return {}
    from elltio.export.firmware.binfmt import load_table_reference

    t, q_d, _qd, _qdd = load_table_reference(export_dir, control_rate_hz)
    step = max(1, int(round(every_s * control_rate_hz)))
    q_d = np.asarray(q_d, dtype=float)
    return {joint: {"t": np.asarray(t)[::step], "q": q_d[::step, i]} for i, joint in enumerate(("knee", "ankle"))}


def refused_routine(fit_file: Path, config_file: str | Path | None,
                    prescription: tuple[int, int, float] = DEFAULT_PRESCRIPTION,
                    every_s: float = 0.05) -> dict[str, dict[str, np.ndarray]]:
    """The routine the safety gate refused, evaluated continuously, for the report's figure.

    Nothing was written, so there is no table to read back: the routine is rebuilt as the
    exporter builds it (same prescription) and drawn where it leaves the limits.
    Empty when it cannot even be built.
    """
    from elltio.export.errors import ExportError
    from elltio.export.routine.fitinput import load_fit
    from elltio.export.routine.motion import motion_limits
    from elltio.export.routine.build import build_routine

    try:
        fit, _provenance = load_fit(fit_file)
        reps, sets, rest = prescription
        routine = build_routine(fit, motion_limits(load_config(config_file)), repetitions=reps, sets=sets, rest_s=rest)
    except ExportError:
        return {}
    t = np.arange(0.0, routine.duration_s, every_s)
    return {joint: {"t": t, "q": values[0]} for joint, values in routine.continuous(t).items()}


def verify_session(fit_json: dict[str, Any], config: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], bool, list[str]]:
    """Closed-loop verification of a fit's smooth reference: (JSON, signals, passed, reasons)."""
    from elltio.export.control.verify import verify_fit

    res = verify_fit(fit_json, session_index=0, config=config)
    return res.to_json(), dict(res.signals or {}), bool(res.passed), [str(r) for r in res.reasons]


def control_rate(export_dir: Path | None) -> float:
    if export_dir is None:
        return 1000.0
    doc = json.loads((export_dir / "trajectory.json").read_text(encoding="utf-8"))
    for key in ("control_rate_hz",):
        for table in (doc, doc.get("header", {}), doc.get("tables", {}), doc.get("rates", {})):
            if isinstance(table, dict) and isinstance(table.get(key), (int, float)):
                return float(table[key])
    return 1000.0
