"""The brace radio protocol, version 1: XBee API frames and the samples payload.

The one module the rest of the code imports. Here: the frame types, escaping
and the frame encoders (API mode 1 and 2, receive frames ``0x90``/``0x80``/
``0x81``). The resynchronising decoder :class:`FrameDecoder` lives in
:mod:`elltio.capture.frames`, the RF payload version 1 (samples packets) in
:mod:`elltio.capture.payload`; both are re-exported here. Everything is pure: bytes
in, frames out, no I/O.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

from elltio.capture.errors import ProtocolError
from elltio.capture.payload import (
    FLAG_OVERFLOW,
    MAX_SAMPLES,
    PAYLOAD_HEADER_SIZE,
    PayloadError,
    SamplesPacket,
    decode_samples_payload,
    encode_samples_payload,
)

START = 0x7E
ESCAPE = 0x7D
XON = 0x11
XOFF = 0x13
#: The frame types that carry an RF payload from the brace.
RX_TYPES = (0x90, 0x80, 0x81)
#: Byte values sent escaped in API mode 2.
ESCAPED_BYTES = frozenset((START, ESCAPE, XON, XOFF))
_ESCAPED_SECOND = frozenset(b ^ 0x20 for b in ESCAPED_BYTES)
#: Why the decoder dropped bytes; ``unfinished`` (a frame cut by the end of the stream) is no damage.
BAD_REASONS = ("checksum", "escape", "truncated", "too_long", "junk", "short", "unfinished")

_RX90 = struct.Struct(">QHB")
_RX80 = struct.Struct(">QBB")
_RX81 = struct.Struct(">HBB")
#: API frame types a radio sends to the PC (a false frame in mode 1 hides one of these).
_KNOWN_TYPES = frozenset((0x80, 0x81, 0x82, 0x83, 0x88, 0x89, 0x8A, 0x8B, 0x8D, 0x8E, 0x8F,
                          0x90, 0x91, 0x92, 0x94, 0x95, 0x97, 0xA0, 0xA1, 0xA2, 0xA3, 0xA4, 0xA5))


@dataclass(frozen=True, slots=True)
class RxFrame:
    """A receive frame (``0x90``, ``0x80`` or ``0x81``) with a valid checksum.

    ``rssi_dbm`` is the radio's RSSI byte, in -dBm (40 means -40 dBm); it is
    ``None`` for ``0x90``. ``source64`` is ``None`` for ``0x81``, ``source16``
    for ``0x80``.
    """

    frame_type: int
    source64: int | None
    source16: int | None
    rssi_dbm: int | None
    options: int
    payload: bytes


@dataclass(frozen=True, slots=True)
class OtherFrame:
    """Any other frame with a valid checksum; ``data`` is the frame data after the type byte."""

    frame_type: int
    data: bytes


@dataclass(frozen=True, slots=True)
class BadFrame:
    """Bytes dropped by the decoder: ``reason`` is one of :data:`BAD_REASONS`, ``nbytes`` raw bytes."""

    reason: str
    nbytes: int


@dataclass
class DecoderStats:
    """What a :class:`FrameDecoder` has seen so far."""

    frames_ok: int = 0
    rx_frames: int = 0
    other_frames: dict[int, int] = field(default_factory=dict)
    bad_checksum: int = 0
    bad_escape: int = 0
    truncated: int = 0
    too_long: int = 0
    short: int = 0
    junk_bytes: int = 0
    bytes_in: int = 0
    unfinished: int = 0

    @property
    def bad_frames(self) -> int:
        """Frames dropped as damaged (junk bytes and a frame cut by the end of the stream excluded)."""
        return self.bad_checksum + self.bad_escape + self.truncated + self.too_long + self.short

    def as_dict(self) -> dict[str, object]:
        """Plain JSON-ready dictionary (frame types as ``"0x88"`` strings)."""
        return {
            "frames_ok": self.frames_ok,
            "rx_frames": self.rx_frames,
            "other_frames": {f"0x{k:02X}": v for k, v in sorted(self.other_frames.items())},
            "bad_checksum": self.bad_checksum,
            "bad_escape": self.bad_escape,
            "truncated": self.truncated,
            "too_long": self.too_long,
            "short": self.short,
            "junk_bytes": self.junk_bytes,
            "bytes_in": self.bytes_in,
            "unfinished": self.unfinished,
        }


# --------------------------------------------------------------------------- escaping


def escape(data: bytes) -> bytes:
    """Escape bytes for API mode 2 (``0x7E 0x7D 0x11 0x13`` -> ``0x7D``, byte XOR ``0x20``)."""
    data = bytes(data)
    # 0x7D first: the later replacements insert 0x7D and must not be escaped again.
    return (
        data.replace(b"\x7d", b"\x7d\x5d")
        .replace(b"\x7e", b"\x7d\x5e")
        .replace(b"\x11", b"\x7d\x31")
        .replace(b"\x13", b"\x7d\x33")
    )


def unescape(data: bytes) -> bytes:
    """Undo :func:`escape`.

    Raises
    ------
    ProtocolError
        When an escape byte ends the data or is followed by a byte that is
        not an escaped one.
    """
    data = bytes(data)
    out = bytearray()
    pos = 0
    while True:
        k = data.find(b"\x7d", pos)
        if k < 0:
            out += data[pos:]
            return bytes(out)
        out += data[pos:k]
        if k + 1 >= len(data):
            raise ProtocolError(f"escape byte 0x7D at the end of the data (offset {k})")
        nxt = data[k + 1]
        if nxt not in _ESCAPED_SECOND:
            raise ProtocolError(
                f"escape byte 0x7D at offset {k} followed by 0x{nxt:02X}; "
                "expected one of 0x5E, 0x5D, 0x31, 0x33"
            )
        out.append(nxt ^ 0x20)
        pos = k + 2


# --------------------------------------------------------------------------- encoding


def checksum(frame_data: bytes) -> int:
    """The API frame checksum: ``0xFF - (sum of frame-data bytes & 0xFF)``."""
    return 0xFF - (sum(frame_data) & 0xFF)


def _check_api_mode(api_mode: int) -> None:
    if api_mode not in (1, 2):
        raise ProtocolError(f"api_mode must be 1 or 2, got {api_mode!r}")


def encode_frame(frame_data: bytes, api_mode: int = 2) -> bytes:
    """Wrap frame data (starting with the frame type byte) into an API frame.

    Parameters
    ----------
    frame_data
        The unescaped frame data, 1 to 65535 bytes.
    api_mode
        1 (unescaped) or 2 (escaped after the start delimiter).
    """
    _check_api_mode(api_mode)
    frame_data = bytes(frame_data)
    if not 1 <= len(frame_data) <= 0xFFFF:
        raise ProtocolError(f"frame data must be 1 to 65535 bytes, got {len(frame_data)}")
    body = len(frame_data).to_bytes(2, "big") + frame_data + bytes((checksum(frame_data),))
    return b"\x7e" + (escape(body) if api_mode == 2 else body)


def _check_range(name: str, value: int, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ProtocolError(f"{name} must be an integer in {low}..{high}, got {value!r}")
    return value


def encode_rx_frame(
    payload: bytes,
    frame_type: int = 0x90,
    source64: int = 0x0013A20040A1B2C3,
    source16: int = 0xFFFE,
    options: int = 0x01,
    rssi_dbm: int = 40,
    api_mode: int = 2,
) -> bytes:
    """Build the receive frame a coordinator hands to the PC for an RF payload.

    ``rssi_dbm`` is the signal strength in -dBm (40 or -40 both mean -40 dBm);
    it is only sent in ``0x80``/``0x81`` frames.
    """
    _check_range("options", options, 0, 255)
    rssi = _check_range("rssi_dbm", abs(rssi_dbm), 0, 255)
    if frame_type == 0x90:
        head = bytes((0x90,)) + _RX90.pack(
            _check_range("source64", source64, 0, 2**64 - 1),
            _check_range("source16", source16, 0, 0xFFFF),
            options,
        )
    elif frame_type == 0x80:
        head = bytes((0x80,)) + _RX80.pack(
            _check_range("source64", source64, 0, 2**64 - 1), rssi, options
        )
    elif frame_type == 0x81:
        head = bytes((0x81,)) + _RX81.pack(
            _check_range("source16", source16, 0, 0xFFFF), rssi, options
        )
    else:
        raise ProtocolError(f"frame_type must be one of 0x90, 0x80, 0x81, got {frame_type!r}")
    return encode_frame(head + bytes(payload), api_mode)


def __getattr__(name: str) -> Any:
    # FrameDecoder is defined in elltio.capture.frames, which imports this module's types.
    if name == "FrameDecoder":
        from elltio.capture.frames import FrameDecoder

        return FrameDecoder
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BAD_REASONS",
    "ESCAPED_BYTES",
    "FLAG_OVERFLOW",
    "MAX_SAMPLES",
    "PAYLOAD_HEADER_SIZE",
    "RX_TYPES",
    "BadFrame",
    "DecoderStats",
    "FrameDecoder",
    "OtherFrame",
    "PayloadError",
    "RxFrame",
    "SamplesPacket",
    "checksum",
    "decode_samples_payload",
    "encode_frame",
    "encode_rx_frame",
    "encode_samples_payload",
    "escape",
    "unescape",
]
