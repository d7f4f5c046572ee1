"""Capture a session from the brace: port -> decoder -> samples -> session directory.

Three threads: the reader (:class:`~elltio.capture.link.PortReader`: reads the port,
feeds the :class:`~elltio.capture.stream.SampleStream`, queues bytes and samples),
the writer (:class:`~elltio.capture.recorder.SessionRecorder`: the disk), and the
caller's, which watches the clock, Ctrl-C, the link, draws the live view and
refreshes ``session.json``. The samples depend on the bytes only, so
:func:`elltio.capture.replay.replay` of ``raw.bin`` gives the same ``samples.csv``.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from elltio.capture.calibration import Calibration, CalibrationSettings, load_calibration
from elltio.capture.config import load_config
from elltio.capture.errors import CalibrationError, LinkError
from elltio.capture.link import PortReader, open_port
from elltio.capture.live import LiveView
from elltio.capture.recorder import SessionRecorder, check_body, prepare_session_dir
from elltio.capture.receiver import joint_configs
from elltio.capture.names import validate_exercise, validate_patient_id
from elltio.capture.stream import SampleStream

REFRESH_S = 0.25
META_EVERY_S = 0.5


@dataclass
class CaptureSummary:
    """What a capture did: where it wrote, how much, what was lost, why it stopped."""

    directory: Path
    samples: int
    brace_seconds: float
    wall_seconds: float
    frames_ok: int
    bad_frames: int
    junk_bytes: int
    samples_lost: int
    packets_lost: int
    duplicates: int
    late: int
    gaps: list[dict[str, Any]]
    outages: list[dict[str, Any]]
    stopped: str
    zero_count: dict[str, float] | None
    drift_ppm: float | None
    recovered: list[Path] = field(default_factory=list)
    error: str | None = None
    time_backwards: int = 0

    def text(self) -> str:
        """A few lines for a person."""
        lines = [
            f"session: {self.directory}",
            f"  {self.samples} samples over {self.brace_seconds:.2f} s of brace time "
            f"({self.wall_seconds:.1f} s wall), stopped: {self.stopped}",
            f"  frames ok {self.frames_ok}, bad {self.bad_frames}, junk bytes {self.junk_bytes}, "
            f"duplicates {self.duplicates}, late {self.late}",
            f"  lost: {self.samples_lost} samples in {len(self.gaps)} gap(s) "
            f"({self.packets_lost} packets); link outages: {len(self.outages)}",
        ]
        if self.zero_count:
            lines.append("  zero counts: " + ", ".join(f"{j} {z:.2f}" for j, z in self.zero_count.items()))
        if self.time_backwards:
            lines.append(
                f"  warning: {self.time_backwards} packet(s) refused because brace time went back "
                "(was the brace reset? its zero counts are then lost: calibrate again)"
            )
        if self.drift_ppm is not None:
            lines.append(f"  brace clock vs PC: {self.drift_ppm:+.0f} ppm")
        for path in self.recovered:
            lines.append(f"  recovered a partial session left by an earlier capture: {path}")
        if self.error:
            lines.append(f"  error: {self.error}")
        return "\n".join(lines)


def _brace_meta(brace: dict[str, Any], port: str, baud: int, api_mode: int) -> dict[str, Any]:
    joints = {j: dataclasses.asdict(c) for j, c in joint_configs(brace).items()}
    return {"link": {**brace.get("link", {}), "port": port, "baud": baud, "api_mode": api_mode}, "joints": joints}


class _Capture:
    """The state shared by the threads of one capture."""

    def __init__(self, stream: SampleStream, recorder: SessionRecorder) -> None:
        self.stream, self.recorder = stream, recorder
        self.lock = threading.Lock()
        self.t_start = time.monotonic()

    def on_data(self, data: bytes, now: float) -> None:
        """Reader thread: bytes to disk queue, decoder, samples to disk queue."""
        self.recorder.put_raw(data, now - self.t_start)
        with self.lock:
            rows = self.stream.feed(data, now - self.t_start)
        self.recorder.put_rows(rows)

    def snapshot(self, reader: PortReader) -> dict[str, Any]:
        with self.lock:
            s = self.stream
            stats, gaps = s.stats(), s.gaps()
            last = s.last_row
            drift = s.receiver.drift()
            cal = s.calibration
        outages = [
            {"t_s": o["start_pc"] - self.t_start, "duration_s": o["duration_s"], "reason": o["reason"]}
            for o in reader.outages
        ]
        return {
            "elapsed_s": time.monotonic() - self.t_start,
            "samples": stats["samples_out"] + stats["samples_pending_calibration"],
            "frames": stats["decoder"]["frames_ok"],
            "lost_samples": stats["receiver"]["samples_lost"],
            "bad_frames": _bad(stats),
            "angles_rad": None if last is None else last[1:],
            "meta": {
                "link_stats": {**stats, "port_bytes_read": reader.stats()["bytes_read"]},
                "gaps": gaps,
                "link_outages": outages,
                "clock": drift,
                "calibration": None if cal is None else cal.to_dict(),
            },
        }


def _bad(stats: dict[str, Any]) -> int:
    d = stats["decoder"]
    return d["bad_checksum"] + d["bad_escape"] + d["truncated"] + d["too_long"] + d.get("short", 0)


def capture_session(
    port: str,
    out_dir: str | Path,
    *,
    baud: int = 115200,
    api_mode: int = 2,
    duration_s: float | None = None,
    patient_id: str | None = None,
    exercise: str | None = None,
    body: dict[str, float] | None = None,
    calibration: Calibration | str | Path | None = None,
    still_s: float | None = None,
    reconnect: bool = False,
    config: dict[str, Any] | str | Path | None = None,
    live: LiveView | bool | None = None,
    stop: Callable[[], bool] | None = None,
    extra_meta: dict[str, Any] | None = None,
    write_delay_s: float = 0.0,
    on_started: Callable[[], None] | None = None,
) -> CaptureSummary:
    """Record a session from the brace on a serial port.

    Parameters
    ----------
    port, baud, api_mode
        The coordinator's serial port and its settings.
    out_dir
        Session directory (see :func:`elltio.capture.recorder.prepare_session_dir`:
        an existing session is never overwritten, a partial one is recovered).
    duration_s
        Stop after this many wall-clock seconds (default: Ctrl-C or ``stop``).
    patient_id, exercise, body
        Pseudonymous patient ID, exercise name, body parameters (Table 1, SI).
    calibration
        A calibration (or its file) instead of calibrating from the first ``still_s`` s.
    still_s
        Length of the still window (default: ``[calibration] still_seconds``).
    reconnect
        Wait for a vanished port and continue the same session.
    config
        A configuration (:func:`elltio.capture.config.load_config` output) or a clinic TOML file.
    live
        A :class:`LiveView`, or True/False (default: a live view when stdout is a terminal).
    stop
        Polled about 4 times a second; the capture ends cleanly when it returns True.
    extra_meta
        More ``session.json`` fields (e.g. ``synthetic``).
    write_delay_s
        Tests only: a deliberately slow disk.
    on_started
        Called once the port is open and the reader runs (pyserial flushes the
        input when it opens a port: a simulator starts here).

    Raises
    ------
    LinkError
        The port cannot be opened, or vanished (without ``reconnect``); in the
        latter case everything received is on disk and the message says where.
    CalibrationError
        The leg moved during the still window (raw.bin is kept).
    """
    cfg = config if isinstance(config, dict) else load_config(config)
    brace = cfg["brace"]
    joints = joint_configs(brace)
    settings = CalibrationSettings.from_config(brace, still_s)
    if isinstance(calibration, (str, Path)):
        calibration = load_calibration(calibration)
    if patient_id is not None:
        validate_patient_id(patient_id, "--patient")
    if exercise is not None:
        validate_exercise(exercise, "--exercise")
    body = check_body(body)
    directory, recovered = prepare_session_dir(out_dir, patient_id, exercise)
    meta = {
        "patient_id": patient_id, "exercise": exercise, "body": body,
        "brace": _brace_meta(brace, port, baud, api_mode),
        "calibration_settings": dataclasses.asdict(settings),
        "calibration": None if calibration is None else calibration.to_dict(),
        **(extra_meta or {}),
    }
    max_len = int(brace.get("link", {}).get("max_frame_length", 256))
    stream = SampleStream(api_mode, joints, settings, calibration, max_len)
    recorder = SessionRecorder(directory, meta, write_delay_s=write_delay_s)
    state = _Capture(stream, recorder)
    reader = PortReader(port, state.on_data, baud=baud, reconnect=reconnect)
    reader.serial = open_port(port, baud, reader.read_timeout_s)  # fails before any directory exists
    reader.connected.set()
    try:
        recorder.open()
    except BaseException:
        reader._close()
        raise
    state.t_start = time.monotonic()
    reader.start()
    if on_started is not None:
        on_started()
    view = live if isinstance(live, LiveView) else LiveView(interactive=live)
    stopped = _watch(state, reader, view, duration_s, stop)
    return _finish(state, reader, view, stopped, recovered)


def _watch(state: _Capture, reader: PortReader, view: LiveView, duration_s: float | None, stop: Callable[[], bool] | None) -> str:
    """Caller's thread: wait for the end, refresh the view and session.json."""
    last_meta = 0.0
    try:
        while True:
            now = time.monotonic()
            if reader.stopped.is_set():
                if reader.vanished:
                    return "port vanished"
                return "error" if reader.error is not None else "reader stopped"
            if state.recorder.error is not None:
                return "disk error"
            if duration_s is not None and now - state.t_start >= duration_s:
                return "duration"
            if stop is not None and stop():
                return "end of stream"
            snap = state.snapshot(reader)
            view.update(snap, now)
            if now - last_meta >= META_EVERY_S:
                state.recorder.update_meta(**snap["meta"])
                last_meta = now
            reader.stopped.wait(REFRESH_S)
    except KeyboardInterrupt:
        return "interrupted (Ctrl-C)"


def _finish(state: _Capture, reader: PortReader, view: LiveView, stopped: str, recovered: list[Path]) -> CaptureSummary:
    reader.stop()
    error: BaseException | None = reader.error
    try:
        with state.lock:
            rows = state.stream.finish() if error is None or isinstance(error, LinkError) else []
        state.recorder.put_rows(rows)
    except CalibrationError as exc:
        error = exc
    snap = state.snapshot(reader)
    meta = snap["meta"]
    meta["stopped"] = stopped
    if error is not None:
        meta["error"] = str(error)
    final = state.recorder.close(**meta)
    summary = _summary(state, snap, final, stopped, recovered, error)
    view.close(summary.text())
    if isinstance(error, LinkError):
        raise LinkError(
            f"{error}; capture stopped after {summary.wall_seconds:.1f} s. Everything received is on disk: "
            f"{summary.samples} samples in {summary.directory}"
        ) from error
    if error is not None:
        raise error
    return summary


def _summary(state: _Capture, snap: dict[str, Any], final: dict[str, Any], stopped: str, recovered: list[Path], error: BaseException | None) -> CaptureSummary:
    stats = snap["meta"]["link_stats"]
    rec, dec = stats["receiver"], stats["decoder"]
    last = state.stream.last_row
    cal = state.stream.calibration
    return CaptureSummary(
        directory=state.recorder.directory,
        samples=int(final["samples_written"]),
        brace_seconds=0.0 if last is None else last[0],
        wall_seconds=snap["elapsed_s"],
        frames_ok=dec["frames_ok"], bad_frames=_bad(stats), junk_bytes=dec["junk_bytes"],
        samples_lost=rec["samples_lost"], packets_lost=rec["packets_lost"],
        duplicates=rec["duplicates"], late=rec["late"],
        gaps=snap["meta"]["gaps"], outages=snap["meta"]["link_outages"], stopped=stopped,
        zero_count=None if cal is None else dict(cal.zero_count),
        drift_ppm=_drift_ppm(final, snap["meta"]["clock"]), recovered=recovered,
        error=None if error is None else str(error), time_backwards=rec["time_backwards"],
    )


def _drift_ppm(meta: dict[str, Any], clock: dict[str, Any]) -> float | None:
    """The brace clock's drift, or None for a simulator faster than real time (nothing to read)."""
    simulator = meta.get("simulator") or {}
    if simulator.get("speed", 1.0) != 1.0:
        return None
    return clock.get("drift_ppm")


def capture_simulated(
    out_dir: str | Path,
    *,
    exercise: str = "exercise1",
    speed: float = 20.0,
    duration_s: float | None = None,
    faults: Any = None,
    seed: int = 0,
    api_mode: int = 2,
    simulator: Any = None,
    sim_options: dict[str, Any] | None = None,
    **kwargs: Any,
) -> CaptureSummary:
    """Capture the built-in brace simulator, run in-process on a real pty, through pyserial.

    Parameters
    ----------
    out_dir
        Session directory, as for :func:`capture_session`.
    exercise, duration_s, seed
        The demonstration: the paper's exercise, seconds of motion after the
        simulator's still pre-roll (brace time), seed of the human variability.
    speed
        Speed factor of the brace clock (20: twenty times real time).
    faults
        A :class:`elltio.capture.simulator.Faults` or a dict of its fields.
    simulator
        A ready :class:`elltio.capture.simulator.BraceSimulator` (not started) instead.
    sim_options
        More :class:`elltio.capture.simulator.SimulatorOptions` fields.
    kwargs
        Passed to :func:`capture_session` (``duration_s`` there is wall time:
        here the capture ends when the simulator has sent everything).
    """
    from elltio.capture.simoptions import check_speed
    from elltio.capture.simulator import BraceSimulator, Faults

    if simulator is None:
        check_speed(speed)  # before the line rate is derived from it
        if isinstance(faults, dict):
            faults = Faults(**faults)
        opts = dict(sim_options or {}, speed=speed, api_mode=api_mode, seed=seed)
        # The simulated line runs at the speed factor too (115200 baud x speed), so that
        # a speed-up is not silently capped by the line rate (a 5-sample frame every 50 ms
        # fills 16 % of 115200 baud: beyond about 6x real time the line would be the limit).
        opts.setdefault("baud", int(115200 * max(1.0, speed)))
        if faults is not None:
            opts["faults"] = faults
        simulator = BraceSimulator.from_exercise(exercise, duration_s, **opts)
    sim = simulator
    api_mode = sim.options.api_mode
    extra = {
        "synthetic": True,
        "simulator": {"exercise": exercise, "speed": sim.options.speed, "seed": sim.options.seed,
                      "faults": dataclasses.asdict(sim.options.faults)},
        **kwargs.pop("extra_meta", {}),
    }
    kwargs.setdefault("exercise", exercise)
    try:
        return capture_session(
            sim.port, out_dir, baud=sim.options.baud or 115200, api_mode=api_mode,
            stop=lambda: sim.done.is_set() and _pty_drained(sim), on_started=sim.start,
            extra_meta=extra, **kwargs,
        )
    finally:
        sim.stop()


def _pty_drained(sim: Any) -> bool:
    """Whether the simulator's pty holds no unread byte (``FIONREAD`` on the slave side)."""
    import fcntl
    import struct
    import termios

    if sim.injected.get("disconnected"):
        return False  # the port vanished: the reader reports it
    try:
        raw = fcntl.ioctl(sim._slave, termios.FIONREAD, b"\0\0\0\0")
    except OSError:
        return True
    return struct.unpack("i", raw)[0] == 0
