"""OpenSim motion files read as sessions: real recordings, sign conventions, refusals."""

from pathlib import Path

import numpy as np
import pytest

from elltio.capture.errors import SessionError
from elltio.capture.session import read_recording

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
    ("inDegrees=yes", "not supported: OpenSim Storage without a 'version'"),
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
