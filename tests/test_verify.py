"""elltio.export.control.verify and ``elltio verify``: refusal of bad references, scenarios, JSON, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from elltio.capture.config import load_config
from elltio.export.errors import InputError
from elltio.export.control.verify import verify_fit, verify_reference
from elltio.fitting.model import PAPER_EXERCISES, clipped, evaluate
from elltio.pipeline.cli import app

RATE = 1000.0


def _fit_doc(exercise: str = "exercise1", joints=("knee", "ankle")) -> dict:
    entries = {}
    for name in joints:
        p = PAPER_EXERCISES[exercise][name]
        entries[name] = {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": p.t_shift,
                         "sat_low": p.sat_low, "sat_high": p.sat_high, "form": p.form, "static": False}
    return {"sessions": [{"source": "synthetic.csv", "exercise": exercise, "joints": entries}]}


def _config(duration_s: float, **verification) -> dict:
    cfg = load_config()
    cfg["verification"] = {**cfg["verification"], "duration_s": duration_s, **verification}
    mc = dict(cfg["verification"]["scenarios"]["monte_carlo"], patients=3)
    cfg["verification"]["scenarios"] = {**cfg["verification"]["scenarios"], "monte_carlo": mc}
    return cfg


def _smooth(t, exercise="exercise1"):
    r = [evaluate(t, PAPER_EXERCISES[exercise][j]) for j in ("knee", "ankle")]
    return tuple(np.stack([r[0][i], r[1][i]], axis=1) for i in range(3))


def test_hard_clipped_reference_with_finite_differences_is_refused():
    t = np.arange(30_000) / RATE
    q = np.stack([clipped(t, PAPER_EXERCISES["exercise2"][j]) for j in ("knee", "ankle")], axis=1)
    qd = np.gradient(q, 1 / RATE, axis=0)
    qdd = np.gradient(qd, 1 / RATE, axis=0)
    with pytest.raises(InputError, match="acceleration|jerk") as info:
        verify_reference(t, q, qd, qdd, scenarios=("nominal",))
    assert "hard-clipped" in str(info.value)


def test_clipped_positions_with_unclipped_derivatives_are_refused():
    t = np.arange(30_000) / RATE
    q = np.stack([clipped(t, PAPER_EXERCISES["exercise2"][j]) for j in ("knee", "ankle")], axis=1)
    _, qd, qdd = _smooth(t, "exercise2")
    with pytest.raises(InputError, match="not the integral"):
        verify_reference(t, q, qd, qdd, scenarios=("nominal",))


@pytest.mark.parametrize(
    "change,match",
    [("shape", "shape"), ("nan", "non-finite"), ("time", "uniformly")],
)
def test_malformed_arrays_are_refused(change, match):
    t = np.arange(2000) / RATE
    q, qd, qdd = _smooth(t)
    if change == "shape":
        q = q[:, :1]
    elif change == "nan":
        qd = qd.copy()
        qd[10, 0] = np.nan
    else:
        t = t.copy()
        t[100:] += 0.01
    with pytest.raises(InputError, match=match):
        verify_reference(t, q, qd, qdd, scenarios=("nominal",))


def test_verify_reference_nominal_and_mass_change():
    t = np.arange(60_000) / RATE
    q, qd, qdd = _smooth(t)
    res = verify_reference(t, q, qd, qdd, config=_config(60.0), scenarios=("nominal", "mass_change"))
    assert res.passed, res.reasons
    for name in ("knee", "ankle"):
        j = res.joints[name]
        for key in ("rms_deg", "max_deg", "peak_torque_nm", "torque_limit_nm", "torque_margin_nm",
                    "limit_violations", "peak_velocity_deg_s", "peak_acceleration_deg_s2"):
            assert key in j
        assert 0 < j["rms_deg"] < 1e-3 and j["max_deg"] < 0.2
        assert 0 < j["peak_torque_nm"] < j["torque_limit_nm"]
        assert j["limit_violations"] == 0
    assert res.joints["knee"]["peak_velocity_deg_s"] == pytest.approx(10.2, rel=0.05)
    mc = res.scenarios["mass_change"]
    assert set(mc) == {"+1kg", "-1kg"}
    for s in mc.values():
        assert s["at_s"] == pytest.approx(30.0) and s["reconverged"] and 0 < s["reconverge_s"] < 5.0
    est = res.details["parameters"]["estimated"]
    assert est["m1*lc1+m2*l1"]["converged"]
    assert est["m1*lc1+m2*l1"]["final"] == pytest.approx(est["m1*lc1+m2*l1"]["true"], rel=0.01)
    lyap = res.details["lyapunov"]
    assert lyap["V_end"] < 0.01 * lyap["V0"] and lyap["worst_increase_relative"] < 1e-6
    sig = res.signals
    n = sig["t"].size
    assert sig["q"].shape == (n, 2) and sig["error"].shape == (n, 2) and sig["theta_hat"].shape == (n, 4)
    assert np.allclose(sig["q_d"] - sig["q"], sig["error"])
    doc = res.to_json()
    assert {"pass", "joints", "scenarios", "reasons"} <= set(doc)
    json.dumps(doc)  # JSON-ready


def test_monte_carlo_is_seeded_and_reports_worst_case():
    t = np.arange(20_000) / RATE
    q, qd, qdd = _smooth(t)
    cfg = _config(20.0)
    a = verify_reference(t, q, qd, qdd, config=cfg, scenarios=("nominal", "monte_carlo"))
    b = verify_reference(t, q, qd, qdd, config=cfg, scenarios=("nominal", "monte_carlo"))
    mc = a.scenarios["monte_carlo"]
    assert mc["patients"] == 3 and mc == b.scenarios["monte_carlo"]
    assert mc["worst"]["knee"]["max_deg"] >= a.joints["knee"]["max_deg"] * 0.5
    assert 0.65 * 38.0 <= mc["body_mass_kg"][0] <= mc["body_mass_kg"][1] <= 1.6 * 38.0  # the volunteer's
    assert mc["body_mass_drawn"] == "0.65 to 1.6 times the patient's"


def test_monte_carlo_draws_around_the_patient():
    """A 120 kg patient's population is drawn around 120 kg, not around the paper's volunteer."""
    from elltio.capture.session import TABLE1_BODY
    from elltio.export.control.scenarios import monte_carlo_patients

    exo = load_config()["exoskeleton"]
    heavy = {**TABLE1_BODY, "mass_kg": 120.0, "height_m": 1.85, "hip_height_m": 1.05, "knee_height_m": 0.56}
    _, drawn = monte_carlo_patients(heavy, exo, {"patients": 50, "seed": 1})
    masses = [d["body_mass_kg"] for d in drawn]
    assert 0.65 * 120.0 <= min(masses) < 100.0 < 150.0 < max(masses) <= 1.6 * 120.0
    _, drawn = monte_carlo_patients(heavy, exo, {"patients": 20, "seed": 1, "body_mass_scale": [0.9, 1.1]})
    assert all(108.0 <= d["body_mass_kg"] <= 132.0 for d in drawn)
    giant = {**heavy, "mass_kg": 240.0, "height_m": 2.25}  # drawn up to the plausible 250 kg and 2.3 m
    _, drawn = monte_carlo_patients(giant, exo, {"patients": 20, "seed": 1})
    assert max(d["body_mass_kg"] for d in drawn) == 250.0 and max(d["height_m"] for d in drawn) <= 2.3


def test_thresholds_fail_with_reasons():
    t = np.arange(20_000) / RATE
    q, qd, qdd = _smooth(t)
    res = verify_reference(t, q, qd, qdd, config=_config(20.0, rms_max_deg=1e-9), scenarios=("nominal",))
    assert not res.passed and any("RMS" in r for r in res.reasons)


def test_verify_fit_missing_joint_is_held_and_no_joint_refused():
    res = verify_fit(_fit_doc(joints=("knee",)), config=_config(15.0), scenarios=("nominal",))
    assert any("ankle" in n for n in res.details["notes"])
    assert np.allclose(res.signals["q_d"][:, 1], 0.0)
    with pytest.raises(InputError, match="nothing to verify"):
        verify_fit({"sessions": [{"joints": {}}]}, config=_config(15.0))
    with pytest.raises(InputError, match="out of range"):
        verify_fit(_fit_doc(), session_index=3, config=_config(15.0))
    bad = _fit_doc()
    del bad["sessions"][0]["joints"]["knee"]["omega"]
    with pytest.raises(InputError, match="omega"):
        verify_fit(bad, config=_config(15.0))


def _clinic(tmp_path, **verification) -> str:
    lines = ["[verification]", "duration_s = 60.0"] + [f"{k} = {v}" for k, v in verification.items()]
    lines += ["[verification.scenarios.monte_carlo]", "patients = 2"]
    path = tmp_path / "clinic.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_cli_verify_json_pass_and_figures(tmp_path):
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps(_fit_doc()))
    figs = tmp_path / "figs"
    result = CliRunner().invoke(
        app, ["verify", str(fit), "--json", "--config", _clinic(tmp_path), "--figures", str(figs)]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["pass"] is True
    assert set(doc["joints"]) == {"knee", "ankle"}
    assert {"rms_deg", "max_deg", "peak_torque_nm"} <= set(doc["joints"]["knee"])
    assert {"nominal", "mass_change", "monte_carlo"} <= set(doc["scenarios"])
    assert sorted(p.name for p in figs.iterdir()) == ["error.png", "estimates.png", "lyapunov.png", "tracking.png"]
    assert (figs / "tracking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_verify_fail_exit_1_and_bad_input_exit_2(tmp_path):
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps(_fit_doc()))
    result = CliRunner().invoke(app, ["verify", str(fit), "--config", _clinic(tmp_path, rms_max_deg=1e-9)])
    assert result.exit_code == 1
    assert "FAIL" in result.stdout and "RMS" in result.stdout
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    result = CliRunner().invoke(app, ["verify", str(broken)])
    assert result.exit_code == 2 and "broken.json" in result.output
    result = CliRunner().invoke(app, ["verify", str(tmp_path / "missing.json")])
    assert result.exit_code == 2


def test_cli_verify_exported_table_directory(tmp_path):
    """``elltio export`` writes tables; ``elltio verify DIR`` verifies what the firmware will play."""
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps(_fit_doc()))
    clinic = tmp_path / "clinic.toml"
    clinic.write_text("[verification.scenarios.monte_carlo]\npatients = 2\n")
    out = tmp_path / "tables"
    runner = CliRunner()
    result = runner.invoke(app, ["export", str(fit), "--out", str(out), "--repetitions", "1", "--config", str(clinic)])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["verify", str(out), "--json", "--config", str(clinic)])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["pass"] is True and doc["joints"]["knee"]["max_deg"] < 0.5
    assert doc["scenarios"]["monte_carlo"]["patients"] == 2
    assert doc["joints"]["knee"]["peak_velocity_deg_s"] > 0
    source = out / "trajectory.c"
    source.write_text(source.read_text().replace("elltio", "elltlo", 1))
    result = runner.invoke(app, ["verify", str(out), "--config", str(clinic)])
    # a table directory whose files disagree is a failed check (exit 1), not bad input
    assert result.exit_code == 1 and "trajectory.c: differs from the exported file" in result.output
    assert "FAIL" in result.output


def test_verify_fit_checks_the_routine_export_would_run():
    """The paper's raw exercise-2 warm-up leaves the comfort range; the routine does not run it."""
    doc = _fit_doc("exercise2")
    raw = _smooth(np.arange(0, 10, 0.001), "exercise2")[0]
    assert np.degrees(raw[:, 0].min()) < -10.0
    res = verify_fit(doc, config=_config(20.0), scenarios=("nominal",))
    assert res.passed, res.reasons
    assert any("routine elltio export builds" in n for n in res.details["notes"])
    q_d = res.signals["q_d"]
    assert q_d[0] == pytest.approx([0.0, 0.0]) and q_d[-1] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert q_d[:, 0].min() >= 0.0 and q_d[:, 0].max() <= np.radians(60.0)
