"""Figures of a verification, like the paper's Figures 8 and 9 (matplotlib Agg, no display).

- ``tracking.png``: reference (dotted) and simulated joint (full line), knee and ankle;
- ``error.png``: tracking error of each joint with its RMS after the transient;
- ``estimates.png``: the identifiable parameter estimates over time, true values dashed;
- ``lyapunov.png``: V of eq. (25) over time (log scale).
Degrees where a person reads them; the signals stay in radians.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from elltio.capture.files import private_mkdir
from elltio.capture.session import atomic_write_bytes
from elltio.export.plant.regressor import PARAMETER_NAMES, paper_to_base

JOINTS = ("knee", "ankle")


def _save(fig: Figure, path: Path) -> Path:
    import io

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    atomic_write_bytes(path, buf.getvalue())
    return path


def tracking_figure(signals: Mapping[str, np.ndarray]) -> Figure:
    """Reference and simulated joint angles (the paper's Figure 8)."""
    fig = Figure(figsize=(9, 5), layout="constrained")
    t = signals["t"]
    for j, name in enumerate(JOINTS):
        ax = fig.add_subplot(2, 1, j + 1)
        ax.plot(t, np.degrees(signals["q_d"][:, j]), ":", color="k", label="reference")
        ax.plot(t, np.degrees(signals["q"][:, j]), "-", color="tab:red", linewidth=0.8, label="simulated")
        ax.set_ylabel(f"{name} (deg)")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("t (s)")
    fig.suptitle("Tracking: reference and simulated joints")
    return fig


def error_figure(signals: Mapping[str, np.ndarray], joints: Mapping[str, Any]) -> Figure:
    """Tracking error of each joint with its RMS (the paper's Figure 9)."""
    fig = Figure(figsize=(9, 5), layout="constrained")
    t = signals["t"]
    for j, name in enumerate(JOINTS):
        ax = fig.add_subplot(2, 1, j + 1)
        ax.plot(t, np.degrees(signals["error"][:, j]), linewidth=0.8)
        rms = joints.get(name, {}).get("rms_deg")
        if rms is not None:
            ax.axhline(rms, color="tab:green", linestyle="--", label=f"RMS after transient {rms:.3g} deg")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel(f"{name} error (deg)")
    ax.set_xlabel("t (s)")
    fig.suptitle("Tracking error q_d - q")
    return fig


def estimates_figure(signals: Mapping[str, np.ndarray], kind: str = "base", l1: float | None = None) -> Figure:
    """The identifiable (base) parameter estimates over time, true values dashed."""
    th = signals["theta_hat"]
    if kind == "paper" and l1 is not None:
        th = np.array([paper_to_base(row, l1) for row in th])
    true = signals.get("theta_true_base")
    fig = Figure(figsize=(9, 6), layout="constrained")
    names = PARAMETER_NAMES["base"]
    for i, name in enumerate(names):
        ax = fig.add_subplot(2, 2, i + 1)
        ax.plot(signals["t"], th[:, i], linewidth=0.9)
        if true is not None:
            ax.axhline(float(true[i]), color="k", linestyle="--", linewidth=0.8)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t (s)")
    fig.suptitle("Estimated parameters (identifiable combinations)")
    return fig


def lyapunov_figure(signals: Mapping[str, np.ndarray]) -> Figure:
    """V of eq. (25) over time."""
    fig = Figure(figsize=(9, 3), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.semilogy(signals["t"], np.maximum(signals["V"], 1e-300))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("V (J)")
    fig.suptitle("Lyapunov function V (eq. 25)")
    return fig


def write_figures(result: Any, directory: str | Path) -> list[Path]:
    """Write the verification's PNG figures into ``directory``; returns their paths."""
    out = Path(directory)
    private_mkdir(out)
    s = result.signals
    sim = result.details.get("simulation", {})
    kind = sim.get("regressor", "base")
    l1 = sim.get("patient", {}).get("l1")
    return [
        _save(tracking_figure(s), out / "tracking.png"),
        _save(error_figure(s, result.joints), out / "error.png"),
        _save(estimates_figure(s, kind, l1), out / "estimates.png"),
        _save(lyapunov_figure(s), out / "lyapunov.png"),
    ]
