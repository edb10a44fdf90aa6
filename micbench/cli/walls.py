"""micbench walls: the stable range of walls (Z-width) of a contact scenario, per controller."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import FORMAT_HELP, SCENARIO_HELP, UsageError, app, figure_formats_option
from micbench.interrupts import held


def _pair(text, option):
    try:
        lo, hi = (float(p) for p in text.split(":"))
    except ValueError:
        raise UsageError(f"{option}: must be LOW:HIGH (e.g. 1e3:1e9), got {text!r}") from None
    if not 0 < lo < hi:
        raise UsageError(f"{option}: must be LOW:HIGH with 0 < LOW < HIGH, got {text!r}")
    return lo, hi


def _dampings(text):
    if text is None:
        return None
    try:
        values = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise UsageError(f"--damping: must be a comma list of wall dampings in N s/m (e.g. 0,100,1000), got {text!r}") from None
    if not values or min(values) < 0:
        raise UsageError(f"--damping: must be one or more dampings >= 0 (N s/m), got {text!r}")
    return values


@app.command()
def walls(
    scenario: Path = typer.Argument(..., help=SCENARIO_HELP + " It must end in contact with the wall varied."),
    controllers: List[str] = typer.Option(["mic"], "--controller", "-c", help="Controller (repeatable: one table each)."),
    damping: Optional[str] = typer.Option(None, "--damping", metavar="B1,B2,..",
                                          help="Wall dampings, N s/m (default: 0, the scenario's, 10, 100, 1000)."),
    stiffness: str = typer.Option("1e3:1e9", "--stiffness", metavar="LOW:HIGH", help="The stiffness grid's ends, N/m (log-spaced)."),
    points: int = typer.Option(13, "--points", min=2, help="Stiffnesses on the grid (then refined by bisection at the boundary)."),
    wall: int = typer.Option(0, "--wall", min=0, help="Which wall to vary (its index in walls:)."),
    at: Optional[float] = typer.Option(None, "--at", help="The operating point's time, s (default: the run's end)."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a scenario field (repeatable)."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Folder for the files (default: results/walls/SCENARIO/)."),
    formats: List[str] = typer.Option([], "--format", metavar="FORMAT", help=FORMAT_HELP),
):
    """The largest wall stiffness, per wall damping, whose in-contact equilibrium stays stable, per controller.

    Every point is the scenario with its wall's stiffness and damping set,
    linearised at its own in-contact equilibrium (Newton's method, each
    stiffness started from the previous one's equilibrium, the desired
    motion frozen at --at); the boundary is refined by bisection in log k.
    Writes walls.md (the tables), walls.csv (every point) and
    map_CONTROLLER.png (or --format's) into the folder.
    """
    with held():
        from micbench.output.folders import output_path
        from micbench.scenario.loading import load_scenario
        from micbench.scenario.shipped import resolve_scenario
        from micbench.studies.isolation import run_isolated

    fmts = figure_formats_option(formats)
    limits = _pair(stiffness, "--stiffness")
    dampings = _dampings(damping)
    out = output_path(out) if out is not None else None
    scenario = resolve_scenario(scenario)
    scn = load_scenario(scenario, set_)
    if wall >= len(scn.walls):
        raise UsageError(f"--wall: {scn.name} has {len(scn.walls)} wall(s) (indices 0..{len(scn.walls) - 1}); got {wall}")
    from micbench.output.folders import file_group

    folder = out or Path("results") / "walls" / scn.name
    with file_group(folder, "walls") as group:

        def work(report):
            return _analyse(scenario, controllers, dampings, limits, points, wall, at, set_, group, fmts)

        written = run_isolated(work, what=f"the stable range of walls of {scn.name}")[0]
    typer.echo("wrote " + ", ".join(str(folder / n) for n in written))


def _analyse(scenario, controllers, dampings, limits, points, wall, at, overrides, group, formats):
    """Every controller's range, printed and written into ``group`` (in the child): the names written."""
    import pandas as pd

    from micbench.analysis.zwidth import stable_wall_range
    from micbench.output.figures import figure_bytes, plot_wall_range

    text, grids, names = [], [], []
    for controller in controllers:
        result = stable_wall_range(scenario, controller, damping=dampings, stiffness=limits, points=points, wall=wall,
                                   overrides=overrides, at=at)
        md = result.to_markdown()
        typer.echo(md)
        text.append(md)
        grids.append(result.grid.assign(controller=controller))
        fig = plot_wall_range(result)
        for fmt in formats:
            name = f"map_{controller.replace(':', '_').replace('/', '_')}.{fmt}"
            (group / name).write_bytes(figure_bytes(fig, fmt))
            names.append(name)
    (group / "walls.md").write_text("\n".join(text))
    (group / "walls.csv").write_text(pd.concat(grids, ignore_index=True).to_csv(index=False, float_format="%.10g",
                                                                                  lineterminator="\n"))
    return ["walls.md", "walls.csv"] + names
