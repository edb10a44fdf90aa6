"""Every command's --help, rendered as a terminal shows it: no stale claim, no markup eaten, no option that is not there.

The commands are taken from the typer app itself (every registered command
and group, and the commands of each group), so a new command is covered
without a change here.
"""

from __future__ import annotations

import re

import pytest
import typer
from rich.text import Text

from micbench.cli import app, main

pytestmark = pytest.mark.unit

#: the width the help is rendered at (a fixed one: the wrapping, and so the checks, do not depend on the terminal)
WIDTH = 100
#: claims that are no longer true: the compiled engine runs planar and 3-D scenarios
STALE = [re.compile(r"planar[- ]only", re.IGNORECASE), re.compile(r"compiled[^.;]*\(planar\)", re.IGNORECASE)]


def _commands(command, path=()):
    """``(path, click command)`` of ``command`` and of everything under it, the root first."""
    yield path, command
    if hasattr(command, "commands"):  # (a group; typer vendors its own click)
        for name, sub in sorted(command.commands.items()):
            yield from _commands(sub, path + (name,))


ROOT = typer.main.get_command(app)
COMMANDS = list(_commands(ROOT))


def _texts(command):
    """The help texts of ``command`` as written in the code: its docstring, its epilog and every parameter's help."""
    texts = [command.help or "", command.epilog or ""]
    texts += [getattr(p, "help", None) or "" for p in command.params]
    return [t for t in texts if t]


def _rendered(path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", str(WIDTH))
    monkeypatch.delenv("TERMINAL_WIDTH", raising=False)
    with pytest.raises(SystemExit) as exc:
        main([*path, "--help"])
    out = capsys.readouterr()
    assert exc.value.code == 0, out.err
    return out.out


def _flat(text):
    """Rendered help with the boxes' rules and every run of white space made one space (a phrase wrapped over two lines
    reads as one)."""
    return " ".join(re.sub(r"[│╭╮╰╯─┃━]", " ", text).split())


def test_every_command_is_covered():
    names = {" ".join(p) for p, _ in COMMANDS}
    assert {"run", "compare", "stability", "sweep", "list", "metrics", "check-controller", "pose", "scenarios",
            "scenarios copy", "report", "summary", "check"} <= names, names
    assert len(COMMANDS) == len({p for p, _ in COMMANDS})


@pytest.mark.parametrize("path, command", COMMANDS, ids=[" ".join(p) or "micbench" for p, _ in COMMANDS])
def test_the_help_renders_whole_and_claims_nothing_stale(path, command, capsys, monkeypatch):
    text = _rendered(path, capsys, monkeypatch)
    assert "Usage: micbench" in text and max(len(line) for line in text.splitlines()) <= WIDTH
    flat = _flat(text)
    for pattern in STALE:
        for written in _texts(command) + [flat]:
            assert not pattern.search(written), f"{' '.join(path)}: stale claim {pattern.search(written).group(0)!r}"
    for written in _texts(command):
        # nothing in square brackets is taken for rich markup and dropped (write \\[dask] for a literal [dask])
        meant = written.replace("\\[", "[")
        assert Text.from_markup(written).plain == meant, f"{' '.join(path)}: markup eaten in {written!r}"
        for token in re.findall(r"\S*\[[^\]\s]*\]\S*", meant):
            assert token.rstrip(".,;:)") in flat, f"{' '.join(path)}: {token!r} is not in the help as rendered"


def _options(command):
    return {"--help"} | {opt for p in command.params for opt in list(getattr(p, "opts", [])) + list(getattr(p, "secondary_opts", []))}


def test_the_executor_help_shows_the_dask_extra(capsys, monkeypatch):
    assert "pip install 'micbench[dask]'" in _flat(_rendered(("sweep",), capsys, monkeypatch))


@pytest.mark.parametrize("path, command", COMMANDS, ids=[" ".join(p) or "micbench" for p, _ in COMMANDS])
def test_every_option_a_help_text_mentions_exists(path, command):
    """An option a command's help names is the command's own, its subcommands', or that of the command it names
    (``micbench NAME ... --option``)."""
    by_name = {" ".join(p): c for p, c in COMMANDS}
    own = _options(command) | {o for p, c in COMMANDS if p[:len(path)] == path and path for o in _options(c)}
    for written in _texts(command):
        for sentence in re.split(r"(?<=[.;])\s", written):
            named = re.findall(r"micbench ((?:[a-z-]+ ?)+)", sentence)
            elsewhere = set()
            for words in named:
                words = words.split()
                for k in range(len(words), 0, -1):
                    if " ".join(words[:k]) in by_name:
                        elsewhere |= _options(by_name[" ".join(words[:k])])
                        break
            for option in re.findall(r"(?<![\w-])--[a-z][a-z-]*[a-z]", sentence):
                assert option in own | elsewhere, f"{' '.join(path) or 'micbench'}: its help names {option}, which is not there"
