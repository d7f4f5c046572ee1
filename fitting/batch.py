"""Fit many sessions: directories, globs, parallel processes, a progress bar, failures listed.

Inputs are expanded into sessions: a session directory (``session.json``
inside), a bare CSV, a directory of those (searched recursively; the
``samples.csv`` of a session directory belongs to its session), or a glob.
Sessions are fitted in worker processes (``ProcessPoolExecutor``, chunked);
a session that fails is listed with its reason and the batch goes on.
"""

from __future__ import annotations

import glob
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, TextIO

from elltio.capture.errors import CaptureError
from elltio.capture.session import read_recording
from elltio.fitting.errors import FittingError, NotFittable
from elltio.fitting.model import Form
from elltio.fitting.session_fit import fit_recording

_GLOB_CHARS = set("*?[")
#: Files inside a folder that are sessions: samples CSVs and OpenSim motion files.
SAMPLE_SUFFIXES = (".csv", ".mot", ".sto")


@dataclass
class Failure:
    """A session that could not be fitted.

    ``kind`` is ``"bad_input"`` (the input is malformed or unreadable), ``"not_fittable"``
    (a well-formed recording the paper's model cannot be fitted to, e.g. one stride) or
    ``"internal"`` (a bug met while fitting it: exit 70).
    """

    source: str
    error: str
    kind: str = "bad_input"

    @property
    def internal(self) -> bool:
        """A bug (an error that is not one of the stages' own), not bad input."""
        return self.kind == "internal"

    def to_dict(self) -> dict[str, str]:
        """``{"source": ..., "error": ..., "kind": ...}``."""
        return {"source": self.source, "error": self.error, "kind": self.kind}


@dataclass
class BatchResult:
    """The sessions fitted (JSON-ready dicts, see :meth:`SessionFit.to_dict`) and the failures."""

    sessions: list[dict[str, Any]] = field(default_factory=list)
    failures: list[Failure] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when no session failed."""
        return not self.failures

    def to_dict(self) -> dict[str, Any]:
        """``{"sessions": [...], "failures": [{"source", "error"}]}``."""
        return {"sessions": list(self.sessions), "failures": [f.to_dict() for f in self.failures]}


def _sessions_under(folder: Path) -> list[Path]:
    if (folder / "session.json").is_file():
        return [folder]
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        if "session.json" in files:
            found.append(here)
            dirs[:] = []  # a session's own files are not sessions
            continue
        dirs.sort()
        found += [here / f for f in sorted(files) if f.lower().endswith(SAMPLE_SUFFIXES)]
    return found


def expand_paths(paths: Iterable[str | Path]) -> tuple[list[str], list[Failure]]:
    """Turn paths, directories and globs into session paths (sorted, no duplicates).

    Returns
    -------
    sessions, failures
        Session directories / CSV files found, and inputs that name nothing.
    """
    out: list[str] = []
    failures: list[Failure] = []
    for raw in paths:
        text = str(raw)
        candidates = [Path(text)]
        if not Path(text).exists() and _GLOB_CHARS & set(text):
            candidates = [Path(p) for p in sorted(glob.glob(text, recursive=True))]
            if not candidates:
                failures.append(Failure(text, f"{text}: the pattern matches no file or directory"))
                continue
        for path in candidates:
            if path.is_dir():
                inner = _sessions_under(path)
                if not inner:
                    failures.append(Failure(str(path), f"{path}: no session directory or CSV file inside"))
                out += [str(p) for p in inner]
            else:
                out.append(str(path))  # a missing file fails when read, with its own message
    seen: set[str] = set()
    unique = [p for p in out if not (p in seen or seen.add(p))]
    return unique, failures


def fit_path(path: str, joints: list[str] | None = None, form: Form = "intended",
             side: str = "r") -> dict[str, Any]:
    """Read and fit one session; the JSON-ready result (raises on bad input)."""
    return fit_recording(read_recording(path, side=side), joints=joints, form=form).to_dict()


def is_input_error(exc: BaseException) -> bool:
    """Bad input, not a bug: the stages' own errors, or the file system refusing a path."""
    if isinstance(exc, (CaptureError, FittingError)):
        return True
    return isinstance(exc, OSError) and exc.filename is not None


def _fit_chunk(paths: list[str], joints: list[str] | None, form: Form,
               side: str = "r") -> list[tuple[str, Any, Failure | None]]:
    out: list[tuple[str, Any, Failure | None]] = []
    for path in paths:
        try:
            out.append((path, fit_path(path, joints, form, side), None))
        except NotFittable as exc:
            out.append((path, None, Failure(path, str(exc), "not_fittable")))
        except Exception as exc:  # a bug must not stop the batch either; say what it was
            if is_input_error(exc):
                message = str(exc) or type(exc).__name__
                if isinstance(exc, OSError) and not isinstance(exc, CaptureError):
                    message = f"{exc.filename}: {exc.strerror or exc}"
                out.append((path, None, Failure(path, message)))
            else:
                out.append((path, None, Failure(path, f"{path}: internal error {type(exc).__name__}: {exc}", "internal")))
    return out


class Progress:
    """A tiny text progress bar on a terminal stream (nothing when disabled)."""

    def __init__(self, total: int, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and total > 0
        self.t0 = time.monotonic()

    def update(self, n: int, failed: int = 0) -> None:
        """Count ``n`` more sessions (``failed`` of them failed) and redraw."""
        self.done += n
        self.failed += failed
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / self.total)
        rate = self.done / max(time.monotonic() - self.t0, 1e-9)
        bar = "#" * filled + "." * (width - filled)
        fail = f", {self.failed} failed" if self.failed else ""
        self.stream.write(f"\rfit [{bar}] {self.done}/{self.total} ({rate:.1f}/s{fail})")
        if self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


_BLAS_SETTERS = ("openblas_set_num_threads", "scipy_openblas_set_num_threads",
                 "scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_")


def _blas_libraries() -> list[tuple[Any, Any]]:
    """(setter, getter) of each OpenBLAS library loaded in this process (Linux; else none)."""
    import ctypes

    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            paths = {line.split()[-1] for line in fh if "blas" in line.lower() and "/" in line}
    except OSError:
        return []
    found = []
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            setter = getattr(lib, name, None)
            getter = getattr(lib, name.replace("_set_", "_get_"), None)
            if setter is not None and getter is not None:
                found.append((setter, getter))
                break
    return found


def limit_blas_threads(n: int = 1) -> list[int]:
    """Limit the OpenBLAS libraries this process has loaded to ``n`` threads.

    Each fit is a series of small solves: with one BLAS thread per core in
    every process they wait on each other (two workers on two cores ran slower
    than one: 21 s against 4.6 s for 8 sessions once limited). Linux only (the
    libraries are found in ``/proc/self/maps``); elsewhere nothing changes.

    Returns
    -------
    list of int
        The previous thread count of each library (for :func:`restore_blas_threads`).
    """
    libs = _blas_libraries()
    before = [int(getter()) for _, getter in libs]
    for setter, _ in libs:
        setter(int(n))
    return before


def restore_blas_threads(before: list[int]) -> None:
    """Undo :func:`limit_blas_threads`."""
    for (setter, _), n in zip(_blas_libraries(), before):
        setter(int(n))


def _worker_init() -> None:
    import numpy  # noqa: F401  (load the BLAS libraries, then limit them)
    import scipy.linalg  # noqa: F401

    limit_blas_threads(1)


def _chunks(items: list[str], size: int) -> list[list[str]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def fit_many(
    paths: list[str | Path],
    *,
    joints: list[str] | None = None,
    form: Form = "intended",
    workers: int | None = None,
    progress: bool | None = None,
    side: str = "r",
) -> BatchResult:
    """Fit every session the paths name, in parallel; failures are listed, not raised.

    Parameters
    ----------
    paths
        Session directories, CSV files, directories of them (recursive) or globs.
    joints, form
        As :func:`elltio.fitting.session_fit.fit_recording`.
    workers
        Worker processes (default: the CPU count, at most one per session);
        1 fits in this process.
    progress
        Draw a progress bar on stderr; default: only when stderr is a terminal.
    side
        The leg an OpenSim motion file's coordinates are read for (``"r"``, ``"l"``).

    Returns
    -------
    BatchResult
        Sessions in input order, and the failures (path and reason).
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]  # one path, not its characters
    sessions, failures = expand_paths(paths)
    result = BatchResult(failures=list(failures))
    if progress is None:
        progress = _is_tty(sys.stderr)
    bar = Progress(len(sessions), enabled=bool(progress))
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(sessions)))
    done: dict[str, tuple[Any, Failure | None]] = {}
    if n_workers == 1 or len(sessions) <= 1:
        before = limit_blas_threads(1)
        try:
            for path in sessions:
                ((_, value, error),) = _fit_chunk([path], joints, form, side)
                done[path] = (value, error)
                bar.update(1, error is not None)
        finally:
            restore_blas_threads(before)
    else:
        size = max(1, min(8, len(sessions) // (4 * n_workers)))
        with ProcessPoolExecutor(max_workers=n_workers, initializer=_worker_init) as pool:
            futures = {pool.submit(_fit_chunk, chunk, joints, form, side): chunk
                       for chunk in _chunks(sessions, size)}
            for future in as_completed(futures):
                try:
                    items = future.result()
                except Exception as exc:  # a worker died (out of memory, killed): those sessions fail
                    items = [(p, None, Failure(p, f"{p}: worker process failed: {type(exc).__name__}: {exc}", "internal"))
                             for p in futures[future]]
                for path, value, error in items:
                    done[path] = (value, error)
                bar.update(len(items), sum(e is not None for _, _, e in items))
    for path in sessions:
        value, error = done[path]
        if error is None:
            result.sessions.append(value)
        else:
            result.failures.append(error)
    return result
