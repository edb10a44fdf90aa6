"""micbench scenarios: the scenarios micbench ships, listed, and copied into a folder to edit."""

from __future__ import annotations

import os
from pathlib import Path
from typing import List

import typer

from micbench.cli.app import UsageError, app, fitted
from micbench.interrupts import held

scenarios_app = typer.Typer(no_args_is_help=False, add_completion=False, pretty_exceptions_enable=False)
app.add_typer(scenarios_app, name="scenarios")


@scenarios_app.callback(invoke_without_command=True)
def scenarios(ctx: typer.Context):
    """List the scenarios micbench ships (name, space, description): every command takes a name where it takes a file.

    `micbench run impact` runs the shipped impact.yaml from any folder (a file
    of that path, where there is one, is read instead). `micbench scenarios
    copy NAME... --to DIR` (or --all) copies scenarios into a folder to edit,
    each 3-D one in DIR/spatial/ with the URDF files it reads beside it.
    """
    if ctx.invoked_subcommand is not None:
        return
    with held():  # (an interrupt during these imports is delivered once they are done)
        from rich.console import Console

        from micbench.scenario.shipped import library_entries, library_folder

    console = Console()
    rows = [(e.name, e.space, e.description) for e in library_entries()]
    console.print(fitted(console, f"scenarios micbench ships ({library_folder()})",
                         [("name", True), ("space", True), ("description", False)], rows))


@scenarios_app.command("copy")
def copy(
    names: List[str] = typer.Argument(None, metavar="[NAME]...", help="Shipped scenarios to copy (`micbench scenarios` lists them)."),
    to: Path = typer.Option(Path("."), "--to", metavar="DIR", help="The folder to copy into (made if missing); 3-D scenarios go "
                                                                   "into its spatial/ subfolder."),
    all_: bool = typer.Option(False, "--all", help="Copy every shipped scenario."),
    force: bool = typer.Option(False, "--force", help="Replace files that exist already (without it they are refused)."),
):
    """Copy shipped scenarios into a folder to edit: each file written whole (atomically), and said.

    A scenario that reads a URDF file gets the file beside it and its urdf:
    lines pointing at it, so the copy loads where it is, to the same scenario.
    A file that exists already is refused (exit 2) before anything is
    written, unless --force. Copied into DIR/scenarios with --all, the copies
    are the set compare, summary and report run by default from DIR.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.scenario.shipped import copy_plan, library_scenarios

    if all_ == bool(names):
        raise UsageError("give the names of the scenarios to copy, or --all (not both)" if all_ else
                         "give the names of the scenarios to copy (micbench scenarios lists them), or --all")
    plan = copy_plan(list(library_scenarios()) if all_ else names)
    targets = [to / f.relative for f in plan]
    existing = [t for t in targets if os.path.lexists(t)]
    if existing and not force:
        shown = ", ".join(str(t) for t in existing[:3]) + (f" and {len(existing) - 3} more" if len(existing) > 3 else "")
        raise UsageError(f"{shown} exist{'s' if len(existing) == 1 else ''} already; nothing was copied (--force replaces "
                         f"{'it' if len(existing) == 1 else 'them'})")
    for f, target in zip(plan, targets):
        _write_new(target, f.data, replace=force)
        typer.echo(f"wrote {target}")


def _write_new(path, data, *, replace):
    """Write ``data`` to ``path`` whole: through a temporary file in its folder, then a rename (``replace``) or a hard
    link, which fails where a file appeared there meanwhile, so that without ``replace`` nothing is ever overwritten.

    Raises
    ------
    UsageError
        The file exists (and ``replace`` is off).
    """
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # (mkstemp makes it 0600: give it a plain file's permissions)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if replace:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise UsageError(f"{path} exists already (it appeared while copying); --force replaces it") from None
            except OSError:  # (a file system without hard links: created exclusively, then written)
                try:
                    out = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
                except FileExistsError:
                    raise UsageError(f"{path} exists already (it appeared while copying); --force replaces it") from None
                with os.fdopen(out, "wb") as fh:
                    fh.write(data)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
