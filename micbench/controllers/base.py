"""The controller interface and the helpers every controller shares.

A controller sees the plant only through a :class:`Measurement` each sample
and through its models (:class:`~micbench.plant.RobotModel`,
:class:`~micbench.plant.ObjectModel`), built from the scenario. Its memory
(e.g. the estimator's sample ring) is an explicit flat state vector:

    u, state, info = controller.step(t, measurement, state)

so the closed loop is a map of (plant state, controller state) and can be
linearised with no special cases.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from micbench.controllers.estimators import make_estimator
from micbench.controllers.task import (
    ExponentialTrajectory,
    QuadraticTrajectory,
    desired_ee_motion,
    desired_ee_motion_table,
    grasp_offsets,
    make_trajectory,
    trajectory_table,
)
from micbench.errors import ControllerError, NumericalError, ScenarioError
from micbench.linalg import solve, solve_with_abs_det
from micbench.plant.model import LINEAR_ROWS, TASK_ROWS, ObjectModel, RobotModel, model_spec, wrap_angle

__all__ = ["Measurement", "Controller", "ObjectLevelController", "ImpedanceGains", "ObjectLevelGains", "grasp_matrix", "weighted_pseudoinverse", "parse_gains",
           "resolve_gains", "free_floating_command"]


@dataclass(frozen=True)
class Measurement:
    """What the sensors give at one sample (read before the new command).

    Attributes
    ----------
    t : float
    q, v : ndarray, shape (n,)
        Robot coordinates and rates (base pose if it moves, then joints).
    x, xd : ndarray, shape (3,)
        Object pose (x_G, y_G, theta) and rate, measured directly.
    grasp_forces : tuple of ndarray
        F_e of each arm: the wrist sensor's reading of the force (and, for a
        rigid grasp, moment) the end-effector applies to the object.
    true_contact_force : ndarray, shape (3,)
        The real contact wrench; only the ``exact`` estimator may read it.
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    grasp_forces: tuple
    true_contact_force: np.ndarray


def grasp_matrix(theta, grasp_points, types):
    """Planar grasp matrix G (Eq. 7), shape (3, sum of k_i).

    Pivot and RCC grasps pass force only: G_i = [[1, 0], [0, 1], [-r_y, r_x]].
    Rigid grasps also pass a moment: G_i = [[1, 0, 0], [0, 1, 0], [-r_y, r_x, 1]].
    r_i = R(theta) r_i^0 is the grasp point relative to the object's CM.
    """
    c, s = np.cos(theta), np.sin(theta)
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


def weighted_pseudoinverse(G, W_diag):
    """G# = W^-1 G^T (G W^-1 G^T)^-1 (Eq. 12), shape (sum k_i, 3)."""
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
            raise ScenarioError(f"unknown gain; allowed: {', '.join(fields) or '(none)'}", source=source, field=f"{prefix}.{key}")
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


def free_floating_command(controller, t, H, C, J, b, j, rhs, wrench):
    """Joint torques giving the controlled frames J qdd = rhs on an unactuated base, while they apply ``wrench``.

    The base rows H_b qdd_b + H_bm qdd_m + C_b = -J_b^T F give qdd_b, so
    H* qdd_m + C* = tau - J*^T F with H* = H_m - H_mb H_b^-1 H_bm,
    C* = C_m - H_mb H_b^-1 C_b and the generalised Jacobian
    J* = J_m - J_b H_b^-1 H_bm (``b``, ``j``: the base's and the joints'
    coordinates; ``rhs`` = a - Jdot qdot). Used by the planar and the
    spatial controllers; J* is inverted by ``controller.solve_task``.
    """
    Hb_inv_Hbm = solve(H[np.ix_(b, b)], np.column_stack([H[np.ix_(b, j)], C[b], J[:, b].T]))
    nj = len(j)
    Hbm_part, Cb_part, Jb_part = Hb_inv_Hbm[:, :nj], Hb_inv_Hbm[:, nj], Hb_inv_Hbm[:, nj + 1:]
    H_star = H[np.ix_(j, j)] - H[np.ix_(j, b)] @ Hbm_part
    C_star = C[j] - H[np.ix_(j, b)] @ Cb_part
    J_b = J[:, b]
    J_star = J[:, j] - J_b @ Hbm_part
    base_bias = J_b @ (Cb_part + Jb_part @ wrench)
    qdd_m = controller.solve_task(t, J_star, rhs + base_bias)
    return H_star @ qdd_m + C_star + J_star.T @ wrench


def resolve_gains(controller, scenario, gains=None, *, source=None, rows=3):
    """A controller's gains and target impedance diagonals (M_d, K_d, K_p).

    ``gains`` None reads the scenario's ``controllers.<name>`` entry (or the
    ``"module:Class"`` key) over the dataclass defaults. Gains deriving from
    :class:`ImpedanceGains` may carry their own impedance, which must have
    ``rows`` entries (3 planar, 6 spatial); the rest is the scenario's.
    """
    source = source or scenario.name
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


@dataclass(frozen=True)
class ImpedanceGains:
    """A controller's own target impedance, if it differs from the scenario's.

    Each entry is a diagonal (x, y, theta); ``None`` takes the scenario's
    ``impedance`` value. Checked at construction: M_d positive definite,
    K_d and K_p positive semi-definite.
    """

    M_d: tuple | None = None
    K_d: tuple | None = None
    K_p: tuple | None = None

    def __post_init__(self):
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


class Controller:
    """Base class of micbench controllers.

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
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    Gains: ClassVar[type] = ImpedanceGains
    #: whether the controller uses the scenario's contact-force estimator
    uses_estimator: ClassVar[bool] = True
    #: the compiled engine's twin of this law ("ic", "oic", "mic"), declared by the class itself, or None: a subclass,
    #: which may change any law, and a plug-in run on the Python engine (:meth:`engine_spec`)
    engine_kind: ClassVar[str | None] = None

    def __init__(self, scenario, *, gains=None, robot_model=None, object_model=None, source=None):
        self.scenario = scenario
        self.gains, (self.M_d, self.K_d, self.K_p) = resolve_gains(self, scenario, gains, source=source, rows=3)
        self.robot = robot_model or RobotModel(scenario)
        self.object = object_model or ObjectModel(scenario)
        self.period = scenario.simulation.control_period
        self.estimator = make_estimator(scenario.estimator, self.period)
        self.trajectory = make_trajectory(scenario.trajectory)
        self.grasps = scenario.grasp_of_arm
        self.grasp_types = [g.type for g in self.grasps]
        self.grasp_points = np.array([scenario.object.grasp_points[g.point - 1] for g in self.grasps], float)
        self.F_o = np.asarray(scenario.external_wrench, float)
        # rows of each end-effector's controlled coordinates: force-only
        # grasps control the position, rigid grasps position and angle
        self.ee_rows = [TASK_ROWS if t == "rigid" else LINEAR_ROWS for t in self.grasp_types]
        self.offsets = None
        self.base_hold = None

    # ------------------------------------------------------------------
    @property
    def state_size(self):
        """Length of the flat controller state."""
        return self.estimator.state_size if self.uses_estimator else 0

    def initial_state(self, measurement):
        """Controller state before the first sample, shape (state_size,).

        Also fixes the task's grasp offsets (RCC rest offset, rigid-grasp
        angles) and the base pose to hold, from this first measurement.
        """
        m = measurement
        self.robot.update(m.q, m.v)
        ee = self.robot.ee_terms()[0]
        self.offsets = grasp_offsets(self.scenario, ee, m.x)
        desired = self.scenario.base.desired_pose
        self.base_hold = np.asarray(desired, float) if desired is not None and self.robot.base_moves else m.q[self.robot.layout.base].copy()
        self._task_layout()
        return self.estimator.initial_state(m.x, m.xd) if self.uses_estimator else np.zeros(0)

    def step(self, t, measurement, state):
        """One control sample.

        Returns
        -------
        u : ndarray, shape (nu,)
            The command (base wrench if the base is actuated, then joint
            torques), before actuator limits.
        state : ndarray, shape (state_size,)
        info : dict
            At least ``"contact_force_estimate"`` (shape (3,)).
        """
        raise NotImplementedError

    # -- the compiled engine's view ---------------------------------------
    def engine_unsupported(self):
        """Why the compiled engine has no twin of this controller ("" when it has): see :attr:`engine_kind`."""
        if type(self).__dict__.get("engine_kind") is None:
            return f"it runs the built-in ic, oic and mic only, not {type(self).__module__}:{type(self).__qualname__}"
        if type(self.robot) is not RobotModel or type(self.object) is not ObjectModel:
            return "it runs the built-in robot and object models only"
        if self.uses_estimator and self.estimator.engine_spec() is None:
            return f"it runs the built-in estimators only, not {type(self.estimator).__qualname__}"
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
        estimator = {"type": "exact", "formula": "second_difference", "m": 1, "dt": 1.0, "alpha": 0.0}
        if self.uses_estimator:
            estimator = self.estimator.engine_spec()
        object_level = kind != "ic"
        k = sum(3 if t == "rigid" else 2 for t in self.grasp_types)
        F_int = getattr(self, "_F_int", None)
        rob = self.robot
        return {
            "name": self.name, "kind": kind,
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

    def engine_tables(self, n, rate):
        """The desired object motion and x~_des, its rate and acceleration at the first ``n`` sample times, shape (n, .)."""
        t = np.arange(n) / rate  # the simulator's sample times k / rate
        x, xd, xdd = trajectory_table(self.trajectory, t)
        p, v, a = self.task_desired_table(x, xd, xdd)
        return {"x_des": x, "xd_des": xd, "xdd_des": xdd, "xt_des": np.ascontiguousarray(p), "vt_des": np.ascontiguousarray(v),
                "at_des": np.ascontiguousarray(a)}

    # -- shared pieces --------------------------------------------------
    def object_errors(self, t, m):
        """Desired object motion and the errors e = x_des - x, ed (Eq. 8)."""
        x_des, xd_des, xdd_des = self._desired_object(t)
        return x_des, xd_des, xdd_des, x_des - m.x, xd_des - m.xd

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
        """``desired_ee_motion(x_des, xd_des, xdd_des, grasp_points, offsets)``, from the sample table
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

    def contact_estimate(self, m, state, G):
        """Fc_hat (Eq. 13-14) and the new estimator state."""
        Fe = np.concatenate(m.grasp_forces)
        return self.estimator.estimate(
            state, x=m.x, xd=m.xd, M=self.object.mass_matrix(m.x), F_omega=self.object.nonlinear_terms(m.x, m.xd),
            F_o=self.F_o, G_Fe=G @ Fe, true_force=m.true_contact_force)

    def desired_ee(self, x_des, xd_des, xdd_des):
        """Desired (p, v, a) of every end-effector, each shape (n_arms, 3)."""
        return desired_ee_motion(x_des, xd_des, xdd_des, self.grasp_points, self.offsets)

    def _task_layout(self):
        """Constant index maps of the system-level coordinates x~ (Eq. 3).

        Blocks: the base pose (when actuated), then each end-effector's
        controlled coordinates (x, y; plus phi for a rigid grasp). Sets the
        block-diagonal impedance diagonals and U_fc's selection of Fc_hat.
        """
        rob = self.robot
        # free-floating: the base is not controlled; the arms' joints act
        # through the generalised Jacobian (see task_acceleration_to_command)
        self._floating = rob.base_moves and not rob.base_actuated
        ee_index, coord = [], []
        for a, rows in enumerate(self.ee_rows):
            k = len(rows)
            ee_index += [3 * a + c for c in range(k)]
            coord += list(range(k))
        base_coord = [0, 1, 2] if rob.base_actuated else []
        coord = np.array(base_coord + coord)
        self._ee_index = np.array(ee_index, dtype=int)
        self._n_base_rows = len(base_coord)
        # one impedance block per body (Eq. 18), U_fc puts Fc_hat's matching component in each row
        self._md_t, self._kd_t, self._kp_t = self.M_d[coord], self.K_d[coord], self.K_p[coord]
        self._ufc_index = coord
        # rows holding an end-effector angle phi (read from a rotation matrix,
        # so in (-pi, pi]): their errors are wrapped; base and object angles
        # are joint coordinates and need no wrapping
        self._angle_rows = np.array([i for i, c in enumerate(coord) if c == 2 and i >= self._n_base_rows], dtype=int)

    def task_jacobian(self, t, q):
        """Controlled coordinates x~, J_C and Jdot_C qdot (Eq. 3-4). Requires ``robot.update``.

        Returns
        -------
        x : ndarray, shape (n,)
        J : ndarray, shape (n, n)
        Jdv : ndarray, shape (n,)

        Raises
        ------
        ControllerError
            If J_C is not square (see :meth:`solve_task` for singular).
        """
        rob = self.robot
        poses, J_all, bias_all = rob.ee_terms()
        idx = self._ee_index
        x, J, Jdv = poses.ravel().take(idx), J_all.take(idx, 0), bias_all.take(idx)
        if self._n_base_rows:
            Jb = np.zeros((3, rob.n))
            Jb[np.arange(3), rob.layout.base] = 1.0
            x = np.concatenate([q[rob.layout.base], x])
            J = np.vstack([Jb, J])
            Jdv = np.concatenate([np.zeros(3), Jdv])
        n_act = J.shape[1] - (3 if self._floating else 0)
        if J.shape[0] != n_act:
            raise ControllerError(
                f"{self.name}: J_C is {J.shape[0]}x{n_act}, not square: the grasps control {J.shape[0]} "
                f"coordinates but the robot has {n_act} actuated coordinates")
        return x, J, Jdv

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
        """e~ = x~_des - x~, with end-effector angle rows wrapped to (-pi, pi]."""
        e = x_des_t - x_t
        if len(self._angle_rows):
            e[self._angle_rows] = wrap_angle(e[self._angle_rows])
        return e

    def task_desired(self, x_des, xd_des, xdd_des):
        """x~_des, its rate and acceleration (base: hold its initial pose), each shape (n,)."""
        p, v, a = self._desired_ee_rows(x_des, xd_des, xdd_des)
        idx = self._ee_index
        p, v, a = p.ravel().take(idx), v.ravel().take(idx), a.ravel().take(idx)
        if self._n_base_rows:
            z = np.zeros(3)
            return np.concatenate([self.base_hold, p]), np.concatenate([z, v]), np.concatenate([z, a])
        return p, v, a

    def task_desired_table(self, x_des, xd_des, xdd_des):
        """:meth:`task_desired` at many samples at once: inputs shape (N, 3), outputs shape (N, n) each.

        Row k holds the numbers :meth:`task_desired` gives for row k of the
        inputs (the same table :meth:`_desired_ee_rows` reads).
        """
        p, v, a = desired_ee_motion_table(x_des, xd_des, xdd_des, self.grasp_points, self.offsets)
        N, idx = len(x_des), self._ee_index
        p, v, a = (arr.reshape(N, -1)[:, idx] for arr in (p, v, a))
        if self._n_base_rows:
            z = np.zeros((N, 3))
            return np.hstack([np.broadcast_to(self.base_hold, (N, 3)), p]), np.hstack([z, v]), np.hstack([z, a])
        return p, v, a

    def task_wrench(self, per_arm):
        """Stack per-arm wrenches into the rows of x~ (zeros in the base rows).

        ``per_arm[i]`` has the size of arm i's controlled coordinates (2 for
        force-only grasps, 3 for rigid grasps), as F_e and F_e,req do.
        """
        stacked = np.concatenate(per_arm)
        if self._n_base_rows:
            return np.concatenate([np.zeros(self._n_base_rows), stacked])
        return stacked

    def task_acceleration_to_command(self, t, J, Jdv, a_task, wrench_task, m):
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
        if not self._floating:
            Q = rob.H @ self.solve_task(t, J, a_task - Jdv) + rob.C + J.T @ wrench_task
            return self.actuated(Q)
        return free_floating_command(self, t, rob.H, rob.C, J, rob.layout.base, rob.layout.robot[3:], a_task - Jdv, wrench_task)

    def actuated(self, Q):
        """Select the commanded coordinates from a full robot generalised force."""
        L = self.robot.layout
        if self.robot.base_actuated:
            return Q
        return Q[len(L.base):]


class ObjectLevelController(Controller):
    """A controller with the object level shared by OIC and MIC (Eq. 11-15).

    ``Gains`` must derive from :class:`ObjectLevelGains`; their W and F_int
    are checked against the grasps at construction.
    """

    Gains = ObjectLevelGains

    def __init__(self, scenario, **kwargs):
        super().__init__(scenario, **kwargs)
        k = sum(3 if t == "rigid" else 2 for t in self.grasp_types)
        source = kwargs.get("source") or scenario.name
        for name in ("W", "F_int"):
            value = getattr(self.gains, name)
            if value is not None and (np.ndim(value) != 1 or len(value) != k):
                got = f"{len(value)}" if np.ndim(value) == 1 else f"the single number {value!r}"
                raise ScenarioError(f"must be a list of {k} numbers (one per end-effector force component), got {got}",
                                    source=source, field=f"controllers.{self.name}.{name}")
        self._W = np.asarray(self.gains.W, float) if self.gains.W is not None else np.ones(k)
        F_int = self.gains.F_int
        # a zero internal force adds nothing (Eq. 15): skip its projection
        self._F_int = np.asarray(F_int, float) if F_int is not None and any(F_int) else None

    def object_level(self, t, m, state):
        """The object's commanded acceleration and the required end-effector forces.

        a_cmd = xdd_des + M_d^-1 (K_d ed + K_p e + Fc_hat), and (Eq. 11, 15)
        F_e,req = G# [M a_cmd + F_omega - (Fc_hat + F_o)] + (1 - G# G) F_int,
        which is Eq. 11's G# {M M_d^-1 (M_d xdd_des + K_d ed + K_p e + Fc_hat)
        + F_omega - (Fc_hat + F_o)} written with a_cmd.

        Returns
        -------
        desired : tuple of ndarray
            (x_des, xd_des, xdd_des), each shape (3,).
        a_cmd : ndarray, shape (3,)
        Fc_hat : ndarray, shape (3,)
        F_e_req : ndarray, shape (sum k_i,)
        state : ndarray
            The estimator's new state.
        """
        x_des, xd_des, xdd_des, e, ed = self.object_errors(t, m)
        G = grasp_matrix(m.x[2], self.grasp_points, self.grasp_types)
        Fc_hat, state = self.contact_estimate(m, state, G)
        a_cmd = xdd_des + (self.K_d * ed + self.K_p * e + Fc_hat) / self.M_d
        M = self.object.mass_matrix(m.x)
        F_w = self.object.nonlinear_terms(m.x, m.xd)
        G_pinv = weighted_pseudoinverse(G, self._W)
        F_e_req = G_pinv @ (M @ a_cmd + F_w - (Fc_hat + self.F_o))
        if self._F_int is not None:  # Eq. 15
            F_e_req = F_e_req + self._F_int - G_pinv @ (G @ self._F_int)
        return (x_des, xd_des, xdd_des), a_cmd, Fc_hat, F_e_req, state
