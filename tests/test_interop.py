"""Session angles as OpenSim Storage (.sto) and CSV with units in the header."""

import math

import numpy as np
import pytest

from elltio.capture.demonstration import generate
from elltio.capture.errors import SessionError
from elltio.capture.session import Recording, read_recording, write_session
from elltio.pipeline.errors import PipelineError
from elltio.pipeline.interop import convert_session, read_sto, to_csv, to_sto


@pytest.fixture()
def session(tmp_path):
    t, angles = generate("exercise2", duration_s=20.0, seed=3)
    rec = Recording("x", t, angles)
    return write_session(tmp_path / "s1", rec, {"patient_id": "P-007", "session_id": "S1", "synthetic": True})


def test_sto_header_and_columns_follow_the_storage_format(session, tmp_path):
    out = convert_session(session, tmp_path / "s1.sto", to="sto")
    lines = out.read_text().splitlines()
    end = lines.index("endheader")
    assert lines[0] == "S1"
    assert lines[1:end - 1] == ["version=1", "nRows=2000", "nColumns=4", "inDegrees=yes",
                                "knee_flexion=positive", "ankle_dorsiflexion=positive"]
    assert "Rajagopal 2016" in lines[end - 1] and "knee flexion" in lines[end - 1]
    assert lines[end + 1].split("\t") == ["time", "knee_angle_r", "ankle_angle_r", "hip_flexion_r"]
    header, columns, data = read_sto(out)
    rec = read_recording(session)
    assert data.shape == (2000, 4)
    np.testing.assert_allclose(data[:, 0], rec.t, atol=1e-8)
    # OpenSim's convention: knee flexion = 90 deg - q1 (a straight knee, q1 = 90 deg, is 0)
    np.testing.assert_allclose(data[:, 1], 90.0 - np.degrees(rec.angles["knee"]), atol=1e-7)
    np.testing.assert_allclose(data[:, 2], np.degrees(rec.angles["ankle"]), atol=1e-7)
    assert math.isclose(data[:, 1].min(), 90.0 - np.degrees(rec.angles["knee"]).max(), abs_tol=1e-6)


@pytest.mark.parametrize("model, units", [("rajagopal", "deg"), ("gait2392", "deg"), ("rajagopal", "rad")])
def test_elltio_reads_its_own_sto_back(session, tmp_path, model, units):
    out = tmp_path / "s1.sto"
    out.write_text(to_sto(read_recording(session), units=units, model=model, side="l"))
    back, rec = read_recording(out, side="l"), read_recording(session)
    for joint in ("knee", "ankle", "hip"):
        np.testing.assert_allclose(back.angles[joint], rec.angles[joint], atol=1e-7)
    knee = back.meta["opensim"]["conventions"]["knee"]
    assert knee["sign"] == (1.0 if model == "rajagopal" else -1.0) and "header knee_flexion" in knee["rule"]


def test_a_real_recording_converts_and_comes_back(tmp_path):
    from pathlib import Path

    real = Path(__file__).resolve().parent.parent / "data" / "real" / "gait2392_walk.mot"
    out = convert_session(real, tmp_path / "walk.sto", to="sto", model="gait2392")
    _, columns, data = read_sto(out)
    source = read_recording(real)
    lines = real.read_text().splitlines()
    raw = np.loadtxt(lines[lines.index("endheader") + 2:])
    assert columns[1] == "knee_angle_r"
    np.testing.assert_allclose(data[:, 1], raw[:, 2], atol=1e-6)  # gait2392's own knee_angle_r again
    np.testing.assert_allclose(read_recording(out).angles["knee"], source.angles["knee"], atol=1e-7)


def test_sto_in_radians_and_left_side(session):
    text = to_sto(read_recording(session), units="rad", side="l", name="my trial")
    assert text.splitlines()[0] == "my trial"
    assert "inDegrees=no" in text
    lines = text.splitlines()
    end = lines.index("endheader")
    assert "knee_angle_l" in lines[end + 1]
    knee = np.array([float(line.split("\t")[1]) for line in lines[end + 2:]])
    assert np.abs(knee).max() < math.pi  # radians, not degrees


def test_csv_names_units_and_reads_back_as_a_session(session, tmp_path):
    out = convert_session(session, tmp_path / "angles.csv", to="csv", units="deg")
    assert out.read_text().splitlines()[0] == "t_s,hip_deg,knee_deg,ankle_deg"
    back = read_recording(out)
    rec = read_recording(session)
    np.testing.assert_allclose(back.angles["knee"], rec.angles["knee"], atol=1e-7)
    rad = to_csv(rec, units="rad")
    assert rad.splitlines()[0] == "t_s,hip_rad,knee_rad,ankle_rad"


def test_bad_format_units_and_session_are_refused_and_nothing_written(session, tmp_path):
    with pytest.raises(PipelineError, match="--to"):
        convert_session(session, tmp_path / "x.mot", to="mot")
    with pytest.raises(PipelineError, match="units"):
        convert_session(session, tmp_path / "x.sto", units="grad")
    with pytest.raises(SessionError, match="no such session"):
        convert_session(tmp_path / "missing", tmp_path / "y.sto")
    assert not (tmp_path / "x.mot").exists() and not (tmp_path / "x.sto").exists()
    assert not (tmp_path / "y.sto").exists()


def test_read_sto_refuses_a_file_without_endheader(tmp_path):
    bad = tmp_path / "bad.sto"
    bad.write_text("name\nversion=1\ntime\tknee\n0\t1\n")
    with pytest.raises(PipelineError, match="endheader"):
        read_sto(bad)
