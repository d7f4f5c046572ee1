"""The verification simulates the right patient: the body travels from session.json to the report."""

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from elltio.capture.body import DEFAULT, FROM_COMMAND_LINE, FROM_SESSION, Body, check_fields, choose_body, session_body
from elltio.capture.demonstration import generate
from elltio.capture.errors import SessionError
from elltio.capture.session import TABLE1_BODY, Recording, read_recording, write_session
from elltio.fitting.session_fit import fit_recording
from elltio.pipeline.cli import app

runner = CliRunner()
FAST_CLINIC = "[verification.scenarios.monte_carlo]\npatients = 2\n"
#: A 120 kg, 1.85 m patient: Table 1's lengths scaled by 1.85 / 1.60, a waist for the weight.
SCALE = 1.85 / 1.60
HEAVY = {"mass_kg": 120.0, "height_m": 1.85, "knee_height_m": round(0.49 * SCALE, 3),
         "hip_height_m": round(0.91 * SCALE, 3), "foot_length_m": round(0.262 * SCALE, 3),
         "foot_width_m": round(0.098 * SCALE, 3), "waist_diameter_m": 1.10}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """The same demonstration of exercise 2 recorded for a 120 kg patient and for the paper's volunteer."""
    root = tmp_path_factory.mktemp("bodies")
    t, angles = generate("exercise2", seed=7, preroll_s=3.0)
    out = {}
    for name, body in (("heavy", HEAVY), ("paper", dict(TABLE1_BODY)), ("none", None)):
        meta = {"patient_id": f"P-{name}", "session_id": f"S-{name}", "exercise": "exercise2", "synthetic": True}
        if body is not None:
            meta["body"] = body
        out[name] = write_session(root / name, Recording("x", t, angles), meta)
    (root / "fast.toml").write_text(FAST_CLINIC)
    out["clinic"] = root / "fast.toml"
    return out


def _run(session, out, clinic, *extra):
    return runner.invoke(app, ["run", "--session", str(session), "--out", str(out), "--config", str(clinic), *extra])


def test_choosing_a_body_never_silently():
    recorded = Body.of(HEAVY, FROM_SESSION)
    assert choose_body(recorded, None, "s") is recorded
    assert choose_body(recorded, {"mass_kg": 120.0}, "s") is recorded  # the same value is no conflict
    with pytest.raises(SessionError, match="records a body .*mass_kg=120.*--body mass_kg=38 would simulate another"):
        choose_body(recorded, {"mass_kg": 38.0}, "s")
    given = choose_body(None, {"mass_kg": 70.0, "height_m": 1.75}, "s")
    assert given.source == FROM_COMMAND_LINE and given.values["mass_kg"] == 70.0
    assert "knee_height_m" in given.defaults and "Table 1 values for" in given.describe()
    default = choose_body(None, None, "s")
    assert default.source == DEFAULT and default.values == TABLE1_BODY and set(default.defaults) == set(TABLE1_BODY)
    assert default.describe().startswith("body simulated (default: the paper's volunteer (Table 1), none recorded)")


@pytest.mark.parametrize("body, fragment", [({"height_m": 1850}, "height_m: expected a value in [0.8, 2.3] m"),
                                            ({"mass_kg": float("nan")}, "mass_kg: expected a finite number"),
                                            ({"weight": 80}, "weight: unknown body parameter"),
                                            ({"mass_kg": "heavy"}, "mass_kg: expected a finite number")])
def test_a_malformed_body_is_refused_naming_the_field(body, fragment):
    with pytest.raises(SessionError) as info:
        session_body({"body": body}, "S/session.json")
    assert str(info.value).startswith("S/session.json: body.") and fragment in str(info.value)
    with pytest.raises(SessionError):
        check_fields(body, "--body")


def test_the_fit_document_carries_the_session_body(sessions):
    fit = fit_recording(read_recording(sessions["heavy"])).to_dict()
    assert fit["body"] == HEAVY and fit["body_source"] == FROM_SESSION and fit["body_defaults"] == []
    bare = fit_recording(read_recording(sessions["none"] / "samples.csv")).to_dict()
    assert bare["body"] == TABLE1_BODY and bare["body_source"] == DEFAULT


def test_a_heavy_patient_is_refused_where_the_paper_volunteer_passes(sessions, tmp_path):
    """The acceptance case: the same samples, two bodies; `elltio run` refuses the 120 kg patient."""
    heavy = _run(sessions["heavy"], tmp_path / "heavy", sessions["clinic"])
    assert heavy.exit_code == 1, heavy.output
    assert "body simulated (session.json): 120 kg, height 1.85 m, knee height 0.567 m" in heavy.output
    verification = json.loads((tmp_path / "heavy" / "verification.json").read_text())
    assert verification["simulation"]["patient"]["m1"] == pytest.approx(0.046 * 120 + 1.0)
    assert verification["body"]["body"] == HEAVY and verification["body"]["body_source"] == FROM_SESSION
    knee = verification["joints"]["knee"]
    assert knee["peak_torque_nm"] > knee["torque_limit_nm"] and not (tmp_path / "heavy" / "export").exists()
    fit = json.loads((tmp_path / "heavy" / "fit.json").read_text())["sessions"][0]
    assert fit["body"] == HEAVY and fit["body_source"] == FROM_SESSION
    page = (tmp_path / "heavy" / "report.html").read_text()
    assert "Patient simulated" in page and "Body simulated: <b>session.json</b>" in page and ">120<" in page

    paper = _run(sessions["paper"], tmp_path / "paper", sessions["clinic"])
    assert paper.exit_code == 0, paper.output
    assert "body simulated (session.json): 38 kg, height 1.6 m" in paper.output
    doc = json.loads((tmp_path / "paper" / "export" / "trajectory.json").read_text())
    assert doc["provenance"]["body"] == TABLE1_BODY and doc["provenance"]["body_source"] == FROM_SESSION
    assert doc["verification"]["simulation"]["patient"]["m1"] == pytest.approx(0.046 * 38 + 1.0)


def test_a_recording_without_a_body_says_so_everywhere(sessions, tmp_path):
    csv = sessions["none"] / "samples.csv"
    result = _run(csv, tmp_path / "default", sessions["clinic"])
    assert result.exit_code == 0, result.output
    assert f"body simulated ({DEFAULT})" in result.output
    doc = json.loads((tmp_path / "default" / "export" / "trajectory.json").read_text())
    assert doc["provenance"]["body_source"] == DEFAULT and doc["provenance"]["body"] == TABLE1_BODY
    page = (tmp_path / "default" / "report.html").read_text()
    assert "the recording has no body: the verification simulated the paper&#x27;s volunteer" in page
    fit = tmp_path / "default" / "fit.json"
    out = tmp_path / "table"
    exported = runner.invoke(app, ["export", str(fit), "--out", str(out), "--repetitions", "1",
                                   "--config", str(sessions["clinic"]), "--body", "mass_kg=45", "--body", "height_m=1.7"])
    assert exported.exit_code == 0, exported.output
    assert f"body simulated ({FROM_COMMAND_LINE}): 45 kg, height 1.7 m" in exported.output
    provenance = json.loads((out / "trajectory.json").read_text())["provenance"]
    assert provenance["body_source"] == FROM_COMMAND_LINE and provenance["body"]["mass_kg"] == 45.0
    assert "knee_height_m" in provenance["body_defaults"]
    verified = runner.invoke(app, ["verify", str(out), "--json", "--config", str(sessions["clinic"])])
    assert verified.exit_code == 0, verified.output
    assert f"body simulated ({FROM_COMMAND_LINE}): 45 kg" in verified.stderr
    assert json.loads(verified.stdout)["body"]["body"]["mass_kg"] == 45.0
    refused = runner.invoke(app, ["verify", str(out), "--body", "mass_kg=120", "--config", str(sessions["clinic"])])
    assert refused.exit_code == 2 and "would simulate another patient" in refused.output


def test_body_on_the_command_line_never_replaces_a_recorded_one(sessions, tmp_path):
    result = _run(sessions["heavy"], tmp_path / "o", sessions["clinic"], "--body", "mass_kg=38")
    assert result.exit_code == 2 and "records a body (session.json: mass_kg=120)" in result.output
    assert not (tmp_path / "o").exists()
    result = _run(sessions["none"], tmp_path / "o", sessions["clinic"], "--body", "mass_kg=38000")
    assert result.exit_code == 2 and "--body.mass_kg: expected a value in [10, 250] kg" in result.output


def test_batch_uses_each_session_body_and_body_for_those_without(tmp_path):
    t, angles = generate("exercise2", duration_s=40.0, seed=44)
    for name, body in (("a", HEAVY), ("b", None)):
        meta = {"patient_id": f"P-{name}", "session_id": f"S-{name}", "exercise": "exercise2"}
        write_session(tmp_path / "root" / name, Recording("x", t, angles), {**meta, **({"body": body} if body else {})})
    (tmp_path / "fast.toml").write_text(FAST_CLINIC)
    result = runner.invoke(app, ["batch", str(tmp_path / "root"), "--out", str(tmp_path / "out"),
                                 "--config", str(tmp_path / "fast.toml"), "--body", "mass_kg=50"])
    assert "body simulated (session.json): 1 session" in result.output
    assert f"body simulated ({FROM_COMMAND_LINE}): 1 session" in result.output
    rows = pd.read_csv(tmp_path / "out" / "sessions.csv").drop_duplicates("session_id").set_index("session_id")
    assert rows.loc["S-a", "body_mass_kg"] == 120.0 and rows.loc["S-a", "body_source"] == FROM_SESSION
    # the CSV guards a cell that a spreadsheet would read as a formula (a leading "-") with a "'"
    assert rows.loc["S-b", "body_mass_kg"] == 50.0 and rows.loc["S-b", "body_source"] == "'" + FROM_COMMAND_LINE
