"""HTML pieces of the reports: escaped cells, tables, the page's style.

Every text that comes from data goes through :func:`esc` (:func:`html.escape`); angles
in radians are shown in degrees and labelled (:func:`in_degrees`).
"""

from __future__ import annotations

import html
import math
from typing import Any, Mapping

CSS = (
    "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;"
    "font-size:90%;text-align:right}th{background:#eee}img{max-width:100%}"
    ".pass{color:#070;font-weight:bold}.fail{color:#b00;font-weight:bold}"
)

def esc(value: Any) -> str:
    """Escape any value for HTML text."""
    return html.escape(str(value), quote=True)


def fmt(value: Any) -> str:
    """A readable, escaped cell: 4 significant digits for floats, '-' for None."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return esc(value)


def _scalars(mapping: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows.extend(_scalars(value, f"{name}."))
        elif value is None or isinstance(value, (str, int, float, bool)):
            rows.append((name, value))
    return rows


def in_degrees(key: str, value: Any) -> tuple[str, Any]:
    """A ``..._rad`` entry as degrees, renamed ``..._deg`` (ratios such as ``.cv`` stay)."""
    parts = key.split(".")
    if parts[-1] == "cv" or not isinstance(value, (int, float)) or isinstance(value, bool):
        return key, value
    if not any(p.endswith("_rad") for p in parts):
        return key, value
    return ".".join(p[:-4] + "_deg" if p.endswith("_rad") else p for p in parts), math.degrees(value)


def kv_table(mapping: Mapping[str, Any] | None, *, skip: tuple[str, ...] = ()) -> str:
    """A two-column table of the (flattened) scalar entries of a mapping, angles in degrees."""
    if not mapping:
        return "<p>none recorded</p>"
    rows = [in_degrees(k, v) for k, v in _scalars(mapping) if k.split(".")[0] not in skip]
    body = "".join(f"<tr><th>{esc(k)}</th><td>{fmt(v)}</td></tr>" for k, v in rows)
    return f"<table>{body}</table>"


def table(header: list[str], rows: list[list[Any]]) -> str:
    """A table with a header row; every cell escaped."""
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{fmt(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"
