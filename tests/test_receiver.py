"""Receiver: seq/t0 unwrapping, gaps, duplicates, late packets, overflow, counts to angles."""

import math

import numpy as np
import pytest

from elltio.capture.errors import ConfigError
from elltio.capture.protocol import SamplesPacket, encode_rx_frame, encode_samples_payload
from elltio.capture.receiver import JointConfig, Receiver, counts_to_angles, joint_configs
from elltio.capture.stream import SampleStream

WORKED_EXAMPLE = bytes.fromhex(
    "7e 00 25 90 00 7d 33 a2 00 40 a1 b2 c3 ff fe 01 a5 01 01 07 00 40 42 0f 00 10 27 07 01 "
    "64 00 00 00 00 fe ff ff 07 00 00 00 81"
)


def pkt(seq, t0, n=5, period=10000, flags=0, base=0):
    return SamplesPacket(seq % 65536, t0 % 2**32, period, flags, tuple((base + k, 2 * k, -k) for k in range(n)))


def test_contiguous_packets_give_every_sample_at_brace_time():
    r = Receiver()
    rows = []
    for k in range(10):
        rows += r.push(pkt(k, 1_000_000 + k * 50_000))
    assert [row[0] for row in rows] == [1_000_000 + 10_000 * i for i in range(50)]
    assert r.stats.samples == 50 and r.gaps == [] and r.stats.samples_lost == 0


def test_lost_packets_make_a_gap_with_the_exact_number_of_samples():
    r = Receiver()
    r.push(pkt(0, 0))
    r.push(pkt(3, 150_000, n=3))  # seqs 1, 2 lost: 10 samples
    assert r.stats.packets_lost == 2 and r.stats.samples_lost == 10
    (gap,) = r.gaps
    assert (gap.t_us, gap.duration_us, gap.samples_missing, gap.packets_lost, gap.kind) == (50_000, 100_000, 10, 2, "lost")
    r.push(pkt(4, 180_000))  # packet of 3 samples before: no gap
    assert len(r.gaps) == 1


def test_duplicates_and_late_packets_are_dropped_and_counted():
    r = Receiver()
    r.push(pkt(10, 0))
    r.push(pkt(12, 100_000))
    assert r.push(pkt(12, 100_000)) == []  # duplicate
    assert r.push(pkt(11, 50_000)) == []  # late (after being counted lost)
    assert r.push(pkt(12 - 99, 0)) == []  # back by 99: late
    assert r.stats.duplicates == 1 and r.stats.late == 2
    assert r.stats.samples == 10 and r.stats.samples_lost == 5


def test_seq_and_t0_wraps_are_unwrapped():
    r = Receiver()
    t0 = 2**32 - 120_000
    times = []
    for k in range(10):
        times += [row[0] for row in r.push(pkt(65530 + k, t0 + k * 50_000))]
    assert times == [t0 + 10_000 * i for i in range(50)]
    assert r.stats.packets_lost == 0 and r.gaps == []
    assert times[-1] > 2**32  # unwrapped past the uint32 range


def test_gap_across_the_seq_wrap():
    r = Receiver()
    r.push(pkt(65535, 0))
    r.push(pkt(2, 150_000))  # 0 and 1 lost
    assert r.stats.packets_lost == 2 and r.stats.samples_lost == 10


def test_overflow_flag_is_a_gap_without_lost_packets():
    r = Receiver()
    r.push(pkt(0, 0))
    r.push(pkt(1, 80_000, flags=0x80))  # the brace dropped 3 samples itself
    assert r.stats.overflow_packets == 1 and r.stats.packets_lost == 0
    assert r.gaps[0].kind == "overflow" and r.gaps[0].samples_missing == 3


def test_time_going_back_with_a_forward_seq_is_refused():
    r = Receiver()
    r.push(pkt(0, 1_000_000))
    assert r.push(pkt(1, 500_000)) == []
    assert r.stats.time_backwards == 1


def test_drift_estimate_from_pc_arrival_times():
    rng = np.random.default_rng(0)
    r = Receiver()
    for k in range(20 * 120):  # 2 minutes, 20 packets/s, PC delays of 1 to 100 ms (heavy-tailed)
        t_brace = k * 0.05
        delay = 0.001 + min(rng.exponential(0.01), 0.1)
        r.push(pkt(k, k * 50_000), pc_time=100.0 + t_brace * (1 + 50e-6) + delay)
    d = r.drift()
    assert d["drift_ppm"] == pytest.approx(50, abs=5) and d["windows"] == 120


def test_counts_to_angles_follows_the_spec_formula():
    joints = {
        "hip": JointConfig(512, 1.0, 1, 0),
        "knee": JointConfig(512, 2.0, -1, 100),
        "ankle": JointConfig(2048, 1.0, 1, -5),
    }
    counts = np.array([[128, 100 + 256, -5 + 1024]])
    angles = counts_to_angles(counts, joints)
    assert angles[0] == pytest.approx([math.pi / 2, -math.pi / 2, math.pi])
    assert counts_to_angles(counts, joints, {"hip": 128, "knee": 100, "ankle": -5})[0, 0] == 0.0
    assert math.degrees(JointConfig().rad_per_count) == pytest.approx(0.703125)


def test_joint_config_errors_name_the_table():
    with pytest.raises(ConfigError, match=r"joints.knee.*sign"):
        joint_configs({"joints": {"hip": {}, "knee": {"sign": 2}, "ankle": {}}})
    with pytest.raises(ConfigError, match=r"\[joints.ankle\]"):
        joint_configs({"joints": {"hip": {}, "knee": {}}})


def test_worked_example_through_the_stream():
    s = SampleStream(calibration=None)
    s.feed(WORKED_EXAMPLE)
    assert s.receiver.stats.packets_ok == 1
    assert s.epoch.pending == [(1_000_000, 100, -512, 7)] and s.sources.bound == "0013A20040A1B2C3"


def test_rejected_payloads_are_counted_never_samples():
    s = SampleStream()
    good = encode_samples_payload(0, 0, 10000, 0, [(1, 2, 3)])
    bad_magic = b"\x00" + good[1:]
    bad_len = good + b"\x00"
    other_type = good[:2] + b"\x02" + good[3:]
    for p in (bad_magic, bad_len, other_type):
        s.feed(encode_rx_frame(p))
    assert s.receiver.stats.rejected_payloads == {"magic": 1, "length": 1, "type": 1}
    assert s.receiver.stats.samples == 0


@pytest.mark.parametrize("frame_type", [0x90, 0x80, 0x81])
def test_all_receive_frame_types_give_samples(frame_type):
    s = SampleStream()
    data = b"".join(
        encode_rx_frame(encode_samples_payload(k, k * 50_000, 10_000, 0, [(7, 8, 9)] * 5), frame_type)
        for k in range(50)
    )
    rows = s.feed(data) + s.finish()
    assert len(rows) == 250 and rows[-1][0] == pytest.approx(2.49)
    assert all(r[1:] == (0.0, 0.0, 0.0) for r in rows)  # calibrated on the still counts


@pytest.mark.parametrize("minutes", [0.15, 2.0])
def test_drift_comes_with_its_standard_error_and_is_stated_only_when_it_means_something(minutes):
    from elltio.capture.summary import _drift_lines

    rng = np.random.default_rng(1)
    r = Receiver()
    for k in range(int(20 * 60 * minutes)):  # a brace without drift, PC delays of 1 to 100 ms
        r.push(pkt(k, k * 50_000), pc_time=100.0 + k * 0.05 + 0.001 + min(rng.exponential(0.01), 0.1))
    d = r.drift()
    assert abs(d["drift_ppm"]) < 3 * d["drift_ppm_stderr"]  # the truth (0) within the uncertainty
    (line,) = _drift_lines(d["drift_ppm"], d["drift_ppm_stderr"])
    if minutes < 1:
        assert d["drift_ppm_stderr"] > 25 and "not measurable" in line  # 9 s: noise, said so
    else:
        assert d["drift_ppm_stderr"] < 5 and "+-" in line and "ppm" in line


def test_drift_across_a_brace_restart_keeps_one_slope():
    r = Receiver()
    for k in range(1200):
        r.push(pkt(k + 200, 5_000_000 + k * 50_000), pc_time=10.0 + k * 0.05 * (1 + 40e-6))
    for k in range(1200):  # restarted: seq and t0 from 0, 0.5 s later
        r.push(pkt(k, k * 50_000), pc_time=70.5 + k * 0.05 * (1 + 40e-6))
    d = r.drift()
    assert r.epoch == 1 and d["drift_ppm"] == pytest.approx(40, abs=1) and d["windows"] >= 118
