"""OpenSim motion files (``.mot``, ``.sto``) as elltio recordings.

An OpenSim motion file is a header ending in ``endheader``, a line of column names
starting with ``time``, then whitespace-separated numbers (:mod:`elltio.capture.storage`
reads the table: Storage version 1 headers, and the older ones without a ``version``
line). elltio reads the lower-limb coordinates of one side (``r`` by default), by their
names or by the OpenSim 4 / Moco state paths that end in them
(``/jointset/knee_r/knee_angle_r/value``; ``.../speed`` columns are not angles):

============  ====================  =========================================
elltio joint  OpenSim coordinate    conversion
============  ====================  =========================================
knee (q1)     ``knee_angle_<side>``  q1 = 90 deg - knee flexion
ankle (q2)    ``ankle_angle_<side>`` q2 = ankle dorsiflexion
hip           ``hip_flexion_<side>`` hip flexion, as recorded
============  ====================  =========================================

Units: ``inDegrees=yes|no`` as the header states it, unless the values contradict it
(``inDegrees=no`` over values that as radians lie beyond any joint's reach, +-360 deg, is
refused: they are degrees). A header without a version line that does not state it gets
its units from the data: a coordinate beyond 2 pi in magnitude can only be degrees; all
within +-2 pi, each moving over less than 2.5, radians; anything else is refused.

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

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from elltio.capture.errors import SessionError
from elltio.capture.storage import Storage, read_storage

#: elltio joint -> OpenSim coordinate stem
COORDINATES = {"knee": "knee_angle", "ankle": "ankle_angle", "hip": "hip_flexion"}
SIDES = ("r", "l")
COORDINATE_NAMES = frozenset(f"{stem}_{side}" for stem in COORDINATES.values() for side in SIDES)
#: No human joint reaches beyond this (deg) either way: values past it are not in the units declared.
JOINT_REACH_DEG = 360.0
#: A joint angle in radians moves over less than this (143 deg); the knee's whole reach is about 2.8.
RADIAN_RANGE_MAX = 2.5
#: A knee hyperextends at most this much (deg); a knee that flexes further than this
#: shows the sign of its flexion.
KNEE_SIDE_DEG = 15.0
#: The human ankle's reach (deg): dorsiflexion, plantarflexion.
ANKLE_DORSI_MAX_DEG = 45.0
ANKLE_PLANTAR_MAX_DEG = 65.0
#: Share of samples allowed past a bound (noise, marker slips).
_TAIL = 0.01
_SIGN_WORDS = {"positive": 1.0, "negative": -1.0, "+1": 1.0, "-1": -1.0}


@dataclass(frozen=True)
class Where:
    """Where a table's samples are in their file, for messages.

    Attributes
    ----------
    names
        Table column -> the file's own column name (``t_s`` -> ``time``).
    lines
        The file line (from 1) of each sample.
    """

    names: dict[str, str]
    lines: np.ndarray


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
    where
        The file's own column names and line numbers, for messages.
    """

    frame: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    where: Where | None = None


def _stated_sign(path: Path, header: dict[str, str], key: str) -> float | None:
    text = header.get(key)
    if text is None:
        return None
    sign = _SIGN_WORDS.get(text.strip().lower())
    if sign is None:
        raise SessionError(f"{path}: header {key!r}: expected positive or negative, got {text!r}")
    return sign


def _knee_side(column: str, deg: np.ndarray) -> tuple[float | None, str]:
    """The sign the values of a knee column show (``None``: they cannot tell), and why."""
    lo, hi = (float(v) for v in np.quantile(deg, [_TAIL, 1 - _TAIL]))
    span = f"{column} spans {lo:.1f} to {hi:.1f} deg (1st to 99th percentile)"
    if hi <= KNEE_SIDE_DEG and lo < -KNEE_SIDE_DEG:
        return -1.0, f"{span}: flexion negative (the gait2392 convention)"
    if lo >= -KNEE_SIDE_DEG and hi > KNEE_SIDE_DEG:
        return 1.0, f"{span}: flexion positive (the Rajagopal / LaiArnold convention)"
    why = ("the knee stays within +-15 deg of straight, so its flexion's sign cannot be told"
           if hi <= KNEE_SIDE_DEG else "a knee flexes to one side only and hyperextends at most 15 deg")
    return None, f"{span}; {why}"


def knee_flexion_sign(path: Path, column: str, deg: np.ndarray,
                      other: tuple[str, np.ndarray] | None = None) -> tuple[float, str]:
    """The sign of flexion in a knee angle column, from where its values lie.

    Parameters
    ----------
    other
        The other knee of the same file (column, degrees): the same model's sign, which
        tells it when this knee stays within +-15 deg of straight.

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
    sign, why = _knee_side(column, deg)
    if sign is not None:
        return sign, why
    if other is not None and "within +-15 deg" in why:
        other_sign, other_why = _knee_side(*other)
        if other_sign is not None:
            return other_sign, f"{why.split(';')[0]}, within +-15 deg of straight; the same model's {other_why}"
    raise SessionError(
        f"{path}: column {column!r}: {why} (gait2392: flexion negative, Rajagopal and "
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


def _coordinate(name: str) -> str:
    """The coordinate a column holds: its name, or the coordinate of an OpenSim 4 / Moco path.

    ``/jointset/knee_r/knee_angle_r/value`` and ``/jointset/knee_r/knee_angle_r`` hold
    ``knee_angle_r``; ``.../knee_angle_r/speed`` (or any other output) holds no coordinate (``""``).
    """
    if "/" not in name:
        return name
    parts = [p for p in name.split("/") if p] or [""]
    if len(parts) > 1 and parts[-1] == "value":
        return parts[-2]
    return parts[-1] if parts[-1] in COORDINATE_NAMES else ""


def _held(names: list[str]) -> dict[str, list[str]]:
    """Coordinate -> the columns that hold it."""
    held: dict[str, list[str]] = {}
    for name in names:
        held.setdefault(_coordinate(name), []).append(name)
    return held


def _columns_for(path: Path, names: list[str], side: str) -> dict[str, str]:
    """elltio joint -> the file's column for it (a plain coordinate name or a state path)."""
    held = _held(names)
    found: dict[str, str] = {}
    for joint, stem in COORDINATES.items():
        columns = held.get(f"{stem}_{side}", [])
        if len(columns) > 1:
            raise SessionError(f"{path}: coordinate {stem}_{side} given twice, as {columns[0]!r} and {columns[1]!r}")
        if columns:
            found[joint] = columns[0]
    if not found:
        other = "l" if side == "r" else "r"
        hint = (f"; the {other!r} side is there (--side {other})"
                if any(f"{stem}_{other}" in held for stem in COORDINATES.values()) else "")
        wanted = [f"{stem}_{side}" for stem in COORDINATES.values()]
        shown = ", ".join(repr(n) for n in names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
        raise SessionError(f"{path}: no column {' / '.join(wanted)} (nor a path ending in "
                           f"/{wanted[0]}/value){hint}; the file has {len(names)} column(s): {shown}")
    return found


def _span(column: str, deg: np.ndarray) -> tuple[float, float, str]:
    lo, hi = (float(v) for v in np.quantile(deg, [_TAIL, 1 - _TAIL]))
    return lo, hi, f"{column} spans {lo:.1f} to {hi:.1f} deg"


def _check_declared_radians(path: Path, raw: dict[str, np.ndarray]) -> None:
    """Refuse ``inDegrees=no`` over values that, as radians, no human joint reaches."""
    for column, values in raw.items():
        lo, hi, span = _span(column, np.degrees(values))
        if max(-lo, hi) > JOINT_REACH_DEG:
            raise SessionError(
                f"{path}: header inDegrees=no, but {span} as radians (1st to 99th percentile), beyond any "
                f"human joint's reach (+-{JOINT_REACH_DEG:g} deg); are the values degrees? state inDegrees=yes")


def _units_from_data(path: Path, raw: dict[str, np.ndarray]) -> tuple[bool, str]:
    """Degrees or radians for a header that does not say (``inDegrees`` absent), from the values.

    A joint angle beyond 2 pi in magnitude can only be degrees; values all within +-2 pi whose
    every coordinate moves less than :data:`RADIAN_RANGE_MAX` are radians (in degrees such a knee
    would stay within a few degrees of straight). Anything else cannot be told.
    """
    peak_col = max(raw, key=lambda c: float(np.abs(raw[c]).max()))
    peak = float(np.abs(raw[peak_col]).max())
    if peak > 2 * np.pi:
        return True, (f"units: the header has no inDegrees line; {peak_col} reaches {peak:.1f} in magnitude, "
                      "beyond 2 pi, which only degrees can: read as degrees")
    wide_col = max(raw, key=lambda c: float(np.ptp(raw[c])))
    wide = float(np.ptp(raw[wide_col]))
    if wide < RADIAN_RANGE_MAX:
        return False, (f"units: the header has no inDegrees line; every coordinate lies within +-2 pi and moves "
                       f"less than {RADIAN_RANGE_MAX:g} ({wide_col} over {wide:.2f}), as joints do in radians "
                       "(in degrees they would all stay within 6.3 deg of zero): read as radians")
    raise SessionError(
        f"{path}: header: no inDegrees line, and the values cannot tell the units: every coordinate lies within "
        f"+-2 pi (at most {peak:.2f} in magnitude), but {wide_col} moves over {wide:.2f}, too far for a joint in "
        f"radians (less than {RADIAN_RANGE_MAX:g}); state inDegrees=yes or inDegrees=no")


def _finite(path: Path, store: Storage, column: str) -> np.ndarray:
    values = store.table[column].to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        raise SessionError(f"{path}: column {column!r} line {store.lines[int(np.argmax(bad))]}: "
                           "expected finite numbers, got NaN or inf")
    return values


def _degrees(path: Path, store: Storage, columns: list[str]) -> tuple[dict[str, np.ndarray], bool, list[str]]:
    """The columns in degrees, whether the file is in degrees, and a note when the data told."""
    raw = {column: _finite(path, store, column) for column in columns}
    notes: list[str] = []
    in_degrees = store.in_degrees
    if in_degrees is None:
        in_degrees, note = _units_from_data(path, raw)
        notes.append(note)
    elif not in_degrees:
        _check_declared_radians(path, raw)
    return ({c: v if in_degrees else np.degrees(v) for c, v in raw.items()}, in_degrees, notes)


def _other_knee(store: Storage, side: str, in_degrees: bool) -> tuple[str, np.ndarray] | None:
    """The other side's knee (column, degrees) when the file holds it once, all finite."""
    columns = _held(list(store.table.columns)).get(f"knee_angle_{'l' if side == 'r' else 'r'}", [])
    if len(columns) != 1:
        return None
    values = store.table[columns[0]].to_numpy(dtype=float)
    if not np.isfinite(values).all():
        return None
    return columns[0], values if in_degrees else np.degrees(values)


def _maybe_radians(exc: SessionError, store: Storage, degrees: dict[str, np.ndarray]) -> SessionError | None:
    """A knee too near straight to tell its sign under ``inDegrees=yes``: are the values radians?"""
    within = all(float(np.abs(v).max()) <= 2 * np.pi for v in degrees.values())
    if store.in_degrees and within and "within +-15 deg" in str(exc):
        return SessionError(f"{exc}; or, inDegrees=yes, but every coordinate lies within +-2 pi (6.3 deg): "
                            "are the values radians? state inDegrees=no")
    return None


def read_motion(path: str | Path, side: str = "r") -> Motion:
    """Read an OpenSim motion file (``.mot``/``.sto``) in elltio's conventions.

    Parameters
    ----------
    path
        The file (Storage version 1, or the older header without a version line).
    side
        ``"r"`` or ``"l"``: which leg's coordinates to read.

    Raises
    ------
    SessionError
        An unsupported Storage version, ``inDegrees`` missing from a version 1 header,
        rows that do not match the header, no coordinate of that side, units declared or
        left unsaid that the values contradict or cannot tell, or a sign that cannot be told.
    """
    path = Path(path)
    if side not in SIDES:
        raise SessionError(f"side: expected 'r' or 'l', got {side!r}")
    store = read_storage(path)
    columns = _columns_for(path, list(store.table.columns), side)
    degrees, in_degrees, notes = _degrees(path, store, list(columns.values()))
    notes = store.notes + notes
    other_knee = _other_knee(store, side, in_degrees) if "knee" in columns else None
    frame = pd.DataFrame({"t_s": store.table[store.time].to_numpy(dtype=float)})
    names = {"t_s": store.time}
    conventions: dict[str, Any] = {}
    for joint, column in columns.items():
        try:
            q_deg, note, sign = _convert(path, store.header, joint, column, degrees[column], other_knee)
        except SessionError as exc:
            better = _maybe_radians(exc, store, degrees)
            if better is None:
                raise
            raise better from exc
        frame[f"{joint}_rad"] = np.radians(q_deg)
        names[f"{joint}_rad"] = column
        notes.append(note)
        conventions[joint] = {"column": column, "sign": sign, "rule": note}
    meta = {
        "source_format": store.form,
        "opensim": {"name": store.header.get("name"), "side": side, "in_degrees": in_degrees,
                    "conventions": conventions},
        "synthetic": False,
    }
    return Motion(frame, meta, notes, Where(names, store.lines))

def _convert(path: Path, header: dict[str, str], joint: str, column: str, deg: np.ndarray,
             other_knee: tuple[str, np.ndarray] | None = None) -> tuple[np.ndarray, str, float]:
    if joint == "hip":
        return deg, f"hip = {column} (hip flexion positive, as in every OpenSim model)", 1.0
    key = "knee_flexion" if joint == "knee" else "ankle_dorsiflexion"
    stated = _stated_sign(path, header, key)
    if joint == "knee":
        sign, why = ((stated, f"header {key}={header[key]}") if stated is not None
                     else knee_flexion_sign(path, column, deg, other_knee))
        sym = "-" if sign > 0 else "+"
        return 90.0 - sign * deg, f"knee q1 = 90 deg {sym} {column}: {why}", sign
    sign, why = (stated, f"header {key}={header[key]}") if stated is not None else ankle_dorsiflexion_sign(path, column, deg)
    sym = "" if sign > 0 else "-"
    return sign * deg, f"ankle q2 = {sym}{column} (q2 is dorsiflexion): {why}", sign
