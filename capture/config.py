"""Configuration: defaults in ``data/*.toml``, overridden by one clinic TOML file.

The clinic file has one table per section (``[brace]``, ``[exoskeleton]``,
``[limits]``, ``[controller]``, ``[verification]``); each default section
lives in ``data/<section>.toml``. Values a person types are in degrees and
say so in their key (``max_deg``); :func:`comfort_limits` converts to radians.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

from elltio.capture.config_check import Origin, validate_config
from elltio.capture.errors import ConfigError, SessionError
from elltio.capture.files import read_toml

#: Folder of the default configuration and example sessions.
DATA_DIR = Path(__file__).resolve().parent.parent / "data"
SECTIONS = ("brace", "exoskeleton", "limits", "controller", "verification")
JOINTS = ("hip", "knee", "ankle")


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return read_toml(path, "configuration file")  # bounded in size and depth
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: configuration file not found") from exc
    except IsADirectoryError as exc:
        raise ConfigError(f"{path}: a directory, expected a configuration file (TOML)") from exc
    except SessionError as exc:
        raise ConfigError(str(exc)) from None


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _has(table: Any, path: tuple[str, ...]) -> bool:
    for key in path:
        if not isinstance(table, dict) or key not in table:
            return False
        table = table[key]
    return True


def origin_of(clinic_file: str | Path | None, over: dict[str, Any] | None = None) -> Origin:
    """``origin(path) -> file``: the clinic file when it sets the key, else ``data/<section>.toml``.

    Parameters
    ----------
    clinic_file
        The clinic file (``None``: the defaults only).
    over
        Its content, when already read.
    """
    if clinic_file is not None and over is None:
        over = _read_toml(Path(clinic_file))

    def origin(path: tuple[str, ...]) -> str:
        if clinic_file is not None and path and _has(over, path):
            return str(clinic_file)
        return str(DATA_DIR / f"{path[0]}.toml") if path and path[0] in SECTIONS else str(clinic_file or DATA_DIR)

    return origin


def load_config(clinic_file: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """Return the configuration in force, section by section, checked against the schema.

    Parameters
    ----------
    clinic_file
        Optional clinic TOML file whose sections override the defaults.

    Returns
    -------
    dict
        ``{section: table}`` for every section in :data:`SECTIONS`.

    Raises
    ------
    ConfigError
        When a file is missing or is not TOML, or the merged configuration breaks the
        schema (:mod:`elltio.capture.config_check`: an unknown section or key, a value
        of the wrong type, not finite or out of its physical range), one line per problem.
    """
    config: dict[str, dict[str, Any]] = {}
    for section in SECTIONS:
        path = DATA_DIR / f"{section}.toml"
        config[section] = _read_toml(path) if path.exists() else {}
    over: dict[str, Any] | None = None
    if clinic_file is not None:
        path = Path(clinic_file)
        over = _read_toml(path)
        unknown = sorted(set(over) - set(SECTIONS))
        if unknown:
            raise ConfigError(
                f"{path}: unknown section(s) {unknown}; expected some of {list(SECTIONS)}"
            )
        for section, table in over.items():
            if not isinstance(table, dict):
                raise ConfigError(f"{path}: [{section}] must be a table, got {table!r}")
            config[section] = _merge(config[section], table)
    return validate_config(config, origin_of(clinic_file, over))


def comfort_limits(
    limits: dict[str, Any] | None = None,
) -> dict[str, tuple[float, float] | None]:
    """Comfort range of each joint in radians, ``None`` where the joint has none.

    Parameters
    ----------
    limits
        The ``limits`` section (default: the one in force without a clinic file).

    Raises
    ------
    ConfigError
        When a range is malformed (min not below max, missing key, not a number).
    """
    if limits is None:
        limits = load_config()["limits"]
    comfort = limits.get("comfort", {})
    out: dict[str, tuple[float, float] | None] = {}
    for joint in JOINTS:
        table = comfort.get(joint)
        if table is None:
            out[joint] = None
            continue
        try:
            lo, hi = float(table["min_deg"]), float(table["max_deg"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                f"limits: [comfort.{joint}] needs numbers min_deg and max_deg, got {table!r}"
            ) from exc
        if not lo < hi:
            raise ConfigError(
                f"limits: [comfort.{joint}] min_deg ({lo}) must be below max_deg ({hi})"
            )
        out[joint] = (math.radians(lo), math.radians(hi))
    return out
