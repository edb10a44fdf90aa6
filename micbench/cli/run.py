"""micbench run: one scenario with one controller, its metrics table and its run folder."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import EXIT_DIVERGED, EXIT_FAILED, EXIT_OK, app, figure_formats_option
from micbench.interrupts import held


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="Scenario YAML file, or the name of a shipped scenario (`micbench scenarios` "
                                              "lists them), e.g. impact or scenarios/impact.yaml; a run folder's "
                                              "scenario.yaml repeats that run."),
    controller: str = typer.Option("mic", "--controller", "-c", help="Registered controller name, or 'package.module:Class'."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE",
                                   help="Override a scenario field (repeatable), e.g. --set object.mass=6; values are YAML."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output folder (default: results/SCENARIO/CONTROLLER/, or "
                                      "results/SCENARIO/CONTROLLER+HASH/ for a scenario changed by --set or a run folder's "
                                      "scenario.yaml, HASH naming the resolved scenario): new, empty or holding exactly one "
                                      "earlier run, which the new one replaces whole; a folder holding anything else is "
                                      "refused and left as it is."),
    format_: List[str] = typer.Option([], "--format", "-f", metavar="FORMAT",
                                      help="Figure format: png (the default), pdf or svg; repeatable or comma-separated "
                                           "(--format pdf,svg) for one figure file each."),
    no_plot: bool = typer.Option(False, "--no-plot", help="Skip the figure files (faster)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the output folder."),
    engine: str = typer.Option("auto", "--engine", help="auto: the compiled C++ loop where it is built from these sources "
                               "(it runs micbench's plant, planar and 3-D; the built-in ic, oic and mic in C++, any other "
                               "controller's law in Python, called from it), else the Python loop; compiled or python to "
                               "insist on one. manifest.json records which ran."),
    time_limit: Optional[float] = typer.Option(None, "--time-limit", min=0.001, metavar="SECONDS",
                                               help="End the run as failed (exit 4) if it has not finished after this many "
                                                    "seconds of wall time (default: no limit; Ctrl-C always ends it)."),
    max_memory: float = typer.Option(4.0, "--max-memory", min=0.001, metavar="GIB",
                                     help="Refuse (exit 2), before it starts, a run whose time series would need more "
                                          "memory than this (GiB), or than the machine has available."),
):
    """Run one scenario with one controller.

    Prints the metrics table and writes metrics.json, metrics.csv,
    timeseries.csv, scenario.yaml (the resolved scenario, after every
    --set), figure.png (or the --format ones) and manifest.json (the
    command line, the overrides, the target impedance and every file's
    SHA-256), each file atomically. `micbench run RUN_DIR/scenario.yaml`
    with the same controller and engine repeats the run's numbers byte
    for byte. A run that diverges is a result: its files are written up
    to that time, the status and time are in them, and the exit code is 3
    (4 if the run could not be done at all, e.g. a controller that cannot
    act on this plant); bad input exits with code 2. The controller runs
    in a process of its own: a plug-in that ends its process, hangs past
    --time-limit or leaves threads or processes behind cannot fake a
    result (exit 4; what it left running is ended, and the run says so).
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.analysis.metrics import compute_metrics
        from micbench.cli.app import OPTIONS
        from micbench.output.files import (
            default_out_dir,
            format_value,
            input_files_of,
            is_run_scenario,
            scenario_key,
            write_run_files,
        )
        from micbench.output.folders import output_path, run_folder, run_problems
        from micbench.scenario.loading import load_scenario
        from micbench.scenario.shipped import resolve_scenario
        from micbench.sim.loop import simulate
        from micbench.studies.isolation import RunAborted, describe_leftovers, leftovers, run_isolated

    formats = figure_formats_option(format_) if format_ or not no_plot else ()
    argv = OPTIONS.get("argv")  # (the command line as main() was given it; None where the app was called otherwise)
    overrides = list(set_)
    # a shipped scenario's name becomes its file before anything reads the path (the manifest digests the file read)
    scenario = resolve_scenario(scenario)
    scn = load_scenario(scenario, overrides)
    inputs = input_files_of(scn, scenario)  # (the files' digests as the run starts: the manifest records what it read)
    if out is not None:
        out_dir = output_path(out)
    else:  # a changed scenario has a folder of its own, named by its content: it never replaces the plain run's
        variant = scenario_key(scn) if overrides or is_run_scenario(scenario) else None
        out_dir = default_out_dir(scn.name, controller, variant)
    # the folder is claimed (locked, checked) before the simulation, and the run swapped in whole after it, once its
    # files are verified against the manifest the child wrote
    with run_folder(out_dir) as stage:
        bar = [None]

        def progress(k, n):
            if quiet or not sys.stderr.isatty():
                return
            if bar[0] is None:  # (started in this process once the child runs: no thread of it is forked)
                from rich.console import Console as _Console
                from rich.progress import Progress

                bar[0] = Progress(console=_Console(stderr=True), transient=True)
                bar.append(bar[0].add_task(f"{scn.name} / {controller}", total=n))
                bar[0].start()
            bar[0].update(bar[1], completed=k)

        def work(report):  # (in the child process)
            result = simulate(scn, controller, progress=report, source=str(scenario), engine=engine,
                              max_memory=int(max_memory * 2**30))
            result.extras["input_files"] = inputs
            left = describe_leftovers(leftovers())
            if left:
                result.extras["left_running"] = f"the controller left {left} running when the run ended; micbench ended them"
            metrics = compute_metrics(result)
            write_run_files(result, stage, metrics=metrics, plot=not no_plot, scenario_path=scenario, formats=formats,
                            argv=argv, overrides=overrides)
            target = result.extras.get("target_impedance") or {"source": "scenario"}
            return {"status": result.status, "message": result.message, "controller": result.controller, "metrics": metrics,
                    "real_time_factor": result.real_time_factor, "warnings": list(result.extras.get("warnings", [])),
                    "left_running": result.extras.get("left_running", ""),
                    "target": {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in target.items()}}

        try:
            summary, _ = run_isolated(work, time_limit=time_limit, progress=progress, adopt_orphans=True,
                                      what=f"the run of {scn.name} with {controller}")
        finally:
            if bar[0] is not None:
                bar[0].stop()
        problems = run_problems(stage)
        if problems or not (stage / "manifest.json").exists():
            raise RunAborted(f"the run's files are not those its manifest lists ({'; '.join(problems) or 'no manifest.json'}): "
                             "something wrote into the run's folder behind micbench; nothing is kept")
    code = {"ok": EXIT_OK, "diverged": EXIT_DIVERGED}.get(summary["status"], EXIT_FAILED)
    if quiet:
        typer.echo(str(out_dir))
        if summary["left_running"]:
            typer.echo(f"micbench: note: {summary['left_running']}", err=True)
        if code:
            typer.echo(f"micbench: {summary['message']}", err=True)
            raise typer.Exit(code)
        return
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    target_metric = _target_metrics()
    rows = []
    for k, v in summary["metrics"].items():
        if isinstance(v, list):
            if not v:
                continue
            v = ", ".join(f"{a:.3f}-{b:.3f}" for a, b in v[:4]) + (" ..." if len(v) > 4 else "")
        elif k.startswith("saturation_fraction") and v == 0.0:
            continue
        rows.append((f"{k} *" if target_metric(k) else k, format_value(v)))
    # the metrics that compare the run with the target impedance are starred, and the caption says which target it was
    caption = (escape(f"* vs target impedance: {_target_words(summary['target'], summary['controller'])}")
               if any(name.endswith(" *") for name, _ in rows) else None)
    table = Table(title=f"{scn.name} -- {summary['controller']}", show_lines=False, caption=caption, caption_justify="left")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for row in rows:
        table.add_row(*row)
    console = Console()
    console.print(table)
    if summary["status"] != "ok":
        console.print(f"[bold red]{escape(summary['message'])}[/]")
    elif summary["warnings"]:
        console.print(escape(f"note: numpy warned during the run: {'; '.join(summary['warnings'][:3])}"))
    if summary["left_running"]:
        console.print(escape(f"note: {summary['left_running']}"))
    console.print(f"wrote {out_dir}/  ({summary['real_time_factor']:.1f}x real time)")
    if code:
        raise typer.Exit(code)


def _target_metrics():
    """``name -> bool``: whether a metric of the run's table compares the run with the target impedance (its
    declaration's definition cites ``TARGET_NOTE``: :attr:`~micbench.analysis.metrics.MetricName.against_target`)."""
    from micbench.analysis.metrics import declaration

    def against_target(name):
        d = declaration(name)
        return d is not None and d.against_target

    return against_target


def _target_words(target, controller):
    """Which target impedance the run was measured against, in words (the manifest's ``target_impedance``)."""
    if target.get("source") != "controller":
        return "the scenario's (its impedance: M_d, K_d, K_p)"
    diagonals = "; ".join(f"{k} " + ", ".join(f"{x:.4g}" for x in target[k]) for k in ("M_d", "K_d", "K_p"))
    return f"the one controller {controller} declares (Controller.target_impedance): {diagonals}"
