"""What a worker process runs: one comparison run, one sweep point.

Kept apart from :mod:`micbench.studies.compare` and :mod:`micbench.studies.sweep`
because a worker is a spawned interpreter that imports the module its task
lives in: this one needs the loop, the metrics and the linearisation, not
pandas, matplotlib, rich or python-control, which cost the parent's
modules a few seconds of start-up in every worker.
"""

from __future__ import annotations

import traceback

import numpy as np

from micbench.analysis.metrics import compute_metrics, is_gated
from micbench.analysis.stability import ClosedLoop, loop_stability
from micbench.controllers import controller_names, get_controller, register
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

__all__ = ["PLOT_SIGNALS", "comparison_run", "sweep_point"]

#: the time series a worker sends back, for the overlay figures (those a run has: a moving base's pose error, a
#: free-flying base's thruster wrench)
PLOT_SIGNALS = ("t", "err_x", "err_y", "err_theta", "fc_x", "fc_y", "base_err_x", "base_err_y", "base_err_z", "base_err_theta",
                "base_err_angle", "f_base_x", "f_base_y", "f_base_z", "n_base", "n_base_x", "n_base_y", "n_base_z")


def _failed(exc, where):
    text = str(exc).strip().splitlines()
    text = text[0] if text else ""
    msg = f"failed: {where} raised {type(exc).__name__}" + (f": {text}" if text else "")
    return {"status": "failed", "message": msg, "metrics": {"status": "failed"}, "signals": {},
            "wall_time": 0.0, "simulated_time": 0.0, "traceback": traceback.format_exc()}


def comparison_run(task):
    """Run one (scenario, controller) task of a comparison; never raises an ``Exception``.

    ``task`` is ``(scenario_path, overrides, controller_spec, register_as, max_memory)``:
    a name registered only in the parent process arrives as ``module:Class``
    with the name to register it under here. Returns the fields of a
    :class:`micbench.studies.compare.RunRecord` after ``scenario``,
    ``scenario_file`` and ``controller``.
    """
    path, overrides, spec, register_as, max_memory = task
    try:
        if register_as:
            if register_as not in controller_names():
                register(register_as)(get_controller(spec))
            spec = register_as
        scn = load_scenario(path, overrides)
        res = simulate(scn, spec, source=str(path), max_memory=max_memory)
    except Exception as exc:  # noqa: BLE001 -- one bad run must not end the comparison
        return _failed(exc, "the run")
    try:
        metrics = compute_metrics(res)
    except Exception as exc:  # noqa: BLE001
        return _failed(exc, "the metrics")
    metrics.update(_stability_metrics(res, spec))

    signals = {k: np.asarray(res.signals[k]) for k in PLOT_SIGNALS if k in res.signals}
    limits = {k: float(v) for k, v in zip(res.extras.get("tau_names", ()), res.extras.get("limits", ())) if k in signals}
    return {"status": res.status, "message": res.message, "metrics": metrics, "signals": signals, "limits": limits,
            "wall_time": float(res.wall_time), "simulated_time": float(res.simulated_time),
            "target_impedance": str(res.extras.get("target_impedance", {}).get("source", "scenario")),
            "traceback": res.extras.get("traceback", "")}  # (a plug-in's own exception, which failed the run)


def _stability_metrics(res, spec):
    """``stable`` (the verdict) and ``spectral_radius`` of the loop linearised at the run's last sample."""
    if res.status != "ok":
        return {"stable": res.status, "spectral_radius": None}
    try:
        rep = loop_stability(ClosedLoop.from_result(res, spec))
        return {"stable": rep.verdict, "spectral_radius": rep.spectral_radius}
    except Exception as exc:  # noqa: BLE001 -- an analysis that cannot run is reported, not fatal
        return {"stable": f"not analysed: {str(exc).splitlines()[0][:60]}", "spectral_radius": None}


def sweep_point(task):
    """One point of a sweep: ``(index, scenario_path, overrides, controller, max_memory)`` -> its row (never raises an
    ``Exception``)."""
    index, path, overrides, controller, max_memory = task
    row = {"point": index}
    try:
        res = simulate(load_scenario(path, overrides), controller, source=str(path), max_memory=max_memory)
        metrics = compute_metrics(res)
    except Exception as exc:  # noqa: BLE001 -- one bad point must not end the sweep
        text = str(exc).strip().splitlines()
        return row | {"status": "failed", "message": f"{type(exc).__name__}: {text[0] if text else ''}"}
    row.update(status=res.status, message=res.message)
    for key, value in metrics.items():
        if not is_gated(key) or key == "status" or isinstance(value, (list, dict)):
            continue
        row[key] = value
    return row
