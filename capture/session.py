"""The session format: what the capture stage writes and every later stage reads.

A session is a directory holding

- ``session.json``: metadata (schema version, pseudonymous patient ID, exercise,
  body parameters, brace and calibration configuration, start time, link
  statistics, gaps, ``synthetic`` for generated data);
- ``samples.csv``: a time column ``t_s`` (seconds, brace clock) and angle
  columns ``hip_rad``, ``knee_rad``, ``ankle_rad`` (any subset);
- ``raw.bin``: every byte read from the serial port (captured sessions only).

A bare CSV with the same columns is accepted wherever a session is. Angles
may be given in degrees in columns named ``<joint>_deg``; they are converted.
Units are never guessed: a ``_rad`` column whose values can only be degrees
is refused.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from elltio.capture.errors import SessionError, WriteError
from elltio.capture.files import PRIVATE_FILE_MODE, private_mkdir, read_json
from elltio.capture.names import check_names, validate_patient_id  # noqa: F401  (the one name rule)
from elltio.capture.opensim import Where, read_motion
from elltio.capture.storage import sniff

SCHEMA_VERSION = 1
JOINTS = ("hip", "knee", "ankle")
TIME_COLUMN = "t_s"
#: A human joint angle never exceeds this in magnitude (rad); larger values in a
#: ``_rad`` column are degrees written under the wrong name.
MAX_PLAUSIBLE_RAD = math.pi
#: Most samples a session may hold (rows of samples.csv): 2.8 h at the brace's 100 Hz. A
#: therapist's demonstration lasts minutes (the paper's longest is 500 s, 50 000 samples) and
#: the exoskeleton's tables hold one fitted period of it; a larger file is refused before it is
#: parsed whole (a 10-million-row file would take gigabytes and many minutes to fit): the one-pass
#: reader stops at this many rows, the pandas path counts the lines first.
MAX_SESSION_SAMPLES = 1_000_000
#: Files up to this size are read whole and parsed in one pass when strictly formed (a
#: million rows of four ``%.9g`` columns is about 60 MB); larger ones have their rows counted
#: in blocks first (nothing parsed) and are read by pandas.
FAST_READ_MAX_BYTES = 128 << 20
#: A samples table: a DataFrame, or column name -> numbers (:mod:`elltio.capture.fastcsv`).
Table = pd.DataFrame | Mapping[str, np.ndarray]
#: The paper's Table 1: the volunteer's body parameters (SI units), the session's ``body``
#: field names, and the default patient wherever a session gives none.
TABLE1_BODY: dict[str, float] = {
    "height_m": 1.600,
    "mass_kg": 38.0,
    "waist_diameter_m": 0.650,
    "hip_height_m": 0.910,
    "knee_height_m": 0.490,
    "foot_length_m": 0.262,
    "foot_width_m": 0.098,
}


@dataclass
class Recording:
    """Joint angles sampled over time, with the metadata of their session.

    Attributes
    ----------
    source
        The path the recording was read from.
    t
        Sample times in seconds, strictly increasing (gaps allowed).
    angles
        Joint name -> angles in radians, each the length of ``t``.
    meta
        The session's ``session.json`` (empty for a bare CSV).
    units
        Column -> unit, for people and for exports (``{"t": "s", "knee": "rad"}``).
    """

    source: str
    t: np.ndarray
    angles: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    @property
    def joints(self) -> list[str]:
        """Joint names present, in the order hip, knee, ankle."""
        return [j for j in JOINTS if j in self.angles]

    def to_frame(self) -> pd.DataFrame:
        """The samples as a DataFrame with the contract's column names."""
        data = {TIME_COLUMN: self.t}
        data.update({f"{j}_rad": self.angles[j] for j in self.joints})
        return pd.DataFrame(data)


class PlainColumns(dict):
    """Column name -> values of a plain CSV (:func:`elltio.capture.fastcsv.read_plain_csv`), all finite."""


def _count_rows(path: Path) -> int:
    """Lines in a file (cheap: newlines counted in 1 MiB blocks, nothing parsed)."""
    rows = 0
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            rows += block.count(b"\n")
    return rows


def _check_rows(path: Path, rows: int) -> None:
    if rows > MAX_SESSION_SAMPLES:
        raise SessionError(
            f"{path}: {rows} samples, more than a session holds (at most {MAX_SESSION_SAMPLES}: "
            f"{MAX_SESSION_SAMPLES / 100 / 3600:.1f} h at the brace's 100 Hz; a demonstration lasts minutes, "
            "and the exoskeleton plays one fitted period of it)")


def _read_csv(path: Path) -> Table:
    """The samples of a CSV file: one pass for the plain form elltio writes, pandas for anything else.

    A strictly formed file of at most :data:`FAST_READ_MAX_BYTES` and :data:`MAX_SESSION_SAMPLES`
    rows is read once and parsed in one pass by :func:`elltio.capture.fastcsv.read_plain_csv`
    (the same doubles pandas gives). Any other file has its rows counted (and is refused above
    :data:`MAX_SESSION_SAMPLES`) before pandas parses it, whose errors name what is wrong.
    """
    try:
        from elltio.capture.fastcsv import read_padded, read_plain_csv  # numba: loaded on first read

        whole = read_padded(path, FAST_READ_MAX_BYTES)
        plain = read_plain_csv(*whole, MAX_SESSION_SAMPLES) if whole is not None else None
        if plain is not None:
            return PlainColumns(plain)
        _check_rows(path, _count_rows(path) - 1)  # the header
        frame = pd.read_csv(path)
    except FileNotFoundError as exc:
        raise SessionError(f"{path}: file not found") from exc
    except pd.errors.EmptyDataError as exc:
        raise SessionError(f"{path}: empty file, expected a header with column {TIME_COLUMN!r}") from exc
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise SessionError(f"{path}: not a readable CSV file ({exc})") from exc
    if frame.empty:
        raise SessionError(f"{path}: column {TIME_COLUMN!r}: no samples, expected at least 2 rows after the header")
    return frame


def _names(table: Table) -> list[Any]:
    return list(table.columns) if isinstance(table, pd.DataFrame) else list(table)


def _csv_line(path: Path, row: int) -> int:
    """The line of a CSV file that holds sample ``row`` as pandas read it (blank lines skipped).

    Only called for a message; a file that cannot be read again gives the header-then-one-line-a-row count.
    """
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return row + 2
    filled = [i + 1 for i, line in enumerate(re.split(r"\r\n|\r|\n", text)) if line.strip()]
    return filled[row + 1] if row + 1 < len(filled) else row + 2  # filled[0] is the header


def _where(path: Path, table: Table, name: str, row: int, where: Where | None) -> str:
    """``column 'x' row N`` of a CSV (the header is row 1), ``column 'x' line N`` of another file."""
    if where is not None:
        return f"column {where.names.get(name, name)!r} line {int(where.lines[row])}"
    line = row + 2 if isinstance(table, PlainColumns) else _csv_line(path, row)  # the fast path has no blank lines
    return f"column {name!r} row {line}"


def _column(path: Path, table: Table, name: str, where: Where | None = None) -> np.ndarray:
    if isinstance(table, PlainColumns):
        return table[name]  # finite by construction
    if isinstance(table, pd.DataFrame):
        values = pd.to_numeric(table[name], errors="coerce").to_numpy(dtype=float)
    else:
        values = np.asarray(table[name], dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        row = int(np.argmax(bad))
        raw = table[name].iloc[row] if isinstance(table, pd.DataFrame) else values[row]
        shown = repr(raw.item() if hasattr(raw, "item") else raw)
        raise SessionError(
            f"{path}: {_where(path, table, name, row, where)}: expected a finite number, got {shown} "
            f"({int(bad.sum())} such value(s); a truncated file ends this way too)"
        )
    return values


def _check_time(path: Path, t: np.ndarray, table: Table, where: Where | None = None) -> None:
    if t.size < 2:
        shown = where.names.get(TIME_COLUMN, TIME_COLUMN) if where is not None else TIME_COLUMN
        raise SessionError(f"{path}: column {shown!r}: expected at least 2 samples, got {t.size}")
    later = t[1:] > t[:-1]  # finite times: the same as a positive step
    if not later.all():
        row = int(np.argmin(later)) + 1
        before = f" (line {int(where.lines[row - 1])})" if where is not None else ""
        raise SessionError(
            f"{path}: {_where(path, table, TIME_COLUMN, row, where)}: time must increase, "
            f"got {float(t[row])!r} after {float(t[row - 1])!r}{before}"
        )


def _check_column_names(path: Path, names: list[Any]) -> None:
    """Refuse a column that names a joint in any other form than ``<joint>_rad`` / ``<joint>_deg``.

    Units are never guessed, and a joint is never dropped silently: ``Knee_Rad`` or
    ``ankle_radians`` is an error, not an absent joint. Other columns are ignored.
    """
    known = {TIME_COLUMN} | {f"{j}_{u}" for j in JOINTS for u in ("rad", "deg")}
    for name in names:
        text = str(name)
        if text in known:
            continue
        joint = next((j for j in JOINTS if j in text.lower()), None)
        if joint is not None:
            raise SessionError(
                f"{path}: column {text!r}: expected {joint + '_rad'!r} (radians) or "
                f"{joint + '_deg'!r} (degrees); units are never guessed"
            )
        if text.strip().lower() in {"t", "time", "t_s", "time_s"}:
            raise SessionError(f"{path}: column {text!r}: expected the time column named {TIME_COLUMN!r} (seconds)")


def frame_to_recording(frame: Table, source: str | Path, meta: dict[str, Any] | None = None,
                       where: Where | None = None) -> Recording:
    """Validate a samples table and turn it into a :class:`Recording`.

    Parameters
    ----------
    frame
        A DataFrame, or column name -> numbers (as :func:`elltio.capture.fastcsv.read_plain_csv`
        gives them); the same checks and messages either way.
    source
        The file the table came from, for messages.
    meta
        The recording's metadata.
    where
        The file's own column names and line numbers of the table's samples, for messages (an
        OpenSim file); ``None``: a CSV, whose messages count rows with the header as row 1.

    Raises
    ------
    SessionError
        Missing time or angle columns, NaN/inf, time that does not increase,
        a joint given twice, or a ``_rad`` column whose values look like degrees.
    """
    path = Path(source)
    names = _names(frame)
    if TIME_COLUMN not in names:
        raise SessionError(
            f"{path}: missing column {TIME_COLUMN!r} (seconds); found {names}"
        )
    _check_column_names(path, names)
    t = _column(path, frame, TIME_COLUMN, where)
    _check_time(path, t, frame, where)
    angles: dict[str, np.ndarray] = {}
    for joint in JOINTS:
        rad, deg = f"{joint}_rad", f"{joint}_deg"
        if rad in names and deg in names:
            raise SessionError(f"{path}: joint {joint!r} given twice, as {rad!r} and {deg!r}")
        if rad in names:
            values = _column(path, frame, rad, where)
            peak = max(float(values.max()), -float(values.min()))  # max |value|, without a temporary
            if peak > MAX_PLAUSIBLE_RAD:
                raise SessionError(
                    f"{path}: column {rad!r}: values up to {peak:.4g} look like degrees "
                    f"(expected radians, |angle| <= {MAX_PLAUSIBLE_RAD:.4g}); "
                    f"rename the column {deg!r} if they are degrees"
                )
            angles[joint] = values
        elif deg in names:
            angles[joint] = np.radians(_column(path, frame, deg, where))
    if not angles:
        expected = [f"{j}_rad" for j in JOINTS]
        raise SessionError(
            f"{path}: no angle column; expected one or more of {expected} "
            f"(or *_deg), found {names}"
        )
    units = {"t": "s", **{j: "rad" for j in angles}}
    return Recording(str(path), t, angles, dict(meta or {}), units)


def read_meta(session_dir: str | Path) -> dict[str, Any]:
    """Read a session's ``session.json``.

    Raises
    ------
    SessionError
        Missing, unreadable or not a JSON object.
    """
    path = Path(session_dir) / "session.json"
    try:
        meta = read_json(path, "session.json")
    except FileNotFoundError as exc:
        raise SessionError(f"{path}: file not found (is {session_dir} a session directory?)") from exc
    if not isinstance(meta, dict):
        raise SessionError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    check_names(meta, str(path))
    return meta


def read_recording(path: str | Path, side: str = "r") -> Recording:
    """Read a session directory, a bare samples CSV or an OpenSim motion file.

    Parameters
    ----------
    path
        A session directory (``session.json`` + ``samples.csv``), a CSV file, or an
        OpenSim ``.mot``/``.sto`` (:mod:`elltio.capture.opensim`).
    side
        The leg whose coordinates an OpenSim file gives (``"r"`` or ``"l"``).

    Raises
    ------
    SessionError
        With the file, the column and what was expected, for every defect.
    """
    path = Path(path)
    if path.is_dir():
        meta = read_meta(path)
        csv = path / "samples.csv"
        return frame_to_recording(_read_csv(csv), csv, meta)
    if not path.exists():
        raise SessionError(f"{path}: no such session directory or CSV file")
    kind = sniff(path)
    if kind == "opensim":
        motion = read_motion(path, side=side)
        return frame_to_recording(motion.frame, path, {**motion.meta, "notes": motion.notes}, motion.where)
    if kind != "csv":
        raise SessionError(f"{path}: not supported: {kind}; expected a session directory, a samples "
                           "CSV or an OpenSim motion file (.mot, .sto)")
    return frame_to_recording(_read_csv(path), path)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically: a temporary file in the same folder, then rename."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write a file atomically: a temporary file in the same folder, fsync, then rename.

    The file is private (``0600``) and so are the directories made for it
    (:mod:`elltio.capture.files`).

    Raises
    ------
    WriteError
        The file cannot be written (permission denied, read-only or full disk, a
        directory in the way...); the message names ``path``, never the temporary file.
    """
    path = Path(path)
    try:
        private_mkdir(path.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise WriteError(f"{path}: cannot be written ({_reason(exc)})") from exc
    try:
        os.fchmod(fd, PRIVATE_FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise WriteError(f"{path}: cannot be written ({_reason(exc)})") from exc
        raise


def _reason(exc: OSError) -> str:
    """The system's reason, without the temporary file's name."""
    return exc.strerror or str(exc) or type(exc).__name__


def write_session(
    directory: str | Path,
    recording: Recording,
    meta: dict[str, Any],
    *,
    float_format: str = "%.9g",
) -> Path:
    """Write a complete session directory (metadata and samples), each file atomically.

    Parameters
    ----------
    directory
        The session directory; created if needed. Existing samples are never
        overwritten: a directory that already holds ``samples.csv`` is refused.
    recording
        The samples (times in seconds, angles in radians).
    meta
        Metadata for ``session.json``; ``schema_version`` is added.
    float_format
        printf format of the samples (``"%.9g"``; ``"%.6g"`` keeps example files small).

    Raises
    ------
    SessionError
        When the directory already holds a session.
    """
    directory = Path(directory)
    if (directory / "samples.csv").exists():
        raise SessionError(f"{directory}: already holds a session; recorded data is never overwritten")
    check_names(meta, str(directory / "session.json"))
    frame = recording.to_frame()
    atomic_write_text(directory / "samples.csv", frame.to_csv(index=False, float_format=float_format))
    body = {"schema_version": SCHEMA_VERSION, **meta}
    atomic_write_text(directory / "session.json", json.dumps(body, indent=2, sort_keys=False) + "\n")
    return directory
