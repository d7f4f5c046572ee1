"""Progress of the long steps on a terminal: what runs now, and for how long.

:class:`Ticker` keeps one line on stderr, redrawn twice a second while a step runs
(``export: closed-loop verification of 1510 s of routine ... 12 s``), and prints each
finished step's note above it. Nothing is drawn when stderr is not a terminal (a pipe,
a log file, the tests' runner), so output meant for programs stays clean.
"""

from __future__ import annotations

import sys
import threading
import time
from types import TracebackType
from typing import Any, TextIO

from elltio.pipeline.cliutil import is_terminal


class Ticker:
    """A status line on stderr while long steps run (a terminal only).

    Use as a context manager; call :meth:`step` when a step starts and :meth:`note`
    for a line to keep. Both may be called from any thread.

    Parameters
    ----------
    label
        The command, shown before each step (``"export"``).
    stream
        Where to draw (stderr by default).
    every_s
        Seconds between redraws.
    """

    def __init__(self, label: str, stream: TextIO | None = None, every_s: float = 0.5) -> None:
        self.label = label
        self.stream: Any = sys.stderr if stream is None else stream
        self.active = is_terminal(self.stream)
        self.every_s = every_s
        self._text: str | None = None  # nothing drawn before the first step (a live view may own the screen)
        self._t_step = self._t0 = time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._width = 0

    def __enter__(self) -> "Ticker":
        if self.active:
            self._thread = threading.Thread(target=self._run, name="elltio-progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            self._clear()

    def step(self, text: str) -> None:
        """A new step starts: ``text`` says what it does."""
        with self._lock:
            self._text, self._t_step = text, time.monotonic()
            self._draw()

    def note(self, text: str) -> None:
        """A line to keep (printed above the status line)."""
        if not self.active:
            return
        with self._lock:
            self._clear()
            self.stream.write(text + "\n")
            self._draw()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            with self._lock:
                self._draw()

    def _draw(self) -> None:
        if not self.active or self._stop.is_set() or self._text is None:
            return
        now = time.monotonic()
        line = f"{self.label}: {self._text} ... {now - self._t_step:.0f} s (total {now - self._t0:.0f} s)"
        self.stream.write("\r" + line.ljust(self._width))
        self.stream.flush()
        self._width = len(line)

    def _clear(self) -> None:
        if self.active and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0
