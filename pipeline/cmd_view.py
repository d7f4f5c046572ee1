"""``elltio view SESSION``: replay a recorded session in the live view's web page."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Optional

import typer

from elltio.pipeline.cliutil import SIDE_HELP, check_side, handle_errors
from elltio.pipeline.errors import PipelineError


@handle_errors
def view_cmd(
    session: Path = typer.Argument(..., help="A session directory (or samples CSV, or OpenSim .mot/.sto)."),
    speed: float = typer.Option(1.0, "--speed", help="Replay speed factor (2: twice real time)."),
    config: Optional[Path] = typer.Option(None, "--config", help="Clinic configuration TOML (its comfort ranges)."),
    exit_at_end: bool = typer.Option(False, "--exit", help="Stop serving when the replay ends "
                                     "(default: keep the page until Ctrl-C)."),
    side: str = typer.Option("r", "--side", help=SIDE_HELP),
) -> None:
    """Replay a recorded session in the live page (review, teaching); the fit and verdict of an
    earlier `elltio run` beside it are shown too."""
    from elltio.capture.config import load_config
    from elltio.capture.session import read_recording
    from elltio.pipeline.webreplay import replay, stages_beside
    from elltio.pipeline.webserver import live_page
    from elltio.pipeline.webview import make_view, session_title

    if not (math.isfinite(speed) and 0.01 <= speed <= 1000.0):
        raise PipelineError(f"--speed: expected a factor from 0.01 to 1000, got {speed!r}")
    rec = read_recording(session, side=check_side(side))
    title = session_title(rec.meta.get("patient_id"), rec.meta.get("exercise")) + " (replay)"
    web = make_view(load_config(config), title=title, mode="replay", speed=speed)
    for name, payload in stages_beside(Path(session), rec).items():
        web.stage(name, payload)
    with live_page(web, typer.echo):
        shown = replay(web, rec, speed=speed)
        web.close(f"replayed {shown} samples of {session}")
        typer.echo(f"replayed {shown} samples of {session}")
        if not exit_at_end:
            typer.echo("serving the page until Ctrl-C")
            try:
                threading.Event().wait()
            except KeyboardInterrupt:
                pass


def register(app: typer.Typer) -> None:
    """Add ``view`` to the ``elltio`` app."""
    app.command("view")(view_cmd)
