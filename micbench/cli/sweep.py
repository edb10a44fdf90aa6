"""micbench sweep: grids and seeded Monte Carlo of one scenario and controller, resumable, local or on Dask."""

from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import SCENARIO_HELP, app
from micbench.interrupts import held


@app.command()
def sweep(
    scenario: Path = typer.Argument(..., help=SCENARIO_HELP),
    controller: str = typer.Option("mic", "--controller", "-c", help="Registered controller name, or 'package.module:Class'."),
    grid: List[str] = typer.Option([], "--grid", "-g", metavar="KEY=START:STOP:COUNT",
                                   help="A grid key (repeatable: their product; KEY\\[n]=... broadcasts to an n-vector)."),
    random: List[str] = typer.Option([], "--random", "-r", metavar="KEY=DIST(...)",
                                     help="A random key: uniform(a,b), normal(mean,std), loguniform(a,b), choice(v1,...)."),
    samples: int = typer.Option(0, "--samples", "-n", min=0, help="Random draws (per grid point)."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1, help="Seed of the random draws (0 to 2**63 - 1)."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a scenario field under every point."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="The sweep's folder (default: results/sweep/SCENARIO_CONTROLLER/)."),
    max_points: int = typer.Option(100_000, "--max-points", min=1,
                                   help="Refuse, before any run, a sweep of more points than this."),
    max_memory: float = typer.Option(2.0, "--max-memory", min=0.001, metavar="GIB",
                                     help="Refuse, before any run, a sweep whose table, or any of whose runs' time series, "
                                          "would take more memory than this (GiB; the table about 16 KiB a point)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted sweep: skip its finished points."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Local worker processes (default: the CPU count)."),
    executor: str = typer.Option("local", "--executor", help="local (processes) or dask (a cluster; pip install 'micbench\\[dask]')."),
    time_limit: Optional[float] = typer.Option(None, "--time-limit", min=0.001, metavar="SECONDS",
                                               help="A point still running after this many seconds of wall time is ended and "
                                                    "fails (default: 120 s + 20 s per simulated second)."),
    no_time_limit: bool = typer.Option(False, "--no-time-limit", help="No wall-time limit on a point."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler",
                                            help="The Dask scheduler's address, e.g. tcp://10.0.0.5:8786; a scheduler that does not "
                                                 "answer within 10 s is an error (exit 2)."),
):
    """Run a grid or a seeded Monte Carlo of one scenario and controller: one row per point, every metric.

    Each finished point is saved at once (OUT/points/); the table
    (OUT/sweep.csv and OUT/sweep.parquet) is written at the end, or on
    Ctrl-C with the points finished so far, which --resume then skips.
    The table is the same whichever executor and number of workers ran it.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        from micbench.output.files import safe_component
        from micbench.output.folders import output_path
        from micbench.scenario.loading import load_scenario
        from micbench.scenario.shipped import resolve_scenario
        from micbench.studies.sweep import run_sweep, sweep_points

    scenario = resolve_scenario(scenario)  # (a shipped scenario's name: its file, which every point and record names)
    scn = load_scenario(scenario, set_)
    points = sweep_points(grid, random, samples=samples, seed=seed, max_points=max_points,
                          max_table_bytes=int(max_memory * 1024**3))
    folder = output_path(out) if out is not None else Path("results") / "sweep" / f"{scn.name}_{safe_component(controller)}"
    # the bar starts at its first update: the points are checked in a forked child, which must not inherit its thread
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), transient=True)
    task = bar.add_task("checking points", total=len(points))

    def checking(done, total):
        if not bar.live.is_started:
            bar.start()
        bar.update(task, completed=done)

    def progress(done, total):
        if not bar.live.is_started:
            bar.start()
        bar.update(task, description="sweep", completed=done)

    try:
        result = run_sweep(scenario, controller, points, folder, overrides=set_, resume=resume, executor=executor,
                           jobs=jobs or os.cpu_count() or 1, scheduler=scheduler, progress=progress, checking=checking,
                           isolate=True, time_limit=None if no_time_limit else (time_limit or "default"),
                           max_memory=int(max_memory * 1024**3))
    finally:
        bar.stop()
    bad = sum(r.get("status") != "ok" for r in result.rows)
    typer.echo(f"{len(result.rows)} points ({bad} not ok) -> {folder / 'sweep.csv'}, {folder / 'sweep.parquet'}")
