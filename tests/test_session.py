"""The session format and its bad-input messages."""

import json

import numpy as np
import pandas as pd
import pytest

from elltio.capture.errors import SessionError
from elltio.capture.session import (
    Recording,
    read_recording,
    validate_patient_id,
    write_session,
)


def _csv(tmp_path, text, name="s.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_round_trip_session_directory(tmp_path):
    t = np.arange(5) / 100.0
    rec = Recording("x", t, {"knee": np.linspace(0, 0.5, 5), "ankle": np.zeros(5)})
    write_session(tmp_path / "s", rec, {"patient_id": "P0001", "synthetic": True})
    back = read_recording(tmp_path / "s")
    np.testing.assert_allclose(back.t, t)
    np.testing.assert_allclose(back.angles["knee"], rec.angles["knee"])
    assert back.joints == ["knee", "ankle"]
    meta = json.loads((tmp_path / "s" / "session.json").read_text())
    assert meta["schema_version"] == 1 and meta["synthetic"] is True


def test_existing_session_is_never_overwritten(tmp_path):
    rec = Recording("x", np.arange(3.0), {"knee": np.zeros(3)})
    write_session(tmp_path / "s", rec, {})
    before = (tmp_path / "s" / "samples.csv").read_bytes()
    with pytest.raises(SessionError, match="never overwritten"):
        write_session(tmp_path / "s", rec, {})
    assert (tmp_path / "s" / "samples.csv").read_bytes() == before


def test_degree_columns_are_converted(tmp_path):
    path = _csv(tmp_path, "t_s,knee_deg\n0,0\n0.01,60\n")
    rec = read_recording(path)
    assert rec.angles["knee"][1] == pytest.approx(np.pi / 3)


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("", "empty file"),
        ("t_s,knee_rad\n", "no samples"),
        ("time,knee_rad\n0,0\n1,0\n", "missing column 't_s'"),
        ("t_s,foo\n0,0\n1,0\n", "no angle column"),
        ("t_s,knee_rad\n0,0\n0.01,nan\n", "column 'knee_rad' row 3: expected a finite number"),
        ("t_s,knee_rad\n0,0\n0.01,inf\n", "column 'knee_rad' row 3"),
        ("t_s,knee_rad\n0,0\n0.01,0.1\n0.01,0.2\n", "time must increase"),
        ("t_s,knee_rad\n0,0\n0.01,45.0\n", "look like degrees"),
        ("t_s,knee_rad\n0,0\n0.01,0.1\n0.02,", "knee_rad"),
        ("t_s,knee_rad,knee_deg\n0,0,0\n1,0,0\n", "given twice"),
    ],
)
def test_bad_files_name_file_column_and_expectation(tmp_path, text, pattern):
    path = _csv(tmp_path, text)
    with pytest.raises(SessionError, match=pattern) as info:
        read_recording(path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_missing_path_and_bad_json(tmp_path):
    with pytest.raises(SessionError, match="no such session"):
        read_recording(tmp_path / "nope")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "session.json").write_text("{broken")
    with pytest.raises(SessionError, match="session.json: not valid JSON"):
        read_recording(tmp_path / "d")


@pytest.mark.parametrize("bad", ["Jane Doe", "", "a/b", "x" * 65, "../etc"])
def test_patient_ids_are_pseudonymous_tokens(bad):
    with pytest.raises(SessionError, match="pseudonymous"):
        validate_patient_id(bad)
    assert validate_patient_id("P0001") == "P0001"


def test_to_frame_uses_contract_columns():
    rec = Recording("x", np.arange(2.0), {"ankle": np.zeros(2), "hip": np.ones(2)})
    assert list(rec.to_frame().columns) == ["t_s", "hip_rad", "ankle_rad"]
    assert isinstance(rec.to_frame(), pd.DataFrame)


@pytest.mark.parametrize("column", ["Knee_Rad", "ankle_radians", "hip", "time"])
def test_a_joint_or_time_column_in_another_form_is_refused_not_dropped(tmp_path, column):
    path = _csv(tmp_path, f"t_s,knee_rad,{column}\n0,0,0\n0.01,0.1,0\n")
    with pytest.raises(SessionError, match=f"column '{column}': expected"):
        read_recording(path)


def test_other_columns_are_ignored(tmp_path):
    rec = read_recording(_csv(tmp_path, "t_s,knee_rad,note\n0,0,a\n0.01,0.1,b\n"))
    assert rec.joints == ["knee"]


def test_messages_show_plain_numbers(tmp_path):
    with pytest.raises(SessionError) as info:
        read_recording(_csv(tmp_path, "t_s,knee_rad\n0,0\n0.01,inf\n"))
    assert "np.float64" not in str(info.value) and "got inf" in str(info.value)


def test_written_session_files_are_private_whatever_the_umask(tmp_path):
    """Patient data: 0600 files in 0700 directories, even under a permissive umask."""
    import os

    rec = Recording("x", np.arange(3.0), {"knee": np.zeros(3)})
    old = os.umask(0)
    try:
        write_session(tmp_path / "new" / "s", rec, {})
    finally:
        os.umask(old)
    assert (tmp_path / "new" / "s" / "samples.csv").stat().st_mode & 0o777 == 0o600
    assert (tmp_path / "new" / "s").stat().st_mode & 0o777 == 0o700
    assert (tmp_path / "new").stat().st_mode & 0o777 == 0o700
