"""The live view of a capture as a local web page: what the page shows, kept off the hot path.

The capture's watcher hands a snapshot to ``view.update(snap, now)`` several times a
second and ``view.close(summary)`` at the end (the duck-typed interface of
:class:`elltio.capture.live.LiveView`). :class:`WebView` only stores the latest
snapshot and appends to bounded rings, then returns: the page is served by
:class:`elltio.pipeline.webserver.ViewServer` from its own threads, which build
the messages, encode them and wait on slow browsers. The capture never waits for
the page, and a bug here never stops a recording (:meth:`WebView.update` swallows
and counts its own errors).

Snapshot keys used: ``elapsed_s``, ``samples``, ``frames``, ``lost_samples``,
``bad_frames``, ``angles_rad`` (None while calibrating), and when present
``last_packet_s`` (``time.monotonic()`` of the last samples packet), ``source``,
``rssi_dbm``, ``loss_pct_10s``, ``loss_pct_session``, ``samples_per_s``, ``state``,
``epoch``, ``recent_samples`` (``[[t_s, hip, knee, ankle], ...]`` since the last
snapshot). Absent keys are derived here (NO DATA from the time the counts last
changed, rates and losses from the counts) or shown as unknown.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any, Callable, Mapping

from elltio.capture.config import comfort_limits
from elltio.capture.live import LiveView
from elltio.capture.receiver import joint_configs

JOINTS = ("hip", "knee", "ankle")
#: NO DATA after this long without a packet when the snapshot says when the last one came
#: (the brace sends a packet every 50 ms at 100 Hz, 5 samples a packet).
NO_DATA_S = 0.25
#: Seconds of samples the page plots, and the most points kept for them.
PLOT_S = 30.0
RING_POINTS = 12_000
LOSS_WINDOW_S = 10.0
RATE_WINDOW_S = 2.0


class WebView:
    """The state of the live page, fed by the capture's watcher thread.

    Parameters
    ----------
    comfort
        Joint -> (min, max) comfort range in radians, or None (drawn as arcs).
    lsb
        Joint -> quantisation step of its encoder, radians.
    title
        What the page's heading says (patient ID and exercise; never a name).
    mode
        ``"live"`` or ``"replay"``; ``speed`` is the replay's speed factor.
    clock
        The monotonic clock the snapshots' ``last_packet_s`` uses.
    """

    def __init__(self, *, comfort: dict[str, Any] | None = None, lsb: dict[str, float] | None = None,
                 title: str = "", mode: str = "live", speed: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.config = {"comfort": {j: (list(r) if r else None) for j, r in (comfort or {}).items()},
                       "lsb": dict(lsb or {}), "title": title, "mode": mode, "speed": speed,
                       "plot_s": PLOT_S, "no_data_s": NO_DATA_S}
        self._cond = threading.Condition(threading.Lock())
        self._snap: dict[str, Any] | None = None
        self._ring: deque[tuple[float, float, float, float]] = deque(maxlen=RING_POINTS)
        self._ring_total = 0
        self._counts: deque[tuple[float, int, int]] = deque()
        self._intervals: deque[float] = deque(maxlen=16)
        self._last_update: float | None = None
        self._last_change: float | None = None
        self._summary: str | None = None
        self._stages: dict[str, Any] = {}
        self.version = 0
        self.stage_version = 0
        self.errors = 0
        self.last_error: str | None = None

    # ------------------------------------------------------------------ the watcher's side

    def update(self, snap: dict[str, Any], now: float | None = None) -> None:
        """Store a snapshot (and its samples for the plots); returns at once, never raises."""
        try:
            self._store(snap, self.clock() if now is None else now)
        except Exception as exc:  # noqa: BLE001 - the page must never stop a recording
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"

    def _store(self, snap: dict[str, Any], now: float) -> None:
        samples, frames = int(snap.get("samples") or 0), int(snap.get("frames") or 0)
        with self._cond:
            prev = self._snap
            if prev is None or samples != prev.get("samples") or frames != prev.get("frames"):
                if samples or frames:
                    self._last_change = now
            if self._last_update is not None:
                self._intervals.append(now - self._last_update)
            self._last_update = now
            self._append_points(snap, prev, samples)
            self._counts.append((now, samples, int(snap.get("lost_samples") or 0)))
            while self._counts and self._counts[0][0] < now - LOSS_WINDOW_S - 1.0:
                self._counts.popleft()
            self._snap = snap
            self.version += 1
            self._cond.notify_all()

    def _append_points(self, snap: dict[str, Any], prev: dict[str, Any] | None, samples: int) -> None:
        recent = snap.get("recent_samples")
        if recent is not None:
            for row in recent:
                self._ring.append(tuple(float(v) for v in row[:4]))  # type: ignore[arg-type]
                self._ring_total += 1
            return
        angles = snap.get("angles_rad")
        if angles is not None and (prev is None or samples != prev.get("samples")):
            self._ring.append((float(snap.get("elapsed_s") or 0.0), *(float(a) for a in angles[:3])))
            self._ring_total += 1

    def close(self, summary: str) -> None:
        """The capture ended: the page says so and shows the summary (the server keeps serving)."""
        with self._cond:
            self._summary = summary
            self.version += 1
            self._cond.notify_all()

    def stage(self, name: str, payload: dict[str, Any]) -> None:
        """What came after the capture (``status``, ``fit``, ``verdict``): JSON-ready, shown as it comes."""
        with self._cond:
            self._stages[name] = payload
            self.stage_version += 1
            self.version += 1
            self._cond.notify_all()

    # ------------------------------------------------------------------ the server's side

    def wait(self, version: int, timeout: float) -> int:
        """Block until the state is newer than ``version`` or ``timeout`` s pass; the version now."""
        with self._cond:
            if self.version == version:
                self._cond.wait(timeout)
            return self.version

    def stages(self) -> dict[str, Any]:
        """The stages so far (name -> payload)."""
        with self._cond:
            return dict(self._stages)

    def message(self, cursor: int | None = None, now: float | None = None) -> tuple[dict[str, Any], int]:
        """The page's state now and the plot points after ``cursor`` (None: all); (message, new cursor)."""
        with self._cond:
            snap = dict(self._snap or {})
            total, ring = self._ring_total, self._ring
            # a new browser, or one that fell further behind than the ring reaches, starts afresh
            reset = cursor is None or total - cursor > len(ring)
            fresh = len(ring) if reset else total - cursor
            points = list(ring) if reset else [ring[k] for k in range(len(ring) - fresh, len(ring))]
            counts = list(self._counts)
            last_change, summary = self._last_change, self._summary
            interval = sorted(self._intervals)[len(self._intervals) // 2] if self._intervals else None
        now = self.clock() if now is None else now
        msg = {key: snap.get(key) for key in ("elapsed_s", "samples", "frames", "lost_samples", "bad_frames",
                                              "source", "rssi_dbm", "epoch")}
        msg["angles_rad"] = list(snap["angles_rad"]) if snap.get("angles_rad") is not None else None
        msg.update(link_figures(snap, counts))
        msg.update(link_state(snap, now, last_change, interval, summary is not None))
        msg["points"] = [list(p) for p in points]
        msg["reset"] = reset
        msg["summary"] = summary
        msg["view_errors"] = self.errors
        return msg, total


def link_state(snap: dict[str, Any], now: float, last_change: float | None, interval: float | None,
               ended: bool) -> dict[str, Any]:
    """``state`` and ``since_packet_s``: NO DATA from the last packet's time when the snapshot
    gives it, else from when the counts last changed (then only as fresh as the snapshots)."""
    if ended:
        return {"state": "ended", "since_packet_s": None, "no_data_basis": None}
    if "last_packet_s" in snap:
        last, threshold, basis = snap["last_packet_s"], NO_DATA_S, "last_packet_s"
    else:
        last, basis = last_change, "sample_count"
        threshold = NO_DATA_S + (interval or 0.25)
    since = None if last is None else max(0.0, now - float(last))
    state = snap.get("state") or ("calibrating" if snap.get("angles_rad") is None else "recording")
    if since is None or since > threshold:
        state = "no_data"
    elif state == "no_data":
        state = "calibrating" if snap.get("angles_rad") is None else "recording"
    return {"state": state, "since_packet_s": since, "no_data_basis": basis}


def link_figures(snap: dict[str, Any], counts: list[tuple[float, int, int]]) -> dict[str, Any]:
    """Loss over 10 s and the session, samples/s: the snapshot's own figures, else from the counts."""
    out: dict[str, Any] = {}
    samples, lost = int(snap.get("samples") or 0), int(snap.get("lost_samples") or 0)
    out["loss_pct_session"] = snap.get("loss_pct_session", _pct(lost, samples + lost))
    if "loss_pct_10s" in snap:
        out["loss_pct_10s"] = snap["loss_pct_10s"]
    else:
        out["loss_pct_10s"] = _window_loss(counts)
    out["samples_per_s"] = snap.get("samples_per_s", _rate(counts))
    return out


def _pct(part: int, whole: int) -> float | None:
    return None if whole <= 0 else 100.0 * part / whole


def _window_loss(counts: list[tuple[float, int, int]]) -> float | None:
    if len(counts) < 2:
        return None
    end = counts[-1]
    start = next((c for c in counts if c[0] >= end[0] - LOSS_WINDOW_S), counts[0])
    return _pct(end[2] - start[2], (end[1] - start[1]) + (end[2] - start[2]))


def _rate(counts: list[tuple[float, int, int]]) -> float | None:
    if len(counts) < 2:
        return None
    end = counts[-1]
    start = next((c for c in counts if c[0] >= end[0] - RATE_WINDOW_S), counts[0])
    return (end[1] - start[1]) / (end[0] - start[0]) if end[0] > start[0] else None


class TeeView(LiveView):
    """The terminal's live line and the web page, fed from the same snapshots.

    A :class:`~elltio.capture.live.LiveView` itself (the capture recognises its view by
    type), which also forwards every snapshot and the summary to ``web``.

    Parameters
    ----------
    web
        The :class:`WebView`.
    terminal
        Passed to :class:`~elltio.capture.live.LiveView` (``out``, ``interactive``).
    """

    def __init__(self, web: WebView, **terminal: Any) -> None:
        super().__init__(**terminal)
        self.web = web

    def update(self, snap: dict[str, Any], now: float | None = None) -> None:
        """Forward to the page (first: it only stores), then redraw the terminal line."""
        self.web.update(snap, now)
        super().update(snap)  # the terminal view keeps its own clock

    def close(self, summary: str) -> None:
        """Print the summary and show it on the page."""
        super().close(summary)
        self.web.close(summary)


def make_view(config: Mapping[str, Any], *, title: str = "", mode: str = "live", speed: float = 1.0) -> WebView:
    """A page for the configuration in force: its comfort ranges and its encoders' steps."""
    lsb = {j: 2 * math.pi / (c.counts_per_rev * c.gear_ratio) for j, c in joint_configs(config["brace"]).items()}
    return WebView(comfort=comfort_limits(config["limits"]), lsb=lsb, title=title, mode=mode, speed=speed)


def session_title(patient_id: str | None, exercise: str | None) -> str:
    """The page's heading: the pseudonymous patient ID and the exercise (never a name)."""
    parts = [f"patient {patient_id}" if patient_id else None, exercise]
    return " · ".join(p for p in parts if p) or "elltio"
