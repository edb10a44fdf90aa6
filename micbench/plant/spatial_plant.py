"""The spatial free-flyer plant: base, 6-DOF arms and object in 3-D, one Pinocchio model.

The same interface as the planar :class:`~micbench.plant.model.Plant` (the
simulator, the stability analysis and the controllers' models see no
difference), built from a spatial :class:`~micbench.scenario.schema.Scenario`:

* the base: fixed (the arms hang from the universe at the base pose), or a
  free body (``free_flying``: its wrench is commanded; ``free_floating``:
  unactuated);
* each arm: a revolute chain from DH parameters or a URDF file
  (:func:`~micbench.plant.spatial.add_dh_arm`, :func:`~micbench.plant.spatial.add_urdf_arm`);
* the object: a free rigid body;
* grasps: exact pivots (spherical joints, 3 rows) and welds (6 rows) in one
  KKT solve with Baumgarte stabilisation (:func:`~micbench.plant.spatial.grasp_rows`);
* walls: planes with unilateral penalty contacts at chosen object points.

Coordinates. A free body (the object, a moving base) is a translation joint
(world-frame position) followed by Pinocchio's spherical ZYX joint, whose
coordinates are the Euler angles (yaw, pitch, roll) of R = Rz Ry Rx and whose
velocity is their rate. Every coordinate is then Euclidean: q and v = dq/dt
have the same size, integration is plain addition, and the simulator and the
linearisation work unchanged. The price is the Euler angles' singularity at
pitch = +-90 deg, where the mass matrix is singular: the plant reports it
(:meth:`SpatialPlant.coordinate_singularity`) and the simulator stops the run
there as diverged, with that reason. (The building blocks' free-flyer joint
and :func:`~micbench.plant.spatial.rkmk4_step` are the singularity-free way,
for bodies that tumble.)

The pose a sensor reports is (x, y, z, roll, pitch, yaw); its rate is
(x', y', z', roll', pitch', yaw') -- the Euler-angle rates, not the angular
velocity.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError
from micbench.plant.building import DHLink, Grasp, add_dh_arm, add_urdf_arm, grasp_rows, grasp_violation, independent_rows, new_model
from micbench.plant.model import Layout, PlantEvaluation, _symmetric
from micbench.rotations import cross, euler_rates, rpy_of, skew

__all__ = ["build_spatial_model", "SpatialPlant", "SpatialRobotModel", "SpatialObjectModel", "pose_se3", "COORDINATE_MARGIN"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: a free body whose |cos(pitch)| falls below this (pitch beyond about 89.4 deg) stops the run
COORDINATE_MARGIN = 0.01


def pose_se3(pose):
    """``pin.SE3`` of a pose (x, y, z, roll, pitch, yaw), R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pose = np.asarray(pose, float)
    return pin.SE3(pin.rpy.rpyToMatrix(*pose[3:]), pose[:3].copy())


def _add_free_body(model, name, mass, inertia):
    """Translation (world) then spherical ZYX joint; returns the ZYX joint (the body's)."""
    jt = model.addJoint(0, pin.JointModelTranslation(), pin.SE3.Identity(), f"{name}_position")
    jr = model.addJoint(jt, pin.JointModelSphericalZYX(), pin.SE3.Identity(), f"{name}_orientation")
    model.appendBodyToJoint(jr, pin.Inertia(float(mass), np.zeros(3), np.diag(np.asarray(inertia, float))), pin.SE3.Identity())
    return jr


def _free_q(pose):
    """A free body's coordinates (x, y, z, yaw, pitch, roll) from a pose (x, y, z, roll, pitch, yaw)."""
    p = np.asarray(pose, float)
    return np.array([p[0], p[1], p[2], p[5], p[4], p[3]])


def build_spatial_model(scenario, *, include_object=True, grasp_rotations=None, link_scale=(1.0, 1.0), source=None):
    """The Pinocchio model of a spatial scenario's robot (and object).

    Parameters
    ----------
    scenario : Scenario
    include_object : bool
        Add the object (the plant) or not (a controller's model of the robot).
    grasp_rotations : sequence of ndarray (3, 3), optional
        Each grasp frame's rotation in the object frame (a weld holds the
        end-effector at it); default identity.
    link_scale : (float, float)
        Factors on every arm link's mass and rotational inertia (the
        controllers' model error).

    Returns
    -------
    model : pinocchio.Model
    layout : Layout
    frames : dict
        ``"ee"``, ``"grasp"``, ``"contact"`` (per wall), ``"object"``, ``"base"`` frame ids.
    """
    model = new_model(scenario.gravity)
    model.name = scenario.name
    base = scenario.base
    if base.mode == "fixed":
        base_joint, base_placement = 0, pose_se3(base.pose)
    else:
        base_joint, base_placement = _add_free_body(model, "base", base.mass, base.inertia), pin.SE3.Identity()
    base_frame = model.addFrame(pin.Frame("base", base_joint, 0, base_placement, pin.FrameType.OP_FRAME))
    ee_names, arm_joints = [], []
    for a, arm in enumerate(scenario.arms):
        prefix = f"arm{a + 1}"
        mount = base_placement * pose_se3(arm.mount)
        if arm.links is not None:  # a planar chain (Table 1's format) in the mount's x-y plane: DH a = length, alpha = d = 0
            links = [DHLink(k.length, 0.0, 0.0, 0.0, k.mass, (k.com, 0.0, 0.0), (k.inertia,) * 3, k.torque_limit) for k in arm.links]
            joints, ee = add_dh_arm(model, base_joint, mount, links, prefix)
            ee_names.append(model.frames[ee].name)
        elif arm.dh is not None:
            links = [DHLink(l.a, l.alpha, l.d, l.theta0, l.mass, l.com, l.inertia, l.torque_limit) for l in arm.dh]
            joints, ee = add_dh_arm(model, base_joint, mount, links, prefix)
            ee_names.append(model.frames[ee].name)
        else:
            path = scenario.urdf_path(arm)
            if not path.is_file():
                raise ScenarioError(f"URDF file {str(path)!r} not found (paths are relative to the scenario file)",
                                    source=source or scenario.name, field=f"arms.{a}.urdf")
            model, joints, ee = add_urdf_arm(model, path, base_frame, pose_se3(arm.mount), arm.ee_link, prefix)
            ee_names.append(model.frames[ee].name)
            if len(arm.q0) != len(joints):
                raise ScenarioError(f"must have one angle per joint of {arm.urdf} ({len(joints)}), got {len(arm.q0)}",
                                    source=source or scenario.name, field=f"arms.{a}.q0")
            limits = [model.effortLimit[model.joints[j].idx_v] for j in joints]
            if not all(np.isfinite(limits)) or min(limits) <= 0:
                raise ScenarioError(f"every joint of {arm.urdf} needs a positive <limit effort=...> (the torque limit); got {limits}",
                                    source=source or scenario.name, field=f"arms.{a}.urdf")
        arm_joints.append(joints)
    if tuple(link_scale) != (1.0, 1.0):
        fm, fi = link_scale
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
        parts = [(obj.mass, obj.inertia, (0.0, 0.0, 0.0))] if flex is None else [(sg.mass, sg.inertia, sg.com) for sg in flex.segments]
        for k, (mass, inertia, _) in enumerate(parts):
            seg_joints.append(_add_free_body(model, "object" if flex is None else f"segment{k + 1}", mass, inertia))
        com = [np.asarray(c, float) for _, _, c in parts]

        def on_segment(k, name, point, R=np.eye(3)):
            # a point given in the object frame, attached to segment k (frames aligned at rest)
            return model.addFrame(pin.Frame(name, seg_joints[k], 0, pin.SE3(np.asarray(R, float), np.asarray(point, float) - com[k]),
                                            pin.FrameType.OP_FRAME))

        def nearest(point):
            return int(np.argmin([np.linalg.norm(np.asarray(point, float) - c) for c in com]))

        frames["segments"] = tuple(on_segment(k, f"segment{k + 1}_cm", com[k]) for k in range(len(parts)))
        # the object frame (its origin: the composite CM at rest), carried by the first segment
        frames["object"] = on_segment(0, "object", (0.0, 0.0, 0.0))
        rots = grasp_rotations or [np.eye(3)] * len(obj.grasp_points)
        grasp_seg = [0] * len(obj.grasp_points) if flex is None else [k - 1 for k in flex.grasp_segments]
        frames["grasp"] = tuple(on_segment(grasp_seg[i], f"grasp{i + 1}", r, R) for i, (r, R) in enumerate(zip(obj.grasp_points, rots)))
        frames["contact"] = tuple(tuple(on_segment(nearest(p), f"{w.name}_point{k + 1}", p) for k, p in enumerate(w.contact_points))
                                  for w in scenario.walls)
        frames["bushing"] = () if flex is None else tuple(
            (on_segment(j, f"bushing{j + 1}_a", b.point), on_segment(j + 1, f"bushing{j + 1}_b", b.point)) for j, b in enumerate(flex.bushings))
    # coordinates: every joint here has nq == nv
    assert model.nq == model.nv
    idx_of = lambda j: np.arange(model.joints[j].idx_q, model.joints[j].idx_q + model.joints[j].nq)  # noqa: E731
    base_idx = (np.concatenate([idx_of(base_joint - 1), idx_of(base_joint)]) if base_joint else np.array([], dtype=int))
    arms = tuple(np.concatenate([idx_of(j) for j in joints]).astype(int) for joints in arm_joints)
    segments = tuple(np.concatenate([idx_of(j - 1), idx_of(j)]) for j in seg_joints)
    obj_idx = np.concatenate(segments) if segments else np.array([], dtype=int)
    robot = np.concatenate([base_idx, *arms]).astype(int)
    actuated = robot if base.mode == "free_flying" else np.concatenate(arms).astype(int)
    layout = Layout(nq=model.nq, base=base_idx, arms=arms, object=obj_idx, robot=robot, actuated=actuated, segments=segments)
    return model, layout, frames


def _contiguous(idx):
    idx = np.asarray(idx, int)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class SpatialPlant:
    """The simulated spatial system: physics only, no control (the planar :class:`~micbench.plant.model.Plant`'s interface).

    Parameters
    ----------
    scenario : Scenario
    source : str, optional
        The scenario file, for error messages.
    """

    space = "spatial"

    def __init__(self, scenario, *, source=None):
        self.scenario = scenario
        self.grasps = scenario.grasp_of_arm
        # first without the grasp rotations: the initial state fixes them (welds hold the initial relative orientation)
        self.model, self.layout, self.frames = build_spatial_model(scenario, source=source)
        self.data = self.model.createData()
        q0, v0 = self._initial_state(scenario)
        pin.framesForwardKinematics(self.model, self.data, q0)
        R_obj = self.data.oMf[self.frames["object"]].rotation
        rots = [np.eye(3)] * len(scenario.object.grasp_points)
        for i, g in enumerate(self.grasps):
            if g.type == "rigid":
                rots[g.point - 1] = R_obj.T @ self.data.oMf[self.frames["ee"][i]].rotation
        self.model, self.layout, self.frames = build_spatial_model(scenario, grasp_rotations=rots, source=source)
        self.data = self.model.createData()
        self.q0, self.v0 = q0, v0
        self.nq = self.model.nq
        L = self.layout
        self.nu = len(L.actuated)
        self._actuated_index = _contiguous(L.actuated)
        self._robot_index = _contiguous(L.robot)
        self._base_wrench = scenario.base.mode == "free_flying"
        self._base_frame = self.frames["base"]
        self._base_index = L.base
        self._joint_index = np.concatenate(L.arms).astype(int)
        self.command_limit = self._limits(scenario)
        self._command_floor = -self.command_limit
        self._baumgarte = scenario.simulation.baumgarte_frequency
        self._grasp_terms = [(g.type, self.frames["ee"][i], self.frames["grasp"][g.point - 1], 3 if g.type == "pivot" else 6)
                             for i, g in enumerate(self.grasps)]
        self._grasps = [Grasp(fe, fg, kind) for kind, fe, fg, _ in self._grasp_terms]
        self._n_lambda = sum(k for *_, k in self._grasp_terms)
        # rows can be redundant when arms with fewer than six joints weld a free object (planar arms constrain its
        # out-of-plane motion twice): then J_c is reduced to its row space before the KKT solve
        self._reduce_rows = any(len(L.arms[i]) < k for i, (_, _, _, k) in enumerate(self._grasp_terms))
        self.walls = scenario.walls
        self._wall_terms = [(np.asarray(w.point, float), np.asarray(w.normal, float), w.stiffness, w.damping, self.frames["contact"][k])
                            for k, w in enumerate(self.walls)]
        self._n_contacts = sum(len(w.contact_points) for w in self.walls)
        # F_o acts on the first segment, about its CM (the whole object, when rigid)
        self._load_frame = self.frames["segments"][0]
        self._F_o = np.asarray(scenario.external_wrench, float)
        flex = scenario.object.flexible
        self._segment_mass = np.array([scenario.object.mass] if flex is None else [sg.mass for sg in flex.segments])
        self._segment_com = [np.zeros(3)] if flex is None else [np.asarray(sg.com, float) for sg in flex.segments]
        # what the sensors see: (x, y, z, yaw, pitch, roll) rows of one segment, and the composite CM or that segment's
        k = 0 if flex is None else flex.measured_segment - 1
        self._measured_rows = L.segments[k][[0, 1, 2, 5, 4, 3]]
        self._composite = flex is not None and flex.measured_pose == "composite"
        self._bushing_terms = [] if flex is None else [
            (fa, fb, np.asarray(b.stiffness, float), np.asarray(b.damping, float)) for (fa, fb), b in zip(self.frames["bushing"], flex.bushings)]
        names = ["the object"] if flex is None else [f"object segment {k + 1}" for k in range(len(L.segments))]
        self._free_pitch = [(n, int(idx[4])) for n, idx in zip(names, L.segments)] + ([("the base", int(L.base[4]))] if len(L.base) else [])

    # -- construction ---------------------------------------------------------
    def _limits(self, scenario):
        lim = []
        if scenario.base.mode == "free_flying":
            b = scenario.base
            lim += [b.force_limit] * 3 + [b.torque_limit] * 3
        for idx in self.layout.arms:
            lim += list(self.model.effortLimit[idx])
        return np.array(lim, dtype=float)

    def _initial_state(self, scenario):
        L = self.layout
        q, v = np.zeros(self.model.nq), np.zeros(self.model.nv)
        if len(L.base):
            q[L.base] = _free_q(scenario.base.pose)
            v[L.base] = self._free_rates(_free_q(scenario.base.pose), scenario.base.velocity)
        for a, arm in enumerate(scenario.arms):
            q[L.arms[a]] = arm.q0
            v[L.arms[a]] = arm.qd0
        init = scenario.object.initial
        if init.pose is not None:
            pose = np.asarray(init.pose, float)
        else:
            # place the object so the chosen grasp closes: x_G = p_E - R r_e
            point = init.at_grasp - 1
            arm = next(i for i, g in enumerate(self.grasps) if g.point - 1 == point)
            pin.framesForwardKinematics(self.model, self.data, q)
            Me = self.data.oMf[self.frames["ee"][arm]]
            if init.orientation is not None:
                R = pin.rpy.rpyToMatrix(*init.orientation)
            elif self.grasps[arm].type == "rigid":
                R = Me.rotation
            else:
                R = np.eye(3)
            p = Me.translation - R @ np.asarray(scenario.object.grasp_points[point], float)
            pose = np.concatenate([p, rpy_of(R)])
        # every segment at rest in the object frame (a rigid object: one, at the origin)
        flex = scenario.object.flexible
        coms = [np.zeros(3)] if flex is None else [np.asarray(sg.com, float) for sg in flex.segments]
        R = pin.rpy.rpyToMatrix(*pose[3:])
        vel = np.asarray(scenario.object.initial.velocity, float)
        for idx, c in zip(L.segments, coms):
            rc = R @ c
            q[idx] = _free_q(np.concatenate([pose[:3] + rc, pose[3:]]))
            v[idx] = self._free_rates(q[idx], np.concatenate([vel[:3] + cross(vel[3:], rc), vel[3:]]))
        return q, v

    @staticmethod
    def _free_rates(qb, velocity):
        """A free body's coordinate rates from (linear, angular) world velocity (inverting Eq. 10)."""
        yaw, pitch, roll = qb[3:]
        vel = np.asarray(velocity, float)
        return np.concatenate([vel[:3], euler_rates((roll, pitch, yaw), vel[3:])[::-1]])

    def coordinate_names(self):
        """A label per coordinate of q, in order (e.g. ``object position x``, ``arm1 joint3``)."""
        parts = {"JointModelTranslation": ("x", "y", "z"), "JointModelSphericalZYX": ("yaw", "pitch", "roll")}
        names = []
        for j in range(1, self.model.njoints):
            name = self.model.names[j].replace("_", " ")
            sub = parts.get(self.model.joints[j].shortname())
            names += [f"{name} {c}" for c in sub] if sub else [name] * self.model.joints[j].nq
        return names

    def initial_state(self):
        """``(q0, v0)`` from the scenario, each shape (nq,)."""
        return self.q0.copy(), self.v0.copy()

    def check_initial_grasps(self, tol=1e-6, *, source=None):
        """Raise ScenarioError if an exact grasp does not close at t = 0 (welds hold their initial orientation by construction)."""
        pin.framesForwardKinematics(self.model, self.data, self.q0)
        for i, g in enumerate(self.grasps):
            gap = self.data.oMf[self.frames["ee"][i]].translation - self.data.oMf[self.frames["grasp"][g.point - 1]].translation
            if np.linalg.norm(gap) > tol:
                raise ScenarioError(f"puts grasp point {g.point} {np.linalg.norm(gap):.4g} m from arm {g.arm}'s end-effector; "
                                    f"a {g.type} grasp must start closed (use object.initial.at_grasp, or move the arm)",
                                    source=source or self.scenario.name, field="object.initial")
        reason = self.coordinate_singularity(self.q0)
        if reason:
            raise ScenarioError(f"starts with {reason}", source=source or self.scenario.name, field="object.initial")

    def coordinate_singularity(self, q):
        """A message if a free body is at its Euler coordinates' singularity (pitch near +-90 deg), else ``""``."""
        for name, i in self._free_pitch:
            if abs(np.cos(q[i])) < COORDINATE_MARGIN:
                return (f"{name}'s pitch at {np.degrees(q[i]):.2f} deg, where the plant's ZYX Euler coordinates are singular "
                        f"(|cos(pitch)| < {COORDINATE_MARGIN:g})")
        return ""

    # -- dynamics -------------------------------------------------------------
    def clip(self, u):
        """Apply the actuator limits to a command, shape (nu,)."""
        return np.minimum(np.maximum(u, self._command_floor), self.command_limit)

    def prepare(self, q, v):
        """Every torque-independent term at ``(q, v)`` (an opaque tuple for :meth:`solve`; its [1] is J_c)."""
        return self._terms(q, v, True)

    def _terms(self, q, v, full):
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        oMf = data.oMf
        tau_ext = np.zeros(self.nq)
        if self._F_o.any():  # F_o about the CM, world frame: generalised force J^T F_o
            tau_ext += pin.getFrameJacobian(model, data, self._load_frame, _LWA).T @ self._F_o
        for fa, fb, K, B in self._bushing_terms:
            tau_ext -= self._bushing_force(fa, fb, K, B, v)
        Jc, gamma, violation = grasp_rows(model, data, v, self._grasps, self._baumgarte)
        # a free-flying base's command is a wrench (f, n) at its CM, world frame: generalised forces J_b^T (f, n)
        Jbb = pin.getFrameJacobian(model, data, self._base_frame, _LWA)[:, self._base_index] if self._base_wrench else None
        if full:
            contact = np.zeros(6)
            cps = np.empty((self._n_contacts, 3))
            fns = np.zeros(self._n_contacts)
            x_G = self._composite_cm(q)
        c = 0
        for w0, n, k_w, b_w, fids in self._wall_terms:
            for fid in fids:
                p = oMf[fid].translation
                if full:
                    cps[c] = p
                depth = (w0 - p) @ n
                if depth > 0.0:
                    J = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
                    fn = max(k_w * depth - b_w * ((J @ v) @ n), 0.0)  # unilateral: never pulls
                    if fn > 0.0:
                        f = fn * n
                        tau_ext += J.T @ f
                        if full:
                            contact[:3] += f
                            contact[3:] += cross(p - x_G, f)
                            fns[c] = fn
                c += 1
        if not full:
            return tau_ext, Jc, gamma, Jbb
        return tau_ext, Jc, gamma, contact, cps, fns, float(np.sqrt(violation @ violation)), Jbb

    def _qdd(self, tau_ext, Jc, gamma, u, Jbb):
        tau = tau_ext
        if Jbb is None:
            tau[self._actuated_index] += u
        else:
            tau[self._base_index] += Jbb.T @ u[:6]
            tau[self._joint_index] += u[6:]
        if not self._n_lambda:
            return np.linalg.solve(_symmetric(self.data.M), tau - self.data.nle), None
        U = None
        if self._reduce_rows:
            Jc, gamma, U = independent_rows(Jc, gamma)
        qdd = pin.forwardDynamics(self.model, self.data, tau, Jc, gamma).copy()
        lam = self.data.lambda_c.copy()
        return qdd, (lam if U is None else U @ lam)

    def solve(self, prepared, u):
        """Accelerations and forces at the prepared state under command ``u`` (a PlantEvaluation).

        ``grasp_forces[i]``: what end-effector i applies to the object at the
        grasp point, world frame: the force (pivot, shape (3,)) or force and
        moment about the grasp point (rigid, shape (6,)). ``contact_force``:
        the walls' wrench on the object about its CM, shape (6,).
        """
        tau_ext, Jc, gamma, contact, cps, fns, err, Jbb = prepared
        qdd, lam = self._qdd(tau_ext.copy(), Jc, gamma, u, Jbb)
        forces, row = [], 0
        for *_, k in self._grasp_terms:
            # M qdd = tau - b + J_c^T lambda with J_c = J_ee - J_grasp: the end-effector receives lambda, the object -lambda
            forces.append(-lam[row:row + k])
            row += k
        return PlantEvaluation(qdd, forces, contact, cps, fns, err)

    def evaluate(self, q, v, u):
        """One-shot :meth:`prepare` + :meth:`solve`."""
        return self.solve(self.prepare(q, v), u)

    def acceleration(self, q, v, u):
        """``qdd`` at ``(q, v)`` under command ``u``, shape (nq,)."""
        tau_ext, Jc, gamma, Jbb = self._terms(q, v, False)
        return self._qdd(tau_ext, Jc, gamma, u, Jbb)[0]

    # -- what the sensors see -------------------------------------------------
    def object_pose(self, q, v, qdd=None):
        """The object's pose (x, y, z, roll, pitch, yaw), its rate (and acceleration), each shape (6,).

        Rates are Euler-angle rates (the coordinates' own); a camera tracking
        the object would report the same. A flexible object
        (``object.flexible.measured_pose``): ``composite`` -- the composite CM
        with the measured segment's orientation; ``segment`` -- that
        segment's pose.
        """
        idx = self._measured_rows
        if not self._composite:
            return (q[idx], v[idx]) if qdd is None else (q[idx], v[idx], qdd[idx])
        m = self._segment_mass / self._segment_mass.sum()
        out = []
        for z in ((q, v) if qdd is None else (q, v, qdd)):
            x = z[idx].copy()
            x[:3] = sum(mk * z[seg[:3]] for mk, seg in zip(m, self.layout.segments))
            out.append(x)
        return tuple(out)

    def _composite_cm(self, q):
        m = self._segment_mass
        return sum(mk * q[seg[:3]] for mk, seg in zip(m, self.layout.segments)) / m.sum()

    def _bushing_strain(self, fa, fb, jacobian=True):
        """The bushing's strain (d, phi) and its Jacobian (6, nv) at the current kinematics (frame Jacobians computed)."""
        model, data = self.model, self.data
        Ma, Mb = data.oMf[fa], data.oMf[fb]
        if not jacobian:
            return np.concatenate([Ma.rotation.T @ (Mb.translation - Ma.translation), pin.log3(Ma.rotation.T @ Mb.rotation)]), None
        Ja = pin.getFrameJacobian(model, data, fa, _LWA)
        Jb = pin.getFrameJacobian(model, data, fb, _LWA)
        Ra, Rb = Ma.rotation, Mb.rotation
        r = Mb.translation - Ma.translation
        R_ab = Ra.T @ Rb
        # d = R_a^T (p_b - p_a): its variation, with segment a's rotation carried through (exact gradient)
        Jd = Ra.T @ (Jb[:3] - Ja[:3] + skew(r) @ Ja[3:])
        # phi = log(R_a^T R_b): d phi = Jlog3(R_ab) R_b^T (d theta_b - d theta_a), world-frame increments
        Jphi = pin.Jlog3(R_ab) @ Rb.T @ (Jb[3:] - Ja[3:])
        return np.concatenate([Ra.T @ r, pin.log3(R_ab)]), np.vstack([Jd, Jphi])

    def _bushing_force(self, fa, fb, K, B, v):
        """The bushing's generalised force dV/dq + its damping's (to be subtracted), shape (nv,)."""
        strain, Js = self._bushing_strain(fa, fb)
        return Js.T @ (K * strain + B * (Js @ v))

    def constraint_residual(self, q):
        """The exact grasps' violation c(q), in J_c's rows, shape (m,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        if not self._grasps:
            return np.zeros(0)
        return np.concatenate([grasp_violation(oMf[g.ee_frame], oMf[g.grasp_frame], g.kind) for g in self._grasps])

    def constraint_error(self, q):
        """Norm of :meth:`constraint_residual` (m, rad)."""
        return float(np.linalg.norm(self.constraint_residual(q)))

    # -- energy and momentum (validation) -------------------------------------
    def kinetic_energy(self, q, v):
        """0.5 v^T H(q) v."""
        pin.crba(self.model, self.data, q)
        return 0.5 * v @ _symmetric(self.data.M) @ v

    def potential_energy(self, q):
        """The walls' elastic energy plus gravity's (zero in microgravity), J."""
        pin.framesForwardKinematics(self.model, self.data, q)
        energy = 0.0
        for w0, n, k_w, b_w, fids in self._wall_terms:
            for fid in fids:
                depth = (w0 - self.data.oMf[fid].translation) @ n
                if depth > 0:
                    energy += 0.5 * k_w * depth**2
        for fa, fb, K, B in self._bushing_terms:
            strain, _ = self._bushing_strain(fa, fb, jacobian=False)
            energy += 0.5 * float(strain @ (K * strain))
        if np.any(self.model.gravity.linear):
            energy += pin.computePotentialEnergy(self.model, self.data, q)
        return energy

    def momentum(self, q, v):
        """Total linear and angular momentum about the world origin, world frame, shape (6,)."""
        pin.forwardKinematics(self.model, self.data, q, v)
        h = np.zeros(6)
        for j in range(1, self.model.njoints):
            Y = self.model.inertias[j]
            if Y.mass == 0.0:
                continue
            h += self.data.oMi[j].act(Y * self.data.v[j]).vector
        return h


class SpatialRobotModel:
    """What a controller may know of a spatial robot: its dynamics and kinematics (base and arms, no object).

    Parameters
    ----------
    scenario : Scenario
        Possibly the controllers' believed copy (``link_scale``).

    Notes
    -----
    Call :meth:`update` once per sample, then read the properties. ``H``,
    ``C`` and Jacobians are over the robot's coordinates (``layout.robot``
    order: the base's (x, y, z, yaw, pitch, roll) if it moves, then each
    arm's joints). Jacobians are LOCAL_WORLD_ALIGNED: rows (v, omega) of a
    frame, world frame.
    """

    def __init__(self, scenario, *, source=None):
        self.model, self.layout, self.frames = build_spatial_model(scenario, include_object=False, link_scale=scenario.link_scale,
                                                                    source=source)
        self.data = self.model.createData()
        self.n = self.model.nv
        self.n_arms = len(self.layout.arms)
        self.base_moves = scenario.base.mode != "fixed"
        self.base_actuated = scenario.base.mode == "free_flying"

    def update(self, q, v):
        """Compute H, C, Jacobians and Jdot v at the robot state ``(q, v)``, each shape (n,)."""
        pin.computeAllTerms(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)

    @property
    def H(self):
        """Mass matrix H(q), shape (n, n) (Eq. 2)."""
        return _symmetric(self.data.M)

    @property
    def C(self):
        """Nonlinear velocity terms C(q, qdot), shape (n,) (Eq. 2)."""
        return self.data.nle.copy()

    def frame_terms(self, fid):
        """A frame's placement, Jacobian (6, n) and classical acceleration bias Jdot qdot (6,)."""
        return (self.data.oMf[fid], pin.getFrameJacobian(self.model, self.data, fid, _LWA),
                pin.getFrameClassicalAcceleration(self.model, self.data, fid, _LWA).vector.copy())

    def ee_terms(self):
        """Every end-effector's placement, Jacobian and bias: lists of ``pin.SE3``, (6, n) and (6,) arrays."""
        return [self.frame_terms(fid) for fid in self.frames["ee"]]

    def base_terms(self):
        """The base frame's placement, Jacobian and bias (moving bases)."""
        return self.frame_terms(self.frames["base"])


class SpatialObjectModel:
    """What a controller may know of a spatial object: mass, principal inertia and grasp points."""

    def __init__(self, scenario):
        obj = scenario.object
        self.mass = obj.mass
        self.inertia = np.diag(np.asarray(obj.inertia, float))  # body frame
        self.grasp_points = np.array(obj.grasp_points, float)

    def world_inertia(self, R):
        """I_w = R I_body R^T, shape (3, 3)."""
        return R @ self.inertia @ R.T
