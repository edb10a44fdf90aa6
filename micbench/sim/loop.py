"""The simulator: joins a plant and a controller, sampled with a zero-order hold.

At each sample t_k (assumption A3 of the paper scenario):

1. the sensors are read with the previous, held command still acting
   (joint and object state, the pin's constraint force, the RCC force);
2. the controller computes the new command from them; the plant's actuator
   limits clip it;
3. the plant is integrated to t_(k+1) with a fixed-step method
   (``simulation.integrator``, ``simulation.step``) under the held command.

A run is a result, not a crash. It has ``status`` "diverged" (and the time
and the reason) when:

- the state becomes non-finite;
- a rate exceeds ``simulation.divergence_speed``;
- an exact grasp drifts beyond ``simulation.divergence_drift``;
- or the controller meets a numerical failure (a singular J_C or Euler-angle
  matrix, a non-finite command: :class:`~micbench.errors.NumericalError`).

Its status is "failed" when the controller cannot act on the plant at all
(e.g. J_C not square). Metrics cover the samples up to the stop.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from micbench.controllers import builtin_base
from micbench.controllers.base import Measurement
from micbench.engine import compiled as compiled_engine
from micbench.errors import ControllerError, EngineError, NumericalError, one_line, shown
from micbench.plant.plant import Plant
from micbench.scenario.schema import Scenario
from micbench.sim.arguments import ControllerChoice, target_impedance
from micbench.sim.memory import DEFAULT_MAX_MEMORY, check_memory
from micbench.sim.records import make_record
from micbench.sim.result import SimulationResult
from micbench.sim.sensors import SensorModel
from micbench.sim.steps import UnbuiltController, control_law, divergence, guarded, guarded_sample, integrate_sample, sense

__all__ = ["simulate"]

def simulate(scenario, controller="mic", *, controller_obj=None, progress=None, source=None, engine="auto",
             max_memory=DEFAULT_MAX_MEMORY):
    """Run one scenario with one controller.

    Parameters
    ----------
    scenario : Scenario
        Loaded by :func:`~micbench.scenario.load_scenario` (a file path
        is refused, pointing there); changed with
        :meth:`~micbench.scenario.schema.Scenario.with_overrides`.
    controller : str, Controller subclass or Controller
        A registered name, ``"module:Class"``, a
        :class:`~micbench.controllers.base.Controller` subclass (built for
        ``scenario`` as a name is) or a built controller
        (:class:`~micbench.sim.arguments.ControllerChoice`).
    controller_obj : Controller, optional
        An already built controller (overrides ``controller``).
    progress : callable, optional
        Called as ``progress(k, n_samples)`` every 100 samples.
    engine : {"auto", "compiled", "python"}
        Which loop runs it. ``"compiled"`` is the C++ loop of
        :mod:`micbench.engine.compiled` (planar and 3-D scenarios): the plant, the
        integrator and, for the built-in controllers and estimators, the
        law in C++; any other controller's ``step`` is called from it once
        per control sample. ``"python"`` is the loop below, which runs
        everything; ``"auto"`` the compiled one where it can. The result's
        ``extras["engine"]`` says which loop ran, ``extras["control_law"]``
        whether the law ran in C++ ("compiled") or in Python.
    max_memory : int or None
        The memory budget of the run's time series, bytes (default
        :data:`~micbench.sim.memory.DEFAULT_MAX_MEMORY`, 4 GiB; None: only
        the machine's limits). A run whose
        :func:`~micbench.sim.memory.memory_estimate` exceeds
        :func:`~micbench.sim.memory.memory_bound` is refused before it starts.

    Returns
    -------
    SimulationResult

    Raises
    ------
    MemoryBudgetError
        The run's time series would not fit (the estimate and the bound in the message).
    TypeError
        ``scenario`` is not a :class:`~micbench.scenario.schema.Scenario`, or ``controller`` none of the above.
    ControllerError
        The controller's declared target impedance is malformed (:func:`~micbench.sim.arguments.target_impedance`).
    EngineError
        An unknown ``engine``, or ``engine="compiled"`` where the compiled
        engine cannot run the scenario or is not built (the message says why).

    Notes
    -----
    Floating-point warnings raised during the run (numpy's overflow, invalid
    value, division by zero) do not reach the terminal: they are the run's
    ``extras["warnings"]`` (each message once), and the reason of a run that
    stops is followed by the first of them.

    The impedance residuals (``imp_res_*``) and the metrics that compare the
    run with the target impedance are measured against the target the
    controller declares (``Controller.target_impedance``, the scenario's by
    default), recorded as ``extras["target_impedance"]``.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        result = _simulate(scenario, controller, controller_obj=controller_obj, progress=progress, source=source, engine=engine,
                           max_memory=max_memory)
    seen = []
    for w in caught:
        text = f"{w.category.__name__}: {w.message}"
        if issubclass(w.category, RuntimeWarning) and text not in seen:
            seen.append(text)
        elif not issubclass(w.category, RuntimeWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)  # (not ours to keep)
    if seen:
        result.extras["warnings"] = seen
        if result.status != "ok":
            result.message += f" (numpy warned: {one_line(seen[0], 120)})"
    return result


def _simulate(scenario, controller, *, controller_obj, progress, source, engine, max_memory):
    if not isinstance(scenario, Scenario):
        hint = " (load a file with micbench.load_scenario(path))" if isinstance(scenario, (str, os.PathLike)) else ""
        raise TypeError(f"simulate: scenario must be a micbench Scenario, got {type(scenario).__name__} {shown(scenario)}{hint}")
    choice = ControllerChoice(controller, controller_obj)
    if engine not in ("auto", "compiled", "python"):
        raise EngineError(f"engine must be one of auto, compiled, python, got {engine!r}")
    plant = Plant(scenario, source=source)
    plant.check_initial_grasps(source=source)
    check_memory(scenario, max_memory, plant=plant, source=source)
    # the label of results and messages: the name asked for, or the class that runs (a subclass of a built-in is not it)
    ctrl, name = choice.build(scenario, source=source)
    target = target_impedance(ctrl, scenario)
    sensors = SensorModel(scenario.sensors, scenario.simulation.control_rate, scenario.seed)
    cls = type(ctrl)
    identity = {} if isinstance(ctrl, UnbuiltController) else {"controller_class": f"{cls.__module__}:{cls.__qualname__}",
                                                      "controller_base": builtin_base(cls)}
    identity["target_impedance"] = target
    sim = scenario.simulation
    N = sim.samples
    n = N + 1
    record = make_record(scenario, plant, n, target=(target["M_d"], target["K_d"], target["K_p"]))
    compiled, engine_note = None, ""
    if engine != "python":
        engine_note = compiled_engine.unavailable_reason() or compiled_engine.plant_unsupported_reason(plant)
        if engine_note and engine == "compiled":
            raise EngineError(f"engine compiled cannot run {scenario.name} with {name}: {engine_note}; use engine auto or python")
        if not engine_note:
            law_note = compiled_engine.unsupported_reason(plant, ctrl)
            compiled = _run_compiled(plant, ctrl, sensors, scenario, record, progress, python_law=bool(law_note))
            if compiled is None:  # the controller cannot act on the plant: the Python loop reports it
                engine_note = "the first sample failed; the Python engine reports why"
            elif law_note:
                engine_note = f"the control law ran in Python, called once per control sample ({law_note})"
    if compiled is not None:
        m = record.from_engine(compiled, plant)
        wall_time = time.perf_counter() - compiled["start"]  # from the compiled engine's set-up to the finished record
        timing = {**compiled["timing"], "outside_loop": wall_time - compiled["timing"]["loop"]}  # the loop's parts, and around it
        state = compiled["controller_state"]
        return _result(scenario, plant, name, compiled["status"], compiled["message"], record.finish(m), wall_time, m - 1,
                       np.array(compiled["final_q"]), np.array(compiled["final_v"]), None if state is None else np.array(state),
                       np.array(compiled["sensor_state"]) if "sensor_state" in compiled else None, np.array(compiled["u_held"]),
                       record, engine="compiled", control_law=compiled["control_law"], engine_note=engine_note,
                       engine_timing=timing, controller_times=np.asarray(compiled["controller_times"], float), **identity,
                       **({"traceback": compiled["traceback"]} if compiled.get("traceback") else {}))

    q, v = plant.initial_state()
    u_held = np.zeros(plant.nu)  # before t = 0 nothing is commanded
    wall_start = time.perf_counter()
    clock = _StepClock(ctrl)
    try:
        status, message, failure_trace, k_done, q, v, state, state_in, sensor_in, u_held = _python_loop(
            plant, ctrl, sensors, sim, record, progress, q, v, u_held)
    finally:
        clock.stop()
    signals = record.finish(k_done + 1)
    wall_time = time.perf_counter() - wall_start
    return _result(scenario, plant, name, status, message, signals, wall_time, k_done, q, v,
                   None if state_in is None else np.array(state_in),
                   sensors.get_state(sensor_in) if sensors.delay and k_done > 0 else None, u_held, record,
                   engine="python", control_law="python", engine_note=engine_note, controller_times=clock.times(k_done + 1),
                   **identity, **({"traceback": failure_trace} if failure_trace else {}))


def _python_loop(plant, ctrl, sensors, sim, record, progress, q, v, u_held):
    """The Python engine's samples: returns (status, message, failure traceback, last sample done, q, v, the
    controller's state after and before the last sample, the sensors' delay line before it, the held command)."""
    N = sim.samples
    n = N + 1
    state = state_in = sensor_in = None
    status, message, failure_trace = "ok", "", ""
    k_done = -1
    for k in range(n):
        t = k / sim.control_rate  # exact decimal sample times (k * T accumulates 1e-16 noise)
        state_in = state  # the loop's state at t_k: (q, v, controller state, held command[, sensor delay line])
        if sensors.delay:
            sensor_in = sensors.snapshot()  # flattened once, after the loop
        step, status, message, failure_trace = guarded_sample(plant, ctrl, sensors, t, q, v, state, u_held)
        if step is None:
            break
        record.sample(k, t, q, v, step)  # the plant's truth at t_k and what was commanded
        u, state = step.u, step.state
        k_done = k
        if progress is not None and k % 100 == 0:
            progress(k, n)
        if k == N:
            break
        # -- integrate to the next sample under the held command -----------------
        q, v = integrate_sample(plant, sim, q, v, u, step.after.qdd)
        message = divergence(sim, k, q, v, step.sensed.constraint_error)
        reason = "" if message else plant.coordinate_singularity(q)
        if reason:
            message = f"diverged at t = {(k + 1) * sim.control_period:.3f} s: {reason}"
        if message:
            status = "diverged"
            break
        u_held = u
    return status, message, failure_trace, k_done, q, v, state, state_in, sensor_in, u_held


class _StepClock:
    """The wall-clock time of each call of the controller's ``step`` in the Python loop (the metrics'
    ``controller_time_*``; the compiled engine times its law itself): the instance's ``step`` is shadowed by a timed
    call of it for the run and restored after. A controller that refuses the attribute (``__slots__``, a frozen
    ``__setattr__``) runs untimed."""

    def __init__(self, ctrl):
        self.ctrl, self.elapsed = ctrl, []
        step, elapsed, clock = ctrl.step, self.elapsed, time.perf_counter

        def timed(t, measurement, state):
            start = clock()
            try:
                return step(t, measurement, state)
            finally:
                elapsed.append(clock() - start)

        try:
            ctrl.step = timed
            self.installed = True
        except (AttributeError, TypeError):
            self.installed = False

    def stop(self):
        if self.installed:
            del self.ctrl.step

    def times(self, m):
        """The first ``m`` samples' times, s (None where the controller ran untimed)."""
        return np.asarray(self.elapsed[:m], float) if self.installed else None


def _result(scenario, plant, name, status, message, signals, wall_time, k_done, q, v, controller_state, sensor_state, u_held,
            record, **engine):
    """The :class:`SimulationResult` of either engine's loop (``engine``: its extras ``engine``, ``engine_note``...)."""
    sim = scenario.simulation
    return SimulationResult(scenario=scenario, controller=name, status=status, message=message, signals=signals,
                            wall_time=wall_time, simulated_time=max(k_done, 0) * sim.control_period,
                            extras={"final_state": (q.copy(), v.copy()), "space": scenario.space,
                                    "loop_state": {"t": k_done / sim.control_rate, "q": q.copy(), "v": v.copy(),
                                                   "controller_state": controller_state, "sensor_state": sensor_state,
                                                   "u_held": u_held.copy()},
                                    "tau_names": record.tau_names, "cmd_names": record.cmd_names,
                                    "limits": plant.command_limit.copy(), "n_arms": record.n_arms, **engine})


def _run_compiled(plant, ctrl, sensors, scenario, record, progress=None, *, python_law=False):
    """Run the loop on the compiled engine (:func:`micbench.engine.compiled.run`).

    ``python_law``: the compiled plant and integrator with the controller's
    own ``step`` called once per control sample (:class:`_PythonLaw`);
    otherwise the law the engine mirrors in C++. Returns ``None`` when the
    first sample's built-in controller cannot act on the plant (J_C not
    square, ...): the Python engine then reports that failure the way it
    always does (a Python law reports its own, as the Python loop would).
    Otherwise a dict with the records as arrays (see :func:`simulate`, which
    turns them into its columns), the loop's own ``timing``, ``start``
    (``time.perf_counter()`` at the start of the set-up here: the run's wall
    time counts from it) and ``control_law``.
    """
    start = time.perf_counter()
    sim = scenario.simulation
    q0, v0 = plant.initial_state()
    # the first sample's measurement, as control_sample takes it (nothing commanded before t = 0); it draws the
    # first row of the sensors' noise, which noise_table draws again from the seed for the engine
    _, _, x0, _, meas = sense(plant, sensors, 0.0, q0, v0, np.zeros(plant.nu))
    n = sim.samples + 1
    sensor_spec = {"ideal": bool(sensors.ideal), "delay": int(sensors.delay), "pose_bias": sensors.pose_bias,
                   "pose_noise": sensors.pose_noise, "rate_noise": sensors.rate_noise,
                   "wrench_bias": sensors.wrench_bias, "wrench_noise": float(sensors.spec.wrench_noise),
                   "normals": np.zeros((0, 0))}
    if not sensors.ideal:  # every draw of the run up front, in SensorModel.read's order
        sensor_spec["normals"] = sensors.noise_table(n, 2 * len(x0) + sum(len(f) for f in meas.grasp_forces))
    loop = {"samples": int(sim.samples), "control_rate": float(sim.control_rate), "step": float(sim.step),
            "substeps": int(sim.substeps), "integrator": sim.integrator, "divergence_speed": float(sim.divergence_speed),
            "divergence_drift": float(sim.divergence_drift), "control_period": float(sim.control_period),
            "q0": q0, "v0": v0, "sensors": sensor_spec, "x0": x0}
    if scenario.space != "planar":  # (the engine logs the 3-D record's rows itself)
        loop["record"] = record.engine_spec(n)
    if python_law:
        law = _PythonLaw(ctrl, plant)
        out = compiled_engine.run(plant, ctrl, {**loop, "controller_state0": np.zeros(0)}, progress, law=law)
        out.update(start=start, control_law="python", controller_state=law.state_in, traceback=law.traceback)
        return out
    try:
        state0 = np.asarray(ctrl.initial_state(meas), float)
        ctrl.robot.update(meas.q, meas.v)
        ctrl.task_jacobian(0.0, meas.q)
    except (ControllerError, NumericalError, ValueError, np.linalg.LinAlgError):
        return None
    out = compiled_engine.run(plant, ctrl, {**loop, "controller_state0": state0}, progress)
    out.update(start=start, control_law="compiled")
    return out


class _PythonLaw:
    """A controller's ``step`` as the compiled plant calls it once per control sample (``law`` of
    :func:`micbench.engine.compiled.run`): the Python loop's :func:`control_law` and failure mapping
    (:func:`guarded`), on what the controller reads; the controller's state is kept here."""

    def __init__(self, ctrl, plant):
        self.ctrl, self.nu, self.pose_size = ctrl, plant.nu, plant.geometry.pose_size
        self.state = self.state_in = None  # (the state at the start of the last sample begun, as the Python loop's)
        self.traceback = ""

    def __call__(self, k, t, q, v, x, xd, grasp_forces, contact_force):
        meas = Measurement(t, q, v, x, xd, tuple(grasp_forces), contact_force)
        self.state_in = self.state
        out, status, message, self.traceback = guarded(self.ctrl, t, control_law, self.ctrl, t, meas, self.state, self.nu,
                                                       self.pose_size)
        if out is None:
            return status, message, None, None
        u_cmd, self.state, info = out
        return "ok", "", u_cmd, info["contact_force_estimate"]
