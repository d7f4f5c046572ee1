"""Where numba keeps the compiled kernels: one folder per state of the kernels' sources.

numba's ``cache=True`` checks a cached function against its own source file only. A
kernel that calls (or inlines) a kernel of another module keeps its compiled code when
only that other module changed: after an update of a checkout, the old callee would run
on. So the cache lives in a folder named by a digest of every module that defines a
kernel (``@njit``): change any of them and every kernel compiles afresh, once (a minute
on a laptop); otherwise each process loads them in milliseconds.

``NUMBA_CACHE_DIR`` set by the user wins. When the cache folder cannot be made (a
read-only home), numba's default (``__pycache__`` beside the sources) stays.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

#: The stage folders whose modules may define kernels.
KERNEL_ROOTS = ("capture", "fitting", "export")


def kernel_sources(root: Path) -> list[Path]:
    """The modules under ``root``'s stage folders that define a numba kernel, sorted."""
    found = []
    for folder in KERNEL_ROOTS:
        for path in sorted((root / folder).rglob("*.py")):
            try:
                if b"@njit" in path.read_bytes():
                    found.append(path)
            except OSError:
                continue
    return found


def sources_digest(root: Path) -> str:
    """A digest of the kernel modules' names and contents (16 hex digits)."""
    h = hashlib.sha256()
    for path in kernel_sources(root):
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_folder(root: Path) -> Path:
    """``$XDG_CACHE_HOME/elltio/numba-<digest>`` (``~/.cache`` without XDG_CACHE_HOME)."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "elltio" / f"numba-{sources_digest(root)}"


def configure(root: Path | None = None) -> str | None:
    """Point numba's cache at :func:`cache_folder` unless ``NUMBA_CACHE_DIR`` is set.

    Must run before numba is imported (``elltio/__init__`` calls it). Returns the folder
    used, or None when the user's setting or numba's default stays.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    if root is None:  # installed: the stages beside this file; a checkout: beside its folder
        here = Path(__file__).resolve().parent
        root = here if (here / "fitting").is_dir() else here.parent
    try:
        folder = cache_folder(root)
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        if not os.access(folder, os.W_OK):
            return None
    except (OSError, RuntimeError):  # no home, a read-only file system
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    return str(folder)
