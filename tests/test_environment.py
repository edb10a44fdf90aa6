"""Odd environments and the command line's edges: any output encoding, any MPLBACKEND, nothing written outside --out.

Under an ASCII or Latin-1 standard output (PYTHONIOENCODING, or the C locale
without Python's UTF-8 mode) every command exits as it does under UTF-8 and
writes only bytes of that encoding: rich's tables in ASCII boxes, the symbols
the encoding lacks as ASCII stand-ins, columns still straight. An invalid or
interactive MPLBACKEND changes nothing (micbench draws on Agg, the library
too, without switching a caller's pyplot backend). With HOME and the XDG
folders empty and MPLCONFIGDIR unset, a run writes its output folder and
nothing else (matplotlib's font list goes into a temporary folder of
micbench's that is removed). ``micbench --version`` names the version; a
bare ``micbench`` prints the help and no empty error line.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "micbench.cli"]
IMPACT = str(REPO / "scenarios" / "impact.yaml")


def _micbench(args, env=None, **kw):
    kw.setdefault("timeout", 300)
    kw.setdefault("cwd", REPO)
    return subprocess.run(CLI + args, capture_output=True, env={**os.environ, **(env or {})}, **kw)


# --------------------------------------------------------------------------
# encodings
# --------------------------------------------------------------------------
ENCODINGS = {"ascii": {"PYTHONIOENCODING": "ascii"}, "latin-1": {"PYTHONIOENCODING": "latin-1"},
             "C-locale": {"LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"}}
COMMANDS = {"list": ["list"], "metrics": ["metrics"], "stability": ["stability", IMPACT],
            "run": ["run", IMPACT, "--no-plot", "--set", "simulation.duration=0.3", "--out", "{tmp}/run"]}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("encoding", ENCODINGS)
def test_every_command_writes_in_the_streams_encoding(tmp_path, encoding, command):
    args = [a.format(tmp=tmp_path) for a in COMMANDS[command]]
    p = _micbench(args, env=ENCODINGS[encoding])
    assert p.returncode == 0, p.stderr.decode(errors="replace")
    assert b"Traceback" not in p.stderr and b"internal error" not in p.stderr
    codec = "latin-1" if encoding == "latin-1" else "ascii"
    text = p.stdout.decode(codec)  # (strict: every byte is the encoding's, none is UTF-8 pushed underneath)
    if command in ("list", "run", "stability"):  # rich's tables: ASCII boxes where the encoding is not UTF-8
        assert "+---" in text or "|---" in text or "+--" in text, text[:400]
        assert "━" not in text and "┃" not in text
    if command == "metrics":
        assert "| metric " in text  # (a rich table: the header's first cell)


def test_symbols_the_encoding_lacks_become_ascii_and_the_table_stays_straight(tmp_path):
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "symbols.yaml").write_text("description: θ ± 0.1 × 2 ≥ 1 — done …\n", encoding="utf-8")
    p = _micbench(["list"], env={"PYTHONIOENCODING": "ascii", "COLUMNS": "120"}, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    text = p.stdout.decode("ascii")
    assert "theta +/- 0.1 x 2 >= 1 -- done ..." in text
    table = text[text.index("scenarios (scenarios/)"):].splitlines()[1:]
    rows = [line for line in table if line.startswith(("|", "+"))]
    assert len(rows) >= 4 and len({len(line) for line in rows}) == 1, rows  # (every line of the box as wide as the others)
    latin = _micbench(["list"], env={"PYTHONIOENCODING": "latin-1", "COLUMNS": "120"}, cwd=tmp_path).stdout.decode("latin-1")
    assert "theta ± 0.1 × 2 >= 1 -- done ..." in latin  # (what Latin-1 has is kept)


def test_an_error_line_in_ascii_keeps_its_meaning():
    p = _micbench(["run", "θ±.yaml"], env={"PYTHONIOENCODING": "ascii"})
    assert p.returncode == 2
    line = p.stderr.decode("ascii").strip()
    assert line.startswith("micbench: error: ") and "theta+/-.yaml" in line and "\n" not in line


# --------------------------------------------------------------------------
# the matplotlib backend
# --------------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["nonsense", "TkAgg", "module://no.such.backend"])
def test_any_mplbackend_draws_the_figure(tmp_path, backend):
    out = tmp_path / "run"
    env = {"MPLBACKEND": backend, "DISPLAY": "", "WAYLAND_DISPLAY": ""}
    p = _micbench(["run", IMPACT, "--set", "simulation.duration=0.3", "-q", "--out", str(out)], env=env)
    assert p.returncode == 0, p.stderr
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_stability_map_and_comparison_figures_under_an_invalid_mplbackend(tmp_path):
    p = _micbench(["compare", "mic", "oic", "--scenario", IMPACT, "--set", "simulation.duration=0.3", "-j", "2", "-q",
                   "--out", str(tmp_path / "cmp")], env={"MPLBACKEND": "nonsense"})
    assert p.returncode == 0, p.stderr
    assert sorted(p.name for p in (tmp_path / "cmp").glob("*.png")) == ["impact_mic_vs_oic.png", "mic_vs_oic_overview.png"]


LIBRARY = """
import matplotlib.pyplot as plt  # a caller's session, with a figure open
before = plt.figure()
backend = plt.get_backend()
from micbench import load_scenario, plot_result, simulate
fig = plot_result(simulate(load_scenario("scenarios/impact.yaml", ["simulation.duration=0.2"]), "mic"))
fig.savefig(r"{png}")
assert plt.get_fignums() == [before.number], plt.get_fignums()  # (not closed by a backend switch)
assert plt.get_backend() == backend, (plt.get_backend(), backend)
assert type(fig.canvas).__name__ == "FigureCanvasAgg"
print("ok")
"""


def test_the_library_draws_without_touching_the_callers_backend(tmp_path):
    p = subprocess.run([sys.executable, "-c", LIBRARY.format(png=tmp_path / "f.png")], capture_output=True, text=True, cwd=REPO,
                       env={**os.environ, "MPLBACKEND": "agg"}, timeout=300)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_the_library_imports_matplotlib_under_an_invalid_mplbackend(tmp_path):
    code = ("import os, micbench.output.figures, matplotlib; "
            "print(os.environ['MPLBACKEND'], matplotlib.get_backend())")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300,
                       env={**os.environ, "MPLBACKEND": "nonsense", "DISPLAY": ""})
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["nonsense", "agg"]  # (the caller's environment as it was; matplotlib on its default)


# --------------------------------------------------------------------------
# nothing written outside the output folder, matplotlib's caches included
# --------------------------------------------------------------------------
def _tree(folder):
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*"))


@pytest.mark.parametrize("command", ["run", "compare"])
def test_a_run_writes_nothing_outside_its_output_folder(tmp_path, command):
    home, temp, cwd = (tmp_path / name for name in ("home", "tmp", "cwd"))
    for folder in (home, temp, cwd):
        folder.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("MPLCONFIGDIR", "XDG_CACHE_HOME", "XDG_CONFIG_HOME")}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"), XDG_CONFIG_HOME=str(home / ".config"), TMPDIR=str(temp),
               PYTHONDONTWRITEBYTECODE="1")
    out = tmp_path / "out"
    args = (["run", IMPACT, "--set", "simulation.duration=0.3", "-q", "--out", str(out)] if command == "run" else
            ["compare", "mic", "oic", "--scenario", IMPACT, "--set", "simulation.duration=0.3", "-j", "2", "-q", "--out", str(out)])
    p = subprocess.run(CLI + args, capture_output=True, text=True, cwd=cwd, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    assert any(name.endswith(".png") for name in _tree(out))  # (a figure was drawn: matplotlib had a font list to build)
    assert _tree(home) == [] and _tree(temp) == [] and _tree(cwd) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cwd", "home", "out", "tmp"]


def test_the_matplotlib_folder_of_a_killed_micbench_is_removed_by_the_next(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"micbench-matplotlib-{dead.pid}-0123456789abcdef"
    alive = tmp_path / f"micbench-matplotlib-{os.getpid()}-0123456789abcdef"  # (this process runs: its folder is kept)
    other = tmp_path / "micbench-matplotlib-notes"
    for folder in (stale, alive, other):
        folder.mkdir()
        (folder / "fontlist-v390.json").write_text("{}")
    env = {k: v for k, v in os.environ.items() if k != "MPLCONFIGDIR"}  # (micbench's own folder is what is checked)
    p = subprocess.run(CLI + ["list"], capture_output=True, env={**env, "TMPDIR": str(tmp_path)}, cwd=REPO, timeout=300)
    assert p.returncode == 0, p.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([alive.name, other.name])


def test_mplconfigdir_given_is_the_users_choice(tmp_path):
    mine = tmp_path / "mpl"
    p = _micbench(["run", IMPACT, "--set", "simulation.duration=0.2", "-q", "--out", str(tmp_path / "out")],
                  env={"MPLCONFIGDIR": str(mine)})
    assert p.returncode == 0, p.stderr
    assert any(name.startswith("fontlist") for name in _tree(mine))


# --------------------------------------------------------------------------
# --version, a bare micbench, usage errors
# --------------------------------------------------------------------------
def test_version_prints_the_version_without_heavy_imports():
    from micbench import __version__

    p = subprocess.run([sys.executable, "-X", "importtime", "-m", "micbench.cli", "--version"], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert p.returncode == 0 and p.stdout == f"micbench {__version__}\n"
    imported = {line.split("|")[-1].strip().split(".")[0] for line in p.stderr.splitlines() if line.startswith("import time:")}
    assert "typer" in imported and not imported & {"numpy", "matplotlib", "pinocchio", "pandas", "scipy"}


def test_a_bare_micbench_prints_the_help_and_no_error_line():
    p = _micbench([], env={"COLUMNS": "100"})
    assert p.returncode == 2  # (click's code for a group called without a command; git says 1)
    assert b"Usage: micbench" in p.stdout and b"Commands" in p.stdout
    assert p.stderr == b""


@pytest.mark.parametrize("args, command", [(["run"], "micbench run"), (["run", IMPACT, "--engine"], "micbench run"),
                                           (["--debug", "sweep", IMPACT, "--grid"], "micbench sweep"), (["--version=3"], "micbench"),
                                           (["--debug"], "micbench"), (["nosuch"], "micbench"),
                                           (["compare", "mic", "--jobs", "x"], "micbench compare")])
def test_usage_errors_are_one_line_that_says_something(args, command):
    p = _micbench(args)
    lines = p.stderr.decode().strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("micbench: error: ")
    what = lines[0][len("micbench: error: "):]
    assert what and not what.startswith(("(", " ")) and f"({command} --help tells what is allowed)" in what
