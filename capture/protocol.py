"""The brace radio protocol, version 1: the one module the rest of the code imports.

The framing (XBee API frames, API mode 1 and 2, the resynchronising
:class:`FrameDecoder`) lives in :mod:`capture.frames`, the RF payload version 1
(samples packets) in :mod:`capture.payload`; both are re-exported here.
"""

from __future__ import annotations

from capture.frames import (
    BAD_REASONS,
    ESCAPED_BYTES,
    RX_TYPES,
    BadFrame,
    DecoderStats,
    FrameDecoder,
    OtherFrame,
    RxFrame,
    checksum,
    encode_frame,
    encode_rx_frame,
    escape,
    unescape,
)
from capture.payload import (
    FLAG_OVERFLOW,
    MAX_SAMPLES,
    PAYLOAD_HEADER_SIZE,
    PayloadError,
    SamplesPacket,
    decode_samples_payload,
    encode_samples_payload,
)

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
