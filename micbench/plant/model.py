"""The Pinocchio model of a scenario: base, arms and object as one multibody tree, in the plane or in 3-D.

Every body is a Pinocchio body in 3-D; the scenario's space
(:class:`~micbench.scenario.space.Space`) decides the joints of a free body
and the rows a task uses (``TASK_ROWS``: x, y and the rotation about z in
the plane; all six in space):

* the base: fixed (the arms hang from the universe at the base pose), or a
  free body (``free_flying``: its wrench is commanded; ``free_floating``:
  unactuated);
* each arm: a chain of revolute joints from Table 1's planar links, DH
  parameters or a URDF file;
* the object: one free body per segment (one for a rigid object), with
  frames at the grasp points, the wall contact points and the bushings.

Free-body coordinates. In the plane a free body is prismatic x, prismatic y
and revolute z: its coordinates are its world pose (x, y, theta). In 3-D it
is a translation joint (world-frame position) followed by Pinocchio's
spherical ZYX joint, whose coordinates are the Euler angles (yaw, pitch,
roll) of R = Rz Ry Rx and whose velocity is their rate. In both, every
coordinate is Euclidean: ``q`` and ``v = dq/dt`` have the same size and
integration is plain addition. The 3-D price is the Euler angles'
singularity at pitch = +-90 deg, which the plant reports
(:meth:`~micbench.plant.plant.Plant.coordinate_singularity`).

The closed chains of the grasps are not in the tree: they are the plant's
constraints (:mod:`micbench.plant.plant`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError
from micbench.plant.building import DHLink, add_dh_arm, add_urdf_arm, new_model
from micbench.rotations import cross, euler_rate_matrix, euler_rates, rpy_matrix, rpy_of
from micbench.scenario.robots import robot_urdf

__all__ = [
    "TASK_ROWS",
    "LINEAR_ROWS",
    "ANGULAR_ROWS",
    "Layout",
    "build_model",
    "RobotModel",
    "ObjectModel",
    "rotation",
    "wrap_angle",
    "gyroscopic_moment",
    "model_spec",
    "pose_se3",
    "free_coordinates",
    "free_rates",
    "free_pose",
    "symmetric_mass_matrix",
]

#: rows of Pinocchio's 6-D (linear; angular) vectors that a planar task uses
TASK_ROWS = np.array([0, 1, 5])
LINEAR_ROWS = np.array([0, 1])
ANGULAR_ROWS = np.array([5])
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def rotation(theta: float) -> np.ndarray:
    """Planar rotation matrix R(theta), shape (2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def _se2(x, y, angle=0.0):
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pin.SE3(R, np.array([float(x), float(y), 0.0]))


def pose_se3(pose):
    """``pin.SE3`` of a pose: (x, y, theta) in the plane, (x, y, z, roll, pitch, yaw) in space (R = Rz Ry Rx)."""
    pose = np.asarray(pose, float)
    if len(pose) == 3:
        return _se2(*pose)
    return pin.SE3(pin.rpy.rpyToMatrix(*pose[3:]), pose[:3].copy())


def _body_inertia(mass, inertia, lever=(0.0, 0.0, 0.0)):
    """A body's Pinocchio inertia from a moment about z (planar) or three principal moments (spatial).

    A planar body has only I_zz acting; the other two principal moments are
    set equal to it so the tensor is physically valid for Pinocchio.
    """
    moments = (float(inertia),) * 3 if np.ndim(inertia) == 0 else tuple(float(i) for i in inertia)
    return pin.Inertia(float(mass), np.asarray(lever, float), np.diag(moments))


def _add_free_body(model, space, name, mass, inertia):
    """A free body from the universe, its frame origin at its CM: (x, y, theta) joints in the plane, a translation and
    a spherical ZYX joint in space. Returns the joint that carries the body."""
    if space.name == "planar":
        jx = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), f"{name}_x")
        jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), f"{name}_y")
        joint = model.addJoint(jy, pin.JointModelRZ(), pin.SE3.Identity(), f"{name}_theta")
    else:
        jt = model.addJoint(0, pin.JointModelTranslation(), pin.SE3.Identity(), f"{name}_position")
        joint = model.addJoint(jt, pin.JointModelSphericalZYX(), pin.SE3.Identity(), f"{name}_orientation")
    model.appendBodyToJoint(joint, _body_inertia(mass, inertia), pin.SE3.Identity())
    return joint


def free_coordinates(pose):
    """A free body's coordinates from its pose: (x, y, theta) as they are; (x, y, z, roll, pitch, yaw) -> (x, y, z, yaw, pitch, roll)."""
    p = np.asarray(pose, float)
    return p.copy() if len(p) == 3 else np.array([p[0], p[1], p[2], p[5], p[4], p[3]])


def free_pose(q_body):
    """A free body's pose from its coordinates (the inverse of :func:`free_coordinates`)."""
    return free_coordinates(q_body)  # (the swap is its own inverse)


def free_rates(q_body, velocity):
    """A free body's coordinate rates from its velocity: (vx, vy, omega) as they are; (linear, angular) world velocity
    -> (position rate, Euler-angle rates) by inverting Eq. 10."""
    vel = np.asarray(velocity, float)
    if len(vel) == 3:
        return vel.copy()
    yaw, pitch, roll = q_body[3:]
    return np.concatenate([vel[:3], euler_rates((roll, pitch, yaw), vel[3:])[::-1]])


@dataclass(frozen=True)
class Layout:
    """Where each body's coordinates sit in ``q``/``v`` and the command ``u``.

    Attributes
    ----------
    nq : int
        Size of ``q`` (equal to ``nv`` here).
    base : ndarray of int, shape (0,) or (pose size,)
        Indices of the base's coordinates when the base moves.
    arms : tuple of ndarray of int
        Joint indices of each arm.
    object : ndarray of int
        Indices of the object's coordinates: its free body's for a rigid
        object, each segment's in turn for a flexible one.
    robot : ndarray of int
        Base then arm indices (the robot's own coordinates, in order).
    actuated : ndarray of int
        The coordinates the command ``u`` drives, in ``u``'s order.
    segments : tuple of ndarray of int
        The coordinates of each object segment (one for a rigid object).
    """

    nq: int
    base: np.ndarray
    arms: tuple
    object: np.ndarray
    robot: np.ndarray
    actuated: np.ndarray
    segments: tuple = ()


def build_model(scenario, *, include_object=True, grasp_rotations=None, source=None):
    """Build the Pinocchio model of a scenario's robot (and object).

    Parameters
    ----------
    scenario : Scenario
    include_object : bool
        Add the object as free bodies (the plant) or not (a controller's
        model of the robot alone).
    grasp_rotations : sequence of ndarray (3, 3), optional
        Each grasp frame's rotation in the object frame (a weld holds the
        end-effector at it); default identity.

    Returns
    -------
    model : pinocchio.Model
    layout : Layout
    frames : dict
        Frame ids: ``"ee"`` (one per arm), ``"grasp"`` (one per object grasp
        point), ``"contact"`` (per wall, per contact point), ``"segments"``
        (each segment's CM), ``"object"`` (the object frame: its origin the
        composite CM at rest, carried by the first segment), ``"bushing"``
        (per bushing, its two attachment frames) and ``"base"``.

    Raises
    ------
    ScenarioError
        A URDF arm whose file is missing or unreadable, whose joint count is
        not its ``q0``'s, or whose joints have no torque limit.
    """
    space = scenario.geometry
    model = new_model(tuple(scenario.gravity) + (0.0,) * (3 - len(scenario.gravity)))
    model.name = scenario.name
    base = scenario.base
    if base.mode == "fixed":
        base_joint, base_placement = 0, pose_se3(base.pose)
    else:
        base_joint, base_placement = _add_free_body(model, space, "base", base.mass, base.inertia), pin.SE3.Identity()
    base_frame = model.addFrame(pin.Frame("base", base_joint, 0, base_placement, pin.FrameType.OP_FRAME))
    ee_names, arm_joints = [], []
    for a, arm in enumerate(scenario.arms):
        prefix = f"arm{a + 1}"
        mount = base_placement * pose_se3(arm.mount)
        if arm.urdf is None and arm.robot is None:
            # a planar chain (Table 1's links) is a DH chain with a = length, alpha = d = theta0 = 0
            links = ([DHLink(k.length, 0.0, 0.0, 0.0, k.mass, (k.com, 0.0, 0.0), (k.inertia,) * 3, k.torque_limit) for k in arm.links]
                     if arm.links is not None else
                     [DHLink(k.a, k.alpha, k.d, k.theta0, k.mass, k.com, k.inertia, k.torque_limit) for k in arm.dh])
            joints, ee = add_dh_arm(model, base_joint, mount, links, prefix)
        else:
            if arm.robot is not None:
                path, what = robot_urdf(arm.robot, source=source or scenario.name, field=f"arms.{a}.robot"), arm.robot
            else:
                path, what = scenario.urdf_path(arm), arm.urdf
                if not path.is_file():
                    raise ScenarioError(f"URDF file {str(path)!r} not found (paths are relative to the scenario file)",
                                        source=source or scenario.name, field=f"arms.{a}.urdf")
            model, joints, ee = add_urdf_arm(model, path, base_frame, pose_se3(arm.mount), arm.model_ee_link, prefix)
            for name in ("q0", "qd0", "posture"):
                value = getattr(arm, name)
                if value is not None and len(value) != len(joints):
                    raise ScenarioError(f"must have one {'rate' if name == 'qd0' else 'angle'} per joint of {what} ({len(joints)}), "
                                        f"got {len(value)}", source=source or scenario.name, field=f"arms.{a}.{name}")
            limits = [model.effortLimit[model.joints[j].idx_v] for j in joints]
            if not all(np.isfinite(limits)) or min(limits) <= 0:
                raise ScenarioError(f"every joint of {what} needs a positive <limit effort=...> (the torque limit); got {limits}",
                                    source=source or scenario.name, field=f"arms.{a}.{'urdf' if arm.robot is None else 'robot'}")
        ee_names.append(model.frames[ee].name)
        arm_joints.append(joints)
    fm, fi = scenario.link_scale
    if (fm, fi) != (1.0, 1.0):  # the controllers' believed model: every link scaled (model_error)
        for joints in arm_joints:
            for j in joints:
                Y = model.inertias[j]
                model.inertias[j] = pin.Inertia(Y.mass * fm, Y.lever.copy(), Y.inertia * fi)
    frames = {"base": base_frame, "ee": tuple(model.getFrameId(n) for n in ee_names), "grasp": (), "contact": (), "object": -1,
              "segments": (), "bushing": ()}
    seg_joints = []
    if include_object:
        obj = scenario.object
        flex = obj.flexible
        # a rigid object is one segment at the object frame's origin
        parts = ([(obj.mass, obj.inertia, space.zeros("point"))] if flex is None
                 else [(sg.mass, sg.inertia, sg.com) for sg in flex.segments])
        for k, (mass, inertia, _) in enumerate(parts):
            seg_joints.append(_add_free_body(model, space, "object" if flex is None else f"segment{k + 1}", mass, inertia))
        com = [np.concatenate([np.asarray(c, float), np.zeros(3 - len(c))]) for _, _, c in parts]

        def on_segment(k, name, point, R=None):
            # a point given in the object frame, attached to segment k (frames aligned at rest)
            p = np.concatenate([np.asarray(point, float), np.zeros(3 - len(point))]) - com[k]
            return model.addFrame(pin.Frame(name, seg_joints[k], 0, pin.SE3(np.eye(3) if R is None else np.asarray(R, float), p),
                                            pin.FrameType.OP_FRAME))

        def nearest(point):
            p = np.concatenate([np.asarray(point, float), np.zeros(3 - len(point))])
            return int(np.argmin([np.linalg.norm(p - c) for c in com]))

        frames["segments"] = tuple(on_segment(k, f"segment{k + 1}_cm", com[k][:space.dim]) for k in range(len(parts)))
        frames["object"] = on_segment(0, "object", space.zeros("point"))
        rots = grasp_rotations or [None] * len(obj.grasp_points)
        grasp_seg = [0] * len(obj.grasp_points) if flex is None else [k - 1 for k in flex.grasp_segments]
        frames["grasp"] = tuple(on_segment(grasp_seg[i], f"grasp{i + 1}", r, R) for i, (r, R) in enumerate(zip(obj.grasp_points, rots)))
        # wall contact points belong to the segment whose CM is nearest at rest
        frames["contact"] = tuple(tuple(on_segment(nearest(p), f"{w.name}_point{k + 1}", p) for k, p in enumerate(w.contact_points))
                                  for w in scenario.walls)
        if flex is not None:
            frames["bushing"] = tuple((on_segment(j, f"bushing{j + 1}_a", b.point), on_segment(j + 1, f"bushing{j + 1}_b", b.point))
                                      for j, b in enumerate(flex.bushings))
    assert model.nq == model.nv  # every joint here is Euclidean

    def coordinates(joint, count=1):
        # a free body's coordinates: its last `count` joints (the body's joint and those before it)
        first = model.joints[joint - count + 1].idx_q
        last = model.joints[joint].idx_q + model.joints[joint].nq
        return np.arange(first, last)

    body_joints = 3 if space.name == "planar" else 2
    base_idx = coordinates(base_joint, body_joints) if base_joint else np.array([], dtype=int)
    arms = tuple(np.concatenate([coordinates(j) for j in joints]).astype(int) for joints in arm_joints)
    segments = tuple(coordinates(j, body_joints) for j in seg_joints)
    obj_idx = np.concatenate(segments) if segments else np.array([], dtype=int)
    robot = np.concatenate([base_idx, *arms]).astype(int)
    actuated = robot if base.mode == "free_flying" else np.concatenate(arms).astype(int)
    layout = Layout(nq=model.nq, base=base_idx, arms=arms, object=obj_idx, robot=robot, actuated=actuated, segments=segments)
    return model, layout, frames


#: the joint types the model builder makes (planar bodies; spatial bodies; the arms' revolute joints), by the names the
#: compiled engine knows them by: its joint collection holds exactly these (engine/_engine.cpp)
ENGINE_JOINTS = {"JointModelPX": "PX", "JointModelPY": "PY", "JointModelRZ": "RZ", "JointModelRX": "RX", "JointModelRY": "RY",
                 "JointModelRevoluteUnaligned": "RevoluteUnaligned", "JointModelTranslation": "Translation",
                 "JointModelSphericalZYX": "SphericalZYX", "JointModelFreeFlyer": "FreeFlyer"}


def model_spec(model):
    """The joints (with their bodies' inertias) and frames of a Pinocchio model, in order, as plain data.

    What the compiled engine rebuilds its own Pinocchio model from, joint by
    joint and frame by frame (``Plant.engine_spec``): any model the builder
    makes, in either space (``ENGINE_JOINTS``; a revolute joint about any
    axis carries its ``axis``).

    Raises
    ------
    ValueError
        For a joint the builder does not make.
    """
    joints = []
    for j in range(1, model.njoints):
        shortname = model.joints[j].shortname()
        kind = ENGINE_JOINTS.get(shortname)
        if kind is None:
            raise ValueError(f"the compiled engine has no joint of type {shortname}")
        Y = model.inertias[j]
        joints.append({"type": kind, "parent": int(model.parents[j]), "placement": model.jointPlacements[j].homogeneous,
                       "name": model.names[j], "mass": float(Y.mass), "lever": np.array(Y.lever), "inertia": np.array(Y.inertia),
                       "axis": np.array(model.joints[j].axis, float) if kind == "RevoluteUnaligned" else np.zeros(3)})
    frames = [{"name": f.name, "parent_joint": int(f.parentJoint), "parent_frame": int(f.parentFrame),
               "placement": f.placement.homogeneous, "type": int(f.type)} for f in list(model.frames)[1:]]
    return {"joints": joints, "frames": frames, "gravity": np.array(model.gravity.vector)}


def symmetric_mass_matrix(M):
    """The mass matrix from Pinocchio's ``data.M``, both triangles filled.

    Older Pinocchio releases fill only the upper triangle; newer ones fill
    both. Copying the upper triangle down is right for both.
    """
    il = np.tril_indices(M.shape[0], -1)
    H = M.copy()
    H[il] = M.T[il]
    return H




def gyroscopic_moment(theta, omega, rotor_momentum):
    """omega x (R(theta) h) for a planar body spinning at omega about z, shape (3,) (moments about x, y, z).

    A rotor's spin momentum h (object frame) adds R h to the body's angular
    momentum; Euler's equation gains omega x (R h) (the paper's F_omega,
    Eq. 7). With omega along z its z component is zero: in the plane the
    rotor changes nothing, and its x, y moments are carried by whatever keeps
    the motion planar.
    """
    c, s = np.cos(theta), np.sin(theta)
    h = np.asarray(rotor_momentum, float)
    h_world = np.array([c * h[0] - s * h[1], s * h[0] + c * h[1], h[2]])
    return np.cross([0.0, 0.0, omega], h_world)


def _angle(R):
    return float(np.arctan2(R[1, 0], R[0, 0]))


def wrap_angle(a):
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


_wrap = wrap_angle


class RobotModel:
    """What a controller may know of the robot: its dynamics and kinematics, in the plane or in 3-D.

    Built from a scenario (possibly the controllers' believed copy, for model
    error). Only the robot (base and arms) is modelled; the object is
    :class:`ObjectModel`.

    Parameters
    ----------
    scenario : Scenario
    source : str, optional
        Named in errors (a URDF arm's file).

    Notes
    -----
    Call :meth:`update` once per sample, then read the properties. ``H``,
    ``C`` and Jacobians are over the robot's own coordinates
    (``layout.robot`` order: base pose if it moves, then each arm's joints).
    Jacobian rows are the space's task rows of Pinocchio's
    LOCAL_WORLD_ALIGNED frame Jacobian: (v_x, v_y, omega_z) in the plane,
    (v, omega) in 3-D, world frame.
    """

    def __init__(self, scenario, *, source=None):
        self.model, self.layout, self.frames = build_model(scenario, include_object=False, source=source)
        self.data = self.model.createData()
        self.space = scenario.geometry
        self.rows = np.array(self.space.task_rows)
        self.n = self.model.nv
        self.n_arms = len(self.layout.arms)
        self.base_moves = scenario.base.mode != "fixed"
        self.base_actuated = scenario.base.mode == "free_flying"
        # does this Pinocchio fill the whole mass matrix, or its upper triangle only?
        q = np.linspace(0.3, 1.1, self.model.nq)
        pin.crba(self.model, self.data, q)
        M = self.data.M
        self._full_mass_matrix = bool(np.allclose(M, M.T) and np.any(np.tril(M, -1)))

    def update(self, q, v):
        """Compute H, C, Jacobians and Jdot v at the robot state ``(q, v)``, each shape (n,)."""
        pin.computeAllTerms(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)

    @property
    def H(self):
        """Mass matrix H(q), shape (n, n) (Eq. 2)."""
        M = self.data.M
        if self._full_mass_matrix:
            return M.copy()
        return symmetric_mass_matrix(M)

    @property
    def C(self):
        """Nonlinear velocity terms C(q, qdot), shape (n,) (Eq. 2)."""
        return self.data.nle.copy()

    def frame_terms(self, fid):
        """A frame's placement (``pin.SE3``), Jacobian (pose_size, n) and Jdot qdot (pose_size,), the space's rows."""
        model, data, rows = self.model, self.data, self.rows
        return (data.oMf[fid], pin.getFrameJacobian(model, data, fid, _LWA).take(rows, 0),
                pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.take(rows))

    def ee_terms(self):
        """Every end-effector's pose, Jacobian and Jdot qdot at once.

        Returns
        -------
        poses : ndarray, shape (n_arms, pose_size)
            Position, then orientation: the angle phi in the plane, the
            (roll, pitch, yaw) of the end-effector frame in 3-D (its
            rotation matrix: :meth:`ee_rotations`).
        J : ndarray, shape (n_arms * pose_size, n)
            The rows of each arm in turn.
        bias : ndarray, shape (n_arms * pose_size,)
        """
        model, data, rows = self.model, self.data, self.rows
        na, k = self.n_arms, len(rows)
        poses = np.empty((na, k))
        J = np.empty((k * na, self.n))
        bias = np.empty(k * na)
        oMf = data.oMf
        planar = k == 3
        for a, fid in enumerate(self.frames["ee"]):
            M = oMf[fid]
            if planar:
                t, R = M.translation.tolist(), M.rotation.tolist()
                poses[a] = (t[0], t[1], np.arctan2(R[1][0], R[0][0]))
            else:
                poses[a, :3] = M.translation
                poses[a, 3:] = rpy_of(M.rotation)
            # (``take`` is fancy indexing without its overhead)
            J[k * a:k * a + k] = pin.getFrameJacobian(model, data, fid, _LWA).take(rows, 0)
            bias[k * a:k * a + k] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.take(rows)
        return poses, J, bias

    def ee_rotations(self):
        """Every end-effector frame's rotation matrix (world frame), a list of (3, 3) arrays."""
        oMf = self.data.oMf
        return [oMf[fid].rotation.copy() for fid in self.frames["ee"]]

    def base_terms(self):
        """The base frame's placement, Jacobian and Jdot qdot (:meth:`frame_terms`; a moving base)."""
        return self.frame_terms(self.frames["base"])


class ObjectModel:
    """What a controller may know of the object: Eq. 7's M and F_omega, and the grasp points.

    Wrenches are about the CM, world frame, in the space's rows (f_x, f_y,
    n_z in the plane; (f, n) in 3-D); poses and rates are the scenario's
    (x_G, theta) or (x_G, roll, pitch, yaw).

    Parameters
    ----------
    scenario : Scenario
    """

    def __init__(self, scenario):
        obj = scenario.object
        self.space = scenario.geometry
        self.mass = obj.mass
        self.grasp_points = np.array(obj.grasp_points, dtype=float)
        self._planar = self.space.rotation_size == 1
        if self._planar:
            self.inertia = obj.inertia
            self.M = np.diag([obj.mass, obj.mass, obj.inertia])
            self.rotor_momentum = np.asarray(obj.rotor_momentum, float)
        else:
            self.inertia = np.diag(np.asarray(obj.inertia, float))  # principal moments, body frame
            self.rotor_momentum = np.zeros(3)

    def world_inertia(self, R):
        """I_w = R I_body R^T, shape (3, 3) (3-D)."""
        return R @ self.inertia @ R.T

    def mass_matrix(self, x):
        """M of Eq. 7 at pose ``x``: diag(m, m, I) in the plane, diag(m 1, R I R^T) in 3-D, shape (pose_size, pose_size)."""
        if self._planar:
            return self.M
        M = np.zeros((6, 6))
        M[:3, :3] = self.mass * np.eye(3)
        M[3:, 3:] = self.world_inertia(rpy_matrix(x[3:]))
        return M

    def nonlinear_terms(self, x, xdot):
        """F_omega of Eq. 7, shape (pose_size,).

        Plane: no velocity terms in (x_G, y_G); the rotation row gets the
        rotor's (omega x R h)_z, zero for omega along z (see
        :func:`gyroscopic_moment`). 3-D: (0, omega x I_w omega), omega =
        S(delta) delta' (Eq. 10).
        """
        if self._planar:
            F = np.zeros(3)
            if self.rotor_momentum.any():
                F[2] = gyroscopic_moment(x[2], xdot[2], self.rotor_momentum)[2]
            return F
        R = rpy_matrix(x[3:])
        omega = euler_rate_matrix(x[3:]) @ xdot[3:]
        I_w = self.world_inertia(R)
        return np.concatenate([np.zeros(3), cross(omega, I_w @ omega)])
