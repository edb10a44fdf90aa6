"""Writing results: every file atomically (temporary file, then rename).

An interrupted run leaves the previous files or the new ones, never a
half-written table. Numbers are written with 10 significant digits, so the
same scenario and seed give byte-identical tables.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

from . import __version__

__all__ = ["atomic_write_text", "atomic_write_bytes", "write_run", "format_value", "format_rows", "default_out_dir"]


def atomic_write_bytes(path, data: bytes):
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates the file 0600; give it the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path, text: str):
    atomic_write_bytes(path, text.encode())


def format_value(v):
    """A metric value for tables: 4 significant digits, '-' for none."""
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.4g}"
    return str(v)


def _json_clean(v):
    if isinstance(v, float):
        # 12 significant digits: far below any physical meaning, and free of
        # binary noise such as 2.0890000000000004
        return float(f"{v:.12g}") if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _json_clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_json_clean(x) for x in v]
    return v


def format_rows(columns, precision=10):
    """The CSV rows (bytes) of equal-length float columns, each value as ``"%.10g"`` formats it.

    The compiled engine's formatter where it is built (about five times
    faster), else numpy's ``savetxt``; the two give the same bytes
    (``tests/test_engine.py``).
    """
    import numpy as np

    table = np.column_stack(columns) if len(columns) else np.zeros((0, 0))
    from . import fastloop

    engine = fastloop._engine()  # (the formatter mirrors no Python code: a stale build may format too)
    if engine is not None:
        return engine.format_rows(table, precision)
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=f"%.{precision}g", delimiter=",")
    return buf.getvalue().encode()


def default_out_dir(scenario_name, controller):
    """``results/<scenario>/<controller>/`` (a ``module:Class`` name is made path-safe)."""
    safe = controller.replace(":", "_").replace("/", "_")
    return Path("results") / scenario_name / safe


def write_run(result, out_dir, *, metrics=None, plot=True, scenario_path=None):
    """Write a run's files into ``out_dir``.

    Files: ``metrics.json``, ``metrics.csv``, ``timeseries.csv``,
    ``figure.png`` (unless ``plot`` is false) and ``manifest.json`` (last).

    Returns
    -------
    list of Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = metrics if metrics is not None else result.metrics()
    written = []

    atomic_write_text(out / "metrics.json", json.dumps(_json_clean(metrics), indent=2) + "\n")
    written.append(out / "metrics.json")

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["metric", "value"])
    for k, v in metrics.items():
        if isinstance(v, list):
            v = ";".join(f"{a:.3f}-{b:.3f}" for a, b in v)
        elif isinstance(v, float):
            v = f"{v:.10g}"
        w.writerow([k, "" if v is None else v])
    atomic_write_text(out / "metrics.csv", buf.getvalue())
    written.append(out / "metrics.csv")

    columns = list(result.signals)
    atomic_write_bytes(out / "timeseries.csv", (",".join(columns) + "\n").encode() + format_rows(
        [result.signals[c] for c in columns]))
    written.append(out / "timeseries.csv")

    if plot:
        fig = result.plot()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
        atomic_write_bytes(out / "figure.png", buf.getvalue())
        written.append(out / "figure.png")

    import platform

    import numpy
    import pinocchio

    manifest = {
        "micbench_version": __version__,
        "scenario": result.scenario.name,
        "scenario_file": str(scenario_path) if scenario_path else None,
        "scenario_sha256": result.scenario.content_hash(),
        "seed": result.scenario.seed,
        "controller": result.controller,
        "status": result.status,
        "message": result.message,
        "simulated_time": result.simulated_time,
        "wall_time": result.wall_time,
        "real_time_factor": result.real_time_factor,
        # which loop ran it (micbench.fastloop), and why not the compiled one when it did not
        "engine": result.extras.get("engine", "python"),
        "engine_note": result.extras.get("engine_note", ""),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pinocchio": pinocchio.__version__,
        "files": [p.name for p in written],
    }
    atomic_write_text(out / "manifest.json", json.dumps(_json_clean(manifest), indent=2) + "\n")
    written.append(out / "manifest.json")
    return written
