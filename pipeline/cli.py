"""The ``elltio`` command line: a thin typer layer over plain functions.

Each command lives in its own module ``pipeline/cmd_<name>.py`` exposing
``register(app)``; its functions are wrapped in
:func:`elltio.pipeline.cliutil.handle_errors`, which turns the packages' errors into
one clear line and the documented exit status (no traceback unless
``--debug``): 0 done, 1 a check failed, 2 bad input or usage, 3 device or link
error.
"""

from __future__ import annotations

import importlib

import typer

from elltio.pipeline.cliutil import STATE

COMMAND_MODULES = (
    "elltio.pipeline.cmd_fit",
    "elltio.pipeline.cmd_capture",
    "elltio.pipeline.cmd_simulate",
    "elltio.pipeline.cmd_verify",
    "elltio.pipeline.cmd_export",
    "elltio.pipeline.cmd_run",
    "elltio.pipeline.cmd_view",
)

app = typer.Typer(
    name="elltio",
    help="From a physiotherapist's demonstration to a verified knee/ankle exoskeleton exercise.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks instead of one-line errors."),
) -> None:
    """elltio: capture, fit, export and verify rehabilitation exercises."""
    STATE["debug"] = debug


def _register_all() -> None:
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue  # that command is not built yet
            raise
        module.register(app)


_register_all()


def main() -> None:
    """Entry point of the ``elltio`` console script."""
    app(prog_name="elltio")


if __name__ == "__main__":
    main()
