"""micbench bench: the benchmark suite of the repository's benchmarks/ folder (a developer tool)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from micbench.cli.app import UsageError, app
from micbench.interrupts import held


@app.command()
def bench(
    out: str = typer.Option("results/bench.md", "--out", "-o", help="The Markdown report."),
    quick: bool = typer.Option(False, "--quick", help="A short smoke run (fewer controllers, scenarios and sizes)."),
    jobs: int = typer.Option(2, "--jobs", "-j", min=1, help="Workers for the timed comparison."),
):
    """Run the benchmark suite and write results/bench.md (with the machine it ran on).

    A table of the speed targets met or missed; the whole first command
    and --help as processes; step cost per controller (plant and
    controller separately); the real-time factor of every planar and 3-D
    scenario on both engines, with the compiled engine's own counters;
    plug-ins on the compiled plant; the wall time of the whole
    three-controller comparison; the compiled engine's step cost on
    generated scenarios of 2-4 arms and 2-7 joints per arm in the plane and
    in 3-D, with the fitted exponent against the degrees of freedom; and a
    profile of the Python engine. Timings are measurements, not tests; a
    full run takes several minutes.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.output.folders import output_file

    out = output_file(out)
    _benchmark_suite().write_bench(out, quick=quick, jobs=jobs, progress=lambda msg: typer.echo(msg, err=True))
    typer.echo(f"wrote {out}")


def _benchmark_suite():
    """The repository's benchmarks/bench.py (a developer tool, not part of the installed package)."""
    import importlib

    root = Path(__file__).resolve().parents[2]
    if not (root / "benchmarks" / "bench.py").is_file():
        raise UsageError("the benchmark suite is a developer tool in the repository's benchmarks/ folder; run micbench bench "
                         "from a checkout installed with pip install -e .")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module("benchmarks.bench")
