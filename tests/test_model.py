"""The trajectory model: both readings, derivatives, saturation."""

import numpy as np
import pytest

from elltio.fitting.model import (
    PAPER_EXERCISES,
    TrajectoryParams,
    clipped,
    evaluate,
    paper_trajectory,
    smooth_saturation,
    trajectory_derivatives,
)

P = TrajectoryParams(B=0.8, C=0.6, Ci=0.3, omega=2 * np.pi / 44.0)


def test_intended_form_starts_at_ci_and_settles_at_b():
    t = np.array([0.0, 400.0])
    q = paper_trajectory(t, P.B, 0.0, P.Ci, P.omega)  # C = 0: offset part only
    assert q[0] == pytest.approx(P.Ci)
    assert q[1] == pytest.approx(P.B)


def test_printed_form_defeats_a_equals_b_minus_ci():
    """As printed, q(0) = (B - Ci) Ci and q(inf) = A (1 + Ci): neither Ci nor B."""
    t = np.array([0.0, 400.0])
    q = paper_trajectory(t, P.B, 0.0, P.Ci, P.omega, form="paper")
    A = P.B - P.Ci
    assert q[0] == pytest.approx(A * P.Ci)
    assert q[1] == pytest.approx(A * (1 + P.Ci))
    assert abs(q[1] - P.B) > 0.05


def test_readings_coincide_when_ci_is_zero():
    t = np.linspace(0, 100, 1001)
    p = PAPER_EXERCISES["exercise1"]["knee"]
    a = paper_trajectory(t, p.B, p.C, p.Ci, p.omega)
    b = paper_trajectory(t, p.B, p.C, p.Ci, p.omega, form="paper")
    np.testing.assert_allclose(a, b)


@pytest.mark.parametrize("form", ["intended", "paper"])
@pytest.mark.parametrize("t_shift", [0.0, 3.7, -2.0])
def test_analytic_derivatives_match_central_differences(form, t_shift):
    p = P.with_(form=form, t_shift=t_shift)
    t = np.linspace(0.05, 60, 3000)
    t = t[np.abs(t + t_shift) > 1e-3]  # the onset is a C1 point (acceleration jumps there)
    h = 1e-5
    q, qd, qdd = trajectory_derivatives(t, p)
    qp, qdp, _ = trajectory_derivatives(t + h, p)
    qm, qdm, _ = trajectory_derivatives(t - h, p)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, atol=1e-7)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, atol=1e-6)
    np.testing.assert_allclose(q, paper_trajectory(t, p.B, p.C, p.Ci, p.omega, t_shift, form=form))


def test_smooth_saturation_derivatives_and_bounds():
    q = np.linspace(-1.0, 2.0, 20001)
    lo, hi, w = 0.0, np.radians(60), 0.02
    s, d1, d2 = smooth_saturation(q, lo, hi, w)
    h = 1e-6
    sp, d1p, _ = smooth_saturation(q + h, lo, hi, w)
    sm, d1m, _ = smooth_saturation(q - h, lo, hi, w)
    np.testing.assert_allclose((sp - sm) / (2 * h), d1, atol=1e-6)
    np.testing.assert_allclose((d1p - d1m) / (2 * h), d2, atol=1e-4)
    assert np.all(s <= hi) and np.all(s >= lo)
    inside = (q > lo + 3 * w) & (q < hi - 3 * w)
    assert np.max(np.abs(s[inside] - q[inside])) < 0.05 * w
    assert np.all(np.abs(s - np.clip(q, lo, hi)) <= w * np.log(2) + 1e-12)


def test_evaluate_chain_rule_with_saturation():
    p = PAPER_EXERCISES["exercise2"]["knee"].with_(sat_low=0.0)
    t = np.linspace(1.0, 40, 8000)
    h = 1e-5
    q, qd, qdd = evaluate(t, p)
    qp, qdp, _ = evaluate(t + h, p)
    qm, qdm, _ = evaluate(t - h, p)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, atol=1e-6)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, atol=1e-4)
    assert q.max() <= p.sat_high and q.min() >= p.sat_low


def test_hard_clip_holds_exercise1_knee_about_16_s_per_cycle():
    p = PAPER_EXERCISES["exercise1"]["knee"]
    t = np.arange(100.0, 100.0 + 44.0 * 5, 0.01)
    q = clipped(t, p)
    held = np.mean(q >= p.sat_high - 1e-12) * 44.0
    assert 15.0 < held < 17.0  # the exercise's "extend the leg and hold it for 15 seconds"


def test_bad_form_and_width_are_refused():
    with pytest.raises(ValueError, match="form"):
        paper_trajectory(np.zeros(2), 1, 1, 0, 1, form="printed")
    with pytest.raises(ValueError, match="width"):
        smooth_saturation(np.zeros(2), 0, 1, width=0)
