"""End-to-end capture through a real pty and pyserial, against the simulator's ground truth."""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from io import StringIO
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from elltio.capture.capture import _pty_drained, capture_session, capture_simulated
from elltio.capture.errors import CalibrationError, LinkError
from elltio.capture.live import LiveView
from elltio.capture.replay import replay
from elltio.capture.session import read_recording
from elltio.capture.simulator import BraceSimulator, Faults

ROOT = Path(__file__).resolve().parent.parent
RPC = 2 * math.pi / 512


def make_sim(duration=6.0, seed=1, **kw):
    kw.setdefault("speed", 50.0)
    kw.setdefault("baud", 0)  # unpaced by the line: 50x real time does not fit 115200 baud
    return BraceSimulator.from_exercise("exercise1", duration, seed=seed, **kw)


def detectable_lost(sim):
    """Samples of the lost packets between the first and the last packet received.

    A lost packet at the very start or end of the stream leaves no trace a receiver could see.
    """
    per = sim.options.samples_per_packet
    lost = {(s - sim.options.seq_start) % 65536 for s in sim.injected["lost_seqs"]}
    kept = [p for p in range(sim.n_packets) if p not in lost]
    return sum(min(per, len(sim.counts) - p * per) for p in lost if kept[0] < p < kept[-1])


def check_against_truth(directory, sim):
    """Every sample on disk equals the simulator's counts; exactly the lost packets' samples are missing."""
    rec = read_recording(directory)
    zero = rec.meta["calibration"]["zero_count"]
    period = sim.period_us * 1e-6
    opts = sim.options
    lost = {(s - opts.seq_start) % 65536 for s in sim.injected["lost_seqs"]}
    keep = [i for p in range(sim.n_packets) if p not in lost
            for i in range(p * opts.samples_per_packet, min((p + 1) * opts.samples_per_packet, len(sim.counts)))]
    first = keep[0]
    idx = np.rint(rec.t / period).astype(int) + first
    assert idx.tolist() == keep
    for k, joint in enumerate(("hip", "knee", "ankle")):
        back = np.rint(rec.angles[joint] / RPC + zero[joint]).astype(np.int64)
        np.testing.assert_array_equal(back, sim.counts[idx, k])
    return rec


def test_clean_capture_keeps_every_sample(tmp_path):
    sim = make_sim()
    summary = capture_simulated(tmp_path / "s", simulator=sim, live=False, patient_id="P007",
                                body={"mass_kg": 72.0, "height_m": 1.78})
    rec = check_against_truth(tmp_path / "s", sim)
    assert rec.t.size == len(sim.counts) == summary.samples
    assert rec.meta["partial"] is False and rec.meta["synthetic"] is True
    assert rec.meta["body"] == {"mass_kg": 72.0, "height_m": 1.78}
    assert rec.meta["gaps"] == [] and summary.stopped == "end of stream"
    for joint in ("hip", "knee", "ankle"):  # zero counts found from the still pre-roll
        assert rec.meta["calibration"]["zero_count"][joint] == sim.encoders[joint].zero_count
    assert (tmp_path / "s" / "raw.bin").stat().st_size == sim.sent["bytes"]
    arrivals = pd.read_csv(tmp_path / "s" / "arrivals.csv")  # the PC clock beside every byte
    assert list(arrivals.columns) == ["raw_offset", "pc_s"] and arrivals["raw_offset"].iloc[0] == 0
    assert arrivals["raw_offset"].is_monotonic_increasing and arrivals["pc_s"].is_monotonic_increasing
    assert arrivals["raw_offset"].iloc[-1] < sim.sent["bytes"]


@pytest.mark.parametrize("fault", ["drop", "corrupt", "truncate", "garbage", "dup"])
def test_each_fault_kind_is_accounted_exactly(tmp_path, fault):
    sim = make_sim(faults=Faults(**{fault: 0.15}), seed=3)
    capture_simulated(tmp_path / "s", simulator=sim, live=False)
    inj = sim.injected
    rec = check_against_truth(tmp_path / "s", sim)
    stats = rec.meta["link_stats"]
    assert stats["receiver"]["samples_lost"] == detectable_lost(sim)
    assert sum(g["samples_missing"] for g in rec.meta["gaps"]) == detectable_lost(sim)
    assert stats["decoder"]["bad_checksum"] == inj["corrupted_frames"]
    assert stats["decoder"]["truncated"] == inj["truncated_frames"]
    assert stats["decoder"]["junk_bytes"] == inj["garbage_bytes"]
    assert stats["receiver"]["duplicates"] == inj["duplicates"]
    assert sum(v for k, v in inj.items() if k.endswith(("_frames", "_packets", "duplicates", "bursts"))) > 0


@pytest.mark.parametrize("api_mode,frame_type", [(1, 0x90), (2, 0x80), (1, 0x81)])
def test_api_mode_1_and_other_frame_types_with_faults(tmp_path, api_mode, frame_type):
    sim = make_sim(api_mode=api_mode, frame_type=frame_type, seed=5,
                   faults=Faults(drop=0.05, corrupt=0.05, truncate=0.05, garbage=0.05, dup=0.05))
    capture_simulated(tmp_path / "s", simulator=sim, live=False, api_mode=api_mode)
    rec = check_against_truth(tmp_path / "s", sim)
    assert rec.meta["link_stats"]["receiver"]["samples_lost"] == detectable_lost(sim)
    assert rec.meta["brace"]["link"]["api_mode"] == api_mode


def test_seq_and_t0_wraps(tmp_path):
    sim = make_sim(seq_start=65530, t0_start_us=2**32 - 1_500_000, faults=Faults(drop=0.05), seed=2)
    capture_simulated(tmp_path / "s", simulator=sim, live=False)
    rec = check_against_truth(tmp_path / "s", sim)
    assert np.all(np.diff(rec.t) > 0) and rec.t[-1] == pytest.approx(8.99)


def test_slow_disk_costs_no_frame(tmp_path):
    sim = make_sim(faults=Faults(drop=0.05), seed=4)
    capture_simulated(tmp_path / "s", simulator=sim, live=False, write_delay_s=0.25)
    rec = check_against_truth(tmp_path / "s", sim)
    assert rec.meta["link_stats"]["receiver"]["samples_lost"] == detectable_lost(sim)


def test_calibration_refused_when_the_leg_moves(tmp_path):
    sim = make_sim(preroll_s=0.0)  # the motion starts at once
    with pytest.raises(CalibrationError, match=r"the leg moved .*knee by \d+\.\d+ deg"):
        capture_simulated(tmp_path / "s", simulator=sim, live=False)
    assert (tmp_path / "s" / "raw.bin").stat().st_size > 0  # the bytes are kept
    assert "calibration refused" in json.loads((tmp_path / "s" / "session.json").read_text())["error"]


def test_port_closed_mid_capture_stops_with_link_error_and_data_on_disk(tmp_path):
    sim = make_sim(duration=30.0, speed=10.0, faults=Faults(disconnect_after_s=8.0))
    pulled = []
    watcher = threading.Thread(target=lambda: _wait(lambda: sim.injected["disconnected"], 30) and pulled.append(time.monotonic()))
    watcher.start()
    with pytest.raises(LinkError, match=r"vanished.*Everything received is on disk: \d+ samples"):
        capture_simulated(tmp_path / "s", simulator=sim, live=False)
    stopped = time.monotonic()
    watcher.join()
    assert stopped - pulled[0] < 1.0  # stopped, session closed, within a second of the cable pull
    rec = read_recording(tmp_path / "s")
    assert rec.t.size == sim.sent["samples"] and rec.t[-1] == pytest.approx(8.0, abs=0.2)
    assert rec.meta["stopped"] == "port vanished" and rec.meta["partial"] is False


def test_cli_exit_3_when_the_port_vanishes(tmp_path):
    from elltio.pipeline.cli import app

    sim = make_sim(duration=30.0, speed=10.0, faults=Faults(disconnect_after_s=6.0))
    sim.start_when_opened(60.0)
    result = CliRunner().invoke(app, ["capture", "--port", sim.port, "--out", str(tmp_path / "s")])
    sim.stop()
    assert result.exit_code == 3, result.output
    assert "vanished" in result.output and "on disk" in result.output
    assert read_recording(tmp_path / "s").t.size > 300


def test_reconnect_continues_the_same_session_with_the_outage_as_a_gap(tmp_path):
    link = tmp_path / "ttyBRACE"
    sim1 = make_sim(duration=3.0, speed=10.0)  # 3 s still + 3 s of motion, then the cable is pulled
    os.symlink(sim1.port, link)
    n1 = 600 // 5  # packets sent before the cable is pulled (6 s at 100 Hz)
    result, sims = {}, {}

    def run():
        result["summary"] = capture_session(
            str(link), tmp_path / "s", reconnect=True, live=False, on_started=sim1.start,
            stop=lambda: "sim2" in sims and sims["sim2"].done.is_set() and _pty_drained(sims["sim2"]))

    thread = threading.Thread(target=run)
    thread.start()
    assert sim1.join(3.0)
    assert _wait(lambda: _pty_drained(sim1), 3.0)
    time.sleep(0.2)
    # the cable is pulled: the name goes first, then the device (a freed pty number is soon
    # another program's; a name left pointing at it would lead the reader there)
    os.unlink(link)
    sim1.stop()
    time.sleep(0.4)  # the port is gone for a while; the brace keeps sampling (here: 40 packets)
    skip = 40
    sim2 = make_sim(duration=5.0, speed=10.0, preroll_s=0.0, seq_start=n1 + skip, t0_start_us=(n1 + skip) * 50_000)
    os.symlink(sim2.port, link)
    sims["sim2"] = sim2
    sim2.start_when_opened(60.0)  # once the reader has reopened it (pyserial flushes the input on open)
    assert sim2.join(10.0)
    thread.join(5.0)
    sim2.stop()
    summary = result["summary"]
    rec = read_recording(tmp_path / "s")
    assert len(summary.outages) == 1 and rec.meta["link_outages"][0]["duration_s"] > 0.3
    (gap,) = rec.meta["gaps"]
    sent1 = sim1.sent["packets"]  # 120, or 119 when the pull came before the last one left
    assert gap["samples_missing"] == (n1 + skip - sent1) * 5 and gap["t_s"] == pytest.approx(sent1 * 0.05)
    assert rec.t.size == sim1.sent["samples"] + len(sim2.counts)
    np.testing.assert_allclose(np.diff(rec.t)[np.diff(rec.t) > 0.011], [(n1 + skip - sent1) * 0.05 + 0.01])


def test_sigkill_mid_capture_then_recovery_never_overwrites(tmp_path):
    out = tmp_path / "s"
    code = (
        "from elltio.capture.capture import capture_simulated\n"
        f"capture_simulated({str(out)!r}, speed=1.0, duration_s=60.0, live=False, sim_options={{'baud': 115200}})\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.DEVNULL)
    try:
        assert _wait(lambda: (out / "session.json").exists(), 20.0)
        meta = json.loads((out / "session.json").read_text())
        time.sleep(3.0)
        proc.send_signal(signal.SIGKILL)
        killed_after = time.time() - _epoch(meta["start_utc"])
    finally:
        proc.kill()
        proc.wait()
    rec = read_recording(out)  # readable as it is, before any recovery
    assert rec.meta["partial"] is True
    expected = killed_after * 100  # samples the brace had sent by then (100 Hz, real time)
    assert rec.t.size >= expected - 100 - 5, (rec.t.size, expected)  # at most the last second missing
    before = (out / "samples.csv").read_bytes()
    summary = capture_simulated(out, simulator=make_sim(duration=2.0), live=False)
    assert summary.recovered == [out] and summary.directory != out
    after = read_recording(out)
    rec_info = after.meta["recovered"]
    assert rec_info["samples_on_disk"] == after.t.size == after.meta["samples_written"]  # rewritten from disk
    assert after.meta["calibration"]["zero_count"] and after.meta["brace_address"] == "0013A20040A1B2C3"
    assert "rewritten" in rec_info["note"] and after.meta["raw_bytes_written"] == (out / "raw.bin").stat().st_size
    assert f"recovered a partial session left by an earlier capture: {out}" in summary.text()
    assert after.t.size == rec.t.size + rec_info["samples_restored_from_raw"]
    kept = before[: before.rfind(b"\n") + 1]  # only a torn last line may go
    now = (out / "samples.csv").read_bytes()
    assert now.startswith(kept)
    assert now == replay(out / "raw.bin", tmp_path / "r").joinpath("samples.csv").read_bytes()
    assert read_recording(summary.directory).t.size == summary.samples


def _wait(cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


def _epoch(stamp):
    from datetime import datetime

    return datetime.strptime(stamp, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=__import__("datetime").timezone.utc).timestamp()


def test_live_view_on_a_terminal_and_summary_only_otherwise(tmp_path):
    term = StringIO()
    view = LiveView(term, interactive=True, interval_s=0.05)
    capture_simulated(tmp_path / "a", simulator=make_sim(duration=3.0, speed=10.0), live=view)
    text = term.getvalue()
    assert "RECORDING" in text and "deg" in text and "samples/s" in text and "lost 0 samples" in text
    assert "brace 0013A20040A1B2C3" in text and "session:" in text
    plain = StringIO()
    capture_simulated(tmp_path / "b", simulator=make_sim(duration=3.0, speed=10.0), live=LiveView(plain))
    assert "\x1b" not in plain.getvalue() and plain.getvalue().startswith("session:")


def test_cli_simulated_capture_with_duration(tmp_path):
    from elltio.pipeline.cli import app

    result = CliRunner().invoke(app, [
        "capture", "--simulate", "--speed", "5", "--duration", "1", "--patient", "P001",
        "--exercise", "exercise2", "--body", "mass_kg=70", "--out", str(tmp_path / "s"),
    ])
    assert result.exit_code == 0, result.output
    assert "stopped: end of stream" in result.output and "\r" not in result.output
    rec = read_recording(tmp_path / "s")
    assert rec.meta["exercise"] == "exercise2" and rec.meta["body"] == {"mass_kg": 70.0}
    assert rec.t.size == 400  # 3 s still pre-roll + 1 s of motion at 100 Hz


def test_cli_bad_patient_id_exit_2(tmp_path):
    from elltio.pipeline.cli import app

    result = CliRunner().invoke(app, ["capture", "--simulate", "--patient", "Jane Doe", "--out", str(tmp_path / "s")])
    assert result.exit_code == 2 and "never a name" in result.output


def test_ctrl_c_stops_cleanly_with_a_summary(tmp_path):
    out = StringIO()
    sim = make_sim(duration=60.0, speed=1.0, baud=115200)
    timer = threading.Timer(2.8, os.kill, (os.getpid(), signal.SIGINT))  # after the 2 s still window
    timer.start()
    summary = capture_simulated(tmp_path / "s", simulator=sim, live=LiveView(out))
    timer.join()
    assert summary.stopped == "interrupted (Ctrl-C)" and "stopped: interrupted" in out.getvalue()
    assert "bad 0" in out.getvalue() and summary.bad_frames == 0  # the frame cut by the stop is no damage
    rec = read_recording(tmp_path / "s")
    assert rec.meta["partial"] is False and rec.t.size == summary.samples > 0


def test_cli_simulated_capture_with_faults_and_a_bad_fault(tmp_path):
    from elltio.pipeline.cli import app

    result = CliRunner().invoke(app, [
        "capture", "--simulate", "--speed", "20", "--duration", "20", "--exercise", "exercise2",
        "--seed", "4", "--fault", "drop=0.1", "--out", str(tmp_path / "s"),
    ])
    assert result.exit_code == 0, result.output
    rec = read_recording(tmp_path / "s")
    assert rec.meta["simulator"]["faults"]["drop"] == 0.1 and rec.meta["simulator"]["seed"] == 4
    assert rec.meta["link_stats"]["receiver"]["packets_lost"] > 0
    bad = CliRunner().invoke(app, ["capture", "--simulate", "--fault", "drop=2", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "--fault 'drop=2'" in bad.output and not (tmp_path / "b").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_close_the_session_cleanly(tmp_path, sig):
    out = tmp_path / "s"
    master, slave = os.openpty()  # the terminal the capture runs in: SIGHUP is its window closing
    proc = subprocess.Popen([sys.executable, "-m", "elltio", "capture", "--simulate", "--speed", "1",
                             "--duration", "60", "--out", str(out)], cwd=ROOT, stdout=slave, stderr=slave)
    os.close(slave)
    shown = threading.Event()  # set: the terminal stops showing what it gets
    screen = threading.Thread(target=_drain, args=(master, shown), daemon=True)
    screen.start()

    def calibrated():
        meta = json.loads((out / "session.json").read_text()) if (out / "session.json").exists() else {}
        return meta.get("calibration") is not None

    try:
        assert _wait(calibrated, 30.0)
        time.sleep(0.5)
        if sig == signal.SIGHUP:  # the window is closed: nobody reads, drawing fails from now on
            shown.set()
            screen.join()
            os.close(master)
        proc.send_signal(sig)
        proc.wait(10)
    finally:
        proc.kill()
        proc.wait()
        if sig != signal.SIGHUP:
            shown.set()
            screen.join()
            os.close(master)
    meta = json.loads((out / "session.json").read_text())
    assert meta["partial"] is False and meta["stopped"].endswith(f"({signal.Signals(sig).name})")
    assert read_recording(out).t.size == meta["samples_written"] > 100 and not (out / ".capture.lock").exists()


def _drain(fd, stop):
    """Read a pty master until ``stop`` (never after: the fd number may serve another pty then)."""
    import select

    while not stop.is_set():
        if select.select([fd], [], [], 0.05)[0]:
            try:
                os.read(fd, 65536)
            except OSError:
                return


def test_ctrl_c_during_the_calibration_window_refuses_to_calibrate(tmp_path):
    from elltio.pipeline.cli import app

    sim = make_sim(duration=60.0, speed=1.0, baud=115200)
    sim.start_when_opened(30.0)
    timer = threading.Timer(1.2, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        result = CliRunner().invoke(app, ["capture", "--port", sim.port, "--out", str(tmp_path / "s")])
    finally:
        timer.join()
        sim.stop()
    assert result.exit_code == 2
    assert "stopped" in result.stderr and "still window" in result.stderr and "no angles were written" in result.stderr
    meta = json.loads((tmp_path / "s" / "session.json").read_text())
    assert meta["calibration"] is None and meta["samples_written"] == 0 and meta["partial"] is False
    assert (tmp_path / "s" / "raw.bin").stat().st_size > 0


@pytest.mark.parametrize("args,word", [
    (["--baud", "999999999999"], "--baud"), (["--baud", "-1"], "--baud"), (["--baud", "0"], "--baud"),
    (["--baud", "7"], "--baud"), (["--baud", "12345"], "--baud"), (["--duration", "0"], "--duration"),
    (["--duration", "-5"], "--duration"), (["--duration", "nan"], "--duration"), (["--duration", "inf"], "--duration"),
])
def test_bad_input_exit_2_one_line_nothing_created(tmp_path, args, word):
    from elltio.pipeline.cli import app

    sim = make_sim(duration=2.0)
    try:
        result = CliRunner().invoke(app, ["capture", "--port", sim.port, *args, "--out", str(tmp_path / "s")])
    finally:
        sim.stop()
    assert result.exit_code == 2, result.output
    (line,) = result.stderr.strip().splitlines()
    assert word in line and not (tmp_path / "s").exists()
    simulated = CliRunner().invoke(app, ["capture", "--simulate", "--speed", "50", "--exercise", "exercise2",
                                         *args, "--out", str(tmp_path / "t")])
    assert simulated.exit_code == 2 and not (tmp_path / "t").exists()


def test_a_read_only_output_directory_exit_2_one_line_nothing_created():
    """As an unprivileged user (root writes anywhere): the tests running as root act as 'nobody'."""
    import shutil
    import tempfile

    from elltio.pipeline.cli import app

    base = Path(tempfile.mkdtemp(prefix="elltio-ro-"))
    os.chmod(base, 0o755)
    ro = base / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    as_nobody = os.geteuid() == 0
    (base / "file").write_text("")  # first as ourselves, up to the same check: every module is loaded
    warm = CliRunner().invoke(app, ["capture", "--simulate", "--out", str(base / "file")])
    assert warm.exit_code == 2 and "not a directory" in warm.output
    try:
        if as_nobody:
            os.seteuid(65534)
        result = CliRunner().invoke(app, ["capture", "--simulate", "--out", str(ro / "s")])
    finally:
        if as_nobody:
            os.seteuid(0)
        contents = list(ro.iterdir())
        shutil.rmtree(base)
    assert result.exit_code == 2, result.output
    (line,) = result.stderr.strip().splitlines()
    assert "--out" in line and "cannot write there" in line and contents == []
