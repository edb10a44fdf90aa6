"""The controller interface and the helpers every controller shares, in the plane and in 3-D.

A controller sees the plant only through a :class:`Measurement` each sample
and through its models (:class:`~micbench.plant.RobotModel`,
:class:`~micbench.plant.ObjectModel`), built from the scenario. Its memory
(e.g. the estimator's sample ring) is an explicit flat state vector:

    u, state, info = controller.step(t, measurement, state)

so the closed loop is a map of (plant state, controller state) and can be
linearised with no special cases.

One :class:`Controller` serves both spaces: the scenario's
:class:`~micbench.scenario.space.Space` sizes every vector and the
controllers' :class:`~micbench.controllers.orientation.Orientation` writes
orientations (the plane's angle; Euler angles or the rotation vector in
3-D). The task-space helpers (:meth:`Controller.task_jacobian`,
:meth:`~Controller.task_desired`, :meth:`~Controller.task_error`,
:meth:`~Controller.task_impedance`, :meth:`~Controller.task_wrench`,
:meth:`~Controller.task_acceleration_to_command`) are the same calls in
both, so a law written with them runs in both.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from micbench.controllers.estimators import make_estimator
from micbench.controllers.orientation import orientation_of
from micbench.controllers.task import (
    ExponentialTrajectory,
    QuadraticTrajectory,
    desired_ee_motion,
    desired_ee_motion_table,
    grasp_offsets,
    make_trajectory,
    object_motion,
    point_motion,
    rigid_point_motion,
    trajectory_table,
)
from micbench.errors import ControllerError, NumericalError, ScenarioError, did_you_mean
from micbench.linalg import solve, solve_with_abs_det
from micbench.plant.closing import close_grasps
from micbench.plant.model import ObjectModel, RobotModel, build_model, model_spec, wrap_angle
from micbench.rotations import cross, euler_rate_matrix, euler_rate_matrix_dot, rpy_matrix, skew
from micbench.scenario.space import PLANAR

__all__ = ["Measurement", "Controller", "ObjectLevelController", "ObjectLevel", "ImpedanceGains", "ObjectLevelGains", "grasp_matrix",
           "general_grasp_matrix", "weighted_pseudoinverse", "parse_gains", "resolve_gains", "free_floating_command",
           "task_space_command"]


@dataclass(frozen=True)
class Measurement:
    """What the sensors give at one sample (read before the new command).

    Attributes
    ----------
    t : float
    q, v : ndarray, shape (n,)
        Robot coordinates and rates (base pose if it moves, then joints).
    x, xd : ndarray, shape (pose_size,)
        Object pose and its rate, measured directly: (x_G, y_G, theta) in
        the plane, (x_G, y_G, z_G, roll, pitch, yaw) and their rates in 3-D.
    grasp_forces : tuple of ndarray
        F_e of each arm: the wrist sensor's reading of the force (and, for a
        rigid grasp, moment) the end-effector applies to the object, world
        frame, with as many components as the grasp passes (2 or 3 in the
        plane, 3 or 6 in 3-D).
    true_contact_force : ndarray, shape (pose_size,)
        The real contact wrench; only the ``exact`` estimator may read it.
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    grasp_forces: tuple
    true_contact_force: np.ndarray


def grasp_matrix(orientation, grasp_points, types, space=PLANAR):
    """Grasp matrix G (Eq. 7), shape (pose_size, sum of k_i): G @ F_e is the end-effectors' wrench about the object's CM.

    ``orientation`` is the object's angle theta in the plane, its rotation
    matrix R in 3-D; r_i = R r_i^0 is grasp point i relative to the CM. In
    3-D a weld's block is [[1, 0], [skew(r_i), 1]], a force-only grasp's
    [[1], [skew(r_i)]] (:func:`general_grasp_matrix`). The plane's is that
    matrix's rows (x, y, n_z) in closed form: a pivot or RCC grasp
    [[1, 0], [0, 1], [-r_y, r_x]], a rigid one [[1, 0, 0], [0, 1, 0], [-r_y, r_x, 1]]
    (a test holds the two together).
    """
    if space.rotation_size != 1:
        return general_grasp_matrix(orientation, grasp_points, types, space)
    c, s = np.cos(orientation), np.sin(orientation)
    row0, row1, row2 = [], [], []
    for (x0, y0), kind in zip(np.asarray(grasp_points, float).tolist(), types):
        rx, ry = c * x0 - s * y0, s * x0 + c * y0
        if kind == "rigid":
            row0 += (1.0, 0.0, 0.0)
            row1 += (0.0, 1.0, 0.0)
            row2 += (-ry, rx, 1.0)
        else:
            row0 += (1.0, 0.0)
            row1 += (0.0, 1.0)
            row2 += (-ry, rx)
    return np.array((row0, row1, row2), float)


def general_grasp_matrix(R, grasp_points, types, space):
    """G (Eq. 7) from the 6-D blocks [[1, 0], [skew(r_i), 1]], restricted to the space's rows and each grasp's columns.

    ``R`` is the object's rotation matrix (3, 3); ``grasp_points`` r_i^0 of
    the space's size (a planar point is (x, y, 0)).
    """
    rows = list(space.task_rows)
    blocks = []
    for r0, kind in zip(np.asarray(grasp_points, float), types):
        r = np.asarray(R, float) @ np.concatenate([r0, np.zeros(3 - len(r0))])
        full = np.block([[np.eye(3), np.zeros((3, 3))], [skew(r), np.eye(3)]])
        blocks.append(full[np.ix_(rows, list(space.grasp_rows(kind)))])
    return np.hstack(blocks)


def weighted_pseudoinverse(G, W_diag):
    """G# = W^-1 G^T (G W^-1 G^T)^-1 (Eq. 12), shape (sum k_i, pose_size)."""
    GW = G / np.asarray(W_diag, float)  # G W^-1
    # G# = (A^-1 G W^-1)^T with A = G W^-1 G^T symmetric: one solve, no inverse
    return solve(GW @ G.T, GW).T


def parse_gains(cls, values, *, source, prefix):
    """Build a frozen gains dataclass from a mapping, strictly.

    Unknown keys and wrong shapes raise ScenarioError naming ``prefix.key``.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if values is not None and not isinstance(values, dict):
        raise ScenarioError(f"must be a mapping of gains ({', '.join(fields) or 'none'}), got {values!r}", source=source, field=prefix)
    values = dict(values or {})
    for key in values:
        if key not in fields:
            raise ScenarioError(f"unknown gain{did_you_mean(key, fields)}; allowed: {', '.join(fields) or '(none)'}", source=source,
                                field=f"{prefix}.{key}")
    kwargs = {}
    for key, raw in values.items():
        try:
            arr = np.asarray(raw, dtype=float)
        except (TypeError, ValueError):
            raise ScenarioError(f"must be a number or a list of numbers, got {raw!r}", source=source, field=f"{prefix}.{key}") from None
        if arr.ndim > 1 or not np.all(np.isfinite(arr)):
            raise ScenarioError(f"must be a finite number or a flat list of numbers, got {raw!r}", source=source, field=f"{prefix}.{key}")
        kwargs[key] = tuple(arr.tolist()) if arr.ndim else float(arr)
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ScenarioError(str(exc), source=source, field=prefix) from None


def task_space_command(controller, t, H, C, J, rhs, wrench, null_torque=None):
    """The generalised force Q that gives the controlled coordinates J qdd = rhs while they apply ``wrench`` (Eq. 5b).

    The one task-space solve of every law (and of the linearisation, which
    differentiates the laws). With as many actuated coordinates as
    controlled ones (J square) it is Q = H J^-1 rhs + C + J^T F, J^-1 by
    ``controller.solve_task``: today's law, operation for operation. With
    more (a redundant arm: J is m x n, m < n) it is the dynamically
    consistent form (Khatib's operational space):

        Q = J^T Lambda (rhs + J H^-1 C) + J^T F + (I - J^T Jbar^T) tau_0,
        Lambda = (J H^-1 J^T)^-1,   Jbar = H^-1 J^T Lambda,

    which gives the same J qdd = rhs for any ``null_torque`` tau_0 (shape
    (n,); None: zero): the posture torque acts in the null space only
    (J H^-1 (I - J^T Jbar^T) = 0), so it does no work on the task.
    ``H``, ``C``, ``J``, ``rhs``: shapes (n, n), (n,), (m, n), (m,).

    Raises
    ------
    ControllerError
        Where J has more rows than columns (fewer joints than coordinates).
    NumericalError
        Where J loses rank (a kinematic singularity), by the Hadamard ratio
        of :meth:`Controller.solve_task` (of J J^T's rows for a wide J).
    """
    m, n = J.shape
    if m == n:
        return H @ controller.solve_task(t, J, rhs) + C + J.T @ wrench
    if m > n:  # (fewer joints than controlled coordinates: no J_C^-1, and no law that needs one)
        raise ControllerError(getattr(controller, "_not_square", "") or f"{controller.name}: J_C is {m}x{n}: more rows than joints")
    tau0 = np.zeros(n) if null_torque is None else null_torque
    gram, norms2 = J @ J.T, np.einsum("ij,ij->i", J, J)
    sign, logdet = np.linalg.slogdet(gram)  # (Hadamard for the Gram matrix: det(J J^T) <= prod |row|^2, 0 at a singularity)
    if sign <= 0 or logdet < 2 * math.log(1e-6) + float(np.log(norms2).sum()):
        raise NumericalError(f"{controller.name}: J_C is singular at t = {t:.3f} s (an arm is at a kinematic singularity)")
    X = solve(H, np.column_stack([J.T, C, tau0]))  # H^-1 [J^T, C, tau_0]
    inv_lambda = J @ X[:, :m]  # J H^-1 J^T, the task-space inertia's inverse
    y = solve(inv_lambda, np.column_stack([rhs + J @ X[:, m], J @ X[:, m + 1]]))  # Lambda (rhs + J H^-1 C), Lambda J H^-1 tau_0
    return J.T @ (y[:, 0] - y[:, 1] + wrench) + tau0


def free_floating_command(controller, t, H, C, J, b, j, rhs, wrench, null_torque=None):
    """Joint torques giving the controlled frames J qdd = rhs on an unactuated base, while they apply ``wrench``.

    The base rows H_b qdd_b + H_bm qdd_m + C_b = -J_b^T F give qdd_b, so
    H* qdd_m + C* = tau - J*^T F with H* = H_m - H_mb H_b^-1 H_bm,
    C* = C_m - H_mb H_b^-1 C_b and the generalised Jacobian
    J* = J_m - J_b H_b^-1 H_bm (``b``, ``j``: the base's and the joints'
    coordinates; ``rhs`` = a - Jdot qdot). The joints' law is then
    :func:`task_space_command` on (H*, C*, J*), redundant arms and their
    null-space torque (``null_torque``, the joints' entries) included.
    """
    Hb_inv_Hbm = solve(H[np.ix_(b, b)], np.column_stack([H[np.ix_(b, j)], C[b], J[:, b].T]))
    nj = len(j)
    Hbm_part, Cb_part, Jb_part = Hb_inv_Hbm[:, :nj], Hb_inv_Hbm[:, nj], Hb_inv_Hbm[:, nj + 1:]
    H_star = H[np.ix_(j, j)] - H[np.ix_(j, b)] @ Hbm_part
    C_star = C[j] - H[np.ix_(j, b)] @ Cb_part
    J_b = J[:, b]
    J_star = J[:, j] - J_b @ Hbm_part
    base_bias = J_b @ (Cb_part + Jb_part @ wrench)
    return task_space_command(controller, t, H_star, C_star, J_star, rhs + base_bias, wrench,
                              None if null_torque is None else null_torque[j])


def resolve_gains(controller, scenario, gains=None, *, source=None):
    """A controller's gains and target impedance diagonals (M_d, K_d, K_p).

    ``gains`` None reads the scenario's ``controllers.<name>`` entry (or the
    ``"module:Class"`` key) over the dataclass defaults. Gains deriving from
    :class:`ImpedanceGains` may carry their own impedance, which must have
    the pose's size (3 planar, 6 spatial); the rest is the scenario's.
    """
    source = source or scenario.name
    rows = scenario.geometry.pose_size
    if gains is None:
        # options live under the registered name or the "module:Class" string
        key = f"{type(controller).__module__}:{type(controller).__qualname__}"
        if key not in scenario.controllers:
            key = controller.name
        gains = parse_gains(controller.Gains, scenario.controllers.get(key, {}), source=source, prefix=f"controllers.{key}")
    imp = scenario.impedance
    own = [getattr(gains, n) if isinstance(gains, ImpedanceGains) else None for n in ("M_d", "K_d", "K_p")]
    for n, o in zip(("M_d", "K_d", "K_p"), own):
        if o is not None and len(o) != rows:
            what = "a planar scenario (x, y, theta)" if rows == 3 else "a spatial scenario (x, y, z and three orientation rows)"
            raise ScenarioError(f"must be a list of {rows} entries in {what}, got {len(o)}", source=source,
                                field=f"controllers.{controller.name}.{n}")
    return gains, tuple(np.asarray(o if o is not None else d, float) for o, d in zip(own, (imp.M_d, imp.K_d, imp.K_p)))


#: the null-space posture gains' upper bound (1/s^2 and 1/s, per unit of the joints' inertia)
MAX_NULL_GAIN = 1e6


@dataclass(frozen=True)
class ImpedanceGains:
    """A controller's own target impedance, if it differs from the scenario's, and its redundant arms' posture.

    Attributes
    ----------
    M_d, K_d, K_p : tuple of float or None
        Each a diagonal of the pose's size ((x, y, theta), or (x, y, z) and
        three orientation rows in 3-D); ``None`` takes the scenario's
        ``impedance`` value. M_d positive definite, K_d and K_p positive
        semi-definite.
    null_stiffness : float
        Where an arm has more joints than its end-effector controls: the
        stiffness that holds the posture in the null space of J_C, per unit
        of the joints' inertia (tau_0 = H_jj (K_n (q_posture - q) - D_n qdot)),
        1/s^2, from 0 to 1e6 (default 100: a 10 rad/s posture mode on any
        arm, far below a 1 kHz loop's limit; 0 leaves the null space to drift).
    null_damping : float
        Its damping, per unit of the joints' inertia, 1/s, from 0 to 1e6
        (default 20: critically damped with the default stiffness).
    posture : tuple of float or None
        The joint angles held in the null space, rad, every arm's joints in
        order (default: the scenario's initial joints).
    """

    M_d: tuple | None = None
    K_d: tuple | None = None
    K_p: tuple | None = None
    null_stiffness: float = 100.0
    null_damping: float = 20.0
    posture: tuple | None = None

    def __post_init__(self):
        for name in ("null_stiffness", "null_damping"):
            value = getattr(self, name)
            if np.ndim(value) != 0 or not 0 <= value <= MAX_NULL_GAIN:
                raise ValueError(f"{name} must be a number from 0 to {MAX_NULL_GAIN:g} (1/s^2; 1/s for the damping: per unit "
                                 f"of the joints' inertia), got {value!r}")
        if self.posture is not None and np.ndim(self.posture) != 1:
            raise ValueError(f"posture must be a list of joint angles (rad), every arm's joints in order, got {self.posture!r}")
        for name, strict in (("M_d", True), ("K_d", False), ("K_p", False)):
            value = getattr(self, name)
            if value is None:
                continue
            if np.ndim(value) != 1 or len(value) not in (3, 6):
                raise ValueError(f"{name} must be a list of 3 entries (planar: x, y, theta) or 6 (spatial: x, y, z and three "
                                 f"orientation rows), got {value!r}")
            if any((v <= 0) if strict else (v < 0) for v in value):
                raise ValueError(f"{name} must be positive {'definite' if strict else 'semi-definite'} (diagonal entries "
                                 f"{'> 0' if strict else '>= 0'}), got {list(value)}")


@dataclass(frozen=True)
class ObjectLevelGains(ImpedanceGains):
    """Options of a controller with an object level (OIC, MIC).

    Attributes
    ----------
    M_d, K_d, K_p : tuple of float or None
        This controller's own target impedance (default: the scenario's).
    W : tuple of float or None
        Diagonal of the grasp-matrix weighting W of Eq. 12, one entry per
        end-effector force component (default: identity).
    F_int : tuple of float or None
        Internal force F_int of Eq. 15, same size (default: zero).
    """

    W: tuple | None = None
    F_int: tuple | None = None

    def __post_init__(self):
        super().__post_init__()
        for name in ("W", "F_int"):
            if getattr(self, name) is not None and np.ndim(getattr(self, name)) != 1:
                raise ValueError(f"{name} must be a list (one entry per end-effector force component), got {getattr(self, name)!r}")
        if self.W is not None and any(w <= 0 for w in self.W):
            raise ValueError("W must be a positive diagonal (all entries > 0)")


#: the desired motion is tabulated at the sample times for runs of at most this many samples
_TABLE_MAX_SAMPLES = 200_000


def _initial_joints(scenario, source=None):
    """Every arm's initial joint angles, in order, flat: the scenario's ``q0``, or where one is left out (auto), the angles
    the plant starts from (:func:`micbench.plant.closing.close_grasps` on the scenario's model: the same solution)."""
    if not scenario.arms:
        return np.zeros(0)
    if all(a.q0 is not None for a in scenario.arms):
        return np.concatenate([np.asarray(a.q0, float) for a in scenario.arms])
    model, layout, frames = build_model(scenario, include_object=True, source=source)
    return np.concatenate([np.asarray(q, float) for q in close_grasps(model, layout, frames, scenario).q0])


@dataclass(frozen=True)
class TaskBody:
    """One controlled body's block of x~: ``rows`` (a slice of x~) and, inside it, its orientation rows ``rotation``."""

    name: str
    rows: slice
    rotation: slice


class Controller:
    """Base class of micbench controllers, in the plane and in 3-D.

    Subclasses set ``name``, ``summary`` and ``Gains`` (a frozen dataclass
    with defaults, checked in ``__post_init__``) and implement :meth:`step`.

    Parameters
    ----------
    scenario : Scenario
        The task, the target impedance and the estimator come from here.
    gains : Gains, optional
        Default: the scenario's ``controllers.<name>`` entry over the
        dataclass defaults.
    robot_model, object_model : optional
        The controller's models; default: built from the scenario (exact).

    Notes
    -----
    The controlled coordinates x~ (Eq. 3) are the base's pose when the base
    is actuated, then each end-effector's controlled coordinates: its
    position and, for a weld (or an arm with a joint for every pose
    coordinate: a 3-D arm's wrist), its orientation. Orientation rows hold
    the :attr:`orientation` representation's coordinates (the angle in the
    plane); their rates and accelerations in ``J_C qdot`` are omega and
    alpha. An end-effector's orientation is compared with the object's
    desired one through its orientation relative to the object at t = 0:
    in the plane phi_E against theta_des + (phi_E - theta)(0), in 3-D
    R_E R_rel^T against R_des with R_rel = R(0)^T R_E(0).
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    Gains: ClassVar[type] = ImpedanceGains
    #: whether the controller uses the scenario's contact-force estimator
    uses_estimator: ClassVar[bool] = True
    #: the spaces the controller's law is written for (a plug-in for one space says so here)
    spaces: ClassVar[tuple] = ("planar", "spatial")
    #: the compiled engine's twin of this law ("ic", "oic", "mic"), declared by the class itself, or None: a subclass,
    #: which may change any law, and a plug-in run on the Python engine (:meth:`engine_spec`)
    engine_kind: ClassVar[str | None] = None

    def __init__(self, scenario, *, gains=None, robot_model=None, object_model=None, source=None):
        self.scenario = scenario
        self.space = space = scenario.geometry
        #: the plane (one orientation coordinate), where the closed forms apply
        self.planar = space.rotation_size == 1
        self.orientation = orientation_of(scenario)
        self.gains, (self.M_d, self.K_d, self.K_p) = resolve_gains(self, scenario, gains, source=source)
        self.robot = robot_model or RobotModel(scenario, source=source)
        self.object = object_model or ObjectModel(scenario)
        self.period = scenario.simulation.control_period
        self.estimator = make_estimator(scenario.estimator, self.period, dim=space.pose_size,
                                        rotation=self.orientation.name == "rotation_vector")
        self.trajectory = make_trajectory(scenario.trajectory)
        self.grasps = scenario.grasp_of_arm
        self.grasp_types = [g.type for g in self.grasps]
        self.grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in self.grasps], float)
        self.F_o = np.asarray(scenario.external_wrench, float)
        # each end-effector's controlled components of its pose: the position, and the orientation for a weld or where
        # the arm has a joint for every pose coordinate (a 3-D arm's wrist must be told what to do), unless its grasp
        # leaves the wrist to the posture (grasps.i.wrist)
        P, d = space.pose_size, space.dim
        joints = [len(a) for a in self.robot.layout.arms]

        def oriented(i, g):
            wrist = getattr(g, "wrist", "auto")
            return g.type == "rigid" or wrist == "task" or (wrist == "auto" and joints[i] >= P)

        self.ee_rows = [list(range(P)) if oriented(i, g) else list(range(d)) for i, g in enumerate(self.grasps)]
        self.offsets = None
        self.R_rel = None
        self.base_hold = None
        self._task_layout()
        # the posture a redundant arm holds in J_C's null space: every arm joint, in the robot's coordinates (q = the
        # measurement's q: the base's then the arms')
        self._joint_index = np.concatenate([np.asarray(a, int) for a in self.robot.layout.arms]) if self.robot.layout.arms else \
            np.zeros(0, int)
        initial = _initial_joints(scenario, source)
        posture = getattr(self.gains, "posture", None)
        if posture is not None and len(posture) != len(initial):
            raise ScenarioError(f"must have one angle per arm joint ({len(initial)}: every arm's, in order), got {len(posture)}",
                                source=source or scenario.name, field=f"controllers.{self.name}.posture")
        self.posture = np.asarray(posture if posture is not None else initial, float)
        self._null_k = float(getattr(self.gains, "null_stiffness", 0.0))
        self._null_d = float(getattr(self.gains, "null_damping", 0.0))

    # ------------------------------------------------------------------
    @property
    def state_size(self):
        """Length of the flat controller state."""
        return self.estimator.state_size if self.uses_estimator else 0

    def initial_state(self, measurement):
        """Controller state before the first sample, shape (state_size,).

        Also fixes the task's grasp offsets (RCC rest offset; each
        end-effector's orientation relative to the object) and the base pose
        to hold, from this first measurement.
        """
        m = measurement
        rob = self.robot
        rob.update(m.q, m.v)
        if self.planar:
            ee = rob.ee_terms()[0]
            self.offsets = grasp_offsets(self.scenario, ee, m.x)
            for a, rows in enumerate(self.ee_rows):  # a pivoted wrist that is controlled: its initial angle relative to the object
                if len(rows) == 3 and self.grasp_types[a] != "rigid":
                    self.offsets[a, 2] = ee[a, 2] - m.x[2]
        else:
            R_obj = rpy_matrix(m.x[3:])
            self.R_rel = [R_obj.T @ R for R in rob.ee_rotations()]
        if rob.base_moves:
            desired = self.scenario.base.desired_pose
            if desired is not None:
                self.base_hold = self._pose_coordinates(np.asarray(desired, float))
            else:
                self.base_hold = self.base_terms(m.q)[0].copy()
        if not self.uses_estimator:
            return np.zeros(0)
        return self.estimator.initial_state(*self._estimator_sample(m))

    def step(self, t, measurement, state):
        """One control sample.

        Returns
        -------
        u : ndarray, shape (nu,)
            The command (base wrench if the base is actuated, then joint
            torques), before actuator limits.
        state : ndarray, shape (state_size,)
        info : dict
            At least ``"contact_force_estimate"`` (shape (pose_size,); NaN
            for a law without one).
        """
        raise NotImplementedError

    def target_impedance(self):
        """The target impedance this law renders: what a run's impedance residuals are measured against.

        The default is the scenario's ``impedance`` (every built-in law's
        target). A law that renders another one declares it here; the run's
        ``imp_res_*`` columns, its ``impedance_residual_rms_*`` and
        ``contact_force_error_rms`` are then measured against it, the
        result's ``extras["target_impedance"]`` and ``metrics.target_impedance``
        say ``"controller"`` and micbench compare's tables say so
        (:func:`micbench.sim.arguments.target_impedance` checks it).

        Returns
        -------
        M_d, K_d, K_p : ndarray, each shape (pose_size,)
            The diagonals, in the pose's rows (3 in the plane: x, y, theta;
            6 in 3-D); M_d > 0, K_d and K_p >= 0.
        """
        imp = self.scenario.impedance
        return np.asarray(imp.M_d, float), np.asarray(imp.K_d, float), np.asarray(imp.K_p, float)

    # -- the compiled engine's view ---------------------------------------
    def engine_unsupported(self):
        """Why the compiled engine has no twin of this controller ("" when it has): see :attr:`engine_kind`."""
        if type(self).__dict__.get("engine_kind") is None:
            return f"it runs the built-in ic, oic and mic only, not {type(self).__module__}:{type(self).__qualname__}"
        if type(self.robot) is not RobotModel or type(self.object) is not ObjectModel:
            return "it runs the built-in robot and object models only"
        if self.uses_estimator and self.estimator.engine_spec() is None:
            return f"it runs the built-in estimators only, not {type(self.estimator).__qualname__}"
        if self._not_square:
            return "it runs end-effectors that control what their grasp passes only (not a pivoted wrist with a joint to spare)"
        if self.planar and (self._wrench_rows is not None or self._ufc_mask is not None):
            return "it runs end-effectors that control what their grasp passes only (not a pivoted wrist with a joint to spare)"
        return ""

    def engine_spec(self, x0):
        """Every constant of this controller as plain data, for the compiled engine, or None where it has no twin.

        Read after :meth:`initial_state` (the end-effector offsets and the
        base pose to hold are fixed then); ``x0`` is the first measured
        object pose (the object's mass matrix there). The engine runs the law
        its ``kind`` names with these numbers and the estimator's
        :meth:`~micbench.controllers.estimators.ContactEstimator.engine_spec`.
        """
        if self.engine_unsupported():
            return None
        kind = type(self).__dict__["engine_kind"]
        estimator = {"type": "exact", "formula": "second_difference", "m": 1, "dt": 1.0, "alpha": 0.0, "dim": 3, "rotation": False}
        if self.uses_estimator:
            estimator = self.estimator.engine_spec()
        object_level = kind != "ic"
        k = sum(self.space.grasp_size(t) for t in self.grasp_types)
        F_int = getattr(self, "_F_int", None)
        rob = self.robot
        if not self.planar:
            return {**self._engine_spec_spatial(kind, estimator, k, F_int), "null_space": self._null_space_spec()}
        return {
            "name": self.name, "kind": kind, "null_space": self._null_space_spec(),
            "robot": {"model": model_spec(rob.model), "ee_frames": [int(f) for f in rob.frames["ee"]]},
            "estimator": estimator,
            "floating": bool(self._floating), "base_actuated": bool(rob.base_actuated), "n_base_rows": int(self._n_base_rows),
            "n_base": len(rob.layout.base),
            "ee_index": [int(i) for i in self._ee_index], "ufc_index": [int(i) for i in self._ufc_index],
            "angle_rows": [int(i) for i in self._angle_rows], "grasp_rigid": [int(t == "rigid") for t in self.grasp_types],
            "M_d": self.M_d, "K_d": self.K_d, "K_p": self.K_p, "F_o": self.F_o,
            "md_t": self._md_t, "kd_t": self._kd_t, "kp_t": self._kp_t,
            "W": np.asarray(getattr(self, "_W", np.ones(k)), float), "F_int": np.zeros(k) if F_int is None else np.asarray(F_int, float),
            "has_F_int": F_int is not None,
            "M_object": np.asarray(self.object.mass_matrix(x0), float) if object_level else np.eye(3),
            "grasp_points": self.grasp_points,
            "base_hold": np.asarray(self.base_hold, float) if self.base_hold is not None and len(self.base_hold) == 3 else np.zeros(3),
        }

    def _null_space_spec(self):
        """The posture a redundant arm holds (:meth:`null_torque`), for the engine."""
        return {"redundant": bool(self.redundant), "posture": np.asarray(self.posture, float), "k": self._null_k, "d": self._null_d,
                "joints": [int(j) for j in self._joint_index]}

    def _engine_spec_spatial(self, kind, estimator, k, F_int):
        """:meth:`engine_spec` in 3-D: the general forms' constants (the task's bodies, U_fc's mask, where F_e goes, each
        end-effector's orientation relative to the object at t = 0, the object's inertia in its frame)."""
        rob = self.robot
        if kind == "ic":  # (the exact estimator's shape, unused)
            estimator = {**estimator, "dim": 6, "rotation": False}
        return {
            "name": self.name, "kind": kind, "orientation": self.orientation.name,
            "robot": {"model": model_spec(rob.model), "ee_frames": [int(f) for f in rob.frames["ee"]]},
            "estimator": estimator, "floating": bool(self._floating), "base_actuated": bool(rob.base_actuated),
            "n_base_rows": int(self._n_base_rows), "n_base": len(rob.layout.base),
            "base_frame": int(rob.frames["base"]) if rob.base_moves else -1,
            "ee_index": [int(i) for i in self._ee_index], "ufc_index": [int(i) for i in self._ufc_index],
            "angle_rows": [int(i) for i in self._angle_rows], "grasp_rigid": [int(t == "rigid") for t in self.grasp_types],
            "wrench_rows": [] if self._wrench_rows is None else [int(i) for i in self._wrench_rows],
            "ufc_mask": np.zeros(0) if self._ufc_mask is None else np.asarray(self._ufc_mask, float),
            "bodies": [(b.name, b.rows.start, b.rows.stop, b.rotation.start, b.rotation.stop) for b in self.bodies],
            "M_d": self.M_d, "K_d": self.K_d, "K_p": self.K_p, "F_o": self.F_o,
            "md_t": self._md_t, "kd_t": self._kd_t, "kp_t": self._kp_t,
            "W": np.asarray(getattr(self, "_W", np.ones(k)), float), "F_int": np.zeros(k) if F_int is None else np.asarray(F_int, float),
            "has_F_int": F_int is not None, "mass": float(self.object.mass), "inertia": np.asarray(self.object.inertia, float),
            "grasp_points": self.grasp_points, "R_rel": [np.asarray(R, float) for R in self.R_rel],
            "base_hold": np.zeros(0) if self.base_hold is None else np.asarray(self.base_hold, float),
        }

    def engine_tables(self, n, rate):
        """The desired object motion and (in the plane) x~_des, its rate and acceleration at the first ``n`` sample times,
        shape (n, .); the 3-D laws compute x~_des from the object's in the engine."""
        t = np.arange(n) / rate  # the simulator's sample times k / rate
        x, xd, xdd = trajectory_table(self.trajectory, t)
        if not self.planar:
            return {"x_des": np.ascontiguousarray(x), "xd_des": np.ascontiguousarray(xd), "xdd_des": np.ascontiguousarray(xdd)}
        p, v, a = self.task_desired_table(x, xd, xdd)
        return {"x_des": x, "xd_des": xd, "xdd_des": xdd, "xt_des": np.ascontiguousarray(p), "vt_des": np.ascontiguousarray(v),
                "at_des": np.ascontiguousarray(a)}

    # -- the object ---------------------------------------------------------
    def object_errors(self, t, m):
        """Desired object motion and the errors e = x_des - x, ed in the pose's coordinates (Eq. 8)."""
        x_des, xd_des, xdd_des = self._desired_object(t)
        return x_des, xd_des, xdd_des, x_des - m.x, xd_des - m.xd

    def object_rotation(self, m):
        """The measured object's rotation matrix R and angular velocity omega (3-D; Eq. 10)."""
        return rpy_matrix(m.x[3:]), euler_rate_matrix(m.x[3:]) @ m.xd[3:]

    def _estimator_sample(self, m):
        """What the estimator differences: the pose and its rate, or (rotation vector) (x_G, R) and (v, omega)."""
        if self.orientation.name == "rotation_vector":
            R, omega = self.object_rotation(m)
            return np.concatenate([m.x[:3], R.ravel()]), np.concatenate([m.xd[:3], omega])
        return m.x, m.xd

    def _pose_coordinates(self, pose):
        """A pose of the scenario's coordinates (x, theta or x, roll, pitch, yaw) in x~'s: position, then orientation."""
        if self.planar:
            return np.array(pose, float)
        return np.concatenate([pose[:3], self.orientation.coordinates(rpy_matrix(pose[3:]))])

    def _frame_coordinates(self, position, R):
        """A frame's placement in x~'s coordinates: position, then the orientation's coordinates."""
        return np.concatenate([np.asarray(position, float)[:self.space.dim], self.orientation.coordinates(R)])

    # -- the desired motion at the sample times, tabulated once -----------
    # A cache, not an approximation: the tables hold the numbers that
    # ``self.trajectory(t)`` and ``desired_ee_motion`` give, bit for bit
    # (``trajectory.table`` and ``desired_ee_motion_table`` do the same
    # operations elementwise). A time off the scenario's sample grid, a
    # trajectory of another type, or arguments that are not the table's row
    # take the direct computation.
    def _sample_table(self):
        tab = getattr(self, "_table", None)
        traj = self.trajectory
        if tab is not None and tab["traj"] is traj:
            return tab
        tab = {"traj": traj, "t": None, "ee": None}
        sim = self.scenario.simulation
        n = sim.samples + 1
        if type(traj) in (ExponentialTrajectory, QuadraticTrajectory) and n <= _TABLE_MAX_SAMPLES:
            t = np.arange(n) / sim.control_rate  # the simulator's sample times k / rate
            tab["t"], tab["rate"] = t, sim.control_rate
            tab["x"], tab["xd"], tab["xdd"] = traj.table(t)
        self._table = tab
        self._table_k = None
        return tab

    def _desired_object(self, t):
        """``self.trajectory(t)`` (fresh arrays), read from the sample table when ``t`` is a sample time."""
        tab = self._sample_table()
        ts = tab["t"]
        if ts is not None and 0.0 <= t <= ts[-1] and math.copysign(1.0, t) > 0.0:
            k = int(t * tab["rate"] + 0.5)
            if ts[k] == t:
                self._table_k = k
                return tab["x"][k].copy(), tab["xd"][k].copy(), tab["xdd"][k].copy()
        self._table_k = None
        return self.trajectory(t)

    def _desired_ee_rows(self, x_des, xd_des, xdd_des):
        """``desired_ee_motion(x_des, xd_des, xdd_des, grasp_points, offsets)`` (the plane), from the sample table
        when the arguments are the row of the last :meth:`_desired_object` (read-only views then)."""
        tab = getattr(self, "_table", None)
        k = getattr(self, "_table_k", None)
        if (k is not None and tab is not None and tab["traj"] is self.trajectory
                and all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in (x_des, xd_des, xdd_des, self.offsets, self.grasp_points))):
            ee = tab["ee"]
            key = (self.offsets.tobytes(), self.offsets.shape, self.grasp_points.tobytes(), self.grasp_points.shape)
            if ee is None or ee["key"] != key:
                p, v, a = desired_ee_motion_table(tab["x"], tab["xd"], tab["xdd"], self.grasp_points, self.offsets)
                for arr in (p, v, a):
                    arr.flags.writeable = False
                ee = tab["ee"] = {"key": key, "p": p, "v": v, "a": a}
            if (x_des.tobytes() == tab["x"][k].tobytes() and xd_des.tobytes() == tab["xd"][k].tobytes()
                    and xdd_des.tobytes() == tab["xdd"][k].tobytes()):
                return ee["p"][k], ee["v"][k], ee["a"][k]
        return desired_ee_motion(x_des, xd_des, xdd_des, self.grasp_points, self.offsets)

    def desired_ee(self, x_des, xd_des, xdd_des):
        """Desired (p, v, a) of every end-effector, each shape (n_arms, pose_size), in x~'s coordinates.

        Position, then orientation (the representation's coordinates of the
        object's desired orientation, with the grasp's offset in the plane);
        rates and accelerations (v, omega) and (a, alpha): the rigid-grasp
        kinematics of docs/control-laws.md, "Desired EE motion".
        """
        if self.planar:
            return desired_ee_motion(x_des, xd_des, xdd_des, self.grasp_points, self.offsets)
        motion = object_motion(x_des, xd_des, xdd_des)
        n = len(self.grasp_points)
        p, v, a = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
        rot = self.orientation.coordinates(motion[1])
        for i, r0 in enumerate(self.grasp_points):
            pi, _, vi, wi, ai, ali = point_motion(motion, r0)
            p[i, :3], p[i, 3:], v[i, :3], v[i, 3:], a[i, :3], a[i, 3:] = pi, rot, vi, wi, ai, ali
        return p, v, a

    # -- task space -----------------------------------------------------
    def _task_layout(self):
        """Constant index maps of the system-level coordinates x~ (Eq. 3).

        Blocks: the base pose (when actuated), then each end-effector's
        controlled coordinates (:attr:`ee_rows`). Sets the block-diagonal
        impedance diagonals, U_fc's selection of Fc_hat (Eq. 18: the full
        wrench for the base and welds, its force part for force-only
        grasps), the rows holding orientations, and where each arm's F_e
        goes.
        """
        rob, space = self.robot, self.space
        P, d = space.pose_size, space.dim
        # free-floating: the base is not controlled; the arms' joints act
        # through the generalised Jacobian (see task_acceleration_to_command)
        self._floating = rob.base_moves and not rob.base_actuated
        base_coord = list(range(P)) if rob.base_actuated else []
        self._n_base_rows = n_base = len(base_coord)
        bodies = [TaskBody("the base", slice(0, P), slice(d, P))] if n_base else []
        ee_index, coord, contact, wrench_rows = [], list(base_coord), [1.0] * n_base, []
        for a, rows in enumerate(self.ee_rows):
            start = len(coord)
            ee_index += [P * a + c for c in rows]
            coord += rows
            passed = space.grasp_size(self.grasp_types[a])
            contact += [1.0 if c < passed else 0.0 for c in rows]
            wrench_rows += [start - n_base + j for j in range(passed)]
            bodies.append(TaskBody(f"end-effector {a + 1}", slice(start, len(coord)), slice(start + d, len(coord))))
        coord = np.array(coord, dtype=int)
        self._ee_index = np.array(ee_index, dtype=int)
        self.bodies = tuple(bodies)
        # the bodies whose orientation is controlled (a 3-D end-effector on a pivot with fewer joints than six: position only)
        self._oriented = tuple(b for b in bodies if b.rotation.stop > b.rotation.start)
        # one impedance block per body (Eq. 18), U_fc puts Fc_hat's matching component in each row
        self._md_t, self._kd_t, self._kp_t = self.M_d[coord], self.K_d[coord], self.K_p[coord]
        self._ufc_index = coord
        # (None: every row takes its component, as in the plane)
        self._ufc_mask = None if all(contact) else np.array(contact)
        # where each component of the stacked F_e goes among the end-effector rows (None: in order, one for one)
        n_ee = len(coord) - n_base
        self._wrench_rows = None if wrench_rows == list(range(n_ee)) else np.array(wrench_rows, dtype=int)
        # rows holding an orientation (read from a rotation matrix): their errors are the representation's (wrapped)
        self._angle_rows = np.array([i for i, c in enumerate(coord) if c >= d], dtype=int)
        n_act = rob.n - (P if self._floating else 0)
        self._not_square = ""  # (raised where J_C is first used: a law that does not use it runs on any arm)
        # more actuated coordinates than controlled ones: the redundant form, with a posture in the null space
        self.redundant = len(coord) < n_act
        if len(coord) > n_act:
            what = f"{rob.n_arms} arm{'s' if rob.n_arms != 1 else ''}" + (" and the base" if rob.base_actuated else "")
            self._not_square = (
                f"{self.name}: J_C is {len(coord)}x{n_act}: the grasps control {len(coord)} coordinates ({what}) "
                f"but the robot has only {n_act} actuated coordinates; give the arms a joint for every coordinate their "
                "grasps control" + (" (six in 3-D, or a pivot grasp for arms of three to five)" if space.rotation_size == 3 else ""))

    def task_jacobian(self, t, q):
        """Controlled coordinates x~, J_C and Jdot_C qdot (Eq. 3-4). Requires ``robot.update``.

        Returns
        -------
        x : ndarray, shape (n,)
            Each body's position and orientation coordinates (see the class notes).
        J : ndarray, shape (n, n)
            Rows (v, omega) of each controlled body (world frame).
        Jdv : ndarray, shape (n,)

        A law that does not invert J_C (a Jacobian transpose) may use it
        whatever the arms' joint counts; :func:`task_space_command` refuses
        one with more rows than columns.
        """
        rob = self.robot
        poses, J_all, bias_all = rob.ee_terms()
        if not self.planar:  # each end-effector's orientation relative to the object at t = 0
            for a, R in enumerate(rob.ee_rotations()):
                poses[a, 3:] = self.orientation.coordinates(R @ self.R_rel[a].T)
        idx = self._ee_index
        x, J, Jdv = poses.ravel().take(idx), J_all.take(idx, 0), bias_all.take(idx)
        if self._n_base_rows:
            xb, Jb, bb = self.base_terms(q)
            x = np.concatenate([xb, x])
            J = np.vstack([Jb, J])
            Jdv = np.concatenate([bb, Jdv])
        return x, J, Jdv

    def base_terms(self, q):
        """The moving base's pose in x~'s coordinates, its Jacobian rows and Jdot qdot. Requires ``robot.update``.

        In the plane the base's coordinates are its frame's pose (x, y,
        theta), so these are q's base entries, a selector and zero: the
        closed form of the base frame's terms (a test holds the two together).
        """
        rob = self.robot
        base = rob.layout.base
        if self.planar:
            Jb = np.zeros((3, rob.n))
            Jb[np.arange(3), base] = 1.0
            return q[base], Jb, np.zeros(3)
        Mb, Jb, bb = rob.base_terms()
        return self._frame_coordinates(Mb.translation, Mb.rotation), Jb, bb

    def solve_task(self, t, J, rhs):
        """J_C^-1 rhs, with a clear error where J_C is singular.

        Hadamard: |det J| <= the product of its row norms, with equality for
        orthogonal rows; their ratio is a scale-free distance from a
        kinematic singularity (0 at it).
        """
        x, abs_det = solve_with_abs_det(J, rhs)
        norms = np.sqrt(np.einsum("ij,ij->i", J, J))
        if abs_det < 1e-6 * float(np.multiply.reduce(norms)):  # (np.prod without its wrapper)
            raise NumericalError(f"{self.name}: J_C is singular at t = {t:.3f} s (an arm is at a kinematic singularity)")
        return x

    def task_error(self, x_des_t, x_t):
        """e~ = x~_des - x~, each orientation block the representation's error (the plane, Euler angles: wrapped to [-pi, pi);
        the rotation vector: log(R_des R^T))."""
        e = x_des_t - x_t
        rows = self._angle_rows
        if len(rows):
            orientation = self.orientation
            if orientation.name == "rotation_vector":
                for body in self._oriented:
                    r = body.rotation
                    e[r] = orientation.error(x_des_t[r], x_t[r])
            else:
                e[rows] = wrap_angle(e[rows])
        return e

    def task_impedance(self, t, x_des_t, v_des_t, a_des_t, x_t, v_t, F_t, bodies=None):
        """The accelerations (a, alpha) of x~'s rows that give each body the target impedance (Eq. 8, 18).

        M_d (e~'' ) + K_d e~' + K_p e~ + F~ = 0 in the representation's
        coordinates, i.e. a = a~_des + M_d^-1 (K_d ed~ + K_p e~ + F~) in the
        plane and with the rotation vector (rates are omega); with Euler
        angles the orientation rows act on the angles' rates and the result
        is turned into alpha (Eq. 10). ``F_t`` is the wrench term in those
        coordinates (:meth:`task_generalised`); ``bodies`` limits the Euler
        conversion (and its singularity check) to these :attr:`bodies`
        (default: all).

        Raises
        ------
        NumericalError
            Euler angles: where S(delta) of a body (or of its desired
            orientation) is singular.
        """
        e = self.task_error(x_des_t, x_t)
        md, kd, kp = self._md_t, self._kd_t, self._kp_t
        a = a_des_t + (kd * (v_des_t - v_t) + kp * e + F_t) / md
        orientation = self.orientation
        if orientation.uses_rates:
            for body in self._oriented if bodies is None else [b for b in bodies if b in self._oriented]:
                r = body.rotation
                delta, delta_d = x_t[r], x_des_t[r]
                orientation.check(delta, body.name, self.name, t)
                orientation.check(delta_d, f"{body.name}'s desired orientation", self.name, t)
                rate, rate_d = orientation.rates(delta, v_t[r]), orientation.rates(delta_d, v_des_t[r])
                acc_d = orientation.coordinate_acceleration(delta_d, rate_d, a_des_t[r])
                acc = acc_d + (kd[r] * (rate_d - rate) + kp[r] * e[r] + F_t[r]) / md[r]
                a[r] = orientation.angular_acceleration(delta, rate, acc)
        return a

    def task_generalised(self, F_t, x_t):
        """A wrench in x~'s rows (``task_wrench``) in the representation's coordinates: (f, S^T n) per body for Euler
        angles (S of the body's own angles), unchanged otherwise."""
        if not self.orientation.uses_rates:
            return F_t
        F = np.array(F_t, float)
        for body in self._oriented:
            r = body.rotation
            F[r] = self.orientation.rate_matrix(x_t[r]).T @ F_t[r]
        return F

    def task_desired(self, x_des, xd_des, xdd_des):
        """x~_des, its rate and acceleration (base: hold its initial pose), each shape (n,)."""
        if self.planar:
            p, v, a = self._desired_ee_rows(x_des, xd_des, xdd_des)
        else:
            p, v, a = self.desired_ee(x_des, xd_des, xdd_des)
        idx = self._ee_index
        p, v, a = p.ravel().take(idx), v.ravel().take(idx), a.ravel().take(idx)
        if self._n_base_rows:
            z = np.zeros(self._n_base_rows)
            return np.concatenate([self.base_hold, p]), np.concatenate([z, v]), np.concatenate([z, a])
        return p, v, a

    def task_desired_table(self, x_des, xd_des, xdd_des):
        """:meth:`task_desired` at many samples at once: inputs shape (N, pose_size), outputs shape (N, n) each.

        Row k holds the numbers :meth:`task_desired` gives for row k of the
        inputs (in the plane, the same table :meth:`_desired_ee_rows` reads).
        """
        if not self.planar:
            rows = [self.task_desired(x, xd, xdd) for x, xd, xdd in zip(x_des, xd_des, xdd_des)]
            return tuple(np.array([r[i] for r in rows]) for i in range(3))
        p, v, a = desired_ee_motion_table(x_des, xd_des, xdd_des, self.grasp_points, self.offsets)
        N, idx = len(x_des), self._ee_index
        p, v, a = (arr.reshape(N, -1)[:, idx] for arr in (p, v, a))
        if self._n_base_rows:
            z = np.zeros((N, 3))
            return np.hstack([np.broadcast_to(self.base_hold, (N, 3)), p]), np.hstack([z, v]), np.hstack([z, a])
        return p, v, a

    def task_wrench(self, per_arm):
        """Stack per-arm wrenches into the rows of x~ (zeros in the base rows).

        ``per_arm`` is a list of each arm's wrench, with the components its
        grasp passes (the force, and for a weld the moment, as F_e and
        F_e,req have them), or one stacked vector of all of them. A 3-D
        force-only grasp's end-effector also controls its orientation: those
        rows get zero.
        """
        stacked = np.concatenate(per_arm)
        if self._wrench_rows is not None:
            out = np.zeros(len(self._ufc_index) - self._n_base_rows)
            out[self._wrench_rows] = stacked
            stacked = out
        if self._n_base_rows:
            return np.concatenate([np.zeros(self._n_base_rows), stacked])
        return stacked

    def task_contact(self, F):
        """U_fc F (Eq. 18): a wrench of the object (or its generalised form) put into every row of x~ whose component the
        body's grasp passes (all rows of the base and of welds)."""
        out = F.take(self._ufc_index)
        if self._ufc_mask is not None:
            out = out * self._ufc_mask
        return out

    def grasp_point_accelerations(self, m, acc):
        """(a, alpha) of every grasp point when the object accelerates with ``acc`` = (a_G, alpha), at its measured
        rotation and rate: a_i = a_G + alpha x r_i + omega x (omega x r_i), each shape (n_arms, pose_size)."""
        n, P, d = len(self.grasp_points), self.space.pose_size, self.space.dim
        out = np.empty((n, P))
        if self.planar:
            _, _, a_pts = rigid_point_motion(m.x[2], m.xd[2], acc[2], self.grasp_points)
            out[:, :2] = acc[:2] + a_pts
            out[:, 2] = acc[2]
            return out
        R, omega = self.object_rotation(m)
        for i, r0 in enumerate(self.grasp_points):
            r = R @ r0
            out[i, :d] = acc[:d] + cross(acc[d:], r) + cross(omega, cross(omega, r))
            out[i, d:] = acc[d:]
        return out

    def task_acceleration_to_command(self, t, J, Jdv, a_task, wrench_task, m=None):
        """The command that gives x~ the acceleration ``a_task`` while the end-effectors apply ``wrench_task``.

        Fixed or actuated base (Eq. 5b): Q = J_C^T (Ht a~ + Ct + wrench), and
        J_C^T Ht a~ + J_C^T Ct = H J_C^-1 (a~ - Jdot_C qdot) + C: the
        task-space law computed with one solve and no explicit inverse.

        Free-floating base (unactuated, b; joints, m): the base row
        H_b qdd_b + H_bm qdd_m + C_b = -J_b^T F gives qdd_b, so
        H* qdd_m + C* = tau - J*^T F with H* = H_m - H_mb H_b^-1 H_bm,
        C* = C_m - H_mb H_b^-1 C_b and the generalised Jacobian
        J* = J_m - J_b H_b^-1 H_bm; and xdd~ = J* qdd_m + Jdot qdot
        - J_b H_b^-1 (C_b + J_b^T F). The base's reaction is accounted for
        with the end-effector forces the law itself commands (F = wrench).
        """
        rob = self.robot
        tau0 = self.null_torque(m) if self.redundant and m is not None else None
        if not self._floating:
            return self.actuated(task_space_command(self, t, rob.H, rob.C, J, a_task - Jdv, wrench_task, tau0))
        nb = len(rob.layout.base)
        return free_floating_command(self, t, rob.H, rob.C, J, np.arange(nb), np.arange(nb, rob.n), a_task - Jdv, wrench_task, tau0)

    def null_torque(self, m):
        """tau_0 = H_jj (K_n (q_posture - q) - D_n qdot) on the arm joints (zero on a base's coordinates), shape (n,): the
        posture a redundant arm holds in J_C's null space (``null_stiffness``, ``null_damping``, ``posture`` of the gains),
        scaled by the joints' own inertia so that the posture mode has the same frequency on any arm. Requires
        ``robot.update``."""
        tau0 = np.zeros(self.robot.n)
        j = self._joint_index
        tau0[j] = self.robot.H[np.ix_(j, j)] @ (self._null_k * (self.posture - m.q[j]) - self._null_d * m.v[j])
        return tau0

    def actuated(self, Q):
        """The command from a full robot generalised force: the joints' torques, after an actuated base's wrench.

        An actuated base is commanded by a wrench at its frame: Q_b = J_bb^T
        (f, n), J_bb the base frame's Jacobian in the base's coordinates (the
        identity in the plane, whose base coordinates are the frame's pose).
        """
        rob = self.robot
        nb = len(rob.layout.base)
        if not rob.base_actuated:
            return Q[nb:]
        if self.planar:
            return Q
        Jbb = rob.base_terms()[1][:, :nb]
        return np.concatenate([np.linalg.solve(Jbb.T, Q[:nb]), Q[nb:]])


class ObjectLevel(NamedTuple):
    """What the object level (Eq. 9-15) gives the system level.

    Attributes
    ----------
    desired : tuple of ndarray
        (x_des, xd_des, xdd_des), each shape (pose_size,).
    acceleration : ndarray, shape (pose_size,)
        The object's commanded (a_G, alpha).
    contact_force_estimate : ndarray, shape (pose_size,)
        Fc_hat, the contact wrench about the CM (world frame).
    contact_term : ndarray, shape (pose_size,)
        Fc_hat in the representation's coordinates, the term U_fc stacks
        into the system level (Eq. 18): Fc_hat itself, or (f, S^T n) with
        Euler angles.
    F_e_req : ndarray, shape (sum k_i,)
    state : ndarray
        The estimator's new state.
    """

    desired: tuple
    acceleration: np.ndarray
    contact_force_estimate: np.ndarray
    contact_term: np.ndarray
    F_e_req: np.ndarray
    state: np.ndarray


class ObjectLevelController(Controller):
    """A controller with the object level shared by OIC and MIC (Eq. 9-15).

    ``Gains`` must derive from :class:`ObjectLevelGains`; their W and F_int
    are checked against the grasps at construction.
    """

    Gains = ObjectLevelGains

    def __init__(self, scenario, **kwargs):
        super().__init__(scenario, **kwargs)
        k = sum(self.space.grasp_size(t) for t in self.grasp_types)
        source = kwargs.get("source") or scenario.name
        for name in ("W", "F_int"):
            value = getattr(self.gains, name)
            if value is not None and (np.ndim(value) != 1 or len(value) != k):
                got = f"{len(value)}" if np.ndim(value) == 1 else f"the single number {value!r}"
                raise ScenarioError(f"must be a list of {k} numbers (one per end-effector force or moment component), got {got}",
                                    source=source, field=f"controllers.{self.name}.{name}")
        self._W = np.asarray(self.gains.W, float) if self.gains.W is not None else np.ones(k)
        F_int = self.gains.F_int
        # a zero internal force adds nothing (Eq. 15): skip its projection
        self._F_int = np.asarray(F_int, float) if F_int is not None and any(F_int) else None

    def grasp_matrix(self, m):
        """G (Eq. 7) at the measured object pose, shape (pose_size, sum k_i)."""
        if self.planar:
            return grasp_matrix(m.x[2], self.grasp_points, self.grasp_types)
        return grasp_matrix(rpy_matrix(m.x[3:]), self.grasp_points, self.grasp_types, self.space)

    def initial_state(self, m):
        """As :meth:`Controller.initial_state`, after checking that the grasps can move the object in every direction.

        Raises
        ------
        ControllerError
            When the grasp matrix's rank is below the pose's size (e.g. two
            pivots in 3-D: no moment about the line through them).
        """
        G = self.grasp_matrix(m)
        rank = int(np.linalg.matrix_rank(G))
        if rank < self.space.pose_size:
            raise ControllerError(f"{self.name}: the grasp matrix has rank {rank}, not {self.space.pose_size}: these grasps "
                                  f"({', '.join(self.grasp_types)}) cannot apply every wrench to the object (force-only grasps "
                                  "all on one point, or in 3-D on one line, cannot turn it about it); weld a grasp or move one "
                                  "off that point or line")
        return super().initial_state(m)

    def object_level(self, t, m, state):
        """The object's commanded acceleration and the required end-effector forces (Eq. 9-15).

        a_cmd = xdd_des + M_d^-1 (K_d ed + K_p e + Fc_hat), and (Eq. 11, 15)
        F_e,req = G# [M a_cmd + F_omega - (Fc_hat + F_o)] + (1 - G# G) F_int,
        which is Eq. 11's G# {M M_d^-1 (M_d xdd_des + K_d ed + K_p e + Fc_hat)
        + F_omega - (Fc_hat + F_o)} written with a_cmd.

        The impedance acts on the pose's coordinates: (x_G, theta) in the
        plane; with Euler angles on (x_G, delta), Eq. 7 written in them
        (M_delta = T^T M T and generalised forces T^T F, T = diag(1, S)) and
        the estimate the generalised force; with the rotation vector on
        (x_G, log(R_des R^T)) and the estimate the wrench (the rotation's
        finite difference taken on SO(3)).

        Returns
        -------
        ObjectLevel
        """
        x, xd = m.x, m.xd
        G = self.grasp_matrix(m)
        G_Fe = G @ np.concatenate(m.grasp_forces)
        M = self.object.mass_matrix(x)
        F_w = self.object.nonlinear_terms(x, xd)
        orientation = self.orientation
        if orientation.name == "rotation_vector":
            x_des, xd_des, xdd_des = self.trajectory(t)
            xs, xds = self._estimator_sample(m)
            Fc_hat, state = self.estimator.estimate(state, x=xs, xd=xds, M=M, F_omega=F_w, F_o=self.F_o, G_Fe=G_Fe,
                                                    true_force=np.asarray(m.true_contact_force, float))
            Fc_gen = Fc_hat
            R, omega = xs[3:].reshape(3, 3), xds[3:]
            des = object_motion(x_des, xd_des, xdd_des)
            e = np.concatenate([des[0] - x[:3], orientation.matrix_error(des[1], R)])
            ed = np.concatenate([des[2] - xd[:3], des[3] - omega])
            acc = np.concatenate([des[4], des[5]]) + (self.K_d * ed + self.K_p * e + Fc_hat) / self.M_d
        elif orientation.uses_rates:  # Euler angles: Eq. 7 in (x_G, delta)
            x_des, xd_des, xdd_des = self.trajectory(t)
            delta, rate = x[3:], xd[3:]
            orientation.check(delta, "the object", self.name, t)
            S = orientation.rate_matrix(delta)
            Sdot_rate = euler_rate_matrix_dot(delta, rate) @ rate
            T = np.eye(6)
            T[3:, 3:] = S
            M_gen = T.T @ M @ T
            F_w_gen = T.T @ (F_w + M @ np.concatenate([np.zeros(3), Sdot_rate]))
            Fc_gen, state = self.estimator.estimate(state, x=x, xd=xd, M=M_gen, F_omega=F_w_gen, F_o=T.T @ self.F_o,
                                                    G_Fe=T.T @ G_Fe, true_force=T.T @ np.asarray(m.true_contact_force, float))
            e, ed = x_des - x, xd_des - xd
            a_gen = xdd_des + (self.K_d * ed + self.K_p * e + Fc_gen) / self.M_d
            acc = np.concatenate([a_gen[:3], S @ a_gen[3:] + Sdot_rate])
            Fc_hat = np.concatenate([Fc_gen[:3], np.linalg.solve(S.T, Fc_gen[3:])])
        else:  # the plane: theta' = omega, S = 1
            x_des, xd_des, xdd_des, e, ed = self.object_errors(t, m)
            Fc_hat, state = self.estimator.estimate(state, x=x, xd=xd, M=M, F_omega=F_w, F_o=self.F_o, G_Fe=G_Fe,
                                                    true_force=m.true_contact_force)
            Fc_gen = Fc_hat
            acc = xdd_des + (self.K_d * ed + self.K_p * e + Fc_hat) / self.M_d
        G_pinv = weighted_pseudoinverse(G, self._W)
        F_e_req = G_pinv @ (M @ acc + F_w - (Fc_hat + self.F_o))  # Eq. 11 (Eq. 9 solved, minimum norm)
        if self._F_int is not None:  # Eq. 15
            F_e_req = F_e_req + self._F_int - G_pinv @ (G @ self._F_int)
        return ObjectLevel((x_des, xd_des, xdd_des), acc, Fc_hat, Fc_gen, F_e_req, state)
