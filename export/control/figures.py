"""Figures of a verification, like the paper's Figures 8 and 9 (matplotlib Agg, no display).

The one drawing of each (the report of :mod:`elltio.pipeline.report` uses the same):

- :func:`tracking_figure`: reference (dotted) and simulated joint (full line), knee and
  ankle (Figure 8);
- :func:`error_figure`: tracking error of each joint and its running RMS, with the RMS
  after the adaptation transient (Figure 9);
- :func:`estimates_figure`: the identifiable parameter estimates over time (relative to the
  true values when known), and V of eq. (25);
- :func:`lyapunov_figure`: V of eq. (25) over time (log scale).

Each takes the verification's named signals (``t``, ``q``, ``q_d``, ``error``,
``theta_hat``, ``theta_true_base``, ``V``) and returns a Figure, or ``None`` when they are
absent. :func:`write_figures` writes them as PNG files (``elltio verify --figures DIR``).
Degrees where a person reads them; the signals stay in radians.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from elltio.capture.files import private_mkdir
from elltio.capture.session import atomic_write_bytes
from elltio.export.plant.regressor import PARAMETER_NAMES, paper_to_base

JOINTS = ("knee", "ankle")
JOINT_LABEL = {"knee": "knee q1", "ankle": "ankle q2", "hip": "hip"}
#: Most points a line is drawn with (a figure is about 800 pixels wide).
MAX_POINTS = 4000


def thin(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most about ``n`` points of a long series for drawing, keeping each bin's min and
    max (the envelope stays where it is: noise, peaks and spikes remain visible; NaN gaps stay)."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if t.size <= n:
        return t, y
    bins = max(1, n // 2)
    size = int(math.ceil(t.size / bins))
    padded = np.pad(y, (0, bins * size - t.size), constant_values=np.nan).reshape(bins, size)
    nan = np.isnan(padded)
    lo = np.argmin(np.where(nan, np.inf, padded), axis=1)
    hi = np.argmax(np.where(nan, -np.inf, padded), axis=1)
    base = np.arange(bins) * size
    idx = np.unique(np.concatenate([base + lo, base + hi]))
    idx = idx[idx < t.size]
    return t[idx], y[idx]


def line(ax: Any, t: Any, y: Any, *args: Any, **kwargs: Any) -> None:
    """``ax.plot`` of a series thinned for drawing (:func:`thin`)."""
    ax.plot(*thin(t, y), *args, **kwargs)


def png_bytes(fig: Figure, dpi: int = 90) -> bytes:
    """Render a figure to PNG bytes."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def new_figure(width: float, height: float, *, wspace: float = 0.3, bottom_in: float = 0.5) -> Figure:
    """A figure with fixed margins (cheaper to draw than a layout engine), in inches."""
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=0.8 / width, right=1 - 0.25 / width, top=1 - 0.45 / height,
                        bottom=bottom_in / height, hspace=0.45, wspace=wspace)
    return fig


def stacked(rows: int, title: str, height: float = 2.4) -> tuple[Figure, list[Any]]:
    """A figure of ``rows`` panels one above the other, sharing a title."""
    fig = new_figure(9.0, 0.6 + height * rows)
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    fig.suptitle(title)
    return fig, axes


def joint_series(signals: Mapping[str, Any], key: str, index: int, joint: str) -> np.ndarray | None:
    """One joint's column of a verification signal: arrays (n, 2), (2, n) or per-joint dicts."""
    value = signals.get(key)
    if value is None:
        return None
    if isinstance(value, Mapping):
        return None if joint not in value else np.asarray(value[joint], dtype=float)
    arr = np.asarray(value, dtype=float)
    n = len(np.asarray(signals["t"]))
    if arr.ndim == 1:
        return arr if index == 0 else None
    if arr.shape[0] == n:
        return arr[:, index]
    return arr[index]


def _signal_joints(signals: Mapping[str, Any], joints: Sequence[str]) -> list[tuple[int, str]]:
    return [(i, j) for i, j in enumerate(joints) if joint_series(signals, "q", i, j) is not None]


def tracking_figure(signals: Mapping[str, Any], joints: Sequence[str] = JOINTS) -> Figure | None:
    """The paper's Figure 8: the routine (dotted) and the simulated joint (full line)."""
    if not signals or "t" not in signals:
        return None
    t = np.asarray(signals["t"], dtype=float)
    pairs = _signal_joints(signals, joints)
    fig, axes = stacked(len(pairs), "Closed-loop tracking (simulated exoskeleton)")
    for ax, (i, joint) in zip(axes, pairs):
        line(ax, t, np.degrees(joint_series(signals, "q_d", i, joint)), color="tab:blue", linestyle=":",
             label="q_d routine")
        line(ax, t, np.degrees(joint_series(signals, "q", i, joint)), color="tab:red", linewidth=0.9,
             label="q simulated")
        ax.set_ylabel(f"{JOINT_LABEL[joint]} (deg)")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    return fig


def error_figure(signals: Mapping[str, Any], joints: Sequence[str] = JOINTS,
                 rms_deg: Mapping[str, float] | None = None) -> Figure | None:
    """The paper's Figure 9: the tracking error q_d - q and its running RMS, per joint
    (``rms_deg``: the verification's RMS after the adaptation transient, in the titles)."""
    if not signals or "t" not in signals:
        return None
    t = np.asarray(signals["t"], dtype=float)
    pairs = _signal_joints(signals, joints)
    fig, axes = stacked(len(pairs), "Tracking error and its RMS", height=2.0)
    for ax, (i, joint) in zip(axes, pairs):
        err = joint_series(signals, "error", i, joint)
        if err is None:
            err = joint_series(signals, "q_d", i, joint) - joint_series(signals, "q", i, joint)
        err_deg = np.degrees(err)
        running = np.sqrt(np.cumsum(err_deg**2) / np.arange(1, err_deg.size + 1))
        line(ax, t, err_deg, color="tab:gray", linewidth=0.6, label="error")
        line(ax, t, running, color="tab:red", linewidth=1.0, label="RMS so far")
        ax.set_ylabel(f"{joint} error (deg)")
        ax.legend(loc="upper right", fontsize=8)
        if rms_deg and isinstance(rms_deg.get(joint), (int, float)):
            ax.set_title(f"RMS after the transient {rms_deg[joint]:.4f} deg", fontsize=9, loc="right")
    axes[-1].set_xlabel("time (s)")
    return fig


def estimates_figure(signals: Mapping[str, Any], *, l1: float | None = None,
                     with_lyapunov: bool = True) -> Figure | None:
    """The identifiable parameter estimates over time (and V below, ``with_lyapunov``).

    With the paper's seven parameters and the patient's ``l1`` (m), the estimates are
    mapped to the four identifiable combinations first, so that they compare with
    ``theta_true_base``.
    """
    if not signals or "theta_hat" not in signals or "t" not in signals:
        return None
    t = np.asarray(signals["t"], dtype=float)
    theta = np.asarray(signals["theta_hat"], dtype=float)
    if theta.ndim == 2 and theta.shape[0] != t.size:
        theta = theta.T
    theta = theta.reshape(t.size, -1)
    names = list(signals.get("theta_names") or [f"theta_hat[{k}]" for k in range(theta.shape[1])])
    if theta.shape[1] == 7 and l1 is not None:
        theta = np.array([paper_to_base(row, l1) for row in theta]).reshape(t.size, 4)
        names = list(PARAMETER_NAMES["base"])
    has_v = with_lyapunov and signals.get("V") is not None
    fig, axes = stacked(2 if has_v else 1, "Parameter estimates" + (" and Lyapunov function" if has_v else ""),
                        height=2.2)
    true = np.asarray(signals.get("theta_true_base", []), dtype=float).ravel()
    relative = true.size == theta.shape[1] and np.all(np.abs(true) > 0)
    for k, column in enumerate(theta.T):
        line(axes[0], t, column / true[k] if relative else column, linewidth=0.9, label=f"estimate of {names[k]}")
    axes[0].legend(fontsize=7, loc="upper right")
    if relative:
        axes[0].axhline(1.0, color="black", linewidth=0.5, linestyle=":")
    axes[0].set_ylabel("estimate / true value" if relative else "theta_hat (SI)")
    if has_v:
        line(axes[1], t, np.asarray(signals["V"], dtype=float), color="tab:green")
        axes[1].set_ylabel("Lyapunov V (J)")
    axes[-1].set_xlabel("time (s)")
    return fig


def lyapunov_figure(signals: Mapping[str, Any]) -> Figure | None:
    """V of eq. (25) over time, log scale."""
    if not signals or signals.get("V") is None or "t" not in signals:
        return None
    fig, (ax,) = stacked(1, "Lyapunov function V (eq. 25)", height=2.4)
    t, v = thin(np.asarray(signals["t"], dtype=float), np.maximum(np.asarray(signals["V"], dtype=float), 1e-300))
    ax.semilogy(t, v)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("V (J)")
    return fig


def write_figures(result: Any, directory: str | Path) -> list[Path]:
    """Write the verification's PNG figures into ``directory``; returns their paths."""
    out = Path(directory)
    private_mkdir(out)
    s = result.signals
    l1 = result.details.get("simulation", {}).get("patient", {}).get("l1")
    rms = {j: v.get("rms_deg") for j, v in result.joints.items() if isinstance(v, Mapping)}
    figures = {
        "tracking.png": tracking_figure(s),
        "error.png": error_figure(s, rms_deg=rms),
        "estimates.png": estimates_figure(s, l1=l1, with_lyapunov=False),
        "lyapunov.png": lyapunov_figure(s),
    }
    written = []
    for name, fig in figures.items():
        if fig is not None:
            atomic_write_bytes(out / name, png_bytes(fig))
            written.append(out / name)
    return written
