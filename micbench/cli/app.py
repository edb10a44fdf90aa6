"""The typer application, the exit codes and the options every command shares (light: no heavy imports)."""

from __future__ import annotations

import typer

from micbench.errors import MicbenchError

__all__ = ["app", "UsageError", "EXIT_OK", "EXIT_REGRESSION", "EXIT_BAD_INPUT", "EXIT_DIVERGED", "EXIT_FAILED", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED", "EXIT_TERMINATED", "OPTIONS"]

app = typer.Typer(
    name="micbench",
    help="Benchmark of impedance control (IC, OIC, MIC) for multi-arm space robots holding one object.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


class UsageError(MicbenchError):
    """A wrong combination of command-line options (one line, exit 2)."""


#: exit codes (also in the README)
EXIT_OK, EXIT_REGRESSION, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_TERMINATED = (
    0, 1, 2, 3, 4, 5, 130, 143)
#: the options of the root command (--debug) as the command line parsed them
OPTIONS = {"debug": False}


@app.callback(epilog="Exit codes: 0 ok; 1 a regression (check); 2 bad input; 3 the run diverged (a result); "
                     "4 the run could not be done (e.g. a controller that cannot act on the plant, a plug-in that raises); "
                     "5 an internal error; 130 interrupted (Ctrl-C); 143 terminated (SIGTERM).")
def _root(version: bool = typer.Option(False, "--version", help="Print the micbench version and exit.", is_eager=True),
          debug: bool = typer.Option(False, "--debug", help="On an error, also print its traceback.")):
    OPTIONS["debug"] = debug
    if version:
        from micbench import __version__

        typer.echo(__version__)
        raise typer.Exit()
