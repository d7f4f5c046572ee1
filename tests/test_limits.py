"""Hostile sizes end in one clear line and exit 2, never exit 70: deep or huge JSON, a routine
longer than a clinic session, a session larger than any demonstration, a simulator speed that
is not a number. Progress is drawn on a terminal."""

import io
import json
import os
import pty
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import elltio.capture.files as files
from elltio.capture.errors import SessionError
from elltio.capture.files import parse_json
from elltio.capture.session import MAX_SESSION_SAMPLES, Recording, write_session
from elltio.export.errors import InputError
from elltio.export.routine.build import build_routine
from elltio.export.routine.length import MAX_ROUTINE_S
from elltio.export.routine.motion import motion_limits
from elltio.capture.config import load_config
from elltio.fitting.model import PAPER_EXERCISES
from elltio.pipeline.cli import app
from elltio.pipeline.progress import Ticker

runner = CliRunner()
DEEP = "[" * 200_000 + "]" * 200_000


def _joint(p):
    return {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0, "sat_low": p.sat_low,
            "sat_high": p.sat_high, "form": "intended"}


@pytest.fixture()
def fit_file(tmp_path):
    ex = PAPER_EXERCISES["exercise2"]
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"sessions": [{"session_id": "S01", "source": "none",
                                              "joints": {j: _joint(ex[j]) for j in ("knee", "ankle")}}]}))
    return path


def test_json_nested_200000_levels_is_refused_everywhere_it_is_read(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text(DEEP)
    for args in (["export", str(deep), "--out", str(tmp_path / "o")], ["verify", str(deep)],
                 ["export", "--params", str(deep), "--out", str(tmp_path / "o")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert "nested more than 64 levels" in result.output and "deep.json" in result.output
    session = tmp_path / "s"
    write_session(session, Recording("x", np.arange(3.0) * 0.01, {"knee": np.zeros(3)}), {})
    (session / "session.json").write_text('{"a": ' + DEEP + "}")
    result = runner.invoke(app, ["fit", str(session)])
    assert result.exit_code == 2 and "session.json: nested more than 64" in result.output, result.output
    toml = tmp_path / "deep.toml"
    toml.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    result = runner.invoke(app, ["export", "--params", str(toml), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "nested too deep" in result.output, result.output
    with pytest.raises(SessionError, match="nested more than 64"):
        parse_json('{"a":' * 65 + "1" + "}" * 65, "x.json")
    assert parse_json('{"a":' * 63 + "1" + "}" * 63, "x.json")


def test_a_document_larger_than_the_bound_is_refused_before_it_is_read(tmp_path, monkeypatch, fit_file):
    # a bound above the configuration files (read through the same bounded reader) and below the fit
    largest_config = max(p.stat().st_size for p in (Path(__file__).resolve().parent.parent / "data").glob("*.toml"))
    fit_file.write_text(fit_file.read_text() + " " * (largest_config + 10))  # still the same JSON
    monkeypatch.setattr(files, "MAX_DOCUMENT_BYTES", largest_config + 1)
    result = runner.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "larger than any JSON fit document elltio reads" in result.output


def test_a_routine_beyond_a_clinic_session_is_refused_before_it_is_built(fit_file, tmp_path):
    result = runner.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o"), "--repetitions", "100000000"])
    assert result.exit_code == 2, result.output
    assert "16-bit" in result.output and "100000000" in result.output
    result = runner.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o"), "--repetitions", "3000"])
    assert result.exit_code == 2, result.output
    assert f"at most {MAX_ROUTINE_S:.0f} s (2 h)" in result.output and "3000 repetition(s)" in result.output
    result = runner.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "o"), "--sets", "70000"])
    assert result.exit_code == 2 and "sets" in result.output
    assert not (tmp_path / "o").exists()
    session = tmp_path / "s"
    write_session(session, Recording("x", np.arange(3.0) * 0.01, {"knee": np.zeros(3)}), {})
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(tmp_path / "r"),
                                 "--repetitions", "100000000"])
    assert result.exit_code == 2 and "16-bit" in result.output, result.output
    assert not (tmp_path / "r").exists()  # refused before the fit: nothing written


def test_one_period_longer_than_the_table_memory_is_refused():
    ex = PAPER_EXERCISES["exercise1"]
    slow = {j: ex[j].with_(omega=ex[j].omega / 1000) for j in ("knee", "ankle")}  # a 12 h period
    with pytest.raises(InputError, match="one period of .* needs .* B of tables"):
        build_routine(slow, motion_limits(load_config()), repetitions=1)


def test_a_session_larger_than_any_demonstration_is_refused_before_parsing(tmp_path):
    path = tmp_path / "huge.csv"
    rows = MAX_SESSION_SAMPLES + 1
    with open(path, "w") as fh:
        fh.write("t_s,knee_rad\n")
        fh.write("0,0\n" * rows)
    result = runner.invoke(app, ["fit", str(path)])
    assert result.exit_code == 2, result.output
    assert f"{rows} samples, more than a session holds (at most {MAX_SESSION_SAMPLES}" in result.output


@pytest.mark.parametrize("speed", ["nan", "0", "-1", "inf", "-inf"])
def test_capture_simulate_refuses_a_speed_that_is_not_a_positive_number(tmp_path, speed):
    result = runner.invoke(app, ["capture", "--simulate", "--speed", speed, "--out", str(tmp_path / "s")])
    assert result.exit_code == 2, result.output
    assert "--speed: expected a finite factor above 0" in result.output
    assert not (tmp_path / "s").exists()
    result = runner.invoke(app, ["simulate-brace", "--speed", speed, "--no-wait"])
    assert result.exit_code == 2, result.output


def test_export_draws_its_progress_on_a_terminal_only(fit_file, tmp_path):
    """stderr on a real pseudo-terminal: the status line names the step; on a pipe: nothing."""
    master, slave = pty.openpty()
    cmd = [sys.executable, "-m", "elltio", "export", str(fit_file), "--out", str(tmp_path / "t"),
           "--repetitions", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    out, _ = proc.communicate(timeout=300)
    os.close(master)
    assert proc.returncode == 0, seen.decode(errors="replace")
    text = seen.decode(errors="replace")
    assert "export: safety gate: checks and closed-loop simulation of the" in text and " s (total " in text
    assert b"wrote" in out and b"\r" not in out  # stdout, a pipe here, holds no status line


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_the_status_line_names_each_step_and_keeps_notes_above_it():
    screen = _Terminal()
    with Ticker("run", stream=screen, every_s=0.01) as ticker:
        ticker.step("fitting S1")
        time.sleep(0.05)
        ticker.note("captured 2 sessions")
        ticker.step("writing the report")
    text = screen.getvalue()
    assert "run: fitting S1 ... 0 s (total 0 s)" in text and "captured 2 sessions\n" in text
    assert "run: writing the report" in text and text.endswith("\r")  # the line is cleared at the end
    quiet = io.StringIO()  # not a terminal: nothing at all
    with Ticker("run", stream=quiet) as ticker:
        ticker.step("fitting")
        ticker.note("note")
    assert quiet.getvalue() == ""
