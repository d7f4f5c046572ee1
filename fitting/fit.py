"""Fit the paper's hard-clipped trajectory to one joint's recording.

Stages (each at most a few milliseconds on 50 000 samples; the passes over the
samples are numba kernels, :mod:`elltio.fitting.kernels` and :mod:`elltio.fitting.lsq_kernels`):

1. checks (:class:`elltio.fitting.errors.InputError` for NaN/inf, time not increasing,
   a joint that does not move, fewer than two cycles);
2. spectral start (Hann-windowed FFT with parabolic interpolation, or
   Lomb-Scargle for uneven samples) and a 1-D omega search by variable
   projection (:mod:`elltio.fitting.spectral`);
3. start values at that omega (:mod:`elltio.fitting.start`): holds detected on the
   settled part (clip-aware linear fits), a Gauss-Newton of the settled clipped
   sine, then the onset: t_shift is known from the phase only modulo the period,
   the ramps pick the multiple (or show that the recording holds no onset);
4. Gauss-Newton on a decimated copy and on all samples (fused normal
   equations, no Jacobian stored), then lmfit (``least_squares``, analytic
   Jacobian of :mod:`elltio.fitting.clipmodel`) on every sample of the clipped model,
   from the Gauss-Newton optimum: the final estimate and the standard errors
   (covariance scaled by the reduced chi-square); see :func:`_least_squares`.

Identifiability. Once the ramps have settled (exp(-0.02 tau^2) ~ 0 after about
20 s, exp(-2 tau^3) after about 2 s) Ci and the multiple of the period in t_shift
show only through the onset. When the recording holds no trace of it, Ci is
reported with ``stderr["Ci"] = None`` and fixed by convention: intended form
Ci = B (a trajectory that starts at its mid-range), paper form Ci = 0 (the
settled offset A (1 + Ci) is then B); t_shift is the smallest value for which the
ramps are over at the first sample. The paper form is also degenerate along
B = Ci (A = 0), where Ci is fixed the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import lmfit
import numpy as np

from elltio.fitting.clipmodel import NAMES, ClippedModel
from elltio.fitting.errors import InputError
from elltio.fitting.lsq_kernels import check_stats, flattened_tstat
from elltio.fitting.model import RAMP_A, RAMP_B, Form, TrajectoryParams
from elltio.fitting.spectral import refine_omega, spectral_omega
from elltio.fitting.start import Start, start_values

MIN_MOTION_RAD = 0.03  # peak-to-peak below this (or below 10 noise sigmas) is "does not move"
MIN_CYCLES = 2.0
RAMPS_OVER_TAU = 15.0  # s of model time: the offset ramp below 1 % (exp(-0.02 tau^2)), the amplitude ramp long over
HOLD_MIN_FRACTION = 0.01  # a hold found late must hold this fraction of the settled samples
GN_DECIMATED_LEN = 8000  # samples of the coarse Gauss-Newton stage (skipped when n < 2x this)


@dataclass
class JointFit:
    """One joint's fitted trajectory and the fit's quality."""

    joint: str
    params: TrajectoryParams
    stderr: dict[str, float | None]
    rmse: float
    r2: float
    aic: float
    bic: float
    residual_acf: dict[str, float]
    n: int
    nfev: int
    converged: bool
    message: str
    residuals: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (radians, rad/s, seconds)."""
        p = self.params
        return {
            "B": p.B,
            "C": p.C,
            "Ci": p.Ci,
            "omega": p.omega,
            "t_shift": p.t_shift,
            "sat_low": p.sat_low,
            "sat_high": p.sat_high,
            "stderr": dict(self.stderr),
            "rmse": self.rmse,
            "r2": self.r2,
            "aic": self.aic,
            "bic": self.bic,
            "residual_acf": dict(self.residual_acf),
            "n": self.n,
            "converged": self.converged,
            "form": p.form,
        }


def _check(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.ascontiguousarray(t, dtype=float)
    q = np.ascontiguousarray(q, dtype=float)
    if t.ndim != 1 or q.shape != t.shape:
        raise InputError(f"t and q must be 1-D and of equal length, got shapes {t.shape} and {q.shape}")
    if len(t) < 16:
        raise InputError(f"too few samples: {len(t)}, need at least 16")
    nbt, fbt, nbq, fbq, fni, qmin, qmax, d2 = check_stats(t, q)  # one pass (numba)
    for name, nbad, first in (("t", nbt, fbt), ("q", nbq, fbq)):
        if nbad:
            raise InputError(f"{name} has {int(nbad)} NaN/inf value(s), first at sample {int(first)}")
    if fni >= 0:
        raise InputError(
            f"time does not increase at sample {fni}: t = {t[fni - 1]:.6g} s then {t[fni]:.6g} s"
        )
    ptp = float(qmax - qmin)
    sigma = float(np.sqrt(d2 / (len(q) - 2) / 6.0))
    if ptp < max(MIN_MOTION_RAD, 10.0 * sigma):
        raise InputError(f"joint does not move: peak-to-peak {ptp:.4g} rad")
    return t, q


def _params(s: Start, form: Form) -> lmfit.Parameters:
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


def _values(p: lmfit.Parameters) -> dict[str, float | None]:
    return {k: (p[k].value if k in p else None) for k in NAMES}


def _least_squares(model: ClippedModel, s: Start, form: Form) -> lmfit.minimizer.MinimizerResult:
    """Gauss-Newton on a decimated copy, then on all samples, then lmfit for the last word.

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
    params = _params(s, form)
    names = [k for k in params if params[k].vary]
    v = _values(params)
    n = len(model.t)
    stride = n // GN_DECIMATED_LEN
    if stride >= 2:
        coarse = ClippedModel(model.t[::stride], model.q[::stride], form, model.a, model.b)
        v, _ = coarse.gauss_newton(v, names)
        model.nfev += coarse.nfev
    v, _ = model.gauss_newton(v, names, max_iter=6)
    v = model.polish(v, names, 0.01 / np.sqrt(n))
    sse, H, _ = model.normal_equations(v)
    s2 = sse / max(n - len(names), 1)
    idx = [NAMES.index(k) for k in names]
    se0 = np.sqrt(s2 / np.maximum(np.diag(H)[idx], 1e-300))
    p0 = np.array([float(v[k]) for k in names])  # type: ignore[arg-type]
    for name in names:
        params[name].value = 0.0

    def physical(p: lmfit.Parameters) -> dict[str, float | None]:
        out = _values(p)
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


def _ci_unidentified(res: lmfit.minimizer.MinimizerResult) -> bool:
    """The fit walked off along Ci: no error bars, or B or Ci beyond a turn (2 pi rad).

    The paper form is degenerate along B = Ci (A = 0: the offset term A (1 + Ci - e1)
    vanishes for any Ci), where the fit can walk off. A merely weak Ci (a start
    hidden by a hold: any Ci beyond the level gives the same data) is kept, with
    its large standard error reported as it is.
    """
    if not res.errorbars or res.params["Ci"].stderr is None:
        return True
    return not (abs(res.params["Ci"].value) < 2 * np.pi and abs(res.params["B"].value) < 2 * np.pi)


def _acf(r: np.ndarray, t: np.ndarray, omega: float) -> dict[str, float]:
    r = r - r.mean()
    den = float(r @ r) or 1.0
    dt = float(t[-1] - t[0]) / (len(t) - 1)
    k10 = int(max(1, round(0.1 * 2.0 * np.pi / omega / dt)))
    k10 = min(k10, len(r) - 1)
    return {
        "lag1": float(r[:-1] @ r[1:]) / den,
        "lag_at_10pct_period": float(r[:-k10] @ r[k10:]) / den,
    }


def _drop_empty_holds(res: lmfit.minimizer.MinimizerResult, model: ClippedModel, s: Start) -> bool:
    """Remove a fitted hold that holds no sample; True when the start was changed."""
    changed = False
    v = _values(res.params)
    model.residual(v)
    held_hi, held_lo = model.held_hi, model.held_lo
    if s.sat_high is not None and int(np.sum(held_hi)) < 1:
        s.sat_high, changed = None, True
    if s.sat_low is not None and int(np.sum(held_lo)) < 1:
        s.sat_low, changed = None, True
    if changed:
        for k in ("B", "C", "Ci", "omega", "t_shift"):
            setattr(s, k, float(res.params[k].value))
    return changed


def _flattened(model: ClippedModel, r: np.ndarray, ts: float, high: bool, s2: float) -> bool:
    """Screen for a shallow hold: near the model's extreme, do the residuals fall with the model?

    Residuals (model - data) regressed on the model's depth into its top
    (bottom) 5 %, on the periodic part (model time past :data:`RAMPS_OVER_TAU`):
    a flattened extreme leaves the data ever further inside the model towards
    the extreme (t-statistic beyond 5); a pure sine leaves none. One numba pass
    (:func:`elltio.fitting.lsq_kernels.flattened_tstat`).
    """
    tstat, _ = flattened_tstat(model.model, r, model.t, ts, RAMPS_OVER_TAU, high)
    return tstat / np.sqrt(s2) > 5.0  # r = model - data grows towards the extreme


def _recheck_hold(model: ClippedModel, res, s: Start, form: Form, side: str):
    """Look again for a shallow hold the start missed (a top flattened by a few percent).

    A shallow hold is absorbed by a smaller amplitude, so no residual mean
    betrays it. A trial level is put just inside the fitted extreme and fitted
    by Gauss-Newton on a decimated copy; only when that lowers the cost by more
    than one parameter's worth (``max(25, 3 ln n)`` noise variances, scaled to
    the full data) is the full fit redone with the hold, and kept if it wins there
    too and holds at least :data:`HOLD_MIN_FRACTION` of the samples after the ramps
    (a level that only clips the onset, e.g. a rest at a limit, is not a hold).
    """
    if getattr(s, side) is not None:
        return res
    v0 = _values(res.params)
    r = model.residual(v0)
    sse, n = float(r @ r), len(r)
    s2 = sse / max(n - res.nvarys, 1)
    thr = max(25.0, 3.0 * np.log(n))
    high = side == "sat_high"
    if not _flattened(model, r, float(v0["t_shift"]), high, s2):
        return res
    v = dict(v0)
    v[side] = float(model.model.max() - 2 * np.sqrt(s2)) if high else float(model.model.min() + 2 * np.sqrt(s2))
    base_names = [k for k in res.params if res.params[k].vary]
    stride = max(1, n // GN_DECIMATED_LEN)
    coarse = ClippedModel(model.t[::stride], model.q[::stride], form, model.a, model.b)
    v_base, _ = coarse.gauss_newton(v0, base_names)  # both sides at their optimum on the copy
    rc0 = coarse.residual(v_base)
    v, _ = coarse.gauss_newton(v, base_names + [side])
    rc = coarse.residual(v)
    held = coarse.held_hi if high else coarse.held_lo
    if held is None or int(held.sum()) < 3 or (float(rc0 @ rc0) - float(rc @ rc)) * stride / s2 < thr:
        model.residual(v0)
        return res
    trial = Start(**{**s.__dict__})
    for k in ("B", "C", "Ci", "omega", "t_shift", side):
        setattr(trial, k, float(v[k]))
    res2 = _least_squares(model, trial, form)
    v2 = _values(res2.params)
    r2 = model.residual(v2)
    held = model.held_hi if high else model.held_lo
    if held is not None:  # a hold belongs to the periodic motion: count it after the ramps only
        settled = model.t + float(v2["t_shift"]) > RAMPS_OVER_TAU
        if int(settled.sum()) < 10:
            settled = np.ones(n, dtype=bool)
        held = held & settled
        enough = int(held.sum()) >= max(3, int(HOLD_MIN_FRACTION * int(settled.sum())))
    if held is not None and enough and (sse - float(r2 @ r2)) / s2 > thr:
        setattr(s, side, float(res2.params[side].value))
        return res2
    model.residual(v0)
    return res


def fit_joint(
    t: np.ndarray,
    q: np.ndarray,
    *,
    joint: str = "knee",
    form: Form = "intended",
    comfort: tuple[float, float] | None = None,
) -> JointFit:
    """Fit the hard-clipped paper trajectory to one joint.

    Parameters
    ----------
    t
        Times (s), strictly increasing; may be uneven or have gaps.
    q
        Joint angle (rad).
    joint
        Joint name (reported back).
    form
        ``"intended"`` (default) or ``"paper"`` (the bracket as printed).
    comfort
        Optional comfort range (rad): starting values for the hold levels only.

    Returns
    -------
    JointFit

    Raises
    ------
    elltio.fitting.errors.InputError
        NaN/inf, time not increasing, a joint that does not move, fewer than two cycles.
    """
    if form not in ("intended", "paper"):
        raise InputError(f"form: expected 'intended' or 'paper', got {form!r}")
    t, q = _check(t, q)
    omega = refine_omega(t, q, spectral_omega(t, q), RAMP_A)
    duration = float(t[-1] - t[0])
    cycles = omega * duration / (2.0 * np.pi)
    if cycles < MIN_CYCLES:
        raise InputError(f"found {cycles:.1f} cycles over {duration:.1f} s, need at least 2")
    start = start_values(t, q, omega, form, RAMP_A, RAMP_B, comfort)
    model = ClippedModel(t, q, form, RAMP_A, RAMP_B)
    res = _least_squares(model, start, form)
    if _drop_empty_holds(res, model, start):
        res = _least_squares(model, start, form)
    for side in ("sat_high", "sat_low"):
        res = _recheck_hold(model, res, start, form, side)
    if start.ci_free and _ci_unidentified(res):
        start.ci_free = False  # fixed by convention (see the module docstring)
        for k in ("B", "C", "omega", "t_shift", "sat_high", "sat_low"):
            if k in res.params:
                setattr(start, k, float(res.params[k].value))
        if form == "paper" and not abs(start.B) < 10.0:  # walked along the B = Ci valley
            start.B = float(np.median(q))
        start.Ci = start.B if form == "intended" else 0.0
        res = _least_squares(model, start, form)
    return _package(joint, form, t, q, res, model)


def _package(joint, form, t, q, res, model: ClippedModel) -> JointFit:
    p = res.params
    v = _values(p)
    r = model.residual(v)
    n = len(q)
    sse = float(r @ r)
    sst = float(np.sum((q - q.mean()) ** 2))
    k = int(res.nvarys)
    stderr = {name: (None if name not in p or not p[name].vary else _finite(p[name].stderr)) for name in NAMES}
    params = TrajectoryParams(
        B=float(v["B"]), C=float(v["C"]), Ci=float(v["Ci"]), omega=float(v["omega"]),
        t_shift=float(v["t_shift"]), sat_low=v["sat_low"], sat_high=v["sat_high"], form=form,
    )
    ok = bool(res.success) and all(np.isfinite([params.B, params.C, params.omega, params.t_shift]))
    ok = ok and params.omega > 0 and params.C > 0
    return JointFit(
        joint=joint, params=params, stderr=stderr, rmse=float(np.sqrt(sse / n)),
        r2=1.0 - sse / sst if sst > 0 else float("nan"),
        aic=float(n * np.log(sse / n) + 2 * k), bic=float(n * np.log(sse / n) + k * np.log(n)),
        residual_acf=_acf(r, t, params.omega), n=n, nfev=int(model.nfev), converged=ok,
        message=str(res.message), residuals=r,
    )


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None
