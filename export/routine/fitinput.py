"""Inputs of the export: a fit JSON (``elltio fit --json``) or parameters a therapist types.

Fit JSON: ``{"sessions": [{"source", "session_id"?, "joints": {"knee": {"B", "C", "Ci",
"omega", "t_shift", "sat_low", "sat_high", "form", ...}, "ankle": {...}, "hip"?: ...}}]}``
in radians, rad/s and seconds. Parameter file (TOML, or JSON with the same tables),
degrees where a person types them::

    [knee]
    B_deg = 37.2        # settling mid-range
    C_deg = 25.8        # amplitude
    Ci_deg = 0.0        # start value
    period_s = 6.155    # or omega_rad_s
    sat_high_deg = 60   # optional hold levels: sat_low_deg, sat_high_deg
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

from elltio.capture.errors import SessionError
from elltio.capture.files import read_json as bounded_json
from elltio.capture.files import read_toml as bounded_toml
from elltio.capture.names import check_names
from elltio.export.errors import InputError
from elltio.export.routine.motion import EXPORT_JOINTS
from elltio.fitting.model import TrajectoryParams


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _num(value: Any, where: str, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def params_from_entry(joint: dict[str, Any], where: str) -> TrajectoryParams:
    """Model parameters from one joint entry of a fit document (radians, rad/s, seconds).

    Raises
    ------
    InputError
        A field missing or not a finite number (the message names ``where`` and the field).
    """
    if not isinstance(joint, dict):
        raise InputError(f"{where}: expected a table of parameters, got {joint!r}")
    for key in ("B", "C", "Ci", "omega"):
        if key not in joint:
            raise InputError(f"{where}.{key}: missing (expected a number, radians or rad/s)")
    form = joint.get("form", "intended")
    if form not in ("intended", "paper"):
        raise InputError(f"{where}.form: expected 'intended' or 'paper', got {form!r}")
    kwargs: dict[str, Any] = {k: _num(joint[k], f"{where}.{k}") for k in ("B", "C", "Ci", "omega")}
    kwargs["t_shift"] = _num(joint.get("t_shift", 0.0), f"{where}.t_shift")
    for key in ("sat_low", "sat_high"):
        kwargs[key] = _num(joint.get(key), f"{where}.{key}", optional=True)
    for key in ("ramp_a", "ramp_b"):
        if key in joint:
            kwargs[key] = _num(joint[key], f"{where}.{key}")
    return TrajectoryParams(form=form, **kwargs)


def _select(sessions: list[Any], session: str | int | None, path: Path) -> tuple[int, dict[str, Any]]:
    if not sessions:
        raise InputError(f"{path}: 'sessions' is empty")
    if session is None:
        if len(sessions) > 1:
            ids = [s.get("session_id", i) if isinstance(s, dict) else i for i, s in enumerate(sessions)]
            raise InputError(f"{path}: {len(sessions)} sessions, pick one with --session (index or ID): {ids}")
        return 0, sessions[0]
    for i, s in enumerate(sessions):
        if isinstance(s, dict) and str(s.get("session_id")) == str(session):
            return i, s
    try:
        index = int(session)
    except ValueError:
        index = -1
    if not 0 <= index < len(sessions):
        raise InputError(f"{path}: --session {session!r} is neither a session ID nor an index in 0..{len(sessions) - 1}")
    return index, sessions[index]


def _samples_hash(source: Any, base: Path) -> dict[str, Any]:
    if not isinstance(source, str) or not source:
        return {"samples_sha256": None}
    for root in (Path.cwd(), base):
        cand = Path(source) if Path(source).is_absolute() else root / source
        csv = cand / "samples.csv" if cand.is_dir() else cand
        if csv.is_file():
            return {"samples_file": str(csv), "samples_sha256": sha256_file(csv)}
    return {"samples_sha256": None}


def read_json(path: Path, missing: str, what: str) -> Any:
    """A JSON document; :class:`InputError` naming the file when it is missing or unreadable."""
    try:
        return bounded_json(path, what)  # size and nesting bounded
    except FileNotFoundError:
        raise InputError(f"{path}: {missing}") from None
    except SessionError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable {what} ({exc})") from None


def load_fit(path: str | Path, session: str | int | None = None) -> tuple[dict[str, TrajectoryParams], dict[str, Any]]:
    """Read a fit JSON and pick one session: ``(params per joint, provenance)``.

    Raises
    ------
    InputError
        When the file is missing, not JSON, or a field is missing or malformed (the
        message names the file and the field).
    """
    path = Path(path)
    doc = read_json(path, "fit file not found", "JSON fit document")
    sessions = doc.get("sessions") if isinstance(doc, dict) else None
    if not isinstance(sessions, list):
        raise InputError(f"{path}: expected a JSON object with a 'sessions' list (elltio fit --json)")
    index, chosen = _select(sessions, session, path)
    where = f"{path}: sessions[{index}]"
    try:
        check_names(chosen if isinstance(chosen, dict) else {}, where)
    except SessionError as exc:
        raise InputError(str(exc)) from None
    joints = chosen.get("joints") if isinstance(chosen, dict) else None
    if not isinstance(joints, dict):
        raise InputError(f"{where}.joints: missing (expected knee and ankle parameters)")
    fit = {}
    for joint in EXPORT_JOINTS:
        if joint not in joints:
            raise InputError(f"{where}.joints.{joint}: missing (the exoskeleton drives {list(EXPORT_JOINTS)})")
        fit[joint] = params_from_entry(joints[joint], f"{where}.joints.{joint}")
    provenance = {
        "kind": "fit",
        "fit_file": str(path), "fit_sha256": sha256_file(path),
        "session_index": index, "session_id": chosen.get("session_id"), "source": chosen.get("source"),
        "fit_parameters": {j: joints[j] for j in joints},
        "body": chosen.get("body") if isinstance(chosen.get("body"), dict) else None,
    }
    provenance.update(_samples_hash(chosen.get("source"), path.parent))
    return fit, provenance


def load_params(path: str | Path) -> tuple[dict[str, TrajectoryParams], dict[str, Any]]:
    """Read a therapist's parameter file (TOML or JSON, degrees): ``(params, provenance)``."""
    path = Path(path)
    try:
        read = bounded_json if path.suffix.lower() == ".json" else bounded_toml
        doc = read(path, "parameter file")
    except FileNotFoundError:
        raise InputError(f"{path}: parameter file not found") from None
    except SessionError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable TOML/JSON parameter file ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a table of [knee] and [ankle] parameters, got {type(doc).__name__}")
    fit = {}
    for joint in EXPORT_JOINTS:
        table = doc.get(joint)
        where = f"{path}: [{joint}]"
        if not isinstance(table, dict):
            raise InputError(f"{where}: missing (expected B_deg, C_deg, Ci_deg and period_s or omega_rad_s)")
        for key in ("B_deg", "C_deg", "Ci_deg"):
            if key not in table:
                raise InputError(f"{where}.{key}: missing (degrees)")
        if ("period_s" in table) == ("omega_rad_s" in table):
            raise InputError(f"{where}: give exactly one of period_s and omega_rad_s")
        if "period_s" in table:
            period = _num(table["period_s"], f"{where}.period_s")
            if period <= 0:
                raise InputError(f"{where}.period_s: expected a positive number of seconds, got {period}")
            omega = 2 * math.pi / period
        else:
            omega = _num(table["omega_rad_s"], f"{where}.omega_rad_s")
        rad = {k: math.radians(_num(table[f"{k}_deg"], f"{where}.{k}_deg")) for k in ("B", "C", "Ci")}
        sats = {k: (None if table.get(f"{k}_deg") is None else math.radians(_num(table[f"{k}_deg"], f"{where}.{k}_deg")))
                for k in ("sat_low", "sat_high")}
        fit[joint] = TrajectoryParams(omega=omega, form=table.get("form", "intended"), **rad, **sats)
    provenance = {"kind": "params", "params_file": str(path), "params_sha256": sha256_file(path),
                  "fit_parameters": {j: doc[j] for j in EXPORT_JOINTS}, "session_id": None}
    return fit, provenance
