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
import shlex
import tempfile
from pathlib import Path

import numpy
import numpy as np
import pinocchio
import yaml

from micbench import __version__
from micbench.analysis.metrics import compute_metrics
from micbench.engine import compiled as fastloop
from micbench.errors import OutputError
from micbench.output.folders import run_folder

__all__ = ["atomic_write_text", "atomic_write_bytes", "write_run", "write_run_files", "format_value", "format_rows", "default_out_dir",
           "safe_component", "input_files_of", "scenario_document", "scenario_yaml", "scenario_key", "is_run_scenario",
           "RUN_SCENARIO", "RUN_SCENARIO_MARK"]

#: the resolved scenario in a run folder: ``micbench run RUN_DIR/scenario.yaml`` repeats the run
RUN_SCENARIO = "scenario.yaml"
#: the first line of a run folder's scenario.yaml: how micbench tells a run's own scenario from a scenario file
RUN_SCENARIO_MARK = "# micbench run scenario:"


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


def default_out_dir(scenario_name, controller, variant=None):
    """``results/<scenario>/<controller>/``, each part one safe path component (a ``module:Class`` name is made one).

    ``variant`` (a run of a scenario changed by ``--set``, or a run folder's
    own scenario: :func:`scenario_key`) gives
    ``results/<scenario>/<controller>+<variant>/`` instead, so that such a
    run never replaces the plain run's folder. A controller's component
    never holds ``+`` (:func:`safe_component`), so the two never meet.
    """
    folder = safe_component(controller) if variant is None else f"{safe_component(controller)}+{safe_component(variant)}"
    return Path("results") / safe_component(scenario_name) / folder


def safe_component(name):
    """``name`` as one safe path component: everything but letters, digits, ``.``, ``_`` and ``-`` becomes ``_``,
    and a leading ``.`` or ``-`` too (no hidden file, no option-like name, never ``.`` or ``..``)."""
    out = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name))
    if out.startswith((".", "-")):
        out = "_" + out[1:]
    return out or "_"


def write_run(result, out_dir, *, metrics=None, plot=True, scenario_path=None, formats=("png",), argv=None, overrides=None):
    """Write a run's files into ``out_dir``, as one whole (:func:`micbench.folders.run_folder`).

    Files: ``metrics.json``, ``metrics.csv``, ``timeseries.csv``,
    ``scenario.yaml`` (the resolved scenario: :func:`scenario_yaml`),
    ``figure.png`` (unless ``plot`` is false; ``figure.pdf``, ``figure.svg``
    as ``formats`` asks) and ``manifest.json``, which lists the others with
    their SHA-256 (:func:`write_run_files`). ``out_dir`` is new, empty, or
    holds a previous run, which this one replaces whole.

    Returns
    -------
    list of Path
    """
    with run_folder(out_dir) as stage:
        names = write_run_files(result, stage, metrics=metrics, plot=plot, scenario_path=scenario_path, formats=formats,
                                argv=argv, overrides=overrides)
    return [Path(out_dir) / n for n in names]


def scenario_document(scenario) -> dict:
    """The resolved scenario as plain data (what a run's ``scenario.yaml`` holds): it loads back to the same scenario.

    Every field that applies in the scenario's space is written out, the
    defaults too (a later micbench with other defaults reads the same
    scenario); an optional field left empty (None) is left out, as the
    loader takes its absence; a URDF path is made absolute (symbolic links
    followed, as the system resolves it), so the file loads from any folder.
    A ``robot`` arm keeps its name (example-robot-data's file).

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    dict
        ``scenario_from_dict(scenario_document(s), root=...)`` equals ``s``
        but for ``root`` (``tests/test_rerun.py`` holds it for every shipped
        scenario).
    """
    data = scenario.to_document()  # (the one writer of a scenario as a file: Scenario.to_document)
    for i, arm in enumerate(scenario.arms):
        if arm.urdf is not None:
            data["arms"][i]["urdf"] = os.path.realpath(scenario.urdf_path(arm))
    return data


def scenario_yaml(scenario, *, argv=None, controller=None, engine=None) -> str:
    """The text of a run's ``scenario.yaml``: a header, then :func:`scenario_document` as YAML.

    The header's first line is :data:`RUN_SCENARIO_MARK` (so
    :func:`is_run_scenario` knows the file); it says what the file is, the
    micbench version, the command that ran (``argv``, the command line as a
    list; None: written by the library) and the command that repeats the run
    (``controller``, ``engine``: the ones that ran). Floats are written as
    Python's ``repr`` writes them, which reads back to the same float.
    """
    # (default_flow_style=None: a list of numbers on one line, as the shipped files write a pose)
    body = yaml.safe_dump(scenario_document(scenario), sort_keys=False, allow_unicode=True, width=1000, default_flow_style=None)
    command = shlex.join(argv) if argv else "none (written by the library, not by a command)"
    again = ["micbench", "run", f"RUN_DIR/{RUN_SCENARIO}", "--controller", controller or "mic", *(["--engine", engine] if engine else [])]
    header = [
        f"{RUN_SCENARIO_MARK} the scenario this run ran, after every --set override, every field written out",
        "# (the defaults too), URDF paths absolute. The same micbench repeats the run's numbers byte for byte with",
        f"#   {_one_line(shlex.join(again))}",
        "# (RUN_DIR: the run's folder, where this file is, or a copy of it anywhere).",
        f"# micbench {__version__}; command: {_one_line(command)}",
    ]
    return "\n".join(header) + "\n" + body


def _one_line(text):
    # (a line break inside an argument would end the YAML comment: the rest would be read as scenario fields)
    return " ".join(str(text).splitlines())


def is_run_scenario(path) -> bool:
    """Whether ``path`` is a run folder's ``scenario.yaml`` (its first line is :data:`RUN_SCENARIO_MARK`), not a
    scenario file of one's own; False where it cannot be read."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(RUN_SCENARIO_MARK)) == RUN_SCENARIO_MARK.encode()
    except OSError:
        return False


def scenario_key(scenario) -> str:
    """A run's folder variant (:func:`default_out_dir`): the first 8 hex digits of the SHA-256 of its resolved scenario.

    Taken over :func:`scenario_document` (absolute URDF paths, every field
    written out), so the same scenario file with the same overrides gives
    the same folder, and so does its run folder's ``scenario.yaml``: a
    rerun from it replaces that run's folder, never the plain run's.
    """
    blob = json.dumps(scenario_document(scenario), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:8]


def input_files_of(scenario, scenario_path=None):
    """``{path: SHA-256}`` of the scenario file (where given and readable) and of every model file the scenario reads."""
    files = {}
    if scenario_path is not None:
        try:
            files[str(scenario_path)] = hashlib.sha256(Path(scenario_path).read_bytes()).hexdigest()
        except OSError:
            pass
    return {**files, **scenario.input_files()}


def write_run_files(result, folder, *, metrics=None, plot=True, scenario_path=None, formats=("png",), argv=None, overrides=None):
    """Write a run's files into ``folder`` (a staging folder of :func:`micbench.folders.run_folder`); their names.

    ``scenario.yaml`` is the resolved scenario (:func:`scenario_yaml`):
    ``micbench run RUN_DIR/scenario.yaml`` repeats the run. The figure is
    written once per format of ``formats`` (``figure.png``, ``figure.pdf``,
    ``figure.svg``: :data:`~micbench.output.figures.FIGURE_FORMATS`).
    ``manifest.json`` is written last and names the SHA-256 of every other
    file; it records ``argv`` (the command line as a list, None from the
    library), ``overrides`` (the ``--set`` items in order, None where not
    known) and the target impedance the run is measured against.

    Parameters
    ----------
    argv : list of str, optional
        The command that ran, as given (the library never reads ``sys.argv``:
        the command line passes it).
    overrides : list of str, optional
        The ``key=value`` overrides applied to the scenario file, in order.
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
    put(RUN_SCENARIO, scenario_yaml(result.scenario, argv=argv, controller=result.controller,
                                    engine=result.extras.get("engine")).encode())

    if plot:
        # (matplotlib costs 0.3 s to import: only for a figure)
        from micbench.output.figures import figure_bytes, plot_result  # noqa: PLC0415

        fig = plot_result(result)
        for fmt in dict.fromkeys(formats):
            put(f"figure.{fmt}", figure_bytes(fig, fmt))

    manifest = {
        "micbench_version": __version__,
        "kind": "run",
        "scenario": result.scenario.name,
        "scenario_file": str(scenario_path) if scenario_path else None,
        # the command line as given and the --set overrides in order (None: written by the library, which knows neither)
        "argv": list(argv) if argv is not None else None,
        "overrides": list(overrides) if overrides is not None else None,
        "scenario_sha256": result.scenario.content_hash(),
        # every file the run read, by content: the scenario file as it was read and its model files (URDF), each
        # digest taken when the run started where the caller recorded them (result.extras["input_files"])
        "input_files": result.extras.get("input_files") or input_files_of(result.scenario, scenario_path),
        "seed": result.scenario.seed,
        "controller": result.controller,
        # the class that ran ("module:Class") and the built-in it derives from, if any: a subclass of mic is not mic
        "controller_class": result.extras.get("controller_class", ""),
        "controller_base": result.extras.get("controller_base", ""),
        # what the impedance residuals and contact force error are measured against: the scenario's impedance or the one
        # the controller declares (Controller.target_impedance), with its diagonals
        "target_impedance": _target_record(result),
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


def _target_record(result):
    """The manifest's ``target_impedance``: ``source`` and the ``M_d``, ``K_d``, ``K_p`` diagonals as lists."""
    target = result.extras.get("target_impedance")
    if target is None:  # (a result the loop did not make: measured against the scenario's, as target_impedance_of says)
        imp = result.scenario.impedance
        target = {"source": "scenario", "M_d": imp.M_d, "K_d": imp.K_d, "K_p": imp.K_p}
    return {"source": target["source"], **{k: np.asarray(target[k], float).tolist() for k in ("M_d", "K_d", "K_p")}}
