"""Seeded recovery tests of the trajectory fitter (elltio.fitting.fit.fit_joint)."""

from __future__ import annotations

import numpy as np
import pytest

from elltio.fitting.clipmodel import ClippedModel
from elltio.fitting.errors import InputError, NotFittable
from elltio.fitting.fit import JointFit, fit_joint
from elltio.fitting.model import EXERCISE_DURATION_S, PAPER_EXERCISES, TrajectoryParams, clipped, paper_trajectory

LSB = 2 * np.pi / 512
SIGMA = 0.01


def record(p: TrajectoryParams, t: np.ndarray, seed: int, sigma: float = SIGMA) -> np.ndarray:
    """Clipped trajectory + white noise, quantised like the brace's encoder."""
    rng = np.random.default_rng(seed)
    q = clipped(t, p) + rng.normal(0.0, sigma, t.size)
    return np.round(q / LSB) * LSB


def assert_close(fit: JointFit, p: TrajectoryParams, names: tuple[str, ...], k: float = 5.0) -> None:
    for name in names:
        est, true, se = getattr(fit.params, name), getattr(p, name), fit.stderr[name]
        assert se is not None and se > 0, f"{name}: no standard error"
        assert abs(est - true) < k * se, f"{name}: {est:.6g} vs {true:.6g} (stderr {se:.3g})"


def assert_shift_modulo_period(fit: JointFit, p: TrajectoryParams) -> None:
    period = 2 * np.pi / p.omega
    err = (fit.params.t_shift - p.t_shift + period / 2) % period - period / 2
    assert abs(err) < 5 * fit.stderr["t_shift"], f"t_shift {fit.params.t_shift} vs {p.t_shift} mod {period}"


@pytest.mark.parametrize("exercise", ["exercise1", "exercise2"])
@pytest.mark.parametrize("form", ["intended", "paper"])
def test_recovers_both_exercises_and_forms(exercise: str, form: str) -> None:
    t = np.arange(0.0, EXERCISE_DURATION_S[exercise], 0.01)
    for i, (joint, p0) in enumerate(PAPER_EXERCISES[exercise].items()):
        p = p0.with_(form=form, t_shift=0.5, Ci=p0.B - 0.3 if joint == "knee" else p0.Ci)
        fit = fit_joint(t, record(p, t, seed=10 + i), joint=joint, form=form)
        assert fit.converged, fit.message
        assert fit.params.form == form
        raw_peak = float(np.max(paper_trajectory(t, p.B, p.C, p.Ci, p.omega, p.t_shift, form=form)))
        held = raw_peak > p.sat_high + 0.02  # the paper form settles at A (1 + Ci), not at B
        assert_close(fit, p, ("B", "C", "omega") + (("sat_high",) if held else ()))
        assert fit.params.sat_low is None and fit.stderr["sat_low"] is None
        if fit.stderr["Ci"] is not None:
            assert_close(fit, p, ("Ci", "t_shift"))
        else:  # no trace of the onset (ankle: B = Ci, the clip hides the amplitude ramp)
            assert joint == "ankle"
            assert_shift_modulo_period(fit, p)
        assert fit.rmse == pytest.approx(np.sqrt(SIGMA**2 + LSB**2 / 12), rel=0.1)
        assert fit.r2 > 0.95


def test_knee_start_value_is_identified_when_the_onset_is_recorded() -> None:
    p = PAPER_EXERCISES["exercise1"]["knee"].with_(Ci=0.3, t_shift=0.5)
    t = np.arange(0.0, 500.0, 0.01)
    fit = fit_joint(t, record(p, t, seed=3))
    assert fit.stderr["Ci"] is not None and fit.stderr["Ci"] < 0.01
    assert_close(fit, p, ("Ci", "B"))


def test_clip_model_is_unbiased_in_amplitude() -> None:
    p = PAPER_EXERCISES["exercise2"]["knee"].with_(C=0.6)  # peak 1.25 rad, held above 1.047
    t = np.arange(0.0, 100.0, 0.01)
    fits = [fit_joint(t, record(p, t, seed=s)) for s in range(6)]
    c = np.array([f.params.C for f in fits])
    se = np.mean([f.stderr["C"] for f in fits])
    assert abs(c.mean() - p.C) < 4 * se / np.sqrt(len(c))
    assert all(f.params.sat_high == pytest.approx(p.sat_high, abs=0.003) for f in fits)


def test_low_hold_is_detected_and_unheld_joint_has_no_levels() -> None:
    t = np.arange(0.0, 120.0, 0.01)
    p = TrajectoryParams(B=0.5, C=0.4, Ci=0.5, omega=2 * np.pi / 8.0, t_shift=1.0, sat_low=0.2)
    fit = fit_joint(t, record(p, t, seed=4))
    assert fit.params.sat_high is None
    assert_close(fit, p, ("sat_low", "C", "omega"))
    free = p.with_(sat_low=None)
    fit2 = fit_joint(t, record(free, t, seed=5))
    assert fit2.params.sat_low is None and fit2.params.sat_high is None
    assert_close(fit2, free, ("B", "C", "omega"))


def test_time_shift_recording_starts_mid_motion() -> None:
    for ex in ("exercise1", "exercise2"):
        p0 = PAPER_EXERCISES[ex]["knee"]
        p = p0.with_(t_shift=0.3 / p0.omega)  # the data start at phase 0.3 rad
        t = np.arange(0.0, EXERCISE_DURATION_S[ex], 0.01)
        fit = fit_joint(t, record(p, t, seed=6))
        assert_close(fit, p, ("t_shift", "omega", "C"))


def test_recording_after_the_ramps_reports_ci_as_not_identifiable() -> None:
    p = PAPER_EXERCISES["exercise2"]["knee"].with_(Ci=0.2, t_shift=60.0 + 0.3)
    t = np.arange(0.0, 80.0, 0.01)
    fit = fit_joint(t, record(p, t, seed=7))
    assert fit.converged
    assert fit.stderr["Ci"] is None
    assert_shift_modulo_period(fit, p)
    assert fit.params.t_shift + t[0] >= 40.0  # reported as starting after the ramps settled
    assert_close(fit, p, ("B", "C", "omega"))


def test_uneven_samples_with_gaps() -> None:
    rng = np.random.default_rng(8)
    t = np.sort(rng.uniform(0.0, 100.0, 6000))
    keep = ~(((t > 30) & (t < 37)) | ((t > 61) & (t < 64)))
    t = t[keep]
    p = PAPER_EXERCISES["exercise2"]["ankle"].with_(t_shift=0.4)
    fit = fit_joint(t, record(p, t, seed=9), joint="ankle")
    assert fit.converged
    assert_close(fit, p, ("B", "C", "omega", "t_shift", "sat_high"))


@pytest.mark.parametrize("period", [4.0, 11.0, 27.0, 60.0])
def test_converges_whatever_the_period(period: float) -> None:
    duration = max(6 * period, 60.0)
    t = np.arange(0.0, duration, 0.02)
    p = TrajectoryParams(B=0.7, C=0.5, Ci=0.4, omega=2 * np.pi / period, t_shift=0.7, sat_high=1.05)
    fit = fit_joint(t, record(p, t, seed=int(period)))
    assert fit.converged, fit.message
    assert_close(fit, p, ("omega", "C", "B", "sat_high"))


def test_jacobian_matches_central_differences() -> None:
    t = np.linspace(0.0, 30.0, 700)
    for form in ("intended", "paper"):
        v = {"B": 0.6, "C": 0.45, "Ci": 0.3, "omega": 1.1, "t_shift": -0.4, "sat_high": 0.95, "sat_low": 0.25}
        m = ClippedModel(t, np.zeros_like(t), form, 0.02, 2.0)
        names = list(v)
        J = m.jacobian(v, names)
        for r, name in enumerate(names):
            h = 1e-6
            up, dn = dict(v), dict(v)
            up[name] += h
            dn[name] -= h
            num = (m.residual(up) - m.residual(dn)) / (2 * h)
            ok = np.abs(num - J[r]) < 1e-5 + 1e-4 * np.abs(num)
            assert ok.mean() > 0.99, f"{form} {name}"  # the few misses sit on the clip's kinks


def test_to_dict_is_json_ready() -> None:
    import json

    p = PAPER_EXERCISES["exercise2"]["knee"]
    t = np.arange(0.0, 60.0, 0.01)
    d = fit_joint(t, record(p, t, seed=11)).to_dict()
    text = json.dumps(d)
    for key in ("B", "C", "Ci", "omega", "t_shift", "sat_low", "sat_high", "stderr", "rmse", "r2",
                "aic", "bic", "residual_acf", "n", "converged", "form"):
        assert key in d, key
    assert json.loads(text)["sat_low"] is None


def test_bad_input_messages() -> None:
    t = np.arange(0.0, 60.0, 0.01)
    q = clipped(t, PAPER_EXERCISES["exercise2"]["knee"])
    bad = q.copy()
    bad[100] = np.nan
    with pytest.raises(InputError, match="NaN/inf"):
        fit_joint(t, bad)
    bad[100] = np.inf
    with pytest.raises(InputError, match="NaN/inf"):
        fit_joint(t, bad)
    t2 = t.copy()
    t2[50] = t2[49]
    with pytest.raises(InputError, match="time does not increase at sample 50"):
        fit_joint(t2, q)
    with pytest.raises(InputError, match=r"joint does not move: peak-to-peak 0 rad"):
        fit_joint(t, np.full_like(t, 0.3))
    noisy_static = record(TrajectoryParams(B=0.1, C=0.0, Ci=0.1, omega=1.0), t, seed=1)
    with pytest.raises(InputError, match="joint does not move"):
        fit_joint(t, noisy_static)
    ts = np.arange(0.0, 30.0, 0.01)
    short = clipped(ts, TrajectoryParams(B=0.5, C=0.4, Ci=0.5, omega=2 * np.pi * 1.4 / 30.0))
    with pytest.raises(NotFittable, match=r"found 1\.[3-5] cycles over 30\.0 s, need at least 2"):
        fit_joint(ts, short)
    with pytest.raises(InputError, match="form"):
        fit_joint(t, q, form="printed")


@pytest.mark.parametrize("exercise", ["exercise1", "exercise2"])
def test_converges_on_a_simulated_human_demonstration(exercise: str) -> None:
    from elltio.capture.demonstration import generate

    t, angles = generate(exercise, seed=21, preroll_s=2.0)
    nominal = PAPER_EXERCISES[exercise]["knee"]
    for joint in ("knee", "ankle"):
        fit = fit_joint(t, angles[joint], joint=joint)
        assert fit.converged, fit.message
        assert abs(fit.params.omega / nominal.omega - 1) < 0.05  # the therapist drifts by +-5 %
        assert fit.r2 > 0.6
        # the tempo drift is measured and taken out: the average cycle keeps its amplitude
        assert fit.drift["applied"] is True and fit.drift["phase_wander_rad"] > 0.15
        assert fit.params.C == pytest.approx(PAPER_EXERCISES[exercise][joint].C, abs=0.08)
        # on the recording's own clock a steady sine cannot follow the drift: above the noise floor
        assert fit.drift["rmse_recording_clock"] > 1.5 * np.sqrt(SIGMA**2 + LSB**2 / 12)
        assert all(v is None or (np.isfinite(v) and v > 0) for v in fit.stderr.values())


def test_clock_not_starting_at_zero_and_rest_before_onset() -> None:
    t = np.arange(1000.0, 1100.0, 0.01)  # the recorder's clock started long before
    p = PAPER_EXERCISES["exercise2"]["knee"].with_(Ci=0.3, t_shift=-1003.0)  # 3 s of rest, then the onset
    fit = fit_joint(t, record(p, t, seed=12))
    assert fit.converged
    assert_close(fit, p, ("B", "C", "Ci", "omega", "t_shift", "sat_high"))


def test_shallow_hold_is_found() -> None:
    # the top is flattened over ~6 % of each cycle only: absorbed by a smaller C unless modelled
    t = np.arange(0.0, 120.0, 0.01)
    p = TrajectoryParams(B=0.5, C=0.4, Ci=0.3, omega=2 * np.pi / 8.0, t_shift=1.0, sat_high=0.89)
    fit = fit_joint(t, record(p, t, seed=3))
    assert fit.params.sat_low is None
    assert_close(fit, p, ("C", "B", "sat_high", "omega"))


def test_faint_onset_of_a_held_ankle_is_found() -> None:
    # B = Ci and the hold hides most of the amplitude ramp: about 50 noise variances of evidence
    p = PAPER_EXERCISES["exercise1"]["ankle"]
    t = np.arange(0.0, 500.0, 0.01)
    for seed in (0, 1, 2):
        fit = fit_joint(t, record(p, t, seed=seed), joint="ankle")
        assert fit.stderr["Ci"] is not None
        assert_close(fit, p, ("t_shift", "omega", "C"))


def _assert_matches_minpack(fit: JointFit, t: np.ndarray, q: np.ndarray) -> None:
    """The fit's estimate and standard errors are those of lmfit's MINPACK leastsq run to
    convergence on every sample from it (estimate within 5 % of a standard error, errors 1 %)."""
    import lmfit

    f = fit.params
    free = [k for k, se in fit.stderr.items() if se is not None]
    model = ClippedModel(t, q, f.form, f.ramp_a, f.ramp_b)
    params = lmfit.Parameters()
    for k in ("B", "C", "Ci", "omega", "t_shift", "sat_high", "sat_low"):
        if getattr(f, k) is not None:
            params.add(k, value=getattr(f, k), vary=k in free)

    def values(pp: lmfit.Parameters) -> dict:
        return {k: (pp[k].value if k in pp else None) for k in ("B", "C", "Ci", "omega", "t_shift", "sat_high", "sat_low")}

    ref = lmfit.minimize(lambda pp: model.residual(values(pp)), params, method="leastsq",
                         Dfun=lambda pp: model.jacobian(values(pp), free), col_deriv=1)
    assert ref.success and ref.errorbars
    for k in free:
        se = ref.params[k].stderr
        assert abs(getattr(f, k) - ref.params[k].value) < 0.05 * se, k
        assert fit.stderr[k] == pytest.approx(se, rel=0.01), k


@pytest.mark.parametrize("joint", ["knee", "ankle"])
def test_final_pass_matches_plain_minpack_at_convergence(joint: str) -> None:
    """The fitted optimum of exercise 2 (held at both ends) is MINPACK's optimum."""
    p = PAPER_EXERCISES["exercise2"][joint]
    t = np.arange(0.0, EXERCISE_DURATION_S["exercise2"], 0.01)
    q = record(p, t, seed=21)
    fit = fit_joint(t, q, joint=joint)
    _assert_matches_minpack(fit, t, q)


@pytest.mark.parametrize(("joint", "seed"), [("ankle", 7), ("knee", 20)])
def test_step_test_optimum_matches_plain_minpack(joint: str, seed: int) -> None:
    """Where a hold's kink keeps the gradient test from passing, the damped Gauss-Newton on
    every sample (step below 1 % of each standard error) still lands on MINPACK's optimum.
    These seeds are ones that take that path (found by scanning seeds 0-29)."""
    p = PAPER_EXERCISES["exercise1"][joint]
    t = np.arange(0.0, 500.0, 0.01)
    q = record(p, t, seed=seed)
    fit = fit_joint(t, q, joint=joint)
    assert "step test passed on every sample" in fit.message
    _assert_matches_minpack(fit, t, q)


def test_lmfit_gives_the_last_word_when_gauss_newton_does_not_converge(monkeypatch: pytest.MonkeyPatch) -> None:
    """The last resort: the full-data Gauss-Newton reports no convergence (forced here), and
    lmfit's least_squares from that point lands on MINPACK's optimum all the same."""
    p = PAPER_EXERCISES["exercise1"]["ankle"]
    t = np.arange(0.0, 500.0, 0.01)
    q = record(p, t, seed=7)
    real = ClippedModel.gauss_newton

    def refusing(self: ClippedModel, v: dict, names: list[str], max_iter: int = 20):
        out, ok = real(self, v, names, max_iter)
        return (v, False) if len(self.t) == len(t) and max_iter == 20 else (out, ok)

    monkeypatch.setattr(ClippedModel, "gauss_newton", refusing)
    fit = fit_joint(t, q, joint="ankle")
    assert "Gauss-Newton" not in fit.message  # lmfit's own words
    assert fit.converged
    _assert_matches_minpack(fit, t, q)


def test_no_rest_before_the_onset_where_the_joint_moves(monkeypatch: pytest.MonkeyPatch) -> None:
    """A fit that holds the model at Ci for many periods while the recording moves is taken
    back to the recording with no onset (ramps over at the first sample, Ci fixed): seen on a
    walking knee fitted with an onset 18.8 s into the walk. A real rest is left alone."""
    import elltio.fitting.fit as fit_module
    from elltio.fitting.lsq import Param, Result
    from elltio.fitting.start import SETTLE_TAU, start_values

    p = PAPER_EXERCISES["exercise2"]["knee"]
    t = np.arange(0.0, 100.0, 0.01)
    moving = record(p.with_(t_shift=60.0), t, seed=4)  # settled from the first sample
    rest = np.where(t < 20.0, moving[0], moving)  # still for 20 s, then the same motion

    def result(ts: float) -> Result:
        return Result({k: Param(v, 0.01) for k, v in {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega,
                                                        "t_shift": ts}.items()}, 5, None)

    assert fit_module._moves_during_rest(t, moving, result(-20.0))
    assert not fit_module._moves_during_rest(t, rest, result(-20.0))
    assert not fit_module._moves_during_rest(t, moving, result(60.0))

    def late_onset(*args, **kwargs):  # a start that puts the onset 20 s in
        s = start_values(*args, **kwargs)
        period = 2 * np.pi / s.omega
        s.t_shift, s.ci_free = s.t_shift - period * np.ceil((s.t_shift + 20.0) / period), True  # same phase
        return s

    monkeypatch.setattr(fit_module, "start_values", late_onset)
    fit = fit_module.fit_at(t, moving, p.omega, joint="knee")
    assert fit.params.t_shift + t[0] >= SETTLE_TAU and fit.stderr["Ci"] is None
    assert fit.r2 > 0.99
