"""micbench list, check-controller and metrics: what is installed, the plug-in conformance checks, the metrics."""

from __future__ import annotations

from pathlib import Path

import typer

from micbench.cli.app import app
from micbench.interrupts import held


@app.command("list")
def list_():
    """List the controllers (name, summary, source), the scenarios under scenarios/ (spatial ones in scenarios/spatial/)
    and whether the compiled engine is built."""
    with held():  # (an interrupt during these imports is delivered once they are done)
        from rich.console import Console
        from rich.table import Table

        from micbench.controllers import describe_controllers

    console = Console()
    table = Table(title="controllers")
    for col in ("name", "summary", "source"):
        table.add_column(col)
    for row in describe_controllers():
        table.add_row(*row)
    console.print(table)
    from micbench.errors import ScenarioError, one_line
    from micbench.scenario.reading import read_text_file, read_yaml

    table = Table(title="scenarios (scenarios/)")
    table.add_column("file")
    table.add_column("description")
    for path in sorted(Path("scenarios").glob("*.yaml")) + sorted(Path("scenarios/spatial").glob("*.yaml")):
        try:
            data = read_yaml(read_text_file(path), source=str(path)) or {}
            desc = one_line(data.get("description", ""), 200) if isinstance(data, dict) else "(not a mapping)"
        except ScenarioError as exc:
            desc = f"(not a scenario: {one_line(exc.reason, 80)})"
        table.add_row(str(path), desc)
    console.print(table)
    from micbench.engine import compiled as fastloop

    if fastloop.available():
        console.print("engine: compiled (micbench/_engine.cpp is built; --engine python for the Python loop)")
    else:
        console.print(f"engine: python only ({fastloop.unavailable_reason()})")


@app.command("check-controller")
def check_controller(
    controller: str = typer.Argument(..., help="Registered name or 'package.module:Class'."),
    scenario: Path = typer.Option(Path("scenarios/impact.yaml"), "--scenario", help="Scenario to step on."),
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

        from micbench.studies.conformance import check_controller as run_checks
        from micbench.studies.isolation import run_isolated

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
def metrics():
    """Print the documentation of every metric (name, unit, definition) as Markdown."""
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.analysis.metrics import metrics_markdown

    typer.echo(metrics_markdown(), nl=False)
