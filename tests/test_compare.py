"""Model comparison: the paper's model, a Fourier series (K by BIC), a per-cycle template."""

import math

import numpy as np
import pytest

from elltio.capture.demonstration import LSB_RAD, generate
from elltio.fitting.compare import compare_models, fourier_score
from elltio.fitting.fit import fit_joint
from elltio.fitting.model import PAPER_EXERCISES, TrajectoryParams, clipped
from elltio.fitting.template import scaled_template_score, template_score, warped_phase

NOISE_FLOOR = math.sqrt(0.01**2 + LSB_RAD**2 / 12)  # 0.0106 rad


@pytest.fixture(scope="module")
def human_exercise1():
    """A 300 s human demonstration of exercise 1 (drift in period and amplitude), fitted."""
    t, angles = generate("exercise1", duration_s=300.0, seed=11)
    return t, angles["knee"], fit_joint(t, angles["knee"], joint="knee")


def test_on_exact_paper_data_the_paper_model_wins():
    p = PAPER_EXERCISES["exercise2"]["knee"]
    t = np.arange(0, 100.0, 0.01)
    rng = np.random.default_rng(12)
    q = np.round((clipped(t, p) + rng.normal(0, 0.01, t.size)) / LSB_RAD) * LSB_RAD
    cmp_ = compare_models(t, q, p)
    d = cmp_.to_dict()
    assert d["best"] == "paper"
    assert d["default_for_export"] == "paper"
    assert d["models"]["paper"]["rmse"] == pytest.approx(NOISE_FLOOR, rel=0.05)
    assert d["noise_floor_rad"] == pytest.approx(NOISE_FLOOR, rel=0.05)
    assert d["models"]["template"]["delta_bic"] > 0  # more parameters, no better
    assert d["models"]["template_scaled"]["delta_bic"] > 0
    assert d["models"]["template_scaled"]["gain_cv"] < 0.01  # a steady amplitude
    assert d["paper_rmse_over_noise"] < 1.1


def test_on_a_human_demonstration_the_template_explains_the_drift(human_exercise1):
    t, q, fit = human_exercise1
    d = compare_models(t, q, fit.params).to_dict()
    paper, fourier, template = (d["models"][k] for k in ("paper", "fourier", "template"))
    # the paper's single sine is far above the noise floor: the therapist drifted
    assert d["noise_floor_rad"] == pytest.approx(NOISE_FLOOR, rel=0.05)
    assert paper["rmse"] > 4 * d["noise_floor_rad"]
    # a fixed periodic shape cannot follow the drift either (it may even trail the sharp clip)
    assert 0.8 * paper["rmse"] < fourier["rmse"] < 1.05 * paper["rmse"]
    assert template["rmse"] < 0.5 * paper["rmse"]  # time-warping each cycle removes most of it
    scaled = d["models"]["template_scaled"]
    assert scaled["rmse"] < template["rmse"]  # each cycle's own amplitude: the rest of the drift
    assert scaled["rmse"] < 1.5 * d["noise_floor_rad"]
    assert scaled["gain_cv"] > 0.01  # +-10 % amplitude drift
    assert d["best"] == "template_scaled"
    assert d["delta_bic_best"] == scaled["delta_bic"] < template["delta_bic"] < 0
    assert d["rmse_ratio_paper_to_best"] > 2
    assert 1 <= fourier["K"] <= 10 and len(fourier["bic_by_K"]) == 10
    assert "noise floor" in d["explanation"] and "default for export" in d["explanation"]
    n_win = d["n"]
    assert n_win < t.size  # scored on the complete cycles only
    assert d["window_s"][0] > t[0] and d["window_s"][1] < t[-1] + 1e-9


def test_template_recovers_a_warped_cycle_shape():
    # cycles of varying period but one shape: the template fits them to the noise
    rng = np.random.default_rng(15)
    periods = 5.0 * (1 + 0.06 * rng.uniform(-1, 1, 12))
    crossings = np.concatenate([[0.0], np.cumsum(periods)])
    t = np.arange(0, crossings[-1], 0.01)
    phi, _ = warped_phase(t, crossings)
    q = 0.4 * np.sin(2 * np.pi * phi) + 0.1 * np.sin(4 * np.pi * phi) + rng.normal(0, 0.01, t.size)
    score = template_score(t, q, crossings)
    assert score.rmse == pytest.approx(0.01, rel=0.1)
    assert score.detail["n_cycles"] == 12
    gains = 1 + 0.1 * rng.uniform(-1, 1, 12)
    _, idx = warped_phase(t, crossings)
    scaled_q = 0.2 + gains[idx] * (q - 0.2)
    scaled = scaled_template_score(t, scaled_q, crossings, score.detail["nodes"])
    assert scaled.rmse == pytest.approx(0.01, rel=0.15)
    assert scaled.detail["gain_cv"] == pytest.approx(np.std(gains, ddof=1) / np.mean(gains), rel=0.1)
    assert template_score(t, scaled_q, crossings).rmse > 1.5 * scaled.rmse


def test_fourier_picks_the_number_of_harmonics_by_bic():
    p = TrajectoryParams(B=0.0, C=0.3, Ci=0.0, omega=2 * math.pi / 5.0, t_shift=30.0)
    t = np.arange(0, 60.0, 0.01)
    ph = p.omega * (t + p.t_shift)
    rng = np.random.default_rng(13)
    q = 0.3 * np.sin(ph) + 0.1 * np.cos(2 * ph) + 0.05 * np.sin(3 * ph) + rng.normal(0, 0.01, t.size)
    score = fourier_score(t, q, p)
    assert score.detail["K"] == 3
    assert score.rmse == pytest.approx(0.01, rel=0.05)
    assert np.argmin(score.detail["bic_by_K"]) == 2


def test_too_few_cycles_leaves_the_template_out():
    p = PAPER_EXERCISES["exercise1"]["knee"]
    t = np.arange(0, 80.0, 0.01)
    q = clipped(t, p) + np.random.default_rng(14).normal(0, 0.01, t.size)
    d = compare_models(t, q, p).to_dict()
    assert "template" not in d["models"] and "template_scaled" not in d["models"]
    assert d["n"] == t.size and set(d["models"]) == {"paper", "fourier"}
