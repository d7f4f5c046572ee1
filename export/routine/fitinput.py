"""Inputs of the export: a fit JSON (``elltio fit --json``) or parameters a therapist types.

Fit JSON: ``{"sessions": [{"source", "session_id"?, "joints": {"knee": {"B", "C", "Ci",
"omega", "t_shift", "sat_low", "sat_high", "form", "stderr", "verdict"?, ...}, "ankle": {...},
"hip"?: ...}}]}`` in radians, rad/s and seconds. A joint that did not move is ``{"static": true,
"mean", "std"}``; a joint left out was not demonstrated: both are held
(:mod:`elltio.export.routine.exercise`). Parameter file (TOML, or JSON with the same tables),
degrees where a person types them::

    [knee]
    B_deg = 37.2        # settling mid-range
    C_deg = 25.8        # amplitude
    Ci_deg = 0.0        # the paper's start value (recorded; the routine warms up from the rest pose)
    period_s = 6.155    # or omega_rad_s
    sat_high_deg = 60   # optional hold levels: sat_low_deg, sat_high_deg
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

from elltio.capture.body import Body, choose_body, recorded_body, volunteer
from elltio.capture.errors import SessionError
from elltio.capture.files import read_json as bounded_json
from elltio.capture.files import read_toml as bounded_toml
from elltio.capture.names import check_names
from elltio.export.errors import InputError
from elltio.export.routine.exercise import Demonstration, StillJoint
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


def read_json(path: Path, missing: str, what: str, reader: Any = bounded_json) -> Any:
    """A JSON document (or, with ``reader=bounded_toml``, a TOML one), bounded in size and
    nesting; :class:`InputError` naming the file when it is missing or unreadable."""
    try:
        return reader(path, what)
    except FileNotFoundError:
        raise InputError(f"{path}: {missing}") from None
    except SessionError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable {what} ({exc})") from None


def _span(joints: dict[str, Any]) -> tuple[float, float] | None:
    """The fitted recording's span on the fit's clock, from the joints' cycles (None when unknown)."""
    ends: list[float] = []
    for entry in joints.values():
        cycles = entry.get("cycles") if isinstance(entry, dict) else None
        starts = cycles.get("start_s") if isinstance(cycles, dict) else None
        periods = cycles.get("period_s") if isinstance(cycles, dict) else None
        if isinstance(starts, list) and starts and isinstance(periods, list) and periods:
            try:
                ends += [float(starts[0]), float(starts[-1]) + float(periods[-1])]
            except (TypeError, ValueError):
                continue
    return (min(0.0, min(ends)), max(ends)) if ends else None


def _still(entry: dict[str, Any], where: str) -> StillJoint:
    mean = _num(entry.get("mean"), f"{where}.mean")
    std = _num(entry.get("std"), f"{where}.std", optional=True)
    return StillJoint(mean, std, str(entry.get("reason") or "did not move"))


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _stderr(entry: dict[str, Any]) -> dict[str, float | None]:
    """The fit's standard errors, and ``omega_cycles``: the standard error of the mean frequency
    from the cycle-to-cycle spread of the periods (the therapist's own variability)."""
    se = entry.get("stderr")
    out = {k: _finite(v) for k, v in se.items()} if isinstance(se, dict) else {}
    cycles = entry.get("cycles") if isinstance(entry.get("cycles"), dict) else {}
    period = ((cycles.get("consistency") or {}).get("period_s") or {}) if isinstance(cycles, dict) else {}
    cv = _finite(period.get("cv")) if isinstance(period, dict) else None
    n = _finite(cycles.get("n_settled") or cycles.get("n_cycles"))
    omega = _finite(entry.get("omega"))
    if cv is not None and n and n >= 2 and omega:
        out["omega_cycles"] = omega * cv / math.sqrt(n)
    return out


def demonstration_of(session: dict[str, Any], where: str) -> Demonstration:
    """The exported joints of one session of a fit document.

    A joint ``{"static": true, ...}`` or left out is held; the fitting stage's ``verdict`` and
    ``verdict_reason`` are kept when it reports them (a missing verdict is unknown).

    Raises
    ------
    InputError
        No ``joints`` table, or a malformed joint entry (naming ``where`` and the field).
    """
    joints = session.get("joints") if isinstance(session, dict) else None
    if not isinstance(joints, dict):
        raise InputError(f"{where}.joints: missing (expected knee and ankle parameters)")
    demo = Demonstration(moving={}, span_s=_span(joints))
    origin = session.get("time_origin_s")
    if isinstance(origin, (int, float)) and not isinstance(origin, bool) and math.isfinite(origin):
        demo.time_origin_s = float(origin)
    for joint in EXPORT_JOINTS:
        entry, at = joints.get(joint), f"{where}.joints.{joint}"
        if entry is None:
            demo.still[joint] = StillJoint(None, None, "not in the recording")
        elif isinstance(entry, dict) and entry.get("static"):
            demo.still[joint] = _still(entry, at)
        else:
            demo.moving[joint] = params_from_entry(entry, at)
            demo.stderr[joint] = _stderr(entry)
        if isinstance(entry, dict) and isinstance(entry.get("verdict"), str):  # a joint that moved but was not
            demo.verdicts[joint] = (entry["verdict"], str(entry.get("verdict_reason") or ""))  # fitted has one too
    return demo


def load_fit(path: str | Path, session: str | int | None = None) -> tuple[Demonstration, dict[str, Any]]:
    """Read a fit JSON and pick one session: ``(the demonstration, provenance)``.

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
    fit, provenance = fit_from_session(chosen, f"{path}: sessions[{index}]", path.parent)
    provenance.update({"fit_file": str(path), "fit_sha256": sha256_file(path), "session_index": index})
    return fit, provenance


def fit_from_session(chosen: Any, where: str = "fit", base: Path | None = None,
                     ) -> tuple[Demonstration, dict[str, Any]]:
    """One session of a fit document (``SessionFit.to_dict()``, as the fitting stage hands it
    over): ``(demonstration, provenance)``; ``where`` prefixes the error messages and
    ``base`` is where a relative ``source`` is also looked for (besides the working folder).

    Raises
    ------
    InputError
        When a joint or field is missing or malformed (the message names ``where`` and the field).
    """
    try:
        check_names(chosen if isinstance(chosen, dict) else {}, where)
    except SessionError as exc:
        raise InputError(str(exc)) from None
    fit = demonstration_of(chosen, where)
    joints = chosen["joints"]
    provenance = {
        "kind": "fit", "fit_file": None,
        "session_index": 0, "session_id": chosen.get("session_id"), "source": chosen.get("source"),
        "fit_parameters": {j: joints[j] for j in joints},
        **(recorded_body(chosen, where) or volunteer()).fields(),
    }
    provenance.update(_samples_hash(chosen.get("source"), base or Path.cwd()))
    return fit, provenance


def body_for(provenance: dict[str, Any], given: dict[str, Any] | None) -> Body:
    """The body to simulate for an export's input: the one it carries, else ``--body``, else Table 1.

    Raises
    ------
    elltio.capture.errors.SessionError
        ``given`` disagreeing with a recorded body, or a malformed body.
    """
    where = provenance.get("fit_file") or provenance.get("params_file") or "input"
    return choose_body(recorded_body(provenance, str(where)), given, str(where))


def load_params(path: str | Path) -> tuple[Demonstration, dict[str, Any]]:
    """Read a therapist's parameter file (TOML or JSON, degrees): ``(params, provenance)``."""
    path = Path(path)
    reader = bounded_json if path.suffix.lower() == ".json" else bounded_toml
    doc = read_json(path, "parameter file not found", "TOML/JSON parameter file", reader)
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
                  "fit_parameters": {j: doc[j] for j in EXPORT_JOINTS}, "session_id": None,
                  **volunteer().fields()}
    return Demonstration(moving=fit), provenance
