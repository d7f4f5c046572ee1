"""Session recorder: files, fsync cadence, slow disk, recovery of a dead capture, never overwriting."""

import json
import threading
import time

import pytest

from elltio.capture.errors import SessionError
from elltio.capture.recorder import SessionRecorder, check_body, prepare_session_dir, recover_session
from elltio.capture.session import read_recording

ROWS = [(k * 0.01, 0.001 * k, -0.002 * k, 0.0) for k in range(300)]


def meta(**extra):
    return {"patient_id": "P001", "exercise": "exercise1", "body": {"mass_kg": 70.0}, **extra}


def test_session_is_partial_while_open_and_complete_after_close(tmp_path):
    rec = SessionRecorder(tmp_path / "s", meta()).open()
    rec.put_raw(b"\x7e\x00abc")
    rec.put_rows(ROWS)
    rec.update_meta(gaps=[{"t_s": 1.0, "samples_missing": 5}])
    time.sleep(0.8)  # at least one sync
    on_disk = json.loads((tmp_path / "s" / "session.json").read_text())
    assert on_disk["partial"] is True and on_disk["samples_written"] == 300
    assert on_disk["gaps"][0]["samples_missing"] == 5
    assert read_recording(tmp_path / "s").t.size == 300  # readable mid-capture
    final = rec.close(stopped="duration")
    assert final["partial"] is False and final["stopped"] == "duration"
    assert (tmp_path / "s" / "raw.bin").read_bytes() == b"\x7e\x00abc"
    r = read_recording(tmp_path / "s")
    assert r.meta["schema_version"] == 1 and r.meta["patient_id"] == "P001"
    assert r.angles["knee"][-1] == pytest.approx(-0.598)
    assert not (tmp_path / "s" / ".capture.lock").exists()


def test_slow_disk_never_blocks_the_producer(tmp_path):
    rec = SessionRecorder(tmp_path / "s", meta(), write_delay_s=0.3).open()
    worst = 0.0
    for k in range(200):  # 200 chunks in about a second while each write takes 0.3 s
        t = time.perf_counter()
        rec.put_raw(bytes([k % 256]) * 64)
        rec.put_rows(ROWS[k : k + 1])
        worst = max(worst, time.perf_counter() - t)
        time.sleep(0.005)
    assert worst < 0.05  # the queue absorbed it: the reader was never held up
    rec.close()
    assert (tmp_path / "s" / "raw.bin").stat().st_size == 200 * 64
    assert read_recording(tmp_path / "s").t.size == 200


def test_an_existing_session_is_never_overwritten(tmp_path):
    rec = SessionRecorder(tmp_path / "s", meta()).open()
    rec.put_rows(ROWS)
    rec.close()
    with pytest.raises(SessionError, match="never overwritten"):
        SessionRecorder(tmp_path / "s", meta())
    new, recovered = prepare_session_dir(tmp_path / "s")
    assert new != tmp_path / "s" and new.name.startswith("s-") and recovered == []
    assert prepare_session_dir(tmp_path / "fresh")[0] == tmp_path / "fresh"


def _dead_capture(directory):
    """A recorder whose process 'died': data written, lock released by the kernel, never closed."""
    rec = SessionRecorder(directory, meta()).open()
    rec.put_rows(ROWS)
    time.sleep(0.7)
    rec._q.put(None)
    rec._thread.join()
    rec._lock_fh.close()  # what the kernel does to the flock of a killed process
    with open(directory / "samples.csv", "ab") as fh:
        fh.write(b"3.000000,0.1")  # a torn last line
    return rec


def test_recovery_marks_the_session_and_cuts_a_torn_line(tmp_path):
    _dead_capture(tmp_path / "s")
    new, recovered = prepare_session_dir(tmp_path / "s")
    assert recovered == [tmp_path / "s"] and new != tmp_path / "s"
    r = read_recording(tmp_path / "s")
    assert r.t.size == 300
    assert r.meta["partial"] is True and r.meta["recovered"]["torn_bytes_cut"] == len(b"3.000000,0.1")
    assert recover_session(tmp_path / "s") is None  # once only


def test_recovery_in_a_folder_of_sessions(tmp_path):
    _dead_capture(tmp_path / "all" / "P001-a")
    new, recovered = prepare_session_dir(tmp_path / "all", "P001", "exercise1")
    assert recovered == [tmp_path / "all" / "P001-a"]
    assert new.parent == tmp_path / "all" and new.name.startswith("P001-exercise1-")


def test_a_live_session_is_not_recovered(tmp_path):
    rec = SessionRecorder(tmp_path / "s", meta()).open()
    with pytest.raises(SessionError, match="still writing"):
        recover_session(tmp_path / "s")
    rec.close()


def test_body_parameters_are_checked():
    assert check_body({"height_m": 1.7, "foot_width_m": "0.1"}) == {"height_m": 1.7, "foot_width_m": 0.1}
    with pytest.raises(SessionError, match="'weight'"):
        check_body({"weight": 70})
    with pytest.raises(SessionError, match="positive"):
        check_body({"mass_kg": -1})


def test_patient_id_must_be_pseudonymous(tmp_path):
    with pytest.raises(SessionError, match="never a name"):
        SessionRecorder(tmp_path / "s", {"patient_id": "Jane Doe"})


def test_writer_thread_is_not_the_caller(tmp_path):
    rec = SessionRecorder(tmp_path / "s", meta()).open()
    assert rec._thread.name == "elltio-writer" and rec._thread is not threading.current_thread()
    rec.close()
