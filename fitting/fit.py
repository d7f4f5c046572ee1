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
   equations, no Jacobian stored) to MINPACK's gradient test, or to a step below
   1 % of each standard error where a hold's kink keeps the gradient from
   vanishing; lmfit (``least_squares``, analytic Jacobian of
   :mod:`elltio.fitting.clipmodel`) only as the last resort. Standard errors from
   ``inv(J^T J)`` scaled by the reduced chi-square; see
   :func:`elltio.fitting.lsq.least_squares`.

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

import numpy as np

from elltio.fitting.clipmodel import NAMES, ClippedModel
from elltio.fitting.errors import InputError
from elltio.fitting.fundamental import fundamental_omega
from elltio.fitting.holds import drop_empty_holds, recheck_hold
from elltio.fitting.lsq import Result, least_squares, values_of
from elltio.fitting.lsq_kernels import check_stats
from elltio.fitting.compare import warm_up_end_s
from elltio.fitting.cycles import DEFAULT_LSB_RAD, CycleAnalysis
from elltio.fitting.drift import Drift, measure_drift
from elltio.fitting.model import RAMP_A, RAMP_B, Form, TrajectoryParams, clipped
from elltio.fitting.start import SETTLE_TAU, Start, start_values

MIN_MOTION_RAD = 0.03  # peak-to-peak below this (or below 10 noise sigmas) is "does not move"
MIN_CYCLES = 2.0
#: The fit on the phase clock must beat the steady-tempo fit by this many noise variances.
DRIFT_MIN_GAIN = 25.0
#: ... and the cycles it is taken from must repeat at the fitted period to within this fraction.
DRIFT_PERIOD_TOL = 0.15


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
    fundamental: dict[str, Any] = field(default_factory=dict)
    drift: dict[str, Any] = field(default_factory=dict)
    clock: Drift | None = field(default=None, repr=False)  # the phase clock the fit ran on, if not t
    cycles: CycleAnalysis | None = field(default=None, repr=False)  # the cycles at these parameters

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
            "fundamental": dict(self.fundamental),
            "drift": dict(self.drift),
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


def _ci_unidentified(res: Result) -> bool:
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


def fit_joint(
    t: np.ndarray,
    q: np.ndarray,
    *,
    joint: str = "knee",
    form: Form = "intended",
    comfort: tuple[float, float] | None = None,
    omega_hint: float | None = None,
    lsb_rad: float = DEFAULT_LSB_RAD,
) -> JointFit:
    """Fit the hard-clipped paper trajectory to one joint.

    The frequency is the fundamental (:mod:`elltio.fitting.fundamental`). When the
    cycles show a tempo drift (:mod:`elltio.fitting.drift`), the parameters are those
    of the average cycle, fitted on the recording's phase clock, and ``drift`` says so.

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
    omega_hint
        A frequency (rad/s) to start from instead of the spectrum's peak (the rhythm
        another joint of the same recording shows).
    lsb_rad
        The encoder's quantisation step (rad), for the cycle analysis.

    Returns
    -------
    JointFit

    Raises
    ------
    elltio.fitting.errors.InputError
        NaN/inf, time not increasing, a joint that does not move.
    elltio.fitting.errors.NotFittable
        Fewer than two cycles of the fundamental, or a motion that does not repeat.
    """
    if form not in ("intended", "paper"):
        raise InputError(f"form: expected 'intended' or 'paper', got {form!r}")
    t, q = _check(t, q)
    omega, fundamental = fundamental_omega(t, q, RAMP_A, MIN_CYCLES, omega_hint)
    out = fit_at(t, q, omega, joint=joint, form=form, comfort=comfort)
    out.fundamental = fundamental.to_dict()
    p = out.params
    drift, out.cycles = measure_drift(t, q, p.omega, p.sat_low, p.sat_high, lsb_rad, warm_up_end_s(p, lsb_rad))
    if drift is None or not drift.material:
        out.drift = drift.to_dict(False) if drift is not None else {}
        return out
    ratio = drift.period_s * p.omega / (2.0 * np.pi)
    if abs(ratio - 1.0) > DRIFT_PERIOD_TOL:  # cycles cut at another rhythm than the fitted one
        out.drift = {**drift.to_dict(False), "not_applied": (
            f"the cycles' mean period ({drift.period_s:.4g} s) is {ratio:.2f} times the fitted period "
            f"({2.0 * np.pi / p.omega:.4g} s): they are not the fit's cycles, so no phase clock is taken from them")}
        return out
    tw = drift.warp(t)
    warped = fit_at(tw, q, 2.0 * np.pi / drift.period_s, joint=joint, form=form, comfort=comfort)
    s2 = out.rmse**2 * out.n / max(out.n - 7, 1)
    if (out.rmse**2 - warped.rmse**2) * out.n < DRIFT_MIN_GAIN * s2:
        out.drift = drift.to_dict(False)
        return out
    warped.fundamental, warped.clock = out.fundamental, drift
    warped.drift = {**drift.to_dict(True), "rmse_recording_clock": _rmse(t, q, warped.params),
                    "rmse_steady_tempo_fit": out.rmse}
    return warped


def fit_at(t: np.ndarray, q: np.ndarray, omega: float, *, joint: str = "knee", form: Form = "intended",
           comfort: tuple[float, float] | None = None) -> JointFit:
    """The fit from a starting omega: start values, least squares, holds checked again, Ci decided."""
    start = start_values(t, q, omega, form, RAMP_A, RAMP_B, comfort)
    first = Start(**start.__dict__)  # the holds' checks below change ``start``
    model = ClippedModel(t, q, form, RAMP_A, RAMP_B)
    res = least_squares(model, start, form)
    if drop_empty_holds(res, model, start):
        res = least_squares(model, start, form)
    for side in ("sat_high", "sat_low"):
        res = recheck_hold(model, res, start, form, side)
    if start.ci_free and _moves_during_rest(t, q, res):
        res = _without_onset(model, res, [first, start], form, t, q)
    elif start.ci_free and _ci_unidentified(res):
        res = least_squares(model, _ci_fixed(start, values_of(res.params), form, q), form)
    return _package(joint, form, t, q, res, model)


def _ci_fixed(start: Start, values: dict[str, float | None], form: Form, q: np.ndarray,
              settle_at: float | None = None) -> Start:
    """The start at ``values`` with Ci fixed by convention (see the module docstring); with
    ``settle_at`` (the first sample's time), t_shift moved on by whole periods until the ramps
    are over there. A level absent from ``values`` stays the start's."""
    s = Start(**start.__dict__)
    s.ci_free = False
    for k in ("B", "C", "omega", "t_shift", "sat_high", "sat_low"):
        if values.get(k) is not None:
            setattr(s, k, float(values[k]))  # type: ignore[arg-type]
    if settle_at is not None:
        period = 2.0 * np.pi / s.omega
        s.t_shift += period * np.ceil((SETTLE_TAU - settle_at - s.t_shift) / period)
    if form == "paper" and not abs(s.B) < 10.0:  # walked along the B = Ci valley
        s.B = float(np.median(q))
    s.Ci = s.B if form == "intended" else 0.0
    return s


def _without_onset(model: ClippedModel, res: Result, starts: list[Start], form: Form, t: np.ndarray,
                   q: np.ndarray) -> Result:
    """The fit again with no onset in the recording, from the fit and from the start values (the
    lower cost wins): a rest the data contradict is no evidence of where the ramps were."""
    best, best_sse = res, np.inf
    for s in (_ci_fixed(starts[1], values_of(res.params), form, q, float(t[0])),
              _ci_fixed(starts[0], dict(starts[0].__dict__), form, q, float(t[0]))):
        trial = least_squares(model, s, form)
        r = model.residual(values_of(trial.params))
        if float(r @ r) < best_sse:
            best, best_sse = trial, float(r @ r)
    return best


#: A rest before the onset longer than this many periods is checked against the data.
REST_CHECK_PERIODS = 1.0
#: ... which must stay within this fraction of the motion's range (2 C) there.
REST_MAX_MOTION = 0.25


def _moves_during_rest(t: np.ndarray, q: np.ndarray, res: Result) -> bool:
    """Whether the fit puts a rest (the model flat at Ci before its onset) where the joint moves.

    Before ``tau = 0`` the model holds Ci. A fit can place its onset late in a recording
    that moves from the first sample (a shape the sine does not describe well can prefer a
    ramp's slow amplitude); the data there then span far more than the noise. Seen on a
    walking knee: an onset 18.8 s into a walk, a flat model over 18.8 s of strides.
    """
    v = res.params
    omega, ts, C = float(v["omega"].value), float(v["t_shift"].value), abs(float(v["C"].value))
    rest_end = -ts  # model time 0
    if not rest_end - t[0] > REST_CHECK_PERIODS * 2.0 * np.pi / omega:
        return False
    during = q[: int(np.searchsorted(t, rest_end))]
    return bool(during.size > 1 and float(np.ptp(during)) > REST_MAX_MOTION * 2.0 * C)


def _rmse(t: np.ndarray, q: np.ndarray, p: TrajectoryParams) -> float:
    r = clipped(t, p) - q
    return float(np.sqrt(np.mean(r * r)))


def _package(joint, form, t, q, res, model: ClippedModel) -> JointFit:
    p = res.params
    v = values_of(p)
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
