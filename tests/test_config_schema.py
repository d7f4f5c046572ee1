"""A configuration that cannot be fooled: the schema and the safety envelope, for every command."""

import copy
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from elltio.capture.config import load_config
from elltio.capture.errors import ConfigError
from elltio.export.control.verify import transient_s
from elltio.export.envelope import (ACTUATORS_RATED, COMFORT_DEG, HOLDS_MAX, MOTION_MAX, REFERENCE_CHECKS_MAX,
                                    VERIFICATION_MAX, check_envelope, load_checked_config)
from elltio.export.errors import InputError
from elltio.export.plant.params import leg_parameters, torque_limits
from elltio.fitting.model import PAPER_EXERCISES
from elltio.pipeline.cli import app

runner = CliRunner()
NAN_THRESHOLDS = ("rms_max_deg", "max_error_deg", "limit_tolerance_deg", "torque_margin_min_nm", "reconverge_tol_deg")
#: Gains so weak that the gate refuses the paper's exercise 2 on tracking (RMS about 11 deg).
WEAK = "[controller.gains]\nkp = [4.0, 0.4]\nkv = [0.2, 0.02]\n[verification.scenarios.monte_carlo]\npatients = 1\n"

#: (clinic file, the key its one refusal line must name): widening or invalid, each refused.
BAD = [
    *((f"[verification]\n{key} = nan\n", f"[verification] {key}") for key in NAN_THRESHOLDS),
    ("[verification]\nrms_max_deg = inf\n", "[verification] rms_max_deg"),
    ("[limits.comfort.knee]\nmax_deg = nan\n", "[limits.comfort.knee] max_deg"),
    ("[verification]\ntransient_s = 1e9\nmax_transient_fraction = 1.0\n", "[verification] transient_s"),
    ("[verification]\nmax_transient_fraction = 0.9\n", "[verification] max_transient_fraction"),
    ("[verification]\ntransient_s = 600.0\n", "[verification] transient_s"),
    ("[exoskeleton.sea.knee]\nmax_motor_force_n = 1e7\n", "[exoskeleton.sea.knee] max_motor_force_n"),
    ("[exoskeleton.sea.knee]\nmax_motor_force_n = 300.0\n", "[exoskeleton.sea.knee] max_motor_force_n"),
    ("[exoskeleton.sea.ankle]\nmax_motor_force_n = 250.0\n", "[exoskeleton.sea.ankle] max_motor_force_n"),
    ("[exoskeleton.sea.knee]\nlever_oa_m = 0.1\n", "[exoskeleton.sea.knee] lever_oa_m"),
    ("[exoskeleton.sea.ankle]\nnut_mass_kg = 0.0\n", "[exoskeleton.sea.ankle] nut_mass_kg"),
    ("[exoskeleton.sea.knee]\nbeta_deg = 0.0\n", "[exoskeleton.sea.knee] beta_deg"),
    ("[verification]\nrms_max = 0.5\n", "[verification] rms_max"),
    ("[limits.comfort.knee]\nmax_dge = 45\n", "[limits.comfort.knee] max_dge"),
    ("[limits.motion.hip]\nmax_velocity_deg_s = 10.0\n", "[limits.motion] hip"),
    ("[exoskeleton.sea.hip]\nmax_motor_force_n = 100.0\n", "[exoskeleton.sea] hip"),
    ("[limits]\ncomfort = 5\n", "[limits] comfort"),
    ('[verification]\nallow_saturation = "false"\n', "[verification] allow_saturation"),
    ("[verification.scenarios.monte_carlo]\npatients = 2.5\n", "[verification.scenarios.monte_carlo] patients"),
    ('[limits.motion.knee]\nmax_velocity_deg_s = "40"\n', "[limits.motion.knee] max_velocity_deg_s"),
    ("[controller.gains]\nkp = [400.0]\n", "[controller.gains] kp"),
    ("[limits.comfort.knee]\nmax_deg = 90.0\n", "[limits.comfort.knee] max_deg"),
    ("[limits.comfort.ankle]\nmin_deg = -30.0\n", "[limits.comfort.ankle] min_deg"),
    ("[limits.comfort.knee]\nmin_deg = 50.0\nmax_deg = 40.0\n", "[limits.comfort.knee] min_deg"),
    ("[verification]\nallow_saturation = true\n", "[verification] allow_saturation"),
    ("[verification]\ntorque_margin_min_nm = -1.0\n", "[verification] torque_margin_min_nm"),
    ("[verification]\nreconverge_tol_deg = 5.0\n", "[verification] reconverge_tol_deg"),
    ("[verification.scenarios.monte_carlo]\npatients = 0\n", "[verification.scenarios.monte_carlo] patients"),
    ("[verification.scenarios.mass_change]\ndelta_kg = [0.5]\n", "[verification.scenarios.mass_change] delta_kg"),
    ("[verification.scenarios.mass_change]\nat_fraction = 0.99\n", "[verification.scenarios.mass_change] at_fraction"),
    ("[verification.reference_checks]\nmax_jerk_deg_s3 = 1e6\n", "[verification.reference_checks] max_jerk_deg_s3"),
    ("[limits.motion]\ncomfort_snap_deg = 5.0\n", "[limits.motion] comfort_snap_deg"),
    ("[limits.motion.ankle]\nmax_jerk_deg_s3 = 5000.0\n", "[limits.motion.ankle] max_jerk_deg_s3"),
]


def _clinic(tmp_path, text, name="clinic.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _fit(tmp_path):
    entries = {j: {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0,
                   "sat_low": p.sat_low, "sat_high": p.sat_high} for j, p in PAPER_EXERCISES["exercise2"].items()}
    path = tmp_path / "fit.json"
    path.write_text(json.dumps({"sessions": [{"source": "x", "exercise": "exercise2", "joints": entries}]}))
    return path


@pytest.mark.parametrize("text, key", BAD, ids=[k + f" #{i}" for i, (_t, k) in enumerate(BAD)])
def test_config_show_refuses_each_widening_or_invalid_configuration(tmp_path, text, key):
    clinic = _clinic(tmp_path, text)
    result = runner.invoke(app, ["config", "show", "--config", str(clinic)])
    assert result.exit_code == 2, result.output
    assert "in force" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("  - ")]
    assert lines and all(line.startswith(f"  - {clinic}: [") and ": expected " in line and ", found " in line
                         for line in lines), result.output
    assert sum(line.startswith(f"  - {clinic}: {key}") for line in lines) == 1, result.output


def test_nan_thresholds_cannot_turn_a_refusal_into_an_export(tmp_path):
    fit, out = _fit(tmp_path), tmp_path / "table"
    weak = _clinic(tmp_path, WEAK, "weak.toml")
    result = runner.invoke(app, ["export", str(fit), "--out", str(out), "--repetitions", "1", "--config", str(weak)])
    assert result.exit_code == 1 and "RMS error" in result.output and not out.exists()
    nan = _clinic(tmp_path, WEAK + "[verification]\n" + "".join(f"{k} = nan\n" for k in NAN_THRESHOLDS), "nan.toml")
    result = runner.invoke(app, ["export", str(fit), "--out", str(out), "--repetitions", "1", "--config", str(nan)])
    assert result.exit_code == 2 and not out.exists()
    lines = [line for line in result.output.splitlines() if "nan.toml" in line]
    assert len(lines) == len(NAN_THRESHOLDS)
    for key in NAN_THRESHOLDS:
        assert sum(f"[verification] {key}: expected a finite number" in line and line.endswith("found nan")
                   for line in lines) == 1


def test_a_type_error_is_bad_input_not_an_internal_error(tmp_path):
    clinic = _clinic(tmp_path, "[limits]\ncomfort = 5\n")
    for args in (["config", "show"], ["export", str(_fit(tmp_path)), "--out", str(tmp_path / "t")],
                 ["verify", str(_fit(tmp_path))]):
        result = runner.invoke(app, [*args, "--config", str(clinic)])
        assert result.exit_code == 2, (args, result.output)
        assert f"{clinic}: [limits] comfort: expected a table with keys hip, knee, ankle, found 5" in result.output


def test_every_command_that_reads_a_configuration_checks_it_first(tmp_path):
    clinic = _clinic(tmp_path, "[exoskeleton.sea.knee]\nmax_motor_force_n = 1e7\n")
    session = tmp_path / "no-such-session"
    out = tmp_path / "out"
    for args in (["run", "--session", str(session), "--out", str(out)], ["batch", str(tmp_path), "--out", str(out)],
                 ["demo", "--fast", "--out", str(out)], ["capture", "--simulate", "--out", str(out)],
                 ["calibrate", "--port", str(tmp_path / "no-tty"), "--out", str(out / "c.json")],
                 ["verify", str(_fit(tmp_path))], ["export", str(_fit(tmp_path)), "--out", str(out)]):
        result = runner.invoke(app, [*args, "--config", str(clinic)])
        assert result.exit_code == 2, (args, result.output)
        assert "[exoskeleton.sea.knee] max_motor_force_n" in result.output, args
        assert not out.exists(), args


def test_the_actuators_may_be_derated_never_uprated(tmp_path):
    lower = _clinic(tmp_path, "[exoskeleton.sea.knee]\nmax_motor_force_n = 200.0\nbeta_deg = 20.0\n")
    config = load_checked_config(lower)
    leg = leg_parameters(None, config["exoskeleton"])
    assert torque_limits(leg, config["exoskeleton"])[0] < torque_limits(leg, load_config()["exoskeleton"])[0]
    for joint, rated in ACTUATORS_RATED.items():
        assert {k: load_config()["exoskeleton"]["sea"][joint][k] for k in rated} == rated


def test_defaults_name_their_file_and_schema_errors_name_every_problem(tmp_path):
    clinic = _clinic(tmp_path, "[verification]\nrms_max = 0.5\nrms_max_deg = nan\n[limits.comfort.knee]\nmax_dge = 45\n")
    with pytest.raises(ConfigError) as info:
        load_config(clinic)
    lines = str(info.value).splitlines()
    assert lines[0].endswith("3 problems") and len(lines) == 4
    assert all(line.startswith(f"  - {clinic}: ") for line in lines[1:])
    broken = copy.deepcopy(load_config())
    del broken["verification"]["rms_max_deg"]
    with pytest.raises(ConfigError, match=r"verification\.toml: \[verification\] rms_max_deg: expected .*key is missing"):
        check_envelope(broken, lambda path: f"data/{path[0]}.toml")


# -- property: whatever the validator accepts lies inside the envelope ---------------------------


def _leaves(table, path=()):
    for key, value in table.items():
        if isinstance(value, dict):
            yield from _leaves(value, (*path, key))
        else:
            yield (*path, key), value


DEFAULTS = load_config()
LEAVES = [path for path, value in _leaves(DEFAULTS) if isinstance(value, (int, float, list)) and not isinstance(value, bool)]
WILD = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**9, 10**9), st.booleans(),
                 st.text(max_size=3), st.lists(st.floats(allow_nan=True), max_size=3))


@st.composite
def configs(draw):
    config = copy.deepcopy(DEFAULTS)
    for path in draw(st.lists(st.sampled_from(LEAVES), min_size=1, max_size=4, unique=True)):
        table = config
        for key in path[:-1]:
            table = table[key]
        old = table[path[-1]]
        if isinstance(old, list):
            new = [x * draw(st.floats(0.0, 3.0)) if isinstance(x, float) else x for x in old]
        else:
            new = draw(st.floats(0.0, 3.0).map(lambda f: type(old)(old * f) if old else f))
        table[path[-1]] = draw(WILD) if draw(st.integers(0, 3)) == 0 else new
    if draw(st.integers(0, 9)) == 0:
        config["verification"]["rms_max"] = 0.5
    return config


def _finite(table):
    return all(all(math.isfinite(x) for x in (v if isinstance(v, list) else [v]) if isinstance(x, float))
               for _path, v in _leaves(table))


def _inside(config):
    lim, ver, sea = config["limits"], config["verification"], config["exoskeleton"]
    assert _finite(config)
    for joint, (lo, hi) in COMFORT_DEG.items():
        assert lo <= lim["comfort"][joint]["min_deg"] < lim["comfort"][joint]["max_deg"] <= hi
        assert all(lim["motion"][joint][k] <= v for k, v in MOTION_MAX.items())
    assert all(lim["motion"][k] <= v for k, v in HOLDS_MAX.items())
    assert all(0 <= ver[k] <= v for k, v in VERIFICATION_MAX.items())
    assert all(0 < ver["reference_checks"][k] <= v for k, v in REFERENCE_CHECKS_MAX.items())
    assert ver["torque_margin_min_nm"] >= 0 and ver["allow_saturation"] is False
    assert ver["scenarios"]["monte_carlo"]["patients"] >= 1
    assert max(abs(d) for d in ver["scenarios"]["mass_change"]["delta_kg"]) >= 1.0
    for duration in (10.0, 100.0, 500.0, 5000.0):
        assert duration - transient_s(ver, duration) >= duration / 2  # the RMS covers at least half the run
    rated = {**sea, "sea": ACTUATORS_RATED}
    for body in ({}, {"mass_kg": 120.0, "height_m": 1.85, "knee_height_m": 0.567, "foot_length_m": 0.303}):
        leg = leg_parameters(body, sea)
        assert all(a <= b + 1e-12 for a, b in zip(torque_limits(leg, sea), torque_limits(leg, rated)))
    assert "rms_max" not in ver


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs())
def test_any_configuration_the_validator_accepts_lies_inside_the_envelope(config):
    try:
        check_envelope(config)
    except (ConfigError, InputError):
        return
    _inside(config)


def test_the_property_sees_accepted_configurations():
    """The strategy is not vacuous: narrowing changes are accepted, and checked by the same predicate."""
    config = copy.deepcopy(DEFAULTS)
    config["verification"]["rms_max_deg"] = 0.5
    config["exoskeleton"]["sea"]["knee"]["max_motor_force_n"] = 200.0
    config["limits"]["comfort"]["knee"]["max_deg"] = 45.0
    check_envelope(config)
    _inside(config)
