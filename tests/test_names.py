"""One rule for the names elltio reads (patient IDs, session IDs, exercises): none reaches a path."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from elltio.capture.errors import SessionError
from elltio.capture.names import csv_cell, csv_text, validate_exercise, validate_name, validate_patient_id
from elltio.capture.session import Recording, read_meta, read_recording, write_session
from elltio.pipeline.batch import write_summary, write_table
from elltio.pipeline.cli import app

runner = CliRunner()
HOSTILE = ["../etc", "/../../escaped", "a/b", "a\\b", "..", "<script>alert(1)</script>", "=HYPERLINK(\"x\")",
           "+1", "-1", "@SUM(A1)", "0042", "", " P1", "Jane Doe", "x" * 65, "P1\n"]


@pytest.mark.parametrize("bad", HOSTILE + [42, 3.5, None, True, ["P1"], {"id": "P1"}])
def test_the_rule_refuses_paths_markup_formulas_numbers_and_names(bad):
    with pytest.raises(SessionError, match="pseudonymous token"):
        validate_patient_id(bad)
    with pytest.raises(SessionError, match="exercise name"):
        validate_exercise(bad, "--exercise")


@pytest.mark.parametrize("good", ["P0042", "P-A", "DEMO-01", "exercise1", "knee_flexion", "A" * 64])
def test_the_rule_accepts_pseudonymous_tokens(good):
    assert validate_name(good) == good


def _session(folder, **meta):
    rec = Recording("x", np.arange(3.0) * 0.01, {"knee": np.zeros(3)})
    write_session(folder, rec, {})
    doc = json.loads((folder / "session.json").read_text())
    doc.update(meta)
    (folder / "session.json").write_text(json.dumps(doc))
    return folder


@pytest.mark.parametrize("field, value", [("patient_id", "../../evil"), ("patient_id", 42),
                                          ("patient_id", "<script>x</script>"), ("exercise", "/../../escaped"),
                                          ("session_id", "=1+1")])
def test_session_json_names_are_checked_where_read(tmp_path, field, value):
    folder = _session(tmp_path / "s", **{field: value})
    with pytest.raises(SessionError) as info:
        read_meta(folder)
    assert "session.json" in str(info.value) and repr(field) in str(info.value)
    with pytest.raises(SessionError):
        read_recording(folder)


def test_write_session_refuses_a_bad_name_and_writes_nothing(tmp_path):
    rec = Recording("x", np.arange(3.0), {"knee": np.zeros(3)})
    with pytest.raises(SessionError, match="exercise name"):
        write_session(tmp_path / "s", rec, {"exercise": "../x"})
    assert not (tmp_path / "s" / "samples.csv").exists()


def test_fit_and_run_refuse_a_script_or_integer_patient_id_exit_2(tmp_path):
    for i, value in enumerate(["<script>alert(1)</script>", 7]):
        folder = _session(tmp_path / f"s{i}", patient_id=value)
        result = runner.invoke(app, ["fit", str(folder), "--json"])
        assert result.exit_code == 2, result.output
        assert "patient_id" in result.output and "pseudonymous" in result.output
        result = runner.invoke(app, ["run", "--session", str(folder), "--out", str(tmp_path / f"r{i}")])
        assert result.exit_code == 2 and "patient_id" in result.output, result.output
        assert not (tmp_path / f"r{i}").exists()


def test_capture_exercise_and_patient_never_become_a_path(tmp_path):
    out = tmp_path / "deep" / "out"
    out.mkdir(parents=True)
    (out / "other").mkdir()  # a folder of sessions: the new one's name would be built from the names
    result = runner.invoke(app, ["capture", "--port", str(tmp_path / "tty-none"), "--exercise", "/../../escaped",
                                 "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "--exercise" in result.output and "exercise name" in result.output
    result = runner.invoke(app, ["capture", "--simulate", "--exercise", "/../../escaped", "--out", str(out)])
    assert result.exit_code == 2, result.output
    result = runner.invoke(app, ["run", "--port", str(tmp_path / "tty-none"), "--patient", "<script>",
                                 "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "--patient" in result.output, result.output
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["deep", "other", "out"]


def test_replay_never_makes_a_directory_from_a_recorded_name(tmp_path):
    src = tmp_path / "a" / "b" / "session"
    src.mkdir(parents=True)
    (src / "raw.bin").write_bytes(b"\x7e\x00\x01\x00\xff")
    (src / "session.json").write_text(json.dumps({"patient_id": "../../../escaped", "exercise": "exercise1"}))
    out = tmp_path / "a" / "b" / "out"
    out.mkdir()
    (out / "x").mkdir()
    result = runner.invoke(app, ["replay", str(src / "raw.bin"), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "patient_id" in result.output
    assert not list(tmp_path.rglob("*escaped*"))


def test_batch_lists_a_session_with_a_hostile_id_and_writes_nothing_outside_out(tmp_path):
    root = tmp_path / "root"
    _session(root / "s0", patient_id="../../../evil")
    out = tmp_path / "o" / "batch"
    result = runner.invoke(app, ["batch", str(root), "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert "patient_id" in result.output and "not processed" in result.output
    assert not list(tmp_path.rglob("*evil*"))


def test_the_summary_builds_figure_names_from_valid_ids_only(tmp_path):
    frame = pd.DataFrame([{"patient_id": "../../evil", "session_id": "S1", "start": None, "exercise": "exercise1",
                           "joint": "knee", "rom_deg": 1.0, "speed_deg_per_min": 1.0, "hold_high_s": 0.0,
                           "rmse_deg": 0.1, "r2": 0.9, "verified": True, "track_rms_deg": 0.1}])
    with pytest.raises(SessionError, match="patient ID"):
        write_summary(tmp_path / "out", frame, [])
    assert not list(tmp_path.rglob("*evil*"))


def test_csv_tables_hold_no_formula(tmp_path):
    assert csv_cell("=cmd|' /C calc'!A0") == "'=cmd|' /C calc'!A0"
    assert [csv_cell(v) for v in ("+1", "-x", "@a", "P0042", -1.5, None)] == ["'+1", "'-x", "'@a", "P0042", -1.5, None]
    frame = pd.DataFrame({"patient_id": ["P1"], "source": ["=HYPERLINK(\"http://x\")"], "rom_deg": [-3.5]})
    path = write_table(tmp_path / "sessions.csv", frame)
    back = pd.read_csv(path)
    assert back["source"][0] == "'=HYPERLINK(\"http://x\")" and back["rom_deg"][0] == -3.5
    assert csv_text(pd.DataFrame({"@x": ["-1"]})).splitlines() == ["'@x", "'-1"]


def test_export_and_verify_check_the_names_of_a_fit_document(tmp_path):
    from elltio.fitting.model import PAPER_EXERCISES

    ex = PAPER_EXERCISES["exercise2"]
    joints = {j: {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "sat_low": p.sat_low, "sat_high": p.sat_high}
              for j, p in ex.items() if j in ("knee", "ankle")}
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"sessions": [{"session_id": "S1", "patient_id": "@cmd", "joints": joints}]}))
    for args in (["export", str(fit), "--out", str(tmp_path / "o")], ["verify", str(fit)]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert "sessions[0]: field 'patient_id': patient ID '@cmd'" in result.output
    assert not (tmp_path / "o").exists()
