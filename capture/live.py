"""The live view of a capture on a terminal, and the summary at its end.

On a terminal the view redraws one status line about four times a second:
current angles (deg), sample rate, frames per second, lost and bad frames,
elapsed time. When standard output is not a terminal nothing is shown but the
summary at the end.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO


def _is_tty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class LiveView:
    """A status line redrawn at most every ``interval_s`` (terminals only).

    Parameters
    ----------
    out
        Where to draw (stdout by default).
    interactive
        Force the live line on or off (default: whether ``out`` is a terminal).
    """

    def __init__(self, out: TextIO | None = None, interactive: bool | None = None, interval_s: float = 0.25) -> None:
        self.out = out if out is not None else sys.stdout
        self.interactive = _is_tty(self.out) if interactive is None else interactive
        self.interval_s = interval_s
        self._last_draw = 0.0
        self._prev: tuple[float, int, int] | None = None
        self.rates = (0.0, 0.0)
        self.draws = 0

    def update(self, snap: dict[str, Any], now: float | None = None) -> None:
        """Redraw from a snapshot (``elapsed_s``, ``samples``, ``frames``, ``lost_samples``, ``bad_frames``, ``angles_rad``)."""
        now = time.monotonic() if now is None else now
        if now - self._last_draw < self.interval_s:
            return
        if self._prev is not None and now > self._prev[0]:
            dt = now - self._prev[0]
            self.rates = ((snap["samples"] - self._prev[1]) / dt, (snap["frames"] - self._prev[2]) / dt)
        self._prev = (now, snap["samples"], snap["frames"])
        self._last_draw = now
        if self.interactive:
            self.out.write("\r" + self.line(snap) + "\x1b[K")
            self.out.flush()
            self.draws += 1

    def line(self, snap: dict[str, Any]) -> str:
        """The status line's text."""
        angles = snap.get("angles_rad")
        if angles is None:
            ang = "calibrating (hold the leg still)"
        else:
            ang = "  ".join(f"{j} {math.degrees(a):+7.2f}" for j, a in zip(("hip", "knee", "ankle"), angles)) + " deg"
        return (
            f"{snap['elapsed_s']:7.1f} s  {ang}  |  {self.rates[0]:6.1f} samples/s  "
            f"{self.rates[1]:6.1f} frames/s  lost {snap['lost_samples']}  bad {snap['bad_frames']}"
        )

    def close(self, summary: str) -> None:
        """End the live line and print the summary."""
        if self.interactive and self.draws:
            self.out.write("\n")
        self.out.write(summary.rstrip("\n") + "\n")
        self.out.flush()
