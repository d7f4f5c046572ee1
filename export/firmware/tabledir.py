"""An exported table directory on disk: its files, written all at once or not at all.

The files are written into a temporary sibling directory, synced, then renamed into
place, so a reader (or a flashing tool) never sees half an export. Every file is private
(``0600``): the tables are a patient's exercise.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from pathlib import Path

from elltio.capture.errors import WriteError
from elltio.capture.files import open_private, private_mkdir
from elltio.export.errors import InputError
from elltio.export.firmware.cgen import C_FILES

#: The files of an exported directory, in the order they are written.
FILES = (*C_FILES, "trajectory.bin", "trajectory.json")


def _write_file(path: Path, data: bytes) -> None:
    with open_private(path, "wb") as fh:  # 0600: the tables are a patient's exercise
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # not every file system syncs directories
    finally:
        os.close(fd)


def check_out_dir(out_dir: str | Path) -> Path:
    """Check ``--out`` before any work: a new or table-only directory in a writable place.

    Returns the parent directory. Raises :class:`InputError` (exit status 2) otherwise.
    """
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    existing = next((p for p in (parent, *parent.parents) if p.exists()), None)
    if existing is None or not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{out_dir}: --out is not in a writable directory ({existing} cannot be written)")
    if out_dir.exists():
        if not out_dir.is_dir():
            raise InputError(f"{out_dir}: --out must be a directory, it is a file")
        extra = sorted(set(os.listdir(out_dir)) - set(FILES))
        if extra:
            raise InputError(f"{out_dir}: exists and holds other files {extra}; refusing to replace it")
    return parent


def retire_tables(out_dir: str | Path) -> bool:
    """Remove an earlier export from ``out_dir`` (a directory holding only table files).

    Called when the gate refuses the export meant to replace it: the old tables are not
    the new fit's and would still pass ``elltio verify``. Anything else is left alone.
    Returns True when tables were removed.
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir() or out_dir.is_symlink():
        return False
    names = set(os.listdir(out_dir))
    if not names or not names <= set(FILES):
        return False
    old = out_dir.parent / f".{out_dir.name}.{uuid.uuid4().hex}.old"
    os.rename(out_dir, old)  # gone at once; the files are deleted after
    shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(out_dir.parent)
    return True


def write_table_dir(out_dir: str | Path, files: dict[str, bytes]) -> Path:
    """Write all files into a temporary sibling directory, then rename it to ``out_dir``.

    An existing ``out_dir`` holding only table files is replaced; one holding anything
    else is refused (nothing of the user's is deleted). On any error nothing is left.
    """
    out_dir = Path(out_dir)
    parent = check_out_dir(out_dir)
    try:
        private_mkdir(parent)
    except OSError as exc:
        raise WriteError(f"{out_dir}: --out cannot be created ({exc.strerror}: {exc.filename})") from None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise WriteError(f"{out_dir}: --out cannot be written ({exc.strerror or exc})") from exc
    try:
        for name in FILES:
            _write_file(tmp / name, files[name])
        if out_dir.exists():
            old = parent / f".{out_dir.name}.{uuid.uuid4().hex}.old"
            os.rename(out_dir, old)
            try:
                os.rename(tmp, out_dir)
            except BaseException:
                os.rename(old, out_dir)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out_dir)
        _fsync_dir(parent)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError):  # read-only, full disk...: name the user's folder, not the temporary one
            raise WriteError(f"{out_dir}: --out cannot be written ({exc.strerror or exc})") from exc
        raise
    return out_dir
