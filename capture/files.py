"""How elltio keeps files: private patient data, and bounded documents.

**Private files.** Everything elltio writes is patient data or derived from it
(sessions, calibrations, fits, reports and figures, tables, exported firmware tables):
files are created ``0600`` and the directories elltio creates ``0700``, whatever the
umask, so other local users cannot read them. Directories that already exist (the
parent of ``--out``) are never changed. Sharing is a deliberate act (a copy, ``chmod``).

**Bounded documents.** A JSON document is read only up to :data:`MAX_DOCUMENT_BYTES`
and :data:`MAX_DOCUMENT_DEPTH` levels of nesting; beyond either it is refused with a
one-line message instead of exhausting memory or the interpreter's stack.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from elltio.capture.errors import SessionError

#: Mode of every file elltio writes (owner read/write only).
PRIVATE_FILE_MODE = 0o600
#: Mode of every directory elltio creates (owner only).
PRIVATE_DIR_MODE = 0o700
#: Largest JSON document read (bytes). elltio's own are far smaller: a table document is
#: under 1 MiB (the firmware's 64 KiB of tables, as text), a fit of 1000 sessions ~20 MiB.
MAX_DOCUMENT_BYTES = 64 * 1024 * 1024
#: Deepest nesting of a JSON document read; elltio's own documents nest fewer than 10 levels.
MAX_DOCUMENT_DEPTH = 64


def private_mkdir(path: str | Path) -> Path:
    """Create ``path`` and its missing parents as private directories (``0700``).

    Existing directories are left as they are.
    """
    path = Path(path)
    missing = []
    probe = path
    while not probe.exists():
        missing.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    for directory in reversed(missing):
        try:
            directory.mkdir(mode=PRIVATE_DIR_MODE)
        except FileExistsError:
            continue  # made meanwhile by another writer
        os.chmod(directory, PRIVATE_DIR_MODE)  # mkdir's mode is filtered by the umask
    return path


def open_private(path: str | Path, mode: str = "wb", **kwargs: Any) -> Any:
    """``open()`` a file for writing, created (or kept) private: ``0600``.

    ``mode`` is one of ``"wb"``, ``"ab"``, ``"w"``, ``"a"``; ``kwargs`` go to :func:`os.fdopen`.
    """
    flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if mode.startswith("a") else os.O_TRUNC)
    fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0), PRIVATE_FILE_MODE)
    try:
        os.fchmod(fd, PRIVATE_FILE_MODE)
        return os.fdopen(fd, mode, **kwargs)
    except BaseException:
        os.close(fd)
        raise


def _depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value (iterative: no recursion on hostile input)."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        node, level = stack.pop()
        children = node.values() if isinstance(node, dict) else node
        deepest = max(deepest, level)
        if level > MAX_DOCUMENT_DEPTH:
            break
        stack.extend((c, level + 1) for c in children if isinstance(c, (dict, list)))
    return deepest


def parse_json(data: bytes | str, source: str, what: str = "JSON document") -> Any:
    """Parse a JSON document within the size and depth bounds.

    Raises
    ------
    SessionError
        Not UTF-8, not JSON, larger than :data:`MAX_DOCUMENT_BYTES` or nested deeper than
        :data:`MAX_DOCUMENT_DEPTH` (one line naming ``source``).
    """
    size = len(data.encode("utf-8") if isinstance(data, str) else data)
    if size > MAX_DOCUMENT_BYTES:
        raise SessionError(f"{source}: {size} bytes, larger than any {what} elltio reads "
                           f"(at most {MAX_DOCUMENT_BYTES // 2**20} MiB)")
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        value = json.loads(text)
    except RecursionError:
        value = None
        depth = MAX_DOCUMENT_DEPTH + 1
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SessionError(f"{source}: not valid JSON, expected a {what} ({exc})") from None
    else:
        depth = _depth(value)
    if depth > MAX_DOCUMENT_DEPTH:
        raise SessionError(f"{source}: nested more than {MAX_DOCUMENT_DEPTH} levels deep, expected a {what} "
                           "(elltio's documents nest fewer than 10)")
    return value


def read_json(path: str | Path, what: str = "JSON document") -> Any:
    """Read and parse a JSON file within the bounds (:func:`parse_json`).

    Raises
    ------
    FileNotFoundError
        When the file is missing (callers word their own message).
    SessionError
        For everything :func:`parse_json` refuses, and a file larger than the bound
        (checked before it is read).
    """
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_DOCUMENT_BYTES:
        raise SessionError(f"{path}: {size} bytes, larger than any {what} elltio reads "
                           f"(at most {MAX_DOCUMENT_BYTES // 2**20} MiB)")
    return parse_json(path.read_bytes(), str(path), what)


def read_toml(path: str | Path, what: str = "TOML file") -> dict[str, Any]:
    """Read a TOML file within the size bound, refusing nesting too deep to parse.

    Raises
    ------
    FileNotFoundError
        When the file is missing (callers word their own message).
    SessionError
        Larger than :data:`MAX_DOCUMENT_BYTES`, not UTF-8, not TOML, or nested too deep.
    """
    import tomllib

    path = Path(path)
    size = path.stat().st_size
    if size > MAX_DOCUMENT_BYTES:
        raise SessionError(f"{path}: {size} bytes, larger than any {what} elltio reads "
                           f"(at most {MAX_DOCUMENT_BYTES // 2**20} MiB)")
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except RecursionError:
        raise SessionError(f"{path}: nested too deep for a {what}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SessionError(f"{path}: not valid TOML, expected a {what} ({exc})") from None
