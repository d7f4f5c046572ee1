"""``elltio verify``: closed-loop verification of a fit or an exported table directory."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

import typer

from elltio.capture.files import read_json
from elltio.capture.names import check_names
from elltio.pipeline.bodyopt import SIMULATED_BODY_HELP, body_line, parse_body
from elltio.pipeline.cliutil import handle_errors, json_safe
from elltio.pipeline.errors import CheckFailed, PipelineError

HELP = (
    "Simulate the paper's adaptive PD controller on the 2-DOF knee/ankle model tracking a "
    "reference, and check it against the thresholds of the configuration's verification section. PATH is a fit "
    "document (the JSON of `elltio fit`) or an exported table directory (`elltio export`). "
    "Scenarios: the nominal patient, the lower leg's mass changed mid-run by +/-1 kg, and a "
    "seeded Monte-Carlo over patients.\n\nExit status: 0 pass; 1 a check failed; 2 bad input."
)


def run_verify(path: Path, config: dict[str, Any], session: int, body: dict[str, Any] | None = None) -> Any:
    """Verify a fit JSON file or an exported table directory (plain function under the command).

    The patient simulated is the body the fit or the table's provenance carries, else
    ``body`` (``--body``), else the paper's volunteer: ``result.details["body"]`` says which.
    """
    from elltio.capture.body import choose_body, recorded_body
    from elltio.export.control.verify import verify_fit, verify_reference

    if path.is_dir():
        from elltio.export.exporter import check_table_dir
        from elltio.export.firmware.binfmt import load_table_reference

        doc = check_table_dir(path)
        where = str(path / "trajectory.json")
        chosen = choose_body(recorded_body(doc.get("provenance") or {}, f"{where}: provenance"), body, where)
        rate = float(config["controller"].get("rate_hz", 1000.0))
        t, q_d, qd_d, qdd_d = load_table_reference(path, rate)
        result = verify_reference(t, q_d, qd_d, qdd_d, config=config, body=chosen.values)
        result.details["body"] = chosen.fields()
        return result
    if not path.is_file():
        raise PipelineError(f"{path}: no such file or directory (expected a fit JSON or a table directory)")
    document = read_json(path, "JSON fit document")  # bounded in size and depth
    sessions = document.get("sessions") if isinstance(document, dict) else None
    if isinstance(sessions, list) and 0 <= session < len(sessions) and isinstance(sessions[session], dict):
        check_names(sessions[session], f"{path}: sessions[{session}]")
    return verify_fit(document, session_index=session, config=config, body=body)


def short_json(result: Any) -> dict[str, Any]:
    """The command's ``--json`` document."""
    data = result.to_json()
    keep = ("rms_deg", "max_deg", "peak_torque_nm", "torque_limit_nm", "torque_margin_nm", "limit_violations",
            "peak_velocity_deg_s", "peak_acceleration_deg_s2")
    data["joints"] = {n: {k: j[k] for k in keep} for n, j in data["joints"].items()}
    return json_safe({k: data.get(k) for k in ("pass", "joints", "scenarios", "reasons", "parameters", "lyapunov", "body")})


def _print_table(result: Any) -> None:
    typer.echo(f"{'joint':6} {'rms_deg':>10} {'max_deg':>10} {'peak_Nm':>9} {'limit_Nm':>9} {'viol':>5}")
    for name, j in result.joints.items():
        typer.echo(
            f"{name:6} {j['rms_deg']:10.4g} {j['max_deg']:10.4g} {j['peak_torque_nm']:9.3f} "
            f"{j['torque_limit_nm']:9.3f} {j['limit_violations']:5d}"
        )
    for name, p in result.details.get("parameters", {}).get("estimated", {}).items():
        when = "not converged" if not p["converged"] else f"converged at {p['convergence_time_s']:.3g} s"
        typer.echo(f"estimate {name:22} {p['final']:10.4g} (true {p['true']:.4g}, {when})")
    lyap = result.details.get("lyapunov")
    if lyap:
        typer.echo(
            f"Lyapunov V: {lyap['V0']:.3g} -> {lyap['V_end']:.3g} J, worst one-sample increase "
            f"{lyap['worst_increase']:.2g} J ({lyap['worst_increase_relative']:.2g} of V0)"
        )
    for name, s in result.scenarios.get("mass_change", {}).items():
        rc = "not re-converged" if s["reconverge_s"] is None else f"re-converged in {s['reconverge_s']:.3g} s"
        typer.echo(f"mass change {name} at {s['at_s']:.0f} s: {rc}")
    mc = result.scenarios.get("monte_carlo")
    if mc and mc.get("patients"):
        w = mc["worst"]
        typer.echo(
            f"Monte-Carlo {mc['patients']} patients: {mc['failed_patients']} failed; worst max error "
            f"knee {w['knee']['max_deg']:.3g} deg, ankle {w['ankle']['max_deg']:.3g} deg"
        )
    typer.echo("PASS" if result.passed else "FAIL: " + "; ".join(result.reasons))


def register(app: typer.Typer) -> None:
    """Add ``elltio verify`` to the application."""

    @app.command("verify", help=HELP)
    @handle_errors
    def verify_cmd(
        path: Path = typer.Argument(..., help="Fit JSON file or exported table directory."),
        as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
        config_file: Optional[Path] = typer.Option(None, "--config", help="Clinic TOML file over the defaults."),
        session: int = typer.Option(0, "--session", help="Session index in the fit document."),
        figures: Optional[Path] = typer.Option(None, "--figures", help="Write PNG figures into DIR."),
        body: list[str] = typer.Option([], "--body", help=SIMULATED_BODY_HELP),
    ) -> None:
        from elltio.export.envelope import load_checked_config
        from elltio.export.errors import CheckFailure, IntegrityError

        config = load_checked_config(config_file)
        try:
            result = run_verify(path, config, session, parse_body(body))
        except IntegrityError as exc:
            if as_json:
                typer.echo(json.dumps({"pass": False, "reasons": exc.reasons}, indent=2))
            else:
                typer.echo(f"FAIL: {path} is not the directory elltio exported; it is never to be played:")
                for reason in exc.reasons:
                    typer.echo(f"  - {reason}")
            raise typer.Exit(1) from None
        except CheckFailure as exc:  # no routine can be built from this fit: a failed check
            typer.echo(f"FAIL: {exc}")
            raise typer.Exit(1) from None
        typer.echo(body_line(result.details["body"]), err=as_json)
        if figures is not None:
            from elltio.export.control.figures import write_figures

            write_figures(result, figures)
        if as_json:
            typer.echo(json.dumps(short_json(result), indent=2))
        else:
            _print_table(result)
        if not result.passed:
            raise CheckFailed("verification failed: " + "; ".join(str(r) for r in result.reasons))
