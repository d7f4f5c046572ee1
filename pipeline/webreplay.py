"""What the live page shows besides the capture: a recorded session replayed, the fit and the verdict.

:func:`replay` feeds a :class:`~elltio.pipeline.webview.WebView` a
recorded session's samples at a speed factor, with the same snapshots a capture
makes (a gap in the recording shows as NO DATA, as it did live).
:func:`fit_payload` and :func:`verdict_payload` turn the fitting stage's and the
verification's results into what the page draws after the recording.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from elltio.capture.session import Recording
from elltio.fitting.session_fit import calibration_end_s
from elltio.pipeline.figures import fitted_curve, moving_joints
from elltio.pipeline.webview import JOINTS, WebView

#: Most points per joint the fit panel draws (the page is about 1000 pixels wide).
FIT_POINTS = 1500


def fit_payload(rec: Recording, fit: Mapping[str, Any]) -> dict[str, Any]:
    """The recording and its fitted trajectory per moving joint, in degrees, thinned for drawing."""
    step = max(1, int(math.ceil(rec.t.size / FIT_POINTS)))
    joints = {}
    for joint in moving_joints(fit):
        if joint not in rec.angles:
            continue
        jf = fit["joints"][joint]
        joints[joint] = {
            "t": rec.t[::step].tolist(),
            "recorded": np.degrees(rec.angles[joint][::step]).tolist(),
            "fitted": np.degrees(fitted_curve(rec, fit, joint)[::step]).tolist(),
            "rmse_deg": None if jf.get("rmse") is None else math.degrees(float(jf["rmse"])),
            "r2": jf.get("r2"),
        }
    return {"joints": joints, "form": fit.get("form", "intended")}


def verdict_payload(passed: bool, reasons: list[str], verification: Mapping[str, Any] | None) -> dict[str, Any]:
    """PASS or FAIL, why, and the tracking RMS per joint (degrees)."""
    joints = (verification or {}).get("joints") or {}
    rms = {j: float(v["rms_deg"]) for j, v in joints.items()
           if isinstance(v, Mapping) and isinstance(v.get("rms_deg"), (int, float))}
    return {"passed": bool(passed), "reasons": list(reasons), "rms_deg": rms}


def show_stage(view: WebView, stage: str, **data: Any) -> None:
    """Give the page one step's result: ``status`` (text), ``fit`` (rec, fit) or ``verdict``
    (passed, reasons, verification); the page shows it at once."""
    if stage == "fit":
        view.stage("fit", fit_payload(data["rec"], data["fit"]))
        view.stage("status", {"text": "fitted; exporting the tables and verifying them in closed loop…"})
    elif stage == "verdict":
        view.stage("verdict", verdict_payload(data["passed"], data["reasons"], data["verification"]))
        view.stage("status", {"text": "after the recording: fit, export and verification"})
    else:
        view.stage("status", {"text": str(data.get("text", ""))})


def stages_beside(session: Path, rec: Recording) -> dict[str, dict[str, Any]]:
    """The fit and the verdict an earlier ``elltio run`` left beside a session, if any."""
    out: dict[str, dict[str, Any]] = {}
    for folder in (session, session.parent):
        fit_file, ver_file = folder / "fit.json", folder / "verification.json"
        if "fit" not in out and fit_file.is_file():
            sessions = json.loads(fit_file.read_text(encoding="utf-8")).get("sessions") or []
            if sessions:
                out["fit"] = fit_payload(rec, sessions[0])
        if "verdict" not in out and ver_file.is_file():
            ver = json.loads(ver_file.read_text(encoding="utf-8"))
            passed = bool(ver.get("passed", False))
            out["verdict"] = verdict_payload(passed, list(ver.get("reasons") or []), ver)
    return out


def _snapshot(rec: Recording, rows: np.ndarray, lost_at: tuple[np.ndarray, np.ndarray], j: int, i: int,
              pos: float, start: float, speed: float, cal_end: float | None) -> dict[str, Any]:
    t0 = float(rec.t[0])
    gap_t, gap_n = lost_at
    source = ((rec.meta.get("brace") or {}).get("link") or {}).get("source")
    return {
        "elapsed_s": pos - t0,
        "samples": j,
        "frames": None,
        "lost_samples": int(gap_n[gap_t <= pos].sum()),
        "bad_frames": None,
        "angles_rad": rows[j - 1, 1:].tolist() if j else None,
        "last_packet_s": start + (float(rec.t[j - 1]) - t0) / speed if j else None,
        "state": "calibrating" if cal_end is not None and pos < cal_end else "recording",
        "source": source,
        "recent_samples": rows[i:j].tolist(),
    }


def replay(view: WebView, rec: Recording, *, speed: float = 1.0, tick_s: float = 0.05,
           stop: Callable[[], bool] | None = None, clock: Callable[[], float] = time.monotonic,
           sleep: Callable[[float], None] = time.sleep) -> int:
    """Feed a recorded session to the page at ``speed`` times real time; the samples shown.

    Each tick hands the page a snapshot like a capture's, with the samples since the
    last one (``recent_samples``) for the plots and the time of the last sample as
    ``last_packet_s``: a gap in the recording is NO DATA on the page, as it was live.
    """
    if rec.t.size == 0:
        return 0
    rows = np.column_stack([rec.t] + [rec.angles.get(j, np.zeros(rec.t.size)) for j in JOINTS])
    gaps = [g for g in rec.meta.get("gaps") or [] if isinstance(g, dict)]
    lost_at = (np.array([float(g.get("t_s") or 0.0) for g in gaps]),
               np.array([int(g.get("samples_missing") or 0) for g in gaps]))
    cal_end = calibration_end_s(rec.meta, float(rec.t[0]))
    start, i, t0 = clock(), 0, float(rec.t[0])
    while True:
        now = clock()
        pos = t0 + (now - start) * speed
        j = int(np.searchsorted(rec.t, pos, side="right"))
        view.update(_snapshot(rec, rows, lost_at, j, i, pos, start, speed, cal_end), now)
        i = j
        if j >= rec.t.size or (stop is not None and stop()):
            return j
        sleep(tick_s)
