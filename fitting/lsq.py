"""The final least-squares passes of the joint fit: Gauss-Newton, then lmfit for the last word."""

from __future__ import annotations

from dataclasses import dataclass

import lmfit
import numpy as np

from elltio.fitting.clipmodel import NAMES, ClippedModel
from elltio.fitting.model import Form
from elltio.fitting.start import Start

GN_DECIMATED_LEN = 8000  # samples of the coarse Gauss-Newton stage (skipped when n < 2x this)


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


def _converged(params: lmfit.Parameters, names: list[str], v: dict[str, float | None],
               H: np.ndarray, s2: float) -> Result:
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
    return Result({k: out[k] for k in params}, len(names), cov if cov is not None and np.all(np.isfinite(cov)) else None)


def params_of(s: Start, form: Form) -> lmfit.Parameters:
    p = lmfit.Parameters()
    p.add("B", value=s.B)
    p.add("C", value=s.C)
    p.add("Ci", value=s.Ci, vary=s.ci_free)
    p.add("omega", value=s.omega)
    p.add("t_shift", value=s.t_shift)
    if s.sat_high is not None:
        p.add("sat_high", value=s.sat_high)
    if s.sat_low is not None:
        p.add("sat_low", value=s.sat_low)
    return p


def values_of(p: lmfit.Parameters) -> dict[str, float | None]:
    return {k: (p[k].value if k in p else None) for k in NAMES}


def least_squares(model: ClippedModel, s: Start, form: Form) -> lmfit.minimizer.MinimizerResult:
    """Gauss-Newton on a decimated copy, then on all samples, then lmfit for the last word.

    When the Gauss-Newton optimum already passes the gradient test lmfit would apply
    (below), lmfit would stop after its first evaluation and report the covariance of
    that point: it is computed here from the same normal equations instead
    (:func:`_converged`), and lmfit runs only when the test fails.

    The final pass is lmfit's ``least_squares`` (scipy's trust-region
    reflective solver, the analytic Jacobian of :mod:`elltio.fitting.kernels`) on every
    sample (LSMR trust-region steps), from the Gauss-Newton optimum. lmfit varies each parameter in units
    of its (uncorrelated) standard error about that optimum,
    ``p = p0 + se0 x``, ``se0 = sqrt(s^2 / (J^T J)_jj)``: every Jacobian column
    then has the norm of the noise, so the solver's gradient test
    ``max_j |J_j^T r| < gtol`` with ``gtol = 0.01 s_n s`` (``s_n^2 = SSE / n``,
    ``s^2 = SSE / (n - k)``) is MINPACK's scale-free one,
    ``|J_j^T r| / (|J_j| |r|) < 0.01 / sqrt(n)``: a remaining step of about 1 %
    of a standard error. At the optimum it stops after one evaluation
    (:meth:`ClippedModel.polish` has checked the same test on the fused normal
    equations and taken the Gauss-Newton steps still needed); if not (a hold's
    kink can keep the gradient from vanishing) it iterates on, until a step is
    below ``xtol (xtol + |x|)`` with ``xtol = 0.1``: 1-2 % of a standard error in
    these units (or by its cost test). Its covariance
    ``inv(J^T J)``, scaled by the reduced chi-square, gives the standard errors;
    values, errors and covariance are mapped back to the parameters' units
    (``x -> p0 + se0 x``, ``stderr -> se0 stderr``; correlations are unchanged).
    """
    params = params_of(s, form)
    names = [k for k in params if params[k].vary]
    v = values_of(params)
    n = len(model.t)
    stride = n // GN_DECIMATED_LEN
    if stride >= 2:
        coarse = ClippedModel(model.t[::stride], model.q[::stride], form, model.a, model.b)
        v, _ = coarse.gauss_newton(v, names)
        model.nfev += coarse.nfev
    if stride < 2:  # no coarse stage: Gauss-Newton from the start on all samples
        v, _ = model.gauss_newton(v, names, max_iter=6)
    v = model.polish(v, names, 0.01 / np.sqrt(n), max_iter=6)
    sse, H, g = model.normal_equations(v)
    s2 = sse / max(n - len(names), 1)
    idx = [NAMES.index(k) for k in names]
    if np.all(np.abs(g[idx]) <= 0.01 / np.sqrt(n) * np.sqrt(np.diag(H)[idx] * sse)):
        return _converged(params, names, v, H[np.ix_(idx, idx)], s2)  # lmfit would stop at once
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
