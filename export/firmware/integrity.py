"""Do the files of an exported table directory agree with one another and with their hashes?

``trajectory.bin`` is the reference (its CRC-32 guards it). ``trajectory.json`` must hash to
its own ``document_sha256`` and list every other file with the SHA-256 it was written
with; its ``tables`` must be the ``.bin``'s, value for value; the C files must be byte for
byte the C that the ``.bin``'s tables give with the recorded ``c_options``
(:func:`regenerate_c`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from elltio.export.errors import InputError, IntegrityError, SafetyError, TableFormatError
from elltio.export.firmware.binfmt import read_bin, tables_to_json
from elltio.export.firmware.cgen import DEFAULT_PREFIX, c_files
from elltio.export.firmware.tabledir import FILES
from elltio.export.firmware.tables import Tables
from elltio.export.routine.fitinput import read_json


def regenerate_c(tables: Tables, doc: dict[str, Any]) -> dict[str, bytes]:
    """The C files' bytes from the tables and a ``trajectory.json`` document's options.

    ``doc`` gives ``software_version``, ``quantisation_bound`` and ``c_options``
    (``target``, ``prefix``; absent: the defaults). The result equals the exported
    files when the tables are the exported ones.
    """
    options = doc.get("c_options") or {}
    info = {"software_version": doc.get("software_version", ""), "quantisation_bound": doc.get("quantisation_bound", {})}
    texts = c_files(tables, info, prefix=str(options.get("prefix", DEFAULT_PREFIX)),
                    target=options.get("target"))
    return {name: text.encode("ascii") for name, text in texts.items()}


def document_digest(doc: dict[str, Any]) -> str:
    """SHA-256 of a table document without its ``document_sha256`` field (canonical JSON).

    Any edit of ``trajectory.json`` (a table digit, a limit, the file list) changes it.
    It detects accidents and careless edits, not a forger, who can recompute it.
    """
    body = {k: v for k, v in doc.items() if k != "document_sha256"}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()


def check_table_dir(table_dir: str | Path) -> dict[str, Any]:
    """Check that every file of an exported directory agrees with every other and with
    the recorded hashes; return its ``trajectory.json`` document.

    The directory passes only when ``trajectory.json`` hashes to its own
    ``document_sha256`` (no field edited), lists exactly the other files with the SHA-256
    they were written with, ``trajectory.bin`` reads back (magic, CRC), the C files are
    byte for byte the C that the ``.bin``'s tables give with the recorded ``c_options``
    (:func:`regenerate_c`), and the document's ``tables`` hold the ``.bin``'s numbers.

    Raises
    ------
    InputError
        No readable ``trajectory.json``: not an export directory (bad input).
    IntegrityError
        Every disagreement found, each a reason (a failed check).
    """
    table_dir = Path(table_dir)
    path = table_dir / "trajectory.json"
    doc = read_json(path, f"missing (is {table_dir} an elltio export directory?)", "export document")
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object (an elltio export document)")
    reasons = _hash_reasons(table_dir, doc)
    try:
        tables = read_bin(table_dir / "trajectory.bin")
    except TableFormatError as exc:
        raise IntegrityError(reasons + [str(exc)]) from None
    reasons += _c_reasons(table_dir, tables, doc)
    reasons += check_document_tables(doc, tables, str(path))
    if reasons:
        raise IntegrityError(list(dict.fromkeys(reasons)))
    return doc


def _c_reasons(table_dir: Path, tables: Tables, doc: dict[str, Any]) -> list[str]:
    """The C files against the C that ``trajectory.bin``'s tables give with the recorded
    options (:func:`regenerate_c`): the first line that differs, for each file that does."""
    try:
        expected = regenerate_c(tables, doc)
    except (InputError, SafetyError) as exc:  # options edited into something the generator refuses
        return [f"{table_dir / 'trajectory.json'}: c_options cannot be used ({exc})"]
    reasons = []
    for name, want in expected.items():
        try:
            got = (table_dir / name).read_bytes()
        except OSError:
            continue  # said by the hash check
        if got != want:
            lines = list(zip(got.decode("ascii", "replace").splitlines(), want.decode("ascii").splitlines()))
            line = next((i for i, (g, w) in enumerate(lines, 1) if g != w), len(lines) + 1)
            reasons.append(f"{table_dir / name}: differs from the C that trajectory.bin's tables give "
                           f"(line {line}; target {doc.get('c_options', {}).get('target')}, "
                           f"prefix {doc.get('c_options', {}).get('prefix')})")
    return reasons


def _hash_reasons(table_dir: Path, doc: dict[str, Any]) -> list[str]:
    """The recorded hashes: the document's own, and each file's; reasons they disagree."""
    path = table_dir / "trajectory.json"
    reasons = []
    recorded = doc.get("document_sha256")
    if not isinstance(recorded, str):
        reasons.append(f"{path}: field 'document_sha256' missing (an edited document, or one older elltio wrote: "
                       "export again)")
    elif recorded != document_digest(doc):
        reasons.append(f"{path}: its content differs from the exported document (document_sha256 "
                       f"{document_digest(doc)[:12]}..., recorded {recorded[:12]}...): edited after the export")
    files = doc.get("files") if isinstance(doc.get("files"), dict) else {}
    listed = set(files)
    expected = set(FILES) - {"trajectory.json"}
    if listed != expected:
        missing, extra = sorted(expected - listed), sorted(listed - expected)
        reasons.append(f"{path}: field 'files' lists {sorted(listed)}, expected {sorted(expected)}"
                       + (f" (missing {missing})" if missing else "") + (f" (unknown {extra})" if extra else ""))
    for name in sorted(expected):
        entry = files.get(name) if isinstance(files.get(name), dict) else {}
        try:
            data = (table_dir / name).read_bytes()
        except OSError:
            reasons.append(f"{table_dir / name}: missing, expected the file exported with it")
            continue
        digest = hashlib.sha256(data).hexdigest()
        if entry and digest != entry.get("sha256"):
            reasons.append(f"{table_dir / name}: differs from the exported file "
                           f"(sha256 {digest[:12]}..., expected {str(entry.get('sha256'))[:12]}...)")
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
