"""The brace radio protocol, version 1: the resynchronising API-frame decoder.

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
- API mode 1 (unescaped): ``0x7E`` may occur inside a frame (a checksum of
  0x7E, a count byte), so a frame is judged by its length and checksum: one
  that verifies is kept whatever follows it, unless it holds the next frame's
  header (then it was a frame cut short whose checksum passed by chance: see
  :meth:`FrameDecoder._inner1`). A frame that does not verify is truncated
  when a good frame starts inside it, else a bad checksum; decoding goes on
  at that good frame, or after the bad one.
"""

from __future__ import annotations

from elltio.capture.errors import ProtocolError
from elltio.capture.protocol import (
    _ESCAPED_SECOND,
    _KNOWN_TYPES,
    _RX80,
    _RX81,
    _RX90,
    BadFrame,
    DecoderStats,
    OtherFrame,
    RxFrame,
    _check_api_mode,
)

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

    Notes
    -----
    Events depend only on the bytes, never on how they were chunked. A frame
    is reported as soon as its last byte arrives, except in API mode 1 when its
    data holds what looks like another frame's header: then it waits for the
    next byte (a start byte after it confirms it). Call :meth:`flush` at the
    end of the stream.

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
        """End of stream: judge the held-back bytes now.

        A frame still incomplete is reported as ``unfinished`` (cut by the end
        of the stream: a stop, a pulled cable), never as damage.
        """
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
                elif reason == "unfinished":
                    st.unfinished += 1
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
        unpack90, new, frame_event = _RX90.unpack_from, _new, _frame_event
        s0, s1, s2, s3, s4, s5 = _RX_SET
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
                if (sum(fd) + unesc[need - 1]) & 0xFF != 0xFF:
                    append(BadFrame("checksum", size + 1 + nesc))
                elif fd[0] == 0x90 and length >= 12:  # inline _frame_event for the usual frame
                    src64, src16, opt = unpack90(fd, 1)
                    obj = new(RxFrame)
                    s0(obj, 0x90)
                    s1(obj, src64)
                    s2(obj, src16)
                    s3(obj, None)
                    s4(obj, opt)
                    s5(obj, fd[12:])
                    append(obj)
                else:
                    append(frame_event(fd))
            else:
                out += self._judge2(seg, True)[0]
        last = pieces[-1]
        events, state = self._judge2(last, final, at_end=final)
        out += events
        if state == "wait":
            return len(buf) - len(last) - 1
        self._absorb = state == "absorb"
        return len(buf)

    def _judge2(self, seg: bytes, closed: bool, at_end: bool = False) -> tuple[list, str | None]:
        """Judge one piece (the bytes after a 0x7E) in full; ``closed``: nothing more will come.

        ``at_end``: the piece ends the stream (:meth:`flush`), so an incomplete
        frame was cut by the end of the stream (``unfinished``), not damaged.

        Returns the events and ``"wait"`` (incomplete: keep it), ``"absorb"``
        (a bad frame that goes on up to the next 0x7E) or ``None``.
        """
        unesc, escs, status = _unescape_segment(seg, 0, len(seg))
        size = len(unesc)
        raw = len(seg) + 1
        if size >= 2:
            length = (unesc[0] << 8) | unesc[1]
            if length > self.max_length or length == 0:
                if length == 0 and size < 3 and not closed:
                    return [], "wait"  # a zero-length frame spans its checksum byte too, as in mode 1
                span = 3 if length == 0 else 2  # unescaped bytes after 0x7E: the length (and a checksum)
                spans = 1 + span + sum(1 for e in escs if e < span)
                return [BadFrame("too_long" if length else "short", min(raw, spans))], "absorb"
            need = length + 3
            if size >= need:
                end = 1 + need + sum(1 for e in escs if e < need)  # raw end of the frame
                fd = bytes(unesc[2 : need - 1])
                if (sum(fd) + unesc[need - 1]) & 0xFF == 0xFF:
                    first = _frame_event(fd)
                else:
                    first = BadFrame("checksum", end)
                return ([first, BadFrame("junk", raw - end)] if raw > end else [first]), None
        if status == 1:  # up to the bad pair (what follows it is absorbed, in whatever chunks it comes)
            return [BadFrame("escape", min(raw, 1 + size + len(escs) + 2))], "absorb"
        if closed:
            return [BadFrame("unfinished" if at_end else "truncated", raw)], None
        return [], "wait"

    def _decode1(self, buf: bytes, out: list, final: bool) -> int:
        """API mode 1: frames by length; return bytes consumed (see :meth:`_inner1`)."""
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
            if n - i < 3:
                if not final:
                    break
                append(BadFrame("unfinished", n - i))
                covered = pos = n
                continue
            length = (buf[i + 1] << 8) | buf[i + 2]
            if length > maxlen or length == 0:  # a zero-length frame spans 4 bytes
                inner = self._inner1(buf, i, i + 3, False, final)  # a lone start byte, then a frame?
                if inner is not None and inner < 0:
                    break
                if inner is not None:
                    append(BadFrame("truncated", inner - i))
                    covered, pos = max(covered, inner), inner
                    continue
                append(BadFrame("too_long" if length else "short", 3 if length else 4))
                covered = max(covered, i + (3 if length else 4))
                pos = i + 1
                continue
            fe = i + 4 + length
            if fe > n and not final:
                break  # wait for the rest of the frame
            ok = fe <= n and (sum(buf[i + 3 : fe - 1]) + buf[fe - 1]) & 0xFF == 0xFF
            if ok and fe < n and buf[fe] == 0x7E:
                inner = None  # the next frame starts right after it: nothing to doubt
            else:
                inner = self._inner1(buf, i, min(fe, n), ok, final)
            if inner is not None and inner < 0:
                break  # wait for the bytes that decide
            if inner is not None:  # a frame starts inside this one: this one was cut short
                append(BadFrame("truncated", inner - i))
                covered = max(covered, inner)
                pos = inner
            elif ok:
                append(_frame_event(buf[i + 3 : fe - 1]))
                pos = fe
            elif fe > n:  # the stream ended inside the frame: cut by the end, not damaged
                append(BadFrame("unfinished", n - i))
                covered = pos = n
            else:
                append(BadFrame("checksum", fe - i))
                covered = pos = max(covered, fe)
        self._covered = self._base + covered
        return i

    def _inner1(self, buf: bytes, i: int, end: int, verified: bool, final: bool) -> int | None:
        """Mode 1: does a good frame start inside the frame ``buf[i:end]``? Its start, None, or -1.

        Without escaping, a 0x7E inside a frame proves nothing, so a frame is
        judged by its length and checksum: one that verifies is kept whatever
        follows it (at once when a start byte follows it), with one exception.
        A frame cut short and followed by the next frame passes its checksum by
        chance (1 in 256) with the next frame's bytes; it then holds the next
        frame's header, running past its end. So a verified frame is refused
        (truncated) when a whole header (0x7E, a length running past its end, a
        known frame type) lies inside it, or when a header cut by its end (a
        checksum of 0x7E, a 0x7E in its last bytes) starts a frame that verifies
        too. A frame that does not verify is truncated when another frame starts
        inside it (one that verifies, else the first whole header), else it is a
        bad checksum. Returns the start of the inner frame, None, or -1 when
        bytes not yet received decide.
        """
        n = len(buf)
        maxlen = self.max_length
        header = None  # unverified frame: the first whole, plausible header inside it
        p = buf.find(b"\x7e", i + 1, end)
        while p >= 0:
            if p + 4 > n:
                if not final:
                    return -1
                break  # nothing from p on can be complete
            length = (buf[p + 1] << 8) | buf[p + 2]
            g_end = p + 4 + length
            if 0 < length <= maxlen and (g_end > end or not verified) and buf[p + 3] in _KNOWN_TYPES:
                if verified and p + 4 <= end:  # a whole header inside it, running past its end
                    if end == n:
                        return None if final else -1  # what follows decides: a start byte, or not
                    return p
                header = p if header is None else header
                if g_end > n:
                    if not final:
                        return -1
                elif (sum(buf[p + 3 : g_end - 1]) + buf[g_end - 1]) & 0xFF == 0xFF:
                    return p
            p = buf.find(b"\x7e", p + 1, end)
        return None if verified else header
