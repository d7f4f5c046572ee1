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
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable

from elltio.capture.calibration import Calibration, CalibrationSettings, load_calibration
from elltio.capture.config import load_config
from elltio.capture.errors import CalibrationError, ConfigError, LinkError
from elltio.capture.link import PortReader, check_baud, open_port
from elltio.capture.live import LiveView
from elltio.capture.monitor import LinkMonitor
from elltio.capture.recorder import SessionRecorder, check_body, prepare_session_dir
from elltio.capture.receiver import joint_configs
from elltio.capture.names import validate_exercise, validate_patient_id
from elltio.capture.sources import parse_address
from elltio.capture.stopsignals import StopSignal, raise_stop, set_stop_signals
from elltio.capture.stream import SampleStream, stream_meta
from elltio.capture.summary import CaptureSummary, build_summary

REFRESH_S = 0.05  # the watcher hands a snapshot to the views 20 times a second (the web view needs >= 10 Hz of new data)
META_EVERY_S = 0.5


def _brace_meta(brace: dict[str, Any], port: str, baud: int, api_mode: int) -> dict[str, Any]:
    joints = {j: dataclasses.asdict(c) for j, c in joint_configs(brace).items()}
    return {"link": {**brace.get("link", {}), "port": port, "baud": baud, "api_mode": api_mode}, "joints": joints}


class _Capture:
    """The state shared by the threads of one capture."""

    def __init__(self, stream: SampleStream, recorder: SessionRecorder) -> None:
        self.stream, self.recorder = stream, recorder
        self.lock = threading.Lock()
        self.t_start = time.monotonic()
        self.monitor = LinkMonitor(self.t_start)

    def start(self) -> None:
        """The clock of the session starts now."""
        self.t_start = self.monitor.t_start = time.monotonic()

    def on_data(self, data: bytes, now: float) -> None:
        """Reader thread: bytes to disk queue, decoder, samples to disk queue.

        The PC time is rounded to the microsecond as ``arrivals.csv`` keeps it,
        so that a replay feeds the stream exactly the same times.
        """
        pc = round(now - self.t_start, 6)
        self.recorder.put_raw(data, pc)
        with self.lock:
            try:
                rows = self.stream.feed(data, pc)
            finally:
                self.monitor.update(now, self.stream)
        self.recorder.put_rows(rows)

    def snapshot(self, reader: PortReader) -> dict[str, Any]:
        """The live view's snapshot (see :mod:`elltio.capture.live`) and the session.json fields."""
        now = time.monotonic()
        with self.lock:
            s = self.stream
            stats = s.stats()
            meta = stream_meta(s)
            last = s.last_row
            link = self.monitor.snapshot(now, s)
            meta["clock"] = s.receiver.drift()
        outages = [
            {"t_s": o["start_pc"] - self.t_start, "duration_s": o["duration_s"], "reason": o["reason"]}
            for o in reader.outages
        ]
        meta["link_stats"]["port_bytes_read"] = reader.stats()["bytes_read"]
        meta["link_outages"] = outages
        return {
            "elapsed_s": now - self.t_start,
            "samples": stats["samples_out"] + stats["samples_pending_calibration"],
            "frames": stats["decoder"]["frames_ok"],
            "bad_frames": _bad(stats),
            "angles_rad": None if last is None else last[1:],
            **link,
            "meta": meta,
        }


def _bad(stats: dict[str, Any]) -> int:
    d = stats["decoder"]
    return d["bad_checksum"] + d["bad_escape"] + d["truncated"] + d["too_long"] + d.get("short", 0)


def check_duration(duration_s: float | None) -> None:
    """``--duration``: None (until stopped), or a finite number of seconds > 0.

    Raises
    ------
    ConfigError
        Zero, negative, NaN or infinite.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"--duration {duration_s!r}: expected a finite number of seconds > 0")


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
    brace: str | None = None,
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
        A view (an object with ``update(snap)`` and ``close(summary)``, like
        :class:`LiveView`), or True/False (default: a live view when stdout is a terminal).
    stop
        Polled about 10 times a second; the capture ends cleanly when it returns True.
    extra_meta
        More ``session.json`` fields (e.g. ``synthetic``).
    write_delay_s
        Tests only: a deliberately slow disk.
    on_started
        Called once the port is open and the reader runs (pyserial flushes the
        input when it opens a port: a simulator starts here).
    brace
        The brace's source address (``--brace``); default: the first valid samples packet's.

    Ctrl-C, SIGTERM and SIGHUP (the terminal closed) end the capture cleanly.

    Raises
    ------
    LinkError
        The port cannot be opened, or vanished (without ``reconnect``); in the
        latter case everything received is on disk and the message says where.
    CalibrationError
        The leg moved during the still window, or the capture stopped inside it (raw.bin is kept).
    BraceConflictError
        Two braces during the calibration window and no ``brace`` (raw.bin is kept).
    ConfigError
        A baud rate the XBee cannot be set to, a duration that is not a finite number > 0.
    """
    check_baud(baud)
    check_duration(duration_s)
    cfg = config if isinstance(config, dict) else load_config(config)
    brace_cfg = cfg["brace"]
    joints = joint_configs(brace_cfg)
    settings = CalibrationSettings.from_config(brace_cfg, still_s)
    if isinstance(calibration, (str, Path)):
        calibration = load_calibration(calibration)
    if patient_id is not None:
        validate_patient_id(patient_id, "--patient")
    if exercise is not None:
        validate_exercise(exercise, "--exercise")
    body = check_body(body)
    bound = None if brace is None else parse_address(brace)
    directory, recovered = prepare_session_dir(out_dir, patient_id, exercise)
    meta = {
        "patient_id": patient_id, "exercise": exercise, "body": body,
        "brace": _brace_meta(brace_cfg, port, baud, api_mode),
        "brace_address": bound,
        "calibration_settings": dataclasses.asdict(settings),
        "calibration": None if calibration is None else calibration.to_dict(),
        **(extra_meta or {}),
    }
    max_len = int(brace_cfg.get("link", {}).get("max_frame_length", 256))
    scale = float((meta.get("simulator") or {}).get("speed", 1.0))  # brace s per PC s (replay reads it too)
    stream = SampleStream(api_mode, joints, settings, calibration, max_len, bound, scale)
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
    view = live if hasattr(live, "update") else LiveView(interactive=live)
    previous = set_stop_signals(raise_stop)
    try:
        state.start()
        reader.start()
        if on_started is not None:
            on_started()
        stopped = _watch(state, reader, view, duration_s, stop)
        set_stop_signals(signal.SIG_IGN)  # the session closes in well under a second: let nothing cut it
        return _finish(state, reader, view, stopped, recovered)
    finally:
        set_stop_signals(previous)


def _watch(state: _Capture, reader: PortReader, view: Any, duration_s: float | None, stop: Callable[[], bool] | None) -> str:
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
            _safe(view.update, snap)
            if now - last_meta >= META_EVERY_S:
                state.recorder.update_meta(**snap["meta"])
                last_meta = now
            reader.stopped.wait(REFRESH_S)
    except KeyboardInterrupt:
        return "interrupted (Ctrl-C)"
    except StopSignal as sig:
        return f"{'terminal closed' if str(sig) == 'SIGHUP' else 'terminated'} ({sig})"


def _safe(call: Callable[..., Any], *args: Any) -> None:
    """Draw the view; a terminal that went away (SIGHUP, a closed pipe) never stops the capture."""
    try:
        call(*args)
    except OSError:
        pass


def _finish(state: _Capture, reader: PortReader, view: Any, stopped: str, recovered: list[Path]) -> CaptureSummary:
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
    last = state.stream.last_row
    summary = build_summary(state.recorder.directory, snap, final, stopped, recovered, error,
                            None if last is None else last[0])
    _safe(view.close, summary.text())
    if isinstance(error, LinkError):
        raise LinkError(
            f"{error}; capture stopped after {summary.wall_seconds:.1f} s. Everything received is on disk: "
            f"{summary.samples} samples in {summary.directory}"
        ) from error
    if error is not None:
        raise error
    return summary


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

    check_duration(duration_s)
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
                      "line_baud": sim.options.baud,
                      "faults": dataclasses.asdict(sim.options.faults)},
        **kwargs.pop("extra_meta", {}),
    }
    kwargs.setdefault("exercise", exercise)
    try:
        return capture_session(
            sim.port, out_dir, baud=115200, api_mode=api_mode,  # a pty has no baud: the simulator paces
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
