"""``trajectory.bin``: the tables in one checked binary file, and its reader.

Layout (little-endian, no padding):

==========  =====  ===========================================================
offset      type   field
==========  =====  ===========================================================
0           8s     magic ``b"ELLTIOTB"``
8           u16    format version (1)
10          u16    header size in bytes (48)
12          u16    number of joints J
14          u16    number of runs S
16          u32    samples per joint and level N
20          u32    table rate (Hz)
24          u32    control rate (Hz)
28          u8 x3  shifts of q, qd, qdd (value = int * 2^-shift)
31          u8     reserved (0)
32          u16    sets
34          u16    repetitions per set
36          u32    rest between sets (control ticks)
40          u32    total ticks of the routine
44          u8 xJ  joint codes (1 knee, 2 ankle), padded with 0 to 4 bytes
48          runs   S x (u32 kind, u32 start, u32 length, u32 repeats)
...         i16    tables: joint-major, then level (q, qd, qdd), then sample
end - 4     u32    CRC-32 (``zlib.crc32``) of every byte before it
==========  =====  ===========================================================
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from elltio.export.errors import InputError, SafetyError, TableFormatError
from elltio.export.firmware.tables import KINDS, Scales, Tables, check_no_overflow, check_steps, reference

MAGIC = b"ELLTIOTB"
VERSION = 1
_HEAD = struct.Struct("<8sHHHHIII3BxHHII4s")
HEADER_SIZE = _HEAD.size
JOINT_CODES = {"knee": 1, "ankle": 2}
_RUN = struct.Struct("<IIII")


def to_bytes(tables: Tables) -> bytes:
    """Serialise tables to the ``trajectory.bin`` layout (CRC appended)."""
    J = len(tables.joints)
    if J > 4:
        raise TableFormatError(f"trajectory.bin holds at most 4 joints, got {J}")
    codes = bytes(JOINT_CODES[j] for j in tables.joints).ljust(4, b"\0")
    st = tables.structure
    head = _HEAD.pack(
        MAGIC, VERSION, HEADER_SIZE, J, len(tables.segments), tables.n_samples,
        tables.table_rate_hz, tables.control_rate_hz, *tables.scales.shifts,
        st.get("sets", 1), st.get("repetitions_per_set", 1), st.get("rest_ticks", 0),
        tables.total_ticks, codes,
    )
    runs = b"".join(_RUN.pack(*(int(v) for v in row)) for row in tables.segments)
    body = head + runs + np.ascontiguousarray(tables.data, dtype="<i2").tobytes()
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def from_bytes(blob: bytes, source: str = "trajectory.bin") -> Tables:
    """Parse and check ``trajectory.bin`` bytes.

    Raises
    ------
    TableFormatError
        Too short, bad magic, unknown version, wrong length, CRC mismatch, or an
        inconsistent header or program.
    """
    if len(blob) < HEADER_SIZE + 4:
        raise TableFormatError(f"{source}: {len(blob)} bytes, too short for a table file (>= {HEADER_SIZE + 4})")
    (magic, version, hsize, J, S, N, rate, crate, s_q, s_qd, s_qdd,
     sets, reps, rest, total, codes) = _HEAD.unpack_from(blob)
    if magic != MAGIC:
        raise TableFormatError(f"{source}: bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION or hsize != HEADER_SIZE:
        raise TableFormatError(f"{source}: format version {version} (header {hsize} B), expected {VERSION} ({HEADER_SIZE} B)")
    expected = HEADER_SIZE + S * _RUN.size + J * 3 * N * 2 + 4
    if len(blob) != expected:
        raise TableFormatError(f"{source}: {len(blob)} bytes, the header announces {expected}")
    (crc,) = struct.unpack_from("<I", blob, len(blob) - 4)
    actual = zlib.crc32(blob[:-4]) & 0xFFFFFFFF
    if crc != actual:
        raise TableFormatError(f"{source}: CRC-32 mismatch (stored {crc:08x}, computed {actual:08x}): damaged file")
    names = {v: k for k, v in JOINT_CODES.items()}
    try:
        joints = tuple(names[c] for c in codes[:J])
    except KeyError as exc:
        raise TableFormatError(f"{source}: unknown joint code {exc.args[0]}") from None
    if J < 1 or S < 1 or N < 1 or rate < 1 or crate % rate:
        raise TableFormatError(f"{source}: inconsistent header (joints {J}, runs {S}, samples {N}, rates {rate}/{crate})")
    try:
        check_no_overflow(int(rate), int(crate), (s_q, s_qd, s_qdd))
    except InputError as exc:
        raise TableFormatError(f"{source}: {exc}") from None
    segments = np.array([_RUN.unpack_from(blob, HEADER_SIZE + i * _RUN.size) for i in range(S)], dtype=np.int64)
    bad = ((segments[:, 0] >= len(KINDS)) | (segments[:, 2] < 1) | (segments[:, 3] < 1)
           | (segments[:, 1] + segments[:, 2] > N))
    if np.any(bad):
        raise TableFormatError(f"{source}: run {int(np.flatnonzero(bad)[0])} points outside the tables")
    off = HEADER_SIZE + S * _RUN.size
    data = np.frombuffer(blob, dtype="<i2", count=J * 3 * N, offset=off).reshape(J, 3, N).astype(np.int16)
    tables = Tables(joints, int(rate), int(crate), Scales(s_q, s_qd, s_qdd), data, segments,
                    {"sets": int(sets), "repetitions_per_set": int(reps), "rest_ticks": int(rest)})
    if tables.total_ticks != total:
        raise TableFormatError(f"{source}: total ticks {total} in the header, the program gives {tables.total_ticks}")
    try:
        check_steps(tables)
    except SafetyError as exc:
        raise TableFormatError(f"{source}: {exc}") from None
    return tables


def read_bin(path: str | Path) -> Tables:
    """Read and check a ``trajectory.bin`` file (:class:`TableFormatError` if damaged or missing)."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise TableFormatError(f"{path}: cannot read the table file: {exc.strerror or exc}") from None
    return from_bytes(blob, str(path))


def tables_to_json(tables: Tables) -> dict:
    """The tables in readable form (the ``tables`` part of ``trajectory.json``)."""
    return {
        "format_version": VERSION,
        "joints": list(tables.joints),
        "table_rate_hz": tables.table_rate_hz,
        "control_rate_hz": tables.control_rate_hz,
        "shifts": dict(zip(("q", "qd", "qdd"), tables.scales.shifts)),
        "units_per_lsb": {"q": "rad", "qd": "rad/s", "qdd": "rad/s^2"},
        "structure": dict(tables.structure),
        "total_ticks": tables.total_ticks,
        "program": [{"kind": KINDS[int(r[0])], "start": int(r[1]), "length": int(r[2]), "repeats": int(r[3])}
                    for r in tables.segments],
        "data": {j: {lvl: tables.data[k, i].tolist() for i, lvl in enumerate(("q", "qd", "qdd"))}
                 for k, j in enumerate(tables.joints)},
    }


def tables_from_json(doc: dict, source: str = "trajectory.json") -> Tables:
    """Rebuild tables from :func:`tables_to_json` output (:class:`TableFormatError` if malformed)."""
    try:
        joints = tuple(doc["joints"])
        sh = doc["shifts"]
        data = np.array([[doc["data"][j][lvl] for lvl in ("q", "qd", "qdd")] for j in joints], dtype=np.int64)
        segments = np.array([(KINDS.index(r["kind"]), r["start"], r["length"], r["repeats"]) for r in doc["program"]],
                            dtype=np.int64)
        if np.any(data < -32768) or np.any(data > 32767):
            raise ValueError("a table value is outside int16")
        return Tables(joints, int(doc["table_rate_hz"]), int(doc["control_rate_hz"]),
                      Scales(int(sh["q"]), int(sh["qd"]), int(sh["qdd"])), data.astype(np.int16), segments,
                      {k: int(v) for k, v in doc["structure"].items()})
    except (KeyError, TypeError, ValueError) as exc:
        raise TableFormatError(f"{source}: not a table document ({exc})") from None


def load_table_reference(
    table_dir: str | Path, control_rate_hz: float = 1000.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reference an exported table directory gives the controller, as the firmware computes it.

    Parameters
    ----------
    table_dir
        A directory written by ``elltio export`` (its ``trajectory.bin`` is read and checked).
    control_rate_hz
        The controller's rate; must equal the rate the tables were made for.

    Returns
    -------
    t, q_d, qd_d, qdd_d
        Times (s) of every control tick to the end of the routine, and arrays (N, 2)
        for [knee, ankle] in rad, rad/s, rad/s^2.

    Raises
    ------
    TableFormatError
        When the file is missing, damaged or of an unknown version.
    InputError
        When the control rate differs from the tables'.
    """
    tables = read_bin(Path(table_dir) / "trajectory.bin")
    if abs(float(control_rate_hz) - tables.control_rate_hz) > 1e-9:
        raise InputError(
            f"{table_dir}: tables are for a {tables.control_rate_hz} Hz controller, asked for {control_rate_hz} Hz"
        )
    return reference(tables)
