"""Do the files of an exported table directory agree with one another?

``trajectory.bin`` is the reference (its CRC-32 guards it). The C files are compared
with it by parsing them, not by regenerating them, so that any generator option (a
target profile, a symbol prefix) gives the same answer: the ``#define`` constants of
``trajectory.h`` and the table and program initialisers of ``trajectory.c`` must hold
the ``.bin``'s numbers exactly. The ``tables`` part of ``trajectory.json`` must be the
``.bin``'s tables, value for value.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from elltio.export.firmware.binfmt import tables_to_json
from elltio.export.firmware.tables import Tables

_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
#: ``const <type> name[J][3][N] = { ... };``: the tables (joint, level, sample).
_TABLE = re.compile(r"\w+\s*\[[^\]]*\]\s*\[\s*3\s*\]\s*\[[^\]]*\]\s*=\s*\{(.*?)\}\s*;", re.S)
#: ``const <prefix>run name[S] = { {kind, start, length, repeats}, ... };``: the program.
_PROGRAM = re.compile(r"\w*run\s+\w+\s*\[[^\]]*\]\s*=\s*\{(.*?)\}\s*;", re.S)
_INT = re.compile(r"\(\s*-\s*32767\s*-\s*1\s*\)|-?\s*\d+")
_DEFINE = re.compile(r"^\s*#\s*define\s+(\w+)\s+\(?\s*(-?\d+)\s*[lLuU]*\s*\)?\s*$", re.M)


def _ints(text: str) -> list[int]:
    return [-32768 if tok.startswith("(") else int(tok.replace(" ", "")) for tok in _INT.findall(text)]


def header_constants(tables: Tables) -> dict[str, int]:
    """The numbers ``trajectory.h`` must define (by name suffix), from the tables."""
    sc = tables.scales
    return {
        "N_JOINTS": len(tables.joints), "N_SAMPLES": tables.n_samples, "N_RUNS": len(tables.segments),
        "TABLE_RATE_HZ": tables.table_rate_hz, "CONTROL_RATE_HZ": tables.control_rate_hz,
        "DECIMATION": tables.decimation, "Q_SHIFT": sc.q_shift, "QD_SHIFT": sc.qd_shift,
        "QDD_SHIFT": sc.qdd_shift, "TOTAL_TICKS": tables.total_ticks,
        "SETS": int(tables.structure.get("sets", 1)),
        "REPETITIONS_PER_SET": int(tables.structure.get("repetitions_per_set", 1)),
        "REST_TICKS": int(tables.structure.get("rest_ticks", 0)),
    }


def check_header(text: str, tables: Tables, name: str = "trajectory.h") -> list[str]:
    """Reasons ``trajectory.h``'s constants disagree with the tables (empty when they agree)."""
    defined = {k: int(v) for k, v in _DEFINE.findall(_COMMENT.sub(" ", text))}
    reasons = []
    for key, expected in header_constants(tables).items():
        found = [v for k, v in defined.items() if k == key or k.endswith("_" + key)]
        if not found:
            reasons.append(f"{name}: no #define for {key} (expected {expected}, as trajectory.bin)")
        elif found[0] != expected:
            reasons.append(f"{name}: {key} is {found[0]}, trajectory.bin says {expected}")
    return reasons


def check_source(text: str, tables: Tables, name: str = "trajectory.c") -> list[str]:
    """Reasons ``trajectory.c``'s tables or program disagree with the tables (empty when they agree)."""
    code = _COMMENT.sub(" ", text)
    table, program = _TABLE.search(code), _PROGRAM.search(code)
    if table is None or program is None:
        return [f"{name}: no table or program initialiser found (expected the arrays elltio writes)"]
    reasons = []
    values = np.array(_ints(table.group(1)), dtype=np.int64)
    expected = tables.data.astype(np.int64).ravel()
    if values.size != expected.size:
        reasons.append(f"{name}: {values.size} table values, trajectory.bin holds {expected.size}")
    elif np.any(values != expected):
        k = int(np.flatnonzero(values != expected)[0])
        joint, level, sample = np.unravel_index(k, tables.data.shape)
        reasons.append(f"{name}: table {tables.joints[joint]} {('q', 'qd', 'qdd')[level]}[{sample}] is "
                       f"{int(values[k])}, trajectory.bin holds {int(expected[k])}")
    runs = _ints(program.group(1))
    if runs != [int(v) for v in np.asarray(tables.segments).ravel()]:
        reasons.append(f"{name}: the program differs from trajectory.bin's ({len(runs) // 4} runs read)")
    return reasons


def check_document_tables(doc: Any, tables: Tables, name: str = "trajectory.json") -> list[str]:
    """Reasons the document's ``tables`` (and rates, scales) disagree with the ``.bin``'s."""
    if not isinstance(doc, dict) or not isinstance(doc.get("tables"), dict):
        return [f"{name}: field 'tables' missing (expected the tables in readable form)"]
    reasons = []
    expected = tables_to_json(tables)
    found = doc["tables"]
    for key, value in expected.items():
        if key == "data":
            continue
        if found.get(key) != value:
            reasons.append(f"{name}: tables.{key} is {found.get(key)!r}, trajectory.bin says {value!r}")
    data = found.get("data") if isinstance(found.get("data"), dict) else {}
    for joint, levels in expected["data"].items():
        for level, values in levels.items():
            got = (data.get(joint) or {}).get(level) if isinstance(data.get(joint), dict) else None
            if got != values:
                where = _first_difference(got, values)
                reasons.append(f"{name}: tables.data.{joint}.{level} differs from trajectory.bin{where}")
    routine = doc.get("routine") if isinstance(doc.get("routine"), dict) else {}
    for key in ("table_rate_hz", "control_rate_hz"):
        if routine.get(key) != expected[key]:
            reasons.append(f"{name}: routine.{key} is {routine.get(key)!r}, trajectory.bin says {expected[key]}")
    return reasons


def _first_difference(got: Any, values: list[int]) -> str:
    if not isinstance(got, list):
        return " (missing)"
    if len(got) != len(values):
        return f" ({len(got)} values, expected {len(values)})"
    k = next(i for i, (a, b) in enumerate(zip(got, values)) if a != b)
    return f" at sample {k} ({got[k]!r}, expected {values[k]})"
