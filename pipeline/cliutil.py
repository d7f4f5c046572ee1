"""Shared helpers of the command modules: error mapping, a closed stdout, terminal detection.

Exit status of every command (:func:`handle_errors`):

- 0: done;
- 1: a check failed (:class:`~elltio.pipeline.errors.CheckFailed`: a verification FAIL,
  a safety-gate refusal);
- 2: bad input or usage: the packages' own errors (``CaptureError``, ``FittingError``,
  ``ExportError``, ``PipelineError`` and their subclasses), a file-system error on the
  user's path (permission denied, a read-only or full disk, a directory given as a file,
  a symlink loop...), typer's usage errors;
- 3: the serial device or radio link (:class:`~elltio.capture.errors.LinkError`);
- 70: anything else, a bug (a ``ValueError`` from numpy, a numba error, a ``KeyError``...).

A closed stdout (``elltio fit --json | head -1``) is not an error: what is left to print
is dropped and the command ends with the status it would have had.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import os
import sys
from typing import Any, Callable, Iterator, TypeVar

import typer
from typer.exceptions import TyperException

# The error modules are a few lines each, without imports: loading them costs nothing
# at start-up (elltio.export's __init__ loads its stage only on first use).
from elltio.capture.errors import CaptureError, LinkError
from elltio.export.errors import CheckFailure, ExportError
from elltio.fitting.errors import FittingError, NotFittable
from elltio.pipeline.errors import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_DEVICE, EXIT_INTERNAL, CheckFailed, PipelineError

F = TypeVar("F", bound=Callable[..., Any])
STATE = {"debug": False}

#: The packages' own error families: bad input (after CheckFailed and LinkError are sorted out).
BAD_INPUT = (CaptureError, FittingError, ExportError, PipelineError)
#: errno values of an OSError that is about the user's file or folder, not a bug.
FILE_SYSTEM_ERRNOS = frozenset({
    errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EISDIR,
    errno.ENOTDIR, errno.ELOOP, errno.ENAMETOOLONG, errno.EEXIST, errno.ENOTEMPTY, errno.EFBIG,
    errno.EXDEV, errno.EBUSY, errno.ETXTBSY, errno.EMLINK,
})


def fail(message: str, code: int) -> typer.Exit:
    """Print one clear error line on stderr and return the Exit to raise."""
    kind = "check failed" if code == EXIT_CHECK_FAILED else "error"
    typer.echo(f"elltio: {kind}: {message}", err=True)
    return typer.Exit(code)


def file_system_message(exc: OSError) -> str | None:
    """``"<path>: <reason>"`` for an OSError about a file or folder, else None."""
    if exc.errno not in FILE_SYSTEM_ERRNOS:
        return None
    reason = exc.strerror or os.strerror(exc.errno)
    if exc.filename is None:
        return reason
    where = os.fsdecode(exc.filename)
    if exc.filename2 is not None:
        where += f" -> {os.fsdecode(exc.filename2)}"
    return f"{where}: {reason}"


def exit_status(exc: BaseException) -> tuple[int, str]:
    """The exit status and the one line for an exception raised by a command."""
    # the export stage's refusals, and a well-formed recording the model cannot be fitted to
    # (fewer than two cycles, no repetition), are failed checks too
    if isinstance(exc, (CheckFailed, CheckFailure, NotFittable)):
        return EXIT_CHECK_FAILED, str(exc) or "a check failed"
    if isinstance(exc, LinkError):
        return EXIT_DEVICE, str(exc) or type(exc).__name__
    if isinstance(exc, BAD_INPUT):
        return EXIT_BAD_INPUT, str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and not isinstance(exc, BrokenPipeError):
        message = file_system_message(exc)
        if message is not None:
            return EXIT_BAD_INPUT, message
    return EXIT_INTERNAL, (f"internal error ({type(exc).__name__}: {exc}); this is a bug, "
                           "rerun with --debug for the traceback")


class _QuietStdout:
    """sys.stdout as it was, except that a closed pipe silences it instead of raising."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.closed_pipe = False

    def _guard(self, call: Callable[[], Any]) -> Any:
        if self.closed_pipe:
            return None
        try:
            return call()
        except BrokenPipeError:
            self.closed_pipe = True
            _silence(self._stream)
            return None

    def write(self, text: str) -> int:
        """Write, or drop the text once the reader has gone."""
        self._guard(lambda: self._stream.write(text))
        return len(text)

    def flush(self) -> None:
        """Flush, or do nothing once the reader has gone."""
        self._guard(self._stream.flush)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _silence(stream: Any) -> None:
    """Point the stream's file descriptor at /dev/null, so that nothing left (the
    interpreter's last flush included) meets the closed pipe again."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, fd)
    finally:
        os.close(null)


@contextlib.contextmanager
def quiet_closed_stdout() -> Iterator[_QuietStdout]:
    """Within the block, a reader that closes stdout (``| head -1``) ends the output quietly."""
    original = sys.stdout
    guard = _QuietStdout(original)
    sys.stdout = guard  # type: ignore[assignment]
    try:
        yield guard
    finally:
        if sys.stdout is guard:
            sys.stdout = original


def handle_errors(func: F) -> F:
    """Turn the packages' errors into one line on stderr and the documented exit status.

    See the module's table: CheckFailed 1; the packages' own errors and file-system
    errors on the user's paths 2; LinkError 3; anything else is a bug: one line saying
    so, exit status 70 (never 1 or 2). With ``elltio --debug`` the traceback is shown
    instead. A closed stdout ends the output quietly (the exit status is unchanged).
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with quiet_closed_stdout():
            try:
                return func(*args, **kwargs)
            except (typer.Exit, typer.Abort, TyperException, KeyboardInterrupt, SystemExit):
                raise  # usage errors are typer's to report (exit status 2)
            except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
                if STATE["debug"]:
                    raise
                code, message = exit_status(exc)
                raise fail(message, code) from None

    return wrapper  # type: ignore[return-value]


def is_terminal(stream: Any = None) -> bool:
    """Whether a stream (stdout by default) is an interactive terminal."""
    stream = sys.stdout if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


#: The help of ``--side`` wherever a session is read.
SIDE_HELP = "Leg of an OpenSim .mot/.sto to read: r or l."


def check_side(side: str) -> str:
    """``--side`` as given, when it is ``r`` or ``l``; else a PipelineError (exit 2)."""
    if side not in ("r", "l"):
        raise PipelineError(f"--side: expected 'r' or 'l', got {side!r}")
    return side


def json_safe(value: Any) -> Any:
    """A JSON-safe copy of nested dicts, lists and floats: NaN and inf become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value
