"""From a real demonstration to a routine: identifiable quantities only, one-joint exercises, refusals as verdicts.

Real recordings (data/real/, see data/README.md): an OpenCap squat and a gait2392 walking trial.
"""

import hashlib
import json
import re
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from elltio.capture.demonstration import generate
from elltio.capture.session import Recording, read_recording, write_session
from elltio.export.gate import _limit_failures
from elltio.export.routine.motion import motion_limits
from elltio.fitting.model import PAPER_EXERCISES
from elltio.fitting.session_fit import fit_recording
from elltio.pipeline.cli import app

RUNNER = CliRunner()
REAL = Path(__file__).resolve().parent.parent / "data" / "real"
#: Two patients in the Monte-Carlo instead of 20: the tests' own speed, nothing else changed.
FAST = "[verification.scenarios.monte_carlo]\npatients = 2\n"


def _write_fit(path, session):
    path.write_text(json.dumps({"sessions": [session]}))
    return path


@pytest.fixture(scope="module")
def squat_fit(tmp_path_factory):
    fit = fit_recording(read_recording(REAL / "opencap_squats.mot")).to_dict()
    return _write_fit(tmp_path_factory.mktemp("squat") / "fit.json", fit)


@pytest.fixture()
def fast(tmp_path):
    path = tmp_path / "fast.toml"
    path.write_text(FAST)
    return path


def _lead(output):
    """The refusal's lines before its details (after the line naming the body simulated)."""
    lines = [x for x in output.splitlines() if not x.startswith("body simulated")]
    return lines[:lines.index(next(x for x in lines if x.startswith("details")))] if any(
        x.startswith("details") for x in lines) else lines


def test_a_real_squat_is_refused_with_a_verdict_a_clinician_reads(squat_fit, tmp_path):
    out = tmp_path / "tables"
    res = RUNNER.invoke(app, ["export", str(squat_fit), "--out", str(out)])
    assert res.exit_code == 1, res.output
    lead = _lead(res.output)
    assert 2 <= len(lead) <= 5, res.output
    assert lead[0] == ("elltio: export refused, nothing written: the exoskeleton must not reproduce this "
                       "demonstration (4 limits broken)")
    knee_range, knee_speed, ankle_range = lead[1], lead[2], lead[3]
    # the numbers are the fit's (about 86 deg at the knee, 165 deg/s, 25 deg at the ankle); the wording is fixed
    assert re.match(r"  knee range: reaches 8\d\.\d deg, 2\d\.\d deg above its comfort limit of 60 deg, "
                    r"first at 0\.0 s of the demonstration; would pass with the range reduced to 1\d to 60 deg "
                    r"\(demonstrated 1\d to 8\d deg\)", knee_range), knee_range
    assert re.match(r"  knee speed: moves at 1[67]\d deg/s against its limit of 40 deg/s", knee_speed), knee_speed
    assert re.search(r"would pass about 5\.\d times slower \(a period of 8\.\d s instead of 1\.\d s\)", knee_speed)
    assert re.match(r"  ankle range: reaches 2\d\.\d deg, 2\d\.\d deg above its comfort limit of 2 deg", ankle_range)
    assert "N m" not in "\n".join(lead) and "by 0.000" not in res.output  # no torque numbers, no rounding
    assert "velocity: knee |qd_d| = 16" in res.output  # the details follow, on the routine's clock
    assert not out.exists()


def test_the_squats_closed_loop_is_a_verdict_not_a_torque_number(squat_fit, tmp_path):
    from elltio.capture.config import load_config
    from elltio.pipeline.checks import export_and_verify

    fit = json.loads(Path(squat_fit).read_text())["sessions"][0]
    checked = export_and_verify(fit, tmp_path / "export", load_config(), (2, 1, 10.0), fit_file=squat_fit)
    assert not checked.passed and len(checked.reasons) == 4 and checked.export_dir is None
    loop = [d for d in checked.details if d.startswith("closed loop")]
    assert loop and loop[0].startswith("closed loop: the controller cannot track this routine (")
    assert not any("e+0" in d or "N m" in d for d in checked.details)


def test_rounding_does_not_break_a_limit():
    limits = motion_limits()
    t = np.arange(5) * 0.01
    q = np.array([0.0, -1e-17, -2e-9, 0.0, 0.0])  # a knee at rest on its comfort range's lower end
    zero = np.zeros(5)
    assert _limit_failures("knee", t, q, zero, zero, (zero, t), limits, {}, (2.0**-15, 0, 0, 0)) == []
    q[2] = -1e-3  # a real excursion is still one
    got = _limit_failures("knee", t, q, zero, zero, (zero, t), limits, {}, (2.0**-15, 0, 0, 0))
    assert got == ["range of motion: knee q_d = -0.057 deg at t = 0.020 s is below [comfort.knee] min_deg = 0 "
                   "by 0.057 deg"]


def test_walking_is_a_failed_check_with_a_report_not_bad_input(tmp_path, fast):
    out = tmp_path / "walk"
    res = RUNNER.invoke(app, ["run", "--session", str(REAL / "gait2392_walk.mot"), "--out", str(out),
                              "--config", str(fast)])
    assert res.exit_code == 1, res.output
    assert "finite differences" not in res.output and "differ by" not in res.output
    head = res.output.splitlines()[0]
    assert head.startswith("walk: FAIL: export refused, nothing written:")
    assert len([x for x in res.output.splitlines() if x.startswith("  - ")]) <= 4
    report = (out / "report.html").read_text(encoding="utf-8")
    assert "the recording" in report and "the paper&#x27;s model fitted to it" in report
    assert "highest angle (deg)" in report and not (out / "export").exists()


def _fit_doc(**joints):
    ex = PAPER_EXERCISES["exercise2"]
    base = {j: {"B": ex[j].B, "C": ex[j].C, "Ci": 0.0, "omega": ex[j].omega, "t_shift": 0.0, "sat_low": None,
                "sat_high": ex[j].sat_high, "form": "intended", "stderr": {"omega": 2e-3}} for j in ("knee", "ankle")}
    base.update(joints)
    return {"session_id": "S1", "source": "nowhere", "joints": {k: v for k, v in base.items() if v is not None}}


def test_a_demonstration_the_model_does_not_describe_is_exit_1_saying_why(tmp_path):
    doc = _fit_doc()
    doc["joints"]["knee"]["verdict"] = "does not describe"
    doc["joints"]["knee"]["verdict_reason"] = "two flexions per stride: a gait cycle, not one sine"
    res = RUNNER.invoke(app, ["export", str(_write_fit(tmp_path / "f.json", doc)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1, res.output
    assert _lead(res.output)[:2] == [
        "elltio: export refused, nothing written: the paper's model does not describe this demonstration",
        "  knee: the paper's model does not describe this demonstration: two flexions per stride: a gait cycle, "
        "not one sine"]
    doc = _fit_doc()
    doc["joints"]["ankle"]["omega"] *= 2  # the ankle at twice the knee's rhythm
    res = RUNNER.invoke(app, ["export", str(_write_fit(tmp_path / "g.json", doc)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1, res.output
    assert "knee and ankle do not move at one common rhythm: the knee repeats every 6.16 s, the ankle every " \
           "3.08 s (ratio 2.00)" in res.output
    assert not (tmp_path / "o").exists()


def _export_bytes(fit_path, out):
    res = RUNNER.invoke(app, ["export", str(fit_path), "--out", str(out), "--repetitions", "3", "--sets", "2",
                              "--rest", "10"])
    assert res.exit_code == 0, res.output
    return {n: hashlib.sha256((out / n).read_bytes()).hexdigest() for n in ("trajectory.h", "trajectory.c",
                                                                           "trajectory.bin")}, res.output


def test_shifting_the_knees_t_shift_by_ten_periods_gives_the_same_routine_and_tables(tmp_path):
    doc = _fit_doc()
    doc["joints"]["knee"]["t_shift"], doc["joints"]["ankle"]["t_shift"] = 37.7, 1.14
    a, said_a = _export_bytes(_write_fit(tmp_path / "a.json", doc), tmp_path / "a")
    doc["joints"]["knee"]["t_shift"] += 10 * 2 * math.pi / doc["joints"]["knee"]["omega"]
    b, said_b = _export_bytes(_write_fit(tmp_path / "b.json", doc), tmp_path / "b")
    assert a == b and said_a.replace("/a:", "/b:").splitlines()[0] == said_b.splitlines()[0]
    ra = json.loads((tmp_path / "a" / "trajectory.json").read_text())
    rb = json.loads((tmp_path / "b" / "trajectory.json").read_text())
    assert ra["routine"] == rb["routine"] and ra["tables"] == rb["tables"]
    assert ra["routine"]["duration_s"] < 100.0  # no joint waits 36 s for the other


@pytest.mark.parametrize("ankle, held_deg, says", [
    (None, 0.0, "ankle: not demonstrated (not in the recording): held at its rest pose 0.0 deg"),
    ({"static": True, "mean": math.radians(10.0), "std": 0.001, "reason": "does not move"}, 1.8,
     "its recorded mean 10.0 deg is outside the comfort range [-14, 2] deg: held at 1.8 deg"),
])
def test_a_knee_only_fit_exports_and_verifies_with_the_ankle_held(tmp_path, fast, ankle, held_deg, says):
    doc = _fit_doc(ankle=ankle)
    fit = _write_fit(tmp_path / "fit.json", doc)
    out = tmp_path / "tables"
    res = RUNNER.invoke(app, ["export", str(fit), "--out", str(out), "--repetitions", "2", "--config", str(fast)])
    assert res.exit_code == 0, res.output
    assert says in res.output
    routine = json.loads((out / "trajectory.json").read_text())["routine"]
    assert routine["held"]["ankle"]["angle_deg"] == pytest.approx(held_deg)
    assert any(says in a for a in routine["adjustments"])
    for target in (out, fit):  # the closed loop runs with both joints, on the table and on the fit
        res = RUNNER.invoke(app, ["verify", str(target), "--config", str(fast)])
        assert res.exit_code == 0, res.output
        lines = res.output.splitlines()
        header = next(i for i, x in enumerate(lines) if x.startswith("joint "))
        assert lines[header + 1].startswith("knee") and lines[header + 2].startswith("ankle")


def test_a_knee_only_recording_runs_through_and_says_the_ankle_is_held(tmp_path, fast):
    t, angles = generate("exercise2", duration_s=40.0, seed=3, preroll_s=2.0)
    angles["ankle"] = np.full_like(t, math.radians(-5.0)) + 0.002 * np.sin(7.0 * t)  # a still ankle
    session = write_session(tmp_path / "s", Recording("x", t, angles), {"patient_id": "P1", "synthetic": True})
    res = RUNNER.invoke(app, ["run", "--session", str(session), "--out", str(tmp_path / "o"), "--config", str(fast),
                              "--repetitions", "2"])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "o" / "export" / "trajectory.json").read_text())
    held = doc["routine"]["held"]["ankle"]
    assert held["angle_deg"] == pytest.approx(held["recorded_mean_deg"]) == pytest.approx(-5.0, abs=0.05)
    report = (tmp_path / "o" / "report.html").read_text(encoding="utf-8")
    assert "ankle: did not move" in report and "held at its recorded mean -5.0 deg" in report


def test_run_leaves_nothing_behind_when_it_exits_2(tmp_path):
    t, angles = generate("exercise2", duration_s=30.0, seed=4, preroll_s=2.0)
    session = write_session(tmp_path / "s", Recording("x", t, angles), {"patient_id": "P1", "synthetic": True})
    out = tmp_path / "o"
    res = RUNNER.invoke(app, ["run", "--session", str(session), "--out", str(out), "--repetitions", "0"])
    assert res.exit_code == 2 and "repetitions per set: expected a whole number from 1 to 65535" in res.output
    assert not out.exists()
    out.mkdir()
    (out / "mine.txt").write_text("kept")
    res = RUNNER.invoke(app, ["run", "--session", str(session), "--out", str(out), "--repetitions", "0"])
    assert res.exit_code == 2 and sorted(p.name for p in out.iterdir()) == ["mine.txt"]


def test_the_fits_verdict_leads_the_refusal_and_the_report_shows_recording_and_fit(tmp_path):
    """The fitting stage's per-joint verdict (joints.<joint>.verdict) is consumed; a missing one is unknown."""
    from elltio.capture.config import load_config
    from elltio.pipeline.checks import export_and_verify
    from elltio.pipeline.report import SessionReport, write_session_report

    rec = read_recording(REAL / "gait2392_walk.mot")
    fit = fit_recording(rec).to_dict()
    for joint in ("knee", "ankle"):
        fit["joints"][joint].update(verdict="does not describe", verdict_reason=(
            f"The paper's model does not describe this {joint}: two bumps per cycle"))
    fit_file = _write_fit(tmp_path / "fit.json", fit)
    checked = export_and_verify(fit, tmp_path / "export", load_config(), (2, 1, 10.0), fit_file=fit_file)
    assert not checked.passed and not checked.described and checked.verification is None
    assert checked.headline.endswith("the paper's model does not describe this demonstration")
    assert checked.reasons == ["knee: The paper's model does not describe this knee: two bumps per cycle",
                               "ankle: The paper's model does not describe this ankle: two bumps per cycle"]
    res = RUNNER.invoke(app, ["verify", str(fit_file)])
    assert res.exit_code == 1 and res.output.startswith("FAIL: knee: The paper's model does not describe")
    page = write_session_report(tmp_path, SessionReport(rec, fit, None, {}, None, False, checked.reasons,
                                                         checked.headline, checked.details, False))
    html = page.read_text(encoding="utf-8")
    assert "no routine is built from it and nothing is simulated" in html and "highest angle (deg)" in html
    assert "two bumps per cycle" in html


def test_a_joint_that_moved_but_could_not_be_fitted_is_not_held(tmp_path):
    doc = _fit_doc(ankle={"static": True, "mean": 0.1, "std": 0.2, "moving": True, "verdict": "does not describe",
                          "verdict_reason": "The ankle moves but the paper's model could not be fitted"})
    res = RUNNER.invoke(app, ["export", str(_write_fit(tmp_path / "f.json", doc)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 1 and ("ankle: the paper's model does not describe this demonstration: The ankle moves "
                                   "but the paper's model could not be fitted") in res.output
