"""Does ``trajectory.json`` agree with the ``trajectory.bin`` it was exported with?

``trajectory.bin`` is the reference (its CRC-32 guards it): the ``tables`` part of
``trajectory.json`` must be the ``.bin``'s tables, value for value, and its rates the
``.bin``'s. (The C files are compared by regenerating them from the ``.bin``'s tables with
the recorded options: :func:`elltio.export.exporter.check_table_dir`.)
"""

from __future__ import annotations

from typing import Any

from elltio.export.firmware.binfmt import tables_to_json
from elltio.export.firmware.tables import Tables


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
