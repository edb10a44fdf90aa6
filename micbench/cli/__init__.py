"""The ``micbench`` command line: thin, it parses and calls the library.

Heavy modules (numpy, Pinocchio, pandas, matplotlib) are imported inside the
commands, so ``micbench --help`` answers at once.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

__all__ = ["app", "main"]

app = typer.Typer(
    name="micbench",
    help="Benchmark of impedance control (IC, OIC, MIC) for multi-arm space robots holding one object.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


from micbench.errors import MicbenchError  # noqa: E402  (light: no heavy imports)


class _UserError(MicbenchError):
    """A wrong combination of command-line options (one line, exit 2)."""


#: exit codes (also in the README)
EXIT_OK, EXIT_REGRESSION, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_TERMINATED = (
    0, 1, 2, 3, 4, 5, 130, 143)
_DEBUG = False


@app.callback(epilog="Exit codes: 0 ok; 1 a regression (check); 2 bad input; 3 the run diverged (a result); "
                     "4 the run could not be done (e.g. a controller that cannot act on the plant, a plug-in that raises); "
                     "5 an internal error; 130 interrupted (Ctrl-C); 143 terminated (SIGTERM).")
def _root(version: bool = typer.Option(False, "--version", help="Print the micbench version and exit.", is_eager=True),
          debug: bool = typer.Option(False, "--debug", help="On an error, also print its traceback.")):
    global _DEBUG
    _DEBUG = debug
    if version:
        from micbench import __version__

        typer.echo(__version__)
        raise typer.Exit()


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
    from micbench.output.folders import output_path, run_folder
    from micbench.output.files import default_out_dir, format_value, write_run_files
    from micbench.scenario.schema import load_scenario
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
        metrics = result.metrics()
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


@app.command()
def summary(
    controllers: List[str] = typer.Argument(None, metavar="[CONTROLLER]...", help="Controllers (default: ic oic mic)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: str = typer.Option("results/summary.md", "--out", "-o", help="The Markdown file (a .csv is written beside it)."),
):
    """Regenerate results/summary.md: every scenario in scenarios/ x every controller, the key metrics.

    The file is a product of this command, never edited by hand.
    """
    from micbench.studies.compare import compare as run_compare
    from micbench.studies.compare import scenario_files
    from micbench.output.folders import file_group, output_file
    from micbench.output.tables import write_summary

    out = output_file(out)
    with file_group(out.parent, "tables", what=str(out.parent)) as tables:  # claimed first; the two files moved in together
        result = run_compare(controllers or ["ic", "oic", "mic"], scenario_files(), jobs=jobs)
        written = [out.parent / p.name for p in write_summary(result, tables / out.name)]
    for p in written:
        typer.echo(str(p))


@app.command()
def stability(
    scenario: Optional[Path] = typer.Argument(None, help="Scenario YAML file (not with --model two-mass)."),
    model: str = typer.Option("planar", "--model", "-m",
                              help="planar: the scenario's full closed loop; two-mass: the 1-D flexible object of "
                                   "controllers.md, its parameters set with --set (m1, m2, k, b, m_e, measured, M_d, K_d, "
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
    sweep: List[str] = typer.Option([], "--sweep", metavar="KEY=START:STOP:COUNT",
                                    help="Sweep one or two keys (KEY[n]=... broadcasts to an n-vector, e.g. impedance.M_d[3]=5:30:6)."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Folder for the sweep's files (default: results/stability/SCENARIO_CONTROLLER/)."),
):
    """Linearise the sampled closed loop and report its stability.

    The loop is the controller's sample-to-sample map (plant state,
    controller state, held command and the sensors' delay line),
    differentiated by central finite
    differences in the tangent space of the grasp constraints. Prints the
    spectral radius, the verdict, the slowest and least damped modes, and
    the largest poles with their continuous-time equivalents.

    With --model two-mass it analyses the one-dimensional flexible object of
    controllers.md instead (continuous, or sampled with --set period=0.001),
    exactly (the loop is linear), and a one-key sweep prints where the
    verdict changes.
    """
    from micbench.output.folders import output_path
    from micbench.scenario.schema import load_scenario
    from micbench.analysis.stability import closed_loop, linearize, stability_report

    out = output_path(out) if out is not None else None
    if model not in ("planar", "two-mass"):
        raise _UserError(f"--model: must be planar or two-mass, got {model!r}")
    if model == "two-mass":
        if scenario is not None:
            raise _UserError(f"{scenario}: --model two-mass takes no scenario file; set its parameters with --set "
                             "(e.g. --set m2=2 --set period=0.001)")
        if study:
            from micbench.output.files import atomic_write_text
            from micbench.analysis.twomass import two_mass_study

            text = two_mass_study().to_markdown(index=False) + "\n"
            path = (out or Path("results") / "stability") / "two_mass_study.md"
            atomic_write_text(path, text)
            typer.echo(text + f"wrote {path}")
            return
        _two_mass(controller, set_, sweep, out, poles)
        return
    if scenario is None:
        raise _UserError("give a scenario file (e.g. scenarios/impact.yaml), or --model two-mass")
    scn = load_scenario(scenario, set_)
    if sweep:
        from micbench.output.folders import file_group
        from micbench.output.files import safe_component
        from micbench.analysis.stability import stability_sweep

        folder = out or Path("results") / "stability" / f"{scn.name}_{safe_component(controller)}"
        with file_group(folder, "sweep") as group:  # claimed before the sweep's runs
            table = stability_sweep(scenario, controller, sweep, at=at, overrides=set_, at_equilibrium=at_equilibrium)
            typer.echo(table.to_markdown(index=False, floatfmt=".6g"))
            written = _write_sweep(table, sweep, group)
        typer.echo("wrote " + ", ".join(str(p) for p in written))
        return
    from micbench.analysis.stability import equilibrium, saturated_actuators

    loop = closed_loop(scn, controller, at=at, source=str(scenario))
    if at_equilibrium:
        residual = equilibrium(loop)
        typer.echo(f"equilibrium at the desired motion of t = {loop.t0:g} s (scaled residual |F(z) - z| = {residual:.2g})")
    clipped = saturated_actuators(loop)
    if clipped:
        typer.echo(f"note: {len(clipped)} of {loop.nu} commands are at their actuator limits at the operating point "
                   f"(entries {', '.join(str(i + 1) for i in clipped)}); their loops are open in the linearisation")
    sys_d, T = linearize(loop)
    rep = stability_report(sys_d, T, loop)
    _print_poles(rep, poles, loop.period)
    if continuous:
        from micbench.analysis.stability import linearize_continuous

        sys_c, T_c = linearize_continuous(loop)
        typer.echo("")
        _print_poles(stability_report(sys_c, T_c, loop), poles, 0.0)


def _write_sweep(table, sweep, group, *, value="spectral_radius"):
    """The sweep's CSV and Markdown tables, and for two keys the map, into a file group (moved in together); the paths."""
    import io

    from micbench.analysis.stability import parse_sweep, plot_stability_map

    (group / "sweep.csv").write_text(table.to_csv(index=False, float_format="%.10g", lineterminator="\n"))
    (group / "sweep.md").write_text(table.to_markdown(index=False, floatfmt=".6g") + "\n")
    names = ["sweep.csv", "sweep.md"]
    if len(sweep) == 2:
        buf = io.BytesIO()
        plot_stability_map(table, [parse_sweep(s_)[0] for s_ in sweep], value=value).savefig(
            buf, format="png", dpi=110, metadata={"Software": None})
        (group / "map.png").write_bytes(buf.getvalue())
        names.append("map.png")
    else:
        group.remove.append("map.png")  # (a previous two-key sweep's map does not belong to this one)
    return [group.folder / n for n in names]


def _print_poles(rep, poles, dt):
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(rep.to_text())
    title = f"largest poles of {len(rep.modes)} " + ("(continuous time)" if rep.continuous else f"(dt = {dt:g} s)")
    table = Table(title=title)
    for col in ("pole", "|pole|" if not rep.continuous else "|s|", "rate (1/s)", "frequency (rad/s)", "damping", "moves most"):
        table.add_column(col, justify="right" if col != "moves most" else "left", overflow="fold")
    for m in rep.modes[:poles]:
        table.add_row(f"{m.pole.real:.6f}{m.pole.imag:+.6f}j", f"{m.magnitude:.6f}", f"{m.rate:.4g}", f"{m.frequency:.4g}",
                      f"{m.damping:.3g}", m.label)
    console.print(table)


def _two_mass(controller, set_, sweep, out, poles):
    from micbench.analysis.twomass import CONTROLLERS, stability_boundary, two_mass_model, two_mass_report, two_mass_sweep

    if controller not in CONTROLLERS:
        raise _UserError(f"--controller: the two-mass model knows {', '.join(CONTROLLERS)}, not {controller!r}")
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
        written = _write_sweep(table, sweep, group, value="spectral_radius" if not p.continuous else "spectral_abscissa")
    typer.echo("wrote " + ", ".join(str(p_) for p_ in written))


def _scenario_set(quick, where="scenarios"):
    from micbench.studies.compare import scenario_files
    from micbench.studies.gate import QUICK_SCENARIOS

    files = scenario_files(where)
    if quick:
        files = [f for f in files if Path(f).stem in QUICK_SCENARIOS]
    return files


@app.command()
def report(
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: str = typer.Option("results", "--out", "-o", help="Folder of the committed tables."),
    quick: bool = typer.Option(False, "--quick", help="Only the quick scenario set (impact, rigid_impact, free_motion)."),
    figures: bool = typer.Option(True, "--figures/--no-figures",
                                 help="Also the figures and per-run files (not committed): OUT/compare/ and OUT/impact/mic/."),
    scenarios: Path = typer.Option(Path("scenarios"), "--scenarios", metavar="DIR",
                                   help="The folder of scenarios to tabulate, e.g. scenarios/spatial (with --out results/spatial). "
                                        "The Figure 4 reproduction is written for the default folder only."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a field in every scenario (repeatable)."),
):
    """Regenerate every committed table under results/ from the scenarios, in one command.

    Writes summary.md/.csv (every scenario x ic, oic, mic: the key metrics and
    the linearised verdict), stability.md (each run's verdict and spectral
    radius, and the two-mass study) and reproduction.md (the paper's Figure 4
    targets beside ours). Deterministic to the last printed digit: the same
    code and scenarios give the same files, byte for byte.
    """
    import contextlib

    from micbench.studies.compare import compare as run_compare
    from micbench.studies.compare import comparison_stem
    from micbench.output.folders import file_group, output_path, run_folder
    from micbench.output.files import write_run_files
    from micbench.scenario.schema import load_scenario
    from micbench.sim.loop import simulate
    from micbench.output.tables import write_report

    out = output_path(out)
    with contextlib.ExitStack() as claimed:
        # every folder it writes is claimed (locked, checked writable) before the first run
        tables = claimed.enter_context(file_group(out, "tables", what=str(out)))  # (the tables are moved in together)
        with_impact = scenarios == Path("scenarios")
        if figures:
            stem = comparison_stem(["ic", "oic", "mic"])
            group = claimed.enter_context(file_group(out / "compare", stem, last=f"{stem}.json"))
            stage = claimed.enter_context(run_folder(out / "impact" / "mic")) if with_impact else None
        result = run_compare(["ic", "oic", "mic"], _scenario_set(quick, scenarios), overrides=set_, jobs=jobs)
        impact = None
        if with_impact:
            impact = simulate(load_scenario("scenarios/impact.yaml", set_), "mic", source="scenarios/impact.yaml")
        for p in write_report(result, impact, tables.staging, source=f"{scenarios.as_posix().rstrip('/')}/"):
            typer.echo(str(out / p.name))
        if figures:
            written = result.write_files(group)
            if impact is not None:
                written += write_run_files(impact, stage, scenario_path="scenarios/impact.yaml")
    if figures:
        typer.echo(f"and {len(written)} figures and run files under {out / 'compare'}" + (f" and {out / 'impact' / 'mic'}" if impact else ""))


@app.command()
def check(
    baseline: Path = typer.Argument(Path("results/baseline.json"), help="The committed baseline (JSON)."),
    update: bool = typer.Option(False, "--update", help="Write the fresh numbers into the baseline (tolerances kept) instead of gating."),
    quick: bool = typer.Option(False, "--quick", help="Only the baseline's quick scenario set (what .ci/run gates on)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Also write the table of what moved (Markdown) here."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE",
                                   help="With --update: overrides for every run, stored in the baseline and reused by every check."),
):
    """Gate a fresh comparison against a committed baseline, metric by metric.

    Runs ic, oic and mic on the baseline's scenarios, prints what moved (old,
    new, change, limit) with each metric's tolerance from the baseline file,
    and exits 1 on a regression: a status or verdict that changed, a metric
    that disappeared, or one that moved beyond its limit in the worse
    direction (or either way, if it has no better direction). --update
    writes the baseline instead.
    """
    from micbench.studies.compare import compare as run_compare
    from micbench.output.folders import output_file
    from micbench.studies.gate import baseline_from, check_against, load_baseline, write_baseline

    out = output_file(out) if out is not None else None
    previous = load_baseline(baseline) if baseline.exists() or not update else None
    files = _scenario_set(quick)
    if previous is not None and quick:
        files = [f for f in files if Path(f).stem in previous.get("quick", [])]
    controllers = (previous or {}).get("controllers") or ["ic", "oic", "mic"]
    if set_ and not update:
        raise _UserError("--set: a check reruns the baseline's own overrides; give --set with --update")
    overrides = list(set_) if update else list((previous or {}).get("overrides", []))
    result = run_compare(controllers, files, overrides=overrides, jobs=jobs)
    if update:
        write_baseline(baseline_from(result, previous=previous, overrides=overrides), baseline)
        typer.echo(f"wrote {baseline}: {len(result.runs)} runs")
        return
    gate = check_against(previous, result)
    text = gate.to_markdown()
    typer.echo(text, nl=False)
    if out is not None:
        from micbench.output.files import atomic_write_text

        atomic_write_text(out, text)
    if gate.regressions:
        typer.echo(f"micbench check: {len(gate.regressions)} regression(s) against {baseline}", err=True)
        raise typer.Exit(EXIT_REGRESSION)



@app.command()
def bench(
    out: str = typer.Option("results/bench.md", "--out", "-o", help="The Markdown report."),
    quick: bool = typer.Option(False, "--quick", help="A short smoke run (fewer controllers, scenarios and sizes)."),
    jobs: int = typer.Option(2, "--jobs", "-j", min=1, help="Workers for the timed comparison."),
):
    """Run the benchmark suite and write results/bench.md (with the machine it ran on).

    Step cost per controller (plant and controller separately), the
    real-time factor of every scenario, the wall time of the whole
    three-controller comparison, the step cost on generated scenarios of
    2-4 arms and 2-7 joints per arm, and a profile. Timings are measurements,
    not tests; a full run takes several minutes.
    """
    from micbench.output.folders import output_file

    out = output_file(out)
    _benchmark_suite().write_bench(out, quick=quick, jobs=jobs, progress=lambda msg: typer.echo(msg, err=True))
    typer.echo(f"wrote {out}")


def _benchmark_suite():
    """The repository's benchmarks/bench.py (a developer tool, not part of the installed package)."""
    import importlib

    root = Path(__file__).resolve().parents[2]
    if not (root / "benchmarks" / "bench.py").is_file():
        raise _UserError("the benchmark suite is a developer tool in the repository's benchmarks/ folder; run micbench bench "
                         "from a checkout installed with pip install -e .")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module("benchmarks.bench")



@app.command()
def sweep(
    scenario: Path = typer.Argument(..., help="Scenario YAML file."),
    controller: str = typer.Option("mic", "--controller", "-c", help="Registered controller name, or 'package.module:Class'."),
    grid: List[str] = typer.Option([], "--grid", "-g", metavar="KEY=START:STOP:COUNT",
                                   help="A grid key (repeatable: their product; KEY[n]=... broadcasts to an n-vector)."),
    random: List[str] = typer.Option([], "--random", "-r", metavar="KEY=DIST(...)",
                                     help="A random key: uniform(a,b), normal(mean,std), loguniform(a,b), choice(v1,...)."),
    samples: int = typer.Option(0, "--samples", "-n", min=0, help="Random draws (per grid point)."),
    seed: int = typer.Option(0, "--seed", min=0, max=2**63 - 1, help="Seed of the random draws (0 to 2**63 - 1)."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a scenario field under every point."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="The sweep's folder (default: results/sweep/SCENARIO_CONTROLLER/)."),
    max_points: int = typer.Option(100_000, "--max-points", min=1,
                                   help="Refuse, before any run, a sweep of more points than this."),
    max_memory: float = typer.Option(2.0, "--max-memory", min=0.001, metavar="GIB",
                                     help="Refuse, before any run, a sweep whose table would take more memory than this "
                                          "(GiB; about 16 KiB a point)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted sweep: skip its finished points."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Local worker processes (default: the CPU count; 1: in this process)."),
    executor: str = typer.Option("local", "--executor", help="local (processes) or dask (a cluster; pip install 'micbench[dask]')."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="The Dask scheduler's address, e.g. tcp://10.0.0.5:8786."),
):
    """Run a grid or a seeded Monte Carlo of one scenario and controller: one row per point, every metric.

    Each finished point is saved at once (OUT/points/); the table
    (OUT/sweep.csv and OUT/sweep.parquet) is written at the end, or on
    Ctrl-C with the points finished so far, which --resume then skips.
    The table is the same whichever executor and number of workers ran it.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from micbench.output.folders import output_path
    from micbench.output.files import safe_component
    from micbench.scenario.schema import load_scenario
    from micbench.studies.sweep import run_sweep, sweep_points

    scn = load_scenario(scenario, set_)
    points = sweep_points(grid, random, samples=samples, seed=seed, max_points=max_points,
                          max_table_bytes=int(max_memory * 1024**3))
    folder = output_path(out) if out is not None else Path("results") / "sweep" / f"{scn.name}_{safe_component(controller)}"
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), transient=True) as bar:
        task = bar.add_task("checking points", total=len(points))

        def checking(done, total):
            bar.update(task, completed=done)

        def progress(done, total):
            bar.update(task, description="sweep", completed=done)

        result = run_sweep(scenario, controller, points, folder, overrides=set_, resume=resume, executor=executor,
                           jobs=jobs or os.cpu_count() or 1, scheduler=scheduler, progress=progress, checking=checking)
    bad = sum(r.get("status") != "ok" for r in result.rows)
    typer.echo(f"{len(result.rows)} points ({bad} not ok) -> {folder / 'sweep.csv'}, {folder / 'sweep.parquet'}")


@app.command("list")
def list_():
    """List the controllers (name, summary, source), the scenarios under scenarios/ (spatial ones in scenarios/spatial/)
    and whether the compiled engine is built."""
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
    from micbench.scenario.schema import read_text_file, read_yaml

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
    from rich.console import Console
    from rich.table import Table

    from micbench.studies.conformance import check_controller as run_checks

    checks = run_checks(controller, str(scenario))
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
    from micbench.analysis.metrics import metrics_markdown

    typer.echo(metrics_markdown(), nl=False)


@app.command()
def compare(
    controllers: List[str] = typer.Argument(..., metavar="CONTROLLER",
                                            help="Controllers to compare: registered names or 'package.module:Class'."),
    scenario: List[Path] = typer.Option([], "--scenario", metavar="FILE",
                                        help="Scenario file (repeatable); default: every scenarios/*.yaml, sorted."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE",
                                   help="Override applied to every scenario (repeatable), e.g. --set simulation.duration=2."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: str = typer.Option("results/compare", "--out", "-o", help="Output folder (it may hold other comparisons)."),
    no_plot: bool = typer.Option(False, "--no-plot", help="Skip the overlay figures."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the written files."),
):
    """Compare controllers side by side over a set of scenarios.

    Runs every controller on every scenario (in parallel), prints one table
    per scenario (better value marked *) with a verdict, and writes
    <A>_vs_<B>.csv/.md/.json and <scenario>_<A>_vs_<B>.png into the output
    folder. A run that diverges or fails is a row saying so; bad input exits
    with code 2 before any run starts. Each run's status and metrics are also
    saved as it finishes (OUT/runs/A_vs_B/), so Ctrl-C keeps every finished run.
    The files of one comparison are moved in together at the end; a second
    micbench writing the same comparison meanwhile is refused (exit 2).
    """
    import json
    import shutil

    from micbench.studies.compare import compare as run_compare
    from micbench.studies.compare import comparison_stem, safe_name, scenario_files
    from micbench.output.folders import file_group, output_path
    from micbench.output.files import _json_clean, atomic_write_text

    out = output_path(out)
    paths = scenario or scenario_files()
    stem = comparison_stem(controllers)
    runs_dir = out / "runs" / stem

    def save(rec):
        atomic_write_text(runs_dir / f"{safe_name(rec.scenario)}__{safe_name(rec.controller)}.json",
                          json.dumps(_json_clean({"scenario": rec.scenario, "controller": rec.controller, "status": rec.status,
                                                  "message": rec.message, "metrics": rec.metrics}), indent=1) + "\n")

    # claimed (locked, checked writable) before any run; the previous comparison's saved runs give way to this one's
    with file_group(out, stem, last=f"{stem}.json") as group:
        shutil.rmtree(runs_dir, ignore_errors=True)
        bar = None
        if not quiet and sys.stderr.isatty():
            from rich.console import Console as _Console
            from rich.markup import escape as _escape
            from rich.progress import Progress

            bar = Progress(console=_Console(stderr=True), transient=True)
            task = bar.add_task("compare", total=len(paths) * len(controllers))
            bar.start()

        def progress(rec, done, total):
            save(rec)
            if bar is not None:
                bar.update(task, completed=done, total=total, description=_escape(f"{rec.scenario} / {rec.controller}"))

        try:
            result = run_compare(controllers, paths, overrides=set_, jobs=jobs, progress=progress)
        finally:
            if bar is not None:
                bar.stop()
        written = [out / n for n in result.write_files(group, plot=not no_plot)]
    if quiet:
        for p in written:
            typer.echo(str(p))
        return
    from rich.console import Console
    from rich.markup import escape

    console = Console()
    for item in result.rich_tables():
        console.print(item)
    n_fig = len(written) - 3
    console.print(escape(f"wrote {written[-3].with_suffix('')}.{{csv,md,json}}" + (f" and {n_fig} figure(s)" if n_fig else "")
                  + f"  ({len(result.runs)} run(s) in {result.wall_time:.1f} s, {result.jobs} job(s))"))


def main(argv=None):
    """Console entry point: micbench errors become one line and exit code 2 (4 for a plug-in that cannot be run)."""
    from micbench.errors import MicbenchError, PluginError, one_line
    from micbench.interrupts import Terminated, install, last_signal

    try:
        # typer >= 0.20 vendors click; its exceptions live there
        from typer._click.exceptions import ClickException
    except ImportError:  # pragma: no cover - older typer with a separate click
        from click.exceptions import ClickException

    import signal

    # a real Ctrl-C or SIGTERM is told from an interrupt a plug-in raises; SIGTERM cleans up as Ctrl-C does. Called
    # in a process of its own (argv None) the command's end ignores late signals; called in-process (tests) it
    # puts the caller's handlers back
    import warnings

    previous = None if argv is None else (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM), warnings.showwarning)
    install()
    _quiet_warnings()
    try:
        code = app(args=argv, standalone_mode=False)
    except MicbenchError as exc:
        if _DEBUG:
            import traceback

            traceback.print_exc()
        if isinstance(exc, PluginError):
            typer.echo(f"micbench: failed: {one_line(exc)}", err=True)
            _exit(previous, EXIT_FAILED)
        typer.echo(f"micbench: error: {one_line(exc)}", err=True)
        _exit(previous, EXIT_BAD_INPUT)
    except typer.Exit as exc:
        _exit(previous, exc.exit_code)
    except (typer.Abort, KeyboardInterrupt) as exc:
        # (click turns Ctrl-C into an abort, the signal's exception its cause)
        code = EXIT_TERMINATED if isinstance(exc, Terminated) or isinstance(exc.__cause__, Terminated) else EXIT_INTERRUPTED
    except ClickException as exc:  # usage errors: unknown option, missing argument, a value out of range: one line
        typer.echo(f"micbench: error: {one_line(exc.format_message())} (micbench COMMAND --help tells what is allowed)", err=True)
        _exit(previous, exc.exit_code)
    except Exception as exc:  # noqa: BLE001 -- a bug: one line, not a traceback, unless --debug
        if _DEBUG:
            raise
        text = str(exc).strip().splitlines()
        typer.echo(f"micbench: internal error: {type(exc).__name__}: {one_line(text[0] if text else '')} "
                   "(a bug in micbench or a plug-in; rerun with --debug for the traceback)", err=True)
        _exit(previous, EXIT_INTERNAL)
    if code == EXIT_INTERRUPTED and last_signal() == signal.SIGTERM:  # (typer reports any interrupt as 130)
        code = EXIT_TERMINATED
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        what = "interrupted" if code == EXIT_INTERRUPTED else "terminated (SIGTERM)"
        typer.echo(f"micbench: {what}; files already written are complete, none is half-written", err=True)
    _exit(previous, code if isinstance(code, int) else 0)


def _exit(previous, code):
    """Exit with ``code``: the command is over, so a signal arriving during the interpreter's shutdown changes nothing."""
    import signal

    if previous is None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    else:
        import warnings

        from micbench.interrupts import uninstall

        uninstall(*previous[:2])
        warnings.showwarning = previous[2]
    sys.exit(code)


def _quiet_warnings():
    """Warnings print as one line each (``micbench: warning: ...``), once per message, never as a stack excerpt."""
    import warnings

    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        from micbench.errors import one_line

        text = f"micbench: warning: {category.__name__}: {one_line(message, 200)}"
        if text not in seen:
            seen.add(text)
            print(text, file=sys.stderr)

    warnings.showwarning = show

