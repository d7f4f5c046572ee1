"""Stages pass objects: the pipeline hands the fit and the configuration to the export as they
are; fit.json is written for the user, never read back (paths only at the edge)."""

import copy
import json

import numpy as np
import pytest

import elltio.export.exporter as exporter
import elltio.export.routine.fitinput as fitinput
from elltio.capture.config import load_config
from elltio.fitting.model import PAPER_EXERCISES
from elltio.pipeline.checks import export_and_verify, refused_routine, routine_of


def _joint(p, **changes):
    p = p.with_(**changes)
    return {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0, "sat_low": p.sat_low,
            "sat_high": p.sat_high, "form": "intended"}


def _session_fit(**joints):
    ex = PAPER_EXERCISES["exercise2"]
    return {"session_id": "S-hand", "source": "nowhere", "exercise": "exercise2",
            "joints": {"knee": joints.get("knee") or _joint(ex["knee"]), "ankle": _joint(ex["ankle"]),
                       "hip": {"static": True, "mean": 0.1}}}


@pytest.fixture()
def config():
    cfg = copy.deepcopy(load_config())
    cfg["verification"]["scenarios"]["monte_carlo"]["patients"] = 2
    return cfg


@pytest.fixture()
def no_file_reads(monkeypatch):
    def refuse(*args, **_kwargs):
        raise AssertionError(f"the export read a file back: {args}")

    monkeypatch.setattr(fitinput, "read_json", refuse)
    monkeypatch.setattr(exporter, "load_fit", refuse)
    monkeypatch.setattr(exporter, "load_checked_config", refuse)


def test_the_export_takes_the_fit_and_the_configuration_as_objects(tmp_path, config, no_file_reads):
    fit = _session_fit()
    checked = export_and_verify(fit, tmp_path / "export", config, (1, 1, 5.0), fit_file=tmp_path / "fit.json")
    assert checked.passed, checked.reasons
    assert checked.verified_on == "the exported table"
    doc = json.loads((tmp_path / "export" / "trajectory.json").read_text())
    assert doc["provenance"]["fit_file"] == str(tmp_path / "fit.json") and doc["provenance"]["session_id"] == "S-hand"
    assert not (tmp_path / "fit.json").exists()  # recorded as where the user's copy is, never needed
    tables = checked.exported.tables
    routine = routine_of(tables)
    assert np.allclose(np.diff(routine["knee"]["t"]), 0.05)
    assert routine["knee"]["t"][-1] == pytest.approx(checked.exported.routine.duration_s, abs=0.05)


def test_a_refused_routine_is_rebuilt_from_the_objects(tmp_path, config, no_file_reads):
    wide = _joint(PAPER_EXERCISES["exercise2"]["knee"], B=0.9, C=0.6, sat_high=None)
    fit = _session_fit(knee=wide)
    checked = export_and_verify(fit, tmp_path / "export", config, (1, 1, 5.0))
    assert not checked.passed and checked.export_dir is None and checked.exported is None
    assert any("range of motion" in d for d in checked.details)
    assert not (tmp_path / "export").exists()
    routine = refused_routine(fit, config, (1, 1, 5.0))
    assert np.degrees(np.max(routine["knee"]["q"])) > 80.0  # drawn where it leaves the 60 deg comfort range
