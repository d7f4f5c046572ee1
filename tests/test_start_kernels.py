"""The start values' numba kernels against the code they stand for (clipped_lsq per shift, ClippedModel)."""

from __future__ import annotations

import numpy as np
import pytest

from elltio.fitting.clipmodel import NAMES, ClippedModel
from elltio.fitting.lsq_kernels import clipped_lsq
from elltio.fitting.model import PAPER_EXERCISES, clipped
from elltio.fitting.start import _gauss_newton, _window
from elltio.fitting.start_kernels import candidate_fits, ramp_columns

RNG = np.random.default_rng(12)


def _knee(duration: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, duration, 0.01)
    return t, clipped(t, PAPER_EXERCISES["exercise1"]["knee"]) + RNG.normal(0.0, 0.01, t.size)


def test_candidate_fits_are_the_clipped_fits_of_each_shift() -> None:
    t, q = _knee(90.0)
    te, qe = np.ascontiguousarray(t[::5]), np.ascontiguousarray(q[::5])
    p = PAPER_EXERCISES["exercise1"]["knee"]
    period = 2 * np.pi / p.omega
    shifts = p.t_shift + period * np.arange(-1.0, 3.0)
    seen = np.array([True, True, False, False])
    hi = float(p.sat_high)
    settled = np.array([p.B, p.C, 0.0])  # offset + C sin(omega t): the settled sine at t_shift 0
    betas, sse = candidate_fits(te, qe, p.omega, shifts, seen, True, p.ramp_a, p.ramp_b, True, hi, False, 0.0, 3,
                                settled, 3)
    free0 = settled[0] + settled[1] * np.sin(p.omega * te) < hi
    for k in (0, 1, 3):  # the seen ones and the last; candidate 2 is the last again, not fitted
        X = ramp_columns(te, p.omega, shifts[k], True, p.ramp_a, p.ramp_b, bool(seen[k]))
        beta, _, cost, _, _, _ = clipped_lsq(X, qe, True, hi, False, 0.0, 3, free0.copy(), 3)
        np.testing.assert_allclose(betas[k, : len(beta)], beta, rtol=1e-9, atol=1e-12)
        assert sse[k] == pytest.approx(cost, rel=1e-9)
    assert np.isinf(sse[2]) and np.isnan(betas[2]).all()


@pytest.mark.parametrize("form", ["intended", "paper"])
def test_window_gauss_newton_is_the_models(form: str) -> None:
    t, q = _knee(80.0)
    t, q = t[::3], q[::3]
    p = PAPER_EXERCISES["exercise1"]["knee"]
    v = {"B": p.B + 0.02, "C": p.C * 0.97, "Ci": p.Ci if form == "intended" else 0.0, "omega": p.omega * 1.002,
         "t_shift": p.t_shift + 0.05, "sat_high": p.sat_high, "sat_low": p.sat_low}
    names = ["B", "C", "omega", "t_shift", "sat_high"]
    for max_iter in (1, 3, 30):
        model = ClippedModel(t, q, form, p.ramp_a, p.ramp_b)
        want, ok_want = model.gauss_newton(v, names, max_iter=max_iter)
        got, ok, cost = _gauss_newton(_window(t, q, form, p.ramp_a, p.ramp_b), v, names, max_iter)
        assert ok == ok_want
        assert [got[k] for k in NAMES] == [want[k] for k in NAMES]
        r = model.residual(got)
        assert cost == pytest.approx(float(r @ r), rel=1e-12)
