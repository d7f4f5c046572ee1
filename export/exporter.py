"""Export orchestration: fit -> routine -> tables -> safety gate -> atomic write of all files.

Output directory (written only when the gate passes, all files at once: they are
written into a temporary sibling directory which is then renamed into place)::

    trajectory.h, trajectory.c   C89 tables and PREFIX_eval (elltio.export.firmware.cgen)
    trajectory_bin.h, .c         C89 reader of trajectory.bin with its CRC check
    trajectory.bin               header, program, tables, CRC-32 (elltio.export.firmware.binfmt)
    trajectory.json              the same in readable form, with provenance and the C
                                 options (``c_options``: target, prefix)

The C is made for a target profile (:mod:`elltio.export.firmware.targets`): its memory
budget (the smaller of the profile's and the configuration's) and largest object
choose the table rate; :func:`regenerate_c` rebuilds the C text from the tables and
the recorded options.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from elltio.export.firmware.binfmt import tables_to_json, to_bytes
from elltio.export.firmware.cgen import DEFAULT_PREFIX
# the table directory's check and writing live in the firmware room; named here as the export's API
from elltio.export.firmware.integrity import check_table_dir, document_digest, regenerate_c  # noqa: F401
from elltio.export.firmware.tabledir import FILES, check_out_dir, retire_tables, write_table_dir  # noqa: F401
from elltio.export.firmware.targets import Target, check_prefix, get_target
from elltio.export.envelope import check_envelope, load_checked_config
from elltio.export.errors import InputError, ModelMismatch, SafetyError
from elltio.export.routine.exercise import Demonstration
from elltio.export.routine.fitinput import body_for, fit_from_session, load_fit, load_params
from elltio.export.gate import GateFailure, GateReport, model_diagnostics, run_gate
from elltio.export.routine.motion import MotionLimits, motion_limits
from elltio.export.routine.build import Routine, build_routine, routine_joints
from elltio.export.routine.length import check_counts
from elltio.export.firmware.tables import Tables, quantisation_bound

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


def _estimate_bytes(routine: Routine, control_rate_hz: int) -> int:
    return (routine.n_samples * len(routine.joints) * 3 * 2 + len(routine.segments) * 20
            + 8 * (control_rate_hz // routine.rate_hz))


def for_target(limits: MotionLimits, target: Target) -> MotionLimits:
    """The limits with the target's memory budget applied (the smaller of the two)."""
    return replace(limits, memory_budget_bytes=min(limits.memory_budget_bytes, target.memory_budget_bytes))


def _fits(routine: Routine, limits: MotionLimits, target: Target) -> bool:
    largest = max(routine.n_samples * 6, len(routine.segments) * 16)
    return (_estimate_bytes(routine, limits.control_rate_hz) <= limits.memory_budget_bytes
            and (target.max_object_bytes is None or largest <= target.max_object_bytes))


def target_failures(tables: Tables, target: Target) -> list[str]:
    """The target's limits the tables break (the largest single object)."""
    largest = tables.largest_object_bytes()
    if target.max_object_bytes is not None and largest > target.max_object_bytes:
        return [f"largest object: one joint's table takes {largest} B, more than the {target.max_object_bytes} B "
                f"one object may take on --target {target.name} by {largest - target.max_object_bytes} B"]
    return []


def build_planned_routine(fit: dict, limits: MotionLimits, *, repetitions: int, sets: int, rest_s: float,
                          target: Target | None = None) -> Routine:
    """The routine at the highest candidate table rate within the target's budget (no gate)."""
    target = get_target(None) if target is None else target
    routine = None
    for rate in candidate_rates(limits):
        routine = build_routine(fit, limits, repetitions=repetitions, sets=sets, rest_s=rest_s, rate_hz=rate)
        if _fits(routine, limits, target):
            break
    assert routine is not None
    return routine


def plan(
    fit: Demonstration | dict, limits: MotionLimits, *, repetitions: int, sets: int, rest_s: float,
    config: dict[str, Any] | None = None,
    body: dict[str, Any] | None = None,
    target: Target | None = None,
    progress: Progress | None = None,
) -> tuple[Routine | None, GateReport, Tables | None]:
    """Build the routine at the highest table rate within the memory budget, then gate it.

    A demonstration the paper's model does not describe, or a blend that cannot be made
    safe, is a refused report (no routine), not an error; so is a prescription the routine
    cannot hold (a rest too short for its blends) when the exercise itself breaks a limit:
    that is what the user must hear first. ``limits`` should carry the target's budget
    already (:func:`for_target`). ``progress(text)`` is told each step as it starts (the
    command line draws it).
    """
    say = progress or (lambda _text: None)
    say(f"building the routine ({sets} set(s) of {repetitions} repetition(s))")
    target = get_target(None) if target is None else target
    rates = candidate_rates(limits)
    try:
        routine = build_planned_routine(fit, limits, repetitions=repetitions, sets=sets, rest_s=rest_s, target=target)
    except ModelMismatch as exc:
        report = GateReport(passed=False, failures=list(exc.lines), described=False)
        return None, report.conclude(None, limits), None
    except (SafetyError, InputError) as exc:  # a blend that cannot be made safe, or too long for the rest
        report = GateReport(passed=False, failures=[str(exc)])
        report.failures += model_diagnostics(routine_joints(fit, limits, rates[-1]), limits,
                                             breaches=report.breaches)
        if isinstance(exc, InputError) and not report.breaches:
            raise
        return None, _conclude_without_routine(report, fit, limits, rates[-1]), None
    say(f"safety gate: checks and closed-loop simulation of the {routine.duration_s:.0f} s routine "
        f"at {limits.control_rate_hz} Hz")
    report, tables = run_gate(routine, limits, config=config, body=body)
    if tables is not None:
        extra = target_failures(tables, target)
        if extra:
            report.failures.extend(extra)
            report.passed = False
    return routine, report, tables


def _conclude_without_routine(report: GateReport, fit: Demonstration | dict, limits: MotionLimits,
                              rate: int) -> GateReport:
    """The verdict of a routine that could not be built, from its joints' bare model."""
    shell = Routine(rate_hz=rate, joints=(), samples={}, segments=[], pieces={},
                    params=routine_joints(fit, limits, rate), demonstration=Demonstration.of(fit))
    return report.conclude(shell, limits)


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
        out[joint] = {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "phase": p.phase, "sat_low": p.sat_low,
                      "sat_high": p.sat_high, "ramp_a": p.ramp_a, "ramp_b": p.ramp_b, "form": "intended",
                      "held": p.held}
    return out


def build_files(result_parts: tuple[Routine, Tables, dict, GateReport], provenance: dict[str, Any],
                limits: MotionLimits, c_options: dict[str, str] | None = None) -> tuple[dict[str, bytes], dict[str, Any]]:
    """The files' bytes and the JSON document (``c_options``: ``target``, ``prefix``)."""
    routine, tables, bound, report = result_parts
    options = {"target": get_target((c_options or {}).get("target")).name,
               "prefix": check_prefix((c_options or {}).get("prefix", DEFAULT_PREFIX))}
    info = {"software_version": software_version(), "quantisation_bound": bound, "c_options": options}
    files = regenerate_c(tables, info)
    files["trajectory.bin"] = to_bytes(tables)
    sc = tables.scales
    doc = {
        "format": "elltio-trajectory",
        "software_version": info["software_version"],
        "c_options": options,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "provenance": provenance,
        "routine": {**routine.structure, "table_rate_hz": tables.table_rate_hz,
                    "control_rate_hz": tables.control_rate_hz, "parameters_used": _params_json(routine)},
        "scales": {"q_rad_per_unit": sc.lsb[0], "qd_rad_s_per_unit": sc.lsb[1], "qdd_rad_s2_per_unit": sc.lsb[2]},
        "quantisation_bound": bound,
        "memory_bytes": dict(tables.memory_bytes(), budget=limits.memory_budget_bytes,
                             largest_object=tables.largest_object_bytes(), bin_file=len(files["trajectory.bin"])),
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
    body: dict[str, Any] | None = None,
    say: Callable[[str], None] | None = None,
    target: str | None = None,
    c_prefix: str = DEFAULT_PREFIX,
    progress: Progress | None = None,
) -> ExportResult:
    """Export a fit file (or typed parameters) as firmware tables, if and only if the gate passes.

    The command line's edge: reads the files, then :func:`export_fit`'s work.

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
    body
        Table 1 fields for an input that records no body (``--body``); refused when
        they disagree with the body the fit carries.
    say
        Called with the line naming the body simulated, before the verification runs.
    target
        The C target profile (default ``portable``, :mod:`elltio.export.firmware.targets`).
    c_prefix
        Prefix of every external C symbol, macro and header guard.
    progress
        Told each step as it starts (``progress(text)``), for a status line.

    Raises
    ------
    GateFailure
        When any check fails (nothing is written).
    InputError
        For unusable inputs.
    """
    profile = get_target(target)
    check_prefix(c_prefix)
    if out_dir is not None:
        check_out_dir(out_dir)
    config = load_checked_config(config_file)
    if (fit_json is None) == (params_file is None):
        raise InputError("export: give either a fit JSON or --params FILE (exactly one)")
    check_counts(repetitions, sets, rest_s)
    fit, provenance = load_fit(fit_json, session) if fit_json is not None else load_params(params_file)  # type: ignore[arg-type]
    return _export(fit, provenance, out_dir, config, (repetitions, sets, rest_s), body, say, (profile, c_prefix),
                   progress)


def export_fit(
    session_fit: Mapping[str, Any],
    out_dir: str | Path | None,
    *,
    config: Mapping[str, Any],
    repetitions: int = 10,
    sets: int = 1,
    rest_s: float = 30.0,
    fit_file: str | Path | None = None,
    body: dict[str, Any] | None = None,
    say: Callable[[str], None] | None = None,
    progress: Progress | None = None,
) -> ExportResult:
    """Export one session's fit, handed over as the fitting stage made it, if the gate passes.

    Parameters
    ----------
    session_fit
        One session of a fit document (``SessionFit.to_dict()``: ``joints``, ``session_id``,
        ``body``...).
    out_dir
        Directory to write (None: check only, write nothing).
    config
        The configuration in force (:func:`elltio.export.envelope.load_checked_config`).
    repetitions, sets, rest_s
        Repetitions per set, sets, rest between sets (s).
    fit_file
        Where the fit is also saved for the user, recorded in the provenance (never read).
    body, say, progress
        As for :func:`export_routine`.

    Raises
    ------
    GateFailure
        When any check fails (nothing is written).
    InputError
        For an unusable fit or configuration.
    """
    if out_dir is not None:
        check_out_dir(out_dir)
    check_envelope(config)
    check_counts(repetitions, sets, rest_s)
    fit, provenance = fit_from_session(session_fit)
    provenance["fit_file"] = None if fit_file is None else str(fit_file)
    return _export(fit, provenance, out_dir, dict(config), (repetitions, sets, rest_s), body, say,
                   (get_target(None), DEFAULT_PREFIX), progress)


def _export(fit: Demonstration, provenance: dict[str, Any], out_dir: str | Path | None, config: dict[str, Any],
            prescription: tuple[int, int, float], body: dict[str, Any] | None,
            say: Callable[[str], None] | None, c_options: tuple[Target, str],
            progress: Progress | None = None) -> ExportResult:
    """Choose the body, plan, gate, build and (when ``out_dir``) write: the export's one flow.

    ``c_options`` are the C target profile and the C prefix; ``progress`` is told each step.
    """
    profile, c_prefix = c_options
    limits = for_target(motion_limits(config), profile)
    repetitions, sets, rest_s = prescription
    chosen = body_for(provenance, body)
    provenance.update(chosen.fields())
    if say is not None:
        say(chosen.describe())
    routine, report, tables = plan(fit, limits, repetitions=repetitions, sets=sets, rest_s=rest_s,
                                   config=config, body=chosen.values, target=profile, progress=progress)
    if not report.passed or tables is None or routine is None:
        if out_dir is not None and retire_tables(out_dir):
            report.failures.append(f"{out_dir}: the tables of an earlier export there were removed: they are not "
                                   "this fit's, and a refusal leaves no table that would pass")
        raise GateFailure(report)
    bound = quantisation_bound(routine, tables)
    files, doc = build_files((routine, tables, bound, report), provenance, limits,
                             {"target": profile.name, "prefix": c_prefix})
    if progress is not None and out_dir is not None:
        progress(f"writing {out_dir}")
    written = write_table_dir(out_dir, files) if out_dir is not None else None
    return ExportResult(written, routine, tables, bound, report, doc)
