"""micbench stability: the linearised closed loop of a scenario, or the two-mass model; sweeps and maps."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import FORMAT_HELP, UsageError, app, figure_formats_option, fitted
from micbench.interrupts import held


@app.command()
def stability(
    scenario: Optional[Path] = typer.Argument(None, help="Scenario YAML file, or the name of a shipped scenario (`micbench "
                                                         "scenarios` lists them); not with --model two-mass."),
    model: str = typer.Option("planar", "--model", "-m",
                              help="planar: the scenario's full closed loop; two-mass: the 1-D flexible object of "
                                   "docs/control-laws.md, its parameters set with --set (m1, m2, k, b, m_e, measured, M_d, K_d, "
                                   "K_p, acceleration, dt, cutoff, period)."),
    controller: str = typer.Option("mic", "--controller", "-c", help="Registered controller name, or 'package.module:Class'."),
    at: Optional[float] = typer.Option(None, "--at", help="Operating point: the state a run reaches at this time, s (default: its end)."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a scenario field (repeatable)."),
    at_equilibrium: bool = typer.Option(False, "--equilibrium",
                                        help="Linearise at the equilibrium Newton's method finds from the --at state "
                                             "(desired motion frozen there); in a sweep, from the unswept scenario's state."),
    study: bool = typer.Option(False, "--study",
                               help="With --model two-mass: the verdict along M_d for each standard case (IC, OIC, MIC; "
                                    "ideal, filtered, sampled; measurement point; end-effector inertia), written to "
                                    "results/stability/two_mass_study.md."),
    continuous: bool = typer.Option(False, "--continuous",
                                    help="Also the continuous-time model (controller evaluated continuously; needs a "
                                         "controller without sampled memory, e.g. --set estimator.type=exact)."),
    poles: int = typer.Option(8, "--poles", help="How many poles to list (largest first)."),
    margins: bool = typer.Option(False, "--margins",
                                 help="Also the gain, phase, delay and disk margins of the loop broken at each actuator "
                                      "in turn (the others closed), with the worst."),
    sweep: List[str] = typer.Option([], "--sweep", metavar="KEY=START:STOP:COUNT",
                                    help="Sweep one or two keys (KEY\\[n]=... broadcasts to an n-vector, e.g. impedance.M_d\\[3]=5:30:6); "
                                         "two keys also draw the map of the verdict (map.png)."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Folder for the sweep's files (default: results/stability/SCENARIO_CONTROLLER/)."),
    formats: List[str] = typer.Option([], "--format", metavar="FORMAT", help="The format of a two-key sweep's map (map.png): "
                                      + FORMAT_HELP[0].lower() + FORMAT_HELP[1:]),
):
    """Linearise the sampled closed loop and report its stability.

    The loop is the controller's sample-to-sample map (plant state,
    controller state, held command and the sensors' delay line),
    differentiated by central finite
    differences in the tangent space of the grasp constraints. Prints the
    spectral radius, the verdict, the slowest and least damped modes, and
    the largest poles with their continuous-time equivalents.

    With --model two-mass it analyses the one-dimensional flexible object of
    docs/control-laws.md instead (continuous, or sampled with --set period=0.001),
    exactly (the loop is linear), and a one-key sweep prints where the
    verdict changes.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        import micbench.analysis.stability  # noqa: F401 (imported here, before the fork: the child need not)
        from micbench.output.folders import output_path
        from micbench.scenario.loading import load_scenario

    fmts = figure_formats_option(formats)
    out = output_path(out) if out is not None else None
    if model not in ("planar", "two-mass"):
        raise UsageError(f"--model: must be planar or two-mass, got {model!r}")
    if model == "two-mass":
        if scenario is not None:
            raise UsageError(f"{scenario}: --model two-mass takes no scenario file; set its parameters with --set "
                             "(e.g. --set m2=2 --set period=0.001)")
        if study:
            from micbench.analysis.twomass import two_mass_study
            from micbench.output.files import atomic_write_text

            text = two_mass_study().to_markdown(index=False) + "\n"
            path = (out or Path("results") / "stability") / "two_mass_study.md"
            atomic_write_text(path, text)
            typer.echo(text + f"wrote {path}")
            return
        _two_mass(controller, set_, sweep, out, poles, fmts)
        return
    if scenario is None:
        raise UsageError("give a scenario file or a shipped scenario's name (e.g. impact), or --model two-mass")
    from micbench.scenario.shipped import resolve_scenario
    from micbench.studies.isolation import run_isolated

    scenario = resolve_scenario(scenario)  # (a shipped scenario's name: its file, whose folder its URDF paths are relative to)

    scn = load_scenario(scenario, set_)
    # the controller's code runs in a child (run_isolated), which prints and writes; this process claims and commits
    if sweep:
        from micbench.analysis.stability import stability_sweep
        from micbench.output.files import safe_component
        from micbench.output.folders import file_group

        folder = out or Path("results") / "stability" / f"{scn.name}_{safe_component(controller)}"
        with file_group(folder, "sweep") as group:  # claimed before the sweep's runs

            def sweep_work(report):
                table = stability_sweep(scenario, controller, sweep, at=at, overrides=set_, at_equilibrium=at_equilibrium)
                typer.echo(table.to_markdown(index=False, floatfmt=".6g"))
                return _write_sweep(table, sweep, group, formats=fmts), list(group.remove)

            written, group.remove = run_isolated(sweep_work, what=f"the stability sweep of {scn.name} with {controller}")[0]
        typer.echo("wrote " + ", ".join(str(p) for p in written))
        return

    def work(report):
        _analyse(scn, scenario, controller, at, at_equilibrium, continuous, poles, margins)

    run_isolated(work, what=f"the stability analysis of {scn.name} with {controller}")


def _analyse(scn, scenario, controller, at, at_equilibrium, continuous, poles, margins=False):
    """The linearised loop at one operating point, printed (in the child :func:`run_isolated` makes)."""
    from micbench.analysis.stability import linearize, stability_report

    loop, moved, clipped = operating_point(scn, scenario, controller, at, at_equilibrium)
    if moved:
        typer.echo(moved)
    if clipped:
        typer.echo(f"note: {clipped}")
    sys_d, T = linearize(loop, port=None)  # (the modes need A only)
    rep = stability_report(sys_d, T, loop)
    _print_poles(rep, poles, loop.period)
    if margins:
        _print_margins(loop)
    if continuous:
        from micbench.analysis.stability import linearize_continuous

        sys_c, T_c = linearize_continuous(loop)
        typer.echo("")
        _print_poles(stability_report(sys_c, T_c, loop), poles, 0.0)


def operating_point(scn, scenario, controller, at, at_equilibrium):
    """The closed loop at ``--at`` (moved to its equilibrium with ``--equilibrium``) and what to say about it:
    ``(loop, equilibrium sentence or None, saturated-commands sentence or None)`` (micbench stability and impedance)."""
    from micbench.analysis.stability import closed_loop, equilibrium, saturated_actuators

    loop = closed_loop(scn, controller, at=at, source=str(scenario))
    moved = None
    if at_equilibrium:
        residual = equilibrium(loop)
        moved = f"equilibrium at the desired motion of t = {loop.t0:g} s (scaled residual |F(z) - z| = {residual:.2g})"
    clipped = saturated_actuators(loop)
    said = None
    if clipped:
        said = (f"{len(clipped)} of {loop.nu} commands are at their actuator limits at the operating point "
                f"(entries {', '.join(str(i + 1) for i in clipped)}); their loops are open in the linearisation")
    return loop, moved, said


def _write_sweep(table, sweep, group, *, value="spectral_radius", formats=("png",)):
    """The sweep's CSV and Markdown tables, and for two keys the map (map.<format> for each of ``formats``), into a file
    group (moved in together); the paths."""
    from micbench.output.figures import FIGURE_FORMATS, figure_bytes, plot_stability_map
    from micbench.scenario.overrides import parse_sweep

    (group / "sweep.csv").write_text(table.to_csv(index=False, float_format="%.10g", lineterminator="\n"))
    (group / "sweep.md").write_text(table.to_markdown(index=False, floatfmt=".6g") + "\n")
    names = ["sweep.csv", "sweep.md"]
    maps = [f"map.{f}" for f in formats] if len(sweep) == 2 else []
    if maps:
        fig = plot_stability_map(table, [parse_sweep(s_)[0] for s_ in sweep], value=value)
        for fmt, name in zip(formats, maps):
            (group / name).write_bytes(figure_bytes(fig, fmt))
        names += maps
    # (a previous sweep's maps in other formats, or a two-key sweep's where this one has one key, do not belong to this one)
    group.remove.extend(f"map.{f}" for f in FIGURE_FORMATS if f"map.{f}" not in maps)
    return [group.folder / n for n in names]


def _print_poles(rep, poles, dt):
    """The report's text and its largest poles as a table that never breaks a number (each value's column is as wide as
    its widest value; the headers wrap), stacked where the terminal is too narrow for it (:func:`~micbench.cli.app.fitted`)."""
    from rich.console import Console

    console = Console()
    console.print(rep.to_text())
    title = f"largest poles of {len(rep.modes)} " + ("(continuous time)" if rep.continuous else f"(dt = {dt:g} s)")
    columns = [("pole", True), ("|s|" if rep.continuous else "|pole|", True), ("rate\n(1/s)", True), ("frequency\n(rad/s)", True),
               ("damping", True), ("moves most", False)]
    rows = [(f"{m.pole.real:.6f}{m.pole.imag:+.6f}j", f"{m.magnitude:.6f}", f"{m.rate:.4g}", f"{m.frequency:.4g}", f"{m.damping:.3g}",
             m.label) for m in rep.modes[:poles]]
    console.print(fitted(console, title, columns, rows, lead=False, text_columns=10, justify="right"))


def _two_mass(controller, set_, sweep, out, poles, formats=("png",)):
    from micbench.analysis.twomass import CONTROLLERS, stability_boundary, two_mass_model, two_mass_report, two_mass_sweep

    if controller not in CONTROLLERS:
        raise UsageError(f"--controller: the two-mass model knows {', '.join(CONTROLLERS)}, not {controller!r}")
    sets = [f"controller={controller}"] + list(set_)
    p = two_mass_model(sets)
    if not sweep:
        _print_poles(two_mass_report(p), poles, p.period)
        return
    from micbench.output.folders import file_group

    folder = out or Path("results") / "stability" / f"two-mass_{controller}"
    with file_group(folder, "sweep") as group:  # claimed before the sweep; the files moved in together at the end
        table = two_mass_sweep(sweep, sets)
        typer.echo(p.describe())
        typer.echo(table.to_markdown(index=False, floatfmt=".6g"))
        if len(sweep) == 1:
            key = table.columns[0]
            changes = stability_boundary(table, key)
            for lo, hi, before, after in changes:
                typer.echo(f"boundary: {before} at {key} = {lo:g}, {after} at {hi:g}")
            if not changes:
                typer.echo(f"no change of verdict over the sweep of {key}")
        written = _write_sweep(table, sweep, group, value="spectral_radius" if not p.continuous else "spectral_abscissa",
                               formats=formats)
    typer.echo("wrote " + ", ".join(str(p_) for p_ in written))


def _print_margins(loop):
    """The margins of the loop broken at each actuator (:func:`micbench.analysis.margins.actuator_margins`), a table."""
    from rich.console import Console

    from micbench.analysis.margins import actuator_margins
    from micbench.cli.app import fitted

    report = actuator_margins(loop)
    console = Console()
    columns = [("actuator", True), ("gain\nmargin\nup", True), ("gain\nmargin\ndown", True), ("phase\nmargin\n(deg)", True),
               ("delay\nmargin\n(s)", True), ("disk\nmargin", True), ("disk\ngain\n(dB)", True), ("disk\nphase\n(deg)", True)]
    rows = [(m.actuator, f"{m.gain_margin_up:.4g}", f"{m.gain_margin_down:.4g}", f"{m.phase_margin:.4g}", f"{m.delay_margin:.4g}",
             f"{m.disk_margin:.4g}", f"{m.disk_gain_margin:.4g}", f"{m.disk_phase_margin:.4g}") for m in report.margins]
    console.print("")
    console.print(fitted(console, "margins of the loop broken at each actuator (inf, 0: none within the search)", columns, rows,
                         lead=False, justify="right"))
    for field, words in (("disk_margin", "disk margin"), ("delay_margin", "delay margin")):
        name, value = report.worst(field)
        console.print(f"worst {words}: {value:.4g}{' s' if field == 'delay_margin' else ''} at {name}")
