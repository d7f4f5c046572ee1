"""Orchestration: from a demonstration to a verified, exported exercise, with a report.

:func:`process_session` is the one flow every entry point shares: read the
session, fit the paper's trajectory, export the firmware tables through the safety
gate, run the closed-loop verification, write the report. :func:`run_session`,
:func:`run_port` and :func:`elltio.pipeline.demo.run_demo` bring a session to it from a directory, from
a real brace or from the built-in brace simulator over a real pseudo-terminal;
:func:`elltio.pipeline.batch.run_batch` does it for every session under a folder.

The stages are imported inside the functions, so this module imports while a
stage is being built.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from elltio.capture.body import choose_body, recorded_body
from elltio.capture.config import comfort_limits
from elltio.capture.session import Recording, atomic_write_text, read_recording
from elltio.pipeline.batch import run_batch  # noqa: F401  (re-exported: the batch flow lives in elltio.pipeline.batch)
from elltio.pipeline.checks import (Checked, check_new_out, check_prescription_counts, drop_refused_tables,
                                    export_and_verify, prescription_for, refused_routine, routine_of)
from elltio.pipeline.report import SessionReport, write_session_report

@dataclass
class SessionResult:
    """What :func:`process_session` produced for one session.

    Attributes
    ----------
    session
        The session directory (or CSV) processed.
    out_dir
        Where the fit, the tables, the verification and the report were written.
    report
        The session's ``report.html``.
    passed
        True when the export's safety gate and the verification both passed.
    reasons
        Why it failed (empty when it passed): the verdict's lines.
    fit
        The fitting stage's JSON for the session.
    verification
        The verification's JSON (``None`` when it could not run).
    export_dir
        The exported tables' directory (``None`` when the gate refused them).
    timings_s
        Wall time of each step (s).
    link
        Samples, gaps and samples lost.
    headline
        The verdict in one sentence.
    """

    session: Path
    out_dir: Path
    report: Path
    passed: bool
    reasons: list[str]
    fit: dict[str, Any]
    verification: dict[str, Any] | None = None
    export_dir: Path | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    link: dict[str, Any] = field(default_factory=dict)
    headline: str = ""

    def summary(self) -> dict[str, Any]:
        """One line of the index page."""
        v = self.verification or {}
        row: dict[str, Any] = {"session": self.fit.get("session_id") or self.out_dir.name,
                               "exercise": self.fit.get("exercise"), "verdict": "PASS" if self.passed else "FAIL"}
        for joint, jv in (v.get("joints") or {}).items():
            if isinstance(jv, Mapping) and "rms_deg" in jv:
                row[f"{joint}_rms_deg"] = jv["rms_deg"]
        row.update(self.link)
        row["reasons"] = "; ".join(self.reasons)
        parent = self.out_dir.parent
        row["report"] = str(self.report.relative_to(parent)) if parent in self.report.parents else str(self.report)
        return row


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (numpy values converted)."""
    atomic_write_text(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def fit_session(rec: Recording, *, joints: list[str] | None = None, form: str = "intended") -> dict[str, Any]:
    """Fit a recording with the fitting stage; the session's JSON (``SessionFit.to_dict()``)."""
    from elltio.fitting.session_fit import fit_recording

    return fit_recording(rec, joints=joints, form=form).to_dict()


def process_session(session: str | Path, out_dir: str | Path, *, config_file: str | Path | None = None,
                    form: str = "intended", prescription: tuple[int, int, float] | None = None,
                    body: Mapping[str, Any] | None = None, view: Any = None,
                    progress: Callable[[str], None] | None = None, side: str = "r") -> SessionResult:
    """Fit, export (through the safety gate), verify and report one recorded session.

    Parameters
    ----------
    session
        A session directory, a samples CSV or an OpenSim motion (its ``side``, r or l).
    out_dir
        Output folder: ``fit.json``, ``export/`` (trajectory.h/.c/.bin/.json, only when
        the gate passes), ``verification.json``, ``report.html`` and ``figures/*.png``.
    config_file
        A clinic TOML file over the defaults in ``data/``.
    form
        The trajectory reading fitted (``"intended"`` by default).
    prescription
        (repetitions per set, sets, rest between sets in s) of the exported routine;
        default: the paper's for its exercises (:data:`elltio.pipeline.checks.PRESCRIPTIONS`),
        else the exporter's.
    body
        Table 1 fields for a recording without a body (``--body``); the session's own
        body is simulated when it has one (a different ``body`` is refused), else the
        paper's volunteer. ``fit.json``, ``trajectory.json``, ``verification.json`` and
        the report say which (``body``, ``body_source``, ``body_defaults``).
    view
        A :class:`elltio.pipeline.webview.WebView` that shows the fit and the verdict as they come.
    progress
        Told each step as it starts (``progress(text)``), for a status line.

    Raises
    ------
    elltio.capture.errors.SessionError, elltio.fitting.errors.InputError, elltio.export.errors.InputError
        Bad input (exit 2 at the command line); a failed check is a result, not an error.
        Whatever this call wrote into ``out_dir`` is removed first (a recorded session stays).
    """
    out = Path(out_dir)
    before = set(os.listdir(out)) if out.is_dir() else None
    try:
        return _process(session, out, config_file, form, prescription, body, view, progress, side)
    except BaseException:
        _remove_new_outputs(out, before)
        raise


def _remove_new_outputs(out: Path, before: set[str] | None) -> None:
    """Remove what appeared in ``out`` since ``before`` (never a session directory)."""
    if not out.is_dir():
        return
    for name in sorted(set(os.listdir(out)) - (before or set())):
        path = out / name
        if name == "session" or (path / "session.json").exists():
            continue
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
    if before is None and not any(out.iterdir()):
        out.rmdir()


def _process(session: str | Path, out: Path, config_file: str | Path | None, form: str,
             prescription: tuple[int, int, float] | None, body: Mapping[str, Any] | None,
             view: Any, progress: Callable[[str], None] | None, side: str = "r") -> SessionResult:
    from elltio.export.envelope import load_checked_config

    cfg = load_checked_config(config_file)
    timings: dict[str, float] = {}
    say = progress or (lambda _text: None)
    t0 = time.perf_counter()
    say(f"fitting {session}")
    rec = read_recording(session, side=side)
    _show(view, "status", text="fitting the trajectory…")
    fit = fit_session(rec, form=form)
    fit.update(choose_body(recorded_body(fit, str(session)), body, str(session)).fields())
    _show(view, "fit", rec=rec, fit=fit)
    write_json(out / "fit.json", {"sessions": [fit]})
    timings["fit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan = prescription_for(fit.get("exercise"), prescription)
    say(f"export: routine, safety gate and closed-loop verification ({plan[1]} x {plan[0]} repetitions)")
    # the fit and the configuration go on as objects; fit.json is for the user, not the hand-off
    checked = drop_refused_tables(export_and_verify(fit, out / "export", cfg, plan, fit_file=out / "fit.json",
                                                     progress=progress))
    result = checked.verification
    verification = result.to_json() if result is not None else {"pass": False, "joints": {}, "scenarios": {},
                                                                 "reasons": list(checked.details)}
    verification["verified_on"] = checked.verified_on
    verification["body"] = {k: fit[k] for k in ("body", "body_source", "body_defaults")}
    verification["gate"] = {k: v for k, v in (checked.gate or {}).items() if k != "verification"} or None
    write_json(out / "verification.json", verification)
    _show(view, "verdict", passed=checked.passed, reasons=checked.reasons, verification=verification)
    timings["export_and_verify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    say("writing the report")
    export_info = _export_info(checked, cfg, fit, plan)
    signals = dict(result.signals or {}) if result is not None else {}
    report = write_session_report(out, SessionReport(rec, fit, verification, signals, export_info, checked.passed,
                                                     checked.reasons, checked.headline, checked.details,
                                                     checked.described))
    timings["report"] = time.perf_counter() - t0
    return SessionResult(Path(session), out, report, checked.passed, checked.reasons, fit, verification,
                         checked.export_dir, timings, _link_summary(rec), checked.headline)


def _show(view: Any, stage: str, **data: Any) -> None:
    """Hand a stage's result to the live page, if one is open."""
    if view is not None:
        from elltio.pipeline.webreplay import show_stage

        show_stage(view, stage, **data)


def _export_info(checked: Checked, cfg: dict[str, Any], fit: dict[str, Any],
                 plan: tuple[int, int, float]) -> dict[str, Any]:
    """What the report shows of the export: files, routine, and every limit it was checked against."""
    export_dir = checked.export_dir
    exported = checked.exported if export_dir is not None else None
    doc = exported.document if exported is not None else {}
    return {
        "prescription": {"repetitions_per_set": plan[0], "sets": plan[1], "rest_s": plan[2]},
        "routine_summary": {k: doc.get(k) for k in ("routine", "memory_bytes", "quantisation_bound") if k in doc},
        "dir": export_dir, "error": checked.headline if export_dir is None else None,
        "limits": comfort_limits(cfg["limits"]),
        "files": sorted(str(p) for p in export_dir.iterdir()) if export_dir else [],
        "routine": routine_of(exported.tables) if exported is not None else refused_routine(fit, cfg, plan),
        "motion_limits": {k: v for k, v in cfg["limits"].items() if k != "comfort"},
        "summary": (checked.gate or {}).get("checks"),
        "thresholds": {k: v for k, v in cfg["verification"].items() if not isinstance(v, dict)},
    }


def _link_summary(rec: Recording) -> dict[str, Any]:
    gaps = [g for g in rec.meta.get("gaps") or [] if isinstance(g, dict)]
    return {"samples": int(rec.t.size), "gaps": len(gaps),
            "samples_lost": int(sum(int(g.get("samples_missing") or 0) for g in gaps))}


def run_session(session_dir: str | Path, out_dir: str | Path, *, config_file: str | Path | None = None,
                form: str = "intended", prescription: tuple[int, int, float] | None = None,
                body: Mapping[str, Any] | None = None,
                progress: Callable[[str], None] | None = None, side: str = "r") -> SessionResult:
    """The whole flow on a recorded session (``elltio run --session``); see :func:`process_session`.

    ``out_dir`` must be new (:func:`check_new_out`).
    """
    check_new_out(out_dir)
    check_prescription_counts(prescription)
    return process_session(session_dir, out_dir, config_file=config_file, form=form, prescription=prescription,
                           body=body, progress=progress, side=side)


def run_port(port: str, out_dir: str | Path, *, duration_s: float | None = None, patient_id: str | None = None,
             exercise: str | None = None, config_file: str | Path | None = None,
             prescription: tuple[int, int, float] | None = None,
             capture_options: Mapping[str, Any] | None = None, view: Any = None,
             progress: Callable[[str], None] | None = None) -> SessionResult:
    """Record a session from a real brace on ``port``, then the whole flow (``elltio run --port``).

    ``view``: a :class:`elltio.pipeline.webview.WebView` showing the capture, the fit and the verdict.

    Raises
    ------
    elltio.capture.errors.LinkError
        The port cannot be opened or vanishes (exit 3 at the command line).
    """
    from elltio.capture.capture import capture_session
    from elltio.export.envelope import load_checked_config

    out = check_new_out(out_dir)
    check_prescription_counts(prescription)
    cfg = load_checked_config(config_file)
    link = cfg["brace"].get("link", {})
    options = {"baud": int(link.get("baud", 115200)), "api_mode": int(link.get("api_mode", 2)),
               **dict(capture_options or {})}
    if duration_s is not None:
        options["duration_s"] = duration_s
    if patient_id is not None:
        options["patient_id"] = patient_id
    if exercise is not None:
        options["exercise"] = exercise
    if view is not None:
        from elltio.pipeline.webview import TeeView

        options.setdefault("live", TeeView(view))
    summary = capture_session(port, out / "session", config=cfg, **options)
    return process_session(summary.directory, out, config_file=config_file, prescription=prescription, view=view,
                           progress=progress)


