"""Session angles for other tools: OpenSim Storage (``.sto``) and CSV with units.

OpenSim Storage, version 1 (what OpenSim's ``Storage`` and ``STOFileAdapter`` read)::

    <name>
    version=1
    nRows=<rows>
    nColumns=<columns, time included>
    inDegrees=yes|no
    endheader
    time<TAB>knee_angle_r<TAB>ankle_angle_r<TAB>hip_flexion_r
    0.00000000<TAB>...

Coordinates are named as in OpenSim's lower-limb models (``hip_flexion_<side>``,
``knee_angle_<side>``, ``ankle_angle_<side>``; the paper's exoskeleton is worn on the
right leg, so ``r`` by default). The values are the brace's joint angles as recorded,
in the brace's conventions (knee: the shank's angle from the downward vertical,
extension positive; ankle: the foot relative to the shank); no model-specific offset
or sign is applied, because it depends on the OpenSim model and the patient's posture.

The CSV export keeps the session contract's column names, whose suffix is the unit
(``t_s``, ``knee_deg`` or ``knee_rad``), so it can be read back as a session.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Literal

import numpy as np

from elltio.capture.session import Recording, atomic_write_text, read_recording
from elltio.pipeline.errors import PipelineError

Units = Literal["deg", "rad"]
#: brace joint -> OpenSim coordinate stem
OPENSIM_COORDINATES = {"knee": "knee_angle", "ankle": "ankle_angle", "hip": "hip_flexion"}
#: column order of the .sto file (the brace's joints of interest first)
STO_ORDER = ("knee", "ankle", "hip")
FORMATS = ("sto", "csv")


def _check_units(units: str) -> None:
    if units not in ("deg", "rad"):
        raise PipelineError(f"units: expected 'deg' or 'rad', got {units!r}")


def _values(rec: Recording, joint: str, units: str) -> np.ndarray:
    values = np.asarray(rec.angles[joint], dtype=float)
    return np.degrees(values) if units == "deg" else values


def to_sto(rec: Recording, *, name: str | None = None, side: str = "r", units: Units = "deg") -> str:
    """Render a recording's angles as an OpenSim Storage (``.sto``) document.

    Parameters
    ----------
    rec
        The recording (angles in radians inside).
    name
        The Storage's name line (default: the session ID or the source's name).
    side
        ``"r"`` or ``"l"``: the suffix of the coordinate names.
    units
        ``"deg"`` (``inDegrees=yes``, OpenSim's usual choice) or ``"rad"``.

    Returns
    -------
    str
        The whole file, tab separated, ``\\n`` line ends.
    """
    _check_units(units)
    if side not in ("r", "l"):
        raise PipelineError(f"side: expected 'r' or 'l', got {side!r}")
    joints = [j for j in STO_ORDER if j in rec.angles]
    label = name or str(rec.meta.get("session_id") or Path(rec.source).parent.name or "elltio")
    label = " ".join(label.split()) or "elltio"
    columns = ["time"] + [f"{OPENSIM_COORDINATES[j]}_{side}" for j in joints]
    data = np.column_stack([rec.t] + [_values(rec, j, units) for j in joints])
    out = io.StringIO()
    out.write(f"{label}\nversion=1\nnRows={data.shape[0]}\nnColumns={len(columns)}\n")
    out.write(f"inDegrees={'yes' if units == 'deg' else 'no'}\nendheader\n")
    out.write("\t".join(columns) + "\n")
    np.savetxt(out, data, fmt="%.8f", delimiter="\t")
    return out.getvalue()


def to_csv(rec: Recording, *, units: Units = "deg") -> str:
    """Render a recording's angles as CSV whose header names every unit.

    Columns: ``t_s`` then ``<joint>_deg`` (or ``<joint>_rad``) for each joint present.
    """
    _check_units(units)
    columns = ["t_s"] + [f"{j}_{units}" for j in rec.joints]
    data = np.column_stack([rec.t] + [_values(rec, j, units) for j in rec.joints])
    out = io.StringIO()
    out.write(",".join(columns) + "\n")
    np.savetxt(out, data, fmt="%.9g", delimiter=",")
    return out.getvalue()


def read_sto(path: str | Path) -> tuple[dict[str, str], list[str], np.ndarray]:
    """Read a Storage file back: header fields, column names and the data matrix.

    Raises
    ------
    PipelineError
        No ``endheader`` line, or rows that do not match ``nRows``/``nColumns``.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    try:
        end = lines.index("endheader")
    except ValueError as exc:
        raise PipelineError(f"{path}: no 'endheader' line; not an OpenSim Storage file") from exc
    header = {"name": lines[0]} if lines and "=" not in lines[0] else {}
    header.update(dict(line.split("=", 1) for line in lines[:end] if "=" in line))
    columns = lines[end + 1].split("\t")
    data = np.loadtxt(io.StringIO("\n".join(lines[end + 2:])), delimiter="\t", ndmin=2)
    if data.shape != (int(header.get("nRows", -1)), int(header.get("nColumns", -1))):
        raise PipelineError(
            f"{path}: header says nRows={header.get('nRows')} nColumns={header.get('nColumns')}, "
            f"data has shape {data.shape}"
        )
    return header, columns, data


def convert_session(
    session: str | Path, out_file: str | Path, *, to: str = "sto", units: Units = "deg", side: str = "r"
) -> Path:
    """Convert a session (directory or samples CSV) to ``.sto`` or ``.csv``, atomically.

    Raises
    ------
    PipelineError
        Unknown format or units.
    elltio.capture.errors.SessionError
        When the session cannot be read.
    """
    if to not in FORMATS:
        raise PipelineError(f"--to: expected one of {list(FORMATS)}, got {to!r}")
    rec = read_recording(session, side=side)
    text = to_sto(rec, units=units, side=side) if to == "sto" else to_csv(rec, units=units)
    out = Path(out_file)
    atomic_write_text(out, text)
    return out
