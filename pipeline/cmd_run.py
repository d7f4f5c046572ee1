"""Commands ``elltio demo``, ``run``, ``batch``, ``config show`` and ``convert``.

Thin over :mod:`elltio.pipeline.run`, :mod:`elltio.pipeline.batch` and :mod:`elltio.pipeline.interop`. Exit
status: 0 done, 1 a check failed (verification or safety gate), 2 bad input or usage,
3 device or link error.
"""

from __future__ import annotations

import datetime as _dt
import sys
from pathlib import Path
from typing import Any, Optional

import typer

from elltio.pipeline.bodyopt import SIMULATED_BODY_HELP, body_line, parse_body
from elltio.pipeline.cliutil import SIDE_HELP, check_side, fail, handle_errors, is_terminal
from elltio.pipeline.errors import EXIT_BAD_INPUT, CheckFailed
from elltio.pipeline.progress import Ticker

CONFIG_HELP = "Clinic configuration (TOML, sections brace, exoskeleton, limits, controller, verification)."


class ProgressBar:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, label: str, stream: Any = None) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.active = is_terminal(self.stream)

    def __call__(self, done: int, total: int) -> None:
        """Show ``done`` of ``total``."""
        if not self.active or total <= 0:
            return
        width = 30
        filled = int(width * done / total)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _stamp(kind: str) -> Path:
    return Path("out") / f"{kind}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def dump_toml(config: dict[str, Any], prefix: str = "") -> str:
    """Write nested tables as TOML (scalars first, then sub-tables as ``[a.b]`` headers)."""
    lines: list[str] = []
    scalars = {k: v for k, v in config.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in config.items() if isinstance(v, dict)}
    if prefix and (scalars or not tables):
        lines.append(f"[{prefix}]")
    lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
    if scalars:
        lines.append("")
    for key, table in tables.items():
        lines.append(dump_toml(table, f"{prefix}.{key}" if prefix else key))
    return "\n".join(lines)


def _say_session(res: Any) -> None:
    verdict = "PASS" if res.passed else "FAIL"
    joints = (res.verification or {}).get("joints") or {}
    rms = ", ".join(f"{j} RMS {v['rms_deg']:.3f} deg" for j, v in joints.items()
                    if isinstance(v, dict) and isinstance(v.get("rms_deg"), (int, float))
                    and getattr(res, "export_dir", None) is not None)  # a refused routine's loop is no result
    headline = getattr(res, "headline", "")
    typer.echo(f"{res.out_dir.name}: {verdict}" + (f" ({rms})" if rms else "")
               + (f": {headline}" if headline and not res.passed else ""))
    typer.echo(f"  {body_line(res.fit)}")
    for reason in res.reasons:
        typer.echo(f"  - {reason}")


@handle_errors
def demo(
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default: out/demo-<time>)."),
    fast: bool = typer.Option(False, "--fast", help="Shorter sessions (the test suite's mode)."),
    config: Optional[Path] = typer.Option(None, "--config", help=CONFIG_HELP),
) -> None:
    """Simulated brace -> capture over a pseudo-terminal -> fit -> export -> verify -> report."""
    from elltio.pipeline.demo import run_demo

    with Ticker("demo") as ticker:  # on a terminal: what runs, from the first second of the capture
        ticker.step("capturing the simulated sessions through pseudo-terminals")

        def note(message: str) -> None:
            ticker.note(message)
            if message.startswith("captured"):
                ticker.step("fitting, exporting (safety gate) and verifying the sessions")

        say = note if ticker.active else (typer.echo if is_terminal() else None)
        result = run_demo(out or _stamp("demo"), fast=fast, config_file=config, progress=say)
    for res in result.sessions:
        _say_session(res)
    typer.echo(f"wall time {result.wall_s:.1f} s (capture {result.capture_s:.1f} s)")
    typer.echo(f"report: {result.report}")
    if not result.passed:
        failed = sum(not s.passed for s in result.sessions)
        raise CheckFailed(f"{failed} of {len(result.sessions)} session(s) failed the safety gate or the verification; "
                          f"see {result.report}")


@handle_errors
def run(
    port: Optional[str] = typer.Option(None, "--port", help="Serial port of the brace's coordinator."),
    session: Optional[Path] = typer.Option(None, "--session", help="A recorded session directory (or CSV, "
                                           "or OpenSim .mot/.sto)."),
    out: Optional[Path] = typer.Option(None, "--out", help="A new output folder, missing or empty (default: out/run-<time>); a used one is refused."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Seconds to record (with --port)."),
    patient: Optional[str] = typer.Option(None, "--patient", help="Pseudonymous patient ID (with --port)."),
    exercise: Optional[str] = typer.Option(None, "--exercise", help="Exercise name (with --port)."),
    repetitions: Optional[int] = typer.Option(
        None, "--repetitions", help="Repetitions per set (default: the paper's prescription for exercise1 "
        "and exercise2, else 10)."),
    sets: int = typer.Option(1, "--sets", help="Sets (with --repetitions)."),
    rest: float = typer.Option(30.0, "--rest", help="Rest between sets, seconds (with --repetitions)."),
    config: Optional[Path] = typer.Option(None, "--config", help=CONFIG_HELP),
    body: list[str] = typer.Option([], "--body", help=SIMULATED_BODY_HELP + " With --port: recorded in session.json."),
    brace: Optional[str] = typer.Option(None, "--brace", help="With --port: the brace's source address (16 hex "
                                        "digits, or 4 for 0x81 frames); default: the first brace heard."),
    view: bool = typer.Option(False, "--view", help="Show the capture, the fit and the verdict live in a web "
                              "page (with --port; `elltio view` replays a recorded session)."),
    side: str = typer.Option("r", "--side", help="With --session: " + SIDE_HELP),
) -> None:
    """The whole flow on a real brace (--port) or on a recorded session (--session)."""
    from elltio.pipeline.run import run_port, run_session
    from elltio.pipeline.webserver import capture_page

    if (port is None) == (session is None):
        raise fail("give exactly one of --port PORT or --session DIR", EXIT_BAD_INPUT)
    if brace is not None and port is None:
        raise fail("--brace: only with --port (a recorded session is bound to its brace already)", EXIT_BAD_INPUT)
    if check_side(side) != "r" and session is None:
        raise fail("--side: only with --session (an OpenSim .mot/.sto names both legs)", EXIT_BAD_INPUT)
    if view and port is None:
        raise fail("--view: only with --port (replay a recorded session with `elltio view SESSION`)", EXIT_BAD_INPUT)
    plan = None if repetitions is None else (repetitions, sets, rest)
    target = out or _stamp("run")
    given = parse_body(body)
    with Ticker("run") as ticker:  # a status line on a terminal
        if session is not None:
            res = run_session(session, target, config_file=config, prescription=plan, body=given,
                              progress=ticker.step, side=side)
        else:
            with capture_page(view, config, patient, exercise) as live:
                res = run_port(port, target, duration_s=duration, patient_id=patient, exercise=exercise,
                               config_file=config, prescription=plan,
                               capture_options={**({"body": given} if given else {}),
                                                **({"brace": brace} if brace else {})} or None,
                               view=live and live.web, progress=ticker.step)
    _say_session(res)
    typer.echo(f"report: {res.report}")
    if not res.passed:
        raise CheckFailed(f"the safety gate or the verification failed; see {res.report}")


@handle_errors
def batch(
    root: Path = typer.Argument(..., help="Folder of session directories (searched recursively)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Output folder (default: out/batch-<time>)."),
    table_format: str = typer.Option("csv", "--format", help="Table format: csv or parquet."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Fitting processes."),
    config: Optional[Path] = typer.Option(None, "--config", help=CONFIG_HELP),
    body: list[str] = typer.Option([], "--body", help=SIMULATED_BODY_HELP + " Applies to the sessions that record none."),
) -> None:
    """Fit and verify every session under ROOT; a table and a per-patient summary."""
    from elltio.pipeline.batch import run_batch

    result = run_batch(root, out or _stamp("batch"), table_format=table_format, workers=workers,
                       config_file=config, progress=ProgressBar("sessions"), body=parse_body(body))
    sessions = len({r["session_id"] for r in result.rows})
    typer.echo(f"{sessions} sessions fitted and verified, {len(result.failed_checks)} failed verification, "
               f"{len(result.failures)} not processed")
    sources: dict[str, int] = {}
    for r in {r["session_id"]: r for r in result.rows}.values():
        sources[str(r.get("body_source"))] = sources.get(str(r.get("body_source")), 0) + 1
    for source, count in sources.items():
        typer.echo(f"  body simulated ({source}): {count} session{'s' if count > 1 else ''}")
    for source, reason in result.failures:
        typer.echo(f"  - {source}: {reason}")
    for source in result.failed_checks:
        typer.echo(f"  - {source}: verification failed")
    typer.echo(f"table: {result.table}")
    typer.echo(f"summary: {result.summary}")
    if not result.ok:
        raise CheckFailed(f"{len(result.failed_checks)} session(s) failed verification, {len(result.failures)} "
                          f"not processed; see {result.summary}")


@handle_errors
def config_show(
    config: Optional[Path] = typer.Option(None, "--config", help=CONFIG_HELP),
) -> None:
    """Print the configuration in force (the defaults in data/, overridden by --config) as TOML.

    The configuration is checked first (schema and safety envelope): one that would be
    refused elsewhere is refused here too (exit 2), never printed as in force.
    """
    from elltio.export.envelope import load_checked_config

    cfg = load_checked_config(config)
    source = f"defaults overridden by {config}" if config else "defaults"
    typer.echo(f"# elltio configuration in force ({source})\n")
    typer.echo(dump_toml(cfg).rstrip() + "\n")


@handle_errors
def convert(
    session: Path = typer.Argument(..., help="A session directory or samples CSV."),
    to: str = typer.Option("sto", "--to", help="sto (OpenSim Storage) or csv."),
    out: Path = typer.Option(..., "--out", help="File to write."),
    units: str = typer.Option("deg", "--units", help="deg or rad."),
    side: str = typer.Option("r", "--side", help="Leg side for OpenSim coordinate names, read and written: r or l."),
) -> None:
    """Export a session's angles as OpenSim .sto or CSV with units in the header."""
    from elltio.pipeline.interop import convert_session

    path = convert_session(session, out, to=to, units=units, side=side)
    typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add demo, run, batch, config show and convert to the ``elltio`` app."""
    app.command("demo")(demo)
    app.command("run")(run)
    app.command("batch")(batch)
    app.command("convert")(convert)
    group = typer.Typer(help="The configuration in force.", no_args_is_help=True)
    group.command("show")(config_show)
    app.add_typer(group, name="config")
