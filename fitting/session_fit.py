"""Fit every joint of one recorded session: trajectory, cycles, CPM terms, model comparison.

The samples before the end of the session's calibration window (the leg held
still at the reference pose, written by the capture stage in
``session.json``) are left out, and the fit's time origin is that end:
``t_shift`` is then relative to ``time_origin_s`` (reported).

Without an explicit joint list, a joint that does not move (the hip, often) is
reported as static with its mean and standard deviation, not as an error. A
joint that is asked for must move: otherwise an :class:`~elltio.fitting.errors.InputError`
names the file, the column and what was expected.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.capture.body import Body, session_body, volunteer
from elltio.capture.config import comfort_limits
from elltio.capture.session import JOINTS, Recording
from elltio.fitting.compare import Comparison, compare_models, fitted_cycles, warm_up_end_s
from elltio.fitting.cpm import cpm_summary
from elltio.fitting.cycles import DEFAULT_LSB_RAD, CycleAnalysis, settle
from elltio.fitting.errors import FittingError, InputError, NotFittable
from elltio.fitting.fit import JointFit, fit_joint
from elltio.fitting.front_kernels import smoothed_ptp
from elltio.fitting.model import Form
from elltio.fitting.rows import flat_rows  # noqa: F401  (the tabular form, here for callers)
from elltio.fitting.verdict import Verdict, judge

#: A joint whose smoothed peak-to-peak stays below this many quantisation steps does not move.
STATIC_LSB_STEPS = 4
#: Below this R^2 the fitted sine explains nothing: the joint has no periodic motion.
MIN_PERIODIC_R2 = 0.3


@dataclass
class JointResult:
    """One moving joint: the fit and what is derived from it."""

    joint: str
    fit: JointFit
    cycles: CycleAnalysis
    cpm: dict[str, Any]
    comparison: Comparison
    verdict: Verdict

    def to_dict(self) -> dict[str, Any]:
        """The contract's per-joint dict (radians, rad/s, seconds; degrees only in ``cpm``).

        ``stderr`` is corrected for correlated residuals (see :func:`correlated_stderr`);
        the white-noise values stay beside it as ``stderr_white``.
        """
        out = self.fit.to_dict()
        out["stderr_white"] = dict(out["stderr"])
        out["stderr"], out["stderr_inflation"] = correlated_stderr(out["stderr"], self.fit.residual_acf.get("lag1"))
        out["static"] = False
        out["cycles"] = self.cycles.to_dict()
        out["cpm"] = self.cpm
        out["comparison"] = self.comparison.to_dict()
        out.update(self.verdict.to_dict())
        return out


def correlated_stderr(stderr: dict[str, float | None], lag1: float | None) -> tuple[dict[str, float | None], float]:
    """Standard errors widened for residuals that are not white.

    lmfit's standard errors assume white residuals. A human demonstration leaves
    residuals that are mostly slow phase drift (lag-1 autocorrelation 0.99 on the
    example sessions), and the white-noise errors are then too small by an order of
    magnitude. The AR(1) approximation multiplies them by ``sqrt((1 + r1) / (1 - r1))``
    (the variance inflation of a smooth regressor in AR(1) noise, r1 the lag-1
    autocorrelation, capped at 0.999). It is an approximation: for a demonstration the
    paper's single sine cannot follow, the fit's parameters are a summary of what the
    therapist did, and their errors say how stable that summary is, no more.

    Returns
    -------
    stderr, factor
        The widened errors (``None`` kept) and the factor used (1 for white residuals).
    """
    r1 = 0.0 if lag1 is None or not np.isfinite(lag1) else float(min(max(lag1, 0.0), 0.999))
    factor = float(np.sqrt((1.0 + r1) / (1.0 - r1)))
    return {k: (None if v is None else v * factor) for k, v in stderr.items()}, factor


@dataclass
class StaticJoint:
    """A joint that does not move (or not periodically): its mean and spread."""

    joint: str
    mean: float
    std: float
    reason: str
    error: FittingError | None = field(default=None, repr=False)
    moving: bool = False

    def to_dict(self) -> dict[str, Any]:
        """``{"static": true, "mean", "std", "reason", "moving", "verdict", "verdict_reason"}`` in radians.

        A joint that moves but could not be fitted (``moving``) gets the verdict
        ``does not describe``; a still one none (``null``): there is nothing to describe.
        """
        return {"static": True, "mean": self.mean, "std": self.std, "reason": self.reason,
                "moving": self.moving, "verdict": "does not describe" if self.moving else None,
                "verdict_reason": (f"The {self.joint} moves but the paper's model could not be fitted: "
                                   f"{self.reason}." if self.moving else None)}


@dataclass
class SessionFit:
    """Every joint of one session, with the session's identity."""

    source: str
    meta: dict[str, Any]
    time_origin_s: float
    joints: dict[str, JointResult | StaticJoint] = field(default_factory=dict)
    #: The patient's body (the session's, else the paper's volunteer, saying so).
    body: Body = field(default_factory=volunteer)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: source, session and patient IDs, exercise, synthetic flag, body, joints.

        ``body`` is every Table 1 field the verification simulates, ``body_source`` where
        it comes from (``session.json``, or the paper's volunteer when none is recorded)
        and ``body_defaults`` the fields taken from Table 1.
        """
        return {
            "source": self.source,
            "session_id": self.meta.get("session_id"),
            "patient_id": self.meta.get("patient_id"),
            "exercise": self.meta.get("exercise"),
            "synthetic": bool(self.meta.get("synthetic", False)),
            "time_origin_s": self.time_origin_s,
            **self.body.fields(),
            "input_conventions": list(self.meta.get("notes") or []),
            "joints": {name: j.to_dict() for name, j in self.joints.items()},
        }


def calibration_end_s(meta: dict[str, Any], t_first: float = 0.0) -> float | None:
    """End (s, recording time) of the still calibration window at the start of a session, if any.

    Accepts ``calibration.end_s``, ``calibration.window_s = [start, end]``,
    ``calibration_end_s``, and what ``elltio capture`` writes when it calibrates
    from its own first seconds: ``calibration.still_s`` with ``source =
    "capture"`` (the window then starts at the first sample, ``t_first``). A
    calibration loaded from a file (another source) took no time of this recording.
    """
    cal = meta.get("calibration")
    value: Any = None
    if isinstance(cal, dict):
        value = cal.get("end_s")
        window = cal.get("window_s")
        if value is None and isinstance(window, (list, tuple)) and len(window) == 2:
            value = window[1]
        if value is None and cal.get("source", "capture") == "capture" and cal.get("still_s"):
            try:
                value = t_first + float(cal["still_s"])
            except (TypeError, ValueError):
                value = None
    if value is None:
        value = meta.get("calibration_end_s")
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


def joint_lsb(meta: dict[str, Any], joint: str) -> float:
    """Quantisation step (rad) of a joint's encoder, from the session's brace configuration."""
    brace = meta.get("brace") if isinstance(meta.get("brace"), dict) else {}
    for table in (brace.get("joints", {}).get(joint) if isinstance(brace.get("joints"), dict) else None, brace):
        if isinstance(table, dict):
            if isinstance(table.get("lsb_rad"), (int, float)) and table["lsb_rad"] > 0:
                return float(table["lsb_rad"])
            cpr = table.get("counts_per_rev")
            if isinstance(cpr, (int, float)) and cpr > 0:
                return 2 * math.pi / (float(cpr) * float(table.get("gear_ratio", 1.0) or 1.0))
    return DEFAULT_LSB_RAD


def _column_name(rec: Recording, joint: str) -> str:
    """The joint's column as the file names it (``knee_rad``, ``knee_deg``, OpenSim's ``knee_angle_r``)."""
    conventions = (rec.meta.get("opensim") or {}).get("conventions") or {}
    if joint in conventions:
        return str(conventions[joint]["column"])
    try:
        with open(rec.source, encoding="utf-8", errors="replace") as fh:
            header = fh.readline().strip().split(",")
    except OSError:
        header = []
    return f"{joint}_deg" if f"{joint}_deg" in header else f"{joint}_rad"


def _where(rec: Recording, joint: str) -> str:
    return f"{rec.source}: column {_column_name(rec, joint)!r}"


@functools.lru_cache(maxsize=1)
def _default_comfort() -> dict[str, tuple[float, float] | None]:
    """The configuration's comfort ranges, read once per process (five TOML files)."""
    return comfort_limits()


def _smoothed_ptp(t: np.ndarray, q: np.ndarray) -> float:
    dt = float(t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 1.0
    # the running mean's range in one pass (scipy's uniform_filter1d, mode "nearest", not stored)
    return float(smoothed_ptp(np.ascontiguousarray(q, dtype=float), max(1, int(round(0.5 / dt)))))


def analyse_joint(
    t: np.ndarray, q: np.ndarray, fit: JointFit, lsb_rad: float = DEFAULT_LSB_RAD
) -> JointResult:
    """Cycles, CPM terms and model comparison of one fitted joint."""
    p = fit.params
    if fit.cycles is not None and fit.clock is None:  # the fit's own cut into cycles, same parameters
        cycles = settle(fit.cycles, warm_up_end_s(p, lsb_rad))
    else:
        cycles = fitted_cycles(t, q, p, lsb_rad)
    if fit.clock is None:
        comparison = compare_models(t, q, p, cycles=cycles, residuals=fit.residuals)
    else:  # the shape on the phase clock the fit ran on (the tempo drift is reported apart)
        tc = fit.clock.warp(t)  # the times the fit ran on: its residuals are at these samples
        comparison = compare_models(tc, q, p, cycles=fitted_cycles(tc, q, p, lsb_rad), residuals=fit.residuals)
    verdict = judge(fit.joint, comparison, fit.drift)
    return JointResult(fit.joint, fit, cycles, cpm_summary(p, cycles, lsb_rad), comparison, verdict)


def _fit_one(rec: Recording, joint: str, t: np.ndarray, q: np.ndarray, form: Form,
             comfort: tuple[float, float] | None, lsb: float, asked: bool,
             omega_hint: float | None = None) -> JointResult | StaticJoint:
    ptp = _smoothed_ptp(t, q)
    static = StaticJoint(joint, float(np.mean(q)), float(np.std(q)), "")
    if ptp < STATIC_LSB_STEPS * lsb:
        if asked:
            raise InputError(
                f"{_where(rec, joint)}: expected a moving joint (smoothed peak-to-peak at least "
                f"{STATIC_LSB_STEPS} quantisation steps = {STATIC_LSB_STEPS * lsb:.4g} rad), "
                f"got a constant signal (peak-to-peak {ptp:.4g} rad)"
            )
        static.reason = f"does not move: smoothed peak-to-peak {ptp:.4g} rad < {STATIC_LSB_STEPS} LSB"
        return static
    try:
        fit = fit_joint(t, q, joint=joint, form=form, comfort=comfort, omega_hint=omega_hint, lsb_rad=lsb)
    except FittingError as exc:  # InputError, NotFittable or a ConvergenceError: same class, located
        error = _located(rec, joint, exc)
        if asked:
            raise error from exc
        static.reason = str(exc)
        static.error = None if isinstance(exc, InputError) and "does not move" in str(exc) else error
        static.moving = static.error is not None
        return static
    if not asked and not (fit.r2 >= MIN_PERIODIC_R2):
        repeats = fit.fundamental.get("period_s")
        static.reason = (f"the paper's clipped sine explains only R2 = {fit.r2:.3g} of it"
                         + (f", although the motion repeats every {repeats:.3g} s" if repeats else "")
                         + f"; --joints {joint} fits it anyway, with its verdict")
        static.moving = True
        return static
    return analyse_joint(t, q, fit, lsb)


def _located(rec: Recording, joint: str, exc: FittingError) -> FittingError:
    """The same error, its message naming the file and the joint's column."""
    if isinstance(exc, NotFittable):
        return NotFittable(f"{_where(rec, joint)}: {exc}", exc.period_s)
    return type(exc)(f"{_where(rec, joint)}: {exc}")


def fit_recording(
    rec: Recording,
    *,
    joints: list[str] | None = None,
    form: Form = "intended",
    comfort: dict[str, tuple[float, float] | None] | None = None,
) -> SessionFit:
    """Fit every joint of a recording.

    Parameters
    ----------
    rec
        The recording (:func:`elltio.capture.session.read_recording`).
    joints
        Joints to fit; each must be present and move. ``None``: every joint
        present, a still one reported as static.
    form
        ``"intended"`` (default) or ``"paper"``.
    comfort
        Comfort range per joint (rad), starting values for the hold levels
        (default: the configuration's).

    Returns
    -------
    SessionFit

    Raises
    ------
    elltio.fitting.errors.InputError
        Naming the file and the column: a joint asked for is missing or does
        not move, or no joint moves at all.
    elltio.fitting.errors.NotFittable
        A well-formed recording too short to fit (fewer than 16 samples, or
        after the calibration window), with fewer than two cycles, a joint
        that may be a harmonic of a rhythm the recording cannot hold twice,
        or moving joints none of which the paper's model describes.
    elltio.fitting.errors.ConvergenceError
        A joint's fit that did not converge (named the same way).
    elltio.capture.errors.SessionError
        A body in ``session.json`` that is malformed or implausible.
    """
    if form not in ("intended", "paper"):
        raise InputError(f"form: expected 'intended' or 'paper', got {form!r}")
    asked = joints is not None
    names = list(joints) if asked else rec.joints
    for joint in names:
        if joint not in JOINTS:
            raise InputError(f"joint {joint!r}: expected one of {list(JOINTS)}")
        if joint not in rec.angles:
            raise InputError(
                f"{rec.source}: missing column {joint + '_rad'!r} (asked for joint {joint!r}); "
                f"found {[j + '_rad' for j in rec.joints]}"
            )
    comfort = _default_comfort() if comfort is None else comfort
    t0 = calibration_end_s(rec.meta, float(rec.t[0]) if rec.t.size else 0.0)
    keep = rec.t >= t0 if t0 is not None else np.ones(rec.t.size, dtype=bool)
    if keep.sum() < 16:  # well formed, only too short: a failed check (exit 1)
        raise NotFittable(
            f"{rec.source}: column 't_s': expected at least 16 samples after the calibration window "
            f"(ends at {t0} s), got {int(keep.sum())}" if t0 is not None else
            f"{rec.source}: expected at least 16 samples to fit, got {int(keep.sum())}"
        )
    origin = float(t0) if t0 is not None else 0.0
    t = rec.t[keep] - origin
    where = str(Path(rec.source).parent / "session.json") if rec.meta else rec.source
    out = SessionFit(rec.source, dict(rec.meta), origin, body=session_body(rec.meta, where) or volunteer())
    for joint in names:
        q = rec.angles[joint][keep]
        lsb = joint_lsb(rec.meta, joint)
        out.joints[joint] = _fit_one(rec, joint, t, q, form, comfort.get(joint), lsb, asked)
    shared_rhythm(rec, out, t, keep, form, comfort, asked)
    if not any(isinstance(j, JointResult) for j in out.joints.values()):
        for j in out.joints.values():
            if isinstance(j, StaticJoint) and j.error is not None:
                raise j.error  # e.g. fewer than two cycles: say so rather than "static"
        detail = "; ".join(f"{j}_rad {s.reason}" for j, s in out.joints.items() if isinstance(s, StaticJoint))
        if any(isinstance(j, StaticJoint) and j.moving for j in out.joints.values()):  # a failed check, exit 1
            raise NotFittable(f"{rec.source}: the paper's model describes none of the joints that move ({detail})")
        raise InputError(
            f"{rec.source}: no joint moves ({detail}); expected at least one joint moving "
            "through two or more cycles"
        )
    return out


#: Period ratios at which one joint's fit is a harmonic of another's.
HARMONIC_RATIOS = (2.0, 3.0)
RATIO_TOL = 0.08


def shared_rhythm(rec: Recording, out: SessionFit, t: np.ndarray, keep: np.ndarray, form: Form,
                  comfort: dict[str, tuple[float, float] | None], asked: bool) -> None:
    """One recording, one rhythm (the paper's joints share omega).

    A joint fitted at a half or a third of another joint's period is fitted again from
    that period (it is kept when the fit stays there). A joint fitted far faster than
    another joint's rhythm that the recording cannot hold twice is told so in its verdict.
    """
    fitted = {j: r for j, r in out.joints.items() if isinstance(r, JointResult)}
    periods = {j: 2 * math.pi / r.fit.params.omega for j, r in fitted.items()}
    unfit = [s.error.period_s for s in out.joints.values()
             if isinstance(s, StaticJoint) and isinstance(s.error, NotFittable) and s.error.period_s]
    for joint, result in fitted.items():
        period = periods[joint]
        slower = [po for o, po in periods.items() if o != joint
                  and any(abs(po / period / m - 1) < RATIO_TOL for m in HARMONIC_RATIOS)]
        if slower:
            lsb = joint_lsb(rec.meta, joint)
            again = _fit_one(rec, joint, t, rec.angles[joint][keep], form, comfort.get(joint), lsb, asked,
                             omega_hint=2 * math.pi / max(slower))
            if isinstance(again, JointResult) and abs(2 * math.pi / again.fit.params.omega / max(slower) - 1) < RATIO_TOL:
                out.joints[joint] = again
        elif unfit and max(unfit) > 1.5 * period:  # not fitted: with no other joint fitted, exit 1
            why = (f"the other joints of this recording repeat with about {max(unfit):.3g} s, longer than half "
                   f"the recording, so this {joint}'s {period:.3g} s may be a harmonic of that rhythm and the "
                   "recording is too short to tell")
            q = rec.angles[joint][keep]
            out.joints[joint] = StaticJoint(joint, float(np.mean(q)), float(np.std(q)), why,
                                            _located(rec, joint, NotFittable(why, max(unfit))), moving=True)
