"""The shared free-flyer plant: base, arms and object as one Pinocchio model.

The multibody tree is built by Pinocchio from the scenario: the base (fixed,
or a planar floating body for ``free_flying`` / ``free_floating``), each arm
a chain of revolute joints mounted on it, and the object as a separate
floating body. The closed chains of the grasp are not in the tree; they are
constraints:

* ``pivot`` -- the end-effector point and the grasp point coincide (two
  equations in the plane): an exact constraint, solved with the dynamics in
  one KKT system (``pinocchio.forwardDynamics``) with Baumgarte
  stabilisation of the constraint drift.
* ``rigid`` -- the same plus the relative angle (a weld).
* ``rcc`` -- a spring-damper between end-effector and grasp point that
  passes force only (the paper's Remote Centre Compliance).

Walls are unilateral penalty contacts on chosen object points.

Coordinates: every joint here is Euclidean (revolute about z, or prismatic
along world x and y for a floating body), so ``q`` and ``v = dq/dt`` have the
same size and integration is plain addition. Task-space quantities are taken
from Pinocchio's 6-D frame quantities through a row selection
(``TASK_ROWS``: x, y and the z rotation in the plane), so that the same code
serves spatial arms once their joints and rows are added.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError

__all__ = [
    "TASK_ROWS",
    "LINEAR_ROWS",
    "ANGULAR_ROWS",
    "Layout",
    "build_model",
    "Plant",
    "PlantEvaluation",
    "RobotModel",
    "ObjectModel",
    "rotation",
    "wrap_angle",
    "gyroscopic_moment",
    "model_spec",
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


def _inertia(mass, com_x, izz):
    # Planar bodies: only I_zz acts. The other two principal moments are set
    # equal to it so the tensor is physically valid for Pinocchio.
    return pin.Inertia(float(mass), np.array([float(com_x), 0.0, 0.0]), np.diag([izz, izz, izz]).astype(float))


def _se2(x, y, angle=0.0):
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pin.SE3(R, np.array([float(x), float(y), 0.0]))


@dataclass(frozen=True)
class Layout:
    """Where each body's coordinates sit in ``q``/``v`` and the command ``u``.

    Attributes
    ----------
    nq : int
        Size of ``q`` (equal to ``nv`` here).
    base : ndarray of int, shape (0,) or (3,)
        Indices of the base pose (x, y, theta) when the base moves.
    arms : tuple of ndarray of int
        Joint indices of each arm.
    object : ndarray of int, shape (3 n_segments,) or (0,)
        Indices of the object's coordinates: its pose (x_G, y_G, theta) for a
        rigid object, each segment's pose in turn for a flexible one.
    robot : ndarray of int
        Base then arm indices (the robot's own coordinates, in order).
    actuated : ndarray of int
        The coordinates the command ``u`` drives, in ``u``'s order.
    segments : tuple of ndarray of int
        The pose indices of each object segment (one for a rigid object).
    """

    nq: int
    base: np.ndarray
    arms: tuple
    object: np.ndarray
    robot: np.ndarray
    actuated: np.ndarray
    segments: tuple = ()


def build_model(scenario, *, include_object=True):
    """Build the Pinocchio model of a scenario's robot (and object).

    Parameters
    ----------
    scenario : Scenario
    include_object : bool
        Add the object as a floating body (the plant) or not (a controller's
        model of the robot alone).

    Returns
    -------
    model : pinocchio.Model
    layout : Layout
    frames : dict
        Frame ids: ``"ee"`` (tuple, one per arm), ``"grasp"`` (tuple, one per
        object grasp point), ``"contact"`` (tuple of tuples, per wall),
        ``"object"`` (the object's CM frame) and ``"base"``.
    """
    model = pin.Model()
    model.name = scenario.name
    g = scenario.gravity
    model.gravity = pin.Motion(np.array([g[0], g[1], 0.0, 0.0, 0.0, 0.0]))
    base = scenario.base
    idx = 0
    base_idx = np.array([], dtype=int)
    if base.mode == "fixed":
        base_joint = 0
        base_placement = _se2(*base.pose)
    else:
        jx = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "base_x")
        jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), "base_y")
        base_joint = model.addJoint(jy, pin.JointModelRZ(), pin.SE3.Identity(), "base_theta")
        model.appendBodyToJoint(base_joint, _inertia(base.mass, 0.0, base.inertia), pin.SE3.Identity())
        base_placement = pin.SE3.Identity()
        base_idx = np.arange(3)
        idx = 3
    base_frame = model.addFrame(pin.Frame("base", base_joint, 0, base_placement, pin.FrameType.OP_FRAME))

    arm_idx, ee_frames = [], []
    fm, fi = scenario.link_scale
    scaled = (fm, fi) != (1.0, 1.0)
    for a, arm in enumerate(scenario.arms):
        parent = base_joint
        placement = base_placement * _se2(*arm.mount)
        start = idx
        for j, link in enumerate(arm.links):
            jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"arm{a + 1}_joint{j + 1}")
            # (the controllers' believed model scales every link: scenario.link_scale, from model_error)
            model.appendBodyToJoint(jid, _inertia(link.mass * fm, link.com, link.inertia * fi) if scaled else
                                    _inertia(link.mass, link.com, link.inertia), pin.SE3.Identity())
            model.addFrame(pin.Frame(f"arm{a + 1}_link{j + 1}", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
            parent = jid
            placement = _se2(link.length, 0.0)
            idx += 1
        ee_frames.append(model.addFrame(pin.Frame(f"ee{a + 1}", parent, 0, placement, pin.FrameType.OP_FRAME)))
        arm_idx.append(np.arange(start, idx))

    grasp_frames, contact_frames, obj_frame, bushing_frames = (), (), -1, ()
    obj_idx = np.array([], dtype=int)
    segments = ()
    if include_object:
        obj = scenario.object
        flex = obj.flexible
        # a rigid object is one segment at the object frame's origin
        parts = [(obj.mass, obj.inertia, (0.0, 0.0))] if flex is None else [(sg.mass, sg.inertia, sg.com) for sg in flex.segments]
        seg_joints, seg_idx = [], []
        for k, (mass, inertia, _) in enumerate(parts):
            tag = "object" if flex is None else f"segment{k + 1}"
            jx = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), f"{tag}_x")
            jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), f"{tag}_y")
            jt = model.addJoint(jy, pin.JointModelRZ(), pin.SE3.Identity(), f"{tag}_theta")
            model.appendBodyToJoint(jt, _inertia(mass, 0.0, inertia), pin.SE3.Identity())
            seg_joints.append(jt)
            seg_idx.append(np.arange(idx, idx + 3))
            idx += 3
        segments = tuple(seg_idx)
        com = [np.asarray(c, float) for _, _, c in parts]

        def on_segment(k, name, point):
            # a point given in the object frame, attached to segment k (frames aligned at rest)
            p = np.asarray(point, float) - com[k]
            return model.addFrame(pin.Frame(name, seg_joints[k], 0, _se2(*p), pin.FrameType.OP_FRAME))

        def nearest(point):
            return int(np.argmin([np.hypot(*(np.asarray(point) - c)) for c in com]))

        obj_frame = model.addFrame(pin.Frame("object", seg_joints[0], 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
        grasp_seg = [0] * len(obj.grasp_points) if flex is None else [k - 1 for k in flex.grasp_segments]
        grasp_frames = tuple(on_segment(grasp_seg[i], f"grasp{i + 1}", r) for i, r in enumerate(obj.grasp_points))
        # wall contact points belong to the segment whose CM is nearest at rest
        contact_frames = tuple(tuple(on_segment(nearest(p), f"{w.name}_point{k + 1}", p) for k, p in enumerate(w.contact_points))
                               for w in scenario.walls)
        if flex is not None:
            bushing_frames = tuple((on_segment(j, f"bushing{j + 1}_a", b.point), on_segment(j + 1, f"bushing{j + 1}_b", b.point))
                                   for j, b in enumerate(flex.bushings))
        obj_idx = np.concatenate(seg_idx)

    robot = np.concatenate([base_idx, *arm_idx]).astype(int)
    if base.mode == "free_flying":
        actuated = robot
    else:
        actuated = np.concatenate(arm_idx).astype(int)
    layout = Layout(nq=idx, base=base_idx, arms=tuple(arm_idx), object=obj_idx, robot=robot, actuated=actuated,
                    segments=segments)
    frames = {"ee": tuple(ee_frames), "grasp": grasp_frames, "contact": contact_frames, "object": obj_frame, "base": base_frame,
              "bushing": bushing_frames}
    assert model.nq == model.nv == idx
    return model, layout, frames


def model_spec(model):
    """The joints (with their bodies' inertias) and frames of a planar Pinocchio model, in order, as plain data.

    What the compiled engine rebuilds its own Pinocchio model from, joint by
    joint and frame by frame (``Plant.engine_spec``).

    Raises
    ------
    ValueError
        For a joint other than the plane's (prismatic x, y; revolute z).
    """
    joints = []
    for j in range(1, model.njoints):
        shortname = model.joints[j].shortname()
        kind = {"JointModelPX": "PX", "JointModelPY": "PY", "JointModelRZ": "RZ"}.get(shortname)
        if kind is None:
            raise ValueError(f"the compiled engine has no joint of type {shortname}")
        Y = model.inertias[j]
        joints.append({"type": kind, "parent": int(model.parents[j]), "placement": model.jointPlacements[j].homogeneous,
                       "name": model.names[j], "mass": float(Y.mass), "lever": np.array(Y.lever), "inertia": np.array(Y.inertia)})
    frames = [{"name": f.name, "parent_joint": int(f.parentJoint), "parent_frame": int(f.parentFrame),
               "placement": f.placement.homogeneous, "type": int(f.type)} for f in list(model.frames)[1:]]
    return {"joints": joints, "frames": frames, "gravity": np.array(model.gravity.vector)}


def _symmetric(M):
    # Older Pinocchio releases fill only the upper triangle of the mass
    # matrix; newer ones fill both. Copying the upper triangle down is right
    # for both.
    il = np.tril_indices(M.shape[0], -1)
    H = M.copy()
    H[il] = M.T[il]
    return H


@dataclass
class PlantEvaluation:
    """Everything the plant computed at one state under one command.

    Attributes
    ----------
    qdd : ndarray, shape (nq,)
        Generalised accelerations.
    grasp_forces : list of ndarray
        ``F_e`` of each arm's grasp: the force (and, for rigid grasps, the
        moment about the grasp point) the end-effector applies to the object,
        world frame. Shape (2,) for pivot and rcc, (3,) for rigid.
    contact_force : ndarray, shape (3,)
        The walls' total wrench on the object about its CM (f_x, f_y, n_z).
    contact_points : ndarray, shape (n_contacts, 2)
        World positions of the wall contact points.
    contact_normal_forces : ndarray, shape (n_contacts,)
        Normal force at each contact point (0 when apart).
    constraint_error : float
        Norm of the exact grasps' violation: positions (m) and, for rigid
        grasps, relative angles (rad).
    """

    qdd: np.ndarray
    grasp_forces: list
    contact_force: np.ndarray
    contact_points: np.ndarray
    contact_normal_forces: np.ndarray
    constraint_error: float


class Plant:
    """The simulated system: physics only, no control.

    Parameters
    ----------
    scenario : Scenario

    Notes
    -----
    The model and its parameters are immutable after construction; the
    Pinocchio ``data`` is scratch space reused by every evaluation.
    """

    def __init__(self, scenario):
        self.scenario = scenario
        self.model, self.layout, self.frames = build_model(scenario, include_object=True)
        self.data = self.model.createData()
        nq = self.layout.nq
        self.nq = nq
        self.nu = len(self.layout.actuated)
        self.actuation = np.zeros((nq, self.nu))
        self.actuation[self.layout.actuated, np.arange(self.nu)] = 1.0
        self.grasps = scenario.grasp_of_arm
        self.command_limit = self._limits(scenario)
        self._command_floor = -self.command_limit
        omega = scenario.simulation.baumgarte_frequency
        # critically damped Baumgarte: e'' + 2 w e' + w^2 e = 0
        self._bg_d, self._bg_p = 2.0 * omega, omega**2
        self._exact = [i for i, g in enumerate(self.grasps) if g.type in ("pivot", "rigid")]
        self._rcc = [i for i, g in enumerate(self.grasps) if g.type == "rcc"]
        self._n_lambda = sum(2 if self.grasps[i].type == "pivot" else 3 for i in self._exact)
        self._zero_lambda = np.zeros(0)
        self.walls = scenario.walls
        flex = scenario.object.flexible
        self._segment_com = [np.zeros(2)] if flex is None else [np.asarray(sg.com, float) for sg in flex.segments]
        self._segment_mass = np.array([scenario.object.mass] if flex is None else [sg.mass for sg in flex.segments])
        self._bushing_terms = [] if flex is None else [
            (fa, fb, self.layout.segments[j], self.layout.segments[j + 1], np.asarray(b.stiffness, float), np.asarray(b.damping, float))
            for j, ((fa, fb), b) in enumerate(zip(self.frames["bushing"], flex.bushings))]
        self._measure_segment = None
        if flex is not None and flex.measured_pose == "segment":
            self._measure_segment = self.layout.segments[flex.measured_segment - 1]
        # the measured angle's reference line: from the first to the last grasp point
        gp = np.asarray(scenario.object.grasp_points, float)
        self._line_frames = (self.frames["grasp"][0], self.frames["grasp"][-1])
        self._line_angle0 = float(np.arctan2(*(gp[-1] - gp[0])[::-1])) if len(gp) > 1 else 0.0
        q0, v0 = self._initial_state(scenario)
        self.q0, self.v0 = q0, v0
        self._rest = self._rest_offsets(scenario, q0)
        # per-grasp constants for the hot path: (kind, ee frame, grasp frame, K, B, rest)
        # kind "rcc" is the end-effector-frame RCC, "rcc_inertial" the spec's small-rotation form
        self._grasp_terms = [
            ("rcc_inertial" if g.type == "rcc" and g.compliance_frame == "inertial" else g.type,
             self.frames["ee"][i], self.frames["grasp"][g.point - 1],
             np.asarray(g.stiffness, float) if g.type == "rcc" else None,
             np.asarray(g.damping, float) if g.type == "rcc" else None,
             self._centre.get(i) if g.type == "rcc" and g.compliance_frame == "end_effector" else self._rest.get(i))
            for i, g in enumerate(self.grasps)]
        # the inertial-frame RCC's law is evaluated in scalars: its constants as tuples of floats
        self._grasp_terms = [(kind, fe, fg, *(tuple(float(x) for x in a) for a in (K, B, rest))) if kind == "rcc_inertial"
                             else (kind, fe, fg, K, B, rest) for kind, fe, fg, K, B, rest in self._grasp_terms]
        self._wall_terms = [(np.asarray(w.point, float), np.asarray(w.normal, float), w.stiffness, w.damping, self.frames["contact"][k])
                            for k, w in enumerate(self.walls)]
        self._n_contacts = sum(len(w.contact_points) for w in self.walls)
        # F_o of Eq. 7: a constant wrench on the object about its CM, in the
        # object's generalised coordinates (x_G, y_G, theta) directly
        self._tau_external = np.zeros(self.nq)
        # (a flexible object takes F_o on its first segment, about that segment's CM)
        self._tau_external[self.layout.segments[0]] = scenario.external_wrench
        self._rotor = np.asarray(scenario.object.rotor_momentum, float)
        self._has_rotor = bool(self._rotor.any())
        # constant index maps of the hot path
        self._n_grasps = len(self.grasps)
        self._i_theta = int(self.layout.segments[0][2])
        act = self.layout.actuated
        # u's coordinates in tau: a slice when they are one contiguous run (they are, here), else the index array
        contiguous = len(act) > 0 and np.array_equal(act, np.arange(act[0], act[0] + len(act)))
        self._actuated_index = slice(int(act[0]), int(act[0]) + len(act)) if contiguous else act
        robot = self.layout.robot
        self._robot_index = (slice(int(robot[0]), int(robot[0]) + len(robot))
                             if len(robot) and np.array_equal(robot, np.arange(robot[0], robot[0] + len(robot))) else robot)
        self._lambda_rows, row = [], 0
        for i in self._exact:
            k = 2 if self.grasps[i].type == "pivot" else 3
            self._lambda_rows.append((i, row, row + k))
            row += k

    # -- construction helpers ------------------------------------------------
    def _limits(self, scenario):
        lim = []
        if scenario.base.mode == "free_flying":
            b = scenario.base
            lim += [b.force_limit, b.force_limit, b.torque_limit]
        for arm in scenario.arms:
            lim += [link.torque_limit for link in arm.links]
        return np.array(lim, dtype=float)

    def _initial_state(self, scenario):
        L = self.layout
        q = np.zeros(self.nq)
        v = np.zeros(self.nq)
        if len(L.base):
            q[L.base] = scenario.base.pose
            v[L.base] = scenario.base.velocity
        for a, arm in enumerate(scenario.arms):
            q[L.arms[a]] = arm.q0
            v[L.arms[a]] = arm.qd0
        init = scenario.object.initial
        if init.pose is not None:
            pose = np.asarray(init.pose, float)
        else:
            # Place the object so that the chosen grasp closes exactly:
            # x_G = p_E - R(theta) r_e (spec: "x_G(0) = p_E1(0) - r_e1").
            point = init.at_grasp - 1
            arm = next(i for i, g in enumerate(self.grasps) if g.point - 1 == point)
            pin.framesForwardKinematics(self.model, self.data, q)
            p_e = self.data.oMf[self.frames["ee"][arm]].translation[:2]
            r = rotation(init.theta) @ np.asarray(scenario.object.grasp_points[point])
            pose = np.array([*(p_e - r), init.theta])
        # every segment at rest in the object frame (a rigid object: one, at the origin)
        R = rotation(pose[2])
        w = np.asarray(init.velocity, float)
        for k, idx in enumerate(L.segments):
            c = R @ self._segment_com[k]
            q[idx] = [*(pose[:2] + c), pose[2]]
            v[idx] = [w[0] - w[2] * c[1], w[1] + w[2] * c[0], w[2]]
        return q, v

    def _rest_offsets(self, scenario, q0):
        self._centre = {}
        pin.framesForwardKinematics(self.model, self.data, q0)
        rest = {}
        for i, g in enumerate(self.grasps):
            pe = self.data.oMf[self.frames["ee"][i]]
            pg = self.data.oMf[self.frames["grasp"][g.point - 1]]
            if g.type == "rcc":
                d0 = (pe.translation[:2] - pg.translation[:2]) if g.rest_offset == "initial" else np.asarray(g.rest_offset, float)
                rest[i] = d0
                # the compliance centre in the end-effector frame: p_c = p_E + R_E c_E = p_E - d0 at t = 0
                self._centre[i] = -pe.rotation[:2, :2].T @ d0
            elif g.type == "rigid":
                rest[i] = _angle(pe.rotation) - _angle(pg.rotation)
        return rest

    def initial_state(self):
        """``(q0, v0)`` from the scenario, each shape (nq,)."""
        return self.q0.copy(), self.v0.copy()

    @property
    def rcc_rest_offsets(self):
        """``{arm index: d0}`` for each RCC grasp, world frame, shape (2,)."""
        return {i: d.copy() for i, d in self._rest.items() if self.grasps[i].type == "rcc"}

    def check_initial_grasps(self, tol=1e-6, *, source=None):
        """Raise ScenarioError if an exact grasp does not close at t = 0, or a grasp is beyond its arm's reach."""
        pin.framesForwardKinematics(self.model, self.data, self.q0)
        for i, g in enumerate(self.grasps):
            arm = self.scenario.arms[g.arm - 1]
            shoulder = self.data.oMi[self.model.getJointId(f"arm{g.arm}_joint1")].translation[:2]
            point = self.data.oMf[self.frames["grasp"][g.point - 1]].translation[:2]
            reach = sum(link.length for link in arm.links)
            distance = float(np.linalg.norm(point - shoulder))
            if distance > reach * (1 + 1e-9):
                raise ScenarioError(f"grasp point {g.point} starts {distance:.4g} m from arm {g.arm}'s first joint, beyond its "
                                    f"reach of {reach:.4g} m (the sum of its link lengths); move the point or the arm's mount",
                                    source=source or self.scenario.name, field=f"grasps.{i}")
        for i in self._exact:
            g = self.grasps[i]
            gap = self.data.oMf[self.frames["ee"][i]].translation[:2] - self.data.oMf[self.frames["grasp"][g.point - 1]].translation[:2]
            if np.linalg.norm(gap) > tol:
                raise ScenarioError(
                    f"puts grasp point {g.point} {np.linalg.norm(gap):.4g} m from arm {g.arm}'s end-effector; "
                    f"a {g.type} grasp must start closed (use object.initial.at_grasp)",
                    source=source or self.scenario.name, field="object.initial.pose")

    # -- dynamics ------------------------------------------------------------
    def clip(self, u):
        """Apply the actuator limits to a command, shape (nu,)."""
        # np.clip's own definition, without its wrapper's overhead
        return np.minimum(np.maximum(u, self._command_floor), self.command_limit)

    def prepare(self, q, v):
        """Compute every torque-independent term at ``(q, v)``.

        Returns an opaque tuple for :meth:`solve`; two solves at the same
        state (the held and the new command) share one call.
        """
        return self._terms(q, v, True)

    def _terms(self, q, v, full):
        # ``full`` False (the integrator's stages): only (tau_ext, Jc, gamma)
        # are needed; the sensors' extras (grasp forces, the contact wrench
        # and points, the constraint error) are skipped. Every number that is
        # computed is computed by the same operations in both cases.
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        tau_ext = self._tau_external.copy()
        if self._has_rotor:  # Eq. 7's F_omega of the rotor: its planar (z) row
            i_theta = self._i_theta
            tau_ext[i_theta] -= gyroscopic_moment(q[i_theta], v[i_theta], self._rotor)[2]
        grasp_forces = [None] * self._n_grasps
        jc_rows, gamma = [], []  # the exact grasps' constraint rows and right-hand sides, in order
        err2 = 0.0
        oMf = data.oMf
        frame_jacobian, frame_acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
        bg_d, bg_p = self._bg_d, self._bg_p
        for i, (kind, fe, fg, K, B, rest) in enumerate(self._grasp_terms):
            Je = frame_jacobian(model, data, fe, _LWA)
            Jg = frame_jacobian(model, data, fg, _LWA)
            if kind == "rcc":
                # RCC mounted on the wrist: its compliance centre p_c is fixed in the
                # end-effector frame; f acts on the object at p_g and -f on the
                # end-effector's body at the same point, so the pair has no net
                # moment (angular momentum) and the spring's work balances its
                # energy (isotropic stiffness).
                Me = oMf[fe]
                pe, pg = Me.translation[:2], oMf[fg].translation[:2]
                arm = Me.rotation[:2, :2] @ rest
                pc = pe + arm
                J_centre = Je[:2] + np.outer((-arm[1], arm[0]), Je[5])
                f = K * (pc - pg) + B * ((J_centre - Jg[:2]) @ v)
                r = pg - pe
                tau_ext += (Jg[:2] - Je[:2] - np.outer((-r[1], r[0]), Je[5])).T @ f
                grasp_forces[i] = f
                continue
            dJ = Je - Jg
            # the position gap p_E - p_g, elementwise in scalars (the same IEEE operations as the arrays')
            te, tg = oMf[fe].translation.tolist(), oMf[fg].translation.tolist()
            g0, g1 = te[0] - tg[0], te[1] - tg[1]
            dv = dJ @ v
            if kind == "rcc_inertial":
                # the spec's form: f = K (p_E - p_g - d0) + B (v_E - v_g) with d0
                # fixed in the inertial frame; +f on the object at p_g, -f on the
                # end-effector at p_E (exact for energy; the pair's moment
                # (p_g - p_E) x f is not balanced, so angular momentum is not
                # conserved on a floating base)
                # (elementwise, in scalars: the same IEEE operations as the arrays';
                # K, B and d0 are tuples of floats here)
                (k0, k1), (b0, b1), (r0, r1) = K, B, rest
                w0, w1 = dv[:2].tolist()
                f = np.array((k0 * (g0 - r0) + b0 * w0, k1 * (g1 - r1) + b1 * w1))
                tau_ext -= dJ[:2].T @ f
                grasp_forces[i] = f
                continue
            drift = (frame_acc(model, data, fe, _LWA) - frame_acc(model, data, fg, _LWA)).vector
            if full:
                gap = np.array((g0, g1))
                err2 += gap @ gap
            a0, a1, _, _, _, a5 = drift.tolist()
            w0, w1, _, _, _, w5 = dv.tolist()
            jc_rows.append(dJ[:2])
            gamma += (a0 + bg_d * w0 + bg_p * g0, a1 + bg_d * w1 + bg_p * g1)
            if kind == "rigid":
                ang_err = _wrap(_angle(oMf[fe].rotation) - _angle(oMf[fg].rotation) - rest)
                if full:
                    err2 += ang_err * ang_err
                jc_rows.append(dJ[5:6])
                gamma.append(a5 + bg_d * w5 + bg_p * ang_err)
        if not jc_rows:
            Jc = np.empty((0, self.nq))
        elif len(jc_rows) == 1:
            # the integrator's stages hand Jc straight to the KKT solve (it reads
            # the values only); what prepare returns is an array of its own
            Jc = jc_rows[0].copy() if full else jc_rows[0]
        else:
            Jc = np.concatenate(jc_rows)
        gamma = np.array(gamma, float)
        if full:
            contact = np.zeros(3)
            cps = np.empty((self._n_contacts, 2))
            fns = np.zeros(self._n_contacts)
        c = 0
        for w0, n, k_w, b_w, fids in self._wall_terms:
            for fid in fids:
                p = oMf[fid].translation[:2]
                if full:
                    cps[c] = p
                depth = (w0 - p) @ n
                if depth > 0.0:
                    J = frame_jacobian(model, data, fid, _LWA)[:2]
                    fn = max(k_w * depth - b_w * ((J @ v) @ n), 0.0)  # unilateral: never pulls
                    if fn > 0.0:
                        f = fn * n
                        tau_ext += J.T @ f
                        if full:
                            r = p - self._composite_cm(q)
                            contact += (f[0], f[1], r[0] * f[1] - r[1] * f[0])
                            fns[c] = fn
                c += 1
        for fa, fb, ia, ib, K, B in self._bushing_terms:
            Ja = frame_jacobian(model, data, fa, _LWA)[:2]
            Jb = frame_jacobian(model, data, fb, _LWA)[:2]
            Ra = oMf[fa].rotation[:2, :2]  # segment a's frame (frames are aligned with their segment)
            d = Ra.T @ (oMf[fb].translation[:2] - oMf[fa].translation[:2])
            dd = Ra.T @ ((Jb - Ja) @ v)
            f = Ra @ (K[:2] * d + B[:2] * dd)  # pulls b back toward a
            tau_ext += (Ja - Jb).T @ f
            bend = K[2] * (q[ib[2]] - q[ia[2]]) + B[2] * (v[ib[2]] - v[ia[2]])
            tau_ext[ib[2]] -= bend
            # -dV/dtheta_a through segment a's frame: zero for equal axial and lateral stiffness
            tau_ext[ia[2]] += bend + d[0] * d[1] * (K[1] - K[0])
        if not full:
            return tau_ext, Jc, gamma
        return (tau_ext, Jc, gamma, grasp_forces, contact, cps, fns, np.sqrt(err2))

    # -- the compiled engine's view ---------------------------------------------
    def engine_spec(self):
        """Every constant of this plant as plain data, for the compiled engine (:mod:`micbench.engine.compiled`).

        The engine rebuilds the Pinocchio model from ``model`` and evaluates
        the same grasp, wall and bushing terms as :meth:`prepare` from these
        constants; nothing else of the plant is read.
        """
        # (a rotor, object.rotor_momentum, adds nothing here: in the plane its gyroscopic moment has no z row,
        # see gyroscopic_moment, and neither the plant nor F_omega of the controllers carries more)
        def vec(a):  # a grasp term's 2-vector (zeros where the kind has none)
            return np.zeros(2) if a is None or np.ndim(a) == 0 else np.asarray(a, float)

        grasps = [{"kind": kind, "ee_frame": int(fe), "grasp_frame": int(fg), "K": vec(K), "B": vec(B), "rest": vec(rest),
                   "rest_angle": float(rest) if kind == "rigid" else 0.0}
                  for kind, fe, fg, K, B, rest in self._grasp_terms]
        walls = [{"point": p, "normal": n, "stiffness": float(k), "damping": float(b), "frames": [int(f) for f in fids]}
                 for p, n, k, b, fids in self._wall_terms]
        L = self.layout
        bushings = [{"fa": int(fa), "fb": int(fb), "ia": [int(i) for i in ia], "ib": [int(i) for i in ib], "K": np.asarray(K, float),
                     "B": np.asarray(B, float)} for fa, fb, ia, ib, K, B in self._bushing_terms]
        measured = self._measure_segment
        return {"model": model_spec(self.model), "actuated": [int(i) for i in L.actuated], "robot": [int(i) for i in L.robot],
                "segments": [[int(i) for i in seg] for seg in L.segments], "segment_mass": [float(m) for m in self._segment_mass],
                "bushings": bushings,
                # object_pose: one segment's pose ("segment"), or the composite CM and the grasp line's angle
                "measure_segment": -1 if measured is None else next(k for k, seg in enumerate(L.segments)
                                                                    if np.array_equal(seg, measured)),
                "line_fa": int(self._line_frames[0]), "line_fb": int(self._line_frames[1]), "line_angle0": float(self._line_angle0),
                "object": [int(i) for i in L.segments[0]], "baumgarte_d": float(self._bg_d), "baumgarte_p": float(self._bg_p),
                "tau_external": self._tau_external.astype(float), "command_limit": self.command_limit.astype(float),
                "grasps": grasps, "walls": walls, "ee_frames": [int(f) for f in self.frames["ee"]]}

    # -- the object as the controllers' sensors see it -------------------------
    def _composite_cm(self, q):
        m = self._segment_mass
        if len(m) == 1:
            return q[self.layout.segments[0][:2]]
        return sum(mk * q[idx[:2]] for mk, idx in zip(m, self.layout.segments)) / m.sum()

    def object_pose(self, q, v, qdd=None):
        """The object's measured pose, rate (and acceleration, if ``qdd``), each shape (3,).

        Rigid: its coordinates. Flexible (``object.flexible.measured_pose``):
        ``composite`` -- the composite CM and the angle of the line from the
        first to the last grasp point (minus its angle at rest), as a
        marker-tracking camera would see it; ``segment`` -- one segment's
        pose. Requires :meth:`prepare` at ``(q, v)`` for the flexible
        composite angle (frame kinematics).
        """
        L = self.layout
        if len(L.segments) == 1 or self._measure_segment is not None:
            idx = L.segments[0] if self._measure_segment is None else self._measure_segment
            return (q[idx], v[idx]) if qdd is None else (q[idx], v[idx], qdd[idx])
        m = self._segment_mass / self._segment_mass.sum()
        seg = L.segments
        c = sum(mk * q[i[:2]] for mk, i in zip(m, seg))
        cd = sum(mk * v[i[:2]] for mk, i in zip(m, seg))
        model, data = self.model, self.data
        fa, fb = self._line_frames
        oMf = data.oMf
        d = oMf[fb].translation[:2] - oMf[fa].translation[:2]
        J = (pin.getFrameJacobian(model, data, fb, _LWA) - pin.getFrameJacobian(model, data, fa, _LWA))[:2]
        dd = J @ v
        n2 = d @ d
        cross = d[0] * dd[1] - d[1] * dd[0]
        # a continuous angle: the first segment's, plus the line's small offset from it
        theta0 = q[seg[0][2]]
        theta = theta0 + _wrap(np.arctan2(d[1], d[0]) - self._line_angle0 - theta0)
        x, xd = np.array([c[0], c[1], theta]), np.array([cd[0], cd[1], cross / n2])
        if qdd is None:
            return x, xd
        bias = (pin.getFrameClassicalAcceleration(model, data, fb, _LWA).linear[:2]
                - pin.getFrameClassicalAcceleration(model, data, fa, _LWA).linear[:2])
        ddd = J @ qdd + bias
        cdd = sum(mk * qdd[i[:2]] for mk, i in zip(m, seg))
        thdd = (d[0] * ddd[1] - d[1] * ddd[0]) / n2 - 2.0 * (d @ dd) * cross / n2**2
        return x, xd, np.array([cdd[0], cdd[1], thdd])

    def _qdd(self, tau_ext, Jc, gamma, u):
        tau = tau_ext
        tau[self._actuated_index] += u  # tau_ext is this evaluation's own array
        if self._n_lambda:
            return pin.forwardDynamics(self.model, self.data, tau, Jc, gamma).copy()
        # no exact grasp: plain H qdd = tau - C
        return np.linalg.solve(_symmetric(self.data.M), tau - self.data.nle)

    def solve(self, prepared, u):
        """Accelerations and forces at the prepared state under command ``u``.

        Returns
        -------
        PlantEvaluation
        """
        tau_ext, Jc, gamma, grasp_forces, contact, cps, fns, err = prepared
        qdd = self._qdd(tau_ext.copy(), Jc, gamma, u)
        forces = list(grasp_forces)
        if self._n_lambda:
            lam = self.data.lambda_c
            # pinocchio: M qdd = tau - b + Jc^T lambda with Jc = J_ee - J_grasp,
            # so the end-effector receives lambda and the object -lambda.
            for i, a, b in self._lambda_rows:
                forces[i] = -lam[a:b]  # a new array
        return PlantEvaluation(qdd, forces, contact, cps, fns, err)

    def evaluate(self, q, v, u):
        """One-shot :meth:`prepare` + :meth:`solve` at ``(q, v)`` under ``u``."""
        return self.solve(self.prepare(q, v), u)

    def acceleration(self, q, v, u):
        """``qdd`` at ``(q, v)`` under command ``u``, shape (nq,) (the integrator's path)."""
        tau_ext, Jc, gamma = self._terms(q, v, False)
        return self._qdd(tau_ext, Jc, gamma, u)

    # -- energy and momentum (validation) -------------------------------------
    def kinetic_energy(self, q, v):
        """0.5 v^T H(q) v, from Pinocchio's mass matrix."""
        pin.crba(self.model, self.data, q)
        H = _symmetric(self.data.M)
        return 0.5 * v @ H @ v

    def potential_energy(self, q):
        """Elastic energy of the RCC springs and walls (microgravity), J."""
        pin.framesForwardKinematics(self.model, self.data, q)
        energy = 0.0
        for i in self._rcc:
            g = self.grasps[i]
            pe = self.data.oMf[self.frames["ee"][i]]
            pg = self.data.oMf[self.frames["grasp"][g.point - 1]].translation[:2]
            if g.compliance_frame == "end_effector":
                d = pe.translation[:2] + pe.rotation[:2, :2] @ self._centre[i] - pg
            else:
                d = pe.translation[:2] - pg - self._rest[i]
            energy += 0.5 * np.sum(np.asarray(g.stiffness) * d**2)
        for w, wall in enumerate(self.walls):
            for fid in self.frames["contact"][w]:
                depth = (np.asarray(wall.point) - self.data.oMf[fid].translation[:2]) @ np.asarray(wall.normal)
                if depth > 0:
                    energy += 0.5 * wall.stiffness * depth**2
        for fa, fb, ia, ib, K, B in self._bushing_terms:
            Ra = self.data.oMf[fa].rotation[:2, :2]
            d = Ra.T @ (self.data.oMf[fb].translation[:2] - self.data.oMf[fa].translation[:2])
            energy += 0.5 * (K[0] * d[0] ** 2 + K[1] * d[1] ** 2 + K[2] * (q[ib[2]] - q[ia[2]]) ** 2)
        if np.any(self.model.gravity.linear):
            energy += pin.computePotentialEnergy(self.model, self.data, q)
        return energy

    def momentum(self, q, v):
        """Total linear and angular momentum about the world origin, shape (3,): (p_x, p_y, L_z)."""
        pin.forwardKinematics(self.model, self.data, q, v)
        p = np.zeros(2)
        L = 0.0
        for j in range(1, self.model.njoints):
            Y = self.model.inertias[j]
            if Y.mass == 0.0:
                continue
            oMi = self.data.oMi[j]
            h = oMi.act(Y * self.data.v[j])  # body momentum, world frame, about the origin
            p += h.linear[:2]
            L += h.angular[2]
        L += self._rotor[2]  # the rotor's spin about z (its in-plane part is not a planar quantity)
        return np.array([p[0], p[1], L])

    def constraint_residual(self, q):
        """The exact grasps' position violation c(q), in the rows of the constraint Jacobian J_c, shape (m,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        out = []
        for kind, fe, fg, K, B, rest in self._grasp_terms:
            if kind in ("rcc", "rcc_inertial"):
                continue
            out.extend(oMf[fe].translation[:2] - oMf[fg].translation[:2])
            if kind == "rigid":
                out.append(_wrap(_angle(oMf[fe].rotation) - _angle(oMf[fg].rotation) - rest))
        return np.array(out)

    def constraint_error(self, q):
        """Norm of the exact grasps' position violation at ``q`` (m)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        err = 0.0
        for i in self._exact:
            g = self.grasps[i]
            d = self.data.oMf[self.frames["ee"][i]].translation[:2] - self.data.oMf[self.frames["grasp"][g.point - 1]].translation[:2]
            err += d @ d
        return float(np.sqrt(err))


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
    """What a controller may know of the robot: its dynamics and kinematics.

    Built from a scenario (possibly a perturbed copy, for model error). Only
    the robot (base and arms) is modelled; the object is :class:`ObjectModel`.

    Parameters
    ----------
    scenario : Scenario

    Notes
    -----
    Call :meth:`update` once per sample, then read the properties. ``H``,
    ``C`` and Jacobians are over the robot's own coordinates
    (``layout.robot`` order: base pose, then each arm's joints).
    """

    def __init__(self, scenario):
        self.model, self.layout, self.frames = build_model(scenario, include_object=False)
        self.data = self.model.createData()
        self.n = self.layout.nq
        self.n_arms = len(self.layout.arms)
        self.base_moves = scenario.base.mode != "fixed"
        self.base_actuated = scenario.base.mode == "free_flying"
        # does this Pinocchio fill the whole mass matrix, or its upper triangle only?
        q = np.linspace(0.3, 1.1, self.n)
        pin.crba(self.model, self.data, q)
        M = self.data.M
        self._full_mass_matrix = bool(np.allclose(M, M.T) and np.any(np.tril(M, -1)))

    def update(self, q, v):
        """Compute H, C, Jacobians and Jdot v at the robot state ``(q, v)``, each shape (n,)."""
        pin.computeAllTerms(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)
        self._v = v

    @property
    def H(self):
        """Mass matrix H(q), shape (n, n) (Eq. 2)."""
        M = self.data.M
        if self._full_mass_matrix:
            return M.copy()
        return _symmetric(M)

    @property
    def C(self):
        """Nonlinear velocity terms C(q, qdot), shape (n,) (Eq. 2)."""
        return self.data.nle.copy()

    def ee_terms(self):
        """Every end-effector's pose, Jacobian and Jdot qdot at once.

        Returns
        -------
        poses : ndarray, shape (n_arms, 3)
        J : ndarray, shape (n_arms * 3, n)
            Rows (x, y, phi) of each arm in turn.
        bias : ndarray, shape (n_arms * 3,)
        """
        model, data = self.model, self.data
        na = self.n_arms
        poses = np.empty((na, 3))
        J = np.empty((3 * na, self.n))
        bias = np.empty(3 * na)
        oMf = data.oMf
        for a, fid in enumerate(self.frames["ee"]):
            M = oMf[fid]
            t, R = M.translation.tolist(), M.rotation.tolist()
            poses[a] = (t[0], t[1], np.arctan2(R[1][0], R[0][0]))
            # (``take`` is fancy indexing without its overhead)
            J[3 * a:3 * a + 3] = pin.getFrameJacobian(model, data, fid, _LWA).take(TASK_ROWS, 0)
            bias[3 * a:3 * a + 3] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector.take(TASK_ROWS)
        return poses, J, bias


class ObjectModel:
    """What a controller may know of the object: Eq. 7's M and F_omega, and the grasp.

    Parameters
    ----------
    scenario : Scenario
    """

    def __init__(self, scenario):
        obj = scenario.object
        self.mass = obj.mass
        self.inertia = obj.inertia
        self.grasp_points = np.array(obj.grasp_points, dtype=float)
        self.M = np.diag([obj.mass, obj.mass, obj.inertia])
        self.rotor_momentum = np.asarray(obj.rotor_momentum, float)

    def mass_matrix(self, x):
        """M of Eq. 7, shape (3, 3)."""
        return self.M

    def nonlinear_terms(self, x, xdot):
        """F_omega of Eq. 7, shape (3,): the rotor's gyroscopic moment in the planar row.

        Planar rigid body: no velocity terms in (x_G, y_G); the rotation row
        gets (omega x R h)_z, which is zero for omega along z (see
        :func:`gyroscopic_moment`).
        """
        F = np.zeros(3)
        if self.rotor_momentum.any():
            F[2] = gyroscopic_moment(x[2], xdot[2], self.rotor_momentum)[2]
        return F
