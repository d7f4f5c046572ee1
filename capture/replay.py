"""Decode a session's ``raw.bin`` again: bit for bit the same ``samples.csv`` as the live capture.

The live capture and the replay share one pure function of the bytes,
:class:`~elltio.capture.stream.SampleStream` (decoder, receiver, calibration) and one
formatting, :func:`~elltio.capture.stream.format_rows`; only the port reading and
the PC arrival times (drift estimate) are the live capture's own.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from elltio.capture.calibration import Calibration, CalibrationSettings, calibration_from_dict, load_calibration
from elltio.capture.config import load_config
from elltio.capture.errors import SessionError
from elltio.capture.receiver import JointConfig, joint_configs
from elltio.capture.recorder import prepare_session_dir
from elltio.capture.files import private_mkdir
from elltio.capture.session import SCHEMA_VERSION, atomic_write_text, read_meta
from elltio.capture.stream import CSV_HEADER, SampleStream, format_rows

CHUNK = 4096


def decode_raw(
    data: bytes,
    *,
    api_mode: int = 2,
    joints: dict[str, JointConfig] | None = None,
    settings: CalibrationSettings | None = None,
    calibration: Calibration | None = None,
    max_length: int = 256,
) -> tuple[str, SampleStream]:
    """The samples CSV text (header included) of a byte stream, and the stream that decoded it."""
    stream = SampleStream(api_mode, joints, settings, calibration, max_length)
    parts = [CSV_HEADER]
    for k in range(0, len(data), CHUNK):
        parts.append(format_rows(stream.feed(data[k : k + CHUNK])))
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
) -> tuple[str, SampleStream, dict[str, Any]]:
    """Decode a session's ``raw.bin`` with the settings its ``session.json`` recorded.

    Returns the samples CSV text, the stream that decoded it and the recorded metadata
    (empty without a ``session.json``: the configuration's settings are used).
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
        if calibration is None and recorded_cal and recorded_cal.get("source") != "capture":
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
    csv, stream = decode_raw(data, calibration=calibration, **opts)
    return csv, stream, meta


def replay(
    raw_bin: str | Path,
    out_dir: str | Path,
    *,
    calibration: Calibration | str | Path | None = None,
    api_mode: int | None = None,
    config: dict[str, Any] | str | Path | None = None,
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

    Returns
    -------
    Path
        The directory written.
    """
    raw_bin = Path(raw_bin)
    csv, stream, meta = decode_session_raw(raw_bin, calibration=calibration, api_mode=api_mode, config=config)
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
        "link_stats": stream.stats(),
        "gaps": stream.gaps(),
        "calibration": None if stream.calibration is None else stream.calibration.to_dict(),
    }
    private_mkdir(directory)
    atomic_write_text(directory / "samples.csv", csv)
    atomic_write_text(directory / "session.json", json.dumps(out_meta, indent=2) + "\n")
    return directory
