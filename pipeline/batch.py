"""Batch: fit and verify every session under a folder, tabulate, and follow each patient.

``run_batch`` fits the sessions in parallel processes (the fitting stage's
``fit_many``), verifies each fit in closed loop, writes one table row per session and
joint (CSV or Parquet) and a summary page that follows each patient across sessions,
ordered by the session's start time (``session.json``): range of motion, speed, holds
and fit quality over the dates. A session that cannot be read or fitted is listed with
its reason and does not stop the batch.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from elltio.capture.body import recorded_body
from elltio.capture.names import csv_text, validate_patient_id
from elltio.capture.session import atomic_write_bytes, atomic_write_text, read_meta
from elltio.pipeline.errors import PipelineError
from elltio.pipeline.figures import new_figure, png_bytes
from elltio.pipeline.markup import CSS, esc, table

Progress = Callable[[int, int], None]
START_KEYS = ("start_utc", "start_time", "started_utc", "start")
TREND_COLUMNS = (("rom_deg", "range of motion (deg)"), ("speed_deg_per_min", "speed (deg/min)"),
                 ("hold_high_s", "hold at the top (s)"), ("rmse_deg", "fit RMSE (deg)"))


@dataclass
class BatchRunResult:
    """Result of :func:`run_batch`.

    Attributes
    ----------
    table
        The table written (one row per session and joint).
    summary
        The patients' summary page.
    rows
        The table's rows.
    failures
        ``(session, reason)`` for each session that could not be read, fitted or verified.
    failed_checks
        Sessions whose closed-loop verification failed.
    """

    table: Path
    summary: Path
    rows: list[dict[str, Any]]
    failures: list[tuple[str, str]] = field(default_factory=list)
    failed_checks: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every session was fitted and verified and passed."""
        return not self.failures and not self.failed_checks


def find_sessions(root: str | Path) -> list[Path]:
    """Every session directory (a folder with ``session.json``) under ``root``, sorted.

    Raises
    ------
    PipelineError
        When ``root`` is not a folder or holds no session.
    """
    root = Path(root)
    if not root.is_dir():
        raise PipelineError(f"{root}: not a folder of sessions")
    found = sorted({p.parent for p in root.rglob("session.json")})
    if not found:
        raise PipelineError(f"{root}: no session under it (expected folders holding session.json)")
    return found


def session_start(meta: Mapping[str, Any]) -> str | None:
    """The session's start time as session.json records it (ISO 8601), or ``None``."""
    for key in START_KEYS:
        if meta.get(key):
            return str(meta[key])
    return None


def _g(mapping: Mapping[str, Any] | None, *keys: str) -> Any:
    for key in keys:
        if mapping and mapping.get(key) is not None:
            return mapping[key]
    return None


def _deg(value: Any) -> float | None:
    return None if value is None else math.degrees(float(value))


def _body_columns(fit: Mapping[str, Any], verification: Mapping[str, Any] | None) -> dict[str, Any]:
    """The body simulated (the verification's when it ran, else the fit's) and its source."""
    body = (verification or {}).get("body") or fit
    values = body.get("body") or {}
    return {"body_source": body.get("body_source"), "body_mass_kg": values.get("mass_kg"),
            "body_height_m": values.get("height_m")}


def joint_rows(fit: Mapping[str, Any], meta: Mapping[str, Any], verification: Mapping[str, Any] | None,
               source: str) -> list[dict[str, Any]]:
    """Table rows (one per moving joint) of one session: CPM terms, fit quality, verification."""
    rows = []
    vj = (verification or {}).get("joints") or {}
    for joint, jf in (fit.get("joints") or {}).items():
        if jf.get("static"):
            continue
        model = jf.get("cpm") or {}
        cpm = {**model, **{k: v for k, v in (model.get("measured") or {}).items() if v is not None}}
        cycles = jf.get("cycles") or {}
        omega = float(jf["omega"])
        rows.append({
            "patient_id": meta.get("patient_id") or fit.get("patient_id"),
            "session_id": meta.get("session_id") or fit.get("session_id") or Path(source).name,
            "start": session_start(meta), "exercise": meta.get("exercise") or fit.get("exercise"),
            "joint": joint, "source": source,
            "rom_deg": _g(cpm, "rom_span_deg"), "rom_min_deg": _g(cpm, "rom_min_deg"),
            "rom_max_deg": _g(cpm, "rom_max_deg"), "speed_deg_per_min": _g(cpm, "speed_deg_min"),
            "hold_high_s": _g(cpm, "pause_high_s"), "hold_low_s": _g(cpm, "pause_low_s"),
            "period_s": 2 * math.pi / omega if omega else None,
            "B_deg": _deg(jf["B"]), "C_deg": _deg(jf["C"]),
            "rmse_deg": _deg(jf.get("rmse")), "r2": jf.get("r2"), "n_cycles": cycles.get("n_cycles"),
            "verified": None if verification is None else bool(verification.get("pass")),
            "track_rms_deg": _g(vj.get(joint), "rms_deg"), "track_max_deg": _g(vj.get(joint), "max_deg"),
            **_body_columns(fit, verification),
        })
    return rows


def patient_figure(frame: pd.DataFrame, patient: str) -> Figure:
    """Range of motion, speed, hold and fit quality of one patient over the session dates."""
    fig = new_figure(9.0, 6.5, wspace=0.35, bottom_in=0.9)
    fig.suptitle(f"patient {patient}: sessions over time")
    dates = pd.to_datetime(frame["start"], errors="coerce", utc=True)
    x = dates.dt.tz_localize(None) if dates.notna().all() else pd.Series(np.arange(len(frame)), index=frame.index)
    for i, (column, label) in enumerate(TREND_COLUMNS):
        ax = fig.add_subplot(2, 2, i + 1)
        for (joint, exercise), part in frame.groupby(["joint", "exercise"], dropna=False):
            values = pd.to_numeric(part[column], errors="coerce")
            ax.plot(x[part.index], values, "o-", label=f"{joint} {exercise}")
        ax.set_ylabel(label)
        ax.tick_params(axis="x", labelrotation=25, labelsize=7)
        if i == 0:
            ax.legend(fontsize=7)
    return fig


def write_summary(out: Path, frame: pd.DataFrame, failures: list[tuple[str, str]]) -> Path:
    """The patients' page (figures embedded and written as PNG); returns its path."""
    parts = [f"<h1>elltio batch: {frame['session_id'].nunique() if len(frame) else 0} sessions</h1>"]
    shown = ["start", "session_id", "exercise", "joint", "rom_deg", "speed_deg_per_min", "hold_high_s",
             "rmse_deg", "r2", "verified", "track_rms_deg"]
    groups = frame.groupby(frame["patient_id"].fillna("unknown")) if len(frame) else []
    for patient, part in groups:
        part = part.sort_values(["start", "joint"], na_position="last")
        png = png_bytes(patient_figure(part, str(patient)))
        # a file name from a validated name only (read_meta checked it; checked again here)
        atomic_write_bytes(out / "figures" / f"patient_{validate_patient_id(patient, 'sessions table')}.png", png)
        parts.append(f"<h2>patient {esc(patient)}</h2>" + table(shown, part[shown].values.tolist()))
        parts.append(f"<img alt='patient {esc(patient)}' src='data:image/png;base64,"
                     f"{base64.b64encode(png).decode('ascii')}'>")
    if failures:
        parts.append("<h2>sessions not processed</h2>" + table(["session", "reason"], [list(f) for f in failures]))
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>elltio batch</title>"
            f"<style>{CSS}</style></head><body>{''.join(parts)}</body></html>\n")
    path = out / "summary.html"
    atomic_write_text(path, page)
    return path


def write_table(path: Path, frame: pd.DataFrame) -> Path:
    """The table as CSV or Parquet, by extension, written atomically."""
    if path.suffix == ".parquet":
        import io

        buf = io.BytesIO()
        frame.to_parquet(buf, index=False)
        atomic_write_bytes(path, buf.getvalue())
    elif path.suffix == ".csv":
        atomic_write_text(path, csv_text(frame, float_format="%.6g"))  # text cells guarded against formulas
    else:
        raise PipelineError(f"{path}: table format by extension: expected .csv or .parquet, got {path.suffix!r}")
    return path


def _fit_all(paths: list[Path], workers: int | None) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    from elltio.fitting.batch import fit_many

    # the fitting stage draws its own progress bar, on a terminal only
    result = fit_many([str(p) for p in paths], workers=workers, progress=None)
    return [dict(s) for s in result.sessions], [(str(f.source), str(f.error)) for f in result.failures]


def verify_one(fit: dict[str, Any], config: dict[str, Any], body: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Closed-loop verification of one session's fit (its smooth reference); the JSON.

    The session's own body is simulated; ``body`` (``--body``) only for a session that records none.
    """
    from elltio.pipeline.checks import verify_session

    given = body if recorded_body(fit, str(fit.get("source"))) is None else None
    verification, _signals, _passed, _why = verify_session({"sessions": [fit]}, config, given)
    return verification


def _verify_all(fits: list[dict[str, Any]], config: dict[str, Any], body: Mapping[str, Any] | None,
                progress: Progress | None) -> list[dict[str, Any]]:
    """Verify every fit in this process, ``progress(done, total)`` after each.

    In-process on purpose: the closed-loop kernels already run the scenarios' plants in
    parallel threads; worker processes on top were measured slower (31.5 s against
    21.7 s for 5 sessions of exercise 1 on 2 cores).
    """
    out = []
    for i, fit in enumerate(fits):
        out.append(verify_one(fit, config, body))
        if progress:
            progress(i + 1, len(fits))
    return out


def run_batch(root: str | Path, out_dir: str | Path, *, table_format: str = "csv", workers: int | None = None,
              config_file: str | Path | None = None, verify: bool = True,
              progress: Progress | None = None, body: Mapping[str, Any] | None = None) -> BatchRunResult:
    """Fit and verify every session under ``root``; write ``sessions.<csv|parquet>`` and ``summary.html``.

    Parameters
    ----------
    root
        A folder holding session directories (searched recursively).
    out_dir
        Output folder.
    table_format
        ``"csv"`` or ``"parquet"``.
    workers
        Fitting processes (default: the fitting stage's choice).
    verify
        Run the closed-loop verification of each fit.
    progress
        ``progress(done, total)`` after each session's verification (the fitting
        stage draws its own bar on a terminal).
    body
        Table 1 fields (``--body``) simulated for the sessions that record no body; the
        table's ``body_source`` column says which body each session's verification used.
    """
    from elltio.export.envelope import load_checked_config

    if table_format not in ("csv", "parquet"):
        raise PipelineError(f"--format: expected 'csv' or 'parquet', got {table_format!r}")
    config = load_checked_config(config_file)  # a bad clinic file fails before any work
    paths = find_sessions(root)
    fits, failures = _fit_all(paths, workers)
    verifications = _verify_all(fits, config, body, progress) if verify else [None] * len(fits)
    rows: list[dict[str, Any]] = []
    failed_checks: list[str] = []
    for fit, verification in zip(fits, verifications):
        source = str(fit.get("source", ""))
        session_dir = Path(source) if Path(source).is_dir() else Path(source).parent
        meta = read_meta(session_dir) if (session_dir / "session.json").exists() else {}
        if verification is not None and not verification.get("pass"):
            failed_checks.append(str(session_dir))
        rows.extend(joint_rows(fit, meta, verification, str(session_dir)))
    out = Path(out_dir)
    frame = pd.DataFrame(rows, columns=list(rows[0]) if rows else ["patient_id", "session_id", "start", "joint"])
    table_path = write_table(out / f"sessions.{table_format}", frame)
    summary = write_summary(out, frame, failures)
    return BatchRunResult(table_path, summary, rows, failures, failed_checks)
