"""The final least-squares passes of the joint fit: Gauss-Newton on the fused normal equations, lmfit as the last resort."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from elltio.fitting.clipmodel import NAMES, ClippedModel
from elltio.fitting.model import Form
from elltio.fitting.start import Start

if TYPE_CHECKING:  # lmfit is imported only when it runs (it costs about a second at start-up)
    import lmfit

GN_DECIMATED_LEN = 8000  # samples of the coarse Gauss-Newton stage (skipped when n < 2x this)
#: The message of an optimum found by the full-data Gauss-Newton's step test.
STEP_TEST = "Gauss-Newton optimum: the step test passed on every sample (lmfit not needed)"


@dataclass
class Param:
    """One parameter of a converged fit (what the callers read of an lmfit parameter)."""

    value: float
    stderr: float | None
    vary: bool = True
    init_value: float | None = None


@dataclass
class Result:
    """A converged fit, read as an lmfit ``MinimizerResult`` is: params, nvarys, success, errorbars."""

    params: dict[str, Param]
    nvarys: int
    covar: np.ndarray | None
    success: bool = True
    message: str = "Gauss-Newton optimum: the gradient test passed (lmfit not needed)"

    @property
    def errorbars(self) -> bool:
        """True when every varied parameter has a finite standard error."""
        return all(p.stderr is not None for p in self.params.values() if p.vary)


def _converged(params: Mapping[str, Param], names: list[str], v: dict[str, float | None],
               H: np.ndarray, s2: float, message: str | None = None) -> Result:
    """The result at a Gauss-Newton optimum: covariance ``inv(J^T J)`` scaled by the reduced chi-square."""
    try:
        cov = np.linalg.inv(H) * s2
        se = np.sqrt(np.diag(cov))
    except np.linalg.LinAlgError:
        cov, se = None, np.full(len(names), np.nan)
    out = {k: Param(float(params[k].value), None, False) for k in params if not params[k].vary}
    for k, name in enumerate(names):
        ok = bool(np.isfinite(se[k]) and se[k] > 0)
        out[name] = Param(float(v[name]), float(se[k]) if ok else None, True, float(v[name]))  # type: ignore[arg-type]
    cov = cov if cov is not None and np.all(np.isfinite(cov)) else None
    if message is None:
        return Result({k: out[k] for k in params}, len(names), cov)
    return Result({k: out[k] for k in params}, len(names), cov, message=message)


def params_of(s: Start, form: Form) -> dict[str, Param]:
    """The start as parameters (name -> :class:`Param`), Ci fixed unless the start frees it."""
    p = {"B": Param(s.B, None), "C": Param(s.C, None), "Ci": Param(s.Ci, None, s.ci_free),
         "omega": Param(s.omega, None), "t_shift": Param(s.t_shift, None)}
    for side in ("sat_high", "sat_low"):
        if getattr(s, side) is not None:
            p[side] = Param(float(getattr(s, side)), None)
    for par in p.values():
        par.init_value = par.value
    return p


def _lmfit_parameters(p: dict[str, Param]) -> lmfit.Parameters:
    import lmfit

    out = lmfit.Parameters()
    for name, par in p.items():
        out.add(name, value=par.value, vary=par.vary)
    return out


def values_of(p: Mapping[str, Any]) -> dict[str, float | None]:
    """name -> value of every name in :data:`NAMES` (None for an absent level); lmfit's or ours."""
    return {k: (p[k].value if k in p else None) for k in NAMES}


def least_squares(model: ClippedModel, s: Start, form: Form) -> Result | lmfit.minimizer.MinimizerResult:
    """Gauss-Newton on a decimated copy, then on all samples; lmfit only as the last resort.

    1. Damped Gauss-Newton on every ``n // 8000``-th sample brings the start near the
       optimum cheaply; :meth:`ClippedModel.polish` then takes the Gauss-Newton
       steps still needed on every sample until MINPACK's scale-free gradient test
       would pass: every Jacobian column's cosine with the residual,
       ``|J_j^T r| / (|J_j| |r|)``, at most ``0.01 / sqrt(n)`` (a remaining step of
       about 1 % of a standard error). lmfit would stop there after one evaluation and
       report the covariance of that point; it is computed here from the same fused
       normal equations (:func:`_converged`).
    2. A hold's kink can keep the gradient from vanishing (the cost is only piecewise
       smooth). Damped Gauss-Newton then goes on, on every sample, until its step is
       below 1 % of every parameter's (uncorrelated) standard error, or below 10 %
       while lowering the cost by less than 1e-3 noise variances: the test lmfit's
       ``least_squares`` with ``xtol = 0.1`` in standard-error units stopped at,
       which this stage replaces (it made 10 % of the fits cost 30 ms each).
       ``tests/test_fit.py`` checks both kinds of optimum against MINPACK's
       ``leastsq`` run to convergence: estimates within 5 % of a standard error,
       standard errors within 1 %.
    3. Only when that does not converge does lmfit (``least_squares``, scipy's
       trust-region reflective solver with the analytic Jacobian, LSMR steps) give the
       last word, from that point, in standard-error units (:func:`_lmfit_pass`).

    Standard errors are those of ``inv(J^T J)`` scaled by the reduced chi-square.
    """
    params = params_of(s, form)
    names = [k for k in params if params[k].vary]
    v = values_of(params)
    n = len(model.t)
    stride = n // GN_DECIMATED_LEN
    if stride >= 2:
        coarse = model.decimated(stride)
        before = coarse.nfev
        v, _ = coarse.gauss_newton(v, names)
        model.nfev += coarse.nfev - before
    if stride < 2:  # no coarse stage: Gauss-Newton from the start on all samples
        v, _ = model.gauss_newton(v, names, max_iter=6)
    gtol = 0.01 / np.sqrt(n)
    v = model.polish(v, names, gtol, max_iter=6)
    sse, H, g = model.normal_equations(v)
    idx = [NAMES.index(k) for k in names]
    if _gradient_test(sse, H, g, idx, gtol):
        return _converged(params, names, v, H[np.ix_(idx, idx)], sse / max(n - len(names), 1))
    # A hold's kink can keep the gradient from vanishing: damped Gauss-Newton on every
    # sample until the step is below 1 % of each standard error (what lmfit's xtol = 0.1
    # in standard-error units below asks), lmfit only if that does not converge.
    v_gn, ok = model.gauss_newton(v, names, max_iter=20)
    if ok:
        sse, H, g = model.normal_equations(v_gn)
        return _converged(params, names, v_gn, H[np.ix_(idx, idx)], sse / max(n - len(names), 1), STEP_TEST)
    return _lmfit_pass(model, params, names, v, sse, H)


def _gradient_test(sse: float, H: np.ndarray, g: np.ndarray, idx: list[int], gtol: float) -> bool:
    """MINPACK's scale-free test: every column's cosine with the residual at most ``gtol``."""
    return bool(np.all(np.abs(g[idx]) <= gtol * np.sqrt(np.diag(H)[idx] * sse)))


def _lmfit_pass(model: ClippedModel, start: dict[str, Param], names: list[str],
                v: dict[str, float | None], sse: float, H: np.ndarray) -> lmfit.minimizer.MinimizerResult:
    """lmfit's ``least_squares`` on every sample from ``v``, in standard-error units.

    Each parameter varies in units of its (uncorrelated) standard error about ``v``,
    ``p = p0 + se0 x``, ``se0 = sqrt(s^2 / (J^T J)_jj)``: every Jacobian column then
    has the norm of the noise, so the solver's gradient test ``max_j |J_j^T r| < gtol``
    with ``gtol = 0.01 s_n s`` (``s_n^2 = SSE / n``, ``s^2 = SSE / (n - k)``) is
    MINPACK's scale-free one, and ``xtol = 0.1`` stops at a step of 1-2 % of a standard
    error. Values, errors and covariance are mapped back to the parameters' units
    (``x -> p0 + se0 x``, ``stderr -> se0 stderr``; correlations are unchanged).
    """
    n = len(model.t)
    s2 = sse / max(n - len(names), 1)
    idx = [NAMES.index(k) for k in names]
    params = _lmfit_parameters(start)
    se0 = np.sqrt(s2 / np.maximum(np.diag(H)[idx], 1e-300))
    p0 = np.array([float(v[k]) for k in names])  # type: ignore[arg-type]
    for name in names:
        params[name].value = 0.0

    def physical(p: lmfit.Parameters) -> dict[str, float | None]:
        out = values_of(p)
        for k, name in enumerate(names):
            out[name] = float(p0[k] + se0[k] * p[name].value)
        return out

    def resid(p: lmfit.Parameters) -> np.ndarray:
        return model.residual(physical(p))

    def jac(p: lmfit.Parameters, **_: object) -> np.ndarray:
        return model.jacobian(physical(p), names, se0, rows_last=True)

    import lmfit

    res = lmfit.minimize(resid, params, method="least_squares", jac=jac,
                         gtol=0.01 * np.sqrt(sse / n) * np.sqrt(s2), xtol=0.1, tr_solver="lsmr")
    for k, name in enumerate(names):
        par = res.params[name]
        par.value = float(p0[k] + se0[k] * par.value)
        par.init_value = float(p0[k])
        if par.stderr is not None:
            par.stderr = float(se0[k] * par.stderr)
    if res.covar is not None:
        res.covar = res.covar * np.outer(se0, se0)
    return res
