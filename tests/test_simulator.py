"""The brace simulator, read through a real pseudo-terminal with pyserial and decoded."""

import math
import os
import time

import numpy as np
import pandas as pd
import pytest
import serial
from typer.testing import CliRunner

from elltio.capture.errors import ConfigError
from elltio.capture.protocol import FrameDecoder, RxFrame, decode_samples_payload
from elltio.capture.simulator import BraceSimulator, Encoder, Faults


def _read_all(sim, timeout=20.0):
    """Start the simulator, read its pty until everything is sent and drained."""
    ser = serial.Serial(sim.port, 115200, timeout=0.05)
    dec = FrameDecoder(api_mode=sim.options.api_mode)
    raw, events = bytearray(), []
    sim.start()
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            was_done = sim.done.is_set()
            data = ser.read(ser.in_waiting or 1)
            raw += data
            events += dec.feed(data)
            if was_done and not data:
                break
        else:
            pytest.fail("the simulator did not finish in time")
    finally:
        ser.close()
        sim.stop()
    packets = [decode_samples_payload(e.payload) for e in events if isinstance(e, RxFrame)]
    return packets, dec.stats, bytes(raw), events


def _truth(sim, seq):
    return sim.packet_counts(sim.seq_index[seq])


def test_stream_carries_every_sample_of_the_demonstration():
    sim = BraceSimulator.from_exercise("exercise2", 4.0, speed=200, baud=0, preroll_s=1.0, seed=3)
    packets, stats, raw, _ = _read_all(sim)
    assert len(packets) == sim.n_packets == math.ceil(500 / 5)
    assert [p.seq for p in packets] == list(range(sim.n_packets))
    counts = np.array([c for p in packets for c in p.counts])
    assert np.array_equal(counts, sim.counts)
    assert [p.t0_us for p in packets] == [k * 5 * 10_000 for k in range(sim.n_packets)]
    assert {p.period_us for p in packets} == {10_000} and stats.bad_frames == 0
    assert len(raw) == sim.sent["bytes"]


def test_unread_bytes_counts_what_waits_in_the_pty():
    sim = BraceSimulator.from_exercise("exercise2", 0.5, speed=100, baud=0, preroll_s=0.0).start()
    try:
        assert sim.join(5.0)
        assert sim.unread_bytes() == sim.sent["bytes"] > 0
        with serial.Serial(sim.port, timeout=0.2):  # pyserial flushes the input on open
            assert sim.unread_bytes() == 0
    finally:
        sim.stop()
    assert sim.unread_bytes() == 0


@pytest.mark.parametrize("frame_type, api_mode", [(0x80, 1), (0x81, 2), (0x90, 1)])
def test_frame_types_and_api_modes(frame_type, api_mode):
    sim = BraceSimulator.from_exercise(
        "exercise2", 1.0, speed=100, baud=0, preroll_s=0.2, frame_type=frame_type,
        api_mode=api_mode, samples_per_packet=3,
    )
    packets, stats, _, events = _read_all(sim)
    assert {e.frame_type for e in events} == {frame_type}
    assert np.array_equal(np.array([c for p in packets for c in p.counts]), sim.counts)
    assert {p.n for p in packets[:-1]} == {3}


def test_faults_in_api_mode_2_are_accounted_exactly():
    faults = Faults(drop=0.08, corrupt=0.08, truncate=0.08, garbage=0.08, dup=0.08)
    sim = BraceSimulator.from_exercise(
        "exercise2", 20.0, speed=400, baud=0, preroll_s=0.5, faults=faults, seed=11,
        seq_start=65000,
    )
    packets, stats, _, _ = _read_all(sim)
    inj = sim.injected
    assert min(inj[k] for k in ("dropped_packets", "corrupted_frames", "truncated_frames",
                                "garbage_bursts", "duplicates")) > 5
    assert stats.bad_checksum == inj["corrupted_frames"]
    assert stats.truncated == inj["truncated_frames"]
    assert stats.junk_bytes == inj["garbage_bytes"]
    assert stats.bad_escape == stats.too_long == stats.short == 0
    lost = inj["dropped_packets"] + inj["corrupted_frames"] + inj["truncated_frames"]
    assert stats.rx_frames == sim.n_packets - lost + inj["duplicates"]
    all_seqs = {(65000 + k) % 65536 for k in range(sim.n_packets)}
    assert {p.seq for p in packets} == all_seqs - set(inj["lost_seqs"])
    assert len(inj["lost_seqs"]) == lost
    assert sum(_truth(sim, s).shape[0] for s in inj["lost_seqs"]) == sim.lost_samples
    for p in packets:  # every good sample kept, bit for bit
        assert np.array_equal(np.array(p.counts), _truth(sim, p.seq))


def test_faults_in_api_mode_1_keep_every_good_frame():
    faults = Faults(drop=0.05, corrupt=0.1, truncate=0.1, garbage=0.1, dup=0.05)
    sim = BraceSimulator.from_exercise(
        "exercise2", 10.0, speed=400, baud=0, api_mode=1, faults=faults, seed=5, preroll_s=0.0
    )
    packets, stats, raw, _ = _read_all(sim)
    inj = sim.injected
    assert {p.seq for p in packets} == set(range(sim.n_packets)) - set(inj["lost_seqs"])
    assert len(packets) == sim.n_packets - len(inj["lost_seqs"]) + inj["duplicates"]
    dec = FrameDecoder(api_mode=1)  # the damage counted as what it was (a last frame cut: unfinished)
    dec.feed(raw)
    dec.flush()
    assert dec.stats.bad_checksum == inj["corrupted_frames"] > 0
    assert dec.stats.truncated + dec.stats.unfinished == inj["truncated_frames"] > 0
    assert dec.stats.junk_bytes == inj["garbage_bytes"]
    for p in packets:
        assert np.array_equal(np.array(p.counts), _truth(sim, p.seq))


def test_brace_overflow_leaves_a_t0_gap_and_the_flag():
    sim = BraceSimulator.from_exercise(
        "exercise2", 10.0, speed=400, baud=0, preroll_s=0.0, faults=Faults(overflow=0.1), seed=4
    )
    packets, _, _, _ = _read_all(sim)
    inj = sim.injected
    assert inj["overflow_events"] > 3 and sim.lost_samples == inj["overflow_samples"]
    assert [p.seq for p in packets] == list(range(len(packets)))  # no seq is skipped
    missing = [(b.t0_us - a.t0_us) // 10_000 - a.n for a, b in zip(packets, packets[1:])]
    assert sum(missing) == inj["overflow_samples"]  # (the seed does not overflow the last packet)
    flagged = [b.overflow for b in packets[1:]]
    assert flagged == [m > 0 for m in missing] and not packets[0].overflow


def test_seq_and_t0_wrap():
    start_t0 = 2**32 - 120_000
    sim = BraceSimulator.from_exercise(
        "exercise2", 1.0, speed=100, baud=0, preroll_s=0.0, seq_start=65533, t0_start_us=start_t0
    )
    packets, _, _, _ = _read_all(sim)
    seqs = [p.seq for p in packets]
    assert seqs[:5] == [65533, 65534, 65535, 0, 1]
    t0 = [p.t0_us for p in packets]
    assert t0[0] == start_t0 and t0[3] < t0[2]  # wrapped past 2^32
    assert {(b - a) % 2**32 for a, b in zip(t0, t0[1:])} == {50_000}


def test_encoder_model_preroll_and_unknown_zero():
    t = np.arange(300) / 100.0
    knee = 0.7 * np.sin(2 * np.pi * t / 3.0)
    enc = Encoder(counts_per_rev=1024, gear_ratio=2.0, sign=-1, zero_count=12_345)
    sim = BraceSimulator(
        t, {"knee": knee}, preroll_s=0.5, reference_pose={"knee": 0.1},
        encoders={"hip": Encoder(), "knee": enc, "ankle": Encoder(zero_count=-7)},
    )
    try:
        pre = sim.counts[:50]
        assert set(pre[:, 1]) == {12_345 + round(0.1 * 2048 / (2 * np.pi) * -1)}
        assert set(pre[:, 2]) == {-7} and set(pre[:, 0]) == {0}
        angle = -1 * 2 * np.pi * (sim.counts[50:, 1] - 12_345) / (1024 * 2.0)  # the spec's formula
        assert np.max(np.abs(angle - knee)) <= np.pi / 2048 + 1e-12
        assert len(sim.counts) == 350 and sim.sample_t_s[-1] == pytest.approx(3.49)
    finally:
        sim.stop()


def test_default_zero_counts_are_unknown_but_seeded():
    a, b, c = (BraceSimulator.idle(seed=s) for s in (1, 1, 2))
    try:
        zeros = [tuple(e.zero_count for e in s.encoders.values()) for s in (a, b, c)]
        assert zeros[0] == zeros[1] != zeros[2] and any(zeros[0])
    finally:
        for s in (a, b, c):
            s.stop()


def test_stream_is_paced_to_the_baud_rate_and_the_speed():
    sim = BraceSimulator.from_exercise("exercise2", 3.0, speed=1000, baud=115200, preroll_s=0)
    t = time.monotonic()
    _, _, raw, _ = _read_all(sim)
    line_s = len(raw) * 10 / 115200
    assert time.monotonic() - t >= 0.9 * line_s > 0.2
    sim = BraceSimulator.from_exercise("exercise2", 3.0, speed=10, baud=0, preroll_s=0)
    t = time.monotonic()
    _read_all(sim)
    assert time.monotonic() - t >= 0.28  # 3 s of brace time at 10x take 0.3 s, never less


def test_disconnect_makes_the_port_vanish_with_exact_bytes():
    sim = BraceSimulator.from_exercise(
        "exercise2", 30.0, speed=20, baud=0, faults=Faults(disconnect_after_s=2.0)
    )
    ser = serial.Serial(sim.port, timeout=0.1)
    dec, raw = FrameDecoder(), bytearray()
    sim.start()
    with pytest.raises(OSError):  # pyserial's SerialException, or EIO from in_waiting: the port vanished
        for _ in range(200):  # at most 20 s
            data = ser.read(ser.in_waiting or 1)
            raw += data
            dec.feed(data)
    ser.close()
    assert sim.injected["disconnected"] and sim.join(1.0)
    assert len(raw) == sim.sent["bytes"] and dec.stats.rx_frames == sim.sent["frames"]
    assert 0 < sim.sent["packets"] < sim.n_packets
    assert not os.path.exists(sim.port)
    sim.stop()


def test_streams_angles_from_a_csv(tmp_path):
    t = np.arange(200) / 100.0
    path = tmp_path / "demo.csv"
    pd.DataFrame({"t_s": t + 5.0, "knee_rad": 0.5 * np.sin(t), "ankle_rad": 0.1 * t}).to_csv(path, index=False)
    sim = BraceSimulator.from_csv(path, speed=100, baud=0, preroll_s=0.0)
    packets, _, _, _ = _read_all(sim)
    counts = np.array([c for p in packets for c in p.counts])
    zero = sim.encoders["ankle"].zero_count
    assert np.allclose((counts[:, 2] - zero) * 2 * np.pi / 512, 0.1 * t, atol=np.pi / 512 + 1e-9)
    assert len(counts) == 200


def test_a_gap_in_the_angles_stays_a_gap_on_the_brace_clock():
    t = np.concatenate([np.arange(12), 20 + np.arange(8)]) / 100.0  # 80 ms without samples
    sim = BraceSimulator(t, {"knee": np.zeros(20)}, preroll_s=0.0, baud=0, speed=100)
    packets, _, _, _ = _read_all(sim)
    assert [(p.t0_us, p.n) for p in packets] == [
        (0, 5), (50_000, 5), (100_000, 2), (200_000, 5), (250_000, 3)
    ]
    assert [p.seq for p in packets] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(samples_per_packet=6), "samples_per_packet"),
        (dict(frame_type=0x10), "frame_type"),
        (dict(api_mode=0), "api_mode"),
        (dict(speed=0), "speed"),
        (dict(seq_start=70000), "seq_start"),
        (dict(faults=None), None),
        (dict(bogus=1), "bogus"),
    ],
)
def test_bad_options_are_refused(kwargs, word):
    if word is None:
        with pytest.raises(ConfigError, match="drop"):
            Faults(drop=1.5)
        return
    with pytest.raises(ConfigError, match=word):
        BraceSimulator(np.arange(10) / 100, {}, **kwargs)


def test_cli_simulate_brace_prints_the_port_and_a_summary():
    from elltio.pipeline import cmd_simulate
    from elltio.pipeline.cli import app

    if not any(c.name == "simulate-brace" for c in app.registered_commands):
        cmd_simulate.register(app)
    result = CliRunner().invoke(
        app,
        ["simulate-brace", "--exercise", "exercise2", "--duration", "2", "--speed", "200",
         "--baud", "0", "--preroll", "0", "--drop", "0.2", "--exit-when-done", "--no-wait"],
    )
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[0].startswith("/dev/")
    assert '"dropped_packets"' in result.output
    bad = CliRunner().invoke(app, ["simulate-brace", "--frame-type", "0x42"])
    assert bad.exit_code == 2


def test_a_standalone_simulator_waits_until_a_reader_opens_the_port():
    import serial

    sim = BraceSimulator.idle()
    try:
        assert sim.wait_for_reader(timeout=0.2) is False
        with serial.Serial(sim.port, 115200, timeout=0.1):
            assert sim.wait_for_reader(timeout=2.0) is True
    finally:
        sim.stop()
