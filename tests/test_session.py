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


def _pandas_recording(path):
    """What the reader gave before the one-pass path: pandas' table, the same checks."""
    from elltio.capture.session import frame_to_recording

    return frame_to_recording(pd.read_csv(path), path)


def _same(a, b):
    assert a.joints == b.joints and a.units == b.units and a.source == b.source
    assert a.t.dtype == b.t.dtype and a.t.tobytes() == b.t.tobytes()
    for joint in a.joints:
        assert a.angles[joint].dtype == b.angles[joint].dtype
        assert a.angles[joint].tobytes() == b.angles[joint].tobytes(), joint


@pytest.mark.parametrize("example", ["exercise1", "exercise2"])
def test_example_sessions_read_in_one_pass_as_pandas_reads_them(example):
    from pathlib import Path

    from elltio.capture.session import PlainColumns, _read_csv

    samples = Path(__file__).resolve().parent.parent / "data" / "examples" / example / "samples.csv"
    assert isinstance(_read_csv(samples), PlainColumns)  # the fast path, not a silent fallback
    rec = read_recording(samples.parent)
    _same(rec, _pandas_recording(samples))
    assert rec.meta["schema_version"] == 1


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_a_written_session_reads_back_bit_for_bit_through_either_path(tmp_path, newline):
    rng = np.random.default_rng(7)
    t = np.arange(3000) / 100.0
    rec = Recording("x", t, {"hip": rng.normal(0, 0.4, t.size), "knee": -np.minimum(np.abs(rng.normal(0, 1, t.size)), 3.0),
                             "ankle": rng.normal(0, 1e-7, t.size)})
    write_session(tmp_path / "s", rec, {"patient_id": "P0001"})
    samples = tmp_path / "s" / "samples.csv"
    samples.write_bytes(samples.read_bytes().replace(b"\n", newline.encode()))
    from elltio.capture.session import PlainColumns, _read_csv

    assert isinstance(_read_csv(samples), PlainColumns)
    _same(read_recording(samples), _pandas_recording(samples))


def test_degrees_and_other_columns_read_the_same_through_either_path(tmp_path):
    path = _csv(tmp_path, "t_s,knee_deg,ankle_rad,extra\n0,10,-0.5,1\n0.01,-20.5,0.25,2\n0.02,30,0,3\n")
    _same(read_recording(path), _pandas_recording(path))


@pytest.mark.parametrize("text", [
    "t_s,knee_rad\n0,0\n0,0.1\n", "t_s,knee_rad\n0,0\n0.01,45.0\n", "t_s,knee_rad\n0,0.1\n",
    "time,knee_rad\n0,0\n1,0\n", "t_s,foo\n0,0\n1,0\n", "t_s,knee_rad,knee_deg\n0,0,0\n1,0,0\n",
    "t_s,Knee_Rad\n0,0\n1,0\n",
])
def test_plain_files_with_bad_content_get_the_pandas_paths_message(tmp_path, text):
    """The checks after the one-pass read say exactly what they said after pandas."""
    path = _csv(tmp_path, text)
    with pytest.raises(SessionError) as fast:
        read_recording(path)
    with pytest.raises(SessionError) as careful:
        _pandas_recording(path)
    assert str(fast.value) == str(careful.value)


@pytest.mark.parametrize("text, where", [
    ("t_s,knee_rad\n0,0\n0.01,0.1\n0.01,0.2\n", "column 't_s' row 4: time must increase, got 0.01 after 0.01"),
    ("t_s,knee_rad\n0,0\n\n0.01,0.1\n\n0.01,0.2\n", "column 't_s' row 6: time must increase"),  # blank lines counted
    ("\nt_s,knee_rad\n0,0\n \n0.01,nan\n", "column 'knee_rad' row 5: expected a finite number"),
])
def test_a_bad_row_is_named_by_the_files_own_line(tmp_path, text, where):
    path = _csv(tmp_path, text)
    with pytest.raises(SessionError, match=where):
        read_recording(path)
