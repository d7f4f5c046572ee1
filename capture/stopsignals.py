"""Ctrl-C, SIGTERM and SIGHUP (the terminal window closed) end a capture as one: cleanly.

While a capture records, the three signals raise in the main thread (SIGINT as
``KeyboardInterrupt``, the others as :class:`StopSignal`); the capture then closes
its session with every signal ignored (it takes well under a second), and the
previous handlers come back.
"""

from __future__ import annotations

import signal
import threading
from typing import Any


class StopSignal(BaseException):
    """SIGTERM or SIGHUP: close the session as Ctrl-C does."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def raise_stop(signum: int, _frame: Any) -> None:
    """The handler while recording: stop the capture's watcher where it is."""
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise StopSignal(signal.Signals(signum).name)


def set_stop_signals(handler: Any) -> dict[int, Any] | None:
    """Set one handler (or restore a dict of them) for Ctrl-C, SIGTERM, SIGHUP; return the previous ones.

    Only the main thread may set signal handlers; elsewhere nothing changes.
    """
    if handler is None or threading.current_thread() is not threading.main_thread():
        return None
    previous = {}
    for sig in STOP_SIGNALS:
        new = handler[sig] if isinstance(handler, dict) else handler
        previous[sig] = signal.signal(sig, signal.SIG_DFL if new is None else new)
    return previous
