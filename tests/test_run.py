"""Orchestration: a recorded session, a brace on a real pty, and a batch followed per patient."""

import json

import pandas as pd
import pytest

from elltio.capture.demonstration import generate
from elltio.capture.errors import LinkError, SessionError
from elltio.capture.session import Recording, write_session
from elltio.pipeline.batch import find_sessions, run_batch
from elltio.pipeline.errors import PipelineError
from elltio.pipeline.run import process_session, run_port, run_session


def _write(folder, exercise, seed, duration, patient, start, **extra):
    t, angles = generate(exercise, duration_s=duration, seed=seed, preroll_s=3.0)
    meta = {"patient_id": patient, "exercise": exercise, "synthetic": True, "start_utc": start, **extra}
    return write_session(folder, Recording("x", t, angles), meta)


@pytest.fixture(scope="module")
def clinic(tmp_path_factory):
    """Two patients (three and two sessions of exercise 1) on different dates, written out of order.

    Exercise 1 (period 44 s, 140 s: three cycles): its warm-up stays inside the comfort range.
    """
    root = tmp_path_factory.mktemp("clinic")
    plan = [("P-A", "2026-03-10T10:00:00Z", 1), ("P-A", "2026-03-01T10:00:00Z", 2), ("P-A", "2026-03-20T10:00:00Z", 3),
            ("P-B", "2026-04-02T10:00:00Z", 4), ("P-B", "2026-04-09T10:00:00Z", 5)]
    for i, (patient, start, seed) in enumerate(plan):
        _write(root / patient / f"s{i}", "exercise1", seed, 140.0, patient, start, session_id=f"{patient}-{i}")
    return root


FAST_CLINIC = "[verification.scenarios.monte_carlo]\npatients = 2\n"


@pytest.fixture()
def fast_config(tmp_path):
    """A clinic file that only shortens the Monte-Carlo scenario (2 patients instead of 20)."""
    path = tmp_path / "fast.toml"
    path.write_text(FAST_CLINIC)
    return path


@pytest.fixture()
def tight_config(tmp_path):
    path = tmp_path / "tight.toml"
    path.write_text(FAST_CLINIC + "[verification]\nrms_max_deg = 1e-9\n")
    return path


def test_run_session_fits_exports_verifies_and_reports(clinic, tmp_path, fast_config):
    res = run_session(clinic / "P-A" / "s0", tmp_path / "out", config_file=fast_config)
    assert res.passed, res.reasons
    assert res.reasons == []
    assert res.report == tmp_path / "out" / "report.html" and res.report.exists()
    knee = res.fit["joints"]["knee"]
    assert knee["omega"] == pytest.approx(2 * 3.14159265 / 44.0, rel=0.08)
    assert res.verification["pass"] is True
    assert res.verification["joints"]["knee"]["rms_deg"] < 1.0
    assert set(res.timings_s) == {"fit", "export_and_verify", "report"}
    assert res.export_dir is not None and (res.export_dir / "trajectory.json").exists()
    routine = json.loads((res.export_dir / "trajectory.json").read_text())["routine"]
    assert (routine["repetitions_per_set"], routine["sets"], routine["rest_s"]) == (15, 3, 30.0)  # the paper's


def test_a_verification_failure_is_a_result_with_reasons(clinic, tmp_path, tight_config):
    res = run_session(clinic / "P-A" / "s0", tmp_path / "out", config_file=tight_config, prescription=(2, 1, 30.0))
    assert not res.passed
    assert res.reasons and any("rms" in r.lower() for r in res.reasons)
    assert res.verification["pass"] is False
    assert "FAIL" in res.report.read_text()


def test_bad_session_raises_the_session_error(tmp_path):
    with pytest.raises(SessionError, match="no such session"):
        process_session(tmp_path / "nothing", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_run_port_records_a_brace_on_a_real_pty_then_runs_the_flow(tmp_path, fast_config):
    from elltio.capture.simulator import BraceSimulator

    sim = BraceSimulator.from_exercise("exercise2", 25.0, speed=25.0, seed=8, baud=2_000_000)
    try:
        res = run_port(sim.port, tmp_path / "out", duration_s=6.0, patient_id="P-PTY", exercise="exercise2",
                       config_file=fast_config, prescription=(2, 1, 30.0),
                       capture_options={"on_started": sim.start, "live": False, "brace": "0013a200-40a1b2c3",
                                        "stop": lambda: sim.done.is_set()})
    finally:
        sim.stop()
    meta = json.loads((tmp_path / "out" / "session" / "session.json").read_text())
    assert meta["brace_address"] == "0013A20040A1B2C3"  # bound to the brace given with --brace
    assert meta["patient_id"] == "P-PTY" and (tmp_path / "out" / "session" / "raw.bin").stat().st_size > 0
    assert res.fit["joints"]["knee"]["cycles"]["n_cycles"] >= 2
    assert res.report.exists()


def test_run_port_on_a_missing_port_is_a_link_error(tmp_path):
    with pytest.raises(LinkError):
        run_port(str(tmp_path / "no-such-tty"), tmp_path / "out", duration_s=0.5)


def test_find_sessions(clinic, tmp_path):
    assert len(find_sessions(clinic)) == 5
    with pytest.raises(PipelineError, match="no session"):
        find_sessions(tmp_path)


def test_batch_follows_each_patient_over_the_dates(clinic, tmp_path, fast_config):
    broken = tmp_path / "root"
    broken.mkdir()
    bad = broken / "bad"
    bad.mkdir()
    (bad / "session.json").write_text("{}")
    (bad / "samples.csv").write_text("t_s,knee_rad\n0,1\n")
    calls = []
    res = run_batch(clinic, tmp_path / "b", table_format="parquet", workers=2, config_file=fast_config,
                    progress=lambda d, n: calls.append((d, n)))
    assert calls[-1] == (5, 5)
    frame = pd.read_parquet(res.table)
    assert set(frame["joint"]) == {"knee", "ankle"} and len(frame) == 10
    assert frame["verified"].dtype == bool
    failed = {str(p) for p in res.failed_checks}
    assert {src for src, ok in zip(frame["source"], frame["verified"]) if not ok} == failed
    assert res.ok == (not failed) and res.failures == []
    assert (frame["track_rms_deg"] > 0).all()
    a = frame[(frame.patient_id == "P-A") & (frame.joint == "knee")].sort_values("start")
    assert list(a["session_id"]) == ["P-A-1", "P-A-0", "P-A-2"]
    assert (a["rom_deg"] > 30).all() and (a["speed_deg_per_min"] > 0).all() and (a["rmse_deg"] > 0).all()
    html = res.summary.read_text()
    assert "patient P-A" in html and "patient P-B" in html and html.count("data:image/png;base64,") == 2
    assert sorted(p.name for p in (tmp_path / "b" / "figures").iterdir()) == ["patient_P-A.png", "patient_P-B.png"]
    res2 = run_batch(broken, tmp_path / "b2", verify=False)
    assert not res2.ok and res2.failures and "bad" in res2.failures[0][0]
    assert pd.read_csv(res2.table).empty


def test_batch_with_a_tight_threshold_reports_failed_checks(clinic, tmp_path, tight_config):
    res = run_batch(clinic / "P-B", tmp_path / "b", config_file=tight_config, workers=1)
    assert len(res.failed_checks) == 2 and not res.ok
    assert not pd.read_csv(res.table)["verified"].any()
