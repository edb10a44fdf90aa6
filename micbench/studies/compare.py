"""Side-by-side comparison of controllers over a set of scenarios.

:func:`compare` runs every controller on every scenario (in parallel worker
processes), and returns a :class:`ComparisonResult`: the documented metrics
of every run, which controller is better on each metric (:data:`BETTER`:
the direction each metric declares in :mod:`micbench.analysis.metrics`), and a verdict per
scenario computed from the metrics. :meth:`ComparisonResult.write` writes
the tables and one overlay figure per scenario.

A run that diverges or fails is a result like any other (its ``status`` and
``message`` say so), and so is an unexpected exception inside one run: it
becomes a ``failed`` run carrying the exception's text. Bad input (an
unknown controller, an invalid scenario file or override) raises before any
run starts.

Output files, for controllers ``A``, ``B``, ... (names made path-safe, see
:func:`safe_name`), in ``out_dir``:

``A_vs_B.csv``
    The wide table: columns ``scenario, metric, unit, A, B, ..., better``;
    one row per scenario and metric (``status``, ``message`` when a run is
    not ok, every scalar metric except :data:`~micbench.metrics.TIMING_METRICS`,
    then the ``verdict: ...`` rows). Numbers have 10 significant digits;
    an empty cell is "not applicable". ``better`` lists the better
    controller(s), ``;``-separated. Verdict rows hold ``yes`` in the
    controllers they name. "Better" follows :data:`BETTER`, among ok runs,
    with ties within :data:`TIE_TOLERANCE`.
``A_vs_B.md``
    One Markdown table per scenario (pandas ``to_markdown``), the better
    value in bold, 4 significant digits, and the verdict.
``A_vs_B.json``
    Every metric of every run (timing and saturation intervals included),
    status, message, the better controllers per metric and the verdicts.
``<scenario>_A_vs_B.png``
    Per scenario, the object's position and angle errors and the contact
    force of every controller overlaid (and a moving base's pose error and
    thruster wrench); ``.pdf`` and ``.svg`` as well or instead with
    ``formats=`` of :meth:`ComparisonResult.write`.
``A_vs_B_overview.png``
    The overview's heat map (:meth:`ComparisonResult.overview_figure`), in
    the same formats.

The CSV and Markdown files depend only on the inputs: the same scenarios,
overrides and controllers give byte-identical files, whatever ``jobs``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd
from rich.console import Console
from rich.markup import escape
from rich.measure import Measurement
from rich.table import Table
from rich.text import Text
from scipy import stats

from micbench import __version__
from micbench.analysis.metrics import BETTER, OVERVIEW_METRICS, TIMING_METRICS, _unit_table, better_direction, compute_metrics, is_gated, metric_unit  # noqa: F401 (_unit_table: tests read it here)
from micbench.analysis.metrics import lookup_expanded as _lookup  # noqa: F401 (tests read it here)
from micbench.controllers import get_controller, make_controller
from micbench.controllers.registry import ENTRY_POINT_GROUP
from micbench.errors import RegistrationError, ScenarioError
from micbench.output.figures import Figure, FigureCanvasAgg, figure_bytes, figure_formats, matplotlib  # (matplotlib as figures imports it: any MPLBACKEND)
from micbench.output.files import _json_clean, format_value, safe_component
from micbench.output.folders import file_group
from micbench.plant import make_plant
from micbench.scenario.loading import load_scenario
from micbench.scenario.schema import MAX_SEEDS
from micbench.sim.memory import DEFAULT_MAX_MEMORY, check_memory
from micbench.studies.isolation import WorkerPool, default_time_limit, run_isolated
from micbench.studies.tasks import PLOT_SIGNALS, comparison_run

__all__ = [
    "comparison_stem",
    "BETTER",
    "HEADLINE",
    "TIE_TOLERANCE",
    "PLOT_SIGNALS",
    "RunRecord",
    "ComparisonResult",
    "compare",
    "better_direction",
    "metric_unit",
    "safe_name",
    "scenario_files",
]

#: values within this relative distance of the best tie with it (about the 4 significant digits the tables show)
TIE_TOLERANCE = 1e-3

#: the overview's headline metrics, (label, metric), in column order; status and stability are columns of their own
HEADLINE = OVERVIEW_METRICS  # (micbench.analysis.metrics: a result's HTML view shows the same)

#: the overview heat map's colour of a cell with no ratio
OVERVIEW_GREY = "0.85"


def overview_norm():
    """The overview heat map's colour scale over log10 of a ratio: linear within 10 % of 1 (log10 1.1 = 0.041) and
    logarithmic beyond, to a decade either way (clipped there): 1.1 takes a quarter of the red half, 1.01 stays white."""
    return matplotlib.colors.SymLogNorm(linthresh=math.log10(1.1), linscale=1.0, vmin=-1.0, vmax=1.0, base=10, clip=True)


#: the verdict rows: (row name in the tables, metric it is computed from or None)
_VERDICTS = (("tracks best", "rms_error_position"), ("settles fastest", "settling_time_position"),
             ("closest to target impedance", "impedance_residual_rms_object"), ("unstable", None), ("failed", None))
_RESERVED_COLUMNS = ("scenario", "metric", "unit", "better")


# --------------------------------------------------------------------------
# names, units and directions
# --------------------------------------------------------------------------
def safe_name(name):
    """``name`` with everything but letters, digits, ``.``, ``_`` and ``-`` replaced by ``_``.

    ``"my_pkg.mod:MyController"`` becomes ``"my_pkg.mod_MyController"``; a
    leading dot is replaced too, so no result is a hidden file
    (:func:`micbench.report.safe_component`).
    """
    return safe_component(name)


def scenario_files(directory="scenarios"):
    """Every ``*.yaml`` file in ``directory``, sorted by name.

    Raises
    ------
    ScenarioError
        If there is none.
    """
    files = sorted(Path(directory).glob("*.yaml"))
    if not files:
        raise ScenarioError("no *.yaml scenario files here; pass --scenario FILE", source=str(directory))
    return files


def comparison_stem(controllers):
    """The file stem of a comparison of ``controllers``: ``A_vs_B`` (names made path-safe; hashed when very long)."""
    stem = "_vs_".join(safe_name(c) for c in controllers)
    if len(stem) > 150:  # file names are limited to 255 bytes
        stem = stem[:120] + "_" + hashlib.sha1(stem.encode()).hexdigest()[:12]
    return stem


def _round(v):
    """The value as written (10 significant digits), for comparisons that agree with the files."""
    return float(f"{v:.10g}")


def _winners(vals, direction):
    """The keys of ``vals`` (controller -> value) whose value is best, ties within :data:`TIE_TOLERANCE` included."""
    if not vals:
        return ()
    key = {"lower": lambda x: x, "higher": lambda x: -x, "closer_to_zero": abs}[direction]
    best_c = min(vals, key=lambda c: key(vals[c]))
    best = vals[best_c]
    return tuple(c for c, v in vals.items()
                 if key(v) - key(best) <= TIE_TOLERANCE * max(abs(v), abs(best)))


def _min_width(table):
    """The terminal columns ``table`` needs to be drawn with no cell shortened or wrapped (its natural width)."""
    console = Console(width=10_000, file=io.StringIO())
    return Measurement.get(console, console.options, table).maximum


def _short(message, width=48):
    """A run's message for a legend: up to the first parenthesis, at most ``width`` characters."""
    text = message.split(" (", 1)[0]
    return text if len(text) <= width else text[: width - 3] + "..."


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _base_series(signals):
    """A run's :data:`PLOT_SIGNALS` with the base's overlay series added where it has them: ``base position error`` (the
    norm, m), ``base angle error`` (rad), ``thruster force`` and ``thruster torque`` (the largest over the axes)."""
    out = dict(signals)
    position = [signals[f"base_err_{c}"] for c in ("x", "y", "z") if f"base_err_{c}" in signals]
    if position:
        out["base position error"] = np.sqrt(sum(np.square(p) for p in position))
        out["base angle error"] = signals.get("base_err_angle", signals.get("base_err_theta"))
    for key, name in (("f_base", "thruster force"), ("n_base", "thruster torque")):
        parts = [v for n, v in signals.items() if n == key or n.startswith(key + "_")]
        if parts:
            out[name] = np.max(np.abs(np.vstack(parts)), axis=0)
    return {k: v for k, v in out.items() if v is not None}


def _fmt_csv(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


# --------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------
@dataclass
class RunRecord:
    """One controller on one scenario.

    Attributes
    ----------
    scenario : str
        The scenario's label (its ``name``, made unique in the comparison).
    scenario_file : str
    controller : str
        The controller as named by the caller.
    status : {"ok", "diverged", "failed"}
    message : str
        Empty when ok, e.g. ``"diverged at t = 2.310 s (...)"``.
    metrics : dict
        :func:`micbench.metrics.compute_metrics` of the run (only
        ``status`` if it has no samples).
    signals : dict of str to ndarray
        :data:`PLOT_SIGNALS` of the run (possibly empty arrays).
    limits : dict of str to float
        The actuator limit of each command among :data:`PLOT_SIGNALS` (a
        free-flying base's thrusters: N, N m), for the figures.
    wall_time, simulated_time : float
    traceback : str
        The worker's traceback when an unexpected exception failed the run.
    target_impedance : {"scenario", "controller"}
        What the run's impedance residuals and contact force error are
        measured against: the scenario's ``impedance``, or the target the
        controller declares (:meth:`~micbench.controllers.base.Controller.target_impedance`).
    """

    scenario: str
    scenario_file: str
    controller: str
    status: str
    message: str
    metrics: dict
    signals: dict = field(repr=False, default_factory=dict)
    limits: dict = field(repr=False, default_factory=dict)
    wall_time: float = 0.0
    simulated_time: float = 0.0
    traceback: str = ""
    #: threads or processes the controller left running when its run ended (they were ended), or ""
    left_running: str = ""
    #: with several seeds (a noisy scenario): every seed's ``(seed, status, message, metrics)``, the scenario's own seed
    #: first (whose run this record is)
    seed_runs: tuple = ()
    target_impedance: str = "scenario"


def derived_seeds(seed, n):
    """The ``n`` seeds a comparison runs a noisy scenario with: its own ``seed`` first, then ones derived from it
    (numpy's SeedSequence of (seed, k)), so the first run is the one a single-seed comparison makes."""
    return [int(seed)] + [int(np.random.SeedSequence([int(seed), k]).generate_state(1)[0]) for k in range(1, n)]


def seed_interval(values):
    """Mean and 95 % confidence interval of the mean of ``values`` (Student's t, n - 1 degrees of freedom):
    ``(mean, low, high)``; with one value the interval is that value."""
    x = np.asarray(values, float)
    mean = float(np.mean(x))
    if len(x) < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.975, len(x) - 1) * np.std(x, ddof=1) / math.sqrt(len(x)))
    return mean, mean - half, mean + half


# --------------------------------------------------------------------------
# validation, before any run
# --------------------------------------------------------------------------
def _entry_point_names():
    return {ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _worker_spec(name, cls, entry_points):
    """How a worker process finds the controller: its name if the worker can resolve it, else ``module:Class``."""
    if ":" in name or name in entry_points:
        return name, True
    module, qual = getattr(cls, "__module__", ""), getattr(cls, "__qualname__", "")
    importable = bool(module) and module not in ("__main__", "__mp_main__") and "<locals>" not in qual
    return f"{module}:{qual}", importable


def _prepare(controllers, scenario_paths, overrides, seeds=None, max_memory=DEFAULT_MAX_MEMORY):
    """Check every input before any run.

    Returns
    -------
    tuple
        ``(controllers, labels, paths, samples, specs, importable, seed_lists, durations)``:
        the names, unique scenario labels, paths, sample counts, each
        controller's spec for a worker, whether a worker can import it,
        each scenario's seeds (one unless it is noisy: ``seeds``, else the
        scenario's own ``seeds``) and simulated durations.
    """
    controllers = [str(c) for c in controllers]
    if not controllers:
        raise RegistrationError("name at least one controller to compare")
    seen = set()
    for c in controllers:
        if c in seen:
            raise RegistrationError(f"controller {c!r} is named twice")
        if c in _RESERVED_COLUMNS:
            raise RegistrationError(f"controller name {c!r} clashes with a table column; register it under another name")
        seen.add(c)
    entry_points = _entry_point_names()
    specs, importable = {}, {}
    for c in controllers:
        cls = get_controller(c)  # RegistrationError: unknown or not importable
        specs[c], importable[c] = _worker_spec(c, cls, entry_points)

    paths = [Path(p) for p in scenario_paths]
    if not paths:
        raise ScenarioError("no scenario files to compare on")
    labels, samples, used, seed_lists, durations = [], [], set(), [], []
    for path in paths:
        scn = load_scenario(path, overrides)  # ScenarioError
        plant = make_plant(scn, source=str(path))
        plant.check_initial_grasps(source=str(path))  # ScenarioError: grasps that do not close or reach
        check_memory(scn, max_memory, plant=plant, source=str(path))  # MemoryBudgetError: a run that would not fit
        for c in controllers:
            try:
                make_controller(c, scn, source=str(path))
            except (ScenarioError, RegistrationError):
                raise  # bad gains, bad plug-in: the input is wrong
            except Exception:  # noqa: BLE001 -- left to the run, where it becomes a failed row
                pass
        label, k = scn.name, 1
        while safe_name(label) in used:
            k += 1
            label = f"{scn.name}_{k}"
        used.add(safe_name(label))
        labels.append(label)
        samples.append(scn.simulation.samples)
        durations.append(scn.simulation.duration)
        n = (seeds if seeds is not None else scn.seeds) if scn.stochastic else 1
        seed_lists.append(derived_seeds(scn.seed, n))
    return controllers, labels, paths, samples, specs, importable, seed_lists, durations


# --------------------------------------------------------------------------
# the comparison
# --------------------------------------------------------------------------
def compare(controllers, scenario_paths=None, *, overrides=(), jobs=None, progress=None, scenario_dir="scenarios", seeds=None,
            isolate=False, time_limit="default", max_memory=DEFAULT_MAX_MEMORY):
    """Run every controller on every scenario and collect the metrics.

    Parameters
    ----------
    controllers : sequence of str
        Registered names or ``"module:Class"`` strings, in column order.
    scenario_paths : sequence of path-like, optional
        Scenario YAML files, in row order. Default: every ``*.yaml`` in
        ``scenario_dir``, sorted (:func:`scenario_files`).
    overrides : sequence of str
        ``"key.path=value"`` overrides applied to every scenario.
    jobs : int, optional
        Worker processes (default: ``os.cpu_count()``). With one job, or
        one run, the runs happen in this process, one after the other.
    progress : callable, optional
        Called as ``progress(record, done, total)`` after each finished run.
    scenario_dir : path-like
        Where the default scenario set is looked for.
    seeds : int, optional
        Seeds per noisy scenario (its sensors draw noise): the scenario's
        own seed and ``seeds - 1`` derived from it (:func:`derived_seeds`).
        Default: each scenario's ``seeds`` (1 unless it says otherwise). A
        noiseless scenario runs once. With several seeds the tables give
        each metric's mean and 95 % interval, and a controller is better
        only where the intervals separate.
    isolate : bool
        Run every run in a worker process even with one job (the command
        line does): a plug-in that ends its process, hangs or leaves threads
        behind then fails its own run and nothing else. With ``jobs=1`` and
        ``isolate=False`` the runs happen in this process, one after the
        other (a controller defined in ``__main__`` or a notebook can run).
    time_limit : float, None or "default"
        The wall-time limit of each run in a worker process, in seconds:
        a run past it is ended and becomes a failed record. ``"default"``:
        :func:`~micbench.studies.isolation.default_time_limit` of the
        scenario's duration (120 s + 20 s per simulated second); None: none.
        Runs in this process have none.
    max_memory : int or None
        Each run's memory budget (bytes; :func:`micbench.sim.memory.check_memory`),
        checked for every scenario before any run starts.

    Returns
    -------
    ComparisonResult

    Raises
    ------
    RegistrationError
        An unknown, duplicated or unloadable controller (before any run).
    ScenarioError
        An invalid scenario file, override or controller gain (before any run).

    Notes
    -----
    Workers (:class:`~micbench.studies.isolation.WorkerPool`) are started
    with the ``spawn`` method (Pinocchio and forked threads do not mix) and
    get this process's ``sys.path``, so a ``"module:Class"`` controller
    importable here is importable there. A controller registered only in
    this process (``@register`` in a script) is sent to the workers as
    ``module:Class``; one defined in ``__main__`` or inside a function can
    only run with ``jobs=1`` and ``isolate=False``. A worker that dies (a
    crash in compiled code, ``os._exit``) or overruns ``time_limit`` fails
    the run it was running, and only that one; a fresh worker takes the
    rest. As with any ``spawn`` pool, a script that calls this with
    ``jobs > 1`` must do so under ``if __name__ == "__main__":``.
    """
    if jobs is None:
        jobs = os.cpu_count() or 1
    jobs = int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    overrides = tuple(overrides)
    if scenario_paths is None:
        scenario_paths = scenario_files(scenario_dir)
    if seeds is not None and not 1 <= int(seeds) <= MAX_SEEDS:
        raise ValueError(f"seeds must be from 1 to {MAX_SEEDS}, got {seeds}")
    inputs = (controllers, list(scenario_paths), overrides, None if seeds is None else int(seeds), max_memory)
    if isolate:  # (checking builds every controller: a plug-in's own code runs in a child, as its runs do in workers)
        prepared, _ = run_isolated(lambda report: _prepare(*inputs), what="checking the comparison's controllers and scenarios")
    else:
        prepared = _prepare(*inputs)
    controllers, labels, paths, samples, specs, importable, seed_lists, durations = prepared

    tasks = [(i, j, k) for i in range(len(paths)) for j in range(len(controllers)) for k in range(len(seed_lists[i]))]
    total = len(tasks)
    workers = min(jobs, total)
    if workers > 1 or isolate:
        stuck = [c for c in controllers if not importable[c]]
        if stuck:
            raise RegistrationError(
                f"controller {stuck[0]!r} ({specs[stuck[0]]}) cannot be imported by worker processes; "
                "define it in an importable module or use jobs=1 with isolate=False")
    results = {}
    start = time.perf_counter()

    def seeded(i, k):  # (the scenario's own seed first: the run a single-seed comparison makes)
        return overrides + ((f"seed={seed_lists[i][k]}",) if k else ())

    def finish(key, fields):
        i, j, k = key
        rec = RunRecord(scenario=labels[i], scenario_file=str(paths[i]), controller=controllers[j], **fields)
        results[key] = rec
        if progress is not None:
            progress(rec, len(results), total)

    def payload(key):
        i, j, k = key
        c = controllers[j]
        return (str(paths[i]), seeded(i, k), specs[c], c if specs[c] != c else None, max_memory)

    if workers <= 1 and not isolate:
        for key in tasks:
            finish(key, comparison_run((str(paths[key[0]]), seeded(key[0], key[2]), controllers[key[1]], None, max_memory)))
    else:
        # longest runs first, so the pool finishes sooner; the results' order does not depend on it
        order = sorted(tasks, key=lambda key: -samples[key[0]])
        limit = (lambda key: default_time_limit(durations[key[0]])) if time_limit == "default" else (lambda key: time_limit)
        WorkerPool(comparison_run, workers, time_limit=limit).run(order, payload, finish)
    runs = []
    for i in range(len(paths)):
        for j in range(len(controllers)):
            rec = results[(i, j, 0)]
            if len(seed_lists[i]) > 1:
                rec.seed_runs = tuple((seed, results[(i, j, k)].status, results[(i, j, k)].message, results[(i, j, k)].metrics)
                                      for k, seed in enumerate(seed_lists[i]))
            runs.append(rec)
    runs = tuple(runs)
    return ComparisonResult(controllers=tuple(controllers), scenarios=tuple(labels),
                            scenario_files=tuple(str(p) for p in paths), overrides=overrides, runs=runs,
                            jobs=workers, wall_time=time.perf_counter() - start)


# --------------------------------------------------------------------------
# the result
# --------------------------------------------------------------------------
@dataclass
class ComparisonResult:
    """Every run of a comparison, and the tables and figures made from them.

    Attributes
    ----------
    controllers : tuple of str
        Column order.
    scenarios : tuple of str
        Scenario labels, row order.
    scenario_files : tuple of str
    overrides : tuple of str
    runs : tuple of RunRecord
        Scenario-major, controller-minor.
    jobs : int
        Worker processes used (1: in this process).
    wall_time : float
        Seconds for all runs.
    """

    controllers: tuple
    scenarios: tuple
    scenario_files: tuple
    overrides: tuple
    runs: tuple
    jobs: int = 1
    wall_time: float = 0.0

    # -- lookups ----------------------------------------------------------
    def run(self, scenario, controller):
        """The :class:`RunRecord` of ``controller`` on ``scenario``."""
        for r in self.runs:
            if r.scenario == scenario and r.controller == controller:
                return r
        raise KeyError((scenario, controller))

    def _runs_of(self, scenario):
        return [self.run(scenario, c) for c in self.controllers]

    # -- several seeds (a noisy scenario) -------------------------------------
    def n_seeds(self, scenario):
        """How many seeds each controller ran ``scenario`` with (1: one run)."""
        return max(1, len(self._runs_of(scenario)[0].seed_runs))

    def status_of(self, scenario, controller):
        """The run's status; with several seeds "ok" when every seed's run is, else e.g. "diverged (2 of 5 seeds)"."""
        r = self.run(scenario, controller)
        if not r.seed_runs:
            return r.status
        bad = [st for _, st, _, _ in r.seed_runs if st != "ok"]
        if not bad:
            return "ok"
        worst = "failed" if "failed" in bad else "diverged"
        return f"{worst} ({len(bad)} of {len(r.seed_runs)} seeds)"

    def seed_values(self, scenario, controller, metric):
        """``metric`` over the seeds whose run is ok and gives a finite number (several seeds only)."""
        return [float(m[metric]) for _, st, _, m in self.run(scenario, controller).seed_runs if st == "ok" and _number(m.get(metric))]

    def interval(self, scenario, controller, metric):
        """``(mean, low, high)`` of ``metric`` over the seeds (95 % Student's t interval of the mean), or None with one
        seed or no finite value."""
        if self.n_seeds(scenario) < 2:
            return None
        vals = self.seed_values(scenario, controller, metric)
        return seed_interval(vals) if vals else None

    def value(self, scenario, controller, metric):
        """The value the tables show: the run's metric, or with several seeds the mean of a numeric one."""
        r = self.run(scenario, controller)
        v = r.metrics.get(metric)
        if self.n_seeds(scenario) < 2 or not _number(v) and v is not None:
            return v
        ci = self.interval(scenario, controller, metric)
        return ci[0] if ci else None

    def metric_names(self, scenario):
        """The table's metrics for a scenario: scalar metrics of its runs, first-seen order, no timing."""
        names = []
        for r in self._runs_of(scenario):
            for k, v in r.metrics.items():
                if k not in names and is_gated(k) and not isinstance(v, (list, dict)):
                    names.append(k)
        return names

    def better(self, scenario, metric):
        """Controllers with the better value of ``metric`` on ``scenario`` (see :data:`BETTER`).

        Only runs with status ok and a finite value compete, compared at the
        10 significant digits the CSV holds; values within a relative
        :data:`TIE_TOLERANCE` of the best tie with it. Nothing is marked when
        fewer than two compete, when they all tie, or when the metric has no
        better direction.

        Returns
        -------
        tuple of str
        """
        direction = better_direction(metric)
        if direction is None:
            return ()
        if self.n_seeds(scenario) > 1:
            return self._better_over_seeds(scenario, metric, direction)
        vals = {}
        for r in self._runs_of(scenario):
            v = r.metrics.get(metric)
            if r.status == "ok" and _number(v):
                vals[r.controller] = _round(float(v))
        winners = _winners(vals, direction)
        return () if len(vals) < 2 or len(winners) == len(vals) else winners

    def _better_over_seeds(self, scenario, metric, direction):
        """With several seeds: the controller whose 95 % interval lies wholly on the better side of every other's (among
        controllers whose every seed ran ok); none where the intervals overlap ("no difference at N seeds")."""
        key = {"lower": lambda x: x, "higher": lambda x: -x, "closer_to_zero": abs}[direction]
        spans = {}
        for c in self.controllers:
            if self.status_of(scenario, c) != "ok":
                continue
            vals = [key(v) for v in self.seed_values(scenario, c, metric)]
            if len(vals) >= 2:
                _, lo, hi = seed_interval(vals)
                spans[c] = (lo, hi)
        if len(spans) < 2:
            return ()
        winners = tuple(c for c, (lo, hi) in spans.items() if all(hi < lo2 for d, (lo2, _) in spans.items() if d != c))
        return winners

    def no_difference(self, scenario, metric):
        """With several seeds, where two or more controllers compete on ``metric`` and their intervals overlap:
        "no difference at N seeds"; else ""."""
        n = self.n_seeds(scenario)
        if n < 2 or better_direction(metric) is None or self.better(scenario, metric):
            return ""
        competing = [c for c in self.controllers if self.status_of(scenario, c) == "ok" and len(self.seed_values(scenario, c, metric)) >= 2]
        return f"no difference at {n} seeds" if len(competing) >= 2 else ""

    def verdict(self, scenario):
        """The verdict on a scenario, from the metrics.

        Returns
        -------
        dict
            ``tracks_best``: the ok run(s) with the lowest
            ``rms_error_position``; ``settles_fastest``: the ok run(s) with
            the lowest ``settling_time_position``;
            ``closest_to_target_impedance``: the ok run(s) with the lowest
            ``impedance_residual_rms_object`` (in contact, the target
            impedance asks for a position error, so the lowest error is not
            always the intended behaviour); ``unstable``: runs that
            diverged or whose loop, linearised at the last sample, is
            unstable (``stable`` metric); ``failed``: runs that failed. Each a list of
            controller names (ties within :data:`TIE_TOLERANCE`: all of
            them; a single ok run wins alone), plus the best values
            under ``<key>_value``.
        """
        runs = self._runs_of(scenario)
        out = {}
        seeded = self.n_seeds(scenario) > 1
        for row, metric in _VERDICTS:
            key = row.replace(" ", "_")
            if seeded:  # several seeds: the intervals decide, over every seed's run
                if metric is None:
                    bad = ("failed",) if row == "failed" else ("diverged",)
                    out[key] = [r.controller for r in runs
                                if any(st in bad or (row == "unstable" and m.get("stable") == "unstable") for _, st, _, m in r.seed_runs)]
                else:
                    out[key] = list(self.better(scenario, metric))
                    means = [self.value(scenario, c, metric) for c in out[key]]
                    out[key + "_value"] = min(means) if means else None
                continue
            if metric is None:
                if row == "unstable":  # diverged, or the loop linearised at the run's end is unstable
                    out[key] = [r.controller for r in runs if r.status == "diverged" or r.metrics.get("stable") == "unstable"]
                else:
                    out[key] = [r.controller for r in runs if r.status == "failed"]
                continue
            vals = {r.controller: _round(float(r.metrics[metric])) for r in runs
                    if r.status == "ok" and _number(r.metrics.get(metric))}
            out[key] = list(_winners(vals, "lower"))
            out[key + "_value"] = min(vals.values()) if vals else None
        return out

    def verdict_text(self, scenario):
        """The verdict as one sentence."""
        v = self.verdict(scenario)

        def names(key):
            return ", ".join(v[key]) or "none"

        parts = []
        for row, metric in _VERDICTS:
            key = row.replace(" ", "_")
            text = f"{row}: {names(key)}"
            if metric is not None and v[key]:
                unit = metric_unit(metric).split(" (", 1)[0]
                text += f" ({metric} = {v[key + '_value']:.4g}" + (f" {unit})" if unit and unit != "-" else ")")
            parts.append(text)
        return "; ".join(parts)

    # -- the overview: headline metrics across every scenario ---------------------
    def overview(self):
        """The overview: per scenario, each controller's status, stability and headline metrics (:data:`HEADLINE`).

        Returns
        -------
        list of dict
            One per scenario, in row order: ``scenario``; ``status`` and
            ``stable`` ({controller: value}); ``metrics``: {metric:
            {``values``: {controller: value}, ``ratios``: {controller:
            value / the first controller's, or None where either is not a
            finite number or the first is 0}, ``winners``: the better
            controllers, as :meth:`better` gives them}}. The values are
            the runs' own metrics: those of the per-scenario tables and of
            a baseline made from this comparison.
        """
        first = self.controllers[0]
        out = []
        for s in self.scenarios:
            runs = {r.controller: r for r in self._runs_of(s)}
            entry = {"scenario": s, "seeds": self.n_seeds(s), "status": {c: self.status_of(s, c) for c in self.controllers},
                     "stable": {c: runs[c].metrics.get("stable") for c in self.controllers}, "metrics": {}}
            for _, m in HEADLINE:
                values = {c: self.value(s, c, m) for c in self.controllers}
                base = values[first]
                ratios = {c: (float(values[c]) / float(base) if _number(values[c]) and _number(base) and base != 0 else None)
                          for c in self.controllers}
                entry["metrics"][m] = {"values": values, "ratios": ratios, "winners": list(self.better(s, m)),
                                       "no_difference": self.no_difference(s, m)}
                if entry["seeds"] > 1:
                    entry["metrics"][m]["intervals"] = {c: self.interval(s, c, m) for c in self.controllers}
            out.append(entry)
        return out

    def overview_verdict(self):
        """Across the library: wins per controller per headline metric, and where a controller failed or was unstable.

        Returns
        -------
        dict
            ``wins``: {metric: {controller: scenarios won (ties count for
            each)}}; ``decided``: {metric: scenarios with a winner};
            ``failed``, ``unstable``: {controller: [scenario, ...]} (unstable:
            diverged, or its loop linearised at the run's end is unstable).
        """
        view = self.overview()
        wins = {m: {c: 0 for c in self.controllers} for _, m in HEADLINE}
        decided = {m: 0 for _, m in HEADLINE}
        for entry in view:
            for _, m in HEADLINE:
                winners = entry["metrics"][m]["winners"]
                decided[m] += bool(winners)
                for c in winners:
                    wins[m][c] += 1
        failed = {c: [e["scenario"] for e in view if e["status"][c].startswith("failed")] for c in self.controllers}
        unstable = {c: [e["scenario"] for e in view if e["status"][c].startswith("diverged") or e["stable"][c] == "unstable"]
                    for c in self.controllers}
        return {"wins": wins, "decided": decided, "failed": failed, "unstable": unstable}

    def overview_text(self):
        """The verdict across the library as one paragraph."""
        v = self.overview_verdict()
        n = len(self.scenarios)
        parts = []
        for label, m in HEADLINE:
            ranked = sorted(self.controllers, key=lambda c: (-v["wins"][m][c], self.controllers.index(c)))
            counts = ", ".join(f"{c} {v['wins'][m][c]}" for c in ranked)
            undecided = n - v["decided"][m]
            parts.append(f"{label} ({m}): wins {counts}" + (f" ({undecided} without a winner)" if undecided else ""))
        text = f"Across {n} scenario{'s' if n != 1 else ''}, the better value of each headline metric: " + "; ".join(parts) + "."
        for key, what in (("failed", "Failed"), ("unstable", "Unstable (diverged, or unstable when linearised at the end)")):
            named = [f"{c} on {', '.join(v[key][c])}" for c in self.controllers if v[key][c]]
            text += f" {what}: " + ("; ".join(named) if named else "none") + "."
        return text

    def declared_targets(self):
        """``{controller: [scenario, ...]}``: where a run's impedance residuals and contact force error are measured
        against the target impedance its controller declares (:attr:`RunRecord.target_impedance`), not the
        scenario's; empty for the built-in laws."""
        out = {}
        for r in self.runs:
            if r.target_impedance == "controller" and r.scenario not in out.setdefault(r.controller, []):
                out[r.controller].append(r.scenario)
        return {c: out[c] for c in self.controllers if out.get(c)}

    def target_note(self):
        """The tables' footnote on what the two target metrics are measured against, or ``""`` where every run is
        measured against its scenario's ``impedance`` (the built-in laws)."""
        declared = self.declared_targets()
        if not declared:
            return ""
        every = len(self.scenarios)
        named = "; ".join(f"`{c}`" + ("" if len(ss) == every else f" (on {', '.join(ss)})") for c, ss in declared.items())
        return ("Impedance residuals (`impedance_residual_rms_*`) and the contact force error (`contact_force_error_rms`) "
                f"are measured against the controller's declared target impedance (Controller.target_impedance) for {named}, "
                "and against the scenario's `impedance` for the other runs (the `target_impedance` rows say which).")

    def _overview_cell(self, entry, metric, c):
        """A controller's overview cell: the value, and after the first controller its ratio to the first's."""
        cell = entry["metrics"][metric]
        text = format_value(cell["values"][c])
        ci = cell.get("intervals", {}).get(c)
        if ci is not None:
            text += f" [{format_value(ci[1])}, {format_value(ci[2])}]"
        ratio = cell["ratios"][c]
        if c != self.controllers[0] and ratio is not None:
            text += f" ({ratio:.3g}x)"
        return text

    def overview_markdown(self):
        """The overview as Markdown: one row per scenario, and the verdict paragraph."""
        first = self.controllers[0]
        header = ["scenario", "status", "stability"]
        for label, m in HEADLINE:
            header += [f"{label}: `{c}`" for c in self.controllers] + [f"{label}: better"]
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for entry in self.overview():
            row = [entry["scenario"], " / ".join(entry["status"][c] for c in self.controllers),
                   " / ".join(str(entry["stable"][c]) if entry["stable"][c] is not None else "-" for c in self.controllers)]
            for _, m in HEADLINE:
                row += [self._overview_cell(entry, m, c) for c in self.controllers]
                row.append(", ".join(f"`{c}`" for c in entry["metrics"][m]["winners"]) or entry["metrics"][m]["no_difference"] or "-")
            lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |")
        units = "; ".join(f"{label}: `{m}` ({metric_unit(m) or '-'})" for label, m in HEADLINE)
        return ("\n".join(lines) + "\n\n" + f"Status and stability list {' / '.join(f'`{c}`' for c in self.controllers)} in turn; "
                f"ratios (in parentheses) are to `{first}`; \"better\" is the per-scenario tables' (ok runs only, ties within "
                f"{TIE_TOLERANCE:.1%}; with several seeds, the mean and its 95 % Student's t interval in brackets, and a "
                f"controller is better only where its interval clears every other's). Metrics: {units}.\n\n"
                + (f"{self.target_note()}\n\n" if self.target_note() else "")
                + f"**Verdict.** {self.overview_text()}\n")

    def rich_overview(self, width=None):
        """The overview for a terminal of ``width`` columns: one wide table where it fits, else a table of status and
        stability and one per headline metric (scenario, each controller's value with its ratio to the first, the better
        marked *); then the verdict paragraph. Names are never wrapped."""
        view = self.overview()
        first = self.controllers[0]
        wide = Table(title=escape(f"overview -- {' vs '.join(self.controllers)} (ratios to {first}; * better)"))
        wide.add_column("scenario", no_wrap=True)
        wide.add_column("status", no_wrap=True)
        for label, m in HEADLINE:
            for c in self.controllers:
                wide.add_column(escape(f"{label}\n{c}"), justify="right", no_wrap=True)
        for entry in view:
            cells = [Text(entry["scenario"]), Text(" / ".join(entry["status"][c] for c in self.controllers))]
            for _, m in HEADLINE:
                for c in self.controllers:
                    won = c in entry["metrics"][m]["winners"]
                    cells.append(Text(self._overview_cell(entry, m, c) + (" *" if won else ""), style="bold green" if won else ""))
            wide.add_row(*cells)
        note = [Text(self.target_note().replace("`", ""))] if self.target_note() else []
        if width is None or _min_width(wide) <= width:
            return [wide, *note, Text(self.overview_text(), style="bold")]
        def fitted(title, caption, rows):
            """``rows`` ((scenario, [(text, style) per controller])) as a table, or as lines where it would not fit."""
            t = Table(title=escape(title), caption=escape(caption) if caption else None)
            t.add_column("scenario", no_wrap=True)
            for c in self.controllers:
                t.add_column(escape(c), justify="right", no_wrap=True)
            for scenario, cells in rows:
                t.add_row(Text(scenario), *(Text(text, style=style) for text, style in cells))
            if _min_width(t) <= width:
                return t
            lines = Text()  # (wrapped at spaces only: no name holds one)
            lines.append(title + "\n", style="bold")
            for scenario, cells in rows:
                lines.append(f"{scenario}:")
                for k, (c, (text, style)) in enumerate(zip(self.controllers, cells)):
                    # (a value, its ratio and its mark stay together: no-break spaces)
                    lines.append(f" {c}:\u00a0" + text.replace(" ", "\u00a0") + (";" if k + 1 < len(cells) else ""), style=style)
                lines.append("\n")
            if caption:
                lines.append(caption)
            return lines

        rows = []
        for entry in view:
            cells = []
            for c in self.controllers:
                st, stable = entry["status"][c], entry["stable"][c]
                cells.append((st + (f", {stable}" if stable not in (None, st) else ""), "" if st == "ok" else "bold red"))
            rows.append((entry["scenario"], cells))
        out = [fitted(f"status and stability -- {' vs '.join(self.controllers)}", "", rows)]
        for label, m in HEADLINE:
            unit = metric_unit(m).split(" (", 1)[0]
            rows = []
            for entry in view:
                cells = []
                for c in self.controllers:
                    won = c in entry["metrics"][m]["winners"]
                    cells.append((self._overview_cell(entry, m, c) + (" *" if won else ""), "bold green" if won else ""))
                rows.append((entry["scenario"], cells))
            out.append(fitted(f"{label}: {m}" + (f" ({unit})" if unit and unit != "-" else ""), f"* better; (ratio to {first})", rows))
        out += [*note, Text(self.overview_text(), style="bold")]
        return out

    def overview_figure(self):
        """The overview as a heat map: for each scenario (rows) and headline metric, each controller's ratio to the first
        (columns), its value written in the cell (blue: lower than the first's, red: higher; grey: no ratio).

        The colour follows :func:`overview_norm`: linear in the log of the ratio within 10 %
        of 1 and logarithmic beyond, to a decade either way, so that a 10 % difference is a clear tint and a 1 %
        one is white. A grey cell has no ratio: the metric does not apply to the scenario or is not a finite number
        for one of the two runs (e.g. the contact force error of a run without contact, a run that failed before
        its first sample), or the first controller's value is 0; a legend says so. A ratio involving a run that
        diverged or failed (it covers the samples before the run stopped) is marked \u2020.

        Returns
        -------
        matplotlib.figure.Figure
        """
        view = self.overview()
        others = self.controllers[1:] or self.controllers[:1]
        cols = [(label, m, c) for label, m in HEADLINE for c in others]
        data = np.full((len(view), len(cols)), np.nan)
        for i, entry in enumerate(view):
            for j, (_, m, c) in enumerate(cols):
                r = entry["metrics"][m]["ratios"][c]
                if r is not None and r > 0:
                    data[i, j] = math.log10(r)
        fig = Figure(figsize=(max(6.0, 0.8 * len(cols) + 3.5), max(3.0, 0.4 * len(view) + 2.5)), layout="constrained")
        FigureCanvasAgg(fig)  # (a canvas of its own, as every figure of micbench's)
        ax = fig.subplots()
        cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad=OVERVIEW_GREY)
        norm = overview_norm()
        im = ax.imshow(np.ma.masked_invalid(data), cmap=cmap, norm=norm, aspect="auto")
        first = self.controllers[0]
        for i, entry in enumerate(view):
            for j, (_, _, c) in enumerate(cols):
                if np.isfinite(data[i, j]):
                    # (a ratio involving a run that stopped early covers the samples before its stop: marked)
                    stopped = entry["status"][c] != "ok" or entry["status"][first] != "ok"
                    ax.text(j, i, f"{10 ** data[i, j]:.2g}" + ("\u2020" if stopped else ""), ha="center", va="center", fontsize=7,
                            color="white" if abs(float(norm(data[i, j])) - 0.5) > 0.38 else "black")
        ax.set_xticks(range(len(cols)), [f"{label}\n{c}" for label, _, c in cols], rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(view)), [e["scenario"] for e in view], fontsize=7)
        bar = fig.colorbar(im, ax=ax, label=f"ratio to {first} (linear within 10 %, logarithmic beyond)")
        ticks = (0.1, 0.2, 0.5, 0.8, 0.91, 1.0, 1.1, 1.25, 2.0, 5.0, 10.0)
        bar.set_ticks([math.log10(r) for r in ticks], labels=[f"{r:g}" for r in ticks])
        ax.set_title(f"{' vs '.join(self.controllers)}: each against {first} (below 1: lower, better; "
                     "\u2020: a run that diverged or failed)", fontsize=9)
        grey = matplotlib.patches.Patch(facecolor=OVERVIEW_GREY, edgecolor="0.5",
                                        label=f"no ratio: the metric does not apply or has no value in one of the two runs, "
                                              f"or {first}'s is 0")
        fig.legend(handles=[grey], loc="outside lower center", fontsize=7, frameon=False)
        return fig

    # -- tables -------------------------------------------------------------
    def _rows(self):
        """``(scenario, metric, unit, {controller: value}, winners)`` for every table row (a ``target_impedance`` row,
        ``scenario`` or ``controller``, after the status where any run is measured against its controller's declared
        target: :meth:`target_note`)."""
        rows = []
        declared = bool(self.declared_targets())
        for s in self.scenarios:
            runs = self._runs_of(s)
            names = self.metric_names(s)
            if "status" in names:
                names.remove("status")
            n = self.n_seeds(s)
            rows.append((s, "status", "", {r.controller: self.status_of(s, r.controller) for r in runs}, ()))
            if any(r.status != "ok" for r in runs):
                rows.append((s, "message", "", {r.controller: r.message for r in runs}, ()))
            if n > 1:
                rows.append((s, "seeds", "", {r.controller: n for r in runs}, ()))
            if declared:  # (only where a controller declares its own: the built-ins' tables are unchanged)
                rows.append((s, "target_impedance", "", {r.controller: r.target_impedance for r in runs}, ()))
            for m in names:
                better = self.better(s, m)
                rows.append((s, m, metric_unit(m), {r.controller: self.value(s, r.controller, m) for r in runs},
                             better or ((self.no_difference(s, m),) if self.no_difference(s, m) else ())))
                if n > 1 and any(self.interval(s, c, m) for c in self.controllers):
                    for side, k in (("low", 1), ("high", 2)):
                        cells = {c: (self.interval(s, c, m) or (None, None, None))[k] for c in self.controllers}
                        rows.append((s, f"{m} (95% CI {side})", metric_unit(m), cells, ()))
            v = self.verdict(s)
            for row, metric in _VERDICTS:
                key = row.replace(" ", "_")
                cells = {c: ("yes" if c in v[key] else "") for c in self.controllers}
                rows.append((s, f"verdict: {row}", "", cells, tuple(v[key]) if metric else ()))
        return rows

    def to_pandas(self):
        """The wide table as a :class:`pandas.DataFrame`.

        Columns ``scenario, metric, unit``, one per controller (raw values:
        float, str or None), and ``better`` (the better controllers,
        ``;``-separated; empty if none).
        """
        records = []
        for s, m, unit, cells, winners in self._rows():
            rec = {"scenario": s, "metric": m, "unit": unit}
            rec.update({c: cells.get(c) for c in self.controllers})
            rec["better"] = ";".join(winners)
            records.append(rec)
        return pd.DataFrame.from_records(records, columns=["scenario", "metric", "unit", *self.controllers, "better"])

    def to_csv(self):
        """The wide table as CSV text (10 significant digits; empty cell: not applicable)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["scenario", "metric", "unit", *self.controllers, "better"])
        for s, m, unit, cells, winners in self._rows():
            w.writerow([s, m, unit, *(_fmt_csv(cells.get(c)) for c in self.controllers), ";".join(winners)])
        return buf.getvalue()

    def to_markdown(self):
        """Markdown: one table per scenario (better value in bold) and its verdict."""
        title = " vs ".join(f"`{c}`" for c in self.controllers)
        out = [f"# {title}", ""]
        files = ", ".join(f"`{f}`" for f in self.scenario_files)
        out.append(f"Scenarios: {files}." + (" Overrides: " + ", ".join(f"`{o}`" for o in self.overrides) + "."
                                               if self.overrides else ""))
        out.append("")
        out += ["## Overview", "", self.overview_markdown(), "## Per scenario", ""]
        out.append("**Bold**: the better value (lower; for signed final errors, closer to zero), among runs whose "
                   f"status is ok; values within {TIE_TOLERANCE:.1%} of the best tie with it, and a row where all tie "
                   "has no bold. Values of a diverged or failed run cover the samples before it stopped."
                   + (f" {self.target_note()}" if self.target_note() else ""))
        out.append("")
        rows = self._rows()
        for s in self.scenarios:
            records = []
            for rs, m, unit, cells, winners in rows:
                if rs != s or m.startswith("verdict: "):
                    continue
                rec = {"metric": f"`{m}`" if m not in ("status", "message", "target_impedance") else m, "unit": unit}
                undecided = [w for w in winners if w.startswith("no difference at ")]  # (several seeds, overlapping intervals)
                if undecided:
                    rec["metric"] += f" ({undecided[0]})"
                for c in self.controllers:
                    v = cells.get(c)
                    text = format_value(v).replace("|", "\\|")
                    rec[c] = f"**{text}**" if c in winners else text
                records.append(rec)
            df = pd.DataFrame.from_records(records, columns=["metric", "unit", *self.controllers])
            df = df.rename(columns={c: f"`{c}`" for c in self.controllers})
            out += [f"## {s}", "", df.to_markdown(index=False, colalign=("left", "left") + ("right",) * len(self.controllers)),
                    "", f"**Verdict** ({s}): {self.verdict_text(s)}.", ""]
        return "\n".join(out)

    def to_json(self):
        """Every metric of every run, status and message, the better controllers and the verdicts, as JSON text."""
        doc = {
            "micbench_version": __version__,
            "controllers": list(self.controllers),
            "scenarios": [{"name": s, "file": f} for s, f in zip(self.scenarios, self.scenario_files)],
            "overrides": list(self.overrides),
            "jobs": self.jobs,
            "wall_time": self.wall_time,
            "runs": [{"scenario": r.scenario, "scenario_file": r.scenario_file, "controller": r.controller,
                      "status": r.status, "message": r.message, "simulated_time": r.simulated_time,
                      "wall_time": r.wall_time, "metrics": r.metrics,
                      **({"traceback": r.traceback} if r.traceback else {}),
                      **({"target_impedance": r.target_impedance} if r.target_impedance != "scenario" else {}),
                      **({"left_running": r.left_running} if r.left_running else {})} for r in self.runs],
            "better": {s: {m: list(self.better(s, m)) for m in self.metric_names(s) if better_direction(m)}
                       for s in self.scenarios},
            "verdict": {s: self.verdict(s) for s in self.scenarios},
            "overview": {"headline": [{"label": label, "metric": m} for label, m in HEADLINE], "scenarios": self.overview(),
                         "verdict": self.overview_verdict(), "text": self.overview_text()},
        }
        return json.dumps(_json_clean(doc), indent=2) + "\n"

    def rich_tables(self, width=None):
        """Per scenario, a :class:`rich.table.Table` (better value bold, marked ``*``) and the verdict line.

        For a terminal of ``width`` columns: metric names are never wrapped;
        where a scenario's table does not fit, its metrics are stacked (the
        metric and its unit on a line, each controller's value below).
        """
        out = []
        rows = self._rows()
        for s in self.scenarios:
            table = Table(title=escape(f"{s} -- {' vs '.join(self.controllers)}"),
                          caption=f"* better (where a direction is better; ok runs only; ties within {TIE_TOLERANCE:.1%})")
            table.add_column("metric", no_wrap=True)
            table.add_column("unit", overflow="fold")
            for c in self.controllers:
                table.add_column(escape(c), justify="right")
            for rs, m, unit, cells, winners in rows:
                if rs != s or m.startswith("verdict: "):
                    continue
                values = []
                for c in self.controllers:
                    v = cells.get(c)
                    text = format_value(v) if m != "message" else (v or "")
                    if c in winners:
                        values.append(Text(f"{text} *", style="bold green"))
                    elif m == "status" and v != "ok":
                        values.append(Text(text, style="bold red"))
                    else:
                        values.append(Text(text))
                undecided = [w for w in winners if w.startswith("no difference at ")]
                table.add_row(Text(m + (f" ({undecided[0]})" if undecided else "")), Text(unit), *values)
            if width is not None and _min_width(table) > width:
                table = self._stacked(s, rows)
            out.append(table)
            out.append(Text(f"verdict ({s}): {self.verdict_text(s)}", style="bold"))
        if self.target_note():
            out.append(Text(self.target_note().replace("`", "")))
        return out

    def _stacked(self, scenario, rows):
        """A scenario's metrics one under the other: the metric (and its unit), then each controller's value."""
        lines = Text()
        lines.append(f"{scenario} -- {' vs '.join(self.controllers)}\n", style="bold")
        for rs, m, unit, cells, winners in rows:
            if rs != scenario or m.startswith("verdict: "):
                continue
            lines.append(m, style="bold")
            lines.append(f" ({unit})" if unit and unit != "-" else "")
            lines.append("".join(f" ({w})" for w in winners if w.startswith("no difference at ")) + "\n")
            for c in self.controllers:
                v = cells.get(c)
                text = format_value(v) if m != "message" else (v or "")
                won = c in winners
                lines.append(f"  {c}: {text}" + (" *" if won else "") + "\n", style="bold green" if won else "")
        lines.append(f"* better (where a direction is better; ok runs only; ties within {TIE_TOLERANCE:.1%})")
        return lines

    # -- figures and files --------------------------------------------------
    def figure(self, scenario):
        """The overlay figure of one scenario: position errors, angle error, contact force; on a moving base also (d) the
        base's pose error and, free-flying, (e) its thruster wrench against the thrusters' limits (dashed).

        The base's panels draw, per controller, the norm of its position error
        and its angle error (from the pose it holds), and the largest force and
        torque over the thrusters' axes (each axis is limited alone, so the
        largest reaches its limit exactly when one saturates). Their axes carry
        the ``gid`` ``base-pose-error`` and ``base-thrusters``, the limit lines
        ``limit``.

        Returns
        -------
        matplotlib.figure.Figure
        """
        runs = self._runs_of(scenario)
        base = any("base_err_x" in r.signals for r in runs)
        flying = any("f_base_x" in r.signals for r in runs)
        rows = 3 + base + flying
        fig = Figure(figsize=(9, 3 * rows), layout="constrained")
        FigureCanvasAgg(fig)  # (a canvas of its own: the process's backend, and a caller's pyplot figures, are left alone)
        axes = fig.subplots(rows, 1, sharex=True)
        panels = [(axes[0], (("err_x", "-", "$e_x$"), ("err_y", "--", "$e_y$")), "(a) object position error (m)"),
                  (axes[1], (("err_theta", "-", r"$e_\theta$"),), "(b) object angle error (rad)"),
                  (axes[2], (("fc_x", "-", "$f_{cx}$"), ("fc_y", "--", "$f_{cy}$")), "(c) contact force (N)")]
        if base:
            axes[3].set_gid("base-pose-error")
            panels.append((axes[3], (("base position error", "-", "$|e_b|$ (m)"), ("base angle error", "--", r"$e_{b\theta}$ (rad)")),
                           "(d) base pose error, from the pose it holds"))
        if flying:
            axes[4].set_gid("base-thrusters")
            panels.append((axes[4], (("thruster force", "-", r"max $|f_b|$ (N)"), ("thruster torque", "--", r"max $|n_b|$ (N m)")),
                           "(e) thruster wrench: the largest over the axes (dashed: the limits)"))
        derived = [_base_series(r.signals) for r in runs]
        for ax, series, title in panels:
            ok_values, all_values = [], []
            for j, r in enumerate(runs):
                s = derived[j]
                note = "" if r.status == "ok" else f" ({_short(r.message or r.status)})"
                for name, style, label in series:
                    if name not in s or not len(s["t"]):
                        ax.plot([], [], style, color=f"C{j}", label=f"{r.controller}: {label}{note}")
                        continue
                    ax.plot(s["t"], s[name], style, color=f"C{j}", lw=1.2, label=f"{r.controller}: {label}{note}")
                    all_values.append(s[name])
                    if r.status == "ok":
                        ok_values.append(s[name])
                    else:
                        ax.plot(s["t"][-1:], s[name][-1:], "x", color=f"C{j}", ms=8)
            if ok_values and len(ok_values) < len(all_values):
                # keep a diverging run from hiding the others: scale to the ok runs when it would
                lo, hi = min(float(np.min(v)) for v in ok_values), max(float(np.max(v)) for v in ok_values)
                lo_all, hi_all = min(float(np.min(v)) for v in all_values), max(float(np.max(v)) for v in all_values)
                if hi > lo and (hi_all - lo_all) > 3 * (hi - lo):
                    pad = 0.1 * (hi - lo)
                    ax.set_ylim(lo - pad, hi + pad)
            if flying and ax is axes[-1]:
                for key, unit, color in (("f_base", "N", "0.2"), ("n_base", "N m", "0.55")):
                    lims = {lim for r in runs for n, lim in r.limits.items() if n.startswith(key) and math.isfinite(lim)}
                    for lim in sorted(lims):
                        ax.axhline(lim, ls="--", lw=1.0, color=color, gid="limit",
                                   label=f"{'force' if key == 'f_base' else 'torque'} limit {lim:g} {unit}")
            ax.set_title(title)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=7)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"{scenario}: {' vs '.join(self.controllers)}")
        return fig

    def paths(self, out_dir="results/compare", *, formats=("png",)):
        """The files :meth:`write` writes (figures first), as a dict of kind -> Path or list of Path.

        ``figures`` (one per scenario and format, scenario by scenario) and
        ``overview`` (one per format) are lists, in the order of ``formats``.
        """
        out = Path(out_dir)
        stem = comparison_stem(self.controllers)
        fmts = figure_formats(formats)
        return {"figures": [out / f"{safe_name(s)}_{stem}.{f}" for s in self.scenarios for f in fmts],
                "overview": [out / f"{stem}_overview.{f}" for f in fmts],
                "csv": out / f"{stem}.csv", "md": out / f"{stem}.md", "json": out / f"{stem}.json"}

    def write(self, out_dir="results/compare", *, plot=True, formats=("png",)):
        """Write the CSV, Markdown and JSON tables and (unless ``plot`` is false) the figures, as one group.

        Each figure is written once per format of ``formats`` (any of
        :data:`~micbench.output.figures.FIGURE_FORMATS`: ``png``, ``pdf``,
        ``svg``), through :func:`~micbench.output.figures.figure_bytes`.

        The files are staged and moved in together under the comparison's
        lock (:func:`micbench.folders.file_group`); the JSON, moved in last,
        lists the others with their SHA-256, and the files of a previous
        comparison of the same controllers that this one does not rewrite
        (figures of other scenarios) are removed.

        Returns
        -------
        list of Path
        """
        stem = comparison_stem(self.controllers)
        with file_group(out_dir, stem, last=f"{stem}.json", kind="comparison") as group:
            names = self.write_files(group, plot=plot, formats=formats)
        return [Path(out_dir) / n for n in names]

    def write_files(self, group, *, plot=True, formats=("png",)):
        """Write this comparison's files into ``group`` (a :func:`micbench.folders.file_group`); their names, figures first.

        Each figure once per format of ``formats`` (as :meth:`write`); a
        figure is drawn once, whatever the number of formats.
        """
        fmts = figure_formats(formats)
        p = self.paths(group.folder, formats=fmts)
        files = {}

        def put(path, data):
            (group / path.name).write_bytes(data)
            files[path.name] = hashlib.sha256(data).hexdigest()

        if plot:
            overview = self.overview_figure()
            for fmt, path in zip(fmts, p["overview"]):
                put(path, figure_bytes(overview, fmt))
            paths = iter(p["figures"])
            for s in self.scenarios:
                fig = self.figure(s)
                for fmt in fmts:
                    put(next(paths), figure_bytes(fig, fmt))
        for kind in ("csv", "md"):
            put(p[kind], (self.to_csv() if kind == "csv" else self.to_markdown()).encode())
        doc = json.loads(self.to_json())
        doc["files"] = dict(files)  # (the JSON is moved in last: a reader checks the group against it)
        put(p["json"], (json.dumps(doc, indent=2) + "\n").encode())
        try:  # the previous comparison of these controllers: its files that this one does not rewrite go
            previous = json.loads(p["json"].read_text(encoding="utf-8")).get("files", {})
            group.remove = [n for n in previous if isinstance(n, str) and n not in files and n == Path(n).name]
        except (OSError, ValueError, AttributeError, RecursionError):
            pass
        return list(files)
