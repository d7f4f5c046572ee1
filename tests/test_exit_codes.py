"""Exit codes that never lie: a bug is 70, bad input 2 (file-system errors naming the user's
path), a failed check 1, the device 3; a closed stdout ends a command quietly."""

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import elltio.capture.session as session_io
import elltio.export.exporter as exporter
import elltio.export.firmware.tabledir as tabledir
import elltio.fitting.batch as fit_batch
from elltio.capture.demonstration import generate
from elltio.capture.errors import ConfigError
from elltio.capture.session import Recording, write_session
from elltio.pipeline.cli import app
from elltio.pipeline.cliutil import exit_status
from elltio.pipeline.errors import CheckFailed, PipelineError

runner = CliRunner()
ELLTIO = Path(sys.executable).with_name("elltio")
FAST_CLINIC = "[verification.scenarios.monte_carlo]\npatients = 2\n"


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    folder = tmp_path_factory.mktemp("exit") / "s"
    t, angles = generate("exercise2", duration_s=40.0, seed=7, preroll_s=3.0)
    return write_session(folder, Recording(str(folder), t, angles),
                         {"session_id": "S-exit", "patient_id": "P-007", "exercise": "exercise2", "synthetic": True})


@pytest.fixture(scope="module")
def fit_file(session, tmp_path_factory):
    path = tmp_path_factory.mktemp("fit") / "fit.json"
    assert runner.invoke(app, ["fit", str(session), "--out", str(path)]).exit_code == 0
    return path


def _one_line_bug(result, text="internal error (ValueError: operands could not be broadcast"):
    assert result.exit_code == 70, result.output
    lines = [x for x in result.output.splitlines() if not x.startswith("body simulated")]
    assert text in result.output and len(lines) == 1
    assert "this is a bug" in result.output and "Traceback" not in result.output


def test_an_internal_value_error_while_fitting_is_exit_70_not_bad_input(session, monkeypatch):
    def broken(*_args, **_kwargs):
        raise ValueError("operands could not be broadcast together with shapes (3,) (4,)")

    monkeypatch.setattr(fit_batch, "fit_recording", broken)
    _one_line_bug(runner.invoke(app, ["fit", str(session), "--workers", "1"]),
                  f"{session}: internal error ValueError: operands could not be broadcast")


def test_an_internal_value_error_while_exporting_is_exit_70(fit_file, tmp_path, monkeypatch):
    def broken(*_args, **_kwargs):
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(exporter, "quantisation_bound", broken)
    result = runner.invoke(app, ["export", str(fit_file), "--out", str(tmp_path / "t"), "--repetitions", "1"])
    _one_line_bug(result)
    assert not (tmp_path / "t").exists()


def test_the_mapping_of_each_family():
    assert exit_status(CheckFailed("verification failed"))[0] == 1
    assert exit_status(PipelineError("--joints: expected knee"))[0] == 2
    assert exit_status(ConfigError("brace.toml: bad"))[0] == 2
    assert exit_status(PermissionError(errno.EACCES, "Permission denied", "/clinic/out"))[1] == \
        "/clinic/out: Permission denied"
    assert exit_status(OSError(errno.EIO, "Input/output error"))[0] == 70  # not a path of the user's
    assert exit_status(KeyError("joints"))[0] == 70
    assert exit_status(ValueError("Arrays cannot be empty"))[0] == 70


def test_a_directory_given_as_the_output_file_is_exit_2_naming_it(session, tmp_path):
    target = tmp_path / "results.json"
    target.mkdir()
    result = runner.invoke(app, ["fit", str(session), "--out", str(target)])
    assert result.exit_code == 2, result.output
    assert f"{target}: cannot be written (Is a directory)" in result.output
    assert ".tmp" not in result.output and list(tmp_path.iterdir()) == [target]


def test_a_read_only_output_folder_is_exit_2_naming_the_users_path(session, tmp_path, monkeypatch):
    def read_only(prefix, suffix, dir):  # what the kernel says on a read-only mount (root or not)
        raise OSError(errno.EROFS, "Read-only file system", os.path.join(dir, prefix + "x1y2" + suffix))

    monkeypatch.setattr(session_io.tempfile, "mkstemp", read_only)
    out = tmp_path / "r.json"
    result = runner.invoke(app, ["fit", str(session), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert f"{out}: cannot be written (Read-only file system)" in result.output and ".tmp" not in result.output


def test_a_full_disk_is_exit_2_naming_the_users_file_and_leaves_nothing(session, tmp_path, monkeypatch):
    def full(_fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(session_io.os, "fsync", full)
    out = tmp_path / "r.csv"
    result = runner.invoke(app, ["fit", str(session), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert f"{out}: cannot be written (No space left on device)" in result.output
    assert list(tmp_path.iterdir()) == []


def test_permission_denied_on_the_export_folder_is_exit_2(fit_file, tmp_path, monkeypatch):
    def denied(prefix, suffix, dir):
        raise PermissionError(errno.EACCES, "Permission denied", os.path.join(dir, prefix + "q" + suffix))

    monkeypatch.setattr(tabledir.tempfile, "mkdtemp", denied)
    out = tmp_path / "tables"
    result = runner.invoke(app, ["export", str(fit_file), "--out", str(out), "--repetitions", "1"])
    assert result.exit_code == 2, result.output
    assert f"{out}: --out cannot be written (Permission denied)" in result.output and ".tmp" not in result.output


def test_a_symlink_loop_is_exit_2_naming_it(tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for args in (["fit", str(tmp_path / "a")], ["config", "show", "--config", str(tmp_path / "a")],
                 ["export", str(tmp_path / "a"), "--out", str(tmp_path / "o")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert str(tmp_path / "a") in result.output and "Traceback" not in result.output


def _closed_stdout(*args):
    """Run elltio with its stdout a pipe whose reader has already gone (``| head -0``)."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([str(ELLTIO), *map(str, args)], stdout=write, stderr=subprocess.PIPE, text=True,
                              timeout=300)
    finally:
        os.close(write)
    return proc


def test_a_closed_stdout_ends_fit_json_quietly_with_its_exit_status(session):
    proc = _closed_stdout("fit", session, "--json", "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    proc = _closed_stdout("fit", session, "--joints", "nonsense")
    assert proc.returncode == 2 and "--joints" in proc.stderr and "Broken pipe" not in proc.stderr


def test_a_closed_stdout_ends_run_quietly_with_its_exit_status(session, tmp_path):
    clinic = tmp_path / "fast.toml"
    clinic.write_text(FAST_CLINIC)
    proc = _closed_stdout("run", "--session", session, "--out", tmp_path / "o", "--config", clinic,
                          "--repetitions", "1")
    assert proc.returncode == 0, proc.stderr
    assert "Broken pipe" not in proc.stderr and "Traceback" not in proc.stderr and "Errno" not in proc.stderr
    assert (tmp_path / "o" / "report.html").exists()


def test_a_configuration_nested_too_deep_is_bad_input_not_a_bug(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("[a]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    result = runner.invoke(app, ["config", "show", "--config", str(deep)])
    assert result.exit_code == 2, result.output
    assert f"{deep}: nested too deep for a configuration file" in result.output
    result = runner.invoke(app, ["config", "show", "--config", str(tmp_path)])
    assert result.exit_code == 2 and "a directory, expected a configuration file" in result.output


def test_a_recording_with_too_few_cycles_is_a_failed_check_for_run_too(tmp_path):
    """One real stride (OpenCap walking): `fit` and `run` both say why, exit 1, and write nothing."""
    stride = Path(__file__).resolve().parent.parent / "data" / "real" / "opencap_walk.mot"
    out = tmp_path / "o"
    result = runner.invoke(app, ["run", "--session", str(stride), "--out", str(out)])
    assert result.exit_code == 1, result.output
    assert "cycles over" in result.output and "need at least 2" in result.output
    assert not out.exists()


def test_brace_on_run_goes_with_port_only(session, tmp_path):
    result = runner.invoke(app, ["run", "--session", str(session), "--out", str(tmp_path / "o"),
                                 "--brace", "0013A20040A1B2C3"])
    assert result.exit_code == 2 and "--brace: only with --port" in result.output
    assert not (tmp_path / "o").exists()
