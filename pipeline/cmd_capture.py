"""``elltio capture``, ``elltio replay`` and ``elltio calibrate``: thin over the capture stage."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from elltio.capture.errors import ConfigError
from elltio.pipeline.bodyopt import BODY_HELP, parse_body
from elltio.pipeline.cliutil import handle_errors


FAULT_KINDS = ("drop", "corrupt", "truncate", "garbage", "dup", "overflow")


def _faults(items: list[str]) -> dict[str, float] | None:
    """``["drop=0.01", ...]`` -> ``{"drop": 0.01}`` (the simulator's fault probabilities)."""
    out: dict[str, float] = {}
    for item in items:
        kind, _, value = item.partition("=")
        try:
            p = float(value)
        except ValueError:
            p = -1.0
        if kind not in FAULT_KINDS or not 0.0 <= p <= 1.0:
            raise ConfigError(f"--fault {item!r}: expected KIND=P with KIND one of {list(FAULT_KINDS)} "
                              "and P a probability in [0, 1]")
        out[kind] = p
    return out or None


@handle_errors
def capture_cmd(
    port: Optional[str] = typer.Option(None, "--port", help="Serial port of the coordinator XBee."),
    out: Path = typer.Option(..., "--out", help="Session directory (never overwritten)."),
    baud: int = typer.Option(115200, "--baud"),
    api_mode: int = typer.Option(2, "--api-mode", help="1 (unescaped) or 2 (escaped)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after S seconds (default: Ctrl-C); with --simulate: S seconds of motion after the still pre-roll."),
    patient: Optional[str] = typer.Option(None, "--patient", help="Pseudonymous patient ID (never a name)."),
    exercise: Optional[str] = typer.Option(None, "--exercise", help="Exercise name (exercise1, exercise2 with --simulate)."),
    body: list[str] = typer.Option([], "--body", help=BODY_HELP),
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="Calibration file from `elltio calibrate`."),
    still: Optional[float] = typer.Option(None, "--still", help="Seconds held still at the start for calibration (default 2)."),
    reconnect: bool = typer.Option(False, "--reconnect", help="Wait for a vanished port and continue the session."),
    simulate: bool = typer.Option(False, "--simulate", help="Capture the built-in brace simulator over a pseudo-terminal."),
    speed: float = typer.Option(1.0, "--speed", help="Simulator speed factor (with --simulate)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated demonstration and faults (with --simulate)."),
    fault: list[str] = typer.Option([], "--fault", help="Simulated radio fault KIND=P (with --simulate): "
                                    "drop, corrupt, truncate, garbage, dup or overflow, P a probability."),
    config: Optional[Path] = typer.Option(None, "--config", help="Clinic configuration TOML."),
    view: bool = typer.Option(False, "--view", help="Also show the capture live in a web page (this PC only)."),
    brace: Optional[str] = typer.Option(None, "--brace", help="The brace's source address (16 hex digits, "
                                        "or 4 for 0x81 frames); default: the first brace heard."),
) -> None:
    """Record a demonstration from the brace into a session directory."""
    from elltio.capture.capture import capture_session, capture_simulated, check_duration
    from elltio.capture.link import check_baud
    from elltio.export.envelope import load_checked_config
    from elltio.pipeline.webserver import capture_page

    check_baud(baud)  # bad input is refused before anything starts, with --simulate too
    check_duration(duration)
    config = load_checked_config(config) if config is not None else None  # type: ignore[assignment]
    if not simulate and not port:
        raise ConfigError("--port: expected the serial port of the coordinator (or --simulate)")
    with capture_page(view, config, patient, exercise or ("exercise1" if simulate else None)) as live:
        common = dict(
            api_mode=api_mode, duration_s=duration, patient_id=patient, body=parse_body(body),
            calibration=calibration, still_s=still, config=config, live=live, brace=brace,
        )
        if simulate:
            capture_simulated(out, exercise=exercise or "exercise1", speed=speed, seed=seed,
                              faults=_faults(fault), **common)
        else:
            capture_session(port, out, baud=baud, exercise=exercise, reconnect=reconnect, **common)


@handle_errors
def replay_cmd(
    raw_bin: Path = typer.Argument(..., help="A session's raw.bin."),
    out: Path = typer.Option(..., "--out", help="New session directory."),
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="Use this calibration file instead."),
    api_mode: Optional[int] = typer.Option(None, "--api-mode", help="Override the recorded API mode."),
    brace: Optional[str] = typer.Option(None, "--brace", help="Decode this brace (source address) "
                                        "instead of the one the capture recorded."),
) -> None:
    """Decode a session's raw.bin again (the same samples.csv, bit for bit)."""
    from elltio.capture.replay import replay

    directory = replay(raw_bin, out, calibration=calibration, api_mode=api_mode, brace=brace)
    typer.echo(f"replayed {raw_bin} into {directory}")


@handle_errors
def calibrate_cmd(
    port: str = typer.Option(..., "--port", help="Serial port of the coordinator XBee."),
    out: Path = typer.Option(..., "--out", help="Calibration file to write (JSON)."),
    still: Optional[float] = typer.Option(None, "--still", help="Seconds to hold the leg still (default 2)."),
    baud: int = typer.Option(115200, "--baud"),
    api_mode: int = typer.Option(2, "--api-mode"),
    config: Optional[Path] = typer.Option(None, "--config", help="Clinic configuration TOML."),
) -> None:
    """Zero the encoders: hold the leg still at the reference pose."""
    from elltio.capture.calibrate_port import calibrate_port
    from elltio.export.envelope import load_checked_config

    cal = calibrate_port(port, out, baud=baud, api_mode=api_mode, still_s=still,
                         config=load_checked_config(config) if config is not None else None)
    zeros = ", ".join(f"{j} {z:.2f}" for j, z in cal.zero_count.items())
    moved = ", ".join(f"{j} {m:.2f}" for j, m in cal.motion_deg.items())
    typer.echo(f"calibration written to {out}: zero counts {zeros} (motion_deg {moved})")


def register(app: typer.Typer) -> None:
    """Add ``capture``, ``replay`` and ``calibrate`` to the ``elltio`` app."""
    app.command("capture")(capture_cmd)
    app.command("replay")(replay_cmd)
    app.command("calibrate")(calibrate_cmd)
