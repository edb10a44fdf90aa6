"""Metrics: every number micbench reports about a run, documented in one place.

Each metric is a named function of a :class:`~micbench.sim.SimulationResult`
with a unit and a definition (:data:`METRICS`). Per-arm and per-joint metrics
are expanded with the arm and joint numbers (``rms_ee_error_1``,
``saturation_fraction_tau_1_2``). Conventions: errors are desired minus
actual (the paper's e); f_c is the walls' force on the object; RMS is over
all control samples of the run; "the end" is the last sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from micbench.sim.records import impedance_residuals

__all__ = ["Metric", "METRICS", "compute_metrics", "metrics_markdown", "HEADLINE_METRICS", "IMPACT_WINDOW"]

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


def _impedance(r):
    imp = r.scenario.impedance
    return np.asarray(imp.M_d), np.asarray(imp.K_d), np.asarray(imp.K_p)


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
         "RMS over samples of |M_d edd + K_d ed + K_p e + F_c| (Eq. 8/22) with the true F_c and the plant's "
         "acceleration just after each new command; end-effectors use their controlled coordinates and the force part of F_c; "
         "the base (when it moves) its pose error from the held pose and the full F_c (Eq. 18)")
def _residual(r):
    # each body's residual is in the record (micbench.sim.records.impedance_residuals, the one place it is computed)
    s = r.signals
    return {f"impedance_residual_rms_{b}": _rms(s[f"imp_res_{b}"]) for b in
            ["object", *(f"ee{a + 1}" for a in range(r.extras["n_arms"])), *(["base"] if "imp_res_base" in s else [])]}


@_metric("contact_force_error_rms", "N",
         "RMS, from first contact to the end, of |f_c - f_c,target|: the walls' force on the object against the force the "
         "target impedance prescribes for the object's motion, f_c,target = -(M_d edd + K_d ed + K_p e) in the position rows "
         "(Eq. 8; none: no contact)")
def _contact_force_error(r):
    s = r.signals
    i = _first_contact_index(s)
    if i is None:
        return {"contact_force_error_rms": None}
    M_d, K_d, K_p = _impedance(r)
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
