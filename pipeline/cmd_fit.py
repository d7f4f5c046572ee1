"""``elltio fit``: fit the paper's trajectory to recorded sessions (one or a batch)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import typer

from elltio.capture.names import csv_text
from elltio.capture.session import JOINTS, atomic_write_bytes, atomic_write_text
from elltio.pipeline.cliutil import SIDE_HELP, STATE, check_side, fail, handle_errors, is_terminal, json_safe
from elltio.pipeline.errors import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_INTERNAL, PipelineError
from elltio.pipeline.progress import Ticker

OUT_FORMATS = (".json", ".csv", ".parquet")

HELP = (
    "Fit the paper's trajectory to sessions. PATH is a session directory, a CSV file "
    "(t_s plus hip_rad/knee_rad/ankle_rad or *_deg), an OpenSim .mot/.sto (--side r|l), a directory of them (searched "
    "recursively) or a glob. Each joint gets B, C, Ci, omega, t_shift and its holds with "
    "standard errors, the per-cycle consistency, CPM terms and a model comparison; a joint "
    "that does not move is reported as static unless --joints asks for it."
    " Each moving joint gets a verdict (good, approximate, does not describe) on how well the "
    "paper's model describes it, with the reason."
    "\n\n"
    "Exit status: 0 all fitted; 1 a well-formed recording the model cannot be fitted to "
    "(fewer than two cycles, no repetition, none of its moving joints described); 2 bad input or usage. With one session, the "
    "error is one line naming the file, the column and why, and nothing is written. In a "
    "batch the good sessions are fitted and written, the failed ones are listed on stderr "
    "(and under \"failures\" with --json, each with its kind), and the exit status is 70 when a "
    "failure is a bug, else 2 when any input was bad, else 1 (a recording the model cannot be fitted to)."
)


def parse_joints(text: str | None) -> list[str] | None:
    """``"knee,ankle"`` -> ``["knee", "ankle"]``; ``None`` stays ``None`` (every joint)."""
    if text is None:
        return None
    names = [p.strip().lower() for p in text.split(",") if p.strip()]
    bad = [n for n in names if n not in JOINTS]
    if not names or bad:
        raise PipelineError(
            f"--joints: expected a comma-separated list of {', '.join(JOINTS)}, got {text!r}"
        )
    return list(dict.fromkeys(names))


if TYPE_CHECKING:  # the fitting stage (lmfit, scipy, pandas) loads only when a command runs
    from elltio.fitting.batch import BatchResult


def result_json(result: BatchResult, pretty: bool = False) -> str:
    """The command's JSON document: ``{"sessions": [...], "failures": [...]}``.

    ``pretty``: indented, for a person at a terminal. Otherwise each session and each
    failure is one compact line (json's C encoder: a batch of hundreds is written in a
    fraction of the time the indented form takes); NaN and infinity become null either way.
    """
    doc = result.to_dict()
    if pretty:
        return json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n"
    blocks = []
    for key in ("sessions", "failures"):
        items = ",\n".join(_compact(item) for item in doc[key])
        blocks.append(f'"{key}": [\n{items}\n]' if items else f'"{key}": []')
    return "{\n" + ",\n".join(blocks) + "\n}\n"


def _compact(item: Any) -> str:
    try:
        return json.dumps(item, allow_nan=False)
    except ValueError:  # a NaN or an infinity somewhere: null, as in the pretty form
        return json.dumps(json_safe(item), allow_nan=False)


def write_output(path: Path, result: BatchResult) -> None:
    """Write the results atomically as JSON, CSV or Parquet (by extension)."""
    suffix = path.suffix.lower()
    if suffix == ".json":
        atomic_write_text(path, result_json(result))
        return
    import pandas as pd

    from elltio.fitting.session_fit import flat_rows

    rows = [row for session in result.sessions for row in flat_rows(session)]
    frame = pd.DataFrame(rows)
    if suffix == ".csv":
        atomic_write_text(path, csv_text(frame))  # text cells guarded against formula injection
    else:
        buffer = io.BytesIO()
        frame.to_parquet(buffer, index=False)
        atomic_write_bytes(path, buffer.getvalue())


def _fmt(x: Any, scale: float = 1.0, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x * scale:.{digits}g}"


def _deg(x: Any) -> str:
    return "-" if x is None else _fmt(math.degrees(x))


def table(result: BatchResult) -> str:
    """A readable summary, one block per session (angles in degrees, labelled)."""
    cols = ("joint", "B_deg", "C_deg", "period_s", "sat_low_deg", "sat_high_deg", "rmse_deg",
            "noise_deg", "R2", "cycles", "period_CV", "ROM_deg", "speed_deg/min", "pause_lo/hi_s",
            "best_model")
    lines: list[str] = []
    for s in result.sessions:
        tag = " (synthetic)" if s.get("synthetic") else ""
        lines.append(f"{s['source']}: {s.get('exercise') or '-'}, patient {s.get('patient_id') or '-'}{tag}")
        rows, notes = [cols], []
        for name, j in s["joints"].items():
            if j.get("static"):
                what = f"not fitted ({j['reason']})" if j.get("moving") else "static"
                notes.append(f"  {name}: {what}, mean {_deg(j['mean'])} deg, std {_deg(j['std'])} deg")
                if j.get("verdict"):
                    notes.append(f"  {name}: verdict {j['verdict']}: {j['verdict_reason']}")
                continue
            cons, cpm, cmp_ = j["cycles"]["consistency"], j["cpm"], j["comparison"]
            rows.append((
                name, _deg(j["B"]), _deg(j["C"]), _fmt(2 * math.pi / j["omega"]), _deg(j["sat_low"]),
                _deg(j["sat_high"]), _deg(j["rmse"]), _deg(cmp_["noise_floor_rad"]), _fmt(j["r2"], digits=3),
                str(j["cycles"]["n_cycles"]), _fmt(cons["period_s"]["cv"], 100, 2) + "%",
                f"{_fmt(cpm['rom_min_deg'], digits=3)}..{_fmt(cpm['rom_max_deg'], digits=3)}",
                _fmt(cpm["speed_deg_min"], digits=3),
                f"{_fmt(cpm['pause_low_s'], digits=3)}/{_fmt(cpm['pause_high_s'], digits=3)}",
                f"{cmp_['best']} (dBIC {_fmt(cmp_['delta_bic_best'], digits=3)})",
            ))
            notes.append(f"  {name}: verdict {j['verdict']}: {j['verdict_reason']}")
            if j.get("fundamental", {}).get("changed"):
                f0 = j["fundamental"]
                notes.append(f"  {name}: the spectrum's peak ({_fmt(f0['spectral_period_s'])} s) is a harmonic; "
                             f"the recording repeats every {_fmt(f0['period_s'])} s (autocorrelation {f0['acf']:.2f})")
            notes.append(f"  {name}: {cmp_['explanation']}")
        widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
        lines += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
        lines += notes + [""]
    return "\n".join(lines)


def _one_session(paths: list[str]) -> bool:
    """Whether the paths name exactly one session (a CSV file or a session directory, no glob)."""
    if len(paths) != 1 or any(ch in paths[0] for ch in "*?["):
        return False
    path = Path(paths[0])
    return path.is_file() or (path / "session.json").is_file()


def run_fit(
    paths: list[str],
    *,
    as_json: bool = False,
    out: Path | None = None,
    joints: str | None = None,
    form: str = "intended",
    workers: int | None = None,
    side: str = "r",
) -> BatchResult:
    """The command's work, without typer: fit, print, write; raise on bad input."""
    check_side(side)
    names = parse_joints(joints)
    if form not in ("intended", "paper"):
        raise PipelineError(f"--form: expected 'intended' or 'paper', got {form!r}")
    if out is not None and out.suffix.lower() not in OUT_FORMATS:
        raise PipelineError(f"--out {out}: expected a file ending in {', '.join(OUT_FORMATS)}, got {out.suffix or 'no extension'!r}")
    if workers is not None and workers < 1:
        raise PipelineError(f"--workers: expected a positive number of processes, got {workers}")
    from elltio.fitting.batch import fit_many, fit_path

    if _one_session(paths):  # no session count to show: a status line with the elapsed time instead
        with Ticker("fit") as ticker:
            ticker.step(f"fitting {paths[0]}")
            result = fit_many(paths, joints=names, form=form, workers=workers, side=side,  # type: ignore[arg-type]
                              progress=False)
    else:
        result = fit_many(paths, joints=names, form=form, workers=workers, side=side)  # type: ignore[arg-type]
    if len(result.failures) == 1 and not result.sessions:
        failure = result.failures[0]
        if failure.internal:  # a bug met while fitting: exit 70 with the one "this is a bug" line
            if STATE["debug"]:
                fit_path(failure.source, names, form)  # again, in this process: the traceback  # type: ignore[arg-type]
            raise fail(f"{failure.error}; this is a bug, rerun with --debug for the traceback", EXIT_INTERNAL)
        if failure.kind == "not_fittable":  # a failed check, not bad input: exit 1, nothing written
            typer.echo(f"elltio: error: {failure.error}", err=True)
            raise typer.Exit(EXIT_CHECK_FAILED)
        raise PipelineError(failure.error)  # one bad input: one clear line, nothing written
    if result.sessions and out is not None:
        write_output(out, result)
    for session in result.sessions:  # what was applied to an OpenSim file, on stderr (stdout stays JSON)
        for note in session.get("input_conventions") or []:
            typer.echo(f"elltio: {session['source']}: {note}", err=True)
    typer.echo(result_json(result, pretty=is_terminal()) if as_json else table(result), nl=not as_json)
    for failure in result.failures:
        typer.echo(f"elltio: error: {failure.error}", err=True)
    if result.failures:
        total = len(result.sessions) + len(result.failures)
        typer.echo(f"elltio: {len(result.failures)} of {total} session(s) failed", err=True)
    return result


def register(app: typer.Typer) -> None:
    """Add ``elltio fit`` to the command line."""

    @app.command("fit", help=HELP)
    @handle_errors
    def fit_command(
        paths: list[str] = typer.Argument(..., metavar="PATH...", help="Sessions, CSV files, directories or globs."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON document on stdout."),
        out: Optional[Path] = typer.Option(None, "--out", help="Also write the results: .json, .csv or .parquet."),
        joints: Optional[str] = typer.Option(None, "--joints", help="Joints to fit, e.g. knee,ankle (each must move)."),
        form: str = typer.Option("intended", "--form", help="Trajectory reading: intended or paper."),
        workers: Optional[int] = typer.Option(None, "--workers", help="Worker processes (default: CPU count)."),
        side: str = typer.Option("r", "--side", help=SIDE_HELP),
    ) -> None:
        result = run_fit(paths, as_json=as_json, out=out, joints=joints, form=form, workers=workers, side=side)
        if any(f.internal for f in result.failures):
            raise typer.Exit(EXIT_INTERNAL)
        if result.failures:
            bad = any(f.kind != "not_fittable" for f in result.failures)
            raise typer.Exit(EXIT_BAD_INPUT if bad else EXIT_CHECK_FAILED)
