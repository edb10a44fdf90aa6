"""The simulator for spatial scenarios: the planar loop (:mod:`micbench.sim`) with 3-D records.

The loop is the same -- sense under the held command, compute, clip,
integrate (:func:`~micbench.sim.control_sample`,
:func:`~micbench.sim.integrate_sample`) -- and so are the stop conditions,
plus one: a free body reaching its Euler coordinates' singularity
(:meth:`~micbench.plant.plant.Plant.coordinate_singularity`).

Records (one row per control sample; world frame):

* ``obj_{x,y,z,roll,pitch,yaw}``; ``err_*``, ``derr_*``, ``dderr_*``: the
  object's error x_des - x in those coordinates (Euler angles and their
  rates, as the paper writes x); ``err_theta``: the angle of R_des R^T (rad,
  >= 0), a representation-free orientation error;
* ``fc_{x,y,z}``, ``fc_n{x,y,z}``: the walls' wrench on the object about its
  CM; ``fc_est_*``: the controller's estimate in the same form;
* ``ee<a>_{x,y,z,roll,pitch,yaw}``, ``ee<a>_err_{x,y,z}``, ``ee<a>_err_angle``;
  ``fe<a>_{x,y,z}``: the force each end-effector applies to the object;
* ``base_*`` when the base moves: its pose, position error and angle from the
  held pose;
* ``imp_res_object``, ``imp_res_ee<a>``, ``imp_res_base``: |M_d edd + K_d ed +
  K_p e + U_fc F_c| of each body (Eq. 8, 18, 22) with the true F_c and the
  plant's acceleration just after the new command, in the coordinates of
  ``impedance.orientation`` (:mod:`micbench.controllers.spatial`). MIC with
  an exact model and the exact estimator, unsaturated, makes each zero.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from micbench.controllers.task import make_trajectory
from micbench.plant.model import wrap_angle
from micbench.plant.plant import Plant
from micbench.rotations import cross, euler_rate_matrix, euler_rate_matrix_dot, euler_rates, log3, rpy_matrix, rpy_of
from micbench.sim.result import SimulationResult
from micbench.sim.sensors import SensorModel
from micbench.sim.steps import controller_for_run, divergence, guarded_sample, integrate_sample

__all__ = ["simulate_spatial", "impedance_residual"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_POSE = ("x", "y", "z", "roll", "pitch", "yaw")


def _euler_coordinates(R, w, alpha):
    """(delta, delta', delta'') of a rotation moving with omega, alpha (NaN where S is singular)."""
    delta = rpy_of(R)
    if abs(np.cos(delta[1])) < 1e-9:
        return delta, np.full(3, np.nan), np.full(3, np.nan)
    rate = euler_rates(delta, w)
    return delta, rate, euler_rates(delta, alpha - euler_rate_matrix_dot(delta, rate) @ rate)


def impedance_residual(representation, M_d, K_d, K_p, meas, des, F_gen):
    """|M_d edd + K_d ed + K_p e + F| of one body, as the spatial controllers define e in ``representation``.

    ``meas`` and ``des`` are (p, R, v, omega, a, alpha); ``F_gen`` the contact term in the representation's coordinates.
    """
    p, R, v, w, a, al = meas
    pd, Rd, vd, wd, ad, ald = des
    if representation == "rotation_vector":
        e_rot, ed_rot, edd_rot = log3(Rd @ R.T), wd - w, ald - al
    else:
        delta, rate, acc = _euler_coordinates(R, w, al)
        delta_d, rate_d, acc_d = _euler_coordinates(Rd, wd, ald)
        e_rot, ed_rot, edd_rot = wrap_angle(delta_d - delta), rate_d - rate, acc_d - acc
    e = np.concatenate([pd - p, e_rot])
    ed = np.concatenate([vd - v, ed_rot])
    edd = np.concatenate([ad - a, edd_rot])
    return float(np.linalg.norm(M_d * edd + K_d * ed + K_p * e + F_gen))


def simulate_spatial(scenario, controller="mic", *, controller_obj=None, progress=None, source=None):
    """Run one spatial scenario with one controller (see :func:`micbench.sim.simulate`)."""
    plant = Plant(scenario, source=source)
    plant.check_initial_grasps(source=source)
    ctrl = controller_obj if controller_obj is not None else controller_for_run(scenario, controller, source=source)
    sensors = SensorModel(scenario.sensors, scenario.simulation.control_rate, scenario.seed)
    name = getattr(ctrl, "name", controller)
    sim = scenario.simulation
    T, N = sim.control_period, sim.samples
    L = plant.layout
    n_arms = len(L.arms)
    model, data = plant.model, plant.data
    traj = make_trajectory(scenario.trajectory)
    imp = scenario.impedance
    M_d, K_d, K_p = (np.asarray(a, float) for a in (imp.M_d, imp.K_d, imp.K_p))
    rep = imp.orientation
    grasps = plant.grasps
    grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in grasps], float)
    ee_frames, base_frame = plant.frames["ee"], plant.frames["base"]

    tau_names = (["f_base_x", "f_base_y", "f_base_z", "n_base_x", "n_base_y", "n_base_z"] if scenario.base.mode == "free_flying" else [])
    for a, idx in enumerate(L.arms):
        tau_names += [f"tau_{a + 1}_{j + 1}" for j in range(len(idx))]
    cmd_names = [nm.replace("tau_", "tau_cmd_", 1) if nm.startswith("tau_") else nm + "_cmd" for nm in tau_names]
    wrench = ("x", "y", "z", "nx", "ny", "nz")
    base_moves = len(L.base) > 0
    columns = (["t"] + [f"{pre}{c}" for pre in ("obj_", "err_", "derr_", "dderr_") for c in _POSE] + ["err_theta"]
               + [f"fc_{c}" for c in wrench] + [f"fc_est_{c}" for c in wrench] + ["constraint_drift"] + tau_names + cmd_names
               + [f"ee{a + 1}_{c}" for a in range(n_arms) for c in _POSE]
               + [f"ee{a + 1}_err_{c}" for a in range(n_arms) for c in ("x", "y", "z", "angle")]
               + [f"fe{a + 1}_{c}" for a in range(n_arms) for c in ("x", "y", "z")]
               + ([f"base_{c}" for c in _POSE] + [f"base_err_{c}" for c in ("x", "y", "z", "angle")] if base_moves else [])
               + ["imp_res_object"] + [f"imp_res_ee{a + 1}" for a in range(n_arms)] + (["imp_res_base"] if base_moves else [])
               + [f"contact{w + 1}_{k + 1}_{c}" for w, wall in enumerate(plant.walls) for k in range(len(wall.contact_points))
                  for c in ("x", "y", "z")])
    record = np.full((N + 1, len(columns)), np.nan)

    q, v = plant.initial_state()
    pin.framesForwardKinematics(model, data, q)
    R_obj0 = rpy_matrix(plant.object_pose(q, v)[0][3:])  # as the controllers measure it at t = 0
    R_rel = [R_obj0.T @ data.oMf[f].rotation for f in ee_frames]
    if base_moves:
        d = scenario.base.desired_pose
        base_hold = ((np.asarray(d[:3], float), rpy_matrix(d[3:])) if d is not None
                     else (data.oMf[base_frame].translation.copy(), data.oMf[base_frame].rotation.copy()))
    u_held = np.zeros(plant.nu)
    state = state_in = None
    status, message, failure_trace = "ok", "", ""
    sensor_in = None
    wall_start = time.perf_counter()
    k_done = -1

    def frame_motion(fid, qdd):
        M = data.oMf[fid]
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        tw = J @ v
        acc = J @ qdd + pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector
        return M.translation.copy(), M.rotation.copy(), tw[:3], tw[3:], acc[:3], acc[3:]

    zero3 = np.zeros(3)
    for k in range(N + 1):
        t = k / sim.control_rate
        state_in = state
        if sensors.delay:
            sensor_in = sensors.snapshot()
        step, status, message, failure_trace = guarded_sample(plant, ctrl, sensors, t, q, v, state, u_held)
        if step is None:
            break
        sensed, after, info, u, u_cmd, state = step.sensed, step.after, step.info, step.u, step.u_cmd, step.state
        qdd = after.qdd
        x, xd, xdd = plant.object_pose(q, v, qdd)
        x_des, xd_des, xdd_des = traj(t)
        # the desired motion of the object as a rigid body (Eq. 10: omega = S delta')
        S_des = euler_rate_matrix(x_des[3:])
        w_des = S_des @ xd_des[3:]
        al_des = S_des @ xdd_des[3:] + euler_rate_matrix_dot(x_des[3:], xd_des[3:]) @ xd_des[3:]
        R_des = rpy_matrix(x_des[3:])
        # the object as the sensors see it (a flexible one: the composite CM, the measured segment's orientation)
        S_x, Sd_x = euler_rate_matrix(x[3:]), euler_rate_matrix_dot(x[3:], xd[3:])
        obj = (x[:3], rpy_matrix(x[3:]), xd[:3], S_x @ xd[3:], xdd[:3], S_x @ xdd[3:] + Sd_x @ xd[3:])
        Fc = sensed.contact_force
        S_obj = S_x
        Fc_gen = Fc if rep == "rotation_vector" else np.concatenate([Fc[:3], S_obj.T @ Fc[3:]])
        des_obj = (x_des[:3], R_des, xd_des[:3], w_des, xdd_des[:3], al_des)
        if rep == "euler":  # the object's own coordinates, as its controllers use them
            e, ed, edd = x_des - x, xd_des - xd, xdd_des - xdd
            res_obj = float(np.linalg.norm(M_d * edd + K_d * ed + K_p * e + Fc_gen))
        else:
            res_obj = impedance_residual(rep, M_d, K_d, K_p, obj, des_obj, Fc_gen)
        row = [t, *x, *(x_des - x), *(xd_des - xd), *(xdd_des - xdd), float(np.linalg.norm(log3(R_des @ obj[1].T))),
               *Fc, *np.resize(np.asarray(info.get("contact_force_estimate", np.full(6, np.nan)), float), 6),
               sensed.constraint_error, *u, *u_cmd]
        ee_pose, ee_err, ee_res = [], [], []
        for a in range(n_arms):
            p, R, ve, we, ae, ale = frame_motion(ee_frames[a], qdd)
            r = R_des @ grasp_points[a]
            wr = cross(w_des, r)
            des = (x_des[:3] + r, R_des, xd_des[:3] + wr, w_des, xdd_des[:3] + cross(al_des, r) + cross(w_des, wr), al_des)
            R_eff = R @ R_rel[a].T
            ee_pose += [*p, *rpy_of(R)]
            ee_err += [*(des[0] - p), float(np.linalg.norm(log3(R_des @ R_eff.T)))]
            F = Fc_gen if grasps[a].type == "rigid" else np.concatenate([Fc_gen[:3], zero3])
            ee_res.append(impedance_residual(rep, M_d, K_d, K_p, (p, R_eff, ve, we, ae, ale), des, F))
        row += ee_pose + ee_err + [float(f) for F in sensed.grasp_forces for f in F[:3]]
        base_res = []
        if base_moves:
            bm = frame_motion(base_frame, qdd)
            pb, Rb = base_hold
            row += [*bm[0], *rpy_of(bm[1]), *(pb - bm[0]), float(np.linalg.norm(log3(Rb @ bm[1].T)))]
            base_res = [impedance_residual(rep, M_d, K_d, K_p, bm, (pb, Rb, zero3, zero3, zero3, zero3), Fc_gen)]
        row += [res_obj, *ee_res, *base_res, *sensed.contact_points.ravel()]
        record[k] = row
        k_done = k
        if progress is not None and k % 100 == 0:
            progress(k, N + 1)
        if k == N:
            break
        q, v = integrate_sample(plant, sim, q, v, u, qdd)
        message = divergence(sim, k, q, v, sensed.constraint_error)
        reason = "" if message else plant.coordinate_singularity(q)
        if reason:
            message = f"diverged at t = {(k + 1) * T:.3f} s: {reason}"
        if message:
            status = "diverged"
            break
        u_held = u
    wall_time = time.perf_counter() - wall_start
    sig = {c: record[: k_done + 1, i].copy() for i, c in enumerate(columns)}
    return SimulationResult(scenario=scenario, controller=name, status=status, message=message, signals=sig,
                            wall_time=wall_time, simulated_time=max(k_done, 0) * T,
                            extras={"final_state": (q.copy(), v.copy()), "space": "spatial",
                                    "loop_state": {"t": k_done / sim.control_rate, "q": q.copy(), "v": v.copy(),
                                                   "controller_state": None if state_in is None else np.array(state_in),
                                                   "sensor_state": sensors.get_state(sensor_in) if sensors.delay and k_done > 0 else None,
                                                   "u_held": u_held.copy()},
                                    "tau_names": tau_names, "cmd_names": cmd_names, "limits": plant.command_limit.copy(),
                                    "n_arms": n_arms, **({"traceback": failure_trace} if failure_trace else {})})
