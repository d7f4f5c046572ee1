"""RF payload version 1 of the brace protocol: the samples packet (little-endian).

Layout (offset: size field): 0: 1 magic 0xA5; 1: 1 version 1; 2: 1 type 1
(samples); 3: 2 seq (uint16); 5: 4 t0_us (uint32); 9: 2 period_us (uint16);
11: 1 flags; 12: 1 n (1..5); 13: 12 n, n times (hip, knee, ankle) int32 counts.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Iterable, Sequence

from elltio.capture.errors import ProtocolError

PAYLOAD_MAGIC = 0xA5
PAYLOAD_VERSION = 1
PAYLOAD_TYPE_SAMPLES = 0x01
PAYLOAD_HEADER = struct.Struct("<BBBHIHBB")
PAYLOAD_HEADER_SIZE = PAYLOAD_HEADER.size  # 13
MAX_SAMPLES = 5
FLAG_OVERFLOW = 0x80
_SAMPLE_STRUCTS = {n: struct.Struct(f"<{3 * n}i") for n in range(1, MAX_SAMPLES + 1)}


@dataclass(frozen=True, slots=True)
class SamplesPacket:
    """A decoded samples payload: sample k was taken at brace time ``t0_us + k * period_us``."""

    seq: int
    t0_us: int
    period_us: int
    flags: int
    counts: tuple[tuple[int, int, int], ...]

    @property
    def overflow(self) -> bool:
        """Whether the brace dropped samples before this packet (flag bit 7)."""
        return bool(self.flags & FLAG_OVERFLOW)

    @property
    def index_seen(self) -> tuple[bool, bool, bool]:
        """Whether the hip, knee and ankle index pulses were seen since power-up (bits 0-2)."""
        return (bool(self.flags & 1), bool(self.flags & 2), bool(self.flags & 4))

    @property
    def n(self) -> int:
        """Number of samples in the packet."""
        return len(self.counts)


class PayloadError(ProtocolError):
    """A payload that is not a valid samples payload; ``reason`` says which rule it broke.

    ``reason`` is one of ``"short"``, ``"magic"``, ``"version"``, ``"type"``
    (a well-formed payload of another type: count it and ignore it), ``"count"``
    (n outside 1..5) or ``"length"``.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason



def _check_range(name: str, value: int, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ProtocolError(f"{name} must be an integer in {low}..{high}, got {value!r}")
    return value



def encode_samples_payload(
    seq: int, t0_us: int, period_us: int, flags: int, counts: Iterable[Sequence[int]]
) -> bytes:
    """Build an RF payload version 1 of type samples.

    Parameters
    ----------
    seq, t0_us, period_us, flags
        Header fields (uint16, uint32, uint16, uint8).
    counts
        1 to 5 samples, each (hip, knee, ankle) int32 encoder counts.
    """
    rows = [tuple(int(c) for c in row) for row in counts]
    if not 1 <= len(rows) <= MAX_SAMPLES:
        raise ProtocolError(f"a samples packet holds 1 to {MAX_SAMPLES} samples, got {len(rows)}")
    flat: list[int] = []
    for k, row in enumerate(rows):
        if len(row) != 3:
            raise ProtocolError(f"sample {k} must be (hip, knee, ankle), got {len(row)} values")
        for c in row:
            _check_range(f"count of sample {k}", c, -(2**31), 2**31 - 1)
        flat.extend(row)
    head = PAYLOAD_HEADER.pack(
        PAYLOAD_MAGIC,
        PAYLOAD_VERSION,
        PAYLOAD_TYPE_SAMPLES,
        _check_range("seq", seq, 0, 0xFFFF),
        _check_range("t0_us", t0_us, 0, 0xFFFFFFFF),
        _check_range("period_us", period_us, 0, 0xFFFF),
        _check_range("flags", flags, 0, 0xFF),
        len(rows),
    )
    return head + _SAMPLE_STRUCTS[len(rows)].pack(*flat)


def decode_samples_payload(payload: bytes) -> SamplesPacket:
    """Decode an RF payload version 1 of type samples.

    Raises
    ------
    PayloadError
        (a :class:`~elltio.capture.errors.ProtocolError`) naming the broken rule:
        too short, magic, version, type, sample count or length.
    """
    size = len(payload)
    if size < PAYLOAD_HEADER_SIZE:
        raise PayloadError(
            "short", f"payload of {size} bytes; a samples payload has at least 13 + 12 bytes"
        )
    magic, version, ptype, seq, t0_us, period_us, flags, n = PAYLOAD_HEADER.unpack_from(payload)
    if magic != PAYLOAD_MAGIC:
        raise PayloadError("magic", f"payload magic 0x{magic:02X}, expected 0xA5")
    if version != PAYLOAD_VERSION:
        raise PayloadError("version", f"payload version {version}, expected 1")
    if ptype != PAYLOAD_TYPE_SAMPLES:
        raise PayloadError("type", f"payload type 0x{ptype:02X}, expected 0x01 (samples)")
    if not 1 <= n <= MAX_SAMPLES:
        raise PayloadError("count", f"payload sample count n={n}, expected 1 to 5")
    if size != PAYLOAD_HEADER_SIZE + 12 * n:
        raise PayloadError(
            "length", f"payload of {size} bytes with n={n}, expected {PAYLOAD_HEADER_SIZE + 12 * n}"
        )
    it = iter(_SAMPLE_STRUCTS[n].unpack_from(payload, PAYLOAD_HEADER_SIZE))
    return SamplesPacket(seq, t0_us, period_us, flags, tuple(zip(it, it, it)))
