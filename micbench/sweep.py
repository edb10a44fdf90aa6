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

Random draws: ``key=uniform(a,b)``, ``normal(mean,std)``,
``loguniform(a,b)`` or ``choice(v1,v2,...)``; ``key[n]=...`` broadcasts each
value to an n-vector, as in :func:`micbench.stability.parse_sweep`. Draws come
from ``numpy.random.default_rng(seed)``, point by point in key order, so the
same seed gives the same points.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["parse_random", "sweep_points", "run_sweep", "SweepResult", "EXECUTORS"]

EXECUTORS = ("local", "dask")

_RANDOM = re.compile(r"^\s*(uniform|normal|loguniform|choice)\s*\((.*)\)\s*$")


def parse_random(text):
    """``"key=dist(args)"`` -> ``(key, draw, template)``; ``draw(rng)`` returns one value.

    Raises
    ------
    ScenarioError
        On a malformed spec or impossible parameters (one line, what is allowed).
    """
    from .errors import ScenarioError

    key, sep, spec = text.partition("=")
    match = _RANDOM.match(spec) if sep else None
    if not match or not key.strip():
        raise ScenarioError("a random key must look like key=uniform(a,b), normal(mean,std), loguniform(a,b) or "
                            "choice(v1,v2,...)", source="--random", field=text)
    dist, raw = match.group(1), [a.strip() for a in match.group(2).split(",") if a.strip()]
    try:
        args = [float(a) for a in raw]
    except ValueError:
        raise ScenarioError(f"{dist}'s arguments must be numbers, got {match.group(2)!r}", source="--random", field=text) from None
    if dist in ("uniform", "loguniform", "normal") and len(args) != 2:
        raise ScenarioError(f"{dist} takes two numbers, got {len(args)}", source="--random", field=text)
    if dist == "choice" and not args:
        raise ScenarioError("choice takes at least one value", source="--random", field=text)
    if dist == "uniform" and not args[0] < args[1]:
        raise ScenarioError("uniform(a,b) needs a < b", source="--random", field=text)
    if dist == "loguniform" and not 0 < args[0] < args[1]:
        raise ScenarioError("loguniform(a,b) needs 0 < a < b", source="--random", field=text)
    if dist == "normal" and not args[1] > 0:
        raise ScenarioError("normal(mean,std) needs std > 0", source="--random", field=text)

    def draw(rng):
        if dist == "uniform":
            return float(rng.uniform(args[0], args[1]))
        if dist == "loguniform":
            return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
        if dist == "normal":
            return float(rng.normal(args[0], args[1]))
        return float(args[int(rng.integers(len(args)))])

    from .stability import override_template

    key, template = override_template(key.strip())
    return key, draw, template


def sweep_points(grid=(), random=(), *, samples=0, seed=0):
    """Every point of a sweep, in order.

    Parameters
    ----------
    grid : sequence of str
        ``key=start:stop:count`` specs; their product.
    random : sequence of str
        ``key=dist(...)`` specs, drawn ``samples`` times for every grid point.
    samples, seed : int

    Returns
    -------
    list of (dict, list)
        Per point: ``{key: value}`` and its ``--set`` overrides.
    """
    from .errors import ScenarioError
    from .stability import grid_points, parse_sweep

    grid_keys = [parse_sweep(g)[0] for g in grid]
    draws = [parse_random(r) for r in random]
    if draws and samples < 1:
        raise ScenarioError("random keys need --samples N (N >= 1)", source="--samples")
    if not grid_keys and not draws:
        raise ScenarioError("give at least one --grid or --random key", source="micbench sweep")
    keys = grid_keys + [d[0] for d in draws]
    if len(set(keys)) != len(keys):
        raise ScenarioError("a key is swept twice", source="micbench sweep", field=", ".join(keys))
    rng = np.random.default_rng(seed)
    points = []
    for grid_values, grid_sets in grid_points(grid):
        for _ in range(samples if draws else 1):
            values, sets = dict(grid_values), list(grid_sets)
            for key, draw, template in draws:
                value = draw(rng)
                values[key] = value
                sets.append(template(value))
            points.append((values, sets))
    return points


def _fingerprint(scenario_hash, controller, overrides):
    text = json.dumps([scenario_hash, controller, list(overrides)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _run_point(task):
    """One point: ``(index, scenario_path, overrides, controller)`` -> its row (never raises an ``Exception``)."""
    index, path, overrides, controller = task
    row = {"point": index}
    try:
        from .metrics import TIMING_METRICS
        from .scenario import load_scenario
        from .sim import simulate

        res = simulate(load_scenario(path, overrides), controller, source=str(path))
        metrics = res.metrics()
    except Exception as exc:  # noqa: BLE001 -- one bad point must not end the sweep
        text = str(exc).strip().splitlines()
        return row | {"status": "failed", "message": f"{type(exc).__name__}: {text[0] if text else ''}"}
    row.update(status=res.status, message=res.message)
    for key, value in metrics.items():
        if key in TIMING_METRICS or key == "status" or isinstance(value, (list, dict)):
            continue
        row[key] = value
    return row


@dataclass
class SweepResult:
    """The finished points of a sweep (sorted by index) and where they are."""

    rows: list
    planned: int
    folder: Path
    interrupted: bool = False

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.rows)


def _write_table(folder, rows):
    import io

    import pandas as pd

    from .report import atomic_write_bytes, atomic_write_text

    df = pd.DataFrame(rows)
    atomic_write_text(folder / "sweep.csv", df.to_csv(index=False, float_format="%.10g", lineterminator="\n"))
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    atomic_write_bytes(folder / "sweep.parquet", buf.getvalue())


def run_sweep(scenario_path, controller, points, out, *, overrides=(), resume=False, executor="local", jobs=1,
              scheduler=None, progress=None):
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
        Local worker processes (1: in this process).
    scheduler : str
        The Dask scheduler's address (``executor="dask"``).
    progress : callable, optional
        ``progress(done, total)`` after each point.

    Returns
    -------
    SweepResult
        ``interrupted`` is never True here: Ctrl-C writes the table of the
        finished points and re-raises ``KeyboardInterrupt``.
    """
    from .controllers import get_controller
    from .errors import ScenarioError
    from .report import atomic_write_text
    from .scenario import load_scenario

    if executor not in EXECUTORS:
        raise ScenarioError(f"must be one of {', '.join(EXECUTORS)}, got {executor!r}", source="--executor")
    if executor == "dask" and not scheduler:
        raise ScenarioError("the dask executor needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)", source="--scheduler")
    base = load_scenario(scenario_path, overrides)  # ScenarioError on bad input, before any run
    get_controller(controller)  # RegistrationError on an unknown controller
    folder = Path(out)
    point_dir = folder / "points"
    plan = []
    for i, (values, sets) in enumerate(points):
        full = list(overrides) + list(sets)
        load_scenario(scenario_path, full)  # every point's input checked before the first run
        plan.append((i, values, full, _fingerprint(base.content_hash(), controller, full)))

    finished = {}
    existing = sorted(point_dir.glob("*.json")) if point_dir.exists() else []
    if existing and not resume:
        raise ScenarioError(f"holds {len(existing)} finished points of a sweep; add --resume to continue it or give "
                            "another --out", source=str(folder))
    for path in existing:
        rec = json.loads(path.read_text())
        i = rec.get("point")
        if not isinstance(i, int) or i >= len(plan) or rec.get("fingerprint") != plan[i][3]:
            raise ScenarioError(f"{path.name} belongs to a different sweep (other keys, values, scenario or controller); "
                                "give another --out", source=str(folder))
        finished[i] = rec["row"]

    todo = [p for p in plan if p[0] not in finished]
    total = len(plan)

    def finish(i, row):
        if "metrics" in row:  # a worker-level failure record (e.g. the process died)
            row = {"status": row["status"], "message": row["message"]}
        values = plan[i][1]
        full_row = {"point": i, **values, **{k: v for k, v in row.items() if k != "point"}}
        atomic_write_text(point_dir / f"{i:06d}.json",
                          json.dumps({"point": i, "fingerprint": plan[i][3], "overrides": plan[i][2], "row": full_row},
                                     default=_json_default) + "\n")
        finished[i] = full_row
        if progress is not None:
            progress(len(finished), total)

    if progress is not None:
        progress(len(finished), total)
    tasks = {i: (i, str(scenario_path), full, controller) for i, _, full, _ in todo}
    try:
        if executor == "dask":
            _run_dask(tasks, finish, scheduler)
        elif jobs <= 1:
            for i, task in tasks.items():
                finish(i, _run_point(task))
        else:
            from .compare import _run_pool

            _run_pool(list(tasks), tasks.__getitem__, finish, jobs, target=_run_point)
    except KeyboardInterrupt:
        _write_table(folder, [finished[i] for i in sorted(finished)])
        raise
    rows = [finished[i] for i in sorted(finished)]
    _write_table(folder, rows)
    return SweepResult(rows, total, folder)


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _run_dask(tasks, finish, scheduler):
    """The same points on a Dask cluster (``pip install 'micbench[dask]'``)."""
    from .errors import ScenarioError

    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ScenarioError("the dask executor needs the optional extra: pip install 'micbench[dask]'",
                            source="--executor") from None
    client = Client(scheduler, set_as_default=False)
    try:
        futures = {client.submit(_run_point, task, pure=False): i for i, task in tasks.items()}
        try:
            for fut in as_completed(futures, loop=client.loop):
                finish(futures[fut], fut.result())
        except BaseException:
            client.cancel(list(futures))
            raise
    finally:
        client.close()
