"""The pieces of one control sample, shared by the planar and the spatial loop and by the stability analysis.

At each sample t_k (assumption A3 of the paper scenario): :func:`sense` reads
the sensors with the held command still acting; :func:`control_sample` asks
the controller for the new command and clips it to the actuator limits
(:func:`guarded_sample` turns a controller's failure into the run's stop);
:func:`integrate_sample` integrates the plant over one control period under
the held command; :func:`divergence` says why a run stops.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass

import numpy as np

from micbench.controllers import controller_label, make_controller
from micbench.controllers.base import Measurement
from micbench.errors import ControllerError, NumericalError, PluginError, one_line
from micbench.interrupts import plugin_raised
from micbench.plant.model import ObjectModel, RobotModel

__all__ = ["sense", "control_sample", "control_law", "guarded", "guarded_sample", "integrate_sample", "divergence", "ControlSample", "build_controller",
           "controller_for_run", "UnbuiltController"]


def _rk_step(plant, q, v, u, h, k1, method, wrench=None):
    """One fixed step of the plant ODE (qdot = v, vdot = qdd(q, v, u))."""
    if wrench is None:
        acc = plant.acceleration
    else:  # (an analysis's port input, held over the step as the command is)
        def acc(q, v, u):
            return plant.acceleration(q, v, u, wrench)
    if method == "euler":  # semi-implicit (symplectic) Euler
        v1 = v + h * k1
        return q + h * v1, v1
    if method == "rk2":  # explicit midpoint
        qm, vm = q + 0.5 * h * v, v + 0.5 * h * k1
        return q + h * vm, v + h * acc(qm, vm, u)
    # classical RK4 on (q, v); the stage rates of q are the stage velocities
    hh = 0.5 * h
    v2 = v + hh * k1
    a2 = acc(q + hh * v, v2, u)
    v3 = v + hh * a2
    a3 = acc(q + hh * v2, v3, u)
    v4 = v + h * a3
    a4 = acc(q + h * v3, v4, u)
    q_new = q + (h / 6.0) * (v + 2.0 * (v2 + v3) + v4)
    v_new = v + (h / 6.0) * (k1 + 2.0 * (a2 + a3) + a4)
    return q_new, v_new


@dataclass
class ControlSample:
    """What one control sample computed (see :func:`control_sample`)."""

    sensed: object  # PlantEvaluation under the held command (what the sensors read)
    after: object   # PlantEvaluation under the new command (its qdd is RK's first stage)
    measurement: Measurement
    x: np.ndarray
    xd: np.ndarray
    u_cmd: np.ndarray
    u: np.ndarray
    state: np.ndarray
    info: dict


def build_controller(scenario, controller, *, source=None):
    """The controller ``controller`` for ``scenario``, its models built from what it believes (``model_error``)."""
    believed = scenario.controller_model_scenario()
    if believed is scenario:
        models = {}
    else:
        models = {"robot_model": RobotModel(believed, source=source), "object_model": ObjectModel(believed)}
    return make_controller(controller, scenario, source=source, **models)


def sense(plant, sensors, t, q, v, u_held, wrench=None):
    """The sensors' reading at sample ``t`` (assumption A3: taken with the held command acting).

    Returns ``(prepared, sensed, x_obj, xd_obj, measurement)``: the plant's
    prepared terms at ``(q, v)``, its evaluation under ``u_held``, the
    object's true pose and rate, and the controller's :class:`Measurement`.
    ``wrench``: an analysis's external wrench at a port
    (:class:`~micbench.plant.PortWrench`), acting from this sample on.
    """
    prepared = plant.prepare(q, v, wrench)
    sensed = plant.solve(prepared, u_held)
    x_obj, xd_obj = plant.object_pose(q, v)
    robot = plant._robot_index  # (a slice: copied, as fancy indexing would)
    meas = sensors.read(Measurement(t, q[robot].copy(), v[robot].copy(), x_obj, xd_obj, tuple(sensed.grasp_forces),
                                    sensed.contact_force))
    return prepared, sensed, x_obj, xd_obj, meas


def control_sample(plant, ctrl, sensors, t, q, v, state, u_held, wrench=None):
    """One sample of the loop (assumption A3): sense under the held command, compute, clip.

    ``state`` None asks the controller for its initial state first.

    Raises
    ------
    ControllerError
        When the command is not of the plant's shape or not finite (or the
        controller raises it).
    """
    prepared, sensed, x_obj, xd_obj, meas = sense(plant, sensors, t, q, v, u_held, wrench)
    u_cmd, state, info = control_law(ctrl, t, meas, state, plant.nu, plant.geometry.pose_size)
    u = plant.clip(u_cmd)
    after = plant.solve(prepared, u)  # acceleration just after the new command (RK's first stage)
    return ControlSample(sensed, after, meas, x_obj, xd_obj, u_cmd, u, np.asarray(state), info)


def control_law(ctrl, t, measurement, state, nu, pose_size):
    """The controller's part of a sample: ``(u_cmd, state, info)`` from its ``step``, checked.

    ``state`` None asks the controller for its initial state first. The
    command must be finite and of shape ``(nu,)``; ``info`` is checked by
    :func:`_checked_info`. The Python loop and the compiled plant (for a law
    the compiled engine does not mirror) both call this.
    """
    # each call reads its own copy: what the controller writes into the arrays it is given never reaches the record,
    # the sensors' delay line, the plant or its next call (both engines hand it the same copies)
    if state is None:
        state = ctrl.initial_state(_private_copy(measurement))
    u_cmd, state, info = ctrl.step(t, _private_copy(measurement), state)
    u_cmd = np.asarray(u_cmd, float)
    if u_cmd.shape != (nu,):
        name = _label(ctrl)
        raise ControllerError(f"{name} returned a command of shape {u_cmd.shape} (expected ({nu},))")
    if not np.isfinite(u_cmd).all():
        name = _label(ctrl)
        raise NumericalError(f"{name} returned a non-finite command (a singular matrix in its model?)")
    return u_cmd, state, _checked_info(ctrl, info, pose_size)


def _label(ctrl):
    """The controller's label in a message: its registered name, else ``module:Class`` (never a built-in's it inherits)."""
    return ctrl.name if isinstance(ctrl, UnbuiltController) else controller_label(ctrl)


def _private_copy(m):
    """A :class:`Measurement` whose arrays are copies of ``m``'s (a controller may write into what it is given)."""
    return Measurement(m.t, m.q.copy(), m.v.copy(), m.x.copy(), m.xd.copy(), tuple(f.copy() for f in m.grasp_forces),
                       m.true_contact_force.copy())


def _checked_info(ctrl, info, size):
    """The controller's ``info`` with a ``contact_force_estimate`` of the pose's size: a law without an estimate may
    leave it out or give NaN of any size (one written for both spaces need not size it)."""
    if not isinstance(info, dict):
        raise ControllerError(f"{_label(ctrl)} returned info of type {type(info).__name__} (expected a dict)")
    estimate = info.get("contact_force_estimate")
    if type(estimate) is np.ndarray and estimate.shape == (size,):  # (the built-in laws': checked at no cost)
        return info
    if estimate is not None:
        estimate = np.asarray(estimate, float)
        if estimate.shape == (size,):
            return info
        if estimate.size and np.isnan(estimate).all():
            estimate = None
        else:
            raise ControllerError(f"{_label(ctrl)} returned a contact_force_estimate of shape "
                                  f"{estimate.shape} (expected ({size},), or NaN where it has none)")
    return {**info, "contact_force_estimate": np.full(size, np.nan)}


def guarded_sample(plant, ctrl, sensors, t, q, v, state, u_held):
    """:func:`control_sample`, or the run's stop: ``(sample, "ok", "", "")``, ``(None, "diverged", message, "")``
    for a numerical failure (a singular J_C, a non-finite command), ``(None, "failed", message, traceback)`` for a
    controller that cannot act on the plant or a plug-in whose code raised (its traceback, else "")."""
    return guarded(ctrl, t, control_sample, plant, ctrl, sensors, t, q, v, state, u_held)


def guarded(ctrl, t, call, *args):
    """``(call(*args), "ok", "", "")``, or the run's stop at sample ``t`` when the controller's part of it raised
    (see :func:`guarded_sample`): one mapping of failures to statuses for every loop."""
    try:
        return call(*args), "ok", "", ""
    except (NumericalError, np.linalg.LinAlgError) as exc:  # a numerical failure: the run diverged here
        return None, "diverged", f"diverged at t = {t:.3f} s: {exc}", ""
    except (ControllerError, ValueError) as exc:
        return None, "failed", f"controller failed at t = {t:.3f} s: {exc}", getattr(ctrl, "traceback", "")
    except BaseException as exc:
        # a plug-in's own bug (SystemExit and a KeyboardInterrupt no signal sent included) fails its run honestly;
        # in micbench's own controllers it is micbench's bug, and a real Ctrl-C stops the run
        if _is_builtin(ctrl) or not plugin_raised(exc):
            raise

        detail = one_line(exc, 200)
        return (None, "failed", f"controller failed at t = {t:.3f} s: it raised {type(exc).__name__}" + (f": {detail}" if detail else ""),
                traceback.format_exc())


def _is_builtin(ctrl):
    return type(ctrl).__module__.split(".")[0] == "micbench" and not isinstance(ctrl, UnbuiltController)


class UnbuiltController:
    """Stands in for a plug-in whose own code raised while it was built: its run fails at the first sample, with the reason."""

    uses_estimator = False

    def __init__(self, name, reason, traceback=""):
        self.name, self.reason, self.traceback = name, reason, traceback

    def initial_state(self, measurement):
        raise ControllerError(self.reason)

    def step(self, t, measurement, state):
        raise ControllerError(self.reason)


def controller_for_run(scenario, controller, *, source=None):
    """:func:`build_controller`, or, when a plug-in's own code raises while it is built (:class:`PluginError`),
    a stand-in whose run is "failed" with that reason: a result with files, not a crash."""
    try:
        return build_controller(scenario, controller, source=source)
    except PluginError as exc:
        return UnbuiltController(controller, str(exc), getattr(exc, "traceback", ""))


def divergence(sim, k, q, v, constraint_error):
    """Why the run stops after integrating sample ``k`` to ``k + 1`` (the message), or ``""``.

    A non-finite state or a rate above ``divergence_speed``; an exact
    grasp's violation at sample ``k`` above ``divergence_drift``.
    """
    if not (np.isfinite(q).all() and np.isfinite(v).all()) or np.maximum.reduce(np.abs(v)) > sim.divergence_speed:
        return f"diverged at t = {(k + 1) * sim.control_period:.3f} s (a rate exceeded {sim.divergence_speed:g} or became non-finite)"
    if constraint_error > sim.divergence_drift:
        return (f"diverged at t = {k * sim.control_period:.3f} s (the exact grasps drifted {constraint_error:.3g} m, "
                f"beyond divergence_drift = {sim.divergence_drift:g} m)")
    return ""


def integrate_sample(plant, sim, q, v, u, qdd0, wrench=None):
    """Integrate the plant over one control period under the held command ``u`` (and ``wrench``, as :func:`sense`).

    ``qdd0`` is the acceleration at ``(q, v, u)`` (the first stage).
    """
    k1 = qdd0
    for s in range(sim.substeps):
        if s:
            k1 = plant.acceleration(q, v, u, wrench)
        q, v = _rk_step(plant, q, v, u, sim.step, k1, sim.integrator, wrench)
    return q, v
