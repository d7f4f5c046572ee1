"""Commands ``elltio simulate-brace`` and ``elltio radio info|setup``.

Thin over :class:`elltio.capture.simulator.BraceSimulator` and :mod:`elltio.capture.radio`.
Exit status: 0 done, 2 bad input or usage, 3 device or link error.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Optional

import typer

from elltio.pipeline.cliutil import handle_errors

radio_app = typer.Typer(help="Read or set the coordinator XBee's AP, BD and NP.", no_args_is_help=True)


def _frame_type(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise typer.BadParameter(f"expected 0x90, 0x80 or 0x81, got {text!r}") from None
    if value not in (0x90, 0x80, 0x81):
        raise typer.BadParameter(f"expected 0x90, 0x80 or 0x81, got {text!r}")
    return value


@handle_errors
def simulate_brace(
    exercise: str = typer.Option("exercise1", help="The paper's exercise1 or exercise2."),
    csv: Optional[Path] = typer.Option(None, "--csv", help="Stream these angles (session or CSV) instead."),
    duration: Optional[float] = typer.Option(None, help="Seconds of motion (default: the exercise's)."),
    speed: float = typer.Option(1.0, help="Brace time runs this many times faster than real time."),
    api_mode: int = typer.Option(2, help="API mode of the coordinator: 1 or 2 (escaped)."),
    frame_type: str = typer.Option("0x90", help="Receive frame: 0x90, 0x80 or 0x81."),
    baud: int = typer.Option(115200, help="Line rate the stream is paced to (0: unpaced)."),
    samples_per_packet: int = typer.Option(5, help="Samples in each packet, 1 to 5."),
    preroll: float = typer.Option(3.0, help="Seconds held still at the reference pose first."),
    seq_start: int = typer.Option(0, help="First packet seq (65530 tests the wrap)."),
    t0_start_us: int = typer.Option(0, help="Brace clock at the first sample, us (4294000000 tests the wrap)."),
    seed: int = typer.Option(0, help="Seed of the motion, the encoder zeros and the faults."),
    drop: float = typer.Option(0.0, help="Probability a packet is lost."),
    corrupt: float = typer.Option(0.0, help="Probability a frame is corrupted (bad checksum)."),
    truncate: float = typer.Option(0.0, help="Probability a frame is cut short."),
    garbage: float = typer.Option(0.0, help="Probability of line noise before a frame."),
    dup: float = typer.Option(0.0, help="Probability a frame is sent twice."),
    disconnect_after: Optional[float] = typer.Option(None, help="Close the port after this much brace time (s)."),
    overflow: float = typer.Option(0.0, help="Probability the brace's buffer overflows before a packet."),
    exit_when_done: bool = typer.Option(False, help="Exit once everything is sent (default: wait for Ctrl-C)."),
    wait: bool = typer.Option(True, "--wait/--no-wait",
                              help="Start streaming when a program opens the port (its calibration needs the still start)."),
) -> None:
    """Stream a demonstration on a pseudo-terminal as the brace and its coordinator would."""
    from elltio.capture.simulator import BraceSimulator, Faults

    options = dict(
        speed=speed, api_mode=api_mode, frame_type=_frame_type(frame_type), baud=baud,
        samples_per_packet=samples_per_packet, preroll_s=preroll, seq_start=seq_start,
        t0_start_us=t0_start_us, seed=seed,
        faults=Faults(drop, corrupt, truncate, garbage, dup, disconnect_after, overflow),
    )
    if csv is not None:
        sim = BraceSimulator.from_csv(csv, **options)
    else:
        sim = BraceSimulator.from_exercise(exercise, duration, **options)
    typer.echo(sim.port)
    typer.echo(
        f"streaming {sim.n_packets} packets ({len(sim.counts)} samples, {sim.period_us} us apart) "
        f"in API mode {api_mode}, frame {frame_type}, at {speed:g}x; Ctrl-C to stop",
        err=True,
    )
    limit = sim.line_limited_speed()
    if limit < speed:
        typer.echo(f"note: at {baud} baud the line carries at most {limit:.3g}x real time; "
                   f"brace time will run at that speed, not {speed:g}x", err=True)
    if wait:
        typer.echo("waiting for a program to open the port (--no-wait streams at once)", err=True)
    try:
        if wait:
            sim.wait_for_reader()
        sim.start()
        while not sim.join(0.2):
            pass
        summary = {"sent": sim.sent, "injected": {k: v for k, v in sim.injected.items() if k != "lost_seqs"}}
        typer.echo(json.dumps(summary), err=True)
        while not exit_when_done and not sim.injected["disconnected"]:
            time.sleep(0.2)
    except KeyboardInterrupt:
        typer.echo("stopped", err=True)
    finally:
        if exit_when_done:
            time.sleep(0.2)  # let the reader drain the pty before it vanishes
        sim.stop()


@radio_app.command("info")
@handle_errors
def radio_info_cmd(
    port: str = typer.Option(..., help="Serial port of the coordinator XBee."),
    baud: int = typer.Option(115200, help="Baud rate the radio talks at now."),
    api_mode: int = typer.Option(2, help="API mode the radio is in now: 1 or 2."),
    timeout: float = typer.Option(1.0, help="Seconds to wait for each answer."),
) -> None:
    """Read AP (API mode), BD (baud) and NP (largest RF payload)."""
    from elltio.capture.radio import radio_info

    info = radio_info(port, baud, api_mode, timeout)
    typer.echo(f"api_mode {info['api_mode']}\nbaud {info['baud']}\nmax_payload {info['max_payload']}")


@radio_app.command("setup")
@handle_errors
def radio_setup_cmd(
    port: str = typer.Option(..., help="Serial port of the coordinator XBee."),
    api_mode: int = typer.Option(2, help="API mode to set: 1 or 2."),
    baud: int = typer.Option(115200, help="Baud rate to set."),
    current_baud: int = typer.Option(115200, help="Baud rate the radio talks at now."),
    current_api_mode: int = typer.Option(2, help="API mode the radio is in now."),
    timeout: float = typer.Option(1.0, help="Seconds to wait for each answer."),
) -> None:
    """Set AP and BD, save them (WR) and show what the radio reports back."""
    from elltio.capture.radio import radio_setup

    info = radio_setup(
        port, api_mode, baud, current_baud=current_baud, current_api_mode=current_api_mode,
        timeout=timeout,
    )
    typer.echo(f"api_mode {info['api_mode']}\nbaud {info['baud']}\nmax_payload {info['max_payload']}")


def register(app: typer.Typer) -> None:
    """Add ``simulate-brace`` and the ``radio`` sub-commands to the ``elltio`` app."""
    app.command("simulate-brace")(simulate_brace)
    app.add_typer(radio_app, name="radio")
