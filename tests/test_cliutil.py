"""The command modules' error mapping: one line and the documented exit status."""

import typer
from typer.testing import CliRunner

from elltio.capture.errors import LinkError, SessionError
from elltio.pipeline.cliutil import STATE, handle_errors, json_safe


def _app(exc: BaseException) -> typer.Typer:
    app = typer.Typer()

    @app.command()
    @handle_errors
    def boom() -> None:
        raise exc

    @app.command()
    def other() -> None:  # a second command keeps typer in sub-command mode
        pass

    return app


def test_bad_input_is_exit_2_device_is_exit_3_and_a_bug_is_exit_70():
    runner = CliRunner()
    for exc, code, text in [
        (SessionError("s.csv: column 'knee_rad' row 3: expected a finite number"), 2, "column 'knee_rad'"),
        (LinkError("/dev/ttyUSB0 vanished"), 3, "vanished"),
        (KeyError("oops"), 70, "internal error (KeyError"),
    ]:
        result = runner.invoke(_app(exc), ["boom"])
        assert result.exit_code == code
        assert text in result.output and "Traceback" not in result.output
        assert result.output.count("\n") == 1


def test_debug_shows_the_exception():
    STATE["debug"] = True
    try:
        result = CliRunner().invoke(_app(KeyError("oops")), ["boom"])
        assert isinstance(result.exception, KeyError)
    finally:
        STATE["debug"] = False


def test_json_safe_turns_nan_and_inf_into_null():
    assert json_safe({"a": [1.0, float("nan")], "b": (float("inf"),), "c": "x"}) == {"a": [1.0, None], "b": [None], "c": "x"}


def test_usage_errors_raised_in_a_command_stay_exit_2():
    result = CliRunner().invoke(_app(typer.BadParameter("expected 0x90, got 0x42")), ["boom"])
    assert result.exit_code == 2 and "internal error" not in result.output
