"""elltio fit through typer's CliRunner: recovery, outputs, every bad input, a broken batch."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from elltio.capture.demonstration import generate
from elltio.capture.session import Recording, write_session
from elltio.pipeline.cli import app

runner = CliRunner()


def frame(duration=40.0, seed=50, exercise="exercise2", **kw):
    t, angles = generate(exercise, duration_s=duration, seed=seed, **kw)
    return Recording("x", t, angles).to_frame()


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A steady exercise 2 session (60 s, no human drift: the truth is the paper's)."""
    folder = tmp_path_factory.mktemp("cli") / "steady"
    t, angles = generate("exercise2", duration_s=60.0, seed=51, freq_drift=0.0, amp_drift=0.0)
    write_session(folder, Recording(str(folder), t, angles),
                  {"session_id": "steady", "patient_id": "P0100", "exercise": "exercise2", "synthetic": True})
    return folder


def invoke(*args):
    return runner.invoke(app, ["fit", *map(str, args)])


def test_recovery_through_the_cli(session):
    res = invoke(session, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["failures"] == [] and len(doc["sessions"]) == 1
    s = doc["sessions"][0]
    assert s["patient_id"] == "P0100" and s["synthetic"] is True
    assert s["joints"]["hip"]["static"] is True
    knee, ankle = s["joints"]["knee"], s["joints"]["ankle"]
    assert knee["omega"] == pytest.approx(2 * math.pi / 6.155, rel=3e-3)
    assert knee["B"] == pytest.approx(0.65, abs=0.03) and knee["C"] == pytest.approx(0.45, abs=0.03)
    assert knee["sat_high"] == pytest.approx(math.radians(60.0), abs=0.01)
    assert ankle["sat_high"] == pytest.approx(math.radians(2.0), abs=0.01)
    assert ankle["C"] == pytest.approx(0.25, abs=0.02)
    for key in ("stderr", "rmse", "r2", "cycles", "cpm", "comparison"):
        assert key in knee


def test_table_json_csv_and_parquet_outputs(session, tmp_path):
    res = invoke(session, "--joints", "knee,ankle", "--form", "paper", "--out", tmp_path / "r.csv")
    assert res.exit_code == 0, res.output
    assert "B_deg" in res.stdout and "knee" in res.stdout and "noise floor" in res.stdout
    rows = pd.read_csv(tmp_path / "r.csv")
    assert list(rows["joint"]) == ["knee", "ankle"] and set(rows["form"]) == {"paper"}
    assert {"B_rad", "omega_rad_s", "period_s", "rmse_rad", "cpm_rom_span_deg", "period_cv"} <= set(rows.columns)
    assert invoke(session, "--out", tmp_path / "r.parquet").exit_code == 0
    table = pd.read_parquet(tmp_path / "r.parquet")
    assert list(table["joint"]) == ["hip", "knee", "ankle"] and table["static"].tolist() == [True, False, False]
    assert invoke(session, "--out", tmp_path / "r.json").exit_code == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["sessions"][0]["joints"]["knee"]["omega"] == pytest.approx(table["omega_rad_s"][1])


def _write(path, text):
    path.write_text(text)
    return path


def bad_inputs(tmp):
    """(file, words the message must hold) for every bad input of the contract."""
    good = frame()
    cases = {}
    f = good.copy(); f.loc[100, "knee_rad"] = np.nan
    cases["nan.csv"] = (f.to_csv(index=False), ["'knee_rad'", "row 102", "expected a finite number"])
    f = good.copy(); f["ankle_rad"] = f["ankle_rad"].astype(object); f.loc[7, "ankle_rad"] = "inf"
    cases["inf.csv"] = (f.to_csv(index=False), ["'ankle_rad'", "row 9", "expected a finite number", "inf"])
    f = good.copy(); f.loc[50, "t_s"] = f.loc[49, "t_s"]
    cases["time.csv"] = (f.to_csv(index=False), ["'t_s'", "row 52", "time must increase"])
    f = good.copy(); f["knee_rad"] = np.degrees(f["knee_rad"])
    cases["degrees.csv"] = (f.to_csv(index=False), ["'knee_rad'", "look like degrees", "expected radians"])
    cases["no_time.csv"] = (good.drop(columns="t_s").to_csv(index=False), ["missing column 't_s'", "seconds"])
    cases["no_angle.csv"] = (good[["t_s"]].to_csv(index=False), ["no angle column", "expected", "knee_rad"])
    cases["empty.csv"] = ("", ["empty file", "expected a header", "'t_s'"])
    cases["header.csv"] = ("t_s,knee_rad\n", ["'t_s'", "no samples", "expected at least 2 rows"])
    text = good.to_csv(index=False)
    cases["truncated.csv"] = (text[: len(text) // 3].rsplit(",", 1)[0], ["_rad'", "expected a finite number", "truncated"])
    out = [(_write(tmp / name, body), words, []) for name, (body, words) in cases.items()]
    still = good.copy(); still["hip_rad"] = 0.0
    out.append((_write(tmp / "still_hip.csv", still.to_csv(index=False)),
                ["'hip_rad'", "expected a moving joint", "constant"], ["--joints", "hip,knee"]))
    out.append((tmp / "missing.csv", ["no such session directory or CSV file"], []))
    return out


def test_every_bad_input_is_one_clear_line_exit_2_nothing_written(tmp_path):
    for path, words, extra in bad_inputs(tmp_path):
        out = tmp_path / f"{path.stem}.json"
        res = invoke(path, "--out", out, *extra)
        assert res.exit_code == 2, (path.name, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("elltio: error: "), (path.name, res.stderr)
        assert str(path) in lines[0], (path.name, lines[0])  # names the file
        for word in words:
            assert word in lines[0], (path.name, word, lines[0])
        assert "Traceback" not in res.output
        assert not out.exists(), path.name  # nothing written
        assert res.stdout == ""


def test_a_recording_too_short_to_fit_is_a_failed_check_exit_1(tmp_path):
    path = _write(tmp_path / "short.csv", frame(duration=60.0, exercise="exercise1").to_csv(index=False))
    out = tmp_path / "short.json"
    res = invoke(path, "--out", out)
    assert res.exit_code == 1, res.output  # well-formed: not bad input (2), a check that failed
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], res.stderr
    for word in ("_rad'", "found 1.", "cycles", "need at least 2"):
        assert word in lines[0], (word, lines[0])
    assert not out.exists() and res.stdout == ""


def test_a_real_recording_through_the_cli(tmp_path):
    real = Path(__file__).resolve().parent.parent / "data" / "real"
    res = invoke(real / "gait2392_walk.mot", "--json", "--side", "l", "--out", tmp_path / "fit.json")
    assert res.exit_code == 0, res.output
    knee = json.loads(res.stdout)["sessions"][0]["joints"]["knee"]
    assert 2 * math.pi / knee["omega"] == pytest.approx(1.22, rel=0.05)  # the stride, not half of it
    assert knee["verdict"] == "does not describe" and "two bumps" in knee["verdict_reason"]
    assert knee["model_fit"]["shape_variance_lost"] > 0.05
    assert "knee q1 = 90 deg + knee_angle_l" in res.stderr and "flexion negative" in res.stderr
    res = invoke(real / "opencap_walk.mot")  # one stride: says why, exit 1 (not bad input)
    assert res.exit_code == 1 and "need at least 2" in res.stderr and "hip_flexion_r" in res.stderr


def test_usage_errors_exit_2(session, tmp_path):
    for args, word in ((["--joints", "knee,elbow"], "--joints"), (["--form", "printed"], "--form"),
                       (["--out", tmp_path / "r.xlsx"], "--out"), (["--workers", "0"], "--workers")):
        res = invoke(session, *args)
        assert res.exit_code == 2 and word in res.stderr, (args, res.output)
    assert not (tmp_path / "r.xlsx").exists()


def test_a_batch_with_one_broken_session(session, tmp_path):
    good = tmp_path / "good.csv"
    frame(seed=52).to_csv(good, index=False)
    broken = tmp_path / "broken.csv"
    f = frame(seed=53); f.loc[300, "ankle_rad"] = np.nan
    f.to_csv(broken, index=False)
    out = tmp_path / "batch.json"
    res = invoke(session, good, broken, "--json", "--out", out, "--workers", "2")
    assert res.exit_code == 2
    doc = json.loads(res.stdout)
    assert len(doc["sessions"]) == 2
    assert [f["source"] for f in doc["failures"]] == [str(broken)]
    assert "'ankle_rad'" in doc["failures"][0]["error"]
    assert json.loads(out.read_text()) == doc  # the good ones written, failures listed
    assert "1 of 3 session(s) failed" in res.stderr and str(broken) in res.stderr


def test_degree_columns_are_converted(tmp_path):
    f = frame(seed=54)
    f["knee_deg"] = np.degrees(f.pop("knee_rad"))
    path = tmp_path / "degrees_named.csv"
    f.to_csv(path, index=False)
    res = invoke(path, "--json", "--joints", "knee")
    assert res.exit_code == 0, res.output
    knee = json.loads(res.stdout)["sessions"][0]["joints"]["knee"]
    assert knee["B"] == pytest.approx(0.65, abs=0.05)  # radians inside, whatever the file's unit
    assert knee["cpm"]["rom_max_deg"] == pytest.approx(60.0, abs=1.5)
    still = f.drop(columns="hip_rad")
    still["hip_deg"] = 0.0
    still.to_csv(path, index=False)
    res = invoke(path, "--joints", "hip")
    assert res.exit_code == 2 and "column 'hip_deg'" in res.stderr  # named as the file names it


def test_the_json_document_compact_and_pretty_say_the_same() -> None:
    """Piped (one compact line per session) and at a terminal (indented): the same document,
    NaN and infinity as null in both."""
    from elltio.fitting.batch import BatchResult, Failure
    from elltio.pipeline.cmd_fit import result_json

    sessions = [{"source": "a.csv", "joints": {"knee": {"r2": math.nan, "C": 0.45, "acf": [1.0, math.inf]}}},
                {"source": "b.csv", "joints": {}}]
    result = BatchResult(sessions, [Failure("c.csv", "c.csv: no such session directory or CSV file")])
    compact, pretty = result_json(result), result_json(result, pretty=True)
    expected = {"sessions": [{"source": "a.csv", "joints": {"knee": {"r2": None, "C": 0.45, "acf": [1.0, None]}}},
                             {"source": "b.csv", "joints": {}}],
                "failures": [{"source": "c.csv", "error": "c.csv: no such session directory or CSV file",
                              "kind": "bad_input"}]}
    assert json.loads(compact) == json.loads(pretty) == expected
    assert len(compact.splitlines()) == 9  # 2 braces, 2 x 2 brackets, one line per item (3)
    assert json.loads(result_json(BatchResult())) == {"sessions": [], "failures": []}


def test_an_opensim_row_written_twice_is_dropped_and_said_on_stderr(tmp_path):
    real = Path(__file__).resolve().parent.parent / "data" / "real" / "gait2392_walk.mot"
    lines = real.read_text().splitlines()
    twice = tmp_path / "walk.mot"  # 211 rows from line 12; OpenSim's tools often write the last row twice
    twice.write_text("\n".join(lines + lines[-1:]).replace("nRows=211", "nRows=212") + "\n")
    res = invoke(twice, "--json", "--side", "l", "--joints", "knee")
    assert res.exit_code == 0, res.output
    assert "line 223 (time 4 s); dropped" in res.stderr
    changed = tmp_path / "changed.mot"  # the same time with other values: bad input, named by the file's line
    changed.write_text("\n".join(lines + [lines[-1].replace("\t", "\t1", 1)]).replace("nRows=211", "nRows=212") + "\n")
    res = invoke(changed, "--side", "l")
    assert res.exit_code == 2 and "column 'time' line 223: time must increase" in res.stderr
