"""micbench list, check-controller and metrics: what is installed, the plug-in conformance checks, the metrics."""

from __future__ import annotations

from pathlib import Path

import typer

from micbench.cli.app import UsageError, app, fitted
from micbench.interrupts import held


@app.command("list")
def list_():
    """List the controllers (name, summary, source), the scenarios (the working folder's scenarios/ and
    scenarios/spatial/, or where it has no scenarios/ folder the ones micbench ships) and whether the compiled engine is
    built."""
    with held():  # (an interrupt during these imports is delivered once they are done)
        from rich.console import Console

        from micbench.controllers import describe_controllers
        from micbench.errors import ScenarioError, one_line
        from micbench.scenario.reading import read_text_file, read_yaml
        from micbench.scenario.shipped import default_scenarios, library_entries

    console = Console()
    console.print(fitted(console, "controllers", [("name", True), ("summary", False), ("source", True)], describe_controllers()))
    if Path("scenarios").is_dir():
        rows = []
        try:
            files = default_scenarios() + default_scenarios(spatial=True)
        except ScenarioError:  # (a scenarios/ folder with no planar file: its 3-D ones, if any)
            files = default_scenarios(spatial=True)
        for path in files:
            try:
                data = read_yaml(read_text_file(path), source=str(path)) or {}
                desc = one_line(data.get("description", ""), 200) if isinstance(data, dict) else "(not a mapping)"
            except ScenarioError as exc:
                desc = f"(not a scenario: {one_line(exc.reason, 80)})"
            rows.append((str(path), desc))
        console.print(fitted(console, "scenarios (scenarios/)", [("file", True), ("description", False)], rows))
    else:
        rows = [(e.name, e.space, e.description) for e in library_entries()]
        console.print(fitted(console, "scenarios (shipped: run one by name; micbench scenarios copy NAME)",
                             [("name", True), ("space", True), ("description", False)], rows))
    from micbench.engine import compiled as fastloop

    if fastloop.available():
        console.print("engine: compiled (micbench/_engine.cpp is built; --engine python for the Python loop)")
    else:
        console.print(f"engine: python only ({fastloop.unavailable_reason()})")


@app.command("check-controller")
def check_controller(
    controller: str = typer.Argument(..., help="Registered name or 'package.module:Class'."),
    scenario: Path = typer.Option(Path("impact"), "--scenario",
                                  help="Scenario to step on: a YAML file, or the name of a shipped scenario (`micbench "
                                       "scenarios` lists them); default: the shipped impact, from any folder."),
):
    """Run the conformance checks every controller must pass (exit 1 if any fails).

    Gains are a frozen dataclass with defaults; the controller builds on the
    scenario; its command has the plant's shape and is finite; its state is a
    flat array; its step is pure in (t, measurement, state); the closed loop
    runs and is deterministic.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from rich.console import Console
        from rich.table import Table

        from micbench.scenario.shipped import resolve_scenario
        from micbench.studies.conformance import check_controller as run_checks
        from micbench.studies.isolation import run_isolated

    scenario = resolve_scenario(scenario)

    # (in a child: a plug-in that ends its process cannot pass the checks by exiting 0)
    checks, _ = run_isolated(lambda report: run_checks(controller, str(scenario)), what=f"the conformance checks of {controller}")
    table = Table(title=f"check-controller {controller}")
    table.add_column("check")
    table.add_column("result")
    table.add_column("detail")
    for c in checks:
        table.add_row(c.name, "[green]pass[/]" if c.passed else "[bold red]FAIL[/]", c.detail)
    Console().print(table)
    if not all(c.passed for c in checks):
        raise typer.Exit(1)


@app.command()
def metrics(
    format_: str = typer.Option("table", "--format", metavar="FORMAT",
                                help="table: a table for the terminal (the default); md: the Markdown table the README holds."),
):
    """Print the documentation of every metric (name, unit, definition): a table for the terminal, or Markdown."""
    if format_ not in ("table", "md"):
        raise UsageError(f"--format: must be table or md, got {format_!r}")
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.analysis.metrics import METRICS, metrics_markdown

    if format_ == "md":
        typer.echo(metrics_markdown(), nl=False)
        return
    from rich.console import Console

    console = Console()
    # (a metric of several names, "a / b", lists one a line: each stays whole)
    rows = [("\n/ ".join(m.name.split(" / ")), m.unit, m.definition) for m in METRICS]
    console.print(fitted(console, "metrics (micbench metrics --format md: as Markdown)",
                         [("metric", True), ("unit", True), ("definition", False)], rows, lead=False))
