"""Check the configuration against its schema, one line per problem: file, key, expected, found.

:func:`validate_config` runs :class:`elltio.capture.config_schema.Configuration` (pydantic)
over the merged configuration and words every error it reports, plus the ranges given
backwards (``min_deg`` above ``max_deg``, ``[high, low]``), which pydantic would only
check once every other value of their table is right. :func:`problem` and
:func:`refusal` word the safety envelope's lines the same way (:mod:`elltio.export.envelope`).
"""

from __future__ import annotations

import json
import math
from typing import Any, Callable, get_args, get_origin

from pydantic import ValidationError

from elltio.capture.config_schema import Configuration, Table
from elltio.capture.errors import ConfigError

#: ``origin(path) -> file`` names the file a key of the merged configuration comes from.
Origin = Callable[[tuple[str, ...]], str]


def _model_of(annotation: Any) -> type[Table] | None:
    """The table model inside an annotation (``Optional[Range]`` -> ``Range``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, Table):
        return annotation
    if get_origin(annotation) is not None:
        for arg in get_args(annotation):
            found = _model_of(arg)
            if found is not None:
                return found
    return None


def _describe_table(model: type[Table]) -> str:
    return "a table with keys " + ", ".join(model.model_fields)


def expected_at(loc: tuple[Any, ...], kind: str) -> str:
    """What the schema expects at a location of the configuration."""
    model: type[Table] | None = Configuration
    text = _describe_table(Configuration)
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None or part not in model.model_fields:
            known = ", ".join(model.model_fields) if model is not None else ""
            return f"one of the known keys ({known})" if kind == "extra_forbidden" else text
        field = model.model_fields[part]
        model = _model_of(field.annotation)
        text = field.description or (_describe_table(model) if model is not None else "a value")
    return text


def _found(value: Any) -> str:
    if isinstance(value, dict):
        return "a table {" + ", ".join(f"{k} = {_found(v)}" for k, v in value.items()) + "}"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)  # quoted, control characters escaped: one line
    return repr(value)


def where(loc: tuple[Any, ...]) -> str:
    """``("limits", "comfort", "knee", "max_deg")`` -> ``[limits.comfort.knee] max_deg``."""
    keys = [str(p) for p in loc if not isinstance(p, int)]
    index = "".join(f"[{p}]" for p in loc if isinstance(p, int))
    if len(keys) == 1:
        return f"[{keys[0]}]"
    return f"[{'.'.join(keys[:-1])}] {keys[-1]}{index}"


def problem(origin: Origin, loc: tuple[Any, ...], expected: str, found: str) -> str:
    """One line: ``file: [table] key: expected ..., found ...``."""
    return f"{origin(tuple(str(p) for p in loc if not isinstance(p, int)))}: {where(loc)}: expected {expected}, found {found}"


def _line(error: Any, origin: Origin) -> str:
    loc = tuple(error["loc"])
    kind = error["type"]
    if kind == "missing":
        return problem(origin, loc, expected_at(loc, kind), "nothing (the key is missing)")
    if kind == "extra_forbidden":
        return problem(origin, loc, expected_at(loc, kind), f"unknown key {loc[-1]!s} = {_found(error['input'])}")
    return problem(origin, loc, expected_at(loc, kind), _found(error["input"]))


#: Pairs that must be ordered: (table, low key, high key, strictly). A ``[low, high]`` list is one key.
ORDERED = (
    *((("limits", "comfort", joint), "min_deg", "max_deg", True) for joint in ("hip", "knee", "ankle")),
    (("limits", "firmware"), "min_table_rate_hz", "table_rate_hz", False),
    *((("verification", "scenarios", "monte_carlo"), key, None, False)
      for key in ("body_mass_scale", "height_scale", "exo_mass_scale", "exo_com_scale")),
)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _order_lines(config: dict[str, Any], origin: Origin) -> list[str]:
    """Ranges given backwards (min above max, ``[high, low]``), whatever else is wrong."""
    out = []
    for table_path, low, high, strict in ORDERED:
        table: Any = config
        for key in table_path:
            table = table.get(key) if isinstance(table, dict) else None
        if not isinstance(table, dict):
            continue
        if high is None:
            pair_ = table.get(low)
            if not (isinstance(pair_, list) and len(pair_) == 2):
                continue
            lo, hi, loc = pair_[0], pair_[1], (*table_path, low)
            wanted = "[low, high] with low <= high"
        else:
            lo, hi, loc = table.get(low), table.get(high), (*table_path, low)
            wanted = f"{low} {'below' if strict else 'at most'} {high} ({high} = {_found(hi)})"
        if _number(lo) and _number(hi) and not (lo < hi if strict else lo <= hi):
            out.append(problem(origin, loc, wanted, _found(pair_ if high is None else lo)))
    return out


def refusal(lines: list[str], one: str, many: str) -> str:
    """``the configuration is refused: N <one|many>`` and one indented line per problem."""
    head = f"the configuration is refused: {len(lines)} {one if len(lines) == 1 else many}"
    return head + "\n" + "\n".join(f"  - {line}" for line in lines)


def validate_config(config: dict[str, Any], origin: Origin | None = None) -> dict[str, Any]:
    """Check the whole configuration against the schema; return it unchanged.

    Parameters
    ----------
    config
        ``{section: table}`` as :func:`elltio.capture.config.load_config` merges it.
    origin
        Names the file a key comes from (default: ``"configuration"``).

    Raises
    ------
    ConfigError
        One line per problem: file, key, expected, found.
    """
    name = origin or (lambda _path: "configuration")
    lines: list[str] = []
    try:
        Configuration.model_validate(config)
    except ValidationError as exc:
        lines = [_line(e, name) for e in exc.errors()]
    lines += _order_lines(config, name)
    if lines:
        raise ConfigError(refusal(list(dict.fromkeys(lines)), "problem", "problems"))
    return config
