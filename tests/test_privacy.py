"""What a clinic keeps is private whatever the umask: files 0600, the directories elltio makes 0700."""

import os
import stat

import pytest
from typer.testing import CliRunner

from elltio.capture.files import open_private, private_mkdir
from elltio.pipeline.cli import app

runner = CliRunner()
FAST_CLINIC = "[verification.scenarios.monte_carlo]\npatients = 2\n"


@pytest.fixture()
def open_umask():
    old = os.umask(0)  # the most permissive: open() alone would make 0666 files
    yield
    os.umask(old)


def _modes(root):
    return {str(p.relative_to(root)): stat.S_IMODE(p.stat().st_mode) for p in root.rglob("*")}


def test_every_writer_keeps_patient_data_private(tmp_path, open_umask):
    clinic = tmp_path / "clinic.toml"
    clinic.write_text(FAST_CLINIC)
    os.chmod(clinic, 0o644)
    kept = tmp_path / "clinic-data"  # made by elltio, like everything under it
    steps = [
        ["capture", "--simulate", "--exercise", "exercise2", "--duration", "25", "--speed", "50",
         "--patient", "P0042", "--out", str(kept / "sessions" / "s1")],
        ["run", "--session", str(kept / "sessions" / "s1"), "--out", str(kept / "run"), "--config", str(clinic),
         "--repetitions", "1"],
        ["fit", str(kept / "sessions" / "s1"), "--out", str(kept / "fits" / "fit.csv")],
        ["convert", str(kept / "sessions" / "s1"), "--to", "sto", "--out", str(kept / "opensim" / "s1.sto")],
        ["replay", str(kept / "sessions" / "s1" / "raw.bin"), "--out", str(kept / "replayed")],
        ["verify", str(kept / "run" / "export"), "--config", str(clinic), "--figures", str(kept / "figures")],
    ]
    for args in steps:
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.output)
    modes = _modes(kept)
    assert {"run/export/trajectory.bin", "run/report.html", "run/fit.json", "sessions/s1/raw.bin",
            "sessions/s1/samples.csv", "sessions/s1/session.json", "fits/fit.csv", "figures/tracking.png",
            "replayed/samples.csv", "opensim/s1.sto"} <= set(modes)
    loose = {name: oct(mode) for name, mode in modes.items()
             if mode != (0o700 if (kept / name).is_dir() else 0o600)}
    assert loose == {}
    assert stat.S_IMODE(kept.stat().st_mode) == 0o700
    assert stat.S_IMODE(clinic.stat().st_mode) == 0o644  # and so is the user's own file


def test_private_helpers_leave_existing_directories_alone(tmp_path, open_umask):
    os.chmod(tmp_path, 0o755)
    made = private_mkdir(tmp_path / "a" / "b")
    assert stat.S_IMODE(tmp_path.stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "a").stat().st_mode) == 0o700 and stat.S_IMODE(made.stat().st_mode) == 0o700
    with open_private(made / "f.bin", "wb") as fh:
        fh.write(b"x")
    with open_private(made / "f.bin", "ab") as fh:
        fh.write(b"y")
    assert (made / "f.bin").read_bytes() == b"xy" and stat.S_IMODE((made / "f.bin").stat().st_mode) == 0o600
