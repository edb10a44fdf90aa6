"""micbench run: one scenario with one controller, its metrics table and its run folder."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import EXIT_DIVERGED, EXIT_FAILED, EXIT_OK, app
from micbench.interrupts import held


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="Scenario YAML file, e.g. scenarios/impact.yaml."),
    controller: str = typer.Option("mic", "--controller", "-c", help="Registered controller name, or 'package.module:Class'."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE",
                                   help="Override a scenario field (repeatable), e.g. --set object.mass=6; values are YAML."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output folder (default: results/SCENARIO/CONTROLLER/): new, "
                                      "empty or holding a previous run, which the new one replaces whole."),
    no_plot: bool = typer.Option(False, "--no-plot", help="Skip figure.png (faster)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the output folder."),
    engine: str = typer.Option("auto", "--engine", help="auto: the compiled C++ loop where it can run the scenario "
                               "(planar scenarios, built-in controllers), else the Python loop; "
                               "compiled or python to insist on one. manifest.json records which ran."),
):
    """Run one scenario with one controller.

    Prints the metrics table and writes metrics.json, metrics.csv,
    timeseries.csv, figure.png and manifest.json (each file atomically).
    A run that diverges is a result: its files are written up to that time,
    the status and time are in them, and the exit code is 3 (4 if the run
    could not be done at all, e.g. a controller that cannot act on this
    plant); bad input exits with code 2.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.analysis.metrics import compute_metrics
        from micbench.output.files import default_out_dir, format_value, write_run_files
        from micbench.output.folders import output_path, run_folder
        from micbench.scenario.loading import load_scenario
        from micbench.sim.loop import simulate

    scn = load_scenario(scenario, set_)
    out_dir = output_path(out) if out is not None else default_out_dir(scn.name, controller)
    # the folder is claimed (locked, checked writable) before the simulation, and the run swapped in whole after it
    with run_folder(out_dir) as stage:
        progress = None
        if not quiet and sys.stderr.isatty():
            from rich.progress import Progress

            bar = Progress(transient=True)
            task = bar.add_task(f"{scn.name} / {controller}", total=scn.simulation.samples + 1)
            bar.start()
            progress = lambda k, n: bar.update(task, completed=k)  # noqa: E731
        try:
            result = simulate(scn, controller, progress=progress, source=str(scenario), engine=engine)
        finally:
            if progress is not None:
                bar.stop()
        metrics = compute_metrics(result)
        write_run_files(result, stage, metrics=metrics, plot=not no_plot, scenario_path=scenario)
    code = {"ok": EXIT_OK, "diverged": EXIT_DIVERGED}.get(result.status, EXIT_FAILED)
    if quiet:
        typer.echo(str(out_dir))
        if code:
            typer.echo(f"micbench: {result.message}", err=True)
            raise typer.Exit(code)
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from micbench.analysis.metrics import METRICS

    units = {}
    for m in METRICS:
        for part in m.name.split(" / "):
            units[part.split("<")[0].rstrip("_")] = m.unit
    table = Table(title=f"{scn.name} -- {result.controller}", show_lines=False)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, v in metrics.items():
        if isinstance(v, list):
            if not v:
                continue
            v = ", ".join(f"{a:.3f}-{b:.3f}" for a, b in v[:4]) + (" ..." if len(v) > 4 else "")
        elif k.startswith("saturation_fraction") and v == 0.0:
            continue
        table.add_row(k, format_value(v))
    console = Console()
    console.print(table)
    if result.status != "ok":
        console.print(f"[bold red]{escape(result.message)}[/]")
    elif result.extras.get("warnings"):
        console.print(escape(f"note: numpy warned during the run: {'; '.join(result.extras['warnings'][:3])}"))
    console.print(f"wrote {out_dir}/  ({result.real_time_factor:.1f}x real time)")
    if code:
        raise typer.Exit(code)
