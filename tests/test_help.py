"""Every command's --help, rendered as a terminal shows it: no stale claim, no markup eaten, no option that is not there.

The commands are taken from the typer app itself (every registered command
and group, and the commands of each group), so a new command is covered
without a change here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer
from rich.text import Text

from micbench.cli import app, main

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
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


# --------------------------------------------------------------------------
# terminal output that respects names and numbers
# --------------------------------------------------------------------------
def _output(args, capsys, monkeypatch, columns):
    monkeypatch.setenv("COLUMNS", str(columns))
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    assert exc.value.code in (0, None), out.err
    return out.out


@pytest.mark.parametrize("where", ["repository", "elsewhere"])
@pytest.mark.parametrize("columns", [80, 60])
def test_list_never_cuts_a_name(where, columns, capsys, monkeypatch, tmp_path):
    from micbench.controllers import describe_controllers
    from micbench.scenario.shipped import default_scenarios, library_scenarios

    monkeypatch.chdir(REPO if where == "repository" else tmp_path)
    text = _output(["list"], capsys, monkeypatch, columns)
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= columns
    words = {w for line in text.splitlines() for w in re.split(r"[\s│┃]+", line)}
    names = [n for row in describe_controllers() for n in (row[0], row[2].split()[0])]
    names += [str(p) for p in default_scenarios() + default_scenarios(spatial=True)] if where == "repository" else list(library_scenarios())
    assert not [n for n in names if n not in words], text  # (at 60 columns a 52-character module:Class still fits a line)


@pytest.mark.parametrize("columns", [80, 60])
def test_stability_never_breaks_a_pole(columns, capsys, monkeypatch):
    from micbench.analysis.twomass import two_mass_model, two_mass_report

    text = _output(["stability", "--model", "two-mass", "--poles", "6"], capsys, monkeypatch, columns)
    assert max(len(line) for line in text.splitlines()) <= columns
    words = {w for line in text.splitlines() for w in re.split(r"[\s│┃:]+", line)}
    report = two_mass_report(two_mass_model(["controller=mic"]))
    values = [v for m in report.modes[:6] for v in (f"{m.pole.real:.6f}{m.pole.imag:+.6f}j", f"{m.magnitude:.6f}", f"{m.rate:.4g}",
                                                   f"{m.frequency:.4g}", f"{m.damping:.3g}")]
    assert values and not [v for v in values if v not in words], text


def test_metrics_is_a_terminal_table_and_markdown_on_request(capsys, monkeypatch):
    from micbench.analysis.metrics import METRICS, metrics_markdown

    text = _output(["metrics"], capsys, monkeypatch, 80)
    assert "|---|" not in text and "┃ metric" in text and "…" not in text
    words = {w for line in text.splitlines() for w in re.split(r"[\s│┃/]+", line)}
    assert not [part for m in METRICS for part in m.name.split(" / ") if part not in words]
    assert _output(["metrics", "--format", "md"], capsys, monkeypatch, 80) == metrics_markdown()
