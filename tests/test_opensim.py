"""OpenSim motion files read as sessions: real recordings, sign conventions, refusals."""

from pathlib import Path

import numpy as np
import pytest

from elltio.capture.errors import SessionError
from elltio.capture.session import read_recording
from elltio.fitting.session_fit import fit_recording

REAL = Path(__file__).resolve().parent.parent / "data" / "real"
#: fixture -> the sign of knee flexion in its model (gait2392 family -1, Rajagopal/LaiArnold +1)
KNEE_SIGN = {
    "gait2392_walk.mot": -1.0,
    "hamner_run.mot": -1.0,
    "rajagopal_run.mot": 1.0,
    "opencap_squats.mot": 1.0,
    "opencap_walk.mot": 1.0,
}


def _storage(tmp_path, columns, rows, *, header="version=1\ninDegrees=yes", name="m.mot"):
    body = "\n".join("\t".join(f"{v:.6f}" for v in row) for row in rows)
    text = f"test\n{header}\nnRows={len(rows)}\nnColumns={len(columns)}\nendheader\n" + "\t".join(columns) + "\n" + body + "\n"
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", sorted(KNEE_SIGN))
@pytest.mark.parametrize("side", ["r", "l"])
def test_real_recordings_read_in_the_papers_convention(name, side):
    rec = read_recording(REAL / name, side=side)
    assert rec.joints == ["hip", "knee", "ankle"]
    conv = rec.meta["opensim"]["conventions"]
    assert conv["knee"]["sign"] == KNEE_SIGN[name]
    assert conv["knee"]["column"] == f"knee_angle_{side}"
    assert conv["ankle"]["sign"] == 1.0  # dorsiflexion positive in every one of these models
    # q1 = 90 deg - flexion: the straightest knee of the recording is near 90 deg (within 25 deg:
    # running never straightens fully), and q1 never goes above 90 deg by more than hyperextension
    q1 = np.degrees(rec.angles["knee"])
    assert 65.0 < q1.max() < 105.0
    assert any("knee q1 = 90 deg" in n for n in rec.meta["notes"])


def test_knee_values_follow_the_file_exactly(tmp_path):
    t = np.arange(200) / 100.0
    flex = 30.0 + 25.0 * np.sin(2 * np.pi * t)  # flexion positive, 5..55 deg
    path = _storage(tmp_path, ["time", "knee_angle_r", "ankle_angle_r"], np.column_stack([t, -flex, -5 + 0 * t]))
    rec = read_recording(path)
    np.testing.assert_allclose(np.degrees(rec.angles["knee"]), 90.0 - flex, atol=1e-5)
    np.testing.assert_allclose(np.degrees(rec.angles["ankle"]), -5.0, atol=1e-5)


def test_radians_file(tmp_path):
    t = np.arange(100) / 100.0
    flex = np.radians(40 + 20 * np.sin(2 * np.pi * t))
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, flex]), header="version=1\ninDegrees=no")
    np.testing.assert_allclose(read_recording(path).angles["knee"], np.pi / 2 - flex, atol=1e-6)


def test_sign_that_cannot_be_told_is_refused_unless_stated(tmp_path):
    t = np.arange(100) / 100.0
    small = 5.0 * np.sin(2 * np.pi * t)
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, small]))
    with pytest.raises(SessionError, match="cannot be told.*knee_flexion=positive"):
        read_recording(path)
    stated = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, small]),
                      header="version=1\ninDegrees=yes\nknee_flexion=negative", name="s.mot")
    rec = read_recording(stated)
    np.testing.assert_allclose(np.degrees(rec.angles["knee"]), 90.0 + small, atol=1e-5)
    assert "header knee_flexion=negative" in rec.meta["notes"][0]


def test_knee_far_to_both_sides_is_refused(tmp_path):
    t = np.arange(100) / 100.0
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, 60 * np.sin(2 * np.pi * t)]))
    with pytest.raises(SessionError, match="knee_angle_r.*one side only"):
        read_recording(path)


def test_ankle_beyond_dorsiflexion_reach_is_flipped_and_out_of_reach_refused(tmp_path):
    t = np.arange(100) / 100.0
    plantar_pos = 30 + 25 * np.sin(2 * np.pi * t)  # 5..55 deg: only plantarflexion reaches 55
    rec = read_recording(_storage(tmp_path, ["time", "ankle_angle_r"], np.column_stack([t, plantar_pos])))
    np.testing.assert_allclose(np.degrees(rec.angles["ankle"]), -plantar_pos, atol=1e-5)
    wild = _storage(tmp_path, ["time", "ankle_angle_r"], np.column_stack([t, 80 * np.sin(2 * np.pi * t)]), name="w.mot")
    with pytest.raises(SessionError, match="beyond a human ankle's reach"):
        read_recording(wild)


def test_wrong_side_names_the_other(tmp_path):
    t = np.arange(10) / 10.0
    path = _storage(tmp_path, ["time", "knee_angle_l"], np.column_stack([t, 40 + 0 * t]))
    with pytest.raises(SessionError, match=r"no column .*knee_angle_r.*--side l"):
        read_recording(path)


@pytest.mark.parametrize("header, match", [
    ("version=2\ninDegrees=yes", "not supported: OpenSim Storage version 2"),
    ("version=3\ninDegrees=yes", "not supported: OpenSim Storage version 3"),
    ("version=1", "missing 'inDegrees=yes|no'"),
    ("version=1\ninDegrees=maybe", "inDegrees'.*expected yes or no"),
])
def test_header_defects(tmp_path, header, match):
    t = np.arange(10) / 10.0
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, 40 + 30 * t]), header=header)
    with pytest.raises(SessionError, match=match):
        read_recording(path)


def test_truncated_file_is_named(tmp_path):
    t = np.arange(10) / 10.0
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, 40 + 30 * t]))
    text = path.read_text().replace("nRows=10", "nRows=12")
    path.write_text(text)
    with pytest.raises(SessionError, match="nRows=12 but the file holds 10"):
        read_recording(path)


@pytest.mark.parametrize("name, content, match", [
    ("walk.trc", "PathFileType\t4\t(X/Y/Z)\twalk.trc\nDataRate\n", "not supported: TRC marker trajectories"),
    ("walk.c3d", bytes([2, 0x50]) + bytes(510), "not supported: C3D motion capture"),
    ("walk.xlsx", b"PK\x03\x04" + bytes(40), "not supported: a ZIP archive"),
    ("model.osim", '<?xml version="1.0"?>\n<OpenSimDocument/>\n', "not supported: an XML document"),
    ("walk.json", '{"t": [1, 2]}', "not supported: a JSON document"),
    ("walk.bvh", "HIERARCHY\nROOT Hips\n", "not supported: '.bvh' files"),
])
def test_unsupported_formats_say_so(tmp_path, name, content, match):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(SessionError, match=match) as info:
        read_recording(path)
    assert "tokeniz" not in str(info.value).lower()


def _walk(n=300, rate=100.0):
    """Times and a walking knee flexing negative (gait2392), -5 to -65 deg."""
    t = np.arange(n) / rate
    return t, -(35.0 + 30.0 * np.sin(2 * np.pi * t / 1.2))


def test_a_row_written_twice_is_dropped_and_said(tmp_path):
    t, knee = _walk()
    rows = np.column_stack([t, knee])
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.vstack([rows, rows[-1]]))  # the last row twice
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.t, np.round(t, 6))
    # header: 6 lines (name, version, inDegrees, nRows, nColumns, endheader), names on line 7, rows from line 8
    assert "line 308 (time 2.99 s)" in rec.meta["notes"][0] and "dropped" in rec.meta["notes"][0]


def test_the_same_time_with_other_values_names_the_files_column_and_line(tmp_path):
    t, knee = _walk()
    rows = np.column_stack([t, knee])
    again = rows[-1] + [0.0, 0.5]
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.vstack([rows, again]))
    with pytest.raises(SessionError, match=r"column 'time' line 308: time must increase, got 2\.99 after 2\.99 \(line 307\)") as info:
        read_recording(path)
    assert "t_s" not in str(info.value) and str(path) in str(info.value)


def _legacy(tmp_path, columns, rows, extra=""):
    """The older header without a version line (SIMM motion files, opensim-core's examples)."""
    n, c = len(rows), len(columns)
    head = (f"run\nnRows={n}\nnColumns={c}\n\n# SIMM Motion File Header:\nname run\ndatacolumns {c}\n"
            f"datarows {n}\notherdata 1\nrange {rows[0][0]:.6f} {rows[-1][0]:.6f}\n{extra}endheader\n")
    path = tmp_path / "legacy.mot"
    path.write_text(head + "\t".join(columns) + "\n" + "\n".join("\t".join(f"{v:.8f}" for v in r) for r in rows) + "\n")
    return path


def test_a_header_without_version_in_degrees_is_read_and_said(tmp_path):
    t, knee = _walk()
    rec = read_recording(_legacy(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, knee])))
    np.testing.assert_allclose(np.degrees(rec.angles["knee"]), 90.0 + knee, atol=1e-6)
    assert rec.meta["opensim"]["in_degrees"] is True
    assert "no inDegrees line" in rec.meta["notes"][0] and "read as degrees" in rec.meta["notes"][0]
    assert "without a 'version' line" in rec.meta["source_format"]


def test_a_header_without_version_in_radians_is_read_and_said(tmp_path):
    t, knee = _walk()
    rec = read_recording(_legacy(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, np.radians(knee)])))
    np.testing.assert_allclose(rec.angles["knee"], np.pi / 2 + np.radians(knee), atol=1e-7)
    assert rec.meta["opensim"]["in_degrees"] is False and "read as radians" in rec.meta["notes"][0]
    stated = _legacy(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, knee]), extra="inDegrees=yes\n")
    assert read_recording(stated).meta["notes"][0].startswith("knee q1")  # stated: nothing decided


def test_a_header_without_version_whose_units_cannot_be_told_is_refused(tmp_path):
    t = np.arange(100) / 100.0
    odd = 2.0 + 3.0 * np.sin(2 * np.pi * t)  # within 2 pi, but 6 wide: no knee in radians, a still one in degrees
    with pytest.raises(SessionError, match=r"no inDegrees line, and the values cannot tell the units.*state inDegrees=yes or inDegrees=no"):
        read_recording(_legacy(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, odd])))


def test_a_header_without_version_checks_its_counts(tmp_path):
    t, knee = _walk(50)
    path = _legacy(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, knee]))
    path.write_text(path.read_text().replace("datarows 50", "datarows 60").replace("nRows=50", "nRows=60x"))
    with pytest.raises(SessionError, match="header 'datarows 60' but the file holds 50"):
        read_recording(path)


def test_a_real_simm_header_running_file_is_read_and_fitted():
    rec = read_recording(REAL / "hamner_run_simm_header.mot")
    assert rec.meta["opensim"]["in_degrees"] is True and "read as degrees" in rec.meta["notes"][0]
    assert rec.meta["opensim"]["conventions"]["knee"]["sign"] == -1.0  # Hamner's model, from gait2392
    assert rec.t.size == 600 and rec.t[-1] == pytest.approx(9.983)
    fit = fit_recording(rec, joints=["knee"]).joints["knee"]
    assert 2 * np.pi / fit.fit.params.omega == pytest.approx(0.69, rel=0.05)  # the stride


def test_state_paths_of_opensim_4_and_moco_are_read():
    rec = read_recording(REAL / "moco_2d_walk_reference.sto")  # inDegrees=no, /jointset/.../value columns
    conv = rec.meta["opensim"]["conventions"]
    assert conv["knee"]["column"] == "/jointset/knee_r/knee_angle_r/value"
    assert conv["hip"]["column"] == "/jointset/hip_r/hip_flexion_r/value"
    # the right knee stays within 15 deg of straight (stance): the same model's left knee tells the sign
    assert conv["knee"]["sign"] == -1.0 and "/jointset/knee_l/knee_angle_l/value spans" in conv["knee"]["rule"]
    raw = np.loadtxt(REAL / "moco_2d_walk_reference.sto", skiprows=6)[:, 7]
    np.testing.assert_allclose(rec.angles["knee"], np.pi / 2 + raw, atol=1e-12)


def test_speed_columns_are_not_angles_and_a_coordinate_given_twice_is_refused(tmp_path):
    t, knee = _walk(100)
    value, speed = "/jointset/knee_r/knee_angle_r/value", "/jointset/knee_r/knee_angle_r/speed"
    rows = np.column_stack([t, np.gradient(np.radians(knee), t), np.radians(knee)])
    rec = read_recording(_storage(tmp_path, ["time", speed, value], rows, header="version=1\ninDegrees=no"))
    assert rec.meta["opensim"]["conventions"]["knee"]["column"] == value
    np.testing.assert_allclose(np.degrees(rec.angles["knee"]), 90.0 + knee, atol=1e-4)
    twice = _storage(tmp_path, ["time", "knee_angle_r", value], np.column_stack([t, knee, knee]), name="t.mot")
    with pytest.raises(SessionError, match="coordinate knee_angle_r given twice"):
        read_recording(twice)


def test_missing_coordinates_say_what_the_file_has(tmp_path):
    t = np.arange(10) / 10.0
    names = ["time", "/jointset/groundPelvis/pelvis_tilt/value", "/jointset/groundPelvis/pelvis_tx/value"]
    path = _storage(tmp_path, names, np.column_stack([t, t, t]))
    with pytest.raises(SessionError, match=r"no column knee_angle_r .*the file has 3 column\(s\): 'time', "
                                           r"'/jointset/groundPelvis/pelvis_tilt/value'"):
        read_recording(path)


def test_radians_declared_over_degrees_say_the_units_look_wrong(tmp_path):
    t, knee = _walk()
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, knee]), header="version=1\ninDegrees=no")
    with pytest.raises(SessionError, match=r"inDegrees=no, but knee_angle_r spans -3[0-9]{3}\.\d to -[0-9]{3}\.\d deg "
                                           r"as radians.*are the values degrees\? state inDegrees=yes") as info:
        read_recording(path)
    assert "knee_flexion=" not in str(info.value)


def test_a_knee_near_straight_takes_the_sign_of_the_other_knee(tmp_path):
    t, knee = _walk()
    still = -5.0 - 4.0 * np.sin(2 * np.pi * t)  # within 15 deg of straight: its own sign cannot be told
    rec = read_recording(_storage(tmp_path, ["time", "knee_angle_r", "knee_angle_l"], np.column_stack([t, still, knee])))
    assert rec.meta["opensim"]["conventions"]["knee"]["sign"] == -1.0
    assert "the same model's knee_angle_l spans" in rec.meta["notes"][0]
    both = _storage(tmp_path, ["time", "knee_angle_r", "knee_angle_l"], np.column_stack([t, still, still]), name="b.mot")
    with pytest.raises(SessionError, match="cannot be told"):
        read_recording(both)


def test_degrees_declared_over_radians_ask_whether_they_are_radians(tmp_path):
    t, knee = _walk()
    path = _storage(tmp_path, ["time", "knee_angle_r"], np.column_stack([t, np.radians(knee)]))  # inDegrees=yes
    with pytest.raises(SessionError, match=r"cannot be told.*inDegrees=yes, but every coordinate lies within "
                                           r"\+-2 pi.*are the values radians\? state inDegrees=no"):
        read_recording(path)
