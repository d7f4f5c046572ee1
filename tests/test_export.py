"""``elltio export``: the whole chain, the safety gate, atomic writes and bad input."""

import hashlib
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

import elltio.export.exporter as exporter
import elltio.export.firmware.tabledir as tabledir
from elltio.export.firmware.binfmt import read_bin, tables_from_json
from elltio.export.errors import InputError
from elltio.export.gate import GateFailure
from elltio.export.firmware.binfmt import load_table_reference
from elltio.fitting.model import PAPER_EXERCISES
from elltio.pipeline.cli import app

RUNNER = CliRunner()
PRESCRIPTION = ["--repetitions", "2", "--sets", "2", "--rest", "5"]


def _joint(p, **changes):
    p = p.with_(**changes)
    return {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0, "sat_low": p.sat_low,
            "sat_high": p.sat_high, "stderr": {}, "rmse": 0.01, "r2": 0.99, "cycles": {}, "cpm": {},
            "form": "intended"}


def _fit_doc(source, knee=None, ankle=None, session_id="S01"):
    ex = PAPER_EXERCISES["exercise2"]
    return {"session_id": session_id, "source": str(source),
            "joints": {"knee": knee or _joint(ex["knee"]), "ankle": ankle or _joint(ex["ankle"]),
                       "hip": {"static": True, "mean": 0.1}}}


@pytest.fixture()
def fit_file(tmp_path):
    session = tmp_path / "session"
    session.mkdir()
    (session / "samples.csv").write_text("t_s,knee_rad,ankle_rad\n0.0,0.0,0.0\n0.01,0.001,0.0\n")
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"sessions": [_fit_doc(session)]}))
    return path


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _leftovers(folder):
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


def test_export_writes_verified_tables_with_provenance(fit_file, tmp_path):
    out = tmp_path / "tables"
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(out), *PRESCRIPTION])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == sorted(exporter.FILES)
    doc = json.loads((out / "trajectory.json").read_text())
    prov = doc["provenance"]
    assert prov["fit_sha256"] == _sha(fit_file) and prov["session_id"] == "S01"
    assert prov["samples_sha256"] == _sha(tmp_path / "session" / "samples.csv")
    assert prov["fit_parameters"]["knee"]["B"] == PAPER_EXERCISES["exercise2"]["knee"].B
    assert doc["software_version"] and doc["limits_applied"]["motion"]["knee"]["max_velocity_deg_s"] == 40.0
    assert doc["verification"]["pass"] is True and doc["gate"]["pass"] is True
    assert doc["routine"]["sets"] == 2 and doc["routine"]["repetitions_per_set"] == 2
    for name in ("trajectory.h", "trajectory.c", "trajectory.bin"):
        assert doc["files"][name]["sha256"] == _sha(out / name)
    tables = read_bin(out / "trajectory.bin")
    assert np.array_equal(tables_from_json(doc["tables"]).data, tables.data)
    assert doc["memory_bytes"]["total"] <= 64 * 1024
    t, q, qd, qdd = load_table_reference(out)
    assert q.shape == (tables.total_ticks + 1, 2) and np.all(q[:, 0] >= 0.0)
    assert _leftovers(tmp_path) == []


def test_a_fit_leaving_the_comfort_range_is_refused_and_nothing_written(fit_file, tmp_path):
    wide = _joint(PAPER_EXERCISES["exercise2"]["knee"], B=0.9, C=0.6, sat_high=None)
    fit = tmp_path / "wide.json"
    fit.write_text(json.dumps({"sessions": [_fit_doc(tmp_path, knee=wide)]}))
    out = tmp_path / "tables"
    res = RUNNER.invoke(app, ["export", str(fit), "--out", str(out), *PRESCRIPTION])
    assert res.exit_code == 1
    assert "range of motion: knee q_d = 85.9" in res.output
    assert "above [comfort.knee] max_deg = 60 by 25.9" in res.output
    assert not out.exists() and _leftovers(tmp_path) == []


def test_a_refused_export_leaves_no_earlier_table_in_out(fit_file, tmp_path):
    """--out held the tables of an earlier export: after a refusal nothing there would pass verify."""
    out = tmp_path / "tables"
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(out), *PRESCRIPTION])
    assert res.exit_code == 0, res.output
    wide = _joint(PAPER_EXERCISES["exercise2"]["knee"], B=0.9, C=0.6, sat_high=None)
    fit = tmp_path / "wide.json"
    fit.write_text(json.dumps({"sessions": [_fit_doc(tmp_path, knee=wide)]}))
    res = RUNNER.invoke(app, ["export", str(fit), "--out", str(out), *PRESCRIPTION])
    assert res.exit_code == 1
    assert "the tables of an earlier export there were removed" in res.output
    assert not out.exists() and _leftovers(tmp_path) == []
    res = RUNNER.invoke(app, ["verify", str(out)])
    assert res.exit_code == 2


def test_a_too_fast_fit_is_refused_naming_the_limit(tmp_path):
    ex = PAPER_EXERCISES["exercise2"]
    fast = {j: _joint(ex[j], omega=2 * ex[j].omega) for j in ("knee", "ankle")}
    fit = tmp_path / "fast.json"
    fit.write_text(json.dumps({"sessions": [_fit_doc(tmp_path, **fast)]}))
    res = RUNNER.invoke(app, ["export", str(fit), "--out", str(tmp_path / "o"), *PRESCRIPTION])
    assert res.exit_code == 1
    assert "velocity: knee |qd_d| =" in res.output and "exceeds [motion.knee] max_velocity_deg_s = 40" in res.output
    assert not (tmp_path / "o").exists()


def test_memory_budget_is_enforced(fit_file, tmp_path):
    clinic = tmp_path / "clinic.toml"
    clinic.write_text("[limits.firmware]\nmemory_budget_kib = 4\n")
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o"), "--config", str(clinic)])
    assert res.exit_code == 1 and "memory: the tables take" in res.output and "over the budget of 4096 B" in res.output


def test_bad_input_exits_2_naming_file_and_field(fit_file, tmp_path):
    res = RUNNER.invoke(app, ["export", str(tmp_path / "nope.json"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "fit file not found" in res.output
    doc = json.loads(fit_file.read_text())
    del doc["sessions"][0]["joints"]["knee"]["omega"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    res = RUNNER.invoke(app, ["export", str(bad), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "sessions[0].joints.knee.omega: missing" in res.output
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"sessions": [_fit_doc(tmp_path), _fit_doc(tmp_path, session_id="S02")]}))
    res = RUNNER.invoke(app, ["export", str(two), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "pick one with --session" in res.output
    res = RUNNER.invoke(app, ["export", str(two), "--out", str(tmp_path / "o"), "--session", "S03"])
    assert res.exit_code == 2 and "neither a session ID nor an index" in res.output
    assert not (tmp_path / "o").exists()


def test_an_interrupted_write_leaves_no_table_and_keeps_the_previous_one(fit_file, tmp_path, monkeypatch):
    out = tmp_path / "tables"
    real = tabledir._write_file

    def failing(path, data):
        if path.name == "trajectory.json":  # the last file
            raise OSError("disk full (simulated)")
        real(path, data)

    monkeypatch.setattr(tabledir, "_write_file", failing)
    with pytest.raises(OSError, match="simulated"):
        exporter.export_routine(fit_file, out, repetitions=2)
    assert not out.exists() and _leftovers(tmp_path) == []
    monkeypatch.setattr(tabledir, "_write_file", real)
    exporter.export_routine(fit_file, out, repetitions=2)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    monkeypatch.setattr(tabledir, "_write_file", failing)
    with pytest.raises(OSError, match="simulated"):
        exporter.export_routine(fit_file, out, repetitions=3)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _leftovers(tmp_path) == []


def test_an_out_dir_with_other_files_is_not_replaced(fit_file, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(out), "--repetitions", "1"])
    assert res.exit_code == 2 and "holds other files" in res.output
    assert (out / "notes.txt").read_text() == "keep me"


def test_therapist_parameters_in_degrees_give_the_same_tables(fit_file, tmp_path):
    ex = PAPER_EXERCISES["exercise2"]
    lines = []
    for joint in ("knee", "ankle"):
        p = ex[joint]
        lines += [f"[{joint}]", f"B_deg = {math.degrees(p.B)!r}", f"C_deg = {math.degrees(p.C)!r}",
                  f"Ci_deg = {math.degrees(p.Ci)!r}", f"period_s = {2 * math.pi / p.omega!r}",
                  f"sat_high_deg = {math.degrees(p.sat_high)!r}"]
    params = tmp_path / "params.toml"
    params.write_text("\n".join(lines) + "\n")
    a = exporter.export_routine(fit_file, None, repetitions=1)
    b = exporter.export_routine(None, None, repetitions=1, params_file=params)
    assert b.document["provenance"]["params_sha256"] == _sha(params)
    assert np.max(np.abs(a.tables.data.astype(int) - b.tables.data.astype(int))) <= 1


def test_gate_failure_carries_every_failed_check(tmp_path):
    wide = _joint(PAPER_EXERCISES["exercise2"]["knee"], B=0.9, C=0.6, sat_high=None)
    fit = tmp_path / "wide.json"
    fit.write_text(json.dumps({"sessions": [_fit_doc(tmp_path, knee=wide)]}))
    with pytest.raises(GateFailure) as info:
        exporter.export_routine(fit, tmp_path / "o", repetitions=1)
    failures = info.value.report.failures
    assert any(f.startswith("range of motion: knee") for f in failures)
    assert failures[-1] == "closed-loop verification: not run (earlier checks failed)"


def test_cli_picks_a_session_by_index_and_prints_json(tmp_path):
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"sessions": [_fit_doc(tmp_path), _fit_doc(tmp_path, session_id="S02")]}))
    out = tmp_path / "o"
    res = RUNNER.invoke(app, ["export", str(two), "--out", str(out), "--session", "1", "--repetitions", "2", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["table_rate_hz"] == 100 and summary["gate"]["pass"] is True
    assert summary["memory_bytes"]["total"] == read_bin(out / "trajectory.bin").memory_bytes()["total"]
    assert json.loads((out / "trajectory.json").read_text())["provenance"]["session_id"] == "S02"


def test_a_malformed_parameter_file_names_the_field(tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("[knee]\nB_deg = 37\nC_deg = 25\nCi_deg = 0\nperiod_s = 6\nomega_rad_s = 1\n[ankle]\nB_deg = 1\n")
    res = RUNNER.invoke(app, ["export", "--params", str(params), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "[knee]: give exactly one of period_s and omega_rad_s" in res.output
    params.write_text("[knee]\nB_deg = 37\nC_deg = 25\nCi_deg = 0\nperiod_s = 6\n[ankle]\nB_deg = 1\nC_deg = 'x'\n")
    res = RUNNER.invoke(app, ["export", "--params", str(params), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "[ankle].Ci_deg: missing" in res.output
    res = RUNNER.invoke(app, ["export", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "exactly one" in res.output


def test_an_out_directory_that_cannot_be_written_is_bad_input(tmp_path):
    from elltio.export.exporter import check_out_dir

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(InputError, match="--out must be a directory"):
        check_out_dir(blocker)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="holds other files"):
        check_out_dir(tmp_path / "mine")
    assert check_out_dir(tmp_path / "new" / "table") == (tmp_path / "new").resolve()


def test_target_and_prefix_are_applied_recorded_and_reproducible(fit_file, tmp_path):
    out = tmp_path / "tables"
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(out), *PRESCRIPTION, "--target", "avr",
                              "--c-prefix", "knee_ex2", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["c_options"] == {"target": "avr", "prefix": "knee_ex2"}
    doc = json.loads((out / "trajectory.json").read_text())
    assert doc["c_options"] == {"target": "avr", "prefix": "knee_ex2"}
    header = (out / "trajectory.h").read_text()
    assert "#ifndef KNEE_EX2_H" in header and "int knee_ex2_eval(int joint" in header and "PROGMEM" in header
    assert doc["memory_bytes"]["largest_object"] <= 32767
    again = exporter.regenerate_c(read_bin(out / "trajectory.bin"), doc)
    assert set(again) == {"trajectory.h", "trajectory.c", "trajectory_bin.h", "trajectory_bin.c"}
    for name, data in again.items():
        assert data == (out / name).read_bytes(), name


def test_an_unknown_target_or_a_bad_prefix_is_refused_before_any_work(fit_file, tmp_path):
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o"), "--target", "z80"])
    assert res.exit_code == 2 and "unknown target 'z80'" in res.output and "portable" in res.output
    res = RUNNER.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o"), "--c-prefix", "9bad"])
    assert res.exit_code == 2 and "--c-prefix: '9bad' is not a C prefix" in res.output
    assert not (tmp_path / "o").exists()
