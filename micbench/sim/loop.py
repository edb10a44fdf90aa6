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

import time
import warnings

import numpy as np
import pinocchio as pin

from micbench.controllers.task import desired_ee_motion_table, grasp_offsets, make_trajectory, trajectory_table
from micbench.engine import compiled
from micbench.engine import compiled as fastloop
from micbench.errors import ControllerError, EngineError, NumericalError, one_line
from micbench.plant.model import _LWA, TASK_ROWS, wrap_angle
from micbench.plant.plant import Plant
from micbench.sim.result import SimulationResult
from micbench.sim.sensors import SensorModel
from micbench.sim.spatial_loop import simulate_spatial
from micbench.sim.steps import controller_for_run, divergence, guarded_sample, integrate_sample, sense

__all__ = ["simulate"]


def _log_desired(rec, columns, traj, grasp_points, offsets, n_arms):
    """Fill the error columns of the logged samples ``rec`` (in place) from the desired motion.

    In the loop the error columns hold the measured values (object pose, rate
    and acceleration; end-effector pose, rate and acceleration); here the
    desired motion at every sample time is evaluated at once and each
    error becomes desired - measured, elementwise, the same numbers as
    sample by sample.
    """
    n = len(rec)
    if n == 0:
        return
    col = columns.index
    x_des, xd_des, xdd_des = trajectory_table(traj, rec[:, 0])
    o, e, de, dde = (col(f"{pre}x") for pre in ("obj_", "err_", "derr_", "dderr_"))
    rec[:, e:e + 3] = x_des - rec[:, o:o + 3]
    rec[:, de:de + 3] = xd_des - rec[:, de:de + 3]
    rec[:, dde:dde + 3] = xdd_des - rec[:, dde:dde + 3]
    p_des, v_des, a_des = desired_ee_motion_table(x_des, xd_des, xdd_des, grasp_points, offsets)
    w = 3 * n_arms
    p, e, de, dde = (col(f"ee1_{pre}x") for pre in ("", "err_", "derr_", "dderr_"))
    ee_err = p_des - rec[:, p:p + w].reshape(n, n_arms, 3)
    ee_err[:, :, 2] = wrap_angle(ee_err[:, :, 2])
    rec[:, e:e + w] = ee_err.reshape(n, w)
    rec[:, de:de + w] = (v_des - rec[:, de:de + w].reshape(n, n_arms, 3)).reshape(n, w)
    rec[:, dde:dde + w] = (a_des - rec[:, dde:dde + w].reshape(n, n_arms, 3)).reshape(n, w)


def simulate(scenario, controller="mic", *, controller_obj=None, progress=None, source=None, engine="auto"):
    """Run one scenario with one controller.

    Parameters
    ----------
    scenario : Scenario
    controller : str
        A registered name or ``"module:Class"``.
    controller_obj : Controller, optional
        An already built controller (overrides ``controller``).
    progress : callable, optional
        Called as ``progress(k, n_samples)`` every 100 samples.
    engine : {"auto", "compiled", "python"}
        Which loop runs it. ``"compiled"`` is the C++ loop of
        :mod:`micbench.fastloop` (planar scenarios, the built-in
        controllers and estimators); ``"python"`` the loop below,
        which runs everything; ``"auto"`` the compiled one where it can.
        The result's ``extras["engine"]`` says which ran.

    Returns
    -------
    SimulationResult

    Raises
    ------
    EngineError
        An unknown ``engine``, or ``engine="compiled"`` where the compiled
        engine cannot run the scenario or is not built (the message says why).

    Notes
    -----
    Floating-point warnings raised during the run (numpy's overflow, invalid
    value, division by zero) do not reach the terminal: they are the run's
    ``extras["warnings"]`` (each message once), and the reason of a run that
    stops is followed by the first of them.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        result = _simulate(scenario, controller, controller_obj=controller_obj, progress=progress, source=source, engine=engine)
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


def _simulate(scenario, controller, *, controller_obj, progress, source, engine):
    if engine not in ("auto", "compiled", "python"):
        raise EngineError(f"engine must be one of auto, compiled, python, got {engine!r}")
    if getattr(scenario, "space", "planar") == "spatial":
        if engine == "compiled":
            raise EngineError(f"engine compiled cannot run {scenario.name}: it runs planar scenarios only; use engine auto or python")
        result = simulate_spatial(scenario, controller, controller_obj=controller_obj, progress=progress, source=source)
        result.extras.setdefault("engine", "python")
        result.extras.setdefault("engine_note", "the compiled engine runs planar scenarios only")
        return result
    plant = Plant(scenario, source=source)
    plant.check_initial_grasps(source=source)
    ctrl = controller_obj if controller_obj is not None else controller_for_run(scenario, controller, source=source)
    sensors = SensorModel(scenario.sensors, scenario.simulation.control_rate, scenario.seed)
    name = getattr(ctrl, "name", controller)
    sim = scenario.simulation
    N = sim.samples
    L = plant.layout
    n_arms = len(L.arms)
    ncmd = plant.nu
    traj = make_trajectory(scenario.trajectory)
    grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in plant.grasps], float)

    n = N + 1
    compiled, engine_note = None, ""
    if engine != "python":
        engine_note = fastloop.unavailable_reason() or fastloop.unsupported_reason(plant, ctrl)
        if engine_note and engine == "compiled":
            raise EngineError(f"engine compiled cannot run {scenario.name} with {name}: {engine_note}; use engine auto or python")
        if not engine_note:
            compiled = _run_compiled(plant, ctrl, sensors, scenario, progress)
            if compiled is None:  # the controller cannot act on the plant: the Python loop reports it
                engine_note = "the first sample failed; the Python engine reports why"
    tau_names = []
    if scenario.base.mode == "free_flying":
        tau_names += ["f_base_x", "f_base_y", "n_base"]
    for a, arm in enumerate(scenario.arms):
        tau_names += [f"tau_{a + 1}_{j + 1}" for j in range(len(arm.links))]
    cmd_names = [nm.replace("tau_", "tau_cmd_", 1) if nm.startswith("tau_") else nm + "_cmd" for nm in tau_names]
    xyz = ("x", "y", "theta")
    columns = (["t"] + [f"obj_{c}" for c in xyz] + [f"err_{c}" for c in xyz] + [f"derr_{c}" for c in xyz]
               + [f"dderr_{c}" for c in xyz] + ["fc_x", "fc_y", "fc_n", "fc_est_x", "fc_est_y", "fc_est_n", "constraint_drift"]
               + tau_names + cmd_names)
    for pre in ("ee{}_", "ee{}_err_", "ee{}_derr_", "ee{}_dderr_"):
        columns += [pre.format(a + 1) + c for a in range(n_arms) for c in ("x", "y", "phi")]
    columns += [f"fe{a + 1}_{c}" for a in range(n_arms) for c in ("x", "y")]
    base_moves = len(L.base) > 0
    if base_moves:  # the base's pose and its error from the pose the controllers hold (desired or initial)
        columns += [f"base_{pre}{c}" for pre in ("", "err_", "derr_", "dderr_") for c in ("x", "y", "theta")]
        base_hold = np.asarray(scenario.base.desired_pose if scenario.base.desired_pose is not None else scenario.base.pose, float)
    columns += [f"contact{w + 1}_{kk + 1}_{c}" for w, wall in enumerate(plant.walls)
                for kk in range(len(wall.contact_points)) for c in ("x", "y")]
    if compiled is not None:
        return _compiled_result(scenario, plant, name, compiled, columns, traj, grasp_points, n_arms, base_moves,
                                base_hold if base_moves else None, tau_names, cmd_names)
    record = np.full((n, len(columns)), np.nan)

    q, v = plant.initial_state()
    u_held = np.zeros(ncmd)  # before t = 0 nothing is commanded
    state = state_in = None
    offsets = None
    status, message, failure_trace = "ok", "", ""
    model, data = plant.model, plant.data
    ee_frames = plant.frames["ee"]
    ee_p = np.empty((n_arms, 3))
    ee_v = np.empty((n_arms, 3))
    ee_a = np.empty((n_arms, 3))
    frame_jacobian, frame_acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
    wall_start = time.perf_counter()
    k_done = -1
    for k in range(n):
        t = k / sim.control_rate  # exact decimal sample times (k * T accumulates 1e-16 noise)
        state_in = state  # the loop's state at t_k: (q, v, controller state, held command[, sensor delay line])
        if sensors.delay:
            sensor_in = sensors.snapshot()  # flattened once, after the loop
        step, status, message, failure_trace = guarded_sample(plant, ctrl, sensors, t, q, v, state, u_held)
        if step is None:
            break
        sensed, after, info, u, u_cmd, state = step.sensed, step.after, step.info, step.u, step.u_cmd, step.state
        x_obj, xd_obj = step.x, step.xd

        # -- log: the plant's truth at t_k (world frame) ---------------------------
        # (the desired motion and the errors from it are filled in after the
        # loop, for all samples at once: the error columns hold the measured
        # value until then)
        qdd = after.qdd
        oMf = data.oMf
        for a in range(n_arms):
            fid = ee_frames[a]
            M = oMf[fid]
            R = M.rotation.tolist()
            tr = M.translation.tolist()
            ee_p[a] = (tr[0], tr[1], np.arctan2(R[1][0], R[0][0]))
            J = frame_jacobian(model, data, fid, _LWA).take(TASK_ROWS, 0)  # (J[TASK_ROWS], cheaper)
            ee_v[a] = J @ v
            ee_a[a] = J @ qdd + frame_acc(model, data, fid, _LWA).vector.take(TASK_ROWS)
        if offsets is None:
            offsets = grasp_offsets(scenario, ee_p, x_obj)
        ee_p_flat = ee_p.ravel()
        record[k] = np.concatenate([
            (t,), x_obj, x_obj, xd_obj, plant.object_pose(q, v, qdd)[2],
            sensed.contact_force, info["contact_force_estimate"], (sensed.constraint_error,), u, u_cmd,
            ee_p_flat, ee_p_flat, ee_v.ravel(), ee_a.ravel(),
            *[f[:2] for f in sensed.grasp_forces],
            *((q[L.base], base_hold - q[L.base], -v[L.base], -qdd[L.base]) if base_moves else ()),
            sensed.contact_points.ravel()])  # the same order as ``columns``
        k_done = k
        if progress is not None and k % 100 == 0:
            progress(k, n)
        if k == N:
            break

        # -- integrate to the next sample under the held command -----------------
        q, v = integrate_sample(plant, sim, q, v, u, qdd)
        message = divergence(sim, k, q, v, sensed.constraint_error)
        if message:
            status = "diverged"
            break
        u_held = u
    _log_desired(record[: k_done + 1], columns, traj, grasp_points, offsets, n_arms)
    wall_time = time.perf_counter() - wall_start
    return _result(scenario, plant, name, status, message, record[: k_done + 1], columns, wall_time, k_done, q, v,
                   None if state_in is None else np.array(state_in),
                   sensors.get_state(sensor_in) if sensors.delay and k_done > 0 else None, u_held,
                   tau_names, cmd_names, n_arms, engine="python", engine_note=engine_note,
                   **({"traceback": failure_trace} if failure_trace else {}))


def _result(scenario, plant, name, status, message, record, columns, wall_time, k_done, q, v, controller_state, sensor_state,
            u_held, tau_names, cmd_names, n_arms, **engine):
    """The :class:`SimulationResult` of either engine's loop (``engine``: its extras ``engine``, ``engine_note``...)."""
    sim = scenario.simulation
    sig = {c: record[:, i].copy() for i, c in enumerate(columns)}
    return SimulationResult(scenario=scenario, controller=name, status=status, message=message, signals=sig,
                            wall_time=wall_time, simulated_time=max(k_done, 0) * sim.control_period,
                            extras={"final_state": (q.copy(), v.copy()),
                                    "loop_state": {"t": k_done / sim.control_rate, "q": q.copy(), "v": v.copy(),
                                                   "controller_state": controller_state, "sensor_state": sensor_state,
                                                   "u_held": u_held.copy()},
                                    "tau_names": tau_names, "cmd_names": cmd_names, "limits": plant.command_limit.copy(),
                                    "n_arms": n_arms, **engine})


def _run_compiled(plant, ctrl, sensors, scenario, progress=None):
    """Run the loop on the compiled engine (:func:`micbench.engine.compiled.run`).

    Returns ``None`` when the first sample's controller cannot act on the
    plant (J_C not square, ...): the Python engine then reports that failure
    the way it always does. Otherwise a dict with the records as arrays (see
    :func:`simulate`, which turns them into its columns), the loop's own
    ``timing`` and ``start`` (``time.perf_counter()`` at the start of the
    set-up here: the run's wall time counts from it).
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
        sensor_spec["normals"] = sensors.noise_table(n, 6 + sum(len(f) for f in meas.grasp_forces))
    try:
        state0 = np.asarray(ctrl.initial_state(meas), float)
        ctrl.robot.update(meas.q, meas.v)
        ctrl.task_jacobian(0.0, meas.q)
    except (ControllerError, NumericalError, ValueError, np.linalg.LinAlgError):
        return None
    loop = {"samples": int(sim.samples), "control_rate": float(sim.control_rate), "step": float(sim.step),
            "substeps": int(sim.substeps), "integrator": sim.integrator, "divergence_speed": float(sim.divergence_speed),
            "divergence_drift": float(sim.divergence_drift), "control_period": float(sim.control_period),
            "q0": q0, "v0": v0, "controller_state0": state0, "sensors": sensor_spec, "x0": x0}
    out = compiled.run(plant, ctrl, loop, progress)
    out["start"] = start
    return out


def _compiled_result(scenario, plant, name, out, columns, traj, grasp_points, n_arms, base_moves, base_hold, tau_names, cmd_names):
    """The compiled engine's records (:func:`_run_compiled`) as :func:`simulate`'s result."""
    sim = scenario.simulation
    k_done = int(out["k_done"])
    m = k_done + 1
    q, v, qdd = out["q"], out["v"], out["qdd"]
    obj = out["object"]  # the measured pose, rate and acceleration (Plant.object_pose), 9 columns
    t = (np.arange(m) / sim.control_rate)[:, None]
    ee_p = out["ee_pose"]
    blocks = [t, obj[:, :3], obj[:, :3], obj[:, 3:6], obj[:, 6:], out["contact_force"], out["contact_force_estimate"],
              out["constraint_drift"], out["u"], out["u_cmd"], ee_p, ee_p, out["ee_velocity"], out["ee_acceleration"],
              out["grasp_force"]]
    if base_moves:
        b = plant.layout.base
        blocks += [q[:, b], base_hold - q[:, b], -v[:, b], -qdd[:, b]]
    blocks.append(out["contact_points"])
    record = np.hstack(blocks) if m else np.empty((0, len(columns)))
    assert record.shape[1] == len(columns)
    offsets = grasp_offsets(scenario, ee_p[0].reshape(n_arms, 3), obj[0, :3]) if m else None
    _log_desired(record, columns, traj, grasp_points, offsets, n_arms)
    wall_time = time.perf_counter() - out["start"]  # from the compiled engine's set-up to the finished record
    timing = {**out["timing"], "outside_loop": wall_time - out["timing"]["loop"]}  # seconds in the loop's parts, and around it
    return _result(scenario, plant, name, out["status"], out["message"], record, columns, wall_time, k_done,
                   np.array(out["final_q"]), np.array(out["final_v"]), np.array(out["controller_state"]),
                   np.array(out["sensor_state"]) if "sensor_state" in out else None,
                   np.array(out["u_held"]), tau_names, cmd_names, n_arms, engine="compiled", engine_note="", engine_timing=timing)
