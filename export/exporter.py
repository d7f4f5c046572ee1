"""Export orchestration: fit -> routine -> tables -> safety gate -> atomic write of all files.

Output directory (written only when the gate passes, all four files at once: they are
written into a temporary sibling directory which is then renamed into place)::

    trajectory.h, trajectory.c   C89 tables and elltio_traj_eval (elltio.export.firmware.cgen)
    trajectory.bin               header, program, tables, CRC-32 (elltio.export.firmware.binfmt)
    trajectory.json              the same in readable form, with provenance
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import numpy as np

from elltio.capture.config import load_config
from elltio.capture.files import open_private, private_mkdir
from elltio.export.firmware.binfmt import read_bin, tables_to_json, to_bytes
from elltio.export.firmware.integrity import check_document_tables, check_header, check_source
from elltio.export.firmware.cgen import header_text, source_text
from elltio.export.envelope import check_envelope
from elltio.export.errors import InputError, IntegrityError, SafetyError, TableFormatError
from elltio.export.routine.fitinput import load_fit, load_params, read_json
from elltio.export.gate import GateFailure, GateReport, model_diagnostics, run_gate
from elltio.export.routine.motion import MotionLimits, motion_limits
from elltio.export.routine.build import Routine, build_routine
from elltio.export.firmware.tables import Tables, quantisation_bound

FILES = ("trajectory.h", "trajectory.c", "trajectory.bin", "trajectory.json")
#: ``progress(text)``: told what step starts.
Progress = Callable[[str], None]


@dataclass
class ExportResult:
    """What an export produced (``out_dir`` is None for a dry run)."""

    out_dir: Path | None
    routine: Routine
    tables: Tables
    bound: dict[str, dict[str, float]]
    report: GateReport
    document: dict[str, Any]


def software_version() -> str:
    """The installed elltio version (``0+unknown`` when not installed)."""
    try:
        return metadata.version("elltio")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def candidate_rates(limits: MotionLimits) -> list[int]:
    """Table rates to try, preferred first: divisors of the control rate, down to the minimum."""
    return [r for r in range(limits.table_rate_hz, limits.min_table_rate_hz - 1, -1)
            if limits.control_rate_hz % r == 0] or [limits.table_rate_hz]


def _estimate_bytes(routine: Routine) -> int:
    return routine.n_samples * len(routine.joints) * 3 * 2 + len(routine.segments) * 16


def plan(
    fit: dict, limits: MotionLimits, *, repetitions: int, sets: int, rest_s: float,
    config: dict[str, Any] | None = None,
    body: dict[str, Any] | None = None,
    progress: Progress | None = None,
) -> tuple[Routine | None, GateReport, Tables | None]:
    """Build the routine at the highest table rate within the memory budget, then gate it.

    ``progress(text)`` is told each step as it starts (the command line draws it).
    """
    say = progress or (lambda _text: None)
    say(f"building the routine ({sets} set(s) of {repetitions} repetition(s))")
    rates = candidate_rates(limits)
    try:
        for rate in rates:
            routine = build_routine(fit, limits, repetitions=repetitions, sets=sets, rest_s=rest_s, rate_hz=rate)
            if _estimate_bytes(routine) <= limits.memory_budget_bytes:
                break
    except SafetyError as exc:  # a blend that cannot be made safe
        return None, GateReport(passed=False, failures=[str(exc), *model_diagnostics(fit, limits)]), None
    say(f"safety gate: checks and closed-loop simulation of the {routine.duration_s:.0f} s routine "
        f"at {limits.control_rate_hz} Hz")
    report, tables = run_gate(routine, limits, config=config, body=body)
    return routine, report, tables


def _summary(value: Any, depth: int = 0) -> Any:
    """JSON-ready copy keeping scalars and short lists (drops time series)."""
    if isinstance(value, dict):
        return {str(k): _summary(v, depth + 1) for k, v in value.items()
                if not (isinstance(v, (list, tuple, np.ndarray)) and len(v) > 32)}
    if isinstance(value, (list, tuple)):
        return [_summary(v, depth + 1) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist() if value.size <= 32 else None
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else str(v)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _params_json(routine: Routine) -> dict[str, Any]:
    out = {}
    for joint, p in routine.params.items():
        out[joint] = {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "sat_low": p.sat_low,
                      "sat_high": p.sat_high, "ramp_a": p.ramp_a, "ramp_b": p.ramp_b, "form": p.form}
    return out


def build_files(result_parts: tuple[Routine, Tables, dict, GateReport], provenance: dict[str, Any],
                limits: MotionLimits) -> tuple[dict[str, bytes], dict[str, Any]]:
    """The four files' bytes and the JSON document."""
    routine, tables, bound, report = result_parts
    info = {"software_version": software_version(), "quantisation_bound": bound}
    files = {
        "trajectory.h": header_text(tables, info).encode("ascii"),
        "trajectory.c": source_text(tables, info).encode("ascii"),
        "trajectory.bin": to_bytes(tables),
    }
    sc = tables.scales
    doc = {
        "format": "elltio-trajectory",
        "software_version": info["software_version"],
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "provenance": provenance,
        "routine": {**routine.structure, "table_rate_hz": tables.table_rate_hz,
                    "control_rate_hz": tables.control_rate_hz, "parameters_used": _params_json(routine)},
        "scales": {"q_rad_per_unit": sc.lsb[0], "qd_rad_s_per_unit": sc.lsb[1], "qdd_rad_s2_per_unit": sc.lsb[2]},
        "quantisation_bound": bound,
        "memory_bytes": dict(tables.memory_bytes(), budget=limits.memory_budget_bytes,
                             bin_file=len(files["trajectory.bin"])),
        "limits_applied": limits.raw,
        "gate": _summary(report.to_json()),
        "verification": _summary(report.verification),
        "files": {n: {"bytes": len(b), "sha256": hashlib.sha256(b).hexdigest()} for n, b in files.items()},
        "tables": tables_to_json(tables),
    }
    text = json.dumps(doc, indent=1, default=_summary)
    doc = json.loads(text)  # the digest is of the document as any reader parses it back
    doc["document_sha256"] = document_digest(doc)
    files["trajectory.json"] = (json.dumps(doc, indent=1) + "\n").encode("utf-8")
    return files, doc


def document_digest(doc: dict[str, Any]) -> str:
    """SHA-256 of a table document without its ``document_sha256`` field (canonical JSON).

    Any edit of ``trajectory.json`` (a table digit, a limit, the file list) changes it.
    It detects accidents and careless edits, not a forger, who can recompute it.
    """
    body = {k: v for k, v in doc.items() if k != "document_sha256"}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()


def check_table_dir(table_dir: str | Path) -> dict[str, Any]:
    """Check that every file of an exported directory agrees with every other and with
    the recorded hashes; return its ``trajectory.json`` document.

    The directory passes only when ``trajectory.json`` hashes to its own
    ``document_sha256`` (no field edited), lists exactly the three other files with the
    SHA-256 they were written with, ``trajectory.bin`` reads back (magic, CRC), and the
    ``.h`` constants, the ``.c`` tables and program and the document's ``tables`` hold the
    ``.bin``'s numbers exactly.

    Raises
    ------
    InputError
        No readable ``trajectory.json``: not an export directory (bad input).
    IntegrityError
        Every disagreement found, each a reason (a failed check).
    """
    table_dir = Path(table_dir)
    path = table_dir / "trajectory.json"
    doc = read_json(path, f"missing (is {table_dir} an elltio export directory?)", "export document")
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object (an elltio export document)")
    reasons = _hash_reasons(table_dir, doc)
    try:
        tables = read_bin(table_dir / "trajectory.bin")
    except TableFormatError as exc:
        raise IntegrityError(reasons + [str(exc)]) from None
    for name, check in (("trajectory.h", check_header), ("trajectory.c", check_source)):
        try:
            reasons += check((table_dir / name).read_text(encoding="ascii"), tables, str(table_dir / name))
        except (OSError, UnicodeDecodeError) as exc:
            reasons.append(f"{table_dir / name}: cannot be read ({exc})")
    reasons += check_document_tables(doc, tables, str(path))
    if reasons:
        raise IntegrityError(list(dict.fromkeys(reasons)))
    return doc


def _hash_reasons(table_dir: Path, doc: dict[str, Any]) -> list[str]:
    """The recorded hashes: the document's own, and each file's; reasons they disagree."""
    path = table_dir / "trajectory.json"
    reasons = []
    recorded = doc.get("document_sha256")
    if not isinstance(recorded, str):
        reasons.append(f"{path}: field 'document_sha256' missing (an edited document, or one older elltio wrote: "
                       "export again)")
    elif recorded != document_digest(doc):
        reasons.append(f"{path}: its content differs from the exported document (document_sha256 "
                       f"{document_digest(doc)[:12]}..., recorded {recorded[:12]}...): edited after the export")
    files = doc.get("files") if isinstance(doc.get("files"), dict) else {}
    listed = set(files)
    expected = set(FILES) - {"trajectory.json"}
    if listed != expected:
        missing, extra = sorted(expected - listed), sorted(listed - expected)
        reasons.append(f"{path}: field 'files' lists {sorted(listed)}, expected {sorted(expected)}"
                       + (f" (missing {missing})" if missing else "") + (f" (unknown {extra})" if extra else ""))
    for name in sorted(expected):
        entry = files.get(name) if isinstance(files.get(name), dict) else {}
        try:
            data = (table_dir / name).read_bytes()
        except OSError:
            reasons.append(f"{table_dir / name}: missing, expected the file exported with it")
            continue
        digest = hashlib.sha256(data).hexdigest()
        if entry and digest != entry.get("sha256"):
            reasons.append(f"{table_dir / name}: differs from the exported file "
                           f"(sha256 {digest[:12]}..., expected {str(entry.get('sha256'))[:12]}...)")
    return reasons


def _write_file(path: Path, data: bytes) -> None:
    with open_private(path, "wb") as fh:  # 0600: the tables are a patient's exercise
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # not every file system syncs directories
    finally:
        os.close(fd)


def check_out_dir(out_dir: str | Path) -> Path:
    """Check ``--out`` before any work: a new or table-only directory in a writable place.

    Returns the parent directory. Raises :class:`InputError` (exit status 2) otherwise.
    """
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    existing = next((p for p in (parent, *parent.parents) if p.exists()), None)
    if existing is None or not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{out_dir}: --out is not in a writable directory ({existing} cannot be written)")
    if out_dir.exists():
        if not out_dir.is_dir():
            raise InputError(f"{out_dir}: --out must be a directory, it is a file")
        extra = sorted(set(os.listdir(out_dir)) - set(FILES))
        if extra:
            raise InputError(f"{out_dir}: exists and holds other files {extra}; refusing to replace it")
    return parent


def retire_tables(out_dir: str | Path) -> bool:
    """Remove an earlier export from ``out_dir`` (a directory holding only table files).

    Called when the gate refuses the export meant to replace it: the old tables are not
    the new fit's and would still pass ``elltio verify``. Anything else is left alone.
    Returns True when tables were removed.
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir() or out_dir.is_symlink():
        return False
    names = set(os.listdir(out_dir))
    if not names or not names <= set(FILES):
        return False
    old = out_dir.parent / f".{out_dir.name}.{uuid.uuid4().hex}.old"
    os.rename(out_dir, old)  # gone at once; the files are deleted after
    shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(out_dir.parent)
    return True


def write_table_dir(out_dir: str | Path, files: dict[str, bytes]) -> Path:
    """Write all files into a temporary sibling directory, then rename it to ``out_dir``.

    An existing ``out_dir`` holding only table files is replaced; one holding anything
    else is refused (nothing of the user's is deleted). On any error nothing is left.
    """
    out_dir = Path(out_dir)
    parent = check_out_dir(out_dir)
    try:
        private_mkdir(parent)
    except OSError as exc:
        raise InputError(f"{out_dir}: --out cannot be created ({exc.strerror}: {exc.filename})") from None
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=parent))
    try:
        for name in FILES:
            _write_file(tmp / name, files[name])
        if out_dir.exists():
            old = parent / f".{out_dir.name}.{uuid.uuid4().hex}.old"
            os.rename(out_dir, old)
            try:
                os.rename(tmp, out_dir)
            except BaseException:
                os.rename(old, out_dir)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out_dir)
        _fsync_dir(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def export_routine(
    fit_json: str | Path | None,
    out_dir: str | Path | None,
    *,
    repetitions: int = 10,
    sets: int = 1,
    rest_s: float = 30.0,
    session: str | int | None = None,
    config_file: str | Path | None = None,
    params_file: str | Path | None = None,
    progress: Progress | None = None,
) -> ExportResult:
    """Export a fit (or typed parameters) as firmware tables, if and only if the gate passes.

    Parameters
    ----------
    fit_json
        Output of ``elltio fit --json`` (or None with ``params_file``).
    out_dir
        Directory to write (None: check only, write nothing).
    repetitions, sets, rest_s
        Repetitions per set, sets, rest between sets (s).
    session
        Index or ID of the session in a batch fit.
    config_file
        Clinic configuration overriding ``data/*.toml``.
    params_file
        A therapist's parameter file (degrees) instead of a fit.
    progress
        Told each step as it starts (``progress(text)``), for a status line.

    Raises
    ------
    GateFailure
        When any check fails (nothing is written).
    InputError
        For unusable inputs.
    """
    if out_dir is not None:
        check_out_dir(out_dir)
    config = load_config(config_file)
    check_envelope(config)
    limits = motion_limits(config)
    if (fit_json is None) == (params_file is None):
        raise InputError("export: give either a fit JSON or --params FILE (exactly one)")
    fit, provenance = load_fit(fit_json, session) if fit_json is not None else load_params(params_file)  # type: ignore[arg-type]
    routine, report, tables = plan(fit, limits, repetitions=repetitions, sets=sets, rest_s=rest_s,
                                   config=config, body=provenance.get("body"), progress=progress)
    if not report.passed or tables is None or routine is None:
        if out_dir is not None and retire_tables(out_dir):
            report.failures.append(f"{out_dir}: the tables of an earlier export there were removed: they are not "
                                   "this fit's, and a refusal leaves no table that would pass")
        raise GateFailure(report)
    bound = quantisation_bound(routine, tables)
    files, doc = build_files((routine, tables, bound, report), provenance, limits)
    if progress is not None and out_dir is not None:
        progress(f"writing {out_dir}")
    written = write_table_dir(out_dir, files) if out_dir is not None else None
    return ExportResult(written, routine, tables, bound, report, doc)
