"""Metrics: every number micbench reports about a run, documented in one place.

Each metric is a named function of a :class:`~micbench.sim.SimulationResult`
declared once, with its unit, its definition, which value is better, whether
the regression gate compares it and which tables show it (:data:`METRICS`,
the ``@_metric(...)`` decorator); the tables, the comparison and the gate
read those declarations (:data:`BETTER`, :data:`HEADLINE_METRICS`,
:data:`OVERVIEW_METRICS`, :data:`SUMMARY_METRICS`, :data:`TIMING_METRICS`,
:func:`declaration`). Per-arm and per-joint metrics
are expanded with the arm and joint numbers (``rms_ee_error_1``,
``saturation_fraction_tau_1_2``). Conventions: errors are desired minus
actual (the paper's e); f_c is the walls' force on the object; RMS is over
all control samples of the run; "the end" is the last sample.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Callable

import numpy as np

from micbench.sim.records import impedance_residuals

__all__ = ["Metric", "MetricName", "Shown", "METRICS", "DIRECTIONS", "compute_metrics", "metrics_markdown", "HEADLINE_METRICS",
           "OVERVIEW_METRICS", "SUMMARY_METRICS", "TIMING_METRICS", "BETTER", "IMPACT_WINDOW", "RunMetrics", "run_metrics",
           "target_impedance_of", "TARGET_NOTE", "metric_unit", "better_direction", "is_gated", "declaration",
           "declared_names", "lookup_expanded", "force_grasp_matrices", "internal_forces"]

#: window after first contact for the post-impact estimate error (s)
IMPACT_WINDOW = 0.5


@dataclass(frozen=True)
class Shown:
    """Where one metric is a column of a table: its place among the columns, its header, and which name it is.

    Attributes
    ----------
    column : int
        Its place among the table's columns (lower first).
    label : str
        Its header.
    metric : str, optional
        The (expanded) name shown, for a declaration of several names; default the declaration's only one.
    """

    column: int
    label: str
    metric: str | None = None


#: the better directions a metric may declare (None: no value is better, so none is marked and any move is a regression)
DIRECTIONS = ("lower", "higher", "closer_to_zero", None)


@dataclass(frozen=True)
class Metric:
    """A documented metric: ``fn(result) -> {name: value}``, and everything the tables and the gate need to know of it.

    One declaration (the ``@_metric(...)`` decorator of this module) is the one place a metric is described;
    :data:`BETTER`, :data:`HEADLINE_METRICS`, :data:`OVERVIEW_METRICS`, :data:`SUMMARY_METRICS` and
    :data:`TIMING_METRICS` are views of the declarations.

    Attributes
    ----------
    name : str
        Its name or names, ``a / b`` (a later name that starts with ``_`` completes the first one's stem:
        ``final_contact_force_x / _y``); ``<arm>``, ``<joint>`` stand for any suffix.
    unit : str
        One unit for every name, or one per name, ``u, v``.
    definition : str
    fn : callable or None
        ``fn(result) -> {name: value}``; None for a metric a study adds (micbench compare's ``stable``).
    better : str, None or dict
        Which value is better (:data:`DIRECTIONS`), for every name, or ``{name: direction}`` per name (a name left out: None).
    gated : bool
        Whether the regression gate and the determinism checks compare it; False for what depends on the machine
        (wall time), which the comparison's CSV and Markdown tables leave out as well.
    headline : bool or tuple of str
        Whether it is one of :data:`HEADLINE_METRICS` (every name, or the names listed).
    overview, summary : tuple of Shown
        Its columns in ``micbench compare``'s overview (:data:`OVERVIEW_METRICS`) and in the committed summary
        tables (:data:`SUMMARY_METRICS`).
    """

    name: str
    unit: str
    definition: str
    fn: Callable | None
    better: object = None
    gated: bool = True
    headline: object = False
    overview: tuple = ()
    summary: tuple = ()

    @property
    def names(self):
        """Every name this declaration gives (patterns such as ``rms_ee_error_<arm>`` as they are), in order."""
        parts = [p.strip() for p in self.name.split(" / ")]
        stem = parts[0].rsplit("_", 1)[0]  # (``final_contact_force_x / _y``: the later parts complete the first's stem)
        return tuple(stem + part if part.startswith("_") else part for part in parts)

    def units(self):
        """``{name: unit}`` of :attr:`names` (one unit for all, or ``u, v`` one per name)."""
        units = [u.strip() for u in self.unit.split(", ")]
        if len(units) != len(self.names):
            units = [self.unit] * len(self.names)
        return dict(zip(self.names, units))

    def direction(self, name):
        """The better direction of one of :attr:`names`."""
        return self.better.get(name) if isinstance(self.better, dict) else self.better


METRICS: list[Metric] = []


def _as_shown(value):
    return () if value is None else (value,) if isinstance(value, Shown) else tuple(value)


def _declare(name, unit, definition, fn=None, *, better=None, gated=True, headline=False, overview=None, summary=None):
    """Add a metric's declaration to :data:`METRICS` (see :class:`Metric`), checking it names only what it declares."""
    metric = Metric(name, unit, definition, fn, better, gated, headline, _as_shown(overview), _as_shown(summary))
    names = metric.names
    for what, listed in (("better", list(better) if isinstance(better, dict) else []),
                         ("headline", list(headline) if isinstance(headline, tuple) else []),
                         ("overview / summary", [s.metric for s in metric.overview + metric.summary if s.metric])):
        unknown = [n for n in listed if n not in names]
        if unknown:
            raise ValueError(f"metric {name!r}: {what} names {unknown}, not one of its names {list(names)}")
    if any(metric.direction(n) not in DIRECTIONS for n in names):
        raise ValueError(f"metric {name!r}: a better direction is one of {DIRECTIONS}")
    if any(s.metric is None for s in metric.overview + metric.summary) and len(names) > 1:
        raise ValueError(f"metric {name!r}: a table column of a declaration of several names says which name it shows")
    METRICS.append(metric)
    return metric


def _metric(name, unit, definition, **declared):
    """Declare the decorated function a metric (:func:`_declare`'s keywords: better, gated, headline, overview, summary)."""
    def deco(fn):
        _declare(name, unit, definition, fn, **declared)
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


@_metric("status", "-", "ok, diverged or failed (with the time, in the manifest's message)", better=None)
def _status(r):
    return {"status": r.status}


@_metric("first_contact_time", "s", "first sample at which any wall pushes on the object (none: no contact)", headline=True)
def _first_contact(r):
    i = _first_contact_index(r.signals)
    return {"first_contact_time": None if i is None else float(r.signals["t"][i])}


@_metric("final_contact_force_x / _y", "N", "f_c at the end of the run", headline=("final_contact_force_x",),
         summary=Shown(3, "f_cx end (N)", "final_contact_force_x"))
def _final_force(r):
    s = r.signals
    return {"final_contact_force_x": float(s["fc_x"][-1]), "final_contact_force_y": float(s["fc_y"][-1])}


@_metric("peak_contact_force", "N", "max over the run of |f_c| (force part)", better="lower", headline=True)
def _peak_force(r):
    s = r.signals
    return {"peak_contact_force": float(np.max(_norm(s, "fc_")))}


@_metric("final_error_x / _y / _z / _theta", "m, m, m, rad",
         "object error e = x_des - x at the end (z: spatial runs only; theta in a spatial run: the angle of R_des R^T, >= 0)",
         better="closer_to_zero", headline=("final_error_x", "final_error_y"))
def _final_error(r):
    s = r.signals
    return {f"final_error_{c}": float(s[f"err_{c}"][-1]) for c in ("x", "y", "z", "theta") if f"err_{c}" in s}


@_metric("final_error_position", "m", "|(e_x, e_y)| (spatial: |(e_x, e_y, e_z)|) at the end", better="lower")
def _final_error_pos(r):
    return {"final_error_position": float(_norm(r.signals, "err_")[-1])}


@_metric("rms_error_position / rms_error_theta", "m, rad", "RMS of |(e_x, e_y)| and of e_theta", better="lower", headline=True,
         overview=Shown(1, "tracking error", "rms_error_position"),
         summary=(Shown(1, "RMS e_pos (m)", "rms_error_position"), Shown(2, "RMS e_θ (rad)", "rms_error_theta")))
def _rms_error(r):
    s = r.signals
    return {"rms_error_position": _rms(_norm(s, "err_")), "rms_error_theta": _rms(s["err_theta"])}


@_metric("peak_error_theta", "rad", "max |e_theta| over the run", better="lower", headline=True,
         overview=Shown(2, "peak orientation error"))
def _peak_theta(r):
    return {"peak_error_theta": float(np.max(np.abs(r.signals["err_theta"])))}


@_metric("rms_ee_error_<arm>", "m", "RMS of the end-effector position error |p_E,des - p_E|", better="lower")
def _rms_ee(r):
    s = r.signals
    return {f"rms_ee_error_{a + 1}": _rms(_norm(s, f"ee{a + 1}_err_")) for a in range(r.extras["n_arms"])}


def _intervals(t, mask):
    """[[t_first, t_last], ...] of each run of True samples."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, int), [0]])))
    return [[float(t[a]), float(t[b - 1])] for a, b in zip(edges[::2], edges[1::2])]


@_metric("saturation_fraction_<joint> / saturation_intervals_<joint>", "-, s",
         "fraction of samples whose command reached the actuator limit, and the [start, end] intervals where it did",
         better={"saturation_fraction_<joint>": "lower"})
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
         "torque limit of its final value (none: no contact)", better="lower")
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
         "after first contact (smoothness through impact; none: no contact)", better="lower",
         summary=Shown(5, "Στ var. impact (N m)"))
def _variation(r):
    s = r.signals
    i = _first_contact_index(s)
    if i is None:
        return {"torque_variation_after_impact": None}
    w = (s["t"] >= s["t"][i]) & (s["t"] <= s["t"][i] + IMPACT_WINDOW)
    names = [n for n in r.extras["tau_names"] if n.startswith("tau_")]
    return {"torque_variation_after_impact": float(sum(np.sum(np.abs(np.diff(s[n][w]))) for n in names))}


@_metric("control_effort", "N^2 m^2 s", "integral over the run of the sum of squared applied commands", better="lower",
         overview=Shown(5, "control effort"), summary=Shown(6, "effort (N² m² s)"))
def _effort(r):
    s = r.signals
    T = r.scenario.simulation.control_period
    return {"control_effort": float(sum(np.sum(s[n] ** 2) for n in r.extras["tau_names"]) * T)}


@_metric("estimate_error_rms", "N", "RMS of |f_c - f_c_hat| (force part) over the run", better="lower", headline=True)
def _est_rms(r):
    s = r.signals
    return {"estimate_error_rms": _rms(_norm(s, "fc_", "fc_est_"))}


@_metric("estimate_error_max_after_impact / estimate_error_relative_after_impact", "N, -",
         f"max |f_c - f_c_hat| in the {IMPACT_WINDOW} s after first contact, and that divided by the peak |f_c| in the same window",
         better="lower", headline=("estimate_error_max_after_impact",))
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
         "the base (when it moves) its pose error from the held pose and the full F_c (Eq. 18)", better="lower",
         headline=("impedance_residual_rms_object",),
         overview=Shown(3, "impedance residual vs target", "impedance_residual_rms_object"),
         summary=Shown(4, "residual vs target (N)", "impedance_residual_rms_object"))
def _residual(r):
    # each body's residual is in the record (micbench.sim.records.impedance_residuals, the one place it is computed)
    s = r.signals
    return {f"impedance_residual_rms_{b}": _rms(s[f"imp_res_{b}"]) for b in
            ["object", *(f"ee{a + 1}" for a in range(r.extras["n_arms"])), *(["base"] if "imp_res_base" in s else [])]}


@_metric("contact_force_error_rms", "N",
         f"{TARGET_NOTE}. RMS, from first contact to the end, of |f_c - f_c,target|: the walls' "
         "force on the object against the force the target impedance prescribes for the object's motion, "
         "f_c,target = -(M_d edd + K_d ed + K_p e) in the position rows (Eq. 8; none: no contact)", better="lower",
         overview=Shown(4, "contact force error vs target"))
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


@_metric("constraint_drift_max", "m (rad for rigid-grasp angles)", "max over samples of the norm of the exact grasps' violation",
         better="lower")
def _drift(r):
    return {"constraint_drift_max": float(np.max(r.signals["constraint_drift"]))}


@_metric("joint_excursion_max", "rad", "max over samples and arm joints of |q(t) - q(0)| (q_<arm>_<joint> columns): how far the "
         "arms move; for a redundant arm it bounds the null-space drift its posture torque allows", better=None)
def _joint_excursion(r):
    columns = [c for c in r.signals if c.startswith("q_")]
    if not columns or not len(r.signals[columns[0]]):
        return {"joint_excursion_max": None}
    q = np.column_stack([r.signals[c] for c in columns])
    return {"joint_excursion_max": float(np.max(np.abs(q - q[0])))}


@_metric("wall_time / real_time_factor", "s, -", "wall-clock time of the simulation loop, and simulated time divided by it",
         better={"wall_time": "lower", "real_time_factor": "higher"}, gated=False)
def _timing(r):
    return {"wall_time": float(r.wall_time), "real_time_factor": float(r.real_time_factor)}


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
        if m.fn is not None:  # (a metric a study adds: micbench compare's stability verdict)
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
        return [k for m in METRICS if m.fn is not None for k in m.fn(blank)]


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


@dataclass(frozen=True)
class MetricName:
    """One name a declaration gives (``rms_ee_error_<arm>`` as a pattern) and what the declaration says of it.

    Attributes
    ----------
    name : str
    unit : str
    better : {"lower", "higher", "closer_to_zero", None}
    gated : bool
        Compared by the regression gate and the determinism checks (False: it depends on the machine).
    metric : Metric
        The declaration.
    """

    name: str
    unit: str
    better: str | None
    gated: bool
    metric: Metric

    @property
    def against_target(self):
        """Whether it compares the run with the target impedance (its definition cites :data:`TARGET_NOTE`)."""
        return TARGET_NOTE in self.metric.definition


_NAMES = {"declarations": None, "table": {}}


def declared_names():
    """``{name or name pattern: MetricName}`` of every name of every :data:`METRICS` declaration, in order: the one
    expanded-name table (units, directions, what is gated, what compares with the target impedance)."""
    if _NAMES["declarations"] != len(METRICS):  # (rebuilt when a declaration is added after import, as a test does)
        table = {}
        for m in METRICS:
            for name, unit in m.units().items():
                table[name] = MetricName(name, unit, m.direction(name), m.gated, m)
        _NAMES.update(declarations=len(METRICS), table=table)
    return _NAMES["table"]


def declaration(metric):
    """The :class:`MetricName` of an expanded metric name (``rms_ee_error_2`` finds ``rms_ee_error_<arm>``), None if none."""
    return lookup_expanded(declared_names(), metric)[0]


def _unit_table():
    """``{name or name pattern: unit}`` of every declared name (a view of :func:`declared_names`)."""
    return {name: d.unit for name, d in declared_names().items()}


def metric_unit(metric):
    """The unit of an (expanded) metric name, from :data:`METRICS` (``""`` if unknown)."""
    if metric == "message":
        return ""
    d = declaration(metric)
    return d.unit if d is not None else ""


def better_direction(metric):
    """The better direction an (expanded) metric name declares: "lower", "higher", "closer_to_zero" or None (also for
    a name no declaration gives)."""
    d = declaration(metric)
    return None if d is None else d.better


def is_gated(metric):
    """Whether the regression gate and the determinism checks compare this (expanded) metric: every metric but the ones
    declared ``gated=False`` (they depend on the machine); a name no declaration gives is compared."""
    d = declaration(metric)
    return d is None or d.gated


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
         "with e_pos = |(e_x, e_y)| (the first sample if it never does; none: fewer than 2 samples)", better="lower")
def _settling_position(r):
    s = r.signals
    t = s["t"]
    if len(t) < 2:
        return {"settling_time_position": None}
    e = _norm(s, "err_")
    dev = np.abs(e - e[-1])
    return {"settling_time_position": _last_time_outside(t, dev > POSITION_SETTLING_FRACTION * np.max(dev))}


def _rotations(s, prefix):
    """The rotation matrices, shape (n, 3, 3), of a body's roll, pitch, yaw columns ``<prefix>roll`` ... (R = Rz Ry Rx)."""
    r, p, y = (np.asarray(s[f"{prefix}{c}"], float) for c in ("roll", "pitch", "yaw"))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
                     np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
                     np.stack([-sp, cp * sr, cp * cr], -1)], -2)


def _rotation_angles(R):
    """The angle of each rotation matrix of ``R`` (n, 3, 3), in [0, pi]: atan2 of |axis sin| and cos, accurate near 0."""
    sine = 0.5 * np.linalg.norm(np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1), axis=1)
    cosine = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    return np.arctan2(sine, cosine)


def force_grasp_matrices(orientations, grasp_points):
    """The grasp matrix of the grasp forces (Eq. 7 with every grasp's force columns only) at each sample.

    Parameters
    ----------
    orientations : ndarray
        The object's angle theta at each sample, shape (n,), in the plane; its rotation matrices, shape (n, 3, 3), in 3-D.
    grasp_points : array_like, shape (n_grasps, dim)
        Each grasp point r_i^0 in the object's frame.

    Returns
    -------
    ndarray, shape (n, pose_size, dim * n_grasps)
        G(t) with G @ f the forces' net wrench about the object's CM: the blocks [[1], [skew(r_i)]] with r_i = R r_i^0,
        in the plane the rows (x, y, n_z); :func:`micbench.controllers.base.grasp_matrix` of force-only grasps, sample
        by sample (a test holds them together).
    """
    points = np.asarray(grasp_points, float)
    orientations = np.asarray(orientations, float)
    n, dim = len(orientations), points.shape[1]
    if dim == 2:
        c, s = np.cos(orientations)[:, None], np.sin(orientations)[:, None]
        rx, ry = c * points[:, 0] - s * points[:, 1], s * points[:, 0] + c * points[:, 1]  # (n, n_grasps)
        G = np.zeros((n, 3, 2 * len(points)))
        G[:, 0, 0::2] = 1.0
        G[:, 1, 1::2] = 1.0
        G[:, 2, 0::2], G[:, 2, 1::2] = -ry, rx
        return G
    r = np.einsum("nij,gj->ngi", orientations, points)  # (n, n_grasps, 3)
    G = np.zeros((n, 6, 3 * len(points)))
    for g in range(len(points)):
        x, y, z = r[:, g, 0], r[:, g, 1], r[:, g, 2]
        G[:, :3, 3 * g:3 * g + 3] = np.eye(3)
        zero = np.zeros(n)
        G[:, 3:, 3 * g:3 * g + 3] = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                                              np.stack([-y, x, zero], -1)], -2)
    return G


def internal_forces(forces, G):
    """|(I - G^+ G) f| at each sample: the part of the stacked grasp forces ``f`` (n, dim * n_grasps) in the null space
    of ``G`` (n, rows, dim * n_grasps), the forces that squeeze the object and move nothing (G^+ Moore-Penrose)."""
    projector = np.eye(G.shape[2]) - np.linalg.pinv(G) @ G
    return np.linalg.norm(np.einsum("nij,nj->ni", projector, forces), axis=1)


@_metric("internal_force_rms / internal_force_peak", "N",
         "the grasp forces' internal (squeeze) part: |(I - G^+ G) f| with f the end-effectors' forces on the object stacked "
         "(fe<arm>_* columns; a rigid grasp's moment is not part of it) and G the grasp matrix of their force columns at the "
         "measured object pose (Eq. 7, G^+ its Moore-Penrose pseudo-inverse), RMS over the run and max; two grasps pressing "
         "toward each other with F along the line between them give sqrt(2) F (none: fewer than two grasps)",
         better="lower", summary=Shown(9, "squeeze RMS (N)", "internal_force_rms"))
def _internal_force(r):
    s, scn = r.signals, r.scenario
    n_arms = r.extras["n_arms"]
    if n_arms < 2:
        return {"internal_force_rms": None, "internal_force_peak": None}
    points = [scn.object.grasp_points[g.point - 1] for g in scn.grasp_of_arm]
    axes = ("x", "y") if "obj_theta" in s else ("x", "y", "z")
    forces = np.column_stack([s[f"fe{a + 1}_{c}"] for a in range(n_arms) for c in axes])
    orientation = s["obj_theta"] if "obj_theta" in s else _rotations(s, "obj_")
    with np.errstate(invalid="ignore"):  # (a blank run of NaN has NaN forces: NaN, as every metric gives it)
        squeeze = internal_forces(forces, force_grasp_matrices(orientation, points)) if np.isfinite(forces).all() else np.full(len(forces), np.nan)
    return {"internal_force_rms": _rms(squeeze), "internal_force_peak": float(np.max(squeeze))}


@_metric("base_rotation_peak / base_rate_peak / base_displacement_peak", "rad, rad/s, m",
         "a moving base (free_flying, free_floating): max over the run of the angle it has turned from its pose at the first "
         "sample (|theta - theta_0| in the plane, the angle of R R_0^T in 3-D), of its angular speed |omega| "
         "(base_angular_speed), and of the distance |p - p_0| its origin has moved (none: a fixed base)", better="lower",
         summary=Shown(11, "base moved (m)", "base_displacement_peak"))
def _base_disturbance(r):
    s = r.signals
    if "base_x" not in s:
        return {"base_rotation_peak": None, "base_rate_peak": None, "base_displacement_peak": None}
    position = np.column_stack([s[f"base_{c}"] for c in ("x", "y", "z") if f"base_{c}" in s])
    if "base_theta" in s:
        theta = np.asarray(s["base_theta"], float)
        turned = np.abs(np.arctan2(np.sin(theta - theta[0]), np.cos(theta - theta[0])))
    else:
        R = _rotations(s, "base_")
        turned = _rotation_angles(R @ R[0].T)
    return {"base_rotation_peak": float(np.max(turned)), "base_rate_peak": float(np.max(s["base_angular_speed"])),
            "base_displacement_peak": float(np.max(np.linalg.norm(position - position[0], axis=1)))}


@_metric("momentum_drift_linear / momentum_drift_angular", "-",
         "where the total momentum is conserved (a free-floating base, no external wrench, no gravity, no inertial-frame RCC) "
         "and over the samples before first contact: max |p(t) - p(0)| (angular: |L(t) - L(0)|) of the plant's total momentum, "
         "divided by the largest over those samples of the sum of the bodies' own momentum magnitudes (angular: about the "
         "system's CM; the record's momentum_scale_* columns), i.e. relative to the momentum the bodies exchange, which is "
         "not zero when the total starts at zero (none: not conserved, fewer than 2 samples before contact, or nothing moves)",
         better="lower")
def _momentum_drift(r):
    s = r.signals
    none = {"momentum_drift_linear": None, "momentum_drift_angular": None}
    if "momentum_x" not in s:
        return none
    i = _first_contact_index(s)
    window = slice(0, len(s["t"]) if i is None else i)
    linear = np.column_stack([s[f"momentum_{c}"][window] for c in ("x", "y", "z") if f"momentum_{c}" in s])
    angular = np.column_stack([s[c][window] for c in ("momentum_n", "momentum_nx", "momentum_ny", "momentum_nz") if c in s])
    if len(linear) < 2:
        return none
    out = {}
    for name, h, scale in (("momentum_drift_linear", linear, s["momentum_scale_linear"][window]),
                           ("momentum_drift_angular", angular, s["momentum_scale_angular"][window])):
        peak = float(np.max(scale))
        out[name] = float(np.max(np.linalg.norm(h - h[0], axis=1)) / peak) if peak > 0 else None
    return out


@_metric("contact_losses / lasting_contact_time", "-, s",
         "after first contact, how many times contact is lost (a sample with no wall pushing on the object after one with "
         "contact), and the time from which contact lasts to the end of the run (the first sample of the last contact "
         "interval); none: no contact, and the time none where the run ends out of contact",
         better={"contact_losses": "lower"}, summary=Shown(10, "contact losses", "contact_losses"))
def _contact_losses(r):
    s = r.signals
    contact = _contact_mask(s)
    if not contact.any():
        return {"contact_losses": None, "lasting_contact_time": None}
    losses = int(np.count_nonzero(contact[:-1] & ~contact[1:]))
    lasting = None
    if contact[-1]:
        out_of_contact = np.flatnonzero(~contact)
        lasting = float(s["t"][out_of_contact[-1] + 1 if len(out_of_contact) else 0])
    return {"contact_losses": losses, "lasting_contact_time": lasting}


@_metric("controller_time_median / controller_time_p99", "s",
         "wall-clock time of the controller's step per control sample (the law, from the measurement to the command, as "
         "either engine timed it: extras controller_times), median and 99th percentile over the run's samples; it depends "
         "on the machine, so it is not gated", better="lower", gated=False)
def _controller_time(r):
    times = r.extras.get("controller_times")
    if times is None or not len(times):
        return {"controller_time_median": None, "controller_time_p99": None}
    times = np.asarray(times, float)
    return {"controller_time_median": float(np.median(times)), "controller_time_p99": float(np.percentile(times, 99))}


# what a study adds to a run's metrics (micbench compare's workers, studies/tasks.py), declared here with the rest
_declare("stable / spectral_radius", "-",
         "micbench compare's runs: the verdict (stable, marginal, unstable; or why not analysed) of the sampled closed loop "
         "linearised at the run's last sample, and its spectral radius (micbench stability)",
         better={"spectral_radius": "lower"},
         summary=(Shown(7, "linearised", "stable"), Shown(8, "spectral radius", "spectral_radius")))


# -- views of the declarations ---------------------------------------------------------------------------------------
def _shown(where):
    """``((label, metric), ...)`` of every declared column of a table (``where``: "overview" or "summary"), in column order."""
    columns = [(s.column, s.label, s.metric or m.names[0]) for m in METRICS for s in getattr(m, where)]
    return tuple((label, name) for _, label, name in sorted(columns))


def _named(select):
    return tuple(n for m in METRICS for n in m.names if select(m, n))


#: Which value of a metric is better, ``{name or pattern: "lower" | "higher" | "closer_to_zero" | None}``: each
#: declaration's ``better`` (``micbench.studies.compare.BETTER`` is this)
BETTER = {name: d.better for name, d in declared_names().items()}

#: the metrics the step-convergence test and a result's summary use (declared ``headline``)
HEADLINE_METRICS = _named(lambda m, n: m.headline is True or (isinstance(m.headline, tuple) and n in m.headline))

#: the overview's headline metrics, (label, metric), in column order: what ``micbench compare`` puts first, and a
#: result's HTML view in a notebook; the two that compare a run with the target impedance say so in their labels
OVERVIEW_METRICS = _shown("overview")

#: the committed summary tables' metric columns, (metric, header), in column order (micbench.output.tables)
SUMMARY_METRICS = tuple((name, label) for label, name in _shown("summary"))

#: metrics that depend on the machine, not on the physics (declared ``gated=False``: left out of the gate, the
#: determinism checks and the comparison's CSV and Markdown tables)
TIMING_METRICS = _named(lambda m, n: not m.gated)
