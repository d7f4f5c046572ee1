"""The safety envelope: a clinic file narrows the limits, never widens them."""

import json

import pytest
from typer.testing import CliRunner

from elltio.capture.config import load_config
from elltio.export.envelope import check_envelope, load_checked_config
from elltio.export.errors import InputError
from elltio.fitting.model import PAPER_EXERCISES
from elltio.pipeline.cli import app

LAX = """
[limits.comfort.knee]
min_deg = -10.0
max_deg = 170.0
[limits.motion]
comfort_snap_deg = 5.0
[limits.motion.knee]
max_velocity_deg_s = 1000.0
[verification]
rms_max_deg = 10.0
allow_saturation = true
torque_margin_min_nm = -5.0
[verification.scenarios.monte_carlo]
patients = 0
[verification.scenarios.mass_change]
delta_kg = [0.5]
"""


def test_defaults_and_a_narrower_clinic_file_are_inside_the_envelope(tmp_path):
    check_envelope(load_config())
    clinic = tmp_path / "narrow.toml"
    clinic.write_text("[limits.comfort.knee]\nmax_deg = 45.0\n[verification]\nrms_max_deg = 0.5\n")
    check_envelope(load_config(clinic))


def test_every_widened_value_is_named(tmp_path):
    clinic = tmp_path / "lax.toml"
    clinic.write_text(LAX)
    with pytest.raises(InputError) as info:
        load_checked_config(clinic)
    lines = str(info.value).splitlines()[1:]
    assert len(lines) == 9 and all("lax.toml: [" in line and "never widen" in line for line in lines)
    for fragment in ("[limits.comfort.knee] min_deg: expected at least 0", "found -10",
                     "[limits.comfort.knee] max_deg: expected at most 60", "found 170",
                     "comfort_snap_deg: expected at most 3", "max_velocity_deg_s: expected at most 60",
                     "[verification] rms_max_deg: expected at most 2", "allow_saturation: expected false",
                     "torque_margin_min_nm: expected at least 0", "patients: expected at least 1",
                     "delta_kg: expected a change of at least 1 kg"):
        assert sum(fragment in line for line in lines) == 1, fragment


def test_a_lax_clinic_file_cannot_export_an_unsafe_fit(tmp_path):
    knee = PAPER_EXERCISES["exercise1"]["knee"]
    entries = {j: {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0,
                   "sat_low": None, "sat_high": None} for j, p in PAPER_EXERCISES["exercise1"].items()}
    entries["knee"]["C"] = 1.0  # swings to 103 deg
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"sessions": [{"source": "x", "joints": entries}]}))
    clinic = tmp_path / "lax.toml"
    clinic.write_text(LAX)
    out = tmp_path / "table"
    result = CliRunner().invoke(app, ["export", str(fit), "--out", str(out), "--config", str(clinic)])
    assert result.exit_code == 2, result.output
    assert "safety envelope" in result.output and not out.exists()
    result = CliRunner().invoke(app, ["verify", str(fit), "--config", str(clinic)])
    assert result.exit_code == 2 and "safety envelope" in result.output
    assert knee.C == 0.6  # the shared exercise is untouched
