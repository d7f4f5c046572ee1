"""The checks of one session: the export's safety gate (with its closed-loop verification
of the table itself) and the routine to draw in the report.

Used by :mod:`elltio.pipeline.run`; the stages are imported inside the functions.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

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
    """Outcome of :func:`export_and_verify`.

    ``reasons`` are the verdict's lines (at most four: each limit broken, with the joint, the
    amount, where in the demonstration and what would pass), ``headline`` the verdict in one
    sentence and ``details`` every failed check; ``described`` is False when the paper's model
    does not describe the demonstration; ``exported`` is the export's result (routine, tables,
    document) when written, else ``None``.
    """

    export_dir: Path | None
    gate: dict[str, Any] | None
    verification: Any  # elltio.export.control.verify.VerificationResult, or None (not simulated)
    reasons: list[str]
    verified_on: str
    headline: str = ""
    details: list[str] = field(default_factory=list)
    described: bool = True
    exported: Any = None  # elltio.export.exporter.ExportResult

    @property
    def passed(self) -> bool:
        """Exported (the gate passed, verification included) and nothing else failed."""
        return self.export_dir is not None and not self.reasons


#: At most this many verdict lines (the headline makes the fifth).
LEAD_LINES = 4


def _fitted_verification(fit: Mapping[str, Any], config: Mapping[str, Any]) -> tuple[Any, list[str]]:
    """The closed loop on the routine built from the fit (when the gate stopped before it): result, lines."""
    from elltio.export.control.verify import verify_fit
    from elltio.export.errors import CheckFailure, RoughReference
    from elltio.export.gate import closed_loop_lines, untrackable

    try:
        res = verify_fit({"sessions": [dict(fit)]}, session_index=0, config=config)
    except RoughReference as exc:
        return None, [untrackable(exc)]
    except CheckFailure as exc:
        return None, [f"closed loop: not simulated ({exc})"]
    return res, closed_loop_lines(res)


def export_and_verify(fit: Mapping[str, Any], export_dir: Path, config: Mapping[str, Any],
                      prescription: tuple[int, int, float] = DEFAULT_PRESCRIPTION,
                      fit_file: Path | None = None, progress: Any = None) -> Checked:
    """Export a session's fit through the safety gate, keeping the gate's closed-loop verification.

    ``fit`` is the fitting stage's result for the session (``SessionFit.to_dict()``) and
    ``config`` the configuration in force: both are handed over as objects (``fit_file``,
    where the pipeline saved the fit for the user, is only recorded in the provenance).
    The gate verifies the table itself, evaluated as the firmware will; that result
    (with its signals, for the paper's Figures 8 and 9) is the session's verification.
    When an earlier check of the gate fails, the verification is not reached there, so
    the routine built from the fit is verified instead (:func:`elltio.export.control.verify.verify_fit`),
    for the report; a loop that diverges there says "the controller cannot track this
    routine". A demonstration the paper's model does not describe is not simulated.
    ``prescription`` is (repetitions per set, sets, rest between sets in s);
    ``progress(text)`` is told each step of the export as it starts.
    """
    from elltio.export.errors import CheckFailure
    from elltio.export.exporter import export_fit

    try:
        reps, sets, rest = prescription
        result = export_fit(fit, export_dir, config=config, repetitions=reps, sets=sets, rest_s=rest,
                            fit_file=fit_file, progress=progress)
        report, exported = result.report, Path(result.out_dir)
        checked = Checked(exported, report.to_json(), None, [], "the exported table", report.headline,
                          exported=result)
    except CheckFailure as exc:
        report = getattr(exc, "report", None)
        lines = list(report.verdict) if report is not None else [str(exc)]
        details = list(report.failures) if report is not None else [str(exc)]
        checked = Checked(None, report.to_json() if report is not None else None, None, lines, "",
                          report.headline if report is not None else f"export refused, nothing written: {exc}",
                          details, report.described if report is not None else True)
    if report is not None and report.verification_result is not None:
        checked.verification = report.verification_result
        return checked
    if not checked.described:
        checked.verified_on = "nothing: the paper's model does not describe this demonstration"
        return checked
    checked.verification, lines = _fitted_verification(fit, config)
    checked.verified_on = "the routine built from the fit (the gate stopped before it)"
    checked.details += [line for line in lines if line not in checked.details]
    for line in lines:
        if len(checked.reasons) < LEAD_LINES and line not in checked.reasons:
            checked.reasons.append(line)
    return checked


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


def verify_session(fit_json: dict[str, Any], config: dict[str, Any],
                   body: Mapping[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any], bool, list[str]]:
    """Closed-loop verification of the routine a fit gives: (JSON, signals, passed, reasons).

    A routine that cannot be built or tracked is a failed verification with its reason, not an error.
    ``body``: Table 1 fields for a session that records none (see :func:`elltio.capture.body.choose_body`).
    """
    from elltio.export.control.verify import verify_fit
    from elltio.export.errors import CheckFailure, RoughReference
    from elltio.export.gate import untrackable

    try:
        res = verify_fit(fit_json, session_index=0, config=config, body=body)
    except (CheckFailure, RoughReference) as exc:
        why = untrackable(exc) if isinstance(exc, RoughReference) else str(exc)
        return {"pass": False, "joints": {}, "scenarios": {}, "reasons": [why]}, {}, False, [why]
    return res.to_json(), dict(res.signals or {}), bool(res.passed), [str(r) for r in res.reasons]
