"""Writing results: a run folder as one whole (:mod:`micbench.folders`), every other file atomically.

An interrupted run leaves the previous files or the new ones, never a
half-written table nor a folder mixing two runs. Numbers are written with 10 significant digits, so the
same scenario and seed give byte-identical tables.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import platform
import re
import tempfile
from pathlib import Path

import numpy
import numpy as np
import pinocchio

from micbench import __version__
from micbench.analysis.metrics import compute_metrics
from micbench.engine import compiled as fastloop
from micbench.errors import OutputError
from micbench.output.folders import run_folder

__all__ = ["atomic_write_text", "atomic_write_bytes", "write_run", "write_run_files", "format_value", "format_rows", "default_out_dir",
           "safe_component", "input_files_of"]


def atomic_write_bytes(path, data: bytes):
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(21, "Is a directory")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write it ({exc.strerror or exc})") from None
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
    table = np.column_stack(columns) if len(columns) else np.zeros((0, 0))

    engine = fastloop._engine()  # (the formatter mirrors no Python code: a stale build may format too)
    if engine is not None:
        return engine.format_rows(table, precision)
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=f"%.{precision}g", delimiter=",")
    return buf.getvalue().encode()


def default_out_dir(scenario_name, controller):
    """``results/<scenario>/<controller>/``, each part one safe path component (a ``module:Class`` name is made one)."""
    return Path("results") / safe_component(scenario_name) / safe_component(controller)


def safe_component(name):
    """``name`` as one safe path component: everything but letters, digits, ``.``, ``_`` and ``-`` becomes ``_``,
    and a leading ``.`` or ``-`` too (no hidden file, no option-like name, never ``.`` or ``..``)."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name))
    if out.startswith((".", "-")):
        out = "_" + out[1:]
    return out or "_"


def write_run(result, out_dir, *, metrics=None, plot=True, scenario_path=None):
    """Write a run's files into ``out_dir``, as one whole (:func:`micbench.folders.run_folder`).

    Files: ``metrics.json``, ``metrics.csv``, ``timeseries.csv``,
    ``figure.png`` (unless ``plot`` is false) and ``manifest.json``, which
    lists the others with their SHA-256. ``out_dir`` is new, empty, or holds
    a previous run, which this one replaces whole.

    Returns
    -------
    list of Path
    """
    with run_folder(out_dir) as stage:
        names = write_run_files(result, stage, metrics=metrics, plot=plot, scenario_path=scenario_path)
    return [Path(out_dir) / n for n in names]


def input_files_of(scenario, scenario_path=None):
    """``{path: SHA-256}`` of the scenario file (where given and readable) and of every model file the scenario reads."""
    files = {}
    if scenario_path is not None:
        try:
            files[str(scenario_path)] = hashlib.sha256(Path(scenario_path).read_bytes()).hexdigest()
        except OSError:
            pass
    return {**files, **scenario.input_files()}


def write_run_files(result, folder, *, metrics=None, plot=True, scenario_path=None):
    """Write a run's files into ``folder`` (a staging folder of :func:`micbench.folders.run_folder`); their names.

    ``manifest.json`` is written last and names the SHA-256 of every other file.
    """
    folder = Path(folder)
    metrics = metrics if metrics is not None else compute_metrics(result)
    files = {}

    def put(name, data):
        with open(folder / name, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        files[name] = hashlib.sha256(data).hexdigest()

    put("metrics.json", (json.dumps(_json_clean(metrics), indent=2) + "\n").encode())

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["metric", "value"])
    for k, v in metrics.items():
        if isinstance(v, list):
            v = ";".join(f"{a:.3f}-{b:.3f}" for a, b in v)
        elif isinstance(v, float):
            v = f"{v:.10g}"
        w.writerow([k, "" if v is None else v])
    put("metrics.csv", buf.getvalue().encode())

    columns = list(result.signals)
    put("timeseries.csv", (",".join(columns) + "\n").encode() + format_rows([result.signals[c] for c in columns]))

    if plot:
        from micbench.output.figures import plot_result  # noqa: PLC0415 (matplotlib costs 0.3 s to import: only for a figure)

        fig = plot_result(result)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
        put("figure.png", buf.getvalue())

    manifest = {
        "micbench_version": __version__,
        "kind": "run",
        "scenario": result.scenario.name,
        "scenario_file": str(scenario_path) if scenario_path else None,
        "scenario_sha256": result.scenario.content_hash(),
        # every file the run read, by content: the scenario file as it was read and its model files (URDF), each
        # digest taken when the run started where the caller recorded them (result.extras["input_files"])
        "input_files": result.extras.get("input_files") or input_files_of(result.scenario, scenario_path),
        "seed": result.scenario.seed,
        "controller": result.controller,
        # the class that ran ("module:Class") and the built-in it derives from, if any: a subclass of mic is not mic
        "controller_class": result.extras.get("controller_class", ""),
        "controller_base": result.extras.get("controller_base", ""),
        "status": result.status,
        "message": result.message,
        "simulated_time": result.simulated_time,
        "wall_time": result.wall_time,
        "real_time_factor": result.real_time_factor,
        # which loop ran it (micbench.engine.compiled), whether the control law ran in C++ ("compiled") or in Python,
        # and why not all of it compiled when it was not
        "engine": result.extras.get("engine", "python"),
        "control_law": result.extras.get("control_law", "python"),
        "engine_note": result.extras.get("engine_note", ""),
        # floating-point warnings numpy raised during the run (each once): a hint where a run that stopped went wrong
        "warnings": list(result.extras.get("warnings", [])),
        # threads or processes the controller left running when the run ended (micbench ended them), or ""
        "left_running": result.extras.get("left_running", ""),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pinocchio": pinocchio.__version__,
        "files": [*files, "manifest.json"],
        # every other file of the run, so that a reader can check the folder is one whole run
        "sha256": dict(files),
    }
    put("manifest.json", (json.dumps(_json_clean(manifest), indent=2) + "\n").encode())
    return list(files)
