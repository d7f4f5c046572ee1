"""``elltio calibrate``: zero counts from the brace held still, saved to a file."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from elltio.capture.calibration import Calibration, CalibrationSettings, save_calibration
from elltio.capture.config import load_config
from elltio.capture.errors import LinkError
from elltio.capture.link import PortReader, open_port
from elltio.capture.receiver import joint_configs
from elltio.capture.stream import SampleStream


def calibrate_port(
    port: str,
    out: str | Path,
    *,
    baud: int = 115200,
    api_mode: int = 2,
    still_s: float | None = None,
    config: dict[str, Any] | str | Path | None = None,
    timeout_s: float | None = None,
) -> Calibration:
    """Read the brace for ``still_s`` seconds of samples, calibrate, write ``out``.

    Raises
    ------
    LinkError
        The port cannot be opened, vanished, or sent no samples within ``timeout_s``
        (default: the still window plus 10 s).
    CalibrationError
        The leg moved during the window (the message says by how much).
    """
    cfg = config if isinstance(config, dict) else load_config(config)
    brace = cfg["brace"]
    settings = CalibrationSettings.from_config(brace, still_s)
    stream = SampleStream(api_mode, joint_configs(brace), settings, None)
    done = threading.Event()

    def on_data(data: bytes, now: float) -> None:
        stream.feed(data, now)
        if stream.calibration is not None:
            done.set()

    reader = PortReader(port, on_data, baud=baud)
    reader.serial = open_port(port, baud, reader.read_timeout_s)
    reader.connected.set()
    reader.start()
    limit = settings.still_s + 10.0 if timeout_s is None else timeout_s
    t0 = time.monotonic()
    while not done.is_set() and not reader.stopped.is_set() and time.monotonic() - t0 < limit:
        done.wait(0.1)
    reader.stop()
    if reader.error is not None:
        raise reader.error
    if stream.calibration is None:
        got = stream.stats()["samples_pending_calibration"]
        raise LinkError(
            f"serial port {port}: {got} samples from the brace in {limit:.0f} s, expected "
            f"{settings.still_s:g} s of samples (is the brace on and the coordinator in API mode {api_mode}?)"
        )
    cal = stream.calibration
    cal.source = "elltio calibrate"
    save_calibration(out, cal)
    return cal
