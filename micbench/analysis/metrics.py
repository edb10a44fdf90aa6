"""Metrics: every number micbench reports about a run, documented in one place.

Each metric is a named function of a :class:`~micbench.sim.SimulationResult`
with a unit and a definition (:data:`METRICS`). Per-arm and per-joint metrics
are expanded with the arm and joint numbers (``rms_ee_error_1``,
``saturation_fraction_tau_1_2``). Conventions: errors are desired minus
actual (the paper's e); f_c is the walls' force on the object; RMS is over
all control samples of the run; "the end" is the last sample.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Callable

import numpy as np

from micbench.sim.records import impedance_residuals

__all__ = ["Metric", "METRICS", "compute_metrics", "metrics_markdown", "HEADLINE_METRICS", "OVERVIEW_METRICS", "IMPACT_WINDOW",
           "RunMetrics", "run_metrics", "target_impedance_of", "TARGET_NOTE", "metric_unit", "lookup_expanded"]

#: window after first contact for the post-impact estimate error (s)
IMPACT_WINDOW = 0.5


@dataclass(frozen=True)
class Metric:
    """A documented metric: ``fn(result) -> {name: value}``."""

    name: str
    unit: str
    definition: str
    fn: Callable


METRICS: list[Metric] = []


def _metric(name, unit, definition):
    def deco(fn):
        METRICS.append(Metric(name, unit, definition, fn))
        return fn

    return deco


def _rms(x):
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _norm(s, prefix, minus=None):
    """|(x, y)| of the columns ``<prefix>x``, ``<prefix>y`` (and ``<prefix>z`` in a spatial run), optionally of their difference from ``minus``."""
    parts = [s[f"{prefix}{c}"] - (s[f"{minus}{c}"] if minus else 0.0) for c in ("x", "y", "z") if f"{prefix}{c}" in s]
    return np.hypot(parts[0], parts[1]) if len(parts) == 2 else np.sqrt(sum(p * p for p in parts))


def _contact_mask(s):
    return _norm(s, "fc_") > 0.0


def _first_contact_index(s):
    mask = _contact_mask(s)
    return int(np.argmax(mask)) if mask.any() else None


def _last_time_outside(t, outside):
    """The last sample time at which ``outside`` holds (the first sample's time if it never does)."""
    idx = np.flatnonzero(outside)
    return float(t[idx[-1]] if len(idx) else t[0])


def target_impedance_of(result):
    """The target impedance a run is measured against: ``(source, M_d, K_d, K_p)``, diagonals of shape (pose_size,).

    ``source`` is ``"scenario"`` (the scenario's ``impedance``: every
    built-in law) or ``"controller"`` (the one the controller declares by
    :meth:`~micbench.controllers.base.Controller.target_impedance`), as the
    loop recorded it in ``result.extras["target_impedance"]``; a result
    without that entry is measured against the scenario's.
    """
    target = result.extras.get("target_impedance")
    if target is None:
        imp = result.scenario.impedance
        return "scenario", np.asarray(imp.M_d, float), np.asarray(imp.K_d, float), np.asarray(imp.K_p, float)
    return target["source"], *(np.asarray(target[k], float) for k in ("M_d", "K_d", "K_p"))


#: what the metrics that compare a run with the target impedance measure against (their definitions and the tables say it)
TARGET_NOTE = ("Against the target impedance: the scenario's M_d, K_d, K_p, or the one the controller declares "
               "(Controller.target_impedance; a result's metrics.target_impedance and micbench compare's tables say which)")


@_metric("status", "-", "ok, diverged or failed (with the time, in the manifest's message)")
def _status(r):
    return {"status": r.status}


@_metric("first_contact_time", "s", "first sample at which any wall pushes on the object (none: no contact)")
def _first_contact(r):
    i = _first_contact_index(r.signals)
    return {"first_contact_time": None if i is None else float(r.signals["t"][i])}


@_metric("final_contact_force_x / _y", "N", "f_c at the end of the run")
def _final_force(r):
    s = r.signals
    return {"final_contact_force_x": float(s["fc_x"][-1]), "final_contact_force_y": float(s["fc_y"][-1])}


@_metric("peak_contact_force", "N", "max over the run of |f_c| (force part)")
def _peak_force(r):
    s = r.signals
    return {"peak_contact_force": float(np.max(_norm(s, "fc_")))}


@_metric("final_error_x / _y / _z / _theta", "m, m, m, rad",
         "object error e = x_des - x at the end (z: spatial runs only; theta in a spatial run: the angle of R_des R^T, >= 0)")
def _final_error(r):
    s = r.signals
    return {f"final_error_{c}": float(s[f"err_{c}"][-1]) for c in ("x", "y", "z", "theta") if f"err_{c}" in s}


@_metric("final_error_position", "m", "|(e_x, e_y)| (spatial: |(e_x, e_y, e_z)|) at the end")
def _final_error_pos(r):
    return {"final_error_position": float(_norm(r.signals, "err_")[-1])}


@_metric("rms_error_position / rms_error_theta", "m, rad", "RMS of |(e_x, e_y)| and of e_theta")
def _rms_error(r):
    s = r.signals
    return {"rms_error_position": _rms(_norm(s, "err_")), "rms_error_theta": _rms(s["err_theta"])}


@_metric("peak_error_theta", "rad", "max |e_theta| over the run")
def _peak_theta(r):
    return {"peak_error_theta": float(np.max(np.abs(r.signals["err_theta"])))}


@_metric("rms_ee_error_<arm>", "m", "RMS of the end-effector position error |p_E,des - p_E|")
def _rms_ee(r):
    s = r.signals
    return {f"rms_ee_error_{a + 1}": _rms(_norm(s, f"ee{a + 1}_err_")) for a in range(r.extras["n_arms"])}


def _intervals(t, mask):
    """[[t_first, t_last], ...] of each run of True samples."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, int), [0]])))
    return [[float(t[a]), float(t[b - 1])] for a, b in zip(edges[::2], edges[1::2])]


@_metric("saturation_fraction_<joint> / saturation_intervals_<joint>", "-, s",
         "fraction of samples whose command reached the actuator limit, and the [start, end] intervals where it did")
def _saturation(r):
    s = r.signals
    out = {}
    t = s["t"]
    for name, cmd, lim in zip(r.extras["tau_names"], r.extras["cmd_names"], r.extras["limits"]):
        mask = np.abs(s[cmd]) >= lim * (1 - 1e-12)
        out[f"saturation_fraction_{name}"] = float(np.mean(mask)) if len(mask) else float("nan")
        out[f"saturation_intervals_{name}"] = _intervals(t, mask)
    return out


#: band for torque settling, as a fraction of each joint's torque limit
SETTLING_BAND = 0.02


@_metric("torque_settling_after_contact_<arm>", "s",
         f"time from first contact until every joint torque of the arm stays within {SETTLING_BAND:.0%} of its "
         "torque limit of its final value (none: no contact)")
def _settling(r):
    s = r.signals
    i = _first_contact_index(s)
    out = {}
    for a in range(r.extras["n_arms"]):
        names = [(n, lim) for n, lim in zip(r.extras["tau_names"], r.extras["limits"]) if n.startswith(f"tau_{a + 1}_")]
        if i is None:
            out[f"torque_settling_after_contact_{a + 1}"] = None
            continue
        outside = np.zeros(len(s["t"]), bool)
        for n, lim in names:
            outside |= np.abs(s[n] - s[n][-1]) > SETTLING_BAND * lim
        out[f"torque_settling_after_contact_{a + 1}"] = max(_last_time_outside(s["t"], outside) - float(s["t"][i]), 0.0)
    return out


@_metric("torque_variation_after_impact", "N m",
         f"total variation of the applied joint torques, sum over joints of sum |tau_k - tau_(k-1)|, in the {IMPACT_WINDOW} s "
         "after first contact (smoothness through impact; none: no contact)")
def _variation(r):
    s = r.signals
    i = _first_contact_index(s)
    if i is None:
        return {"torque_variation_after_impact": None}
    w = (s["t"] >= s["t"][i]) & (s["t"] <= s["t"][i] + IMPACT_WINDOW)
    names = [n for n in r.extras["tau_names"] if n.startswith("tau_")]
    return {"torque_variation_after_impact": float(sum(np.sum(np.abs(np.diff(s[n][w]))) for n in names))}


@_metric("control_effort", "N^2 m^2 s", "integral over the run of the sum of squared applied commands")
def _effort(r):
    s = r.signals
    T = r.scenario.simulation.control_period
    return {"control_effort": float(sum(np.sum(s[n] ** 2) for n in r.extras["tau_names"]) * T)}


@_metric("estimate_error_rms", "N", "RMS of |f_c - f_c_hat| (force part) over the run")
def _est_rms(r):
    s = r.signals
    return {"estimate_error_rms": _rms(_norm(s, "fc_", "fc_est_"))}


@_metric("estimate_error_max_after_impact / estimate_error_relative_after_impact", "N, -",
         f"max |f_c - f_c_hat| in the {IMPACT_WINDOW} s after first contact, and that divided by the peak |f_c| in the same window")
def _est_impact(r):
    s = r.signals
    i = _first_contact_index(s)
    if i is None:
        return {"estimate_error_max_after_impact": None, "estimate_error_relative_after_impact": None}
    w = (s["t"] >= s["t"][i]) & (s["t"] <= s["t"][i] + IMPACT_WINDOW)
    err = _norm(s, "fc_", "fc_est_")[w]
    peak = np.max(_norm(s, "fc_")[w])
    return {"estimate_error_max_after_impact": float(np.max(err)),
            "estimate_error_relative_after_impact": float(np.max(err) / peak) if peak > 0 else None}


@_metric("impedance_residual_rms_object / impedance_residual_rms_ee<arm> / impedance_residual_rms_base", "N (N m in rotational rows)",
         f"{TARGET_NOTE}. RMS over samples of |M_d edd + K_d ed + K_p e + F_c| (Eq. 8/22) with the true F_c and the plant's "
         "acceleration just after each new command; end-effectors use their controlled coordinates and the force part of F_c; "
         "the base (when it moves) its pose error from the held pose and the full F_c (Eq. 18)")
def _residual(r):
    # each body's residual is in the record (micbench.sim.records.impedance_residuals, the one place it is computed)
    s = r.signals
    return {f"impedance_residual_rms_{b}": _rms(s[f"imp_res_{b}"]) for b in
            ["object", *(f"ee{a + 1}" for a in range(r.extras["n_arms"])), *(["base"] if "imp_res_base" in s else [])]}


@_metric("contact_force_error_rms", "N",
         f"{TARGET_NOTE}. RMS, from first contact to the end, of |f_c - f_c,target|: the walls' "
         "force on the object against the force the target impedance prescribes for the object's motion, "
         "f_c,target = -(M_d edd + K_d ed + K_p e) in the position rows (Eq. 8; none: no contact)")
def _contact_force_error(r):
    s = r.signals
    i = _first_contact_index(s)
    if i is None:
        return {"contact_force_error_rms": None}
    _, M_d, K_d, K_p = target_impedance_of(r)
    axes = [c for c in ("x", "y", "z") if f"fc_{c}" in s and f"err_{c}" in s]
    k = len(axes)

    def rows(prefix):  # (the position rows of one error signal, from first contact)
        return np.column_stack([s[f"{prefix}{c}"][i:] for c in axes])

    # the impedance residual (the record's one implementation) of the position rows: |f_c - f_c,target|
    residual = impedance_residuals(M_d[:k], K_d[:k], K_p[:k], rows("err_"), rows("derr_"), rows("dderr_"), rows("fc_"))
    return {"contact_force_error_rms": _rms(residual)}


@_metric("constraint_drift_max", "m (rad for rigid-grasp angles)", "max over samples of the norm of the exact grasps' violation")
def _drift(r):
    return {"constraint_drift_max": float(np.max(r.signals["constraint_drift"]))}


@_metric("joint_excursion_max", "rad", "max over samples and arm joints of |q(t) - q(0)| (q_<arm>_<joint> columns): how far the "
         "arms move; for a redundant arm it bounds the null-space drift its posture torque allows")
def _joint_excursion(r):
    columns = [c for c in r.signals if c.startswith("q_")]
    if not columns or not len(r.signals[columns[0]]):
        return {"joint_excursion_max": None}
    q = np.column_stack([r.signals[c] for c in columns])
    return {"joint_excursion_max": float(np.max(np.abs(q - q[0])))}


@_metric("wall_time / real_time_factor", "s, -", "wall-clock time of the simulation loop, and simulated time divided by it")
def _timing(r):
    return {"wall_time": float(r.wall_time), "real_time_factor": float(r.real_time_factor)}


#: the metrics the step-convergence test and the summary tables use
HEADLINE_METRICS = ("first_contact_time", "final_contact_force_x", "peak_contact_force", "final_error_x",
                    "final_error_y", "rms_error_position", "rms_error_theta", "peak_error_theta",
                    "estimate_error_rms", "estimate_error_max_after_impact", "impedance_residual_rms_object")

#: the overview's headline metrics, (label, metric), in column order: what ``micbench compare`` puts first, and a
#: result's HTML view in a notebook; the two that compare a run with the target impedance say so in their labels
OVERVIEW_METRICS = (("tracking error", "rms_error_position"), ("peak orientation error", "peak_error_theta"),
                    ("impedance residual vs target", "impedance_residual_rms_object"),
                    ("contact force error vs target", "contact_force_error_rms"), ("control effort", "control_effort"))

#: metrics that depend on the machine, not on the physics (left out of determinism checks)
TIMING_METRICS = ("wall_time", "real_time_factor")


def compute_metrics(result):
    """All metrics of a run, in :data:`METRICS` order.

    Returns
    -------
    dict
        name -> float, str, None (not applicable) or a list of intervals.
    """
    out = {}
    if len(result.signals["t"]) == 0:
        return {"status": result.status}
    for m in METRICS:
        out.update(m.fn(result))
    return out


class RunMetrics(Mapping):
    """Every metric of one run (:func:`compute_metrics`'s), as a read-only mapping with the same keys whatever the run's status.

    A run that stopped before its first sample (failed, or diverged at
    t = 0) has NaN for every metric but ``status``; a run that stopped later
    has its metrics over the samples up to the stop, as its files do.

    Attributes
    ----------
    status : {"ok", "diverged", "failed"}
    reason : str
        Why the run stopped (the result's ``message``); empty when ok.
    target_impedance : {"scenario", "controller"}
        What the residual metrics are measured against (:func:`target_impedance_of`).
    """

    def __init__(self, values, *, status, reason="", target_impedance="scenario"):
        self._values = dict(values)
        self.status, self.reason, self.target_impedance = status, reason, target_impedance

    def __getitem__(self, key):
        return self._values[key]

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)

    def __repr__(self):
        why = f", reason={self.reason!r}" if self.reason else ""
        return f"<RunMetrics: {len(self)} metrics, status={self.status!r}{why}, target_impedance={self.target_impedance!r}>"


def _metric_names(result):
    """The names :func:`compute_metrics` gives a run of this scenario and controller that has samples, in order: its
    functions evaluated on one sample of NaN in each of the run's columns (which every record lists, even empty)."""
    blank = dataclasses.replace(result, signals={c: np.full(1, np.nan) for c in result.signals})
    with np.errstate(all="ignore"):
        return [k for m in METRICS for k in m.fn(blank)]


def run_metrics(result):
    """:func:`compute_metrics` of ``result`` as a :class:`RunMetrics`: the same keys for every status (NaN where a run has
    no sample to measure), with the run's status, its reason and the target impedance it is measured against.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    RunMetrics
    """
    values = compute_metrics(result)
    complete = {k: (result.status if k == "status" else values.get(k, math.nan)) for k in _metric_names(result)}
    complete.update(values)  # (should a metric's names ever depend on its values)
    return RunMetrics(complete, status=result.status, reason=result.message, target_impedance=target_impedance_of(result)[0])


def lookup_expanded(table, metric):
    """``(value, True)`` of ``table`` for an expanded metric name: an exact key, else the longest ``prefix<...>`` key that
    matches (``rms_ee_error_2`` finds ``rms_ee_error_<arm>``); ``(None, False)`` where none does."""
    if metric in table:
        return table[metric], True
    best = None
    for key, value in table.items():
        if "<" in key:
            prefix = key.split("<", 1)[0]
            if metric.startswith(prefix) and len(metric) > len(prefix) and (best is None or len(prefix) > len(best[0])):
                best = (prefix, value)
    return (best[1], True) if best else (None, False)


@functools.lru_cache(maxsize=1)
def _unit_table():
    """``{name or name pattern: unit}`` of every part of every :data:`METRICS` entry (``a / b`` with units ``u, v``)."""
    table = {}
    for m in METRICS:
        parts = [p.strip() for p in m.name.split(" / ")]
        units = [u.strip() for u in m.unit.split(", ")]
        if len(units) != len(parts):
            units = [m.unit] * len(parts)
        stem = parts[0].rsplit("_", 1)[0]
        for part, unit in zip(parts, units):
            table[stem + part if part.startswith("_") else part] = unit
    return table


def metric_unit(metric):
    """The unit of an (expanded) metric name, from :data:`METRICS` (``""`` if unknown)."""
    if metric == "message":
        return ""
    return lookup_expanded(_unit_table(), metric)[0] or ""


def metrics_markdown():
    """The metric documentation as a Markdown table (name, unit, definition)."""
    rows = ["| metric | unit | definition |", "|---|---|---|"]
    for m in METRICS:
        definition = m.definition.replace("|", "\\|")  # GFM: a literal bar inside a cell
        rows.append(f"| `{m.name}` | {m.unit} | {definition} |")
    return "\n".join(rows) + "\n"


#: band for the position settling time, as a fraction of the largest deviation from the final error
POSITION_SETTLING_FRACTION = 0.02


@_metric("settling_time_position", "s",
         f"last time at which |e_pos(t) - e_pos(end)| exceeds {POSITION_SETTLING_FRACTION:.0%} of its maximum over the run, "
         "with e_pos = |(e_x, e_y)| (the first sample if it never does; none: fewer than 2 samples)")
def _settling_position(r):
    s = r.signals
    t = s["t"]
    if len(t) < 2:
        return {"settling_time_position": None}
    e = _norm(s, "err_")
    dev = np.abs(e - e[-1])
    return {"settling_time_position": _last_time_outside(t, dev > POSITION_SETTLING_FRACTION * np.max(dev))}
