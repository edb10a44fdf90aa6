"""micbench pose: the joint angles that close every grasp at t = 0, as YAML to paste into the scenario file."""

from __future__ import annotations

from pathlib import Path
from typing import List

import typer

from micbench.cli.app import SCENARIO_HELP, app
from micbench.interrupts import held


@app.command()
def pose(
    scenario: Path = typer.Argument(..., help=SCENARIO_HELP),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a scenario field (repeatable)."),
):
    """Print each arm's q0 that closes its grasp at t = 0, as YAML, and each grasp's residual.

    Every arm is solved as if its q0 were left out (q0: auto): damped least
    squares on its grasp's rows from its posture, the posture kept in the null
    space, within the joint limits, on the base and object poses the scenario
    gives; an arm whose given q0 places the object (object.initial.at_grasp)
    keeps it. Pasted into the file, the angles give the run that q0: auto
    gives, number for number. A grasp that cannot be reached is one line
    naming it and how far its end-effector stays (exit 2), after the closest
    angles found.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        import time

        from micbench.plant.closing import close_grasps
        from micbench.plant.model import build_model
        from micbench.scenario.loading import load_scenario
        from micbench.scenario.shipped import resolve_scenario

    scenario = resolve_scenario(scenario)  # (a shipped scenario's name: its file, whose folder its URDF paths are relative to)
    scn = load_scenario(scenario, set_)
    model, layout, frames = build_model(scn, source=str(scenario))
    start = time.perf_counter()
    closure = close_grasps(model, layout, frames, scn, solve=range(len(scn.arms)))
    elapsed = time.perf_counter() - start
    solved = [a for a, s in enumerate(closure.solved) if s]
    iterations = " + ".join(str(closure.iterations[a]) for a in solved) or "0"
    lines = [f"# micbench pose {scenario}: the joint angles that close every grasp at t = 0",
             f"# (paste each q0 into its arm; {iterations} iterations, {elapsed * 1e3:.1f} ms)", "arms:"]
    for a, arm in enumerate(scn.arms):
        kind = arm.robot or (arm.urdf and Path(arm.urdf).name) or ("dh" if arm.dh is not None else "links")
        note = "" if closure.solved[a] else ", given: it places the object (object.initial.at_grasp)"
        about = f"    # arm {a + 1}: {kind}, {len(layout.arms[a])} joints{note}"
        q0 = f"q0: [{', '.join(repr(float(x)) for x in closure.q0[a])}]"
        lines += [f"  - name: {arm.name}{about}", f"    {q0}"] if arm.name else [f"  - {q0}{about}"]
    lines.append("# each grasp's residual at these angles (m; rad where the grasp gives its orientation):")
    for k, g in enumerate(scn.grasps):
        a = g.arm - 1
        angle = f", {closure.angle[a]:.2g} rad" if g.orientation is not None else ""
        reached = "" if closure.residuals[a] <= closure.tolerance else "  NOT CLOSED"
        lines.append(f"#   grasps.{k} (arm {g.arm}, point {g.point}, {g.type}): {closure.position[a]:.2g} m{angle}{reached}")
    typer.echo("\n".join(lines))
    closure.check(scn, source=str(scenario))  # ScenarioError (exit 2): the grasp that cannot be reached, by how much
