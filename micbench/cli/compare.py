"""micbench compare, summary, report and check: controllers side by side, the committed tables and the regression gate."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from micbench.cli.app import EXIT_REGRESSION, FORMAT_HELP, UsageError, app, figure_formats_option
from micbench.interrupts import held


@app.command()
def compare(
    controllers: List[str] = typer.Argument(..., metavar="CONTROLLER",
                                            help="Controllers to compare: registered names or 'package.module:Class'."),
    scenario: List[Path] = typer.Option([], "--scenario", metavar="FILE",
                                        help="Scenario YAML file, or the name of a shipped scenario (repeatable; `micbench "
                                             "scenarios` lists them); default: every scenarios/*.yaml of the working folder, "
                                             "sorted, or where it has no scenarios/ folder every planar scenario micbench ships."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE",
                                   help="Override applied to every scenario (repeatable), e.g. --set simulation.duration=2."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: str = typer.Option("results/compare", "--out", "-o", help="Output folder (it may hold other comparisons)."),
    no_plot: bool = typer.Option(False, "--no-plot", help="Skip the figures (the overview heat map and the overlays)."),
    formats: List[str] = typer.Option([], "--format", metavar="FORMAT", help=FORMAT_HELP),
    full: bool = typer.Option(False, "--full", help="Also print every scenario's table of every metric (the files always hold them)."),
    seeds: Optional[int] = typer.Option(None, "--seeds", min=1, max=1000,
                                        help="Seeds per noisy scenario (its own and ones derived from it): mean and 95% interval, "
                                             "and a win only where the intervals separate. Default: each scenario's `seeds` "
                                             "(1); a noiseless scenario runs once."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the written files."),
    time_limit: Optional[float] = typer.Option(None, "--time-limit", min=0.001, metavar="SECONDS",
                                               help="A run still going after this many seconds of wall time is ended and is a "
                                                    "failed row (default: 120 s + 20 s per simulated second)."),
    no_time_limit: bool = typer.Option(False, "--no-time-limit", help="No wall-time limit on a run."),
    max_memory: float = typer.Option(4.0, "--max-memory", min=0.001, metavar="GIB",
                                     help="Refuse (exit 2), before any run, a scenario whose run would need more memory "
                                          "than this (GiB) for its time series."),
):
    """Compare controllers side by side over a set of scenarios.

    Runs every controller on every scenario (in parallel) and prints the
    overview: per scenario, each controller's status, stability and
    headline metrics (tracking error, peak orientation error, impedance
    residual, contact force error against the target impedance, control
    effort) with its ratio to the first controller and the better one
    marked *, then a verdict across the library (wins per controller per
    metric; where a controller failed or went unstable). --full adds one
    table per scenario with every metric. Writes <A>_vs_<B>.csv/.md/.json
    (the Markdown and JSON headed by the overview), <A>_vs_<B>_overview.png
    (each controller's ratio to the first, log scale) and
    <scenario>_<A>_vs_<B>.png into the output folder (.pdf, .svg with --format). Tables fit the
    terminal: names never wrap; a table too wide is stacked. A run that diverges or fails is a row saying so; bad input exits
    with code 2 before any run starts. Each run's status and metrics are also
    saved as it finishes (OUT/runs/A_vs_B/), so Ctrl-C keeps every finished run.
    The files of one comparison are moved in together at the end; a second
    micbench writing the same comparison meanwhile is refused (exit 2).
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        import json
        import shutil

        from micbench.output.files import _json_clean, atomic_write_text
        from micbench.output.folders import file_group, output_path
        from micbench.scenario.shipped import default_scenarios, resolve_scenario
        from micbench.studies.compare import compare as run_compare
        from micbench.studies.compare import comparison_stem, safe_name

    fmts = figure_formats_option(formats)
    out = output_path(out)
    paths = [resolve_scenario(p) for p in scenario] or default_scenarios()
    stem = comparison_stem(controllers)
    runs_dir = out / "runs" / stem

    def save(rec):
        atomic_write_text(runs_dir / f"{safe_name(rec.scenario)}__{safe_name(rec.controller)}.json",
                          json.dumps(_json_clean({"scenario": rec.scenario, "controller": rec.controller, "status": rec.status,
                                                  "message": rec.message, "metrics": rec.metrics}), indent=1) + "\n")

    # claimed (locked, checked writable) before any run; the previous comparison's saved runs give way to this one's
    with file_group(out, stem, last=f"{stem}.json", kind="comparison") as group:
        shutil.rmtree(runs_dir, ignore_errors=True)
        bar = []

        def progress(rec, done, total):
            save(rec)
            if quiet or not sys.stderr.isatty():
                return
            from rich.markup import escape as _escape

            if not bar:  # (the bar counts every seed's run; started once the inputs are checked in a child, unforked)
                from rich.console import Console as _Console
                from rich.progress import Progress

                bar.append(Progress(console=_Console(stderr=True), transient=True))
                bar.append(bar[0].add_task("compare", total=total))
                bar[0].start()
            bar[0].update(bar[1], completed=done, total=total, description=_escape(f"{rec.scenario} / {rec.controller}"))

        try:
            result = run_compare(controllers, paths, overrides=set_, jobs=jobs, progress=progress, seeds=seeds, isolate=True,
                                 time_limit=None if no_time_limit else (time_limit or "default"),
                                 max_memory=int(max_memory * 2**30))
        finally:
            if bar:
                bar[0].stop()
        written = [out / n for n in result.write_files(group, plot=not no_plot, formats=fmts)]
    notes = [f"note: {r.scenario} / {r.controller}: {r.left_running}" for r in result.runs if r.left_running]
    if quiet:
        for p in written:
            typer.echo(str(p))
        for note in notes:
            typer.echo(f"micbench: {note}", err=True)
        return
    from rich.console import Console
    from rich.markup import escape

    console = Console()
    items = (result.rich_tables(width=console.width) if full else []) + result.rich_overview(width=console.width)
    for item in items:
        console.print(item)
    for note in notes:
        console.print(escape(note))
    n_fig = len(written) - 3
    console.print(escape(f"wrote {written[-3].with_suffix('')}.{{csv,md,json}}" + (f" and {n_fig} figure(s)" if n_fig else "")
                  + f"  ({sum(max(1, len(r.seed_runs)) for r in result.runs)} run(s) in {result.wall_time:.1f} s, {result.jobs} job(s))"))


@app.command()
def summary(
    controllers: List[str] = typer.Argument(None, metavar="[CONTROLLER]...", help="Controllers (default: ic oic mic)."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: str = typer.Option("results/summary.md", "--out", "-o", help="The Markdown file (a .csv is written beside it)."),
):
    """Regenerate results/summary.md: every scenario in scenarios/ x every controller, the key metrics.

    The scenarios are the working folder's scenarios/*.yaml, or where it has
    no scenarios/ folder the planar ones micbench ships. The file is a
    product of this command, never edited by hand.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.output.folders import file_group, output_file
        from micbench.output.tables import write_summary
        from micbench.studies.compare import compare as run_compare

    out = output_file(out)
    files = _scenario_set(False)
    with file_group(out.parent, "tables", what=str(out.parent)) as tables:  # claimed first; the two files moved in together
        result = run_compare(controllers or ["ic", "oic", "mic"], files, jobs=jobs, seeds=1, isolate=True)
        written = [out.parent / p.name for p in write_summary(result, tables / out.name, source=_folder_of(files))]
    for p in written:
        typer.echo(str(p))


def _scenario_set(quick, where=None, *, spatial=False):
    """The scenario files of ``where`` (a folder given on the command line), or by default the working folder's
    ``scenarios/`` (its ``spatial/`` with ``spatial``) where there is one, else the shipped library's
    (:func:`~micbench.scenario.shipped.default_scenarios`: in the repository the paths stay ``scenarios/...``, so the
    committed tables do not change); ``quick``: the quick set only."""
    from micbench.scenario.shipped import default_scenarios
    from micbench.studies.compare import scenario_files
    from micbench.studies.gate import QUICK_SCENARIOS

    files = default_scenarios(spatial=spatial) if where is None else scenario_files(where)
    if quick:
        files = [f for f in files if Path(f).stem in QUICK_SCENARIOS]
    return files


def _folder_of(files):
    """The folder the tables name as their scenarios' (``scenarios/`` in the repository), with a closing slash."""
    return f"{Path(files[0]).parent.as_posix().rstrip('/')}/" if files else "scenarios/"


@app.command()
def report(
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default: the CPU count)."),
    out: str = typer.Option("results", "--out", "-o", help="Folder of the committed tables."),
    quick: bool = typer.Option(False, "--quick", help="Only the quick scenario set (impact, rigid_impact, free_motion)."),
    figures: bool = typer.Option(True, "--figures/--no-figures",
                                 help="Also the figures and per-run files (not committed): OUT/compare/ and OUT/impact/mic/."),
    formats: List[str] = typer.Option([], "--format", metavar="FORMAT", help=FORMAT_HELP),
    scenarios: Optional[Path] = typer.Option(None, "--scenarios", metavar="DIR",
                                             help="The folder of scenarios to tabulate, e.g. scenarios/spatial (with --out "
                                                  "results/spatial); default: the working folder's scenarios/, or where it has "
                                                  "none the planar scenarios micbench ships. The Figure 4 reproduction is "
                                                  "written for the default set only."),
    set_: List[str] = typer.Option([], "--set", "-s", metavar="KEY=VALUE", help="Override a field in every scenario (repeatable)."),
):
    """Regenerate every committed table under results/ from the scenarios, in one command.

    Writes summary.md/.csv (every scenario x ic, oic, mic: the key metrics and
    the linearised verdict), stability.md (each run's verdict and spectral
    radius, and the two-mass study) and reproduction.md (the paper's Figure 4
    targets beside ours). Deterministic to the last printed digit: the same
    code and scenarios give the same files, byte for byte.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        import contextlib

        from micbench.output.files import write_run_files
        from micbench.output.folders import file_group, output_path, run_folder
        from micbench.output.tables import write_report
        from micbench.scenario.loading import load_scenario
        from micbench.sim.loop import simulate
        from micbench.studies.compare import compare as run_compare
        from micbench.studies.compare import comparison_stem

    fmts = figure_formats_option(formats)
    out = output_path(out)
    files = _scenario_set(quick, scenarios)
    # the paper's Figure 4 run: the default set's impact.yaml (scenarios/impact.yaml in the repository)
    impact_file = next((f for f in files if Path(f).name == "impact.yaml"), None) if scenarios is None else None
    with_impact = impact_file is not None
    with contextlib.ExitStack() as claimed:
        # every folder it writes is claimed (locked, checked writable) before the first run
        tables = claimed.enter_context(file_group(out, "tables", what=str(out)))  # (the tables are moved in together)
        if figures:
            stem = comparison_stem(["ic", "oic", "mic"])
            group = claimed.enter_context(file_group(out / "compare", stem, last=f"{stem}.json", kind="comparison"))
            stage = claimed.enter_context(run_folder(out / "impact" / "mic")) if with_impact else None
        result = run_compare(["ic", "oic", "mic"], files, overrides=set_, jobs=jobs, seeds=1, isolate=True)
        impact = None
        if with_impact:
            impact = simulate(load_scenario(impact_file, set_), "mic", source=str(impact_file))
        source = _folder_of(files) if scenarios is None else f"{scenarios.as_posix().rstrip('/')}/"
        for p in write_report(result, impact, tables.staging, source=source):
            typer.echo(str(out / p.name))
        if figures:
            written = result.write_files(group, formats=fmts)
            if impact is not None:
                written += write_run_files(impact, stage, scenario_path=impact_file, formats=fmts)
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

    Runs ic, oic and mic on every scenario of scenarios/ and scenarios/spatial/
    (--quick: the baseline's quick planar ones), prints what moved (old,
    new, change, limit) with each metric's tolerance from the baseline file,
    and exits 1 on a regression: a status or verdict that changed, a metric
    that disappeared, one that moved beyond its limit in the worse
    direction (or either way, if it has no better direction), or a run of
    the baseline that is no longer produced. --update
    writes the baseline instead.
    """
    with held():  # (an interrupt during these imports is delivered once they are done)
        from micbench.output.folders import output_file
        from micbench.studies.compare import compare as run_compare
        from micbench.studies.gate import baseline_from, check_against, load_baseline, write_baseline

    out = output_file(out) if out is not None else None
    previous = load_baseline(baseline) if baseline.exists() or not update else None
    # every planar and 3-D scenario of the library (the quick set: the baseline's quick planar ones)
    files = _scenario_set(quick) + ([] if quick else _scenario_set(False, spatial=True))
    if previous is not None and quick:
        files = [f for f in files if Path(f).stem in previous.get("quick", [])]
    controllers = (previous or {}).get("controllers") or ["ic", "oic", "mic"]
    if set_ and not update:
        raise UsageError("--set: a check reruns the baseline's own overrides; give --set with --update")
    overrides = list(set_) if update else list((previous or {}).get("overrides", []))
    # (the gate: each scenario's own seed)
    result = run_compare(controllers, files, overrides=overrides, jobs=jobs, seeds=1, isolate=True)
    if update:
        write_baseline(baseline_from(result, previous=previous, overrides=overrides), baseline)
        typer.echo(f"wrote {baseline}: {len(result.runs)} runs")
        return
    gate = check_against(previous, result, quick=quick)
    text = gate.to_markdown()
    typer.echo(text, nl=False)
    if out is not None:
        from micbench.output.files import atomic_write_text

        atomic_write_text(out, text)
    if gate.regressions:
        typer.echo(f"micbench check: {len(gate.regressions)} regression(s) against {baseline}", err=True)
        raise typer.Exit(EXIT_REGRESSION)
