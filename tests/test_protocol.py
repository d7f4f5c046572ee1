"""The brace protocol: the spec's worked example, codecs, the resynchronising decoder.

python-xbee's frame codec (``xbee.frame.APIFrame``) is the independent oracle
for our encoder and decoder.
"""

import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from xbee.frame import APIFrame

from elltio.capture.errors import ProtocolError
from elltio.capture.protocol import (
    BadFrame,
    FrameDecoder,
    OtherFrame,
    PayloadError,
    RxFrame,
    SamplesPacket,
    decode_samples_payload,
    encode_frame,
    encode_rx_frame,
    encode_samples_payload,
    escape,
    unescape,
)

WORKED = bytes.fromhex(
    "7e 00 25 90 00 7d 33 a2 00 40 a1 b2 c3 ff fe 01 a5 01 01 07 00 40 42 0f 00 10 27 07 01 64 "
    "00 00 00 00 fe ff ff 07 00 00 00 81"
)
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _good(seq=7, frame_type=0x90, api_mode=2, n=1):
    payload = encode_samples_payload(seq, 1000 * seq, 10000, 0, [(seq, -seq, 3 * seq)] * n)
    return encode_rx_frame(payload, frame_type, api_mode=api_mode), payload


def _frames(events):
    return [e for e in events if not isinstance(e, BadFrame)]


def _decode_all(data, api_mode=2, chunks=None, **kw):
    dec = FrameDecoder(api_mode=api_mode, **kw)
    events = []
    if chunks is None:
        events += dec.feed(data)
    else:
        cuts = sorted(set(chunks))
        for a, b in zip([0] + cuts, cuts + [len(data)]):
            events += dec.feed(data[a:b])
    events += dec.flush()
    return events, dec.stats


def _xbee_parse(raw, escaped):
    """python-xbee's reader logic: fill byte by byte after the 0x7E, then parse."""
    frame = APIFrame(escaped=escaped)
    frame.fill(raw[:1])
    k = 1
    while frame.remaining_bytes() > 0:
        frame.fill(raw[k : k + 1])
        k += 1
    frame.parse()
    return frame.data


# ---------------------------------------------------------------- worked example


def test_worked_example_encodes_byte_for_byte():
    payload = encode_samples_payload(7, 1_000_000, 10_000, 0x07, [(100, -512, 7)])
    frame = encode_rx_frame(payload, 0x90, 0x0013A20040A1B2C3, 0xFFFE, 0x01, api_mode=2)
    assert frame == WORKED
    assert len(payload) == 25 and unescape(frame[1:])[:2] == b"\x00\x25" and frame[-1] == 0x81


def test_worked_example_decodes_to_its_fields():
    (ev,) = FrameDecoder(api_mode=2).feed(WORKED)
    assert (ev.frame_type, ev.source64, ev.source16, ev.rssi_dbm, ev.options) == (
        0x90, 0x0013A20040A1B2C3, 0xFFFE, None, 0x01
    )
    pkt = decode_samples_payload(ev.payload)
    assert pkt == SamplesPacket(7, 1_000_000, 10_000, 0x07, ((100, -512, 7),))
    assert pkt.index_seen == (True, True, True) and not pkt.overflow and pkt.n == 1


# ---------------------------------------------------------------- codecs


@FAST
@given(st.binary(max_size=300))
def test_escape_round_trip_leaves_no_special_byte(data):
    esc = escape(data)
    assert unescape(esc) == data
    assert not {0x7E, 0x11, 0x13} & set(esc)
    assert esc.count(0x7D) == sum(data.count(b) for b in (0x7E, 0x7D, 0x11, 0x13))


@pytest.mark.parametrize("bad", [b"\x7d", b"ab\x7d\x01", b"\x7d\x7d\x5e"])
def test_unescape_rejects_bad_escapes(bad):
    with pytest.raises(ProtocolError, match="0x7D"):
        unescape(bad)


@FAST
@given(st.binary(min_size=1, max_size=300), st.sampled_from([1, 2]))
def test_encode_frame_matches_python_xbee(frame_data, api_mode):
    ours = encode_frame(frame_data, api_mode)
    assert ours == APIFrame(frame_data, escaped=api_mode == 2).output()
    assert _xbee_parse(ours, api_mode == 2) == frame_data


@FAST
@given(st.binary(min_size=1, max_size=256), st.sampled_from([1, 2]))
def test_decoder_reads_python_xbee_frames(frame_data, api_mode):
    raw = APIFrame(frame_data, escaped=api_mode == 2).output()
    events, _ = _decode_all(raw, api_mode)
    assert len(events) == 1
    ev = events[0]
    if isinstance(ev, BadFrame):  # a receive frame too short for its header
        assert ev.reason == "short" and frame_data[0] in (0x90, 0x80, 0x81)
    elif isinstance(ev, OtherFrame):
        assert bytes((ev.frame_type,)) + ev.data == frame_data
    else:
        assert frame_data[0] == ev.frame_type and frame_data.endswith(ev.payload)


@pytest.mark.parametrize("api_mode", [1, 2])
@pytest.mark.parametrize("frame_type", [0x90, 0x80, 0x81])
@pytest.mark.parametrize("n", [1, 3, 5])
def test_rx_frame_round_trip(api_mode, frame_type, n):
    counts = [(k * 1000 - 2**31 + 1, 2**31 - 1 - k, 0x7E7D1113) for k in range(n)]
    payload = encode_samples_payload(0xFFFF, 0xFFFFFFFF, 10_000, 0x81, counts)
    raw = encode_rx_frame(payload, frame_type, 0x1122334455667788, 0x7E7D, 0x13, -55, api_mode)
    (ev,) = _decode_all(raw, api_mode)[0]
    expect = {
        0x90: RxFrame(0x90, 0x1122334455667788, 0x7E7D, None, 0x13, payload),
        0x80: RxFrame(0x80, 0x1122334455667788, None, 55, 0x13, payload),
        0x81: RxFrame(0x81, None, 0x7E7D, 55, 0x13, payload),
    }[frame_type]
    assert ev == expect
    pkt = decode_samples_payload(ev.payload)
    assert pkt.counts == tuple(counts) and pkt.seq == 0xFFFF and pkt.t0_us == 0xFFFFFFFF
    assert pkt.overflow and pkt.index_seen == (True, False, False)
    assert _xbee_parse(raw, api_mode == 2)[0] == frame_type  # the oracle agrees it is valid


def _payload(**change):
    fields = dict(magic=0xA5, version=1, ptype=1, seq=1, t0=2, period=10000, flags=0, n=1)
    fields.update(change)
    head = struct.pack("<BBBHIHBB", *fields.values())
    return head + struct.pack("<3i", 1, 2, 3) * change.get("body", 1)


@pytest.mark.parametrize(
    "payload, reason",
    [
        (b"\xa5\x01\x01", "short"),
        (_payload(magic=0xA4), "magic"),
        (_payload(version=2), "version"),
        (_payload(ptype=2), "type"),
        (_payload(n=0), "count"),
        (_payload(n=6) + bytes(60), "count"),
        (_payload(n=2), "length"),
        (_payload() + b"\x00", "length"),
    ],
)
def test_bad_payloads_are_rejected_with_their_reason(payload, reason):
    with pytest.raises(PayloadError) as err:
        decode_samples_payload(payload)
    assert err.value.reason == reason and isinstance(err.value, ProtocolError)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(seq=65536), "seq"),
        (dict(t0_us=-1), "t0_us"),
        (dict(counts=[]), "1 to 5"),
        (dict(counts=[(1, 2, 3)] * 6), "1 to 5"),
        (dict(counts=[(1, 2)]), "hip, knee, ankle"),
        (dict(counts=[(2**31, 0, 0)]), "count"),
    ],
)
def test_encoder_refuses_out_of_range_fields(kwargs, word):
    args = dict(seq=1, t0_us=0, period_us=10000, flags=0, counts=[(1, 2, 3)])
    args.update(kwargs)
    with pytest.raises(ProtocolError, match=word):
        encode_samples_payload(**args)


# ---------------------------------------------------------------- damage, every kind


def _damaged(kind, api_mode):
    good, _ = _good(api_mode=api_mode)
    return {
        "checksum": good[:-1] + bytes(((good[-1] + 1) & 0xFF,)),
        "escape": good[:6] + b"\x7d\x01" + good[6:],
        "truncated": good[:20],
        "too_long": b"\x7e\x01\x01" + good[3:],
        "short": b"\x7e\x00\x00\xff",
        "junk": b"\x01\x02\x7d\x03",
    }[kind]


@pytest.mark.parametrize("api_mode", [1, 2])
@pytest.mark.parametrize("kind", ["checksum", "escape", "truncated", "too_long", "short", "junk"])
def test_each_damage_is_counted_and_the_next_good_frame_kept(kind, api_mode):
    good, payload = _good(seq=9, api_mode=api_mode)
    events, stats = _decode_all(_damaged(kind, api_mode) + good, api_mode)
    assert [e.payload for e in _frames(events)] == [payload]
    counted = {
        "checksum": stats.bad_checksum, "escape": stats.bad_escape, "truncated": stats.truncated,
        "too_long": stats.too_long, "short": stats.short, "junk": stats.junk_bytes,
    }
    if api_mode == 2 or kind in ("checksum", "too_long", "short", "junk", "truncated"):
        assert counted[kind] == (4 if kind == "junk" else 1)
        reasons = [e.reason for e in events if isinstance(e, BadFrame)]
        if api_mode == 1 and kind == "too_long":  # no span is known: what follows is junk
            reasons = [r for r in reasons if r != "junk"]
        assert reasons == [kind]
    else:  # mode 1 has no escapes: two extra bytes show as a bad checksum, then junk
        assert stats.bad_checksum == 1 and stats.junk_bytes == 2
    assert stats.rx_frames == 1 and stats.bytes_in == len(_damaged(kind, api_mode) + good)


def test_mode1_finds_a_good_frame_inside_a_bad_frames_length():
    good, payload = _good(seq=3, api_mode=1)
    bad = b"\x7e\x00\x40" + b"\x90\x00"  # declares 64 bytes; the good frame starts 2 bytes later
    events, stats = _decode_all(bad + good + good, api_mode=1)
    assert [e.payload for e in _frames(events)] == [payload, payload]
    assert stats.truncated == 1 and stats.bad_checksum == 0  # cut short by the good frame


def test_mode2_raw_start_byte_always_restarts():
    good, payload = _good(seq=4)
    cut = good[:30]
    assert b"\x7e" not in cut[1:]
    events, stats = _decode_all(cut + good, 2)
    assert [type(e).__name__ for e in events] == ["BadFrame", "RxFrame"]
    assert stats.truncated == 1 and events[1].payload == payload


def test_other_frames_are_counted_by_type_and_ignored():
    modem = encode_frame(b"\x8a\x00")
    at = encode_frame(b"\x88\x01AP\x00\x02")
    good, payload = _good()
    events, stats = _decode_all(modem + at + good + at)
    assert _frames(events)[:2] == [OtherFrame(0x8A, b"\x00"), OtherFrame(0x88, b"\x01AP\x00\x02")]
    assert stats.other_frames == {0x8A: 1, 0x88: 2} and stats.rx_frames == 1 and stats.frames_ok == 4
    assert stats.as_dict()["other_frames"] == {"0x88": 2, "0x8A": 1}


# ---------------------------------------------------------------- fuzzing


@FAST
@given(st.binary(max_size=600), st.sampled_from([1, 2]), st.integers(1, 300))
def test_arbitrary_bytes_never_raise(data, api_mode, max_length):
    events, stats = _decode_all(data, api_mode, max_length=max_length)
    assert stats.bytes_in == len(data)
    assert all(isinstance(e, (RxFrame, OtherFrame, BadFrame)) for e in events)


@FAST
@given(st.binary(max_size=400), st.binary(max_size=50), st.data())
def test_mode2_good_frame_after_any_garbage_is_always_recovered(garbage, tail, data):
    """Provable in mode 2: a raw 0x7E always starts a frame, whatever came before."""
    good, payload = _good(seq=data.draw(st.integers(0, 65535)), n=data.draw(st.integers(1, 5)))
    stream = garbage + good + tail
    chunks = data.draw(st.lists(st.integers(0, len(stream)), max_size=8))
    events, _ = _decode_all(stream, 2, chunks)
    good_events = [e for e in events if isinstance(e, RxFrame) and e.payload == payload]
    assert good_events, "the good frame after the garbage was lost"


@FAST
@given(st.binary(max_size=400).map(lambda b: b.replace(b"\x7e", b"")), st.data())
def test_mode1_good_frame_after_garbage_without_start_byte_is_recovered(garbage, data):
    good, payload = _good(seq=data.draw(st.integers(0, 65535)), api_mode=1)
    stream = garbage + good
    chunks = data.draw(st.lists(st.integers(0, len(stream)), max_size=8))
    events, stats = _decode_all(stream, 1, chunks)
    assert [e.payload for e in _frames(events)] == [payload]
    assert stats.junk_bytes == len(garbage)


@FAST
@given(st.binary(max_size=300))
def test_mode1_good_frame_after_any_garbage_unless_a_false_frame_verified(garbage):
    """Mode 1 cannot tell a 0x7E inside garbage from a start: after garbage holding 0x7E
    the good frame is still found, unless a false frame passed its checksum by chance
    (about 1 in 256) and swallowed it."""
    good, payload = _good(api_mode=1)
    events, _ = _decode_all(garbage + good, 1)
    frames = _frames(events)
    found = any(isinstance(e, RxFrame) and e.payload == payload for e in frames)
    assert found or any(not (isinstance(e, RxFrame) and e.payload == payload) for e in frames)


def _stream(rng, api_mode, count):
    """Good frames with every kind of damage between them; returns bytes and good payloads."""
    out, payloads = bytearray(), []
    for seq in range(count):
        good, payload = _good(seq=seq, api_mode=api_mode, n=rng.randint(1, 5))
        kind = rng.choice(["none", "none", "checksum", "truncated", "junk", "escape", "too_long"])
        if kind != "none" and (api_mode == 2 or kind in ("checksum", "junk")):
            out += _damaged(kind, api_mode)
        out += good
        payloads.append(payload)
    return bytes(out), payloads


@FAST
@given(st.integers(0, 2**32), st.sampled_from([1, 2]), st.data())
def test_decoding_is_the_same_in_any_chunking_and_loses_no_good_frame(seed, api_mode, data):
    stream, payloads = _stream(random.Random(seed), api_mode, 12)
    whole, stats_whole = _decode_all(stream, api_mode)
    chunks = data.draw(st.lists(st.integers(0, len(stream)), max_size=20))
    parts, stats_parts = _decode_all(stream, api_mode, chunks)
    assert [e.payload for e in _frames(whole)] == payloads
    assert _frames(parts) == _frames(whole)
    assert stats_parts == stats_whole


def test_byte_by_byte_equals_one_chunk():
    stream, payloads = _stream(random.Random(5), 2, 40)
    one, stats_one = _decode_all(stream, 2)
    bytewise, stats_bytes = _decode_all(stream, 2, list(range(len(stream))))
    assert _frames(one) == _frames(bytewise) and stats_one == stats_bytes
    assert [e.payload for e in _frames(one)] == payloads


def test_decoder_holds_back_at_most_one_frame():
    dec = FrameDecoder(api_mode=2, max_length=256)
    dec.feed(b"\x7e\x00\xff" + b"\x7d\x5e" * 200)
    assert dec.pending <= 2 * 256 + 8
    dec.feed(b"\x55" * 100_000)  # no start byte: all of it is junk, nothing held
    assert dec.pending == 0 and dec.stats.junk_bytes >= 100_000 - 2 * 256


def test_bad_constructor_arguments():
    with pytest.raises(ProtocolError, match="api_mode"):
        FrameDecoder(api_mode=3)
    with pytest.raises(ProtocolError, match="max_length"):
        FrameDecoder(max_length=0)
    with pytest.raises(ProtocolError, match="frame_type"):
        encode_rx_frame(b"x", frame_type=0x10)


def _false_frame_case():
    """A frame cut short whose checksum the next frame's bytes happen to satisfy (mode 1)."""
    for seq in range(5000):
        a, _ = _good(seq=seq, api_mode=1, n=5)
        b, payload_b = _good(seq=seq + 1, api_mode=1, n=5)
        length = (a[1] << 8) | a[2]
        for cut in range(16, len(a) - 1):
            false = (a[:cut] + b)[: 4 + length]
            if (sum(false[3:]) & 0xFF) == 0xFF:
                return a[:cut], b, payload_b
    raise AssertionError("no case found")


def test_mode1_false_frame_from_a_truncated_frame_is_refused():
    cut, b, payload_b = _false_frame_case()
    c, payload_c = _good(seq=99, api_mode=1)
    for stream in (cut + b + c, cut + b):
        events, stats = _decode_all(stream, 1)
        assert [e.payload for e in _frames(events)] == [payload_b, payload_c][: 1 + (c in stream)]
        assert stats.truncated == 1


def test_mode1_frame_holding_a_header_waits_for_the_next_byte():
    fd = b"\x10\x01" + b"\x7e\x00\x20\x90" + bytes(6)  # a header running past the end
    raw = encode_frame(fd, 1)
    dec = FrameDecoder(api_mode=1)
    assert dec.feed(raw) == [] and dec.pending == len(raw)
    assert dec.feed(b"\x7e") == [OtherFrame(0x10, fd[1:])]
    other = FrameDecoder(api_mode=1)
    other.feed(raw)
    assert other.flush() == [OtherFrame(0x10, fd[1:])]


# ---------------------------------------------------------------- API mode 1: a verified frame is kept

from digi_frames import samples_frame  # noqa: E402  (digi-xbee builds these frames, not our encoder)


def _digi_with_checksum(value, api_mode=1, n=1, start=0):
    """A digi-xbee samples frame whose last byte (the checksum in mode 1) is ``value``
    and with no other 0x7E (the issue's case: a start byte in a good frame's last bytes)."""
    for seq in range(start, start + 20000):
        frame = samples_frame(seq, 1000 * seq, [(seq, -seq, 3)] * n, api_mode=api_mode)
        if frame[-1] == value and 0x7E not in frame[1:-1]:
            return frame, seq
    raise AssertionError("no such frame")


def _digi_with_7e_near_the_end(api_mode=1):
    """digi-xbee frames with 0x7E as the checksum, the last count byte, the one before (mode 1)."""
    frames = [_digi_with_checksum(0x7E)[0]]
    for ankle in (0x7E << 24, 0x7E << 16):
        frames.append(samples_frame(5, 0, [(0, 0, ankle)], api_mode=api_mode))
    assert [f.rindex(0x7E) for f in frames] == [len(f) - k for f, k in zip(frames, (1, 2, 3))]
    return frames


@pytest.mark.parametrize("junk", [b"\x01", b"\x00\x25\x90", b"\x55" * 40, b"\x00\x00\x7d\x11"])
def test_mode1_a_good_frame_with_checksum_7e_followed_by_junk_is_kept(junk):
    frame, _ = _digi_with_checksum(0x7E)
    nxt = samples_frame(1, 0, [(1, 2, 3)], api_mode=1)
    stream = frame + junk + nxt
    for chunks in (None, list(range(len(stream)))):
        events, stats = _decode_all(stream, 1, chunks)
        assert [e.payload for e in _frames(events)] == [frame[15:-1], nxt[15:-1]]
        assert stats.junk_bytes == len(junk) and stats.bad_frames == 0  # junk, counted as junk


def test_mode1_frames_with_a_start_byte_in_their_last_bytes_survive_junk_then_the_end():
    for frame in _digi_with_7e_near_the_end():
        for tail in (b"", b"\x33", b"\x33\x44\x55\x66"):
            events, stats = _decode_all(frame + tail, 1)
            assert [e.payload for e in _frames(events)] == [frame[15:-1]]
            assert stats.junk_bytes == len(tail) and stats.bad_frames == 0 and stats.unfinished == 0


def _xbee_verifies(raw):
    """python-xbee's view: do these bytes start with a complete frame whose checksum verifies?"""
    try:
        return len(raw) >= 4 and len(_xbee_parse(raw, False)) > 0
    except Exception:  # noqa: BLE001 - python-xbee raises on a bad checksum or short data
        return False


@FAST
@given(st.binary(max_size=300), st.data())
def test_mode1_a_verified_frame_is_kept_whatever_follows_it(tail, data):
    """Kept unless a frame header inside it, running past its end, starts a frame that verifies
    too (python-xbee is the judge): then it was a cut frame whose checksum passed by chance."""
    frame, _ = _digi_with_checksum(data.draw(st.sampled_from([0x7E, 0x00, 0x13])))
    stream = frame + tail
    chunks = data.draw(st.lists(st.integers(0, len(stream)), max_size=8))
    events, _ = _decode_all(stream, 1, chunks)
    kept = [e for e in _frames(events) if isinstance(e, RxFrame) and e.payload == frame[15:-1]]
    inner = [p for p in range(1, len(frame)) if stream[p] == 0x7E and _xbee_verifies(stream[p:])
             and p + 4 + ((stream[p + 1] << 8) | stream[p + 2] if p + 2 < len(stream) else 0) > len(frame)]
    assert kept or inner


def _clean1(seq, counts):
    """A mode-1 digi-xbee frame with no 0x7E inside it (but maybe as its checksum)."""
    for j in range(1000):
        frame = samples_frame(seq, 50_000 * seq + j, counts, api_mode=1)
        if 0x7E not in frame[1:-1]:
            return frame
    raise AssertionError("no clean frame")


def _stream1(rng, count):
    """Mode 1, digi-xbee frames, with every damage mode 1 can recover from exactly between them."""
    out, payloads, want = bytearray(), [], {"truncated": 0, "bad_checksum": 0, "junk_bytes": 0}
    cs7e, _ = _digi_with_checksum(0x7E)
    for seq in range(count):
        kind = rng.choice(["none", "checksum", "truncated", "junk", "cs7e_junk"])
        good = _clean1(seq, [(seq, -seq, rng.randint(-9, 9))] * rng.randint(1, 5))
        junk = bytes(rng.choice([b for b in range(256) if b != 0x7E]) for _ in range(rng.randint(1, 9)))
        if kind == "checksum":
            out += good[:-1] + bytes(((good[-1] + 1) & 0xFF,))
            want["bad_checksum"] += 1
        elif kind == "truncated":
            out += good[: rng.randint(1, len(good) - 1)]
            want["truncated"] += 1
        elif kind == "junk":
            out += junk
            want["junk_bytes"] += len(junk)
        elif kind == "cs7e_junk":
            out += cs7e + junk
            payloads.append(cs7e[15:-1])
            want["junk_bytes"] += len(junk)
        out += good
        payloads.append(good[15:-1])
    return bytes(out), payloads, want


@FAST
@given(st.integers(0, 2**32), st.data())
def test_mode1_any_chunking_same_events_every_good_frame_and_the_damage_as_it_was(seed, data):
    stream, payloads, want = _stream1(random.Random(seed), 12)
    whole, stats_whole = _decode_all(stream, 1)
    chunks = data.draw(st.lists(st.integers(0, len(stream)), max_size=20))
    parts, stats_parts = _decode_all(stream, 1, chunks)
    assert [e.payload for e in _frames(whole)] == payloads
    assert _frames(parts) == _frames(whole) and stats_parts == stats_whole
    got = {"truncated": stats_whole.truncated, "bad_checksum": stats_whole.bad_checksum,
           "junk_bytes": stats_whole.junk_bytes}
    assert got == want


@FAST
@given(st.binary(max_size=500), st.sampled_from([1, 2]), st.data())
def test_any_bytes_decode_the_same_in_any_chunking(data_bytes, api_mode, data):
    frame = samples_frame(3, 0, [(1, 2, 3)], api_mode=api_mode)
    cut = data.draw(st.integers(0, len(data_bytes)))
    stream = data_bytes[:cut] + frame + data_bytes[cut:]
    whole, stats_whole = _decode_all(stream, api_mode)
    parts, stats_parts = _decode_all(stream, api_mode, data.draw(st.lists(st.integers(0, len(stream)), max_size=30)))
    assert _frames(parts) == _frames(whole) and stats_parts == stats_whole  # junk may come in pieces
    bad = [e for e in whole if isinstance(e, BadFrame) and e.reason != "junk"]
    assert bad == [e for e in parts if isinstance(e, BadFrame) and e.reason != "junk"]


def test_the_frame_cut_by_the_end_of_the_stream_is_unfinished_not_bad():
    for api_mode in (1, 2):
        good = samples_frame(1, 0, [(1, 2, 3)], api_mode=api_mode)
        events, stats = _decode_all(good + good[:17], api_mode)
        assert len(_frames(events)) == 1 and stats.unfinished == 1 and stats.bad_frames == 0
        assert stats.as_dict()["unfinished"] == 1


@pytest.mark.parametrize(("stream", "chunks"), [
    (b"\x00" + samples_frame(3, 0, [(1, 2, 3)], api_mode=2) + b"\x00" * 8 + b"~\x00\x00\x00", [0, 55]),
    (b"~\x7d\x00\x7d\x7d\xff\x13" + samples_frame(3, 0, [(1, 2, 3)], api_mode=2), [3, 5]),
])
def test_a_bad_frame_has_the_same_size_in_any_chunking(stream, chunks):
    """Found by the property above (mode 2): a zero-length frame's and a bad escape's size was
    the bytes that had arrived when it was judged. Now: a zero-length frame spans 4 bytes as in
    mode 1 (its checksum waited for), a bad escape ends with its pair."""
    whole, stats_whole = _decode_all(stream, 2)
    parts, stats_parts = _decode_all(stream, 2, chunks)
    bad = [e for e in whole if isinstance(e, BadFrame) and e.reason != "junk"]
    assert bad and bad == [e for e in parts if isinstance(e, BadFrame) and e.reason != "junk"]
    assert stats_parts == stats_whole and _frames(parts) == _frames(whole)
