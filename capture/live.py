"""The live view of a capture on a terminal, and the summary at its end.

The capture's watcher calls ``view.update(snap)`` about ten times a second and
``view.close(summary)`` once at the end (``summary``: the text to print). Any
object with these two methods can be a view (the web view is another); the
snapshot is a plain dict:

==================  ==========================================================
``elapsed_s``       PC seconds since the capture started
``samples``         samples received from the bound brace (written or waiting
                    for their calibration)
``frames``          good API frames
``lost_samples``    samples lost on the link; during an outage it also counts
                    what the brace has sent since its last packet, so it grows
                    while the link is out
``bad_frames``      damaged frames dropped
``angles_rad``      (hip, knee, ankle) of the last sample written, rad; None
                    before the first calibration
``last_packet_s``   ``time.monotonic()`` of the last samples packet from the
                    bound brace, or None
``source``          the bound brace's address (upper-case hex), or None
``rssi_dbm``        the last signal strength, negative dBm (``0x80``/``0x81``
                    frames; None for ``0x90``)
``loss_pct_10s``    percent of samples lost over the last 10 s, and over the
``loss_pct_session``  session (floats; None before any packet)
``samples_per_s``   samples received per second of brace clock over the last
                    2 s (steady for a steady brace; 0.0 when no data comes;
                    None before enough packets)
``state``           ``"calibrating"``, ``"recording"``, ``"recalibrating"``
                    (after a brace restart) or ``"no_data"`` (nothing from the
                    brace for 0.3 s)
``epoch``           brace epoch, 0 until the first restart
``still_held_s``,   how long the leg has been held for the still window, and
``still_needed_s``  how long it must be
``other_sources``   other braces heard (kept out of the session)
``meta``            the ``session.json`` fields (internal)
==================  ==========================================================

:class:`LiveView` draws the snapshot with rich in a box of at most 80 columns,
redrawn in place; NO DATA is shown white on red. When standard output is not
a terminal nothing is drawn: only the summary is printed at the end.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any, TextIO

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.text import Text

WIDTH = 80
JOINT_NAMES = ("hip", "knee", "ankle")


def _is_tty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _columns(stream: Any) -> int:
    """The terminal's width, at most :data:`WIDTH` (the view never wraps on an 80-column terminal)."""
    try:
        return max(40, min(WIDTH, os.get_terminal_size(stream.fileno()).columns))
    except (AttributeError, ValueError, OSError):
        return WIDTH


def _clock(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


def _pct(value: float | None) -> str:
    return "--" if value is None else f"{value:.1f} %"


def banner(snap: dict[str, Any]) -> tuple[str, str]:
    """The state line's text and its rich style."""
    state = snap.get("state")
    held = f"{snap.get('still_held_s', 0.0):.1f} of {snap.get('still_needed_s', 0.0):g} s"
    if state == "no_data":
        last = snap.get("last_packet_s")
        since = "" if last is None else f" for {time.monotonic() - last:.1f} s"
        return f" NO DATA: nothing from the brace{since} - check the brace and radio ", "bold white on red"
    if state == "calibrating":
        return f"CALIBRATING: hold the leg still at the reference posture ({held})", "bold black on yellow"
    if state == "recalibrating":
        return (f"BRACE RESTARTED: hold the leg still at the reference posture ({held})",
                "bold black on yellow")
    return f"RECORDING  {_clock(snap.get('elapsed_s', 0.0))}", "bold green"


def lines(snap: dict[str, Any]) -> list[str]:
    """The view's lines below the state line, plain text, each at most 76 characters."""
    angles = snap.get("angles_rad")
    if angles is None or snap.get("state") != "recording":
        ang = "   ".join(f"{j} {'---':>8}" for j in JOINT_NAMES)
    else:
        ang = "   ".join(f"{j} {math.degrees(a):+8.2f}" for j, a in zip(JOINT_NAMES, angles))
    rate = snap.get("samples_per_s")
    rssi = snap.get("rssi_dbm")
    others = snap.get("other_sources") or 0
    return [
        f"{ang}  deg",
        f"{'--' if rate is None else f'{rate:.1f}'} samples/s   loss {_pct(snap.get('loss_pct_10s'))} (10 s), "
        f"{_pct(snap.get('loss_pct_session'))} (session)   RSSI {'--' if rssi is None else f'{rssi} dBm'}",
        f"lost {snap.get('lost_samples', 0)} samples   bad frames {snap.get('bad_frames', 0)}   "
        f"elapsed {_clock(snap.get('elapsed_s', 0.0))}" + (f"   {others} other brace(s) ignored" if others else ""),
    ]


def render(snap: dict[str, Any], width: int = WIDTH) -> Panel:
    """The rich renderable of a snapshot: a box of ``width`` columns (at most :data:`WIDTH`)."""
    text, style = banner(snap)
    body = Group(Text(text, style=style), *(Text(line) for line in lines(snap)))
    title = f"elltio capture - brace {snap.get('source') or '(waiting)'} - epoch {snap.get('epoch', 0)}"
    return Panel(body, title=title, title_align="left", width=min(width, WIDTH), expand=False)


class LiveView:
    """The capture's live view on a terminal (see the module doc).

    Parameters
    ----------
    out
        Where to draw (stdout by default).
    interactive
        Force the live view on or off (default: whether ``out`` is a terminal).
    interval_s
        Shortest time between two redraws.
    """

    def __init__(self, out: TextIO | None = None, interactive: bool | None = None, interval_s: float = 0.1) -> None:
        self.out = out if out is not None else sys.stdout
        self.interactive = _is_tty(self.out) if interactive is None else interactive
        self.interval_s = interval_s
        self._last_draw = 0.0
        self._live: Live | None = None
        self.draws = 0

    def update(self, snap: dict[str, Any]) -> None:
        """Redraw from a snapshot (at most every ``interval_s``)."""
        now = time.monotonic()
        if not self.interactive or now - self._last_draw < self.interval_s:
            return
        self._last_draw = now
        if self._live is None:
            console = Console(file=self.out, force_terminal=True, highlight=False, width=_columns(self.out))
            self._live = Live(console=console, auto_refresh=False, redirect_stdout=False, redirect_stderr=False)
            self._live.start()
        self._live.update(render(snap, self._live.console.width), refresh=True)
        self.draws += 1

    def close(self, summary: str) -> None:
        """End the live view and print the summary."""
        if self._live is not None:
            try:
                self._live.stop()
            finally:
                self._live = None
        self.out.write(summary.rstrip("\n") + "\n")
        self.out.flush()
