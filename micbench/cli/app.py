"""The typer application, the exit codes and the options every command shares (light: no heavy imports)."""

from __future__ import annotations

import typer

from micbench.errors import MicbenchError

__all__ = ["app", "UsageError", "EXIT_OK", "EXIT_REGRESSION", "EXIT_BAD_INPUT", "EXIT_DIVERGED", "EXIT_FAILED", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED", "EXIT_TERMINATED", "EXIT_SIGNAL_BASE", "EXIT_BROKEN_PIPE", "OPTIONS"]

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
#: a signal that ends a command (micbench.interrupts.TERMINATING) exits with this plus its number, the shell's convention:
#: 129 SIGHUP, 131 SIGQUIT, 138 SIGUSR1, 142 SIGALRM, 143 SIGTERM
EXIT_SIGNAL_BASE = 128
#: standard output was a pipe its reader closed (``micbench list | head -1``): a quiet exit, as a process SIGPIPE ends
EXIT_BROKEN_PIPE = EXIT_SIGNAL_BASE + 13
#: the options of the root command (--debug) as the command line parsed them
OPTIONS = {"debug": False}


def _print_version(value: bool):
    if value:
        from micbench import __version__  # (the package's __init__ is light: its names load on first use)

        typer.echo(f"micbench {__version__}")
        raise typer.Exit()


@app.callback(epilog="Exit codes: 0 ok; 1 a regression (check); 2 bad input, or a fault of the system (no space left, a name "
                     "too long, a path that vanished); 3 the run diverged (a result); "
                     "4 the run could not be done (e.g. a controller that cannot act on the plant, a plug-in that raises); "
                     "5 an internal error; 130 interrupted (Ctrl-C); 128 + the signal for one that ends it, each cleaned up "
                     "as Ctrl-C is (143 SIGTERM, 129 SIGHUP, 131 SIGQUIT, 138 SIGUSR1, 142 SIGALRM); "
                     "141, silently, when the pipe standard output goes to is closed (micbench list | head -1).")
def _root(version: bool = typer.Option(False, "--version", help="Print the micbench version and exit.", is_eager=True,
                                       callback=_print_version),
          debug: bool = typer.Option(False, "--debug", help="On an error, also print its traceback.")):
    OPTIONS["debug"] = debug
