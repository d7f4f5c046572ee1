"""The session directory writer: crash-safe, and never in the reader's way.

A :class:`SessionRecorder` owns a writer thread. The reader hands it bytes and
samples through a queue (``put_raw``, ``put_rows``: never blocking), and the
writer appends them to ``raw.bin`` and ``samples.csv``, flushes and fsyncs
both at least every ``sync_s`` (0.5 s), and rewrites ``session.json``
atomically with the latest statistics and gaps. ``session.json`` says
``"partial": true`` until :meth:`SessionRecorder.close` ends the session
cleanly, so a capture killed with SIGKILL leaves a readable session missing
at most its last second; :func:`recover_session` marks it recovered and cuts
a torn last CSV line. A lock file (``flock``, released by the kernel when the
process dies) tells a live session from a dead one.

``session.json`` of a capture holds: ``schema_version``, ``format``,
``patient_id`` (pseudonymous), ``exercise``, ``body`` (Table 1 parameters, SI:
``height_m``, ``mass_kg``, ...), ``brace`` (link settings and per-joint
counts_per_rev, gear_ratio, sign, zero_count), ``calibration_settings`` and
``calibration`` (zero counts, motion during the still window in degrees),
``start_utc``/``end_utc``, ``partial``, ``samples_written``,
``raw_bytes_written``, ``link_stats`` (decoder and receiver counters),
``gaps`` (``t_s``, ``duration_s``, ``samples_missing``, ``packets_lost``,
``kind``), ``link_outages``, ``clock`` (brace clock drift against the PC),
``stopped`` (why it ended), ``error`` and ``recovered`` when relevant,
``synthetic`` and ``simulator`` for simulated captures; ``brace_address`` (the
bound brace) and ``epochs`` (one per brace epoch: start on the session clock,
calibration, samples written), ``link_stats.sources`` (every source heard).
"""

from __future__ import annotations

import copy
import fcntl
import json
import os
import queue
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from elltio.capture.errors import SessionError
from elltio.capture.files import open_private, private_mkdir, read_json
from elltio.capture.names import check_names
from elltio.capture.session import SCHEMA_VERSION, atomic_write_text
from elltio.capture.stream import CSV_HEADER, Row, format_rows

BODY_KEYS = ("height_m", "mass_kg", "knee_height_m", "hip_height_m", "foot_length_m", "foot_width_m", "waist_diameter_m")
LOCK_NAME = ".capture.lock"
#: PC arrival times of the bytes in raw.bin: offset of a chunk in raw.bin, PC seconds from the start.
ARRIVALS_NAME = "arrivals.csv"
ARRIVALS_HEADER = "raw_offset,pc_s\n"
SESSION_FILES = ("session.json", "samples.csv", "raw.bin")


def utc_now() -> str:
    """Current UTC time, ISO 8601 with a ``Z``."""
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def check_body(body: dict[str, Any] | None) -> dict[str, float]:
    """Validate the body parameters of the paper's Table 1 (SI units, all optional).

    Raises
    ------
    SessionError
        An unknown key, or a value that is not a positive number.
    """
    out: dict[str, float] = {}
    for key, value in (body or {}).items():
        if key not in BODY_KEYS:
            raise SessionError(f"body parameter {key!r}: expected one of {list(BODY_KEYS)}")
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise SessionError(f"body parameter {key!r}: expected a number, got {value!r}") from exc
        if not v > 0:
            raise SessionError(f"body parameter {key!r}: expected a positive number, got {value!r}")
        out[key] = v
    return out


def _locked(directory: Path) -> bool:
    lock = directory / LOCK_NAME
    if not lock.exists():
        return False
    with open(lock, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


def _truncate_torn_line(csv: Path) -> int:
    """Cut a last line that lacks its newline; return the bytes removed."""
    if not csv.exists():
        return 0
    data = csv.read_bytes()
    if not data or data.endswith(b"\n"):
        return 0
    keep = data.rfind(b"\n") + 1
    with open(csv, "r+b") as fh:
        fh.truncate(keep)
        os.fsync(fh.fileno())
    return len(data) - keep


def _restore_from_raw(directory: Path) -> tuple[int, str | None, Any]:
    """Append the samples that ``raw.bin`` holds beyond ``samples.csv`` (never rewrites a byte).

    The live capture and :mod:`elltio.capture.replay` share one pure decoding, so the
    CSV on disk is a prefix of ``raw.bin`` decoded again; only the missing end
    is appended. Returns the rows appended, why nothing could be (or None), and
    the stream that decoded ``raw.bin`` (None when it could not).
    """
    from elltio.capture.replay import decode_session_raw  # replay imports this module

    csv = directory / "samples.csv"
    if not (directory / "raw.bin").exists() or not csv.exists():
        return 0, "raw.bin or samples.csv missing", None
    try:
        text, stream, _ = decode_session_raw(directory / "raw.bin")
    except (ValueError, OSError) as exc:
        return 0, str(exc), None
    on_disk = csv.read_bytes()
    full = text.encode()
    if not full.startswith(on_disk):
        return 0, "samples.csv is not a prefix of raw.bin decoded again", None
    with open(csv, "ab") as fh:
        fh.write(full[len(on_disk):])
        os.fsync(fh.fileno())
    return full.count(b"\n") - on_disk.count(b"\n"), None, stream


def recover_session(directory: str | Path) -> dict[str, Any] | None:
    """Recover a session left partial by a dead capture: its files completed, ``session.json`` rewritten.

    A torn last CSV line is cut, then the samples ``raw.bin`` holds beyond
    ``samples.csv`` are appended (decoded exactly as the live capture would
    have), and ``session.json`` is rewritten from what is on disk: samples and
    bytes written, calibration, brace, epochs, gaps, link statistics, clock.
    Nothing is deleted; ``recovered`` says what was done, ``partial`` stays true.

    Returns the updated metadata, or None when there is nothing to recover
    (no session, a cleanly closed one, or one already recovered).

    Raises
    ------
    SessionError
        When a live capture still holds the session.
    """
    from elltio.capture.stream import stream_meta

    directory = Path(directory)
    meta_path = directory / "session.json"
    if not meta_path.exists():
        return None
    try:
        meta = read_json(meta_path, "session.json")
    except SessionError as exc:
        raise SessionError(f"{exc}; left untouched") from exc
    if not isinstance(meta, dict):
        raise SessionError(f"{meta_path}: expected a JSON object, got {type(meta).__name__}; left untouched")
    if not meta.get("partial") or meta.get("recovered"):
        return None
    if _locked(directory):
        raise SessionError(f"{directory}: a capture is still writing this session")
    cut = _truncate_torn_line(directory / "samples.csv")
    csv = directory / "samples.csv"
    restored, why, stream = _restore_from_raw(directory)
    rows = max(0, csv.read_bytes().count(b"\n") - 1) if csv.exists() else 0
    raw = directory / "raw.bin"
    if stream is not None:
        meta.update(stream_meta(stream), clock=stream.receiver.drift())
    meta["samples_written"] = rows
    meta["raw_bytes_written"] = raw.stat().st_size if raw.exists() else 0
    meta["recovered"] = {
        "at_utc": utc_now(),
        "samples_on_disk": rows,
        "samples_restored_from_raw": restored,
        "raw_bytes_on_disk": meta["raw_bytes_written"],
        "torn_bytes_cut": cut,
        "note": "the capture ended abnormally (killed or crashed); its last second may be missing; "
        + ("session.json rewritten from samples.csv and raw.bin as they are on disk" if stream is not None
           else f"raw.bin not decoded again ({why}): only the sample and byte counts rewritten"),
    }
    meta["partial"] = True
    atomic_write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    return meta


def _holds_session(directory: Path) -> bool:
    return any((directory / name).exists() for name in SESSION_FILES)


def _fresh_name(base: Path) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    candidate = base.parent / f"{base.name}-{stamp}"
    k = 2
    while candidate.exists():
        candidate = base.parent / f"{base.name}-{stamp}-{k}"
        k += 1
    return candidate


def check_writable(out: Path) -> None:
    """Refuse an output place where a session cannot be written, before anything is created.

    Raises
    ------
    SessionError
        The nearest existing folder of ``out`` is not a folder, or cannot be written to
        (read-only, another user's, a read-only file system).
    """
    here = Path(out).absolute()
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise SessionError(f"--out {out}: {here} is not a directory")
    if not os.access(here, os.W_OK | os.X_OK, effective_ids=os.access in os.supports_effective_ids):
        raise SessionError(f"--out {out}: cannot write there ({here} is read-only for this user); "
                           "choose another directory")


def prepare_session_dir(
    out: str | Path, patient_id: str | None = None, exercise: str | None = None
) -> tuple[Path, list[Path]]:
    """Choose the directory of a new session without ever overwriting one.

    - ``out`` missing or empty: the session goes there.
    - ``out`` holds a session: it is recovered if a dead capture left it
      partial, and the new session goes to ``<out>-<UTC timestamp>`` beside it.
    - ``out`` is a folder of other things (a folder of sessions): partial
      sessions in it are recovered, the new one is ``out/<patient>-<exercise>-<UTC timestamp>``.

    Returns
    -------
    directory, recovered
        The new session's directory (not yet created) and the sessions recovered.
    """
    out = Path(out)
    recovered: list[Path] = []
    if out.exists() and not out.is_dir():
        raise SessionError(f"--out {out}: exists and is not a directory")
    check_writable(out)
    if not out.exists() or not any(out.iterdir()):
        return out, recovered
    if _holds_session(out):
        check_writable(out.parent)  # the new session goes beside it
        if recover_session(out) is not None:
            recovered.append(out)
        return _fresh_name(out), recovered
    for child in sorted(p for p in out.iterdir() if p.is_dir()):
        try:
            if recover_session(child) is not None:
                recovered.append(child)
        except SessionError:
            continue  # live or unreadable: not ours to touch
    check_names({"patient_id": patient_id, "exercise": exercise}, str(out))  # they become a folder name
    name = "-".join(x for x in (patient_id or "session", exercise) if x)
    return _fresh_name(out / name), recovered


class SessionRecorder:
    """Write one session directory from a writer thread (see the module doc).

    Parameters
    ----------
    directory
        The session directory: created; refused if it already holds a session.
    meta
        Initial ``session.json`` content (patient_id, exercise, body, brace, ...).
    sync_s
        Longest time between two fsyncs of the data files.
    write_delay_s
        Added before each write (tests: a deliberately slow disk).
    """

    def __init__(self, directory: str | Path, meta: dict[str, Any], *, sync_s: float = 0.5, write_delay_s: float = 0.0) -> None:
        self.directory = Path(directory)
        if self.directory.exists() and _holds_session(self.directory):
            raise SessionError(f"{self.directory}: already holds a session; recorded data is never overwritten")
        check_names(meta, str(self.directory / "session.json"))
        self.meta = {"schema_version": SCHEMA_VERSION, "format": "elltio-session", **copy.deepcopy(meta)}
        self.meta.setdefault("start_utc", utc_now())
        self.meta.update(partial=True, samples_written=0, raw_bytes_written=0)
        self.sync_s, self.write_delay_s = sync_s, write_delay_s
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._meta_update: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.max_queue = 0

    def open(self) -> "SessionRecorder":
        """Create the directory and files, take the lock, start the writer thread."""
        private_mkdir(self.directory)
        self._lock_fh = open_private(self.directory / LOCK_NAME, "a")
        fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._raw = open_private(self.directory / "raw.bin", "ab", buffering=0)
        self._csv = open_private(self.directory / "samples.csv", "ab", buffering=0)
        self._csv.write(CSV_HEADER.encode())
        self._arrivals = open_private(self.directory / ARRIVALS_NAME, "ab", buffering=0)
        self._arrivals.write(ARRIVALS_HEADER.encode())
        self._write_meta()
        self._thread = threading.Thread(target=self._run, name="elltio-writer", daemon=True)
        self._thread.start()
        return self

    # ---------------------------------------------------------------- reader side (never blocks)
    def put_raw(self, data: bytes, pc_time_s: float | None = None) -> None:
        """Queue bytes read from the port for ``raw.bin``, with the PC time they arrived.

        ``arrivals.csv`` gets one line per chunk: its offset in ``raw.bin`` and that PC
        time (seconds from the capture's start), so the PC clock stays beside the brace's
        for every packet (the samples themselves are timed by the brace clock).
        """
        self._q.put(("raw", (data, pc_time_s)))

    def put_rows(self, rows: list[Row]) -> None:
        """Queue samples for ``samples.csv``."""
        if rows:
            self._q.put(("rows", rows))

    def update_meta(self, **fields: Any) -> None:
        """Fields to merge into ``session.json`` at the next sync."""
        with self._lock:
            self._meta_update = {**(self._meta_update or {}), **copy.deepcopy(fields)}

    # ---------------------------------------------------------------- writer thread
    def _run(self) -> None:
        last_sync = time.monotonic()
        stop = False
        try:
            while not stop:
                raw, rows, arrivals = bytearray(), [], []
                try:
                    item = self._q.get(timeout=self.sync_s / 2)
                    while True:
                        if item is None:
                            stop = True
                            break
                        kind, payload = item
                        if kind == "raw":
                            data, pc = payload
                            if pc is not None and data:
                                arrivals.append((self.meta["raw_bytes_written"] + len(raw), pc))
                            raw.extend(data)
                        else:
                            rows.extend(payload)
                        item = self._q.get_nowait()
                except queue.Empty:
                    pass
                self.max_queue = max(self.max_queue, self._q.qsize())
                self._write(raw, rows, arrivals)
                if stop or time.monotonic() - last_sync >= self.sync_s:
                    self._sync()
                    last_sync = time.monotonic()
        except BaseException as exc:  # noqa: BLE001 - reported by close()
            self.error = exc

    def _write(self, raw: bytearray, rows: list[Row], arrivals: list[tuple[int, float]] = ()) -> None:
        if not raw and not rows:
            return
        if self.write_delay_s:
            time.sleep(self.write_delay_s)
        if arrivals:
            self._arrivals.write("".join(f"{o},{t:.6f}\n" for o, t in arrivals).encode())
        if raw:
            self._raw.write(raw)
            self.meta["raw_bytes_written"] += len(raw)
        if rows:
            self._csv.write(format_rows(rows).encode())
            self.meta["samples_written"] += len(rows)

    def _sync(self) -> None:
        os.fsync(self._raw.fileno())
        os.fsync(self._csv.fileno())
        os.fsync(self._arrivals.fileno())
        with self._lock:
            update, self._meta_update = self._meta_update, None
        if update:
            self.meta.update(update)
        self._write_meta()

    def _write_meta(self) -> None:
        atomic_write_text(self.directory / "session.json", json.dumps(self.meta, indent=2) + "\n")

    def close(self, **final: Any) -> dict[str, Any]:
        """Drain the queue, write everything, mark the session complete (``partial: false``).

        Raises
        ------
        OSError
            When the writer thread failed (the disk); the session stays partial.
        """
        if self._thread is not None:
            self._q.put(None)
            self._thread.join()
        if self.error is not None:
            raise self.error
        with self._lock:
            self.meta.update(self._meta_update or {}, **copy.deepcopy(final))
            self._meta_update = None
        self.meta["partial"] = bool(final.get("partial", False))
        self.meta["end_utc"] = utc_now()
        self._raw.close()
        self._csv.close()
        self._arrivals.close()
        self._write_meta()
        fcntl.flock(self._lock_fh, fcntl.LOCK_UN)
        self._lock_fh.close()
        (self.directory / LOCK_NAME).unlink(missing_ok=True)
        return self.meta
