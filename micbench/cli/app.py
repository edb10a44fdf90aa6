"""The typer application, the exit codes and the options every command shares (light: no heavy imports)."""

from __future__ import annotations

import typer

from micbench.errors import MicbenchError

__all__ = ["app", "UsageError", "SCENARIO_HELP", "FORMAT_HELP", "figure_formats_option", "fitted", "TEXT_COLUMNS",
           "EXIT_OK", "EXIT_REGRESSION", "EXIT_BAD_INPUT", "EXIT_DIVERGED", "EXIT_FAILED", "EXIT_INTERNAL",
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


#: the help of every argument that names a scenario: a file, or a shipped scenario's name (micbench.scenario.shipped)
SCENARIO_HELP = "Scenario YAML file, or the name of a shipped scenario (`micbench scenarios` lists them)."
#: the help of --format on the commands that draw
FORMAT_HELP = ("Figure format: png, pdf or svg; repeatable or a comma list (--format pdf,svg) for several "
               "(default: png).")


def figure_formats_option(values):
    """``--format``'s values (repeated, or comma lists: ``["pdf,svg", "png"]``) as a tuple of formats, each once, in the
    order given; ``("png",)`` where none is given.

    Raises
    ------
    UsageError
        A format that is not png, pdf or svg (exit 2, before any run).
    """
    from micbench.output.formats import FIGURE_FORMATS  # (no matplotlib: a command that draws nothing never imports it)

    names = [n.strip().lower() for v in values or () for n in str(v).split(",") if n.strip()]
    bad = [n for n in names if n not in FIGURE_FORMATS]
    if bad:
        raise UsageError(f"--format: must be {', '.join(FIGURE_FORMATS[:-1])} or {FIGURE_FORMATS[-1]} (repeatable, or a comma "
                         f"list), got {bad[0]!r}")
    return tuple(dict.fromkeys(names)) or ("png",)


#: the narrowest a wrapped column of :func:`fitted` is drawn (narrower, its text is a word a line: the rows are stacked)
TEXT_COLUMNS = 20


def fitted(console, title, columns, rows, *, lead=True, text_columns=TEXT_COLUMNS, justify="left"):
    """``rows`` as a table for ``console``'s width that never cuts or breaks a name: a rich renderable.

    ``columns`` is ``[(header, is_name)]``; a name column (a controller, a
    file, a ``module:Class``, a number) is never wrapped, and at most one
    other column wraps at spaces (rich would share a shortfall among several
    without regard to their words). A cell or a header may hold several
    lines (``\\n``); no markup is read in them. Where the table does not fit
    (every name whole, the wrapped column at least ``text_columns`` wide or
    as wide as its longest word), each row is stacked into two columns: the
    first name, then every other cell on lines of its own, labelled with its
    header (the second cell unlabelled where ``lead``). Where even that does
    not fit, the rows are plain lines: a name then stays whole on a line of
    its own, broken only if it is wider than the terminal itself.
    ``justify="right"`` right-aligns the name columns after the first
    (numbers).
    """
    from rich.cells import cell_len
    from rich.console import Group
    from rich.markup import escape
    from rich.padding import Padding
    from rich.table import Table

    def needs(kinds, table_rows):
        """The columns a table of ``kinds`` (is_name per column) needs: names whole, text at its narrowest readable."""
        total = 3 * len(kinds) + 1  # (a space each side of a cell, and the rules between and around the cells)
        for k, is_name in enumerate(kinds):
            cells = [str(r[k]) for r in table_rows]
            if is_name:
                total += max((cell_len(line) for c in cells for line in c.splitlines()), default=1)
            else:
                total += max([text_columns] + [cell_len(w) for c in cells for w in c.split()])
        return total

    if sum(not n for _, n in columns) > 1:
        raise ValueError("fitted: at most one column that wraps")

    def plain(value, style=""):
        """``value`` as text, no markup read in it; through the console's render_str, which puts it in the stream's
        encoding (ASCII stand-ins, micbench.cli._rich_in) before the table measures it."""
        return console.render_str(str(value), style=style, markup=False, emoji=False, highlight=False)

    # (measured as they will be written: in the stream's encoding)
    rows = [[plain(c).plain for c in row] for row in rows]
    columns = [(plain(h).plain, is_name) for h, is_name in columns]
    heads = [h for h, _ in columns]
    labels = [h.replace("\n", " ") for h in heads]
    if needs([n for _, n in columns], [heads] + [list(r) for r in rows]) <= console.width:
        table = Table(title=escape(title))
        for k, (header, is_name) in enumerate(columns):
            table.add_column(header, no_wrap=is_name, justify=justify if is_name and k else "left")
        for row in rows:
            table.add_row(*(plain(c) for c in row))
        return table
    labelled = [[(h, str(c)) for h, c in zip(labels[1:], row[1:]) if str(c)] for row in rows]
    details = [["\n".join(c if k == 0 and lead else f"{h}: {c}" for k, (h, c) in enumerate(cells))] for cells in labelled]
    if needs([True, False], [[heads[0], " / ".join(labels[1:])]] + [[r[0]] + d for r, d in zip(rows, details)]) <= console.width:
        table = Table(title=escape(title))
        table.add_column(heads[0], no_wrap=True)
        table.add_column(" / ".join(labels[1:]))
        for row, (cell,) in zip(rows, details):
            table.add_row(plain(row[0]), plain(cell))
        return table
    parts = [plain(title, style="bold")]
    for row, cells in zip(rows, labelled):
        parts.append(plain(row[0], style="bold"))
        parts.append(Padding(plain("\n".join(f"{h}: {c}" for h, c in cells)), (0, 0, 0, 2)))
    return Group(*parts)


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
