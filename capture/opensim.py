"""OpenSim motion files (``.mot``, ``.sto``, Storage version 1) as elltio recordings.

An OpenSim motion file is a header ending in ``endheader`` (``version=1``,
``nRows``, ``nColumns``, ``inDegrees=yes|no``, free comment lines), a line of
column names starting with ``time``, then whitespace-separated numbers. elltio reads
the lower-limb coordinates of one side (``r`` by default):

============  ====================  =========================================
elltio joint  OpenSim coordinate    conversion
============  ====================  =========================================
knee (q1)     ``knee_angle_<side>``  q1 = 90 deg - knee flexion
ankle (q2)    ``ankle_angle_<side>`` q2 = ankle dorsiflexion
hip           ``hip_flexion_<side>`` hip flexion, as recorded
============  ====================  =========================================

The paper's q1 is the shank's angle from the vertical with the thigh horizontal,
extension positive: a straight knee is q1 = 90 deg, a knee bent to a right angle
q1 = 0. The sign of OpenSim's knee angle is the model's: gait2392 (and gait2354,
Hamner's running model) count flexion negative, Rajagopal's and OpenCap's LaiArnold
models count it positive. The data tell them apart: a knee flexes far (walking
about 60 deg, a squat more) and hyperextends at most a few degrees, so the
coordinate's values lie almost all on one side of zero (:func:`knee_flexion_sign`).
When they do not (a knee within +-15 deg, or far to both sides) the file is refused
with a message saying why; a header line ``knee_flexion=positive`` (or
``negative``) states the sign instead, and elltio writes one in its own ``.sto``.

The ankle: every one of those models counts dorsiflexion (toes towards the shin)
positive, and q2 is dorsiflexion, so q2 = ankle_angle. The same evidence is checked:
a human ankle dorsiflexes at most about 45 deg and plantarflexes at most about
65 deg, so values beyond +45 deg can only be plantarflexion (the sign is then
flipped, and said so); values the human ankle cannot reach in either sign are
refused. ``ankle_dorsiflexion=positive|negative`` in the header states the sign.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from elltio.capture.errors import SessionError

#: elltio joint -> OpenSim coordinate stem
COORDINATES = {"knee": "knee_angle", "ankle": "ankle_angle", "hip": "hip_flexion"}
SIDES = ("r", "l")
#: A knee hyperextends at most this much (deg); a knee that flexes further than this
#: shows the sign of its flexion.
KNEE_SIDE_DEG = 15.0
#: The human ankle's reach (deg): dorsiflexion, plantarflexion.
ANKLE_DORSI_MAX_DEG = 45.0
ANKLE_PLANTAR_MAX_DEG = 65.0
#: Share of samples allowed past a bound (noise, marker slips).
_TAIL = 0.01
_HEADER_LINES_MAX = 200
_SIGN_WORDS = {"positive": 1.0, "negative": -1.0, "+1": 1.0, "-1": -1.0}


@dataclass
class Motion:
    """An OpenSim motion file read as elltio samples.

    Attributes
    ----------
    frame
        ``t_s`` and ``<joint>_rad`` columns, in elltio's conventions.
    meta
        What the recording's ``meta`` gets: the format, the name, the side, the
        columns used and the conventions applied.
    notes
        One plain sentence per convention applied, for people.
    """

    frame: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


_BINARY_MAGIC = (
    (b"PK\x03\x04", "a ZIP archive (an Excel .xlsx workbook?)"),
    (b"PAR1", "a Parquet file"),
    (b"\x89HDF", "an HDF5 file"),
    (b"MATLAB", "a MATLAB .mat file"),
    (b"\x93NUMPY", "a NumPy .npy file"),
    (b"\xd0\xcf\x11\xe0", "an old Excel/Office file"),
)


def sniff(path: Path) -> str:
    """The format of a samples file: ``"csv"``, ``"opensim"``, or a name of an unsupported one.

    Parameters
    ----------
    path
        An existing file.
    """
    with path.open("rb") as fh:
        head = fh.read(16384)
    for magic, name in _BINARY_MAGIC:
        if head.startswith(magic):
            return name
    suffix = path.suffix.lower()
    if suffix == ".c3d" or (len(head) > 1 and head[1:2] == b"\x50" and b"\x00" in head[:512]):
        return "C3D motion capture (markers and analog channels)"
    if b"\x00" in head:
        return "a binary file"
    text = head.decode("utf-8", errors="replace")
    first = text.lstrip("\ufeff").lstrip()[:200]
    if first.startswith("PathFileType") or suffix == ".trc":
        return "TRC marker trajectories (run OpenSim's inverse kinematics, then give its .mot)"
    if first.startswith("<"):
        return "an XML document (an OpenSim .osim model or set-up file?)" if suffix in (".osim", ".xml") else "an XML/HTML document"
    if first.startswith(("{", "[")):
        return "a JSON document"
    lines = text.splitlines()[:_HEADER_LINES_MAX]
    if suffix in (".mot", ".sto") or any(line.strip().lower() == "endheader" for line in lines):
        return "opensim"
    if suffix in (".csv", ".txt", ""):
        return "csv"
    return f"'{suffix}' files"


def _parse_header(path: Path, lines: list[str]) -> tuple[dict[str, str], int]:
    end = next((i for i, line in enumerate(lines) if line.strip().lower() == "endheader"), None)
    if end is None:
        raise SessionError(f"{path}: not supported: no 'endheader' line, so not an OpenSim Storage version 1 file")
    header: dict[str, str] = {}
    for i, line in enumerate(lines[:end]):
        if "=" in line:
            key, value = line.split("=", 1)
            header[key.strip()] = value.strip()
        elif i == 0 and line.strip():
            header["name"] = line.strip()
    return header, end


def _check_version(path: Path, header: dict[str, str]) -> bool:
    version = header.get("version")
    if version is None:
        raise SessionError(f"{path}: not supported: OpenSim Storage without a 'version' line (expected version=1)")
    if version != "1":
        raise SessionError(f"{path}: not supported: OpenSim Storage version {version} (expected version=1)")
    degrees = header.get("inDegrees", "").lower()
    if degrees not in ("yes", "no"):
        shown = header.get("inDegrees")
        raise SessionError(
            f"{path}: header 'inDegrees': expected yes or no, got {shown!r} "
            "(units are never guessed)" if shown is not None else
            f"{path}: header: missing 'inDegrees=yes|no' (units are never guessed)"
        )
    return degrees == "yes"


def _read_table(path: Path, lines: list[str], end: int, header: dict[str, str]) -> pd.DataFrame:
    if end + 1 >= len(lines):
        raise SessionError(f"{path}: no column names after 'endheader'")
    names = re.split(r"\t" if "\t" in lines[end + 1] else r"\s+", lines[end + 1].strip())
    body = "\n".join(line for line in lines[end + 2:] if line.strip())
    try:
        data = np.loadtxt(io.StringIO(body), ndmin=2) if body else np.empty((0, len(names)))
    except ValueError as exc:
        raise SessionError(f"{path}: rows after the column names: expected numbers only ({exc})") from exc
    if data.shape[1] != len(names):
        raise SessionError(f"{path}: {len(names)} column names but {data.shape[1]} values per row")
    for key, actual in (("nRows", data.shape[0]), ("nColumns", data.shape[1])):
        stated = header.get(key)
        if stated is not None and stated.strip().isdigit() and int(stated) != actual:
            raise SessionError(f"{path}: header {key}={stated} but the file holds {actual} (a truncated file?)")
    if data.shape[0] < 2:
        raise SessionError(f"{path}: expected at least 2 rows of samples, got {data.shape[0]}")
    return pd.DataFrame(data, columns=names)


def _stated_sign(path: Path, header: dict[str, str], key: str) -> float | None:
    text = header.get(key)
    if text is None:
        return None
    sign = _SIGN_WORDS.get(text.strip().lower())
    if sign is None:
        raise SessionError(f"{path}: header {key!r}: expected positive or negative, got {text!r}")
    return sign


def knee_flexion_sign(path: Path, column: str, deg: np.ndarray) -> tuple[float, str]:
    """The sign of flexion in a knee angle column, from where its values lie.

    Returns
    -------
    sign, why
        +1 when flexion is positive (Rajagopal, LaiArnold), -1 when negative
        (gait2392); ``why`` says what in the data showed it.

    Raises
    ------
    SessionError
        When the values cannot tell (within +-15 deg, or beyond it on both sides).
    """
    lo, hi = (float(v) for v in np.quantile(deg, [_TAIL, 1 - _TAIL]))
    span = f"{column} spans {lo:.1f} to {hi:.1f} deg (1st to 99th percentile)"
    if hi <= KNEE_SIDE_DEG and lo < -KNEE_SIDE_DEG:
        return -1.0, f"{span}: flexion negative (the gait2392 convention)"
    if lo >= -KNEE_SIDE_DEG and hi > KNEE_SIDE_DEG:
        return 1.0, f"{span}: flexion positive (the Rajagopal / LaiArnold convention)"
    why = ("the knee stays within +-15 deg of straight, so its flexion's sign cannot be told"
           if hi <= KNEE_SIDE_DEG else "a knee flexes to one side only and hyperextends at most 15 deg")
    raise SessionError(
        f"{path}: column {column!r}: {span}; {why} (gait2392: flexion negative, Rajagopal and "
        "LaiArnold: positive); state it with a header line knee_flexion=positive or knee_flexion=negative"
    )


def ankle_dorsiflexion_sign(path: Path, column: str, deg: np.ndarray) -> tuple[float, str]:
    """The sign of dorsiflexion in an ankle angle column: positive unless the data show otherwise.

    Raises
    ------
    SessionError
        When the values are out of a human ankle's reach in either sign.
    """
    lo, hi = (float(v) for v in np.quantile(deg, [_TAIL, 1 - _TAIL]))
    span = f"{column} spans {lo:.1f} to {hi:.1f} deg (1st to 99th percentile)"
    fits_pos = hi <= ANKLE_DORSI_MAX_DEG and lo >= -ANKLE_PLANTAR_MAX_DEG
    fits_neg = lo >= -ANKLE_DORSI_MAX_DEG and hi <= ANKLE_PLANTAR_MAX_DEG
    if fits_pos:
        return 1.0, f"{span}: dorsiflexion positive (every OpenSim lower-limb model's convention)"
    if fits_neg:
        return -1.0, f"{span}: beyond +{ANKLE_DORSI_MAX_DEG:g} deg only plantarflexion reaches, so dorsiflexion negative"
    raise SessionError(
        f"{path}: column {column!r}: {span}, beyond a human ankle's reach in either sign "
        f"(dorsiflexion at most {ANKLE_DORSI_MAX_DEG:g} deg, plantarflexion {ANKLE_PLANTAR_MAX_DEG:g} deg)"
    )


def _columns_for(path: Path, names: list[str], side: str) -> dict[str, str]:
    found = {joint: f"{stem}_{side}" for joint, stem in COORDINATES.items() if f"{stem}_{side}" in names}
    if not found:
        other = "l" if side == "r" else "r"
        hint = (f"; the {other!r} side is there (--side {other})"
                if any(f"{stem}_{other}" in names for stem in COORDINATES.values()) else "")
        wanted = [f"{stem}_{side}" for stem in COORDINATES.values()]
        raise SessionError(f"{path}: no column {' / '.join(wanted)}{hint}")
    return found


def read_motion(path: str | Path, side: str = "r") -> Motion:
    """Read an OpenSim motion file (``.mot``/``.sto``, version 1) in elltio's conventions.

    Parameters
    ----------
    path
        The file.
    side
        ``"r"`` or ``"l"``: which leg's coordinates to read.

    Raises
    ------
    SessionError
        An unsupported Storage version, ``inDegrees`` missing, rows that do not match
        the header, no coordinate of that side, or a sign that cannot be told.
    """
    path = Path(path)
    if side not in SIDES:
        raise SessionError(f"side: expected 'r' or 'l', got {side!r}")
    try:
        lines = path.read_text(encoding="utf-8", errors="strict").splitlines()
    except UnicodeDecodeError as exc:
        raise SessionError(f"{path}: not supported: not a text file ({exc})") from exc
    header, end = _parse_header(path, lines)
    in_degrees = _check_version(path, header)
    table = _read_table(path, lines, end, header)
    time_col = next((c for c in table.columns if c.lower() == "time"), None)
    if time_col is None:
        raise SessionError(f"{path}: missing column 'time' (seconds); found {list(table.columns)[:6]}...")
    columns = _columns_for(path, list(table.columns), side)
    frame = pd.DataFrame({"t_s": table[time_col].to_numpy(dtype=float)})
    notes: list[str] = []
    conventions: dict[str, Any] = {}
    for joint, column in columns.items():
        values = table[column].to_numpy(dtype=float)
        deg = values if in_degrees else np.degrees(values)
        if not np.isfinite(deg).all():
            raise SessionError(f"{path}: column {column!r}: expected finite numbers, got NaN or inf")
        q_deg, note, sign = _convert(path, header, joint, column, deg)
        frame[f"{joint}_rad"] = np.radians(q_deg)
        notes.append(note)
        conventions[joint] = {"column": column, "sign": sign, "rule": note}
    meta = {
        "source_format": "OpenSim Storage version 1",
        "opensim": {"name": header.get("name"), "side": side, "in_degrees": in_degrees,
                    "conventions": conventions},
        "synthetic": False,
    }
    return Motion(frame, meta, notes)


def _convert(path: Path, header: dict[str, str], joint: str, column: str,
             deg: np.ndarray) -> tuple[np.ndarray, str, float]:
    if joint == "hip":
        return deg, f"hip = {column} (hip flexion positive, as in every OpenSim model)", 1.0
    key = "knee_flexion" if joint == "knee" else "ankle_dorsiflexion"
    stated = _stated_sign(path, header, key)
    if joint == "knee":
        sign, why = (stated, f"header {key}={header[key]}") if stated is not None else knee_flexion_sign(path, column, deg)
        sym = "-" if sign > 0 else "+"
        return 90.0 - sign * deg, f"knee q1 = 90 deg {sym} {column}: {why}", sign
    sign, why = (stated, f"header {key}={header[key]}") if stated is not None else ankle_dorsiflexion_sign(path, column, deg)
    sym = "" if sign > 0 else "-"
    return sign * deg, f"ankle q2 = {sym}{column} (q2 is dorsiflexion): {why}", sign
