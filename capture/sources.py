"""One brace per session (spec 1.1): source addresses, the binding, the count per source.

Several XBee nodes can share a PAN. A session records one brace, named by its
source address: the 64-bit address of ``0x90`` and ``0x80`` frames (16 hex
digits), the 16-bit address of ``0x81`` frames (4 hex digits), upper case.
:class:`SourceBook` binds to the address given (``--brace``) or else to the
source of the first valid samples packet, and counts every source's frames
and packets with their first and last PC arrival. Pure: no I/O, no clock.
"""

from __future__ import annotations

import re
from typing import Any

from elltio.capture.errors import BraceConflictError, ConfigError
from elltio.capture.protocol import RxFrame

_HEX = re.compile(r"^[0-9A-F]+$")


def source_address(frame: RxFrame) -> str:
    """The frame's source address as the spec names it (upper-case hex)."""
    if frame.source64 is not None:
        return f"{frame.source64:016X}"
    return f"{frame.source16:04X}"


def parse_address(text: str) -> str:
    """Read a brace address typed by a person (``0013A20040A1B2C3``, ``0x1A2B``, ``00:13:a2:...``).

    Raises
    ------
    ConfigError
        Not 16 hex digits (a 64-bit address) or 4 (a 16-bit one).
    """
    raw = str(text).strip().upper()
    digits = raw[2:] if raw.startswith("0X") else raw
    digits = re.sub(r"[\s:\-]", "", digits)
    if not _HEX.match(digits) or len(digits) not in (4, 16):
        raise ConfigError(
            f"--brace {text!r}: expected the brace's source address, 16 hex digits (64-bit, "
            "e.g. 0013A20040A1B2C3) or 4 (16-bit, 0x81 frames, e.g. 1A2B)"
        )
    return digits


class SourceBook:
    """Which brace the session records, and what every source sent.

    Parameters
    ----------
    bound
        The address given by the user (``--brace``), or None to bind to the
        first valid samples packet's source.
    """

    def __init__(self, bound: str | None = None) -> None:
        self.given = bound is not None
        self.bound = parse_address(bound) if bound is not None else None
        self.sources: dict[str, dict[str, Any]] = {}

    def frame(self, address: str, pc_s: float | None) -> dict[str, Any]:
        """Count one receive frame from ``address``; return that source's counters."""
        entry = self.sources.get(address)
        if entry is None:
            entry = self.sources[address] = {"frames": 0, "packets": 0, "first_pc_s": pc_s, "last_pc_s": pc_s}
        entry["frames"] += 1
        if pc_s is not None:
            if entry["first_pc_s"] is None:
                entry["first_pc_s"] = pc_s
            entry["last_pc_s"] = pc_s
        return entry

    def packet(self, address: str, window_open: bool) -> bool:
        """A valid samples packet from ``address``: True when it belongs to the session.

        Raises
        ------
        BraceConflictError
            A second source during the calibration window with no address given:
            the session cannot know which brace is the patient's.
        """
        self.sources[address]["packets"] += 1
        if self.bound is None:
            self.bound = address
        if address == self.bound:
            return True
        if window_open and not self.given:
            heard = ", ".join(f"{a} ({e['packets']} packets)" for a, e in self.sources.items() if e["packets"])
            raise BraceConflictError(
                f"two or more braces send samples (heard {heard}) during the calibration window; "
                "name the patient's brace with --brace ADDR (no sample was written; raw.bin keeps every byte)"
            )
        return False

    def as_dict(self) -> dict[str, Any]:
        """Per source: frames, samples packets, first and last PC arrival (s), whether bound."""
        return {a: {**e, "bound": a == self.bound} for a, e in self.sources.items()}
