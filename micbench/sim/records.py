"""What a run records, one row per control sample: the plane's columns and 3-D's.

The loop (:mod:`micbench.sim.loop`) is one; what it logs differs by space in
its coordinates only, so each space has a record: :class:`PlanarRecord` and
:class:`SpatialRecord` (:func:`make_record` picks it). Column names mean the
same in both where the quantity is the same (world frame throughout;
e = desired - actual):

=========================  =====================================  =============================================
column                     planar                                 spatial
=========================  =====================================  =============================================
``t``                      sample time, s                         same
``obj_*``                  measured object pose (x, y, theta)     (x, y, z, roll, pitch, yaw)
``err_*``, ``derr_*``,     its error, rate and acceleration       the same in the object's coordinates (Euler
``dderr_*``                error in those coordinates             angles and their rates)
``err_theta``              the angle error theta_des - theta      the angle of R_des R^T, rad, >= 0 (no sign
                           (signed)                               in 3-D)
``fc_*``                   the walls' wrench on the object        (fc_x, fc_y, fc_z, fc_nx, fc_ny, fc_nz)
                           about its CM: fc_x, fc_y, fc_n
``fc_est_*``               the controller's estimate, same form   same
``constraint_drift``       the exact grasps' violation, m, rad    same
``tau_*``, ``tau_cmd_*``   applied and commanded joint torques    same (a free-flying base's wrench first)
``ee<a>_*``                end-effector pose (x, y, phi)          (x, y, z, roll, pitch, yaw)
``ee<a>_err_*``            its error (x, y, phi), and derr_,      position error (x, y, z) and the angle of
                           dderr_                                 R_des R_eff^T (``angle``)
``fe<a>_*``                force the end-effector applies         (x, y, z)
``base_*``                 a moving base's pose and its error     the same, ``base_err_angle`` as above
                           from the held pose (and rates)
``imp_res_<body>``         |M_d edd + K_d ed + K_p e + U_fc F_c|  the same in the representation of
                           of each body (Eq. 8, 18, 22)           ``impedance.orientation``
``contact<w>_<k>_*``       wall contact points                    same
``base_angular_speed``     a moving base's |omega|, rad/s          same
``momentum_*``             where momentum is conserved, the       (momentum_x, _y, _z, _nx, _ny, _nz), and
                           total (p_x, p_y, L_z): momentum_x,     the same two scales
                           _y, _n; momentum_scale_linear,
                           _angular (:class:`FreeBaseLog`)
=========================  =====================================  =============================================

``imp_res_*`` is each body's impedance residual with the true contact
wrench and the plant's acceleration just after the new command
(:func:`impedance_residuals`, the one place it is computed), against the
target impedance the controller declares (the scenario's unless it says
otherwise: ``target`` of :func:`make_record`): MIC with an exact model and
the exact estimator, unsaturated, makes each zero.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from micbench.controllers.orientation import orientation_of
from micbench.controllers.task import desired_ee_motion_table, grasp_offsets, make_trajectory, object_motion, point_motion, trajectory_table
from micbench.plant.model import _LWA, TASK_ROWS, wrap_angle
from micbench.rotations import euler_rate_matrix, euler_rate_matrix_dot, log3, rpy_matrix, rpy_of

__all__ = ["JointLog", "FreeBaseLog", "momentum_conserved", "PlanarRecord", "SpatialRecord", "make_record", "impedance_residuals", "command_names"]

_POSE = ("x", "y", "z", "roll", "pitch", "yaw")
#: the rows of a 6-D vector a spatial quantity uses (the plane's: TASK_ROWS)
SPATIAL_ROWS = np.arange(6)


def impedance_residuals(M_d, K_d, K_p, e, ed, edd, F):
    """|M_d edd + K_d ed + K_p e + F| of one body at every sample: inputs shape (n, rows), diagonals (rows,); out (n,).

    The residual of the target impedance (Eq. 8 for the object, Eq. 18 and 22
    for the system-level bodies), ``F`` the contact term in the body's rows.
    """
    return np.linalg.norm(M_d * edd + K_d * ed + K_p * e + F, axis=1)


def command_names(scenario, plant):
    """The names of the command's entries (``tau_<arm>_<joint>``, a free-flying base's wrench first) and of the commanded ones."""
    names = []
    if scenario.base.mode == "free_flying":
        names += ["f_base_x", "f_base_y", "n_base"] if scenario.space == "planar" else [
            "f_base_x", "f_base_y", "f_base_z", "n_base_x", "n_base_y", "n_base_z"]
    for a, idx in enumerate(plant.layout.arms):
        names += [f"tau_{a + 1}_{j + 1}" for j in range(len(idx))]
    return names, [nm.replace("tau_", "tau_cmd_", 1) if nm.startswith("tau_") else nm + "_cmd" for nm in names]


class JointLog:
    """Every arm joint's angle at each sample, the columns ``q_<arm>_<joint>`` (rad) after a record's own, in both spaces.

    Kept beside the record's rows (which the compiled engine fills or logs
    itself) and taken from the loop's state (``q``) there and in Python.
    """

    def __init__(self, plant, n):
        arms = plant.layout.arms
        self.names = [f"q_{a + 1}_{j + 1}" for a, idx in enumerate(arms) for j in range(len(idx))]
        self.index = np.concatenate([np.asarray(i, int) for i in arms]) if arms else np.zeros(0, int)
        self.q = np.full((n, len(self.index)), np.nan)

    def sample(self, k, q):
        self.q[k] = q.take(self.index)

    def from_engine(self, q, m):
        self.q[:m] = q[:m].take(self.index, 1)

    def signals(self, m):
        return {c: self.q[:m, i].copy() for i, c in enumerate(self.names)}


def momentum_conserved(scenario):
    """Whether the plant's total momentum is conserved until the first contact with a wall: a free-floating base, no
    external wrench, no gravity, no inertial-frame RCC (its force pair has a net moment: micbench.plant.model). The
    scenario's half of :meth:`micbench.analysis.stability.ClosedLoop.conserved_momentum` (whose other half, no contact
    force, is the metrics' window)."""
    return (scenario.base.mode == "free_floating" and not any(scenario.external_wrench) and not any(scenario.gravity)
            and not any(getattr(g, "compliance_frame", None) == "inertial" for g in scenario.grasps))


class FreeBaseLog:
    """A moving base's angular speed at each sample and, where the momentum is conserved (:func:`momentum_conserved`),
    the plant's total momentum, the columns after a record's own (none for a fixed base), in both spaces and engines.

    ``base_angular_speed`` is |omega| of the base (rad/s). ``momentum_x``, ``momentum_y`` (``_z``) and ``momentum_n``
    (``_nx``, ``_ny``, ``_nz``) are :meth:`~micbench.plant.plant.Plant.momentum` (world frame, about the origin);
    ``momentum_scale_linear`` and ``momentum_scale_angular`` are the sums over the bodies of the magnitudes of their
    own momentum, linear and angular about the system's centre of mass (in the space's rows): what the drift
    metrics divide by, nonzero as soon as anything moves, when the total starts at zero. Kept from the loop's state
    (``q``, ``v``) and computed at the end, so the compiled engine's records give the same columns.
    """

    def __init__(self, scenario, plant, n):
        self.plant = plant
        self.base = np.asarray(plant.layout.base, int)
        self.spatial = scenario.space != "planar"
        self.conserved = len(self.base) > 0 and momentum_conserved(scenario)
        axes = ("x", "y", "z", "nx", "ny", "nz") if self.spatial else ("x", "y", "n")
        self.names = ((["base_angular_speed"] if len(self.base) else [])
                      + ([f"momentum_{c}" for c in axes] + ["momentum_scale_linear", "momentum_scale_angular"] if self.conserved else []))
        # (the whole state where the momentum is computed from it, else the base's coordinates and rates: a moving base's
        # joints are the model's first, so its coordinates have the same indices in q and v)
        model = plant.model
        self.q_index, self.v_index = (np.arange(model.nq), np.arange(model.nv)) if self.conserved else (self.base, self.base)
        rows = n if self.names else 0
        self.q, self.v = np.full((rows, len(self.q_index)), np.nan), np.full((rows, len(self.v_index)), np.nan)
        self.values_per_sample = len(self.q_index) + len(self.v_index) + len(self.names) if self.names else 0

    def sample(self, k, q, v):
        if self.names:
            self.q[k] = q.take(self.q_index)
            self.v[k] = v.take(self.v_index)

    def from_engine(self, q, v, m):
        if self.names:
            self.q = q[:m].take(self.q_index, 1)
            self.v = v[:m].take(self.v_index, 1)

    def _angular_speed(self, q, v):
        """|omega| of the base at each sample: |theta dot| in the plane; in 3-D from the ZYX rates of its spherical joint
        (q = (yaw, pitch, roll) after the position): omega = yaw' e_z + pitch' Rz e_y + roll' Rz Ry e_x, so
        |omega|^2 = yaw'^2 + pitch'^2 + roll'^2 - 2 yaw' roll' sin(pitch)."""
        b = self.base if self.conserved else np.arange(len(self.base))  # (the base's columns of what was kept)
        qb, vb = q[:, b], v[:, b]
        if not self.spatial:
            return np.abs(vb[:, 2])
        dyaw, dpitch, droll = vb[:, 3], vb[:, 4], vb[:, 5]
        return np.sqrt(np.maximum(dyaw**2 + dpitch**2 + droll**2 - 2.0 * dyaw * droll * np.sin(qb[:, 4]), 0.0))

    def _momentum(self, q, v):
        """Each sample's total momentum (Plant.momentum) and the two scales (see the class)."""
        plant = self.plant
        model = plant.model
        data = model.createData()  # (its own: the plant's data is the loop's)
        rows = list(SPATIAL_ROWS if self.spatial else TASK_ROWS)
        lin, ang = [r for r in rows if r < 3], [r - 3 for r in rows if r >= 3]
        bodies = [j for j in range(1, model.njoints) if model.inertias[j].mass != 0.0]
        masses = np.array([model.inertias[j].mass for j in bodies])
        out = np.empty((len(q), len(rows) + 2))
        for k, (qk, vk) in enumerate(zip(q, v)):
            out[k, :len(rows)] = plant.momentum(qk, vk)
            pin.forwardKinematics(model, data, qk, vk)
            h = np.array([data.oMi[j].act(model.inertias[j] * data.v[j]).vector for j in bodies])  # world, about the origin
            c_j = np.array([data.oMi[j].act(model.inertias[j].lever) for j in bodies])
            c = masses @ c_j / masses.sum()
            L_c = h[:, 3:] - np.cross(c, h[:, :3])  # each body's angular momentum about the system's CM
            out[k, -2] = np.linalg.norm(h[:, lin], axis=1).sum()
            out[k, -1] = np.linalg.norm(L_c[:, ang], axis=1).sum()
        return out

    def signals(self, m):
        if not self.names:
            return {}
        q, v = self.q[:m], self.v[:m]
        columns = [self._angular_speed(q, v)[:, None]] + ([self._momentum(q, v)] if self.conserved else [])
        table = np.hstack(columns) if m else np.zeros((0, len(self.names)))
        return {c: table[:, i].copy() for i, c in enumerate(self.names)}


class PlanarRecord:
    """The planar run's columns; the desired motion, the errors and the residuals are filled in at :meth:`finish`.

    In the loop the error columns hold the measured values (object pose,
    rate and acceleration; end-effector pose, rate and acceleration); at the
    end the desired motion at every sample time is evaluated at once and each
    error becomes desired - measured, elementwise: the same numbers as sample
    by sample.
    """

    def __init__(self, scenario, plant, n, target=None):
        self.scenario, self.plant = scenario, plant
        self.target = _target(scenario, target)
        L = plant.layout
        self.n_arms = n_arms = len(L.arms)
        self.tau_names, self.cmd_names = command_names(scenario, plant)
        xyz = ("x", "y", "theta")
        columns = (["t"] + [f"obj_{c}" for c in xyz] + [f"err_{c}" for c in xyz] + [f"derr_{c}" for c in xyz]
                   + [f"dderr_{c}" for c in xyz] + ["fc_x", "fc_y", "fc_n", "fc_est_x", "fc_est_y", "fc_est_n", "constraint_drift"]
                   + self.tau_names + self.cmd_names)
        for pre in ("ee{}_", "ee{}_err_", "ee{}_derr_", "ee{}_dderr_"):
            columns += [pre.format(a + 1) + c for a in range(n_arms) for c in ("x", "y", "phi")]
        columns += [f"fe{a + 1}_{c}" for a in range(n_arms) for c in ("x", "y")]
        self.base_moves = len(L.base) > 0
        if self.base_moves:  # the base's pose and its error from the pose the controllers hold (desired or initial)
            columns += [f"base_{pre}{c}" for pre in ("", "err_", "derr_", "dderr_") for c in ("x", "y", "theta")]
            b = scenario.base
            self.base_hold = np.asarray(b.desired_pose if b.desired_pose is not None else b.pose, float)
        self.logged = list(columns)  # (what the loop writes; the residuals are computed at finish)
        columns += ["imp_res_object"] + [f"imp_res_ee{a + 1}" for a in range(n_arms)] + (["imp_res_base"] if self.base_moves else [])
        columns += [f"contact{w + 1}_{kk + 1}_{c}" for w, wall in enumerate(plant.walls)
                    for kk in range(len(wall.contact_points)) for c in ("x", "y")]
        self.columns = columns
        self.joints = JointLog(plant, n)
        self.base_log = FreeBaseLog(scenario, plant, n)
        # (what a sample holds in memory: memory_estimate)
        self.values_per_sample = len(columns) + len(self.joints.names) + self.base_log.values_per_sample
        self._n = n
        self.rows = None  # (allocated at the first sample: the compiled engine's records arrive whole, see from_engine)
        self._res = slice(len(self.logged), len(self.logged) + 1 + n_arms + int(self.base_moves))
        self._logged_index = np.r_[0:len(self.logged), self._res.stop:len(columns)]
        self.offsets = None
        self.traj = make_trajectory(scenario.trajectory)
        self.grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in plant.grasps], float)
        self._ee_p = np.empty((n_arms, 3))
        self._ee_v = np.empty((n_arms, 3))
        self._ee_a = np.empty((n_arms, 3))

    def sample(self, k, t, q, v, step):
        """Log sample ``k``: the plant's truth at t_k (world frame) and what the controller commanded."""
        plant, L = self.plant, self.plant.layout
        model, data = plant.model, plant.data
        sensed, after, info, u, u_cmd = step.sensed, step.after, step.info, step.u, step.u_cmd
        x_obj, xd_obj = step.x, step.xd
        qdd = after.qdd
        oMf = data.oMf
        ee_p, ee_v, ee_a = self._ee_p, self._ee_v, self._ee_a
        if k == 0:
            self.rows = np.full((self._n, len(self.columns)), np.nan)
        self.joints.sample(k, q)
        self.base_log.sample(k, q, v)
        frame_jacobian, frame_acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
        for a, fid in enumerate(plant.frames["ee"]):
            M = oMf[fid]
            R = M.rotation.tolist()
            tr = M.translation.tolist()
            ee_p[a] = (tr[0], tr[1], np.arctan2(R[1][0], R[0][0]))
            J = frame_jacobian(model, data, fid, _LWA).take(TASK_ROWS, 0)  # (J[TASK_ROWS], cheaper)
            ee_v[a] = J @ v
            ee_a[a] = J @ qdd + frame_acc(model, data, fid, _LWA).vector.take(TASK_ROWS)
        if self.offsets is None:
            self.offsets = grasp_offsets(self.scenario, ee_p, x_obj)
        ee_p_flat = ee_p.ravel()
        base = L.base
        self.rows[k, self._logged_index] = np.concatenate([
            (t,), x_obj, x_obj, xd_obj, plant.object_pose(q, v, qdd)[2],
            sensed.contact_force, info["contact_force_estimate"], (sensed.constraint_error,), u, u_cmd,
            ee_p_flat, ee_p_flat, ee_v.ravel(), ee_a.ravel(),
            *[f[:2] for f in sensed.grasp_forces],
            *((q[base], self.base_hold - q[base], -v[base], -qdd[base]) if self.base_moves else ()),
            sensed.contact_points.ravel()])  # the same order as ``columns``

    def finish(self, m):
        """The first ``m`` rows as signals: desired - measured in the error columns, then each body's residual."""
        if not m:
            return {c: np.zeros(0) for c in self.columns + self.joints.names + self.base_log.names}
        rec = np.asfortranarray(self.rows[:m])  # (column-major: each signal below is one contiguous column of it)
        self._log_desired(rec)
        self._residuals(rec)
        return {**{c: rec[:, i] for i, c in enumerate(self.columns)}, **self.joints.signals(m), **self.base_log.signals(m)}

    def _log_desired(self, rec):
        n, n_arms, col = len(rec), self.n_arms, self.columns.index
        x_des, xd_des, xdd_des = trajectory_table(self.traj, rec[:, 0])
        o, e, de, dde = (col(f"{pre}x") for pre in ("obj_", "err_", "derr_", "dderr_"))
        rec[:, e:e + 3] = x_des - rec[:, o:o + 3]
        rec[:, de:de + 3] = xd_des - rec[:, de:de + 3]
        rec[:, dde:dde + 3] = xdd_des - rec[:, dde:dde + 3]
        p_des, v_des, a_des = desired_ee_motion_table(x_des, xd_des, xdd_des, self.grasp_points, self.offsets)
        w = 3 * n_arms
        p, e, de, dde = (col(f"ee1_{pre}x") for pre in ("", "err_", "derr_", "dderr_"))
        ee_err = p_des - rec[:, p:p + w].reshape(n, n_arms, 3)
        ee_err[:, :, 2] = wrap_angle(ee_err[:, :, 2])
        rec[:, e:e + w] = ee_err.reshape(n, w)
        rec[:, de:de + w] = (v_des - rec[:, de:de + w].reshape(n, n_arms, 3)).reshape(n, w)
        rec[:, dde:dde + w] = (a_des - rec[:, dde:dde + w].reshape(n, n_arms, 3)).reshape(n, w)

    def _residuals(self, rec):
        col = self.columns.index
        M_d, K_d, K_p = self.target
        Fc = rec[:, col("fc_x"):col("fc_x") + 3]

        def errors(prefix, cs):
            return [rec[:, [col(f"{prefix}{pre}{c}") for c in cs]] for pre in ("err_", "derr_", "dderr_")]

        out = [impedance_residuals(M_d, K_d, K_p, *errors("", ("x", "y", "theta")), Fc)]
        for a, g in enumerate(self.scenario.grasp_of_arm):  # the controlled coordinates and the force part of F_c
            cs = ("x", "y", "phi") if g.type == "rigid" else ("x", "y")
            k = len(cs)
            out.append(impedance_residuals(M_d[:k], K_d[:k], K_p[:k], *errors(f"ee{a + 1}_", cs), Fc[:, :k]))
        if self.base_moves:  # Eq. 18's base block: the full contact wrench (U_fc)
            out.append(impedance_residuals(M_d, K_d, K_p, *errors("base_", ("x", "y", "theta")), Fc))
        rec[:, self._res] = np.column_stack(out)

    def from_engine(self, out, plant):
        """The compiled engine's records (the loop's ``_run_compiled``) in this record's rows; returns the row count."""
        k_done = int(out["k_done"])
        m = k_done + 1
        q, v, qdd = out["q"], out["v"], out["qdd"]
        obj = out["object"]  # the measured pose, rate and acceleration (Plant.object_pose), 9 columns
        t = (np.arange(m) / self.scenario.simulation.control_rate)[:, None]
        ee_p = out["ee_pose"]
        blocks = [t, obj[:, :3], obj[:, :3], obj[:, 3:6], obj[:, 6:], out["contact_force"], out["contact_force_estimate"],
                  out["constraint_drift"], out["u"], out["u_cmd"], ee_p, ee_p, out["ee_velocity"], out["ee_acceleration"],
                  out["grasp_force"]]
        if self.base_moves:
            b = plant.layout.base
            blocks += [q[:, b], self.base_hold - q[:, b], -v[:, b], -qdd[:, b]]
        # the columns' order: what the loop logs, the residuals (filled at finish), the contact points
        blocks += [np.full((m, self._res.stop - self._res.start), np.nan), out["contact_points"]]
        self.rows = np.hstack(blocks) if m else np.zeros((0, len(self.columns)))
        assert self.rows.shape[1] == len(self.columns)
        self.joints.q = np.empty((m, len(self.joints.index)))
        self.joints.from_engine(q, m)
        self.base_log.from_engine(q, v, m)
        if m:
            self.offsets = grasp_offsets(self.scenario, ee_p[0].reshape(self.n_arms, 3), obj[0, :3])
        return m


class SpatialRecord:
    """The spatial run's columns, each sample's in full (the residuals at :meth:`finish`, from what was logged)."""

    def __init__(self, scenario, plant, n, target=None):
        self.scenario, self.plant = scenario, plant
        L = plant.layout
        self.n_arms = n_arms = len(L.arms)
        self.tau_names, self.cmd_names = command_names(scenario, plant)
        wrench = ("x", "y", "z", "nx", "ny", "nz")
        self.base_moves = len(L.base) > 0
        self.columns = (["t"] + [f"{pre}{c}" for pre in ("obj_", "err_", "derr_", "dderr_") for c in _POSE] + ["err_theta"]
                        + [f"fc_{c}" for c in wrench] + [f"fc_est_{c}" for c in wrench] + ["constraint_drift"] + self.tau_names
                        + self.cmd_names
                        + [f"ee{a + 1}_{c}" for a in range(n_arms) for c in _POSE]
                        + [f"ee{a + 1}_err_{c}" for a in range(n_arms) for c in ("x", "y", "z", "angle")]
                        + [f"fe{a + 1}_{c}" for a in range(n_arms) for c in ("x", "y", "z")]
                        + ([f"base_{c}" for c in _POSE] + [f"base_err_{c}" for c in ("x", "y", "z", "angle")] if self.base_moves else [])
                        + ["imp_res_object"] + [f"imp_res_ee{a + 1}" for a in range(n_arms)] + (["imp_res_base"] if self.base_moves else [])
                        + [f"contact{w + 1}_{k + 1}_{c}" for w, wall in enumerate(plant.walls) for k in range(len(wall.contact_points))
                           for c in ("x", "y", "z")])
        self.rows = np.full((n, len(self.columns)), np.nan)
        n_bodies = 1 + n_arms + int(self.base_moves)
        self._res = slice(self.columns.index("imp_res_object"), self.columns.index("imp_res_object") + n_bodies)
        # each body's (e, ed, edd, F) in the representation's coordinates, per sample, for impedance_residuals
        self._res_terms = np.full((n, n_bodies, 4, 6), np.nan)
        self.joints = JointLog(plant, n)
        self.base_log = FreeBaseLog(scenario, plant, n)
        # (the row, the residual terms, the joints and the base's log: memory_estimate)
        self.values_per_sample = len(self.columns) + n_bodies * 4 * 6 + len(self.joints.names) + self.base_log.values_per_sample
        self.M_d, self.K_d, self.K_p = _target(scenario, target)
        self.orientation = orientation_of(scenario)
        self.traj = make_trajectory(scenario.trajectory)
        self.grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in plant.grasps], float)
        model, data = plant.model, plant.data
        q, v = plant.initial_state()
        pin.framesForwardKinematics(model, data, q)
        R_obj0 = rpy_matrix(plant.object_pose(q, v)[0][3:])  # as the controllers measure it at t = 0
        self.R_rel = [R_obj0.T @ data.oMf[f].rotation for f in plant.frames["ee"]]
        if self.base_moves:
            d = scenario.base.desired_pose
            base_frame = plant.frames["base"]
            self.base_hold = ((np.asarray(d[:3], float), rpy_matrix(d[3:])) if d is not None
                              else (data.oMf[base_frame].translation.copy(), data.oMf[base_frame].rotation.copy()))

    def _frame_motion(self, fid, v, qdd):
        model, data = self.plant.model, self.plant.data
        M = data.oMf[fid]
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        tw = J @ v
        acc = J @ qdd + pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector
        return M.translation.copy(), M.rotation.copy(), tw[:3], tw[3:], acc[:3], acc[3:]

    def _errors(self, meas, des):
        """A body's (e, ed, edd) in the representation's coordinates (``meas``, ``des``: (p, R, v, omega, a, alpha))."""
        p, R, v, w, a, al = meas
        pd, Rd, vd, wd, ad, ald = des
        e_rot, ed_rot, edd_rot = self.orientation.body_errors(R, w, al, Rd, wd, ald)
        return np.concatenate([pd - p, e_rot]), np.concatenate([vd - v, ed_rot]), np.concatenate([ad - a, edd_rot])

    def sample(self, k, t, q, v, step):
        """Log sample ``k``: the plant's truth at t_k (world frame), what the controller commanded, each body's errors."""
        plant = self.plant
        sensed, qdd = step.sensed, step.after.qdd
        x, xd, xdd = plant.object_pose(q, v, qdd)
        ee = [self._frame_motion(fid, v, qdd) for fid in plant.frames["ee"]]
        base = self._frame_motion(plant.frames["base"], v, qdd) if self.base_moves else None
        self._log(k, t, x, xd, xdd, sensed.contact_force, step.info["contact_force_estimate"], sensed.constraint_error, step.u,
                  step.u_cmd, ee, [F[:3] for F in sensed.grasp_forces], base, sensed.contact_points.ravel())
        self.joints.sample(k, q)
        self.base_log.sample(k, q, v)

    def engine_spec(self, n):
        """What the compiled engine needs to log this record's rows itself (its twin of :meth:`_log`): the orientation
        representation, each end-effector's orientation relative to the object at t = 0, the grasps, the base pose held
        and the scenario's trajectory at the first ``n`` sample times."""
        t = np.arange(n) / self.scenario.simulation.control_rate
        x, xd, xdd = (np.ascontiguousarray(a) for a in trajectory_table(self.traj, t))
        pb, Rb = self.base_hold if self.base_moves else (np.zeros(3), np.eye(3))
        return {"orientation": self.orientation.name, "R_rel": [np.asarray(R, float) for R in self.R_rel],
                "grasp_points": self.grasp_points, "rigid": [int(g.type == "rigid") for g in self.plant.grasps],
                "base_moves": bool(self.base_moves), "base_hold_p": np.asarray(pb, float), "base_hold_R": np.asarray(Rb, float),
                "x_des": x, "xd_des": xd, "xdd_des": xdd, "columns": len(self.columns)}

    def from_engine(self, out, plant):
        """The compiled engine's rows (logged by its twin of :meth:`_log`, from :meth:`engine_spec`); returns the row count."""
        m = int(out["k_done"]) + 1
        if m:  # (none where the first sample stopped the run)
            self.rows[:m] = out["rows"]
            self.joints.from_engine(out["q"], m)
            self.base_log.from_engine(out["q"], out["v"], m)
            self._res_terms[:m] = out["residual_terms"].reshape(m, -1, 4, 6)
        return m

    def _log(self, k, t, x, xd, xdd, Fc, Fc_est, drift, u, u_cmd, ee_motions, grasp_forces, base_motion, contact_points):
        """Row ``k`` and its bodies' residual terms from the plant's truth at t_k: the object's measured pose, rate and
        acceleration, each end-effector's and the base's frame motion (p, R, v, omega, a, alpha), the grasp forces."""
        plant = self.plant
        x_des, xd_des, xdd_des = self.traj(t)
        des_obj = object_motion(x_des, xd_des, xdd_des)  # the desired motion of the object as a rigid body (Eq. 10)
        R_des = des_obj[1]
        # the object as the sensors see it (a flexible one: the composite CM, the measured segment's orientation)
        S_x, Sd_x = euler_rate_matrix(x[3:]), euler_rate_matrix_dot(x[3:], xd[3:])
        obj = (x[:3], rpy_matrix(x[3:]), xd[:3], S_x @ xd[3:], xdd[:3], S_x @ xdd[3:] + Sd_x @ xd[3:])
        euler = self.orientation.uses_rates
        Fc_gen = np.concatenate([Fc[:3], S_x.T @ Fc[3:]]) if euler else Fc
        terms = self._res_terms[k]
        if euler:  # the object's own coordinates, as its controllers use them
            terms[0, :3] = x_des - x, xd_des - xd, xdd_des - xdd
        else:
            terms[0, :3] = self._errors(obj, des_obj)
        terms[0, 3] = Fc_gen
        row = [t, *x, *(x_des - x), *(xd_des - xd), *(xdd_des - xdd), float(np.linalg.norm(log3(R_des @ obj[1].T))),
               *Fc, *Fc_est, drift, *u, *u_cmd]
        ee_pose, ee_err = [], []
        zero3 = np.zeros(3)
        for a, (p, R, ve, we, ae, ale) in enumerate(ee_motions):
            des = point_motion(des_obj, self.grasp_points[a])
            R_eff = R @ self.R_rel[a].T
            ee_pose += [*p, *rpy_of(R)]
            ee_err += [*(des[0] - p), float(np.linalg.norm(log3(R_des @ R_eff.T)))]
            terms[1 + a, :3] = self._errors((p, R_eff, ve, we, ae, ale), des)
            terms[1 + a, 3] = Fc_gen if plant.grasps[a].type == "rigid" else np.concatenate([Fc_gen[:3], zero3])
        row += ee_pose + ee_err + [float(f) for F in grasp_forces for f in F]
        if self.base_moves:
            bm = base_motion
            pb, Rb = self.base_hold
            row += [*bm[0], *rpy_of(bm[1]), *(pb - bm[0]), float(np.linalg.norm(log3(Rb @ bm[1].T)))]
            terms[-1, :3] = self._errors(bm, (pb, Rb, zero3, zero3, zero3, zero3))
            terms[-1, 3] = Fc_gen
        row += [np.nan] * (self._res.stop - self._res.start) + [*contact_points]
        self.rows[k] = row

    def finish(self, m):
        """The first ``m`` rows as signals, each body's residual filled in."""
        rec = self.rows[:m]
        terms = self._res_terms[:m]
        if m:
            rec[:, self._res] = np.column_stack([impedance_residuals(self.M_d, self.K_d, self.K_p, *terms[:, b].transpose(1, 0, 2))
                                                 for b in range(terms.shape[1])])
        return {**{c: rec[:, i].copy() for i, c in enumerate(self.columns)}, **self.joints.signals(m), **self.base_log.signals(m)}


def _target(scenario, target):
    """The diagonals (M_d, K_d, K_p) the residuals are measured against: ``target``, or the scenario's impedance."""
    imp = scenario.impedance
    return tuple(np.asarray(a, float) for a in (target if target is not None else (imp.M_d, imp.K_d, imp.K_p)))


def make_record(scenario, plant, n, target=None):
    """The record of the scenario's space, for ``n`` samples; ``target``: the (M_d, K_d, K_p) its residuals are measured
    against, each shape (pose_size,) (default the scenario's ``impedance``)."""
    return (PlanarRecord if scenario.space == "planar" else SpatialRecord)(scenario, plant, n, target)
