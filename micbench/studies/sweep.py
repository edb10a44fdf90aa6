"""Parameter sweeps at scale: grids and seeded Monte Carlo, resumable, on local processes or a Dask cluster.

A sweep is a list of points, each a list of ``--set`` overrides of one
scenario, run with one controller. Every finished point is written at once,
atomically, to ``OUT/points/<index>.json``; the table (``OUT/sweep.csv`` and
``OUT/sweep.parquet``: one row per finished point, the swept values, status,
message and every scalar metric) is assembled from those files at the end, or
when the sweep is interrupted. ``resume=True`` skips the points whose file is
already there (and checks that it belongs to the same sweep). The rows do not
depend on the executor, the number of workers or the order of completion:
each point's numbers come from its own seeded scenario, and the table is
sorted by point index. Wall-time metrics are left out of the table for that
reason.

A point's file records what it was computed from: the fingerprint (the
scenario's values, the controller, the point's overrides) and the digest of
the files the scenario reads (:meth:`~micbench.scenario.schema.Scenario.input_files`:
its URDF files, by content). ``resume=True`` refuses a folder of another
sweep, and runs again a point whose files have changed since.

Random draws: ``key=uniform(a,b)``, ``normal(mean,std)``,
``loguniform(a,b)`` or ``choice(v1,v2,...)``; ``key[n]=...`` broadcasts each
value to an n-vector, as in :func:`micbench.stability.parse_sweep`. Draws come
from ``numpy.random.default_rng(seed)``, point by point in key order, so the
same seed gives the same points.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from micbench.controllers import get_controller, make_controller
from micbench.errors import ControllerError, ScenarioError, one_line, shown
from micbench.output.files import atomic_write_bytes, atomic_write_text
from micbench.output.folders import claim_folder
from micbench.scenario.loading import ScenarioFile
from micbench.scenario.overrides import grid_points, override_template, parse_sweep_count
from micbench.sim.memory import DEFAULT_MAX_MEMORY, check_memory
from micbench.studies.isolation import WorkerPool, default_time_limit, run_isolated
from micbench.studies.tasks import sweep_point

__all__ = ["parse_random", "sweep_points", "run_sweep", "SweepResult", "EXECUTORS", "DASK_CONNECT_TIMEOUT"]

EXECUTORS = ("local", "dask")

_RANDOM = re.compile(r"^\s*(uniform|normal|loguniform|choice)\s*\((.*)\)\s*$")


def parse_random(text):
    """``"key=dist(args)"`` -> ``(key, draw, template)``; ``draw(rng)`` returns one value.

    Raises
    ------
    ScenarioError
        On a malformed spec or impossible parameters (one line, what is allowed).
    """
    field = one_line(text, 80)
    key, sep, spec = text.partition("=")
    match = _RANDOM.match(spec) if sep else None
    if not match or not key.strip():
        raise ScenarioError("a random key must look like key=uniform(a,b), normal(mean,std), loguniform(a,b) or "
                            "choice(v1,v2,...)", source="--random", field=field)
    dist, raw = match.group(1), [a.strip() for a in match.group(2).split(",") if a.strip()]
    try:
        args = [float(a) for a in raw]
    except ValueError:
        raise ScenarioError(f"{dist}'s arguments must be numbers, got {shown(match.group(2))}", source="--random", field=field) from None
    if not all(math.isfinite(a) for a in args):
        raise ScenarioError(f"{dist}'s arguments must be finite numbers", source="--random", field=field)
    if dist in ("uniform", "loguniform", "normal") and len(args) != 2:
        raise ScenarioError(f"{dist} takes two numbers, got {len(args)}", source="--random", field=field)
    if dist == "choice" and not args:
        raise ScenarioError("choice takes at least one value", source="--random", field=field)
    if dist == "uniform" and not args[0] < args[1]:
        raise ScenarioError("uniform(a,b) needs a < b", source="--random", field=field)
    if dist == "loguniform" and not 0 < args[0] < args[1]:
        raise ScenarioError("loguniform(a,b) needs 0 < a < b", source="--random", field=field)
    if dist == "normal" and not args[1] > 0:
        raise ScenarioError("normal(mean,std) needs std > 0", source="--random", field=field)

    def draw(rng):
        if dist == "uniform":
            return float(rng.uniform(args[0], args[1]))
        if dist == "loguniform":
            return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
        if dist == "normal":
            return float(rng.normal(args[0], args[1]))
        return float(args[int(rng.integers(len(args)))])

    key, template = override_template(key.strip(), source="--random")
    return key, draw, template


#: the default bounds of one sweep: its points, and the memory its table may take (estimated before any run)
MAX_POINTS = 100_000
MAX_TABLE_BYTES = 2 * 1024**3
#: the estimated memory of one row of the table (the point's values and about 150 metrics, as Python objects
#: and as a DataFrame row), for the bound above
ROW_BYTES = 16 * 1024
#: the largest seed numpy takes in one piece
MAX_SEED = 2**63 - 1


def count_points(grid=(), random=(), *, samples=0):
    """How many points a sweep has, from its specs alone (nothing is drawn or made)."""
    n = math.prod(parse_sweep_count(g, source="--grid")[3] for g in grid) if grid else 1
    return n * (samples if random else 1)


def sweep_points(grid=(), random=(), *, samples=0, seed=0, max_points=MAX_POINTS, max_table_bytes=MAX_TABLE_BYTES):
    """Every point of a sweep, in order.

    Parameters
    ----------
    grid : sequence of str
        ``key=start:stop:count`` specs; their product.
    random : sequence of str
        ``key=dist(...)`` specs, drawn ``samples`` times for every grid point.
    samples, seed : int
    max_points, max_table_bytes : int
        Bounds checked from the specs before any point is made: the number
        of points, and the estimated memory of the table (``ROW_BYTES`` a row).

    Returns
    -------
    list of (dict, list)
        Per point: ``{key: value}`` and its ``--set`` overrides.

    Raises
    ------
    ScenarioError
        A malformed spec, a seed or sample count out of range, or a sweep
        beyond a bound (the message gives the count and the bound).
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ScenarioError(f"must be a whole number 0 to 2**63 - 1, got {seed!r}", source="--seed")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise ScenarioError(f"must be a whole number >= 0, got {samples!r}", source="--samples")
    grid_keys = [parse_sweep_count(g, source="--grid")[0] for g in grid]
    draws = [parse_random(r) for r in random]
    if draws and samples < 1:
        raise ScenarioError("random keys need --samples N (N >= 1)", source="--samples")
    if samples and not draws:
        raise ScenarioError("--samples draws the --random keys; give at least one", source="--samples")
    if not grid_keys and not draws:
        raise ScenarioError("give at least one --grid or --random key", source="micbench sweep")
    keys = [k.split("[")[0] for k in grid_keys] + [d[0] for d in draws]
    if len(set(keys)) != len(keys):
        raise ScenarioError("a key is swept twice", source="micbench sweep", field=", ".join(keys))
    total = count_points(grid, random, samples=samples)
    if total > max_points:
        raise ScenarioError(f"the sweep has {total:,} points, more than the bound of {max_points:,} (--max-points)",
                            source="micbench sweep")
    if total * ROW_BYTES > max_table_bytes:
        raise ScenarioError(f"the sweep's table of {total:,} rows would take about {total * ROW_BYTES / 1024**3:.3g} GiB, more "
                            f"than the bound of {max_table_bytes / 1024**3:.3g} GiB (--max-memory)", source="micbench sweep")
    rng = np.random.default_rng(seed)
    points = []
    for grid_values, grid_sets in grid_points(grid, max_points=max_points, source="--grid"):
        for _ in range(samples if draws else 1):
            values, sets = dict(grid_values), list(grid_sets)
            for key, draw, template in draws:
                value = draw(rng)
                values[key] = value
                sets.append(template(value))
            points.append((values, sets))
    return points


def _fingerprint(scenario_hash, controller, overrides):
    """Which sweep a point belongs to: the scenario's values, the controller and the point's overrides.

    A finished point with another fingerprint is another sweep's (refused on
    ``--resume``); one with this fingerprint but other :func:`_inputs_digest`
    was computed from files that have changed since (recomputed).
    """
    text = json.dumps([scenario_hash, controller, list(overrides)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _inputs_digest(input_files):
    """The contents of the files a point's scenario reads (:meth:`Scenario.input_files`), or None when it reads none.

    The digests only, sorted: the same files give the same digest wherever
    the scenario is loaded from (its paths as written are in the fingerprint).
    """
    if not input_files:
        return None
    return hashlib.sha256(json.dumps(sorted(input_files.values())).encode()).hexdigest()[:16]


@dataclass
class SweepResult:
    """The finished points of a sweep (sorted by index) and where they are."""

    rows: list
    planned: int
    folder: Path
    interrupted: bool = False
    #: finished points found on ``--resume`` that were run again, because a file their scenario reads (a URDF) had
    #: changed since they were computed
    recomputed: int = 0

    def to_pandas(self):
        return pd.DataFrame(self.rows)


def _write_table(folder, rows):
    df = pd.DataFrame(rows)
    atomic_write_text(folder / "sweep.csv", df.to_csv(index=False, float_format="%.10g", lineterminator="\n"))
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(folder / "sweep.parquet", buf.getvalue())


def run_sweep(scenario_path, controller, points, out, *, overrides=(), resume=False, executor="local", jobs=1,
              scheduler=None, progress=None, checking=None, isolate=False, time_limit="default", max_memory=DEFAULT_MAX_MEMORY):
    """Run ``points`` (from :func:`sweep_points`) and write the table.

    Parameters
    ----------
    scenario_path : str
    controller : str
        A registered name or ``module:Class`` (workers import it).
    points : list of (dict, list)
    out : path
        The sweep's folder.
    overrides : sequence of str
        ``--set`` overrides under every point.
    resume : bool
        Skip points already finished in ``out`` (same sweep only).
    executor : {"local", "dask"}
    jobs : int
        Local worker processes (1: in this process, unless ``isolate``).
    scheduler : str
        The Dask scheduler's address (``executor="dask"``).
    progress : callable, optional
        ``progress(done, total)`` after each point.
    checking : callable, optional
        ``checking(done, total)`` while every point's scenario and controller
        configuration is checked, before the first run.
    isolate : bool
        Run the points in worker processes even with one job (the command
        line does), so that a plug-in that ends its process or hangs fails
        its point alone.
    time_limit : float, None or "default"
        The wall-time limit of a point in a worker process (seconds; a point
        past it is ended and fails). ``"default"``: 120 s + 20 s per
        simulated second (:func:`~micbench.studies.isolation.default_time_limit`).
    max_memory : int or None
        Each point's memory budget (bytes; :func:`micbench.sim.memory.check_memory`),
        checked on the point with the most samples before any run.

    Returns
    -------
    SweepResult
        ``interrupted`` is never True here: Ctrl-C writes the table of the
        finished points and re-raises ``KeyboardInterrupt``.
    """
    with claim_folder(out, what=str(out), kind="sweep"):  # locked and checked writable before the first point is even checked
        return _run_sweep(scenario_path, controller, points, Path(out), overrides=overrides, resume=resume, executor=executor,
                          jobs=jobs, scheduler=scheduler, progress=progress, checking=checking, isolate=isolate,
                          time_limit=time_limit, max_memory=max_memory)


def _plan(scenario_path, controller, points, overrides, max_memory, checking):
    """Every point's ``(index, values, overrides, fingerprint, inputs digest)`` and simulated duration, each point's
    scenario and controller configuration checked (ScenarioError, RegistrationError) before the first run."""
    source = ScenarioFile(scenario_path)
    base = source.load(overrides)  # ScenarioError on bad input, before any run
    get_controller(controller)  # RegistrationError on an unknown controller or a non-controller
    plan = []
    durations = {}  # (each point's simulated duration: its default wall-time limit)
    inputs_of = {}  # the files' digest by the paths they are read at (every point reads the same files, as a rule)
    longest = None
    for i, (values, sets) in enumerate(points):
        full = list(overrides) + list(sets)
        scn = source.load(full)  # every point's input checked before the first run ...
        durations[i] = scn.simulation.duration
        try:  # ... and its controller's configuration (gains, impedance, grasps) as the controller reads it
            make_controller(controller, scn, source=str(scenario_path))
        except ControllerError:
            pass  # (a controller that cannot act on this plant: a result of the run, its row says "failed")
        except ScenarioError as exc:
            raise ScenarioError(exc.reason, source=f"{exc.source}, point {i} ({one_line(', '.join(sets), 120)})", field=exc.field) from None
        urdfs = tuple(str(scn.urdf_path(a)) for a in scn.arms if a.urdf is not None or getattr(a, "robot", None) is not None)
        if urdfs not in inputs_of:
            inputs_of[urdfs] = _inputs_digest(scn.input_files())
        plan.append((i, values, full, _fingerprint(base.content_hash(), controller, full), inputs_of[urdfs]))
        if longest is None or scn.simulation.samples > longest[0].simulation.samples:
            longest = (scn, i, sets)
        if checking is not None and (i % 100 == 99 or i == len(points) - 1):
            checking(i + 1, len(points))
    if longest is not None:  # (the point with the most samples: if it fits, every point's time series does)
        scn, i, sets = longest
        try:
            check_memory(scn, max_memory, source=str(scenario_path))
        except ScenarioError as exc:
            raise type(exc)(exc.reason, source=f"{exc.source}, point {i} ({one_line(', '.join(sets), 120)})", field=exc.field) from None
    return plan, durations


def _run_sweep(scenario_path, controller, points, folder, *, overrides, resume, executor, jobs, scheduler, progress, checking,
               isolate=False, time_limit="default", max_memory=DEFAULT_MAX_MEMORY):
    if executor not in EXECUTORS:
        raise ScenarioError(f"must be one of {', '.join(EXECUTORS)}, got {executor!r}", source="--executor")
    if executor == "dask" and not scheduler:
        raise ScenarioError("the dask executor needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)", source="--scheduler")
    point_dir = folder / "points"
    inputs = (scenario_path, controller, points, overrides, max_memory)
    if isolate:  # (checking builds the controller for every point: a plug-in's own code runs in a child, as its runs do)
        (plan, durations), _ = run_isolated(lambda report: _plan(*inputs, report if checking is not None else None),
                                            progress=checking, what="checking the sweep's points")
    else:
        plan, durations = _plan(*inputs, checking)

    finished = {}
    existing = sorted(point_dir.glob("*.json")) if point_dir.exists() else []
    if existing and not resume:
        raise ScenarioError(f"holds {len(existing)} finished points of a sweep; add --resume to continue it or give "
                            "another --out", source=str(folder))
    stale = 0
    for path in existing:
        rec = _read_point(path)
        i = rec["point"]
        if i >= len(plan) or rec.get("fingerprint") != plan[i][3]:
            raise ScenarioError(f"{path.name} belongs to a different sweep (other keys, values, scenario or controller); "
                                "give another --out", source=str(folder))
        if rec.get("inputs") != plan[i][4]:  # the same point, computed before a file it reads (a URDF) was changed: run again
            stale += 1
            continue
        finished[i] = rec["row"]

    todo = [p for p in plan if p[0] not in finished]
    total = len(plan)

    def finish(i, row):
        if "metrics" in row:  # a worker-level failure record (e.g. the process died)
            row = {"status": row["status"], "message": row["message"]}
        values = plan[i][1]
        full_row = {"point": i, **values, **{k: v for k, v in row.items() if k != "point"}}
        atomic_write_text(point_dir / f"{i:06d}.json",
                          json.dumps({"point": i, "fingerprint": plan[i][3], "inputs": plan[i][4], "overrides": plan[i][2],
                                      "row": full_row}, default=_json_default) + "\n")
        finished[i] = full_row
        if progress is not None:
            progress(len(finished), total)

    if progress is not None:
        progress(len(finished), total)
    tasks = {i: (i, str(scenario_path), full, controller, max_memory) for i, _, full, *_ in todo}
    try:
        if executor == "dask":
            _run_dask(tasks, finish, scheduler)
        elif jobs <= 1 and not isolate:
            for i, task in tasks.items():
                finish(i, sweep_point(task))
        else:
            limit = (lambda i: default_time_limit(durations[i])) if time_limit == "default" else (lambda i: time_limit)
            WorkerPool(sweep_point, jobs, time_limit=limit).run(list(tasks), tasks.__getitem__, finish)
    except KeyboardInterrupt:
        _write_table(folder, [finished[i] for i in sorted(finished)])
        raise
    rows = [finished[i] for i in sorted(finished)]
    _write_table(folder, rows)
    return SweepResult(rows, total, folder, recomputed=stale)


def _read_point(path):
    """A finished point's record, or a :class:`ScenarioError` naming the file (corrupt, foreign or not JSON)."""
    try:
        rec = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ScenarioError(f"is not a finished point of a micbench sweep ({type(exc).__name__}: {one_line(exc, 80)}); "
                            "remove it or give another --out", source=str(path)) from None
    if not (isinstance(rec, dict) and isinstance(rec.get("point"), int) and not isinstance(rec.get("point"), bool)
            and rec["point"] >= 0 and isinstance(rec.get("row"), dict) and isinstance(rec.get("fingerprint"), str)):
        raise ScenarioError("is not a finished point of a micbench sweep (no point, fingerprint and row); remove it or "
                            "give another --out", source=str(path))
    return rec


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


#: seconds a sweep waits for the Dask scheduler (``--scheduler``) to answer before it gives up with one line (exit 2);
#: the --scheduler help of ``micbench sweep`` states it
DASK_CONNECT_TIMEOUT = 10.0


def _reach_scheduler(address, timeout=None):
    """Connect to the scheduler and close again, within ``timeout`` seconds; a one-line :class:`ScenarioError` if not.

    Done on a connection of its own, in a thread with its own event loop
    (a caller's loop, as in a notebook, is left alone), before any
    ``Client`` exists: a ``Client`` that fails to start retries for up to a
    minute by default, ends in a traceback and complains again when it is
    collected. Anything the attempt raises (a refused or unroutable address,
    a malformed one, an unknown scheme, a peer that is not a scheduler) is
    the address's fault.
    """
    import asyncio  # noqa: PLC0415 (only with the dask executor)
    from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415

    from distributed.comm import connect  # noqa: PLC0415 (optional: pip install micbench[dask])

    timeout = DASK_CONNECT_TIMEOUT if timeout is None else timeout

    async def probe():
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout + 1.0)
        await comm.close()

    with ThreadPoolExecutor(1, thread_name_prefix="micbench-dask-probe") as pool:
        try:
            pool.submit(asyncio.run, probe()).result()
        except (Exception, asyncio.TimeoutError) as exc:  # noqa: BLE001 -- whatever the attempt raised, the address failed
            reason = (one_line(exc, 160) if str(exc).strip() else f"no answer in {timeout:g} s" if isinstance(exc, TimeoutError)
                      else type(exc).__name__)
            raise ScenarioError(f"cannot reach a Dask scheduler at {shown(address, 80)} ({reason}); it is given {timeout:g} s "
                                "to answer: check the address and that the scheduler is running", source="--scheduler") from None


def _run_dask(tasks, finish, scheduler):
    """The same points on a Dask cluster (``pip install 'micbench[dask]'``).

    Raises
    ------
    ScenarioError
        ``--scheduler``: no scheduler answered at the address within
        ``DASK_CONNECT_TIMEOUT`` seconds (one line, exit 2).
    """
    try:
        from distributed import Client, as_completed  # noqa: PLC0415 (optional: pip install micbench[dask])
    except ImportError:
        raise ScenarioError("the dask executor needs the optional extra: pip install 'micbench[dask]'",
                            source="--executor") from None
    _reach_scheduler(scheduler)
    try:
        client = Client(scheduler, set_as_default=False, timeout=DASK_CONNECT_TIMEOUT)
    except Exception as exc:  # noqa: BLE001 -- it answered the probe but would not take a client (a version mismatch)
        raise ScenarioError(f"the Dask scheduler at {shown(scheduler, 80)} answered but refused a client ({one_line(exc, 160)})",
                            source="--scheduler") from None
    try:
        futures = {client.submit(sweep_point, task, pure=False): i for i, task in tasks.items()}
        try:
            for fut in as_completed(futures, loop=client.loop):
                finish(futures[fut], fut.result())
        except BaseException:
            client.cancel(list(futures))
            raise
    finally:
        client.close()
