"""The ``micbench`` command line: thin, it parses and calls the library.

One module per command group (:mod:`~micbench.cli.run`,
:mod:`~micbench.cli.compare`, :mod:`~micbench.cli.stability`,
:mod:`~micbench.cli.sweep`, :mod:`~micbench.cli.info`,
:mod:`~micbench.cli.bench`) registers its commands on the one typer app
(:mod:`~micbench.cli.app`). Heavy modules (numpy, Pinocchio, pandas,
matplotlib) are imported inside the commands, so ``micbench --help``
answers at once. :func:`main` turns micbench's errors into one line and an
exit code.
"""

from __future__ import annotations

import sys

import typer

# isort: off
# (the commands are listed by --help in the order their modules register them)
from micbench.cli import run  # noqa: F401
from micbench.cli import compare  # noqa: F401
from micbench.cli import stability  # noqa: F401
from micbench.cli import sweep  # noqa: F401
from micbench.cli import info  # noqa: F401
from micbench.cli import bench  # noqa: F401
# isort: on
from micbench.cli.app import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_TERMINATED, OPTIONS, app

__all__ = ["app", "main"]


def main(argv=None):
    """Console entry point: micbench errors become one line and exit code 2 (4 for a plug-in that cannot be run)."""
    from micbench.errors import MicbenchError, PluginError, one_line
    from micbench.interrupts import Terminated, install, last_signal

    try:
        # typer >= 0.20 vendors click; its exceptions live there
        from typer._click.exceptions import ClickException
    except ImportError:  # pragma: no cover - older typer with a separate click
        from click.exceptions import ClickException

    import signal

    # a real Ctrl-C or SIGTERM is told from an interrupt a plug-in raises; SIGTERM cleans up as Ctrl-C does. Called
    # in a process of its own (argv None) the command's end ignores late signals; called in-process (tests) it
    # puts the caller's handlers back
    import warnings

    previous = None if argv is None else (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM), warnings.showwarning)
    install()
    _quiet_warnings()
    try:
        code = app(args=argv, standalone_mode=False)
    except MicbenchError as exc:
        if OPTIONS["debug"]:
            import traceback

            traceback.print_exc()
        if isinstance(exc, PluginError):
            typer.echo(f"micbench: failed: {one_line(exc)}", err=True)
            _exit(previous, EXIT_FAILED)
        typer.echo(f"micbench: error: {one_line(exc)}", err=True)
        _exit(previous, EXIT_BAD_INPUT)
    except typer.Exit as exc:
        _exit(previous, exc.exit_code)
    except (typer.Abort, KeyboardInterrupt) as exc:
        # (click turns Ctrl-C into an abort, the signal's exception its cause)
        code = EXIT_TERMINATED if isinstance(exc, Terminated) or isinstance(exc.__cause__, Terminated) else EXIT_INTERRUPTED
    except ClickException as exc:  # usage errors: unknown option, missing argument, a value out of range: one line
        typer.echo(f"micbench: error: {one_line(exc.format_message())} (micbench COMMAND --help tells what is allowed)", err=True)
        _exit(previous, exc.exit_code)
    except Exception as exc:  # noqa: BLE001 -- a bug: one line, not a traceback, unless --debug
        if OPTIONS["debug"]:
            raise
        text = str(exc).strip().splitlines()
        typer.echo(f"micbench: internal error: {type(exc).__name__}: {one_line(text[0] if text else '')} "
                   "(a bug in micbench or a plug-in; rerun with --debug for the traceback)", err=True)
        _exit(previous, EXIT_INTERNAL)
    if code == EXIT_INTERRUPTED and last_signal() == signal.SIGTERM:  # (typer reports any interrupt as 130)
        code = EXIT_TERMINATED
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        what = "interrupted" if code == EXIT_INTERRUPTED else "terminated (SIGTERM)"
        typer.echo(f"micbench: {what}; files already written are complete, none is half-written", err=True)
    _exit(previous, code if isinstance(code, int) else 0)


def _exit(previous, code):
    """Exit with ``code``: the command is over, so a signal arriving during the interpreter's shutdown changes nothing."""
    import signal

    if previous is None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    else:
        import warnings

        from micbench.interrupts import uninstall

        uninstall(*previous[:2])
        warnings.showwarning = previous[2]
    sys.exit(code)


def _quiet_warnings():
    """Warnings print as one line each (``micbench: warning: ...``), once per message, never as a stack excerpt."""
    import warnings

    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        from micbench.errors import one_line

        text = f"micbench: warning: {category.__name__}: {one_line(message, 200)}"
        if text not in seen:
            seen.add(text)
            print(text, file=sys.stderr)

    warnings.showwarning = show
