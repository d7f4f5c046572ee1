"""The table of an OpenSim motion file (``.mot``, ``.sto``): header, column names, rows.

:func:`sniff` tells a samples file's format first (CSV, OpenSim, or which unsupported one).

Two header forms are read, both ending in a line ``endheader``:

- Storage version 1 (what OpenSim 3 and 4 write): ``version=1``, ``nRows=``,
  ``nColumns=``, ``inDegrees=yes|no`` and free comment lines;
- the older header with no ``version`` line (SIMM motion files, and the OpenSim
  examples made from them): a name on the first line, ``nRows=``/``nColumns=``
  and/or ``datarows``/``datacolumns``, ``range``, ``otherdata`` lines, usually no
  ``inDegrees`` (the caller then decides the units from the data).

Any other ``version`` is refused as not supported. Then a line of column names
(tab- or space-separated; the time column is ``time``), then rows of numbers.
The counts a header states must match the rows. OpenSim's tools often write the
last row twice: a row that repeats the row before exactly (the same time and the
same values) is dropped and said; the same time with other values is left for
the time check to refuse, with the file's line.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from elltio.capture.errors import SessionError

#: ``key value`` lines of the older (SIMM) header.
_LEGACY_KEYS = frozenset({"name", "datarows", "datacolumns", "range", "otherdata"})
_HEADER_LINES_MAX = 200
VERSION_1 = "OpenSim Storage version 1"
LEGACY = "OpenSim/SIMM motion file without a 'version' line"


@dataclass
class Storage:
    """The table of a motion file and where its rows are.

    Attributes
    ----------
    header
        Header key -> value (``version``, ``inDegrees``, ``nRows``..., ``name``).
    table
        The columns, with the file's own names.
    lines
        The file line (from 1) of each row of ``table``.
    time
        The name of the time column.
    form
        :data:`VERSION_1` or :data:`LEGACY`.
    in_degrees
        What ``inDegrees`` states; ``None`` when a header without a version says nothing.
    notes
        One sentence per row dropped, for people.
    """

    header: dict[str, str]
    table: pd.DataFrame
    lines: np.ndarray
    time: str
    form: str
    in_degrees: bool | None
    notes: list[str]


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
        words = line.split()
        if "=" in line:
            key, value = line.split("=", 1)
            header[key.strip()] = value.strip()
        elif words and words[0] in _LEGACY_KEYS and i > 0:
            header.setdefault(words[0], " ".join(words[1:]))
        elif i == 0 and line.strip():
            header["name"] = line.strip()
    return header, end


def _form(path: Path, header: dict[str, str]) -> tuple[str, bool | None]:
    """The header's form and what ``inDegrees`` states."""
    version = header.get("version")
    if version is not None and version != "1":
        raise SessionError(f"{path}: not supported: OpenSim Storage version {version} (expected version=1)")
    form = VERSION_1 if version is not None else LEGACY
    shown = header.get("inDegrees")
    if shown is None and form == LEGACY:
        return form, None  # the older header: the caller decides from the data, and says so
    if shown is None:
        raise SessionError(f"{path}: header: missing 'inDegrees=yes|no' (units are never guessed)")
    if shown.lower() not in ("yes", "no"):
        raise SessionError(f"{path}: header 'inDegrees': expected yes or no, got {shown!r} (units are never guessed)")
    return form, shown.lower() == "yes"


def _check_counts(path: Path, header: dict[str, str], shape: tuple[int, int]) -> None:
    stated = [("nRows", shape[0]), ("nColumns", shape[1]), ("datarows", shape[0]), ("datacolumns", shape[1])]
    for key, actual in stated:
        text = header.get(key)
        if text is not None and text.strip().isdigit() and int(text) != actual:
            shown = f"{key}={text}" if key.startswith("n") else f"'{key} {text}'"
            raise SessionError(f"{path}: header {shown} but the file holds {actual} (a truncated file?)")


def _read_rows(path: Path, lines: list[str], end: int) -> tuple[list[str], np.ndarray, np.ndarray]:
    if end + 1 >= len(lines):
        raise SessionError(f"{path}: no column names after 'endheader'")
    names = re.split(r"\t" if "\t" in lines[end + 1] else r"\s+", lines[end + 1].strip())
    at = [i for i in range(end + 2, len(lines)) if lines[i].strip()]
    body = "\n".join(lines[i] for i in at)
    try:
        data = np.loadtxt(io.StringIO(body), ndmin=2) if body else np.empty((0, len(names)))
    except ValueError as exc:
        raise SessionError(f"{path}: rows after the column names: expected numbers only ({exc})") from exc
    if data.shape[1] != len(names):
        raise SessionError(f"{path}: {len(names)} column names but {data.shape[1]} values per row")
    return names, data, np.asarray(at, dtype=np.int64) + 1


def _drop_repeats(data: np.ndarray, lines: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Rows that repeat the row before exactly (same time, same values) dropped, and said."""
    same_time = np.flatnonzero(data[1:, t] == data[:-1, t]) + 1
    repeats = [int(i) for i in same_time if np.array_equal(data[i], data[i - 1], equal_nan=True)]
    if not repeats:
        return data, lines, []
    where = ", ".join(f"line {lines[i]} (time {data[i, t]:g} s)" for i in repeats[:5])
    more = f" and {len(repeats) - 5} more" if len(repeats) > 5 else ""
    note = (f"{len(repeats)} row(s) repeat the row before exactly, the same time and the same values: "
            f"{where}{more}; dropped (OpenSim's tools often write the last row twice)")
    keep = np.ones(len(data), dtype=bool)
    keep[repeats] = False
    return data[keep], lines[keep], [note]


def read_storage(path: Path) -> Storage:
    """Read the header and the rows of an OpenSim motion file.

    Raises
    ------
    SessionError
        An unsupported version, ``inDegrees`` missing from a version 1 header or not
        yes/no, counts that do not match the rows, no ``time`` column, rows that are not
        numbers, fewer than 2 rows.
    """
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise SessionError(f"{path}: not supported: not a text file ({exc})") from exc
    lines = re.split(r"\r\n|\r|\n", text)  # line ends as an editor counts them (not str.splitlines')
    header, end = _parse_header(path, lines)
    form, in_degrees = _form(path, header)
    names, data, at = _read_rows(path, lines, end)
    _check_counts(path, header, data.shape)
    time = next((c for c in names if c.lower() == "time"), None)
    if time is None:
        raise SessionError(f"{path}: missing column 'time' (seconds); found {names[:6]}...")
    data, at, notes = _drop_repeats(data, at, names.index(time))
    if data.shape[0] < 2:
        raise SessionError(f"{path}: expected at least 2 rows of samples, got {data.shape[0]}")
    return Storage(header, pd.DataFrame(data, columns=names), at, time, form, in_degrees, notes)
