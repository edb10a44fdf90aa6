"""The spatial forms of IC, OIC and MIC (docs/control-laws.md; the paper's Eqs. 8-19 in 3-D).

Used on spatial scenarios (``space: spatial``): the
registered ``ic``, ``oic`` and ``mic`` classes name these as their
``spatial_form`` and :func:`~micbench.controllers.make_controller` picks it.

Conventions (world frame throughout):

* wrenches are (f, n); an end-effector's F_e,i acts at its grasp point
  (moment about that point), the contact wrench about the object's CM;
* the grasp matrix is G_i = [[I, 0], [skew(r_i), I]] for a rigid grasp and
  [[I], [skew(r_i)]] for a pivot, r_i = R r_i^0 (Eq. 7);
* velocities and accelerations of a body are (v, omega) and (a, alpha);
  J_C has the (v, omega) rows of every controlled frame (6 per body), so it is
  square for 6-joint arms (plus 6 base rows when the base is actuated).

Orientation (``impedance.orientation``):

* ``euler`` -- the paper's form: the object's pose is x = (x_G, delta), delta
  its (roll, pitch, yaw), omega = S(delta) delta' (Eq. 10), and Eq. 7 is
  written in these coordinates: M_delta = T^T M T, generalised forces
  T^T F, T = diag(I, S). The impedance (Eq. 8) acts on e = x_des - x and the
  contact estimate (Eq. 13) is the generalised force (f, S^T n). Each
  end-effector's orientation coordinates are the Euler angles of
  R_E R_rel^T, R_rel its orientation relative to the object at t = 0 (so they
  equal the object's when the grasp holds, as phi_E = theta + phi_i in the
  plane); U_fc puts the object's (f, S^T n) into every rigid-grasp block and
  its force part into pivot blocks. Where S is singular (|cos pitch| below
  :data:`EULER_SINGULARITY_MARGIN`) the controller raises a
  :class:`~micbench.errors.NumericalError` that names the body; the run
  stops there as diverged.
* ``rotation_vector`` -- singularity-free: the orientation error is
  log(R_des R^T), its rate omega_des - omega and its acceleration
  alpha_des - alpha; the estimate is the wrench itself, with the rotation's
  finite difference taken on SO(3)
  (:class:`~micbench.controllers.estimators.RotationFiniteDifferenceEstimator`).

A pivoted end-effector passes no moment, but a 6-joint arm must still be
told what to do with its wrist: its orientation rows hold the orientation
relative to the object at t = 0 with the same impedance and no contact term
(U_fc's force part only). This keeps J_C square.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from micbench.controllers.base import Controller, ImpedanceGains, ObjectLevelGains, free_floating_command, resolve_gains, weighted_pseudoinverse
from micbench.controllers.estimators import make_estimator
from micbench.controllers.task import make_trajectory
from micbench.errors import ControllerError, NumericalError, ScenarioError
from micbench.plant.model import SpatialObjectModel, SpatialRobotModel, wrap_angle
from micbench.rotations import cross, euler_rate_matrix, euler_rate_matrix_dot, euler_rates, skew
from micbench.rotations import log3 as _log3
from micbench.rotations import rpy_matrix as _rpy_matrix
from micbench.rotations import rpy_of as _rpy

__all__ = ["SpatialController", "SpatialObjectLevelController", "SpatialMIC", "SpatialOIC", "SpatialIC", "spatial_grasp_matrix",
           "skew", "euler_rate_matrix", "euler_rate_matrix_dot", "EULER_SINGULARITY_MARGIN"]

#: |cos(pitch)| below this is "S(delta) singular" (pitch within about 0.6 deg of +-90 deg)
EULER_SINGULARITY_MARGIN = 0.01


def spatial_grasp_matrix(R, grasp_points, types):
    """Spatial grasp matrix G (Eq. 7), shape (6, sum k_i): rigid [[I, 0], [skew(r), I]], pivot [[I], [skew(r)]], r = R r^0."""
    blocks = []
    for r0, kind in zip(np.asarray(grasp_points, float), types):
        r = R @ r0
        top = [np.eye(3)] + ([np.zeros((3, 3))] if kind == "rigid" else [])
        bottom = [skew(r)] + ([np.eye(3)] if kind == "rigid" else [])
        blocks.append(np.vstack([np.hstack(top), np.hstack(bottom)]))
    return np.hstack(blocks)


def _check_euler(rpy, body, name, t):
    if abs(math.cos(rpy[1])) < EULER_SINGULARITY_MARGIN:
        raise NumericalError(f"{name}: S(delta) of {body} is singular at t = {t:.3f} s (pitch {math.degrees(rpy[1]):.2f} deg; "
                             f"Euler angles, Eq. 10); use impedance.orientation: rotation_vector")


class SpatialController:
    """Base class of the spatial controllers (the planar :class:`~micbench.controllers.base.Controller`'s interface)."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    Gains: ClassVar[type] = ImpedanceGains
    uses_estimator: ClassVar[bool] = True
    spaces: ClassVar[tuple] = ("spatial",)

    def __init__(self, scenario, *, gains=None, robot_model=None, object_model=None, source=None):
        self.scenario = scenario
        self.gains, (self.M_d, self.K_d, self.K_p) = resolve_gains(self, scenario, gains, source=source, rows=6)
        imp = scenario.impedance
        self.robot = robot_model or SpatialRobotModel(scenario, source=source)
        self.object = object_model or SpatialObjectModel(scenario)
        self.period = scenario.simulation.control_period
        self.representation = imp.orientation
        self.estimator = make_estimator(scenario.estimator, self.period, dim=6, rotation=self.representation == "rotation_vector")
        self.trajectory = make_trajectory(scenario.trajectory)
        self.grasps = scenario.grasp_of_arm
        self.grasp_types = [g.type for g in self.grasps]
        self.grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in self.grasps], float)
        self.F_o = np.asarray(scenario.external_wrench, float)
        rob = self.robot
        self._floating = rob.base_moves and not rob.base_actuated
        n_rows = 6 * rob.n_arms + (6 if rob.base_actuated else 0)
        n_act = rob.n - (6 if rob.base_moves and not rob.base_actuated else 0)
        if n_rows != n_act:
            raise ControllerError(f"{self.name}: J_C is {n_rows}x{n_act}, not square: every end-effector controls 6 coordinates "
                                  f"({rob.n_arms} arm{'s' if rob.n_arms != 1 else ''}{' and the base' if rob.base_actuated else ''}) but the robot has {n_act} actuated "
                                  f"coordinates; spatial task-space control needs 6-joint arms")
        self.R_rel = None
        self.base_hold = None

    state_size = Controller.state_size  # (the estimator's, if the controller uses it)

    # -- measurements -----------------------------------------------------
    def object_state(self, m):
        """p, delta, R, S, omega and S' delta' of the measured object."""
        delta, delta_rate = m.x[3:], m.xd[3:]
        S = euler_rate_matrix(delta)
        return m.x[:3], delta, _rpy_matrix(delta), S, S @ delta_rate, euler_rate_matrix_dot(delta, delta_rate) @ delta_rate

    def initial_state(self, m):
        """Fix each end-effector's orientation relative to the object and the base pose to hold; the estimator's state."""
        rob = self.robot
        rob.update(m.q, m.v)
        R_obj = _rpy_matrix(m.x[3:])
        self.R_rel = [R_obj.T @ M.rotation for M, _, _ in rob.ee_terms()]
        if rob.base_moves:
            desired = self.scenario.base.desired_pose
            if desired is not None:
                self.base_hold = (np.asarray(desired[:3], float), _rpy_matrix(desired[3:]))
            else:
                Mb = rob.base_terms()[0]
                self.base_hold = (Mb.translation.copy(), Mb.rotation.copy())
        if not self.uses_estimator:
            return np.zeros(0)
        return self.estimator.initial_state(*self._estimator_sample(m))

    def _estimator_sample(self, m):
        if self.representation == "rotation_vector":
            p, _, R, _, omega, _ = self.object_state(m)
            return np.concatenate([p, R.ravel()]), np.concatenate([m.xd[:3], omega])
        return m.x, m.xd

    # -- the desired motion -------------------------------------------------
    def desired_object(self, t):
        """Desired object (p, R, v, omega, a, alpha) from the Euler-angle trajectory, with x_des, xd_des, xdd_des."""
        x, xd, xdd = self.trajectory(t)
        S = euler_rate_matrix(x[3:])
        omega = S @ xd[3:]
        alpha = S @ xdd[3:] + euler_rate_matrix_dot(x[3:], xd[3:]) @ xd[3:]
        return (x[:3], _rpy_matrix(x[3:]), xd[:3], omega, xdd[:3], alpha), (x, xd, xdd)

    def desired_ee(self, des, i):
        """Desired (p, R_eff, v, omega, a, alpha) of end-effector i (rigid-grasp kinematics; R_eff = R_E R_rel^T)."""
        p, R, v, w, a, al = des
        r = R @ self.grasp_points[i]
        wr = cross(w, r)
        return p + r, R, v + wr, w, a + cross(al, r) + cross(w, wr), al

    # -- one body's impedance ------------------------------------------------
    def block_command(self, t, body, meas, des, F_gen):
        """(a, alpha) that give one body the target impedance, and its errors (e, ed) in the representation.

        ``meas`` = (p, R_eff, v, omega); ``des`` = (p, R_eff, v, omega, a, alpha);
        ``F_gen`` the wrench term in the representation's coordinates (U_fc Fc_hat, or a measured wrench).
        """
        p, R, v, w = meas
        pd, Rd, vd, wd, ad, ald = des
        md, kd, kp = self.M_d, self.K_d, self.K_p
        e_lin, ed_lin = pd - p, vd - v
        a = ad + (kd[:3] * ed_lin + kp[:3] * e_lin + F_gen[:3]) / md[:3]
        if self.representation == "rotation_vector":
            e_rot, ed_rot = _log3(Rd @ R.T), wd - w
            alpha = ald + (kd[3:] * ed_rot + kp[3:] * e_rot + F_gen[3:]) / md[3:]
        else:
            delta, delta_d = _rpy(R), _rpy(Rd)
            _check_euler(delta, body, self.name, t)
            _check_euler(delta_d, f"{body}'s desired orientation", self.name, t)
            S = euler_rate_matrix(delta)
            rate, rate_d = euler_rates(delta, w), euler_rates(delta_d, wd)
            acc_d = euler_rates(delta_d, ald - euler_rate_matrix_dot(delta_d, rate_d) @ rate_d)
            e_rot, ed_rot = wrap_angle(delta_d - delta), rate_d - rate
            acc = acc_d + (kd[3:] * ed_rot + kp[3:] * e_rot + F_gen[3:]) / md[3:]
            alpha = S @ acc + euler_rate_matrix_dot(delta, rate) @ rate
        return np.concatenate([a, alpha]), np.concatenate([e_lin, e_rot]), np.concatenate([ed_lin, ed_rot])

    def to_generalised(self, wrench, R_eff):
        """A wrench in a body's representation coordinates: (f, S^T n) for Euler angles of R_eff, the wrench itself otherwise."""
        if self.representation == "rotation_vector":
            return wrench
        return np.concatenate([wrench[:3], euler_rate_matrix(_rpy(R_eff)).T @ wrench[3:]])

    def base_block(self, t, row, F_gen):
        """(a, wrench) of an actuated base's rows: hold its pose with the target impedance, the wrench term ``F_gen``
        (MIC: U_fc Fc_hat; OIC and IC: none); the base applies no end-effector wrench (Eq. 16)."""
        body, p, R, v, w = row[:5]
        pb, Rb = self.base_hold
        zero = np.zeros(3)
        a, _, _ = self.block_command(t, body, (p, R, v, w), (pb, Rb, zero, zero, zero, zero), F_gen)
        return a, np.zeros(6)

    # -- task space ----------------------------------------------------------
    def body_rows(self, m):
        """The controlled frames' (placement rotation R_eff, p, v, omega, J, Jdot v): base (if actuated) first, then each end-effector."""
        rob = self.robot
        rows = []
        if rob.base_actuated:
            M, J, b = rob.base_terms()
            tw = J @ m.v
            rows.append(("the base", M.translation, M.rotation, tw[:3], tw[3:], J, b))
        for i, (M, J, b) in enumerate(rob.ee_terms()):
            tw = J @ m.v
            rows.append((f"end-effector {i + 1}", M.translation, M.rotation @ self.R_rel[i].T, tw[:3], tw[3:], J, b))
        return rows

    #: J_C^-1 rhs with the planar controllers' clear error where J_C is singular
    solve_task = Controller.solve_task

    def task_acceleration_to_command(self, t, J, Jdv, a_task, wrench_task):
        """The command giving the controlled frames the accelerations ``a_task`` while they apply ``wrench_task`` (Eq. 5b, 16, 19).

        Fixed or actuated base: Q = H J_C^-1 (a - Jdot qdot) + C + J_C^T wrench.
        Free-floating: the generalised Jacobian J* = J_m - J_b H_b^-1 H_bm and
        H*, C* (:func:`~micbench.controllers.base.free_floating_command`, shared with the planar controllers).
        """
        rob = self.robot
        H, C = rob.H, rob.C
        if not self._floating:
            Q = H @ self.solve_task(t, J, a_task - Jdv) + C + J.T @ wrench_task
            if rob.base_actuated:
                # the base is commanded by a wrench (f, n) at its CM: Q_b = J_b^T (f, n) on the base coordinates
                Jbb = rob.base_terms()[1][:, :6]
                return np.concatenate([np.linalg.solve(Jbb.T, Q[:6]), Q[6:]])
            return Q
        return free_floating_command(self, t, H, C, J, np.arange(6), np.arange(6, rob.n), a_task - Jdv, wrench_task)

    def command(self, t, m, per_body):
        """Stack per-body (a, wrench) in :meth:`body_rows` order and map them to the command."""
        rows = self.body_rows(m)
        J = np.vstack([r[5] for r in rows])
        Jdv = np.concatenate([r[6] for r in rows])
        a = np.concatenate([pb[0] for pb in per_body])
        wrench = np.concatenate([pb[1] for pb in per_body])
        return self.task_acceleration_to_command(t, J, Jdv, a, wrench)

    def step(self, t, measurement, state):
        raise NotImplementedError


def _pad_wrench(F, kind):
    """A grasp's force (pivot, 3) or wrench (rigid, 6) as a 6-vector."""
    return np.asarray(F, float) if kind == "rigid" else np.concatenate([F, np.zeros(3)])


class SpatialObjectLevelController(SpatialController):
    """The object level shared by spatial OIC and MIC (Eq. 9-15 in 3-D)."""

    Gains = ObjectLevelGains

    def __init__(self, scenario, **kwargs):
        super().__init__(scenario, **kwargs)
        k = sum(6 if t == "rigid" else 3 for t in self.grasp_types)
        source = kwargs.get("source") or scenario.name
        for name in ("W", "F_int"):
            value = getattr(self.gains, name)
            if value is not None and (np.ndim(value) != 1 or len(value) != k):
                raise ScenarioError(f"must be a list of {k} numbers (one per end-effector force or moment component)",
                                    source=source, field=f"controllers.{self.name}.{name}")
        self._W = np.asarray(self.gains.W, float) if self.gains.W is not None else np.ones(k)
        F_int = self.gains.F_int
        self._F_int = np.asarray(F_int, float) if F_int is not None and any(F_int) else None

    def initial_state(self, m):
        """As :meth:`SpatialController.initial_state`, after checking that the grasps can move the object in all six directions.

        Raises
        ------
        ControllerError
            When the grasp matrix has rank below 6 (e.g. two pivots only: no
            moment about the line through them).
        """
        G = spatial_grasp_matrix(_rpy_matrix(m.x[3:]), self.grasp_points, self.grasp_types)
        rank = int(np.linalg.matrix_rank(G))
        if rank < 6:
            raise ControllerError(f"{self.name}: the grasp matrix has rank {rank}, not 6: these grasps "
                                  f"({', '.join(self.grasp_types)}) cannot apply every wrench to the object (two pivots "
                                  "cannot turn it about the line through them); weld a grasp or add a pivot off that line")
        return super().initial_state(m)

    def object_level(self, t, m, state):
        """The object's commanded (a, alpha), the contact estimate and F_e,req.

        Returns
        -------
        dict
            ``des`` (desired object motion), ``acc`` (commanded (a, alpha), (6,)),
            ``Fc_hat`` (the estimate as a wrench about the CM, (6,)),
            ``Fc_gen`` (the estimate in the representation's coordinates, (6,)),
            ``F_e_req`` (sum k_i,), ``state``, ``G``, ``R``, ``omega``.
        """
        p, delta, R, S, omega, Sdot_rate = self.object_state(m)
        des, (x_des, xd_des, xdd_des) = self.desired_object(t)
        G = spatial_grasp_matrix(R, self.grasp_points, self.grasp_types)
        G_Fe = G @ np.concatenate(m.grasp_forces)
        obj = self.object
        I_w = R @ obj.inertia @ R.T
        M6 = np.zeros((6, 6))
        M6[:3, :3] = obj.mass * np.eye(3)
        M6[3:, 3:] = I_w
        F_w = np.concatenate([np.zeros(3), cross(omega, I_w @ omega)])  # Eq. 7's F_omega (wrench form)
        if self.representation == "euler":
            _check_euler(delta, "the object", self.name, t)
            T = np.eye(6)
            T[3:, 3:] = S
            M_d6 = T.T @ M6 @ T
            F_w_gen = T.T @ (F_w + M6 @ np.concatenate([np.zeros(3), Sdot_rate]))
            Fc_gen, state = self.estimator.estimate(state, x=m.x, xd=m.xd, M=M_d6, F_omega=F_w_gen, F_o=T.T @ self.F_o,
                                                    G_Fe=T.T @ G_Fe, true_force=T.T @ np.asarray(m.true_contact_force, float))
            e, ed = x_des - m.x, xd_des - m.xd
            a_gen = xdd_des + (self.K_d * ed + self.K_p * e + Fc_gen) / self.M_d
            acc = np.concatenate([a_gen[:3], S @ a_gen[3:] + Sdot_rate])
            Fc_hat = np.concatenate([Fc_gen[:3], np.linalg.solve(S.T, Fc_gen[3:])])
        else:
            xs, xds = self._estimator_sample(m)
            Fc_hat, state = self.estimator.estimate(state, x=xs, xd=xds, M=M6, F_omega=F_w, F_o=self.F_o, G_Fe=G_Fe,
                                                    true_force=np.asarray(m.true_contact_force, float))
            Fc_gen = Fc_hat
            acc, _, _ = self.block_command(t, "the object", (p, R, m.xd[:3], omega), des, Fc_hat)
        G_pinv = weighted_pseudoinverse(G, self._W)
        F_e_req = G_pinv @ (M6 @ acc + F_w - (Fc_hat + self.F_o))  # Eq. 11 (Eq. 9 solved, minimum norm)
        if self._F_int is not None:  # Eq. 15
            F_e_req = F_e_req + self._F_int - G_pinv @ (G @ self._F_int)
        return {"des": des, "acc": acc, "Fc_hat": Fc_hat, "Fc_gen": Fc_gen, "F_e_req": F_e_req, "state": state, "G": G,
                "R": R, "omega": omega}

    def split_per_arm(self, F):
        """Split a stacked F_e vector into per-arm 6-vectors (pivots padded with a zero moment)."""
        out, i = [], 0
        for kind in self.grasp_types:
            k = 6 if kind == "rigid" else 3
            out.append(_pad_wrench(F[i:i + k], kind))
            i += k
        return out


class SpatialMIC(SpatialObjectLevelController):
    r"""Spatial Multiple Impedance Control: the same impedance at the object, every end-effector and the base (Eq. 8-19).

    Object level: F_e,req = G# {M M_d^-1 (M_d xdd_des + K_d ed + K_p e + Fc_hat) + F_omega - (Fc_hat + F_o)}
    (+ (1 - G# G) F_int), in the representation's coordinates (module notes).
    System level: each controlled body (base if actuated, each end-effector)
    gets a_cmd = xdd_des + M_d^-1 (K_d ed + K_p e + U_fc Fc_hat) (Eq. 18-19),
    converted to (a, alpha); Q = J_C^T (Ht a~ + Ct + (0; F_e,req)) (Eq. 16, 19).
    """

    name = "mic"
    summary = "Multiple Impedance Control, spatial form"

    def step(self, t, m, state):
        ol = self.object_level(t, m, state)
        self.robot.update(m.q, m.v)
        Fc_gen = ol["Fc_gen"]
        per_body = []
        rows = self.body_rows(m)
        k = 0
        if self.robot.base_actuated:
            per_body.append(self.base_block(t, rows[0], Fc_gen))
            k = 1
        F_req = self.split_per_arm(ol["F_e_req"])
        for i, kind in enumerate(self.grasp_types):
            body, p, R, v, w = rows[k + i][:5]
            U_fc = Fc_gen if kind == "rigid" else np.concatenate([Fc_gen[:3], np.zeros(3)])
            a, _, _ = self.block_command(t, body, (p, R, v, w), self.desired_ee(ol["des"], i), U_fc)
            per_body.append((a, F_req[i]))
        u = self.command(t, m, per_body)
        return u, ol["state"], {"contact_force_estimate": ol["Fc_hat"], "F_e_req": ol["F_e_req"]}


class SpatialOIC(SpatialObjectLevelController):
    r"""Spatial Object Impedance Control: the impedance at the object only.

    Object level as MIC. Each end-effector is driven with the acceleration the
    commanded object motion implies through rigid-grasp kinematics from the
    measured object rotation and rate: a_Ei = a_cmd + alpha_cmd x r_i +
    omega x (omega x r_i), alpha_Ei = alpha_cmd; Qt = Ht a~ + Ct + F_e,req,
    no end-effector error feedback. An actuated base is held with the target
    impedance (no force term).
    """

    name = "oic"
    summary = "Object Impedance Control, spatial form"

    def step(self, t, m, state):
        ol = self.object_level(t, m, state)
        self.robot.update(m.q, m.v)
        acc, R, omega = ol["acc"], ol["R"], ol["omega"]
        per_body = []
        rows = self.body_rows(m)
        if self.robot.base_actuated:
            per_body.append(self.base_block(t, rows[0], np.zeros(6)))
        F_req = self.split_per_arm(ol["F_e_req"])
        for i in range(len(self.grasp_types)):
            r = R @ self.grasp_points[i]
            a_lin = acc[:3] + cross(acc[3:], r) + cross(omega, cross(omega, r))
            per_body.append((np.concatenate([a_lin, acc[3:]]), F_req[i]))
        u = self.command(t, m, per_body)
        return u, ol["state"], {"contact_force_estimate": ol["Fc_hat"], "F_e_req": ol["F_e_req"]}


class SpatialIC(SpatialController):
    r"""Spatial standard impedance control at each end-effector, with its measured interaction wrench F_ext,i = -F_e,i.

    a_Ei,cmd = xdd_Ei,des + M_d^-1 (K_d ed_i + K_p e_i + F_ext,i) (in the
    representation's coordinates), Qt_i = Ht_i a_Ei,cmd + Ct_i - F_ext,i.
    An actuated base is held with the target impedance. No object model and
    no contact estimate (reported as NaN).
    """

    name = "ic"
    summary = "Standard impedance control at each end-effector, spatial form"
    uses_estimator = False

    def step(self, t, m, state):
        self.robot.update(m.q, m.v)
        des, _ = self.desired_object(t)
        per_body = []
        rows = self.body_rows(m)
        k = 0
        if self.robot.base_actuated:
            per_body.append(self.base_block(t, rows[0], np.zeros(6)))
            k = 1
        for i, kind in enumerate(self.grasp_types):
            body, p, R, v, w = rows[k + i][:5]
            F_ext = -_pad_wrench(m.grasp_forces[i], kind)
            a, _, _ = self.block_command(t, body, (p, R, v, w), self.desired_ee(des, i), self.to_generalised(F_ext, R))
            per_body.append((a, -F_ext))
        u = self.command(t, m, per_body)
        return u, state, {"contact_force_estimate": np.full(6, np.nan)}
