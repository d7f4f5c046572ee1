"""Session angles for other tools: OpenSim Storage (``.sto``) and CSV with units.

OpenSim Storage, version 1 (what OpenSim's ``Storage`` and ``STOFileAdapter`` read)::

    <name>
    version=1
    nRows=<rows>
    nColumns=<columns, time included>
    inDegrees=yes|no
    knee_flexion=positive|negative
    ankle_dorsiflexion=positive
    <one line saying which model's convention>
    endheader
    time<TAB>knee_angle_r<TAB>ankle_angle_r<TAB>hip_flexion_r
    0.00000000<TAB>...

The coordinates are OpenSim's, in OpenSim's convention, so that a model driven by
the file shows the pose the brace recorded (``r`` by default: the paper's exoskeleton
is worn on the right leg):

- ``knee_angle_<side>`` is knee flexion, 90 deg - q1 (the paper's q1 is the shank
  from the vertical with the thigh horizontal, extension positive). Its sign is the
  model's: ``model="rajagopal"`` (default; Rajagopal 2016, OpenCap's LaiArnold 2017
  and LaiUhlrich 2022) counts flexion positive, ``model="gait2392"`` (gait2392,
  gait2354) negative. The header says which (``knee_flexion=...``), and
  :mod:`elltio.capture.opensim` reads it back, so elltio reads its own ``.sto``.
- ``ankle_angle_<side>`` is dorsiflexion positive in every one of these models: q2.
- ``hip_flexion_<side>`` is the brace's hip angle as recorded.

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


#: model name -> (sign of knee flexion in its knee_angle, the models that share it)
MODELS = {
    "rajagopal": (1.0, "Rajagopal 2016, LaiArnold 2017, LaiUhlrich 2022"),
    "gait2392": (-1.0, "gait2392, gait2354"),
}


def opensim_coordinates(rec: Recording, joint: str, model: str = "rajagopal") -> np.ndarray:
    """A joint's angles (rad) as the OpenSim coordinate of that model's convention.

    Knee: flexion = pi/2 - q1, times the model's sign; ankle and hip as recorded.
    """
    values = np.asarray(rec.angles[joint], dtype=float)
    if joint == "knee":
        return MODELS[model][0] * (0.5 * np.pi - values)
    return values


def to_sto(rec: Recording, *, name: str | None = None, side: str = "r", units: Units = "deg",
           model: str = "rajagopal") -> str:
    """Render a recording's angles as an OpenSim Storage (``.sto``) document in OpenSim's convention.

    Parameters
    ----------
    rec
        The recording (angles in radians inside, the brace's conventions).
    name
        The Storage's name line (default: the session ID or the source's name).
    side
        ``"r"`` or ``"l"``: the suffix of the coordinate names.
    units
        ``"deg"`` (``inDegrees=yes``, OpenSim's usual choice) or ``"rad"``.
    model
        Whose sign convention the knee follows: ``"rajagopal"`` (flexion positive) or
        ``"gait2392"`` (flexion negative).

    Returns
    -------
    str
        The whole file, tab separated, ``\\n`` line ends.
    """
    _check_units(units)
    if side not in ("r", "l"):
        raise PipelineError(f"side: expected 'r' or 'l', got {side!r}")
    if model not in MODELS:
        raise PipelineError(f"model: expected one of {list(MODELS)}, got {model!r}")
    joints = [j for j in STO_ORDER if j in rec.angles]
    label = name or str(rec.meta.get("session_id") or Path(rec.source).parent.name or "elltio")
    label = " ".join(label.split()) or "elltio"
    columns = ["time"] + [f"{OPENSIM_COORDINATES[j]}_{side}" for j in joints]
    scale = (180.0 / np.pi) if units == "deg" else 1.0
    data = np.column_stack([rec.t] + [scale * opensim_coordinates(rec, j, model) for j in joints])
    sign, models = MODELS[model]
    out = io.StringIO()
    out.write(f"{label}\nversion=1\nnRows={data.shape[0]}\nnColumns={len(columns)}\n")
    out.write(f"inDegrees={'yes' if units == 'deg' else 'no'}\n")
    out.write(f"knee_flexion={'positive' if sign > 0 else 'negative'}\nankle_dorsiflexion=positive\n")
    out.write(f"OpenSim coordinates in the convention of {models}: knee_angle is knee flexion "
              f"({'' if sign > 0 else 'minus '}90 deg minus the brace's q1), ankle_angle is dorsiflexion "
              "(the brace's q2), hip_flexion the brace's hip angle\nendheader\n")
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
    session: str | Path, out_file: str | Path, *, to: str = "sto", units: Units = "deg", side: str = "r",
    model: str = "rajagopal",
) -> Path:
    """Convert a session (directory, samples CSV or OpenSim file) to ``.sto`` or ``.csv``, atomically.

    ``side`` names the coordinates written (and read, from an OpenSim file); ``model``
    the knee's sign convention in a ``.sto`` (:func:`to_sto`).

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
    text = to_sto(rec, units=units, side=side, model=model) if to == "sto" else to_csv(rec, units=units)
    out = Path(out_file)
    atomic_write_text(out, text)
    return out
