"""The brace radio protocol, version 1: XBee API frames (framing and the decoder).

Everything here is pure: bytes in, frames out, no I/O. The contract is the
project's brace protocol specification (API frame, API mode 1 and 2, receive
frames ``0x90``/``0x80``/``0x81``).

:class:`FrameDecoder` is an incremental, resynchronising decoder in the style
of pyserial's ``serial.threaded`` framing: a reader thread feeds it whatever
the port returned and gets back the frames (and the damage) found so far. It
never raises on any input and never loses a good frame because of garbage
before it:

- API mode 2 (escaped): an unescaped ``0x7E`` never occurs inside a frame, so
  every raw ``0x7E`` starts a new frame. The stream is cut at each ``0x7E``
  and every piece is judged on its own; a frame interrupted by a ``0x7E`` is
  counted as truncated and decoding restarts at that ``0x7E``.
- API mode 1 (unescaped): ``0x7E`` may occur inside a frame, so after a bad
  frame the decoder rescans from the byte after the bad frame's ``0x7E``: a
  good frame hidden inside the bad one's declared length is found.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from capture.errors import ProtocolError

START = 0x7E
ESCAPE = 0x7D
XON = 0x11
XOFF = 0x13
#: The frame types that carry an RF payload from the brace.
RX_TYPES = (0x90, 0x80, 0x81)
#: Byte values sent escaped in API mode 2.
ESCAPED_BYTES = frozenset((START, ESCAPE, XON, XOFF))
_ESCAPED_SECOND = frozenset(b ^ 0x20 for b in ESCAPED_BYTES)
BAD_REASONS = ("checksum", "escape", "truncated", "too_long", "junk", "short")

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

    @property
    def bad_frames(self) -> int:
        """Frames dropped for any reason (junk bytes excluded)."""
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



# --------------------------------------------------------------------------- decoding


_new = object.__new__
# Frozen dataclasses set each field through object.__setattr__ (2.5 us a frame
# here); the decoder fills the slots directly, which is 2x faster and builds
# exactly the same immutable objects.
_RX_SET = tuple(
    getattr(RxFrame, f).__set__
    for f in ("frame_type", "source64", "source16", "rssi_dbm", "options", "payload")
)
_OTHER_SET = (OtherFrame.frame_type.__set__, OtherFrame.data.__set__)  # type: ignore[attr-defined]


def _frame_event(fd: bytes) -> RxFrame | OtherFrame | BadFrame:
    """Turn checksum-valid frame data into its event (``short`` if a header is cut)."""
    ftype = fd[0]
    if ftype == 0x90:
        if len(fd) < 12:
            return BadFrame("short", len(fd))
        src64, src16, opt = _RX90.unpack_from(fd, 1)
        rssi, payload = None, fd[12:]
    elif ftype == 0x80:
        if len(fd) < 11:
            return BadFrame("short", len(fd))
        src64, rssi, opt = _RX80.unpack_from(fd, 1)
        src16, payload = None, fd[11:]
    elif ftype == 0x81:
        if len(fd) < 5:
            return BadFrame("short", len(fd))
        src16, rssi, opt = _RX81.unpack_from(fd, 1)
        src64, payload = None, fd[5:]
    else:
        obj = _new(OtherFrame)
        _OTHER_SET[0](obj, ftype)
        _OTHER_SET[1](obj, fd[1:])
        return obj
    obj = _new(RxFrame)
    s0, s1, s2, s3, s4, s5 = _RX_SET
    s0(obj, ftype)
    s1(obj, src64)
    s2(obj, src16)
    s3(obj, rssi)
    s4(obj, opt)
    s5(obj, payload)
    return obj


def _unescape_segment(buf: bytes, start: int, end: int) -> tuple[bytearray, list[int], int]:
    """Unescape ``buf[start:end]`` (a piece with no raw 0x7E) as far as it is valid.

    Returns the unescaped bytes, the output indices produced by an escape
    pair, and a status: 0 all valid, 1 a bad escape follows the returned
    bytes, 2 the piece ends with a lone 0x7D.
    """
    out = bytearray()
    escs: list[int] = []
    pos = start
    find = buf.find
    while True:
        k = find(b"\x7d", pos, end)
        if k < 0:
            out += buf[pos:end]
            return out, escs, 0
        out += buf[pos:k]
        if k + 1 >= end:
            return out, escs, 2
        nxt = buf[k + 1]
        if nxt not in _ESCAPED_SECOND:
            return out, escs, 1
        escs.append(len(out))
        out.append(nxt ^ 0x20)
        pos = k + 2


class FrameDecoder:
    """Incremental, resynchronising API-frame decoder (pure: no I/O, never raises in ``feed``).

    Parameters
    ----------
    api_mode
        1 (unescaped) or 2 (escaped).
    max_length
        Largest frame-data length accepted; a longer length field is taken as
        corruption (``too_long``).

    Examples
    --------
    >>> dec = FrameDecoder(api_mode=2)
    >>> events = dec.feed(chunk_from_the_port)   # doctest: +SKIP
    """

    def __init__(self, api_mode: int = 2, max_length: int = 256) -> None:
        _check_api_mode(api_mode)
        if not 1 <= int(max_length) <= 0xFFFF:
            raise ProtocolError(f"max_length must be 1..65535, got {max_length!r}")
        self.api_mode = api_mode
        self.max_length = int(max_length)
        self.stats = DecoderStats()
        self._buf = b""
        self._base = 0  # absolute stream offset of self._buf[0]
        self._covered = 0  # mode 1: absolute end of the last bad frame's span
        self._absorb = False  # mode 2: bytes up to the next 0x7E belong to a bad frame

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[RxFrame | OtherFrame | BadFrame]:
        """Decode the next bytes of the stream; return the events completed by them."""
        self.stats.bytes_in += len(data)
        buf = self._buf + bytes(data) if self._buf else bytes(data)
        return self._run(buf, final=False)

    def flush(self) -> list[RxFrame | OtherFrame | BadFrame]:
        """End of stream: judge the held-back bytes now (an unfinished frame is truncated)."""
        return self._run(self._buf, final=True)

    def _run(self, buf: bytes, final: bool) -> list[RxFrame | OtherFrame | BadFrame]:
        out: list[RxFrame | OtherFrame | BadFrame] = []
        if self.api_mode == 2:
            pos = self._decode2(buf, out, final)
        else:
            pos = self._decode1(buf, out, final)
        self._base += pos
        self._buf = buf[pos:]
        self._count(out)
        return out

    def _count(self, events: list[RxFrame | OtherFrame | BadFrame]) -> None:
        st = self.stats
        rx = 0
        for ev in events:
            cls = type(ev)
            if cls is RxFrame:
                rx += 1
            elif cls is OtherFrame:
                st.frames_ok += 1
                st.other_frames[ev.frame_type] = st.other_frames.get(ev.frame_type, 0) + 1
            else:
                reason = ev.reason
                if reason == "junk":
                    st.junk_bytes += ev.nbytes
                elif reason == "checksum":
                    st.bad_checksum += 1
                elif reason == "escape":
                    st.bad_escape += 1
                elif reason == "truncated":
                    st.truncated += 1
                elif reason == "too_long":
                    st.too_long += 1
                else:
                    st.short += 1
        st.rx_frames += rx
        st.frames_ok += rx

    def _decode2(self, buf: bytes, out: list, final: bool) -> int:
        """API mode 2: cut at every raw 0x7E, judge each piece; return bytes consumed."""
        append = out.append
        pieces = buf.split(b"\x7e")
        if pieces[0] and not self._absorb:
            append(BadFrame("junk", len(pieces[0])))
        if len(pieces) == 1:
            return len(buf)
        self._absorb = False
        maxlen = self.max_length
        for seg in pieces[1:-1]:  # pieces closed by the next 0x7E (the common case)
            nesc = seg.count(b"\x7d")
            if nesc:
                # valid escapes iff every 0x7D was consumed by one pair (see escape())
                unesc = (
                    seg.replace(b"\x7d\x5e", b"\x7e")
                    .replace(b"\x7d\x31", b"\x11")
                    .replace(b"\x7d\x33", b"\x13")
                    .replace(b"\x7d\x5d", b"\x7d")
                )
                if len(seg) - len(unesc) != nesc:
                    out += self._judge2(seg, True)[0]
                    continue
            else:
                unesc = seg
            size = len(unesc)
            length = (unesc[0] << 8) | unesc[1] if size >= 2 else -1
            need = length + 3
            if not 0 < length <= maxlen or size < need:
                out += self._judge2(seg, True)[0]
                continue
            fd = unesc[2 : need - 1]
            if size == need:
                if (sum(fd) + unesc[need - 1]) & 0xFF == 0xFF:
                    append(_frame_event(fd))
                else:
                    append(BadFrame("checksum", size + 1 + nesc))
            else:
                out += self._judge2(seg, True)[0]
        last = pieces[-1]
        events, state = self._judge2(last, final)
        out += events
        if state == "wait":
            return len(buf) - len(last) - 1
        self._absorb = state == "absorb"
        return len(buf)

    def _judge2(self, seg: bytes, closed: bool) -> tuple[list, str | None]:
        """Judge one piece (the bytes after a 0x7E) in full; ``closed``: nothing more will come.

        Returns the events and ``"wait"`` (incomplete: keep it), ``"absorb"``
        (a bad frame that goes on up to the next 0x7E) or ``None``.
        """
        unesc, escs, status = _unescape_segment(seg, 0, len(seg))
        size = len(unesc)
        raw = len(seg) + 1
        if size >= 2:
            length = (unesc[0] << 8) | unesc[1]
            if length > self.max_length or length == 0:
                return [BadFrame("too_long" if length else "short", raw)], "absorb"
            need = length + 3
            if size >= need:
                end = 1 + need + sum(1 for e in escs if e < need)  # raw end of the frame
                fd = bytes(unesc[2 : need - 1])
                if (sum(fd) + unesc[need - 1]) & 0xFF == 0xFF:
                    first = _frame_event(fd)
                else:
                    first = BadFrame("checksum", end)
                return ([first, BadFrame("junk", raw - end)] if raw > end else [first]), None
        if status == 1:
            return [BadFrame("escape", raw)], "absorb"
        if closed:
            return [BadFrame("truncated", raw)], None
        return [], "wait"

    def _decode1(self, buf: bytes, out: list, final: bool) -> int:
        """API mode 1: frames by length; rescan after a bad frame; return bytes consumed."""
        append = out.append
        find = buf.find
        n = len(buf)
        maxlen = self.max_length
        covered = self._covered - self._base  # relative end of the last bad span
        pos = 0
        while True:
            i = find(b"\x7e", pos)
            stop = n if i < 0 else i
            junk = stop - max(pos, covered)
            if junk > 0:
                append(BadFrame("junk", junk))
            if i < 0:
                self._covered = self._base + max(covered, n)
                return n
            if n - i >= 3:
                length = (buf[i + 1] << 8) | buf[i + 2]
                if length > maxlen or length == 0:  # a zero-length frame spans 4 bytes
                    append(BadFrame("too_long" if length else "short", 3 if length else 4))
                    covered = max(covered, i + (3 if length else 4))
                    pos = i + 1
                    continue
                fe = i + 4 + length
                if fe <= n:
                    fd = buf[i + 3 : fe - 1]
                    if (sum(fd) + buf[fe - 1]) & 0xFF == 0xFF:
                        inner = None if fe < n and buf[fe] == 0x7E else self._overlap1(buf, i, fe, final)
                        if inner is None:
                            append(_frame_event(fd))
                            pos = fe
                        elif inner < 0:
                            break  # wait for the bytes that decide
                        else:
                            append(BadFrame("truncated", inner - i))
                            covered = max(covered, inner)
                            pos = inner
                    else:
                        append(BadFrame("checksum", fe - i))
                        covered = max(covered, fe)
                        pos = i + 1
                    continue
            if not final:
                break  # wait for more bytes
            append(BadFrame("truncated", n - i))
            covered = n
            pos = i + 1
        self._covered = self._base + covered
        return i

    def _overlap1(self, buf: bytes, i: int, fe: int, final: bool) -> int | None:
        """Mode 1: is the valid frame ``buf[i:fe]``, not followed by a start byte, a false one?

        A frame cut short and followed by the next frame passes its checksum by
        chance (1 in 256) with the next frame's bytes. Such a false frame holds
        the next frame's header (0x7E, a plausible length running past its end,
        a known frame type) and is not followed by a start byte: then resume at
        that inner header. Returns its start, ``None`` to accept ``buf[i:fe]``,
        or -1 when the byte after the frame is needed to decide.
        """
        n = len(buf)
        p = buf.find(b"\x7e", i + 1, fe)
        while p >= 0:
            length = (buf[p + 1] << 8) | buf[p + 2] if p + 3 <= fe else -1
            type_ok = p + 3 >= fe or buf[p + 3] in _KNOWN_TYPES
            if (length < 0 or 0 < length <= self.max_length) and p + 4 + length > fe and type_ok:
                if fe == n:
                    return None if final else -1
                return p
            p = buf.find(b"\x7e", p + 1, fe)
        return None
