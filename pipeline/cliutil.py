"""Shared helpers of the command modules: error mapping and terminal detection."""

from __future__ import annotations

import functools
import math
import sys
from typing import Any, Callable, TypeVar

import typer
from typer.exceptions import TyperException

from elltio.pipeline.errors import EXIT_BAD_INPUT, EXIT_DEVICE, EXIT_INTERNAL

F = TypeVar("F", bound=Callable[..., Any])
STATE = {"debug": False}


def fail(message: str, code: int) -> typer.Exit:
    """Print one clear error line on stderr and return the Exit to raise."""
    typer.echo(f"elltio: error: {message}", err=True)
    return typer.Exit(code)


def handle_errors(func: F) -> F:
    """Turn the packages' errors into one line on stderr and the documented exit status.

    ValueError family (bad input, usage): 2. OSError family (device, link): 3.
    Anything else is a bug: one line saying so, exit status 70 (never 1, which means
    a check failed). With ``elltio --debug`` the traceback is shown instead.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (typer.Exit, typer.Abort, TyperException):
            raise  # usage errors are typer's to report (exit status 2)
        except (ValueError, OSError) as exc:
            if STATE["debug"]:
                raise
            code = EXIT_DEVICE if isinstance(exc, OSError) else EXIT_BAD_INPUT
            raise fail(str(exc) or type(exc).__name__, code) from None
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
            if STATE["debug"]:
                raise
            raise fail(f"internal error ({type(exc).__name__}: {exc}); this is a bug, "
                       "rerun with --debug for the traceback", EXIT_INTERNAL) from None

    return wrapper  # type: ignore[return-value]


def is_terminal(stream: Any = None) -> bool:
    """Whether a stream (stdout by default) is an interactive terminal."""
    stream = sys.stdout if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def json_safe(value: Any) -> Any:
    """A JSON-safe copy of nested dicts, lists and floats: NaN and inf become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value
