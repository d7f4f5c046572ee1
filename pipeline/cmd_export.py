"""``elltio export``: firmware tables from a fit, written only when the safety gate passes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from elltio.export.errors import CheckFailure
from elltio.pipeline.bodyopt import SIMULATED_BODY_HELP, parse_body
from elltio.pipeline.cliutil import handle_errors
from elltio.pipeline.errors import EXIT_CHECK_FAILED
from elltio.pipeline.progress import Ticker


def refusal_lines(exc: CheckFailure) -> list[str]:
    """A refusal as printed: the verdict (at most five lines), then the details under a heading."""
    report = getattr(exc, "report", None)
    if report is None:
        return [f"elltio: export refused, nothing written: {exc}"]
    lines = [f"elltio: {report.headline}"] + [f"  {v}" for v in report.verdict]
    details = [f for f in report.failures if f not in report.verdict]
    if details:
        lines += ["details (every check that failed, on the routine's clock):"] + [f"  - {d}" for d in details]
    return lines


def _report_failure(exc: CheckFailure) -> typer.Exit:
    for line in refusal_lines(exc):
        typer.echo(line, err=True)
    return typer.Exit(EXIT_CHECK_FAILED)


def register(app: typer.Typer) -> None:
    """Add the ``export`` command to the ``elltio`` app."""

    @app.command("export")
    @handle_errors
    def export_command(
        fit_json: Optional[Path] = typer.Argument(None, help="Fit document (elltio fit --json)."),
        out: Path = typer.Option(..., "--out", help="Directory to write the tables into."),
        repetitions: int = typer.Option(10, "--repetitions", help="Repetitions (per set)."),
        sets: int = typer.Option(1, "--sets", help="Sets of repetitions."),
        rest: float = typer.Option(30.0, "--rest", help="Rest between sets (s)."),
        session: Optional[str] = typer.Option(None, "--session", help="Session of a batch fit (index or ID)."),
        config: Optional[Path] = typer.Option(None, "--config", help="Clinic configuration TOML."),
        params: Optional[Path] = typer.Option(None, "--params", help="Therapist's parameters (TOML/JSON, degrees) instead of a fit."),
        as_json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
        body: list[str] = typer.Option([], "--body", help=SIMULATED_BODY_HELP),
        target: str = typer.Option("portable", "--target",
                                   help="C target: portable (default: C89 for any compiler, tables in flash on AVR), "
                                        "avr, cortex-m0, cortex-m4, host."),
        c_prefix: str = typer.Option("elltio_traj", "--c-prefix",
                                     help="Prefix of every C symbol, macro and header guard (two exports in one firmware)."),
    ) -> None:
        """Build the routine, check it (range, velocity, acceleration, jerk, table range,
        memory, closed-loop verification) and write trajectory.{h,c,bin,json} and
        trajectory_bin.{h,c} (a C reader of the .bin).

        Exit 0 written, 1 the gate failed (nothing written), 2 bad input.
        """
        from elltio.export.exporter import export_routine  # the stage loads when the command runs

        try:
            with Ticker("export") as ticker:  # a status line on a terminal: the gate may take a while
                result = export_routine(
                    fit_json, out, repetitions=repetitions, sets=sets, rest_s=rest,
                    session=session, config_file=config, params_file=params, body=parse_body(body),
                    say=lambda line: typer.echo(line, err=as_json), target=target, c_prefix=c_prefix,
                    progress=ticker.step,
                )
        except CheckFailure as exc:
            raise _report_failure(exc) from None
        doc = result.document
        summary = {
            "out": str(result.out_dir),
            "table_rate_hz": result.tables.table_rate_hz,
            "duration_s": result.routine.duration_s,
            "memory_bytes": doc["memory_bytes"],
            "c_options": doc["c_options"],
            "quantisation_bound": result.bound,
            "gate": doc["gate"],
            "adjustments": result.routine.structure.get("adjustments", []),
            "body": {k: doc["provenance"].get(k) for k in ("body", "body_source", "body_defaults")},
        }
        if as_json:
            typer.echo(json.dumps(summary, indent=1, default=str))
            return
        mem = doc["memory_bytes"]
        typer.echo(
            f"wrote {result.out_dir}: {result.routine.duration_s:.1f} s routine, tables at "
            f"{result.tables.table_rate_hz} Hz, {mem['total']} B of {mem['budget']} B "
            f"(C for {doc['c_options']['target']}, prefix {doc['c_options']['prefix']})"
        )
        for note in result.routine.structure.get("adjustments", []):
            typer.echo(f"  note: {note}")
        for joint, b in result.bound.items():
            typer.echo(f"  {joint}: quantisation bound q {b['q_deg']:.4f} deg, qd {b['qd_deg_s']:.4f} deg/s")
