"""The report's figures, drawn with matplotlib's Agg canvas (no display, no pyplot state).

Every function takes plain data (a :class:`elltio.capture.session.Recording`, the fitting
stage's JSON for one session, the verification's named signals) and returns a
:class:`matplotlib.figure.Figure`, or ``None`` when the data it needs is absent.
Angles are drawn in degrees and labelled so; the data stay in radians inside.
The closed loop's figures (the paper's Figures 8 and 9, the estimates) are drawn once, by
:mod:`elltio.export.control.figures`, and re-exported here with its drawing helpers
(:func:`png_bytes` renders a figure to PNG).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from elltio.capture.session import Recording
from elltio.export.control.figures import (  # noqa: F401  (re-exported for the report)
    JOINT_LABEL,
    error_figure,
    estimates_figure,
    line,
    new_figure,
    png_bytes,
    stacked,
    thin,
    tracking_figure,
)
from elltio.fitting.model import TrajectoryParams, clipped

JOINT_ORDER = ("knee", "ankle", "hip")
RECORDED = dict(color="tab:blue", linestyle="--", linewidth=0.8)
FITTED = dict(color="tab:red", linewidth=1.2)


def moving_joints(fit: Mapping[str, Any]) -> list[str]:
    """Joints of a session fit that carry a trajectory (not reported as static)."""
    joints = fit.get("joints", {})
    return [j for j in JOINT_ORDER if j in joints and not joints[j].get("static") and "omega" in joints[j]]


def params_of(joint_fit: Mapping[str, Any], form: str = "intended") -> TrajectoryParams:
    """The :class:`TrajectoryParams` of one joint's entry in the fit JSON."""
    return TrajectoryParams(
        B=float(joint_fit["B"]), C=float(joint_fit["C"]), Ci=float(joint_fit["Ci"]),
        omega=float(joint_fit["omega"]), t_shift=float(joint_fit.get("t_shift") or 0.0),
        sat_low=joint_fit.get("sat_low"), sat_high=joint_fit.get("sat_high"),
        form=joint_fit.get("form", form),  # type: ignore[arg-type]
    )


def fitted_curve(rec: Recording, fit: Mapping[str, Any], joint: str) -> np.ndarray:
    """The fitted (hard-clipped) paper trajectory at the recording's times, in radians.

    The fit's time origin (``time_origin_s``: the end of the calibration window) is
    the model's t = 0; before it (the leg held still) the curve is NaN.
    """
    origin = float(fit.get("time_origin_s") or 0.0)
    q = clipped(rec.t - origin, params_of(fit["joints"][joint], fit.get("form", "intended")))
    return np.where(rec.t >= origin, q, np.nan)


def demonstration_figure(rec: Recording, fit: Mapping[str, Any]) -> Figure | None:
    """The paper's Figure 7: the recorded demonstration against the fitted trajectory."""
    joints = [j for j in moving_joints(fit) if j in rec.angles]
    if not joints:
        return None
    fig, axes = stacked(len(joints), "Demonstration (recorded) and fitted trajectory")
    for ax, joint in zip(axes, joints):
        line(ax, rec.t, np.degrees(rec.angles[joint]), label="recorded", **RECORDED)
        line(ax, rec.t, np.degrees(fitted_curve(rec, fit, joint)), label="fitted (paper's model)", **FITTED)
        ax.set_ylabel(f"{JOINT_LABEL[joint]} (deg)")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    return fig


def residuals_figure(rec: Recording, fit: Mapping[str, Any]) -> Figure | None:
    """Residuals (recorded minus fitted) over time, with their RMS, per joint."""
    joints = [j for j in moving_joints(fit) if j in rec.angles]
    if not joints:
        return None
    fig, axes = stacked(len(joints), "Residuals of the paper's model", height=2.0)
    for ax, joint in zip(axes, joints):
        res = np.degrees(rec.angles[joint] - fitted_curve(rec, fit, joint))
        rms = float(np.sqrt(np.nanmean(res**2)))
        line(ax, rec.t, res, color="tab:gray", linewidth=0.6)
        ax.axhline(0.0, color="black", linewidth=0.5)
        ax.set_ylabel(f"{JOINT_LABEL[joint]} residual (deg)")
        ax.set_title(f"RMS {rms:.2f} deg", fontsize=9, loc="right")
    axes[-1].set_xlabel("time (s)")
    return fig


PER_CYCLE_KEYS = ("start_s", "period_s", "amplitude_rad", "hold_low_s", "hold_high_s")


def per_cycle(cycles: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One dict per cycle from the fit's ``cycles`` entry (per-cycle lists, column-wise)."""
    rows = cycles.get("per_cycle") or cycles.get("table")
    if isinstance(rows, list):
        return [dict(r) for r in rows if isinstance(r, Mapping)]
    columns = {k: cycles[k] for k in PER_CYCLE_KEYS if isinstance(cycles.get(k), list)}
    n = min((len(v) for v in columns.values()), default=0)
    return [{k: v[i] for k, v in columns.items()} for i in range(n)]


def cycles_figure(fit: Mapping[str, Any]) -> Figure | None:
    """Per-cycle period, amplitude and holds: how consistent the therapist was."""
    joints = [j for j in moving_joints(fit) if per_cycle(fit["joints"][j].get("cycles") or {})]
    if not joints:
        return None
    fig = new_figure(10.0, 0.6 + 2.3 * len(joints), wspace=0.45)
    fig.suptitle("Repetitions: period, amplitude and holds per cycle")
    for row, joint in enumerate(joints):
        cycles = fit["joints"][joint]["cycles"]
        rows = per_cycle(cycles)
        cv = {k: (v or {}).get("cv") for k, v in (cycles.get("consistency") or {}).items() if isinstance(v, Mapping)}
        n = np.arange(1, len(rows) + 1)
        get = lambda key, scale=1.0: [scale * r[key] if r.get(key) is not None else math.nan for r in rows]  # noqa: E731
        ax = fig.add_subplot(len(joints), 3, 3 * row + 1)
        ax.plot(n, get("period_s"), "o-", color="tab:blue")
        ax.set_ylabel(f"{joint} period (s)")
        ax = fig.add_subplot(len(joints), 3, 3 * row + 2)
        ax.plot(n, get("amplitude_rad", 180.0 / math.pi), "o-", color="tab:red")
        ax.set_ylabel(f"{joint} amplitude (deg)")
        ax = fig.add_subplot(len(joints), 3, 3 * row + 3)
        ax.plot(n, get("hold_high_s"), "^-", color="tab:green", label="hold at top")
        ax.plot(n, get("hold_low_s"), "v-", color="tab:olive", label="hold at bottom")
        ax.set_ylabel(f"{joint} hold (s)")
        ax.legend(fontsize=7)
        for k, key in enumerate(("period_s", "amplitude_rad", "hold_high_s")):
            fig.axes[3 * row + k].set_xlabel("cycle")
            if cv.get(key) is not None:
                fig.axes[3 * row + k].set_title(f"CV {100 * cv[key]:.1f} % (settled cycles)", fontsize=8, loc="right")
            fig.axes[3 * row + k].xaxis.set_major_locator(MaxNLocator(integer=True))
    return fig


def comparison_rows(joint_fit: Mapping[str, Any]) -> list[tuple[str, float, float]]:
    """(model, RMSE in rad, BIC) for each model of a joint's comparison, as found."""
    comp = joint_fit.get("comparison") or {}
    models = comp.get("models", comp)
    rows = []
    if isinstance(models, Mapping):
        items = models.items()
    else:
        items = [(m.get("name", m.get("model", "?")), m) for m in models if isinstance(m, Mapping)]
    for name, entry in items:
        if isinstance(entry, Mapping) and "rmse" in entry:
            rows.append((str(name), float(entry["rmse"]), float(entry.get("bic", math.nan))))
    return rows


def comparison_figure(fit: Mapping[str, Any]) -> Figure | None:
    """RMSE of each candidate model per joint (the paper's model, Fourier, template...)."""
    joints = [j for j in moving_joints(fit) if comparison_rows(fit["joints"][j])]
    if not joints:
        return None
    fig = new_figure(9.0, 3.4, bottom_in=0.75)
    fig.suptitle("Model comparison: RMS residual")
    for i, joint in enumerate(joints):
        ax = fig.add_subplot(1, len(joints), i + 1)
        rows = comparison_rows(fit["joints"][joint])
        ax.bar([r[0] for r in rows], [math.degrees(r[1]) for r in rows], color="tab:purple")
        ax.set_ylabel("RMSE (deg)")
        ax.set_title(JOINT_LABEL[joint])
        ax.tick_params(axis="x", labelrotation=20, labelsize=8)
    return fig


def gap_times(meta: Mapping[str, Any]) -> list[float]:
    """Start time (s) of each gap session.json records (``t_s``, or ``t_us`` of the brace clock)."""
    out = []
    for gap in meta.get("gaps") or []:
        if isinstance(gap, Mapping) and gap.get("t_s") is not None:
            out.append(float(gap["t_s"]))
        elif isinstance(gap, Mapping) and gap.get("t_us") is not None:
            out.append(float(gap["t_us"]) * 1e-6)
    return out


def link_figure(rec: Recording) -> Figure:
    """Link quality: samples received per second and the spacing of samples, gaps marked."""
    fig, (ax1, ax2) = stacked(2, "Link: sample rate and spacing (gaps in red)", height=2.0)
    t = rec.t
    edges = np.arange(math.floor(t[0]), math.ceil(t[-1]) + 1.0)
    if edges.size >= 2:
        counts, _ = np.histogram(t, bins=edges)
        ax1.step(edges[:-1], counts, where="post", color="tab:blue", linewidth=0.8)
    ax1.set_ylabel("samples per second")
    ax1.set_ylim(bottom=0)
    dt_ms = np.round(np.diff(t) * 1e3, 2)
    line(ax2, t[1:], dt_ms, color="tab:blue", linewidth=0.6)
    ax2.set_ylim(0, max(2.0 * float(np.median(dt_ms)), float(dt_ms.max()) * 1.1))
    ax2.set_ylabel("sample spacing (ms)")
    ax2.set_xlabel("time (s)")
    for when in gap_times(rec.meta):
        for ax in (ax1, ax2):
            ax.axvline(when, color="tab:red", linewidth=0.6, alpha=0.35)
    return fig


def routine_figure(routine: Mapping[str, Mapping[str, np.ndarray]],
                   limits: Mapping[str, tuple[float, float] | None], *, refused: bool = False) -> Figure | None:
    """The exported routine per joint (``{"knee": {"t": ..., "q": ...}}``) with its comfort range."""
    joints = [j for j in JOINT_ORDER if j in routine]
    if not joints:
        return None
    title = ("Routine REFUSED by the safety gate (not exported), and the limits" if refused
             else "Exported routine (as the firmware evaluates it) and the limits it was checked against")
    fig, axes = stacked(len(joints), title)
    for ax, joint in zip(axes, joints):
        line(ax, routine[joint]["t"], np.degrees(routine[joint]["q"]), color="tab:red", linewidth=1.0)
        lim = limits.get(joint)
        if lim is not None:
            for value in lim:
                ax.axhline(math.degrees(value), color="black", linestyle=":", linewidth=0.9)
        ax.set_ylabel(f"{JOINT_LABEL[joint]} q_d (deg)")
    axes[-1].set_xlabel("time (s)")
    return fig
