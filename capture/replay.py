"""Decode a session's ``raw.bin`` again: bit for bit the same ``samples.csv`` as the live capture.

The live capture and the replay share one pure function of the bytes and of
the PC arrival time of each chunk, :class:`~elltio.capture.stream.SampleStream`
(decoder, brace binding, receiver, calibration of each brace epoch), and one
formatting, :func:`~elltio.capture.stream.format_rows`. The replay feeds
``raw.bin`` in the chunks ``arrivals.csv`` recorded, with their PC times (they
place a brace restart on the session clock); only the port reading is the
live capture's own. ``brace`` selects another brace of the recording.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from elltio.capture.calibration import Calibration, CalibrationSettings, calibration_from_dict, load_calibration
from elltio.capture.config import load_config
from elltio.capture.errors import SessionError
from elltio.capture.receiver import JointConfig, joint_configs
from elltio.capture.files import private_mkdir
from elltio.capture.recorder import ARRIVALS_NAME, prepare_session_dir
from elltio.capture.session import SCHEMA_VERSION, atomic_write_text, read_meta
from elltio.capture.sources import parse_address
from elltio.capture.stream import CSV_HEADER, SampleStream, format_rows, stream_meta

CHUNK = 4096
Arrivals = list[tuple[int, float]]


def read_arrivals(path: str | Path) -> Arrivals | None:
    """``arrivals.csv`` as (offset in raw.bin, PC seconds) pairs; None when there is none.

    Raises
    ------
    SessionError
        A line that is not two numbers, or offsets that go back.
    """
    path = Path(path)
    if not path.exists():
        return None
    out: Arrivals = []
    for k, line in enumerate(path.read_text(encoding="utf-8").splitlines()[1:], start=2):
        if not line.strip():
            continue
        try:
            offset, pc = line.split(",")
            out.append((int(offset), float(pc)))
        except ValueError as exc:
            raise SessionError(f"{path}: line {k}: expected raw_offset,pc_s numbers, got {line!r}") from exc
        if len(out) > 1 and out[-1][0] < out[-2][0]:
            raise SessionError(f"{path}: line {k}: raw_offset {out[-1][0]} goes back (after {out[-2][0]})")
    return out


def _chunks(data: bytes, arrivals: Arrivals | None):
    """The chunks the live capture read (with their PC times), else fixed pieces without a time."""
    if not arrivals:
        for k in range(0, len(data), CHUNK):
            yield data[k : k + CHUNK], None
        return
    if arrivals[0][0] > 0:
        yield data[: arrivals[0][0]], None
    ends = [o for o, _ in arrivals[1:]] + [len(data)]
    for (start, pc), end in zip(arrivals, ends):
        if start < len(data):
            yield data[start : min(end, len(data))], pc


def decode_raw(
    data: bytes,
    *,
    api_mode: int = 2,
    joints: dict[str, JointConfig] | None = None,
    settings: CalibrationSettings | None = None,
    calibration: Calibration | None = None,
    max_length: int = 256,
    arrivals: Arrivals | None = None,
    brace: str | None = None,
    pc_scale: float = 1.0,
) -> tuple[str, SampleStream]:
    """The samples CSV text (header included) of a byte stream, and the stream that decoded it."""
    stream = SampleStream(api_mode, joints, settings, calibration, max_length, brace, pc_scale)
    parts = [CSV_HEADER]
    for chunk, pc in _chunks(data, arrivals):
        parts.append(format_rows(stream.feed(chunk, pc)))
    parts.append(format_rows(stream.finish()))
    return "".join(parts), stream


def _session_settings(meta: dict[str, Any], where: str) -> dict[str, Any]:
    """Decoding settings recorded in a session.json (api mode, joints, calibration)."""
    try:
        brace = meta.get("brace", {})
        joints = {j: JointConfig(**c) for j, c in brace["joints"].items()}
        settings = CalibrationSettings(**meta["calibration_settings"])
        api_mode = int(brace.get("link", {}).get("api_mode", 2))
        max_length = int(brace.get("link", {}).get("max_frame_length", 256))
    except (KeyError, TypeError, ValueError) as exc:
        raise SessionError(f"{where}: brace/calibration settings missing or malformed ({exc})") from exc
    return {"joints": joints, "settings": settings, "api_mode": api_mode, "max_length": max_length}


def decode_session_raw(
    raw_bin: str | Path,
    *,
    calibration: Calibration | str | Path | None = None,
    api_mode: int | None = None,
    config: dict[str, Any] | str | Path | None = None,
    brace: str | None = None,
) -> tuple[str, SampleStream, dict[str, Any]]:
    """Decode a session's ``raw.bin`` with the settings its ``session.json`` recorded.

    Returns the samples CSV text, the stream that decoded it and the recorded metadata
    (empty without a ``session.json``: the configuration's settings are used). The
    brace is the one the session recorded unless ``brace`` names another.
    """
    raw_bin = Path(raw_bin)
    try:
        data = raw_bin.read_bytes()
    except FileNotFoundError as exc:
        raise SessionError(f"{raw_bin}: file not found") from exc
    meta_path = raw_bin.parent / "session.json"
    meta: dict[str, Any] = {}
    if meta_path.exists():
        meta = read_meta(raw_bin.parent)  # bounded, names checked: they may become a folder name
        opts = _session_settings(meta, str(meta_path))
        recorded_cal = meta.get("calibration") or None
        recorded_brace = meta.get("brace_address")
        same_brace = brace is None or recorded_brace is None or parse_address(brace) == recorded_brace
        brace = brace if brace is not None else recorded_brace
        if calibration is None and recorded_cal and recorded_cal.get("source") != "capture" and same_brace:
            # a calibration given to the capture is used again; one made from the
            # capture's own still window is made again, identically
            calibration = calibration_from_dict(recorded_cal, str(meta_path))
    else:
        brace = (config if isinstance(config, dict) else load_config(config))["brace"]
        link = brace.get("link", {})
        opts = {
            "joints": joint_configs(brace), "settings": CalibrationSettings.from_config(brace),
            "api_mode": int(link.get("api_mode", 2)), "max_length": int(link.get("max_frame_length", 256)),
        }
    if isinstance(calibration, (str, Path)):
        calibration = load_calibration(calibration)
    if api_mode is not None:
        opts["api_mode"] = api_mode
    arrivals = read_arrivals(raw_bin.parent / ARRIVALS_NAME)
    scale = float((meta.get("simulator") or {}).get("speed", 1.0))
    csv, stream = decode_raw(data, calibration=calibration, arrivals=arrivals, brace=brace, pc_scale=scale, **opts)
    return csv, stream, meta


def replay(
    raw_bin: str | Path,
    out_dir: str | Path,
    *,
    calibration: Calibration | str | Path | None = None,
    api_mode: int | None = None,
    config: dict[str, Any] | str | Path | None = None,
    brace: str | None = None,
) -> Path:
    """Decode ``raw.bin`` again into a new session directory.

    The decoding settings come from the ``session.json`` beside ``raw.bin``
    (api mode, joints, calibration settings; a calibration given to the
    capture is used again), else from the configuration.

    Parameters
    ----------
    raw_bin
        A session's ``raw.bin``.
    out_dir
        The new session directory (never overwrites one; see
        :func:`elltio.capture.recorder.prepare_session_dir`).
    calibration
        A calibration (or file) to use instead.
    api_mode
        Override the API mode.
    brace
        Record this brace (source address) instead of the one the capture bound.

    Returns
    -------
    Path
        The directory written.
    """
    raw_bin = Path(raw_bin)
    csv, stream, meta = decode_session_raw(raw_bin, calibration=calibration, api_mode=api_mode, config=config,
                                           brace=brace)
    if stream.rows_out == 0:
        dec = stream.stats()["decoder"]
        raise SessionError(
            f"{raw_bin}: no sample decoded from {dec['bytes_in']} bytes ({dec['rx_frames']} receive frames, "
            f"{dec['bad_checksum']} bad checksums, {dec['junk_bytes']} junk bytes); expected brace "
            "packets: is --api-mode right (1 unescaped, 2 escaped)?"
        )
    directory, _ = prepare_session_dir(out_dir, meta.get("patient_id"), meta.get("exercise"))
    out_meta = {
        **{k: v for k, v in meta.items() if k not in ("recovered", "samples_written", "raw_bytes_written")},
        "schema_version": SCHEMA_VERSION,
        "replayed_from": str(raw_bin),
        "partial": False,
        "samples_written": stream.rows_out,
        **stream_meta(stream),
    }
    private_mkdir(directory)
    atomic_write_text(directory / "samples.csv", csv)
    atomic_write_text(directory / "session.json", json.dumps(out_meta, indent=2) + "\n")
    return directory
