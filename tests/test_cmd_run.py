"""The command line end to end: elltio demo (fast), --help everywhere, config show, exit codes."""

import json
import tomllib
from html.parser import HTMLParser

import pytest
import typer.main
from typer.testing import CliRunner

from elltio.capture.config import load_config
from elltio.capture.demonstration import generate
from elltio.capture.session import Recording, write_session
from elltio.pipeline.checks import check_new_out
from elltio.pipeline.cli import app

runner = CliRunner()
#: A clinic file that only shortens the Monte-Carlo scenario (2 patients instead of 20).
FAST_CLINIC = "[verification.scenarios.monte_carlo]\npatients = 2\n"


def _walk(command, path=()):
    yield path
    for name, sub in getattr(command, "commands", {}).items():
        yield from _walk(sub, path + (name,))


def all_command_paths():
    return list(_walk(typer.main.get_command(app)))


def test_help_of_every_command_and_sub_command():
    paths = all_command_paths()
    names = {p[0] for p in paths if p}
    assert {"demo", "run", "batch", "config", "convert"} <= names
    assert ("config", "show") in paths
    for path in paths:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, (path, result.output)
        assert "Usage" in result.output, path


def test_config_show_prints_the_configuration_in_force_as_toml(tmp_path):
    result = runner.invoke(app, ["config", "show"])
    assert result.exit_code == 0, result.output
    assert tomllib.loads(result.output) == load_config()
    clinic = tmp_path / "clinic.toml"
    clinic.write_text("[limits.comfort.knee]\nmax_deg = 55.0\n[verification]\nrms_max_deg = 0.5\n")
    result = runner.invoke(app, ["config", "show", "--config", str(clinic)])
    assert result.exit_code == 0, result.output
    shown = tomllib.loads(result.output)
    assert shown == load_config(clinic)
    assert shown["limits"]["comfort"]["knee"] == {"min_deg": 0.0, "max_deg": 55.0}
    assert shown["verification"]["rms_max_deg"] == 0.5


def test_config_show_bad_clinic_file_is_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[nonsense]\nx = 1\n")
    result = runner.invoke(app, ["config", "show", "--config", str(bad)])
    assert result.exit_code == 2
    assert "unknown section" in result.output and "bad.toml" in result.output
    result = runner.invoke(app, ["config", "show", "--config", str(tmp_path / "missing.toml")])
    assert result.exit_code == 2 and "not found" in result.output


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    t, angles = generate("exercise1", duration_s=140.0, seed=1, preroll_s=3.0)
    meta = {"patient_id": "P-001", "exercise": "exercise1", "synthetic": True, "start_utc": "2026-02-01T09:00:00Z"}
    return write_session(tmp_path_factory.mktemp("cli") / "s", Recording("x", t, angles), meta)


def test_convert_to_sto_and_csv(session, tmp_path):
    result = runner.invoke(app, ["convert", str(session), "--to", "sto", "--out", str(tmp_path / "a.sto")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "a.sto").read_text().splitlines()[1] == "version=1"
    result = runner.invoke(app, ["convert", str(session), "--to", "csv", "--units", "rad", "--out", str(tmp_path / "a.csv")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "a.csv").read_text().startswith("t_s,hip_rad,knee_rad,ankle_rad\n")
    result = runner.invoke(app, ["convert", str(session), "--to", "c3d", "--out", str(tmp_path / "a.c3d")])
    assert result.exit_code == 2 and "--to" in result.output
    assert not (tmp_path / "a.c3d").exists()


def test_run_usage_errors_are_exit_2(session, tmp_path):
    result = runner.invoke(app, ["run", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "exactly one of --port" in result.output
    result = runner.invoke(app, ["run", "--port", "/dev/x", "--session", str(session)])
    assert result.exit_code == 2


def test_run_and_view_read_the_left_leg_of_an_opensim_file_with_side(tmp_path):
    """--side wherever a session is read: run --session and view take an OpenSim file's left leg."""
    from pathlib import Path

    squats = Path(__file__).resolve().parent.parent / "data" / "real" / "opencap_squats.mot"
    result = runner.invoke(app, ["run", "--session", str(squats), "--side", "l", "--out", str(tmp_path / "l")])
    assert result.exit_code == 1, result.output  # the real squat is refused by the gate, with a report
    fit = json.loads((tmp_path / "l" / "fit.json").read_text())["sessions"][0]
    assert any("knee_angle_l" in note for note in fit["input_conventions"])
    assert not any("_r" in note for note in fit["input_conventions"])
    for args in (["run", "--session", str(squats), "--side", "x", "--out", str(tmp_path / "x")],
                 ["run", "--port", "/dev/x", "--side", "l", "--out", str(tmp_path / "p")],
                 ["view", str(squats), "--side", "left", "--exit"]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2 and "--side" in result.output, (args, result.output)
    assert not (tmp_path / "x").exists() and not (tmp_path / "p").exists()


def test_run_on_a_bad_session_is_exit_2_and_names_the_file(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "session.json").write_text("{}")
    (bad / "samples.csv").write_text("t_s,knee_rad\n0.0,0.1\n0.01,nan\n")
    result = runner.invoke(app, ["run", "--session", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "samples.csv" in result.output and "knee_rad" in result.output
    assert "Traceback" not in result.output
    result = runner.invoke(app, ["run", "--session", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o2")])
    assert result.exit_code == 2 and "nowhere" in result.output


def test_run_on_a_port_that_does_not_exist_is_exit_3(tmp_path):
    result = runner.invoke(app, ["run", "--port", str(tmp_path / "ttyUSB-none"), "--duration", "1",
                                 "--out", str(tmp_path / "o")])
    assert result.exit_code == 3, result.output
    assert "ttyUSB-none" in result.output
    assert not (tmp_path / "o" / "session" / "samples.csv").exists()


def test_run_session_passes_then_fails_with_an_absurd_rms_threshold(session, tmp_path):
    fast = tmp_path / "fast.toml"
    fast.write_text(FAST_CLINIC)
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(tmp_path / "ok"), "--config", str(fast),
                                 "--repetitions", "2", "--sets", "2", "--rest", "12"])
    assert result.exit_code == 0, result.output
    assert "PASS" in result.output and "report:" in result.output
    routine = json.loads((tmp_path / "ok" / "export" / "trajectory.json").read_text())["routine"]
    assert (routine["repetitions_per_set"], routine["sets"], routine["rest_s"]) == (2, 2, 12.0)
    clinic = tmp_path / "tight.toml"
    clinic.write_text(FAST_CLINIC + "[verification]\nrms_max_deg = 1e-9\n")
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(tmp_path / "tight"),
                                 "--config", str(clinic), "--repetitions", "2"])
    assert result.exit_code == 1, result.output
    assert "FAIL" in result.output and "rms" in result.output.lower()
    assert (tmp_path / "tight" / "report.html").exists()
    assert not (tmp_path / "tight" / "export").exists()  # no table beside a FAIL report


def test_run_refuses_a_used_out_so_no_earlier_table_stays_beside_a_refusal(session, tmp_path):
    """The issue's case: a passing run into D, then a refused run into the same D."""
    fast = tmp_path / "fast.toml"
    fast.write_text(FAST_CLINIC)
    used = tmp_path / "D"
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(used), "--config", str(fast),
                                 "--repetitions", "2"])
    assert result.exit_code == 0, result.output
    before = {p: p.read_bytes() for p in used.rglob("*") if p.is_file()}
    clinic = tmp_path / "knee45.toml"
    clinic.write_text(FAST_CLINIC + "[limits.comfort.knee]\nmax_deg = 45.0\n")
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(used), "--config", str(clinic),
                                 "--repetitions", "2"])
    assert result.exit_code == 2, result.output
    assert "not empty" in result.output and "choose another --out" in result.output
    assert {p: p.read_bytes() for p in used.rglob("*") if p.is_file()} == before
    (tmp_path / "file").write_text("x")
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(tmp_path / "file")])
    assert result.exit_code == 2 and "not a directory" in result.output
    (tmp_path / "empty").mkdir()
    assert check_new_out(tmp_path / "empty") == tmp_path / "empty"  # an empty directory is new


class _Images(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.links = [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs.get("src", ""))
        if tag == "a":
            self.links.append(attrs.get("href", ""))


def test_demo_fast_end_to_end(tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--fast", "--out", str(out)])
    assert result.exit_code == 0, result.output
    last = result.output.strip().splitlines()[-1]
    assert last == f"report: {out / 'report.html'}"
    index = _Images()
    index.feed((out / "report.html").read_text(encoding="utf-8"))
    assert sorted(index.links) == ["exercise1/report.html", "exercise2/report.html"]
    for exercise in ("exercise1", "exercise2"):
        folder = out / exercise
        assert {"session.json", "samples.csv", "raw.bin"} <= {p.name for p in (folder / "session").iterdir()}
        assert (folder / "export" / "trajectory.bin").exists()
        page = _Images()
        page.feed((folder / "report.html").read_text(encoding="utf-8"))
        embedded = [s for s in page.images if s.startswith("data:image/png;base64,")]
        pngs = list((folder / "figures").glob("*.png"))
        assert len(embedded) == len(pngs) == 9
        routine = json.loads((folder / "export" / "trajectory.json").read_text())["routine"]
        assert (routine["repetitions_per_set"], routine["sets"]) == (2, 2)
    again = runner.invoke(app, ["demo", "--fast", "--out", str(out)])
    assert again.exit_code == 2 and "already holds" in again.output


def test_batch_command_writes_the_table_and_summary_and_says_what_failed(session, tmp_path):
    fast = tmp_path / "fast.toml"
    fast.write_text(FAST_CLINIC)
    result = runner.invoke(app, ["batch", str(session.parent), "--out", str(tmp_path / "b"), "--format", "csv",
                                 "--config", str(fast)])
    import pandas as pd

    table = pd.read_csv(tmp_path / "b" / "sessions.csv")
    assert set(table["joint"]) == {"knee", "ankle"}
    assert result.exit_code == (0 if table["verified"].all() else 1), result.output
    assert "1 sessions fitted and verified" in result.output
    assert f"table: {tmp_path / 'b' / 'sessions.csv'}" in result.output
    assert (tmp_path / "b" / "summary.html").exists()
    tight = tmp_path / "tight.toml"
    tight.write_text(FAST_CLINIC + "[verification]\nrms_max_deg = 1e-9\n")
    result = runner.invoke(app, ["batch", str(session.parent), "--out", str(tmp_path / "t"), "--config", str(tight)])
    assert result.exit_code == 1, result.output
    assert "1 failed verification" in result.output and "verification failed" in result.output


def test_batch_command_bad_input_is_exit_2(tmp_path):
    result = runner.invoke(app, ["batch", str(tmp_path), "--out", str(tmp_path / "b")])
    assert result.exit_code == 2 and "no session" in result.output
    result = runner.invoke(app, ["batch", str(tmp_path), "--format", "xlsx"])
    assert result.exit_code == 2 and "--format" in result.output


class _Stream:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_draws_on_a_terminal_only():
    from elltio.pipeline.cmd_run import ProgressBar

    term, pipe = _Stream(True), _Stream(False)
    for stream in (term, pipe):
        bar = ProgressBar("sessions", stream)
        for done in range(1, 4):
            bar(done, 3)
    assert pipe.text == ""
    assert "sessions [" in term.text and term.text.endswith("3/3\n") and term.text.count("\r") == 3
