"""The simulated system, in the plane or in 3-D: physics only, no control.

:class:`Plant` holds the scenario's Pinocchio model (:func:`~micbench.plant.model.build_model`)
and evaluates its dynamics under a command. The closed chains of the
grasps are constraints, in the rows of Pinocchio's 6-D vectors the
scenario's space uses (:class:`~micbench.scenario.space.Space`):

* ``pivot`` -- the end-effector point and the grasp point coincide (the
  linear rows: 2 in the plane, 3 in space, a spherical joint);
* ``rigid`` -- the frames coincide (a weld: all the space's rows; the weld
  holds the end-effector's orientation relative to the object at t = 0);

both exact, solved with the dynamics in one KKT system
(``pinocchio.forwardDynamics``) with Baumgarte stabilisation of the drift;

* ``rcc`` (planar) -- a spring-damper between end-effector and grasp point
  that passes force only (the paper's Remote Centre Compliance).

Walls are unilateral penalty contacts on chosen object points (a line in
the plane, a plane in 3-D). A flexible object is rigid segments joined by
bushings whose forces are the exact gradient of their potential.

:class:`PlantInterface` declares what the simulator, the linearisation and
the compiled engine may call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pinocchio as pin

from micbench.errors import ScenarioError
from micbench.plant.building import independent_rows
from micbench.plant.closing import close_grasps, grasp_angle, initial_coordinates
from micbench.plant.model import (
    _LWA,
    build_model,
    gyroscopic_moment,
    model_spec,
    symmetric_mass_matrix,
    wrap_angle,
)
from micbench.rotations import cross

__all__ = ["PortWrench", "Plant", "PlantEvaluation", "PlantInterface", "COORDINATE_MARGIN"]

#: a free body whose |cos(pitch)| falls below this (pitch beyond about 89.4 deg) stops the run
COORDINATE_MARGIN = 0.01


@dataclass
class PlantEvaluation:
    """Everything the plant computed at one state under one command.

    Attributes
    ----------
    qdd : ndarray, shape (nq,)
        Generalised accelerations.
    grasp_forces : list of ndarray
        ``F_e`` of each arm's grasp: what the end-effector applies to the
        object at the grasp point, world frame: the force (pivot and rcc,
        shape (2,) planar, (3,) spatial) or force and moment about the grasp
        point (rigid, shape (3,) planar, (6,) spatial).
    contact_force : ndarray, shape (pose size,)
        The walls' total wrench on the object about its CM (force, moment).
    contact_points : ndarray, shape (n_contacts, dim)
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


@dataclass(frozen=True)
class PortWrench:
    """An external wrench held at a port of the plant (:meth:`Plant.port_wrench`): an input of the analysis, unknown
    to every controller's model.

    Attributes
    ----------
    port : str
        ``"object"`` (the measured segment's centre of mass), ``"ee<i>"`` (arm i's end-effector frame) or ``"base"``.
    frame : int
        The Pinocchio frame it acts at.
    wrench : ndarray, shape (pose_size,)
        (f, n): force and moment about the frame's origin, world axes (the plane: f_x, f_y, n).
    on_object : bool
        It acts on the object, so the contact force the sensors read counts it (an environment touching the object).
    """

    port: str
    frame: int
    wrench: np.ndarray
    on_object: bool


class PlantInterface(Protocol):
    """What the simulator (:mod:`micbench.sim`), the linearisation (:mod:`micbench.analysis.stability`) and the
    compiled engine may use of a plant. :class:`Plant` is the one implementation."""

    model: object
    data: object
    layout: object
    frames: dict
    nq: int
    nu: int
    command_limit: np.ndarray
    grasps: tuple
    walls: tuple

    def initial_state(self): ...
    def check_initial_grasps(self, tol=1e-6, *, source=None): ...
    def clip(self, u): ...
    def prepare(self, q, v): ...
    def solve(self, prepared, u): ...
    def evaluate(self, q, v, u): ...
    def acceleration(self, q, v, u): ...
    def object_pose(self, q, v, qdd=None): ...
    def robot_coordinates(self, z): ...
    def constraint_residual(self, q): ...
    def constraint_error(self, q): ...
    def coordinate_names(self): ...
    def coordinate_singularity(self, q): ...
    def kinetic_energy(self, q, v): ...
    def potential_energy(self, q): ...
    def momentum(self, q, v): ...
    def ports(self): ...
    def port_wrench(self, port, wrench): ...
    def port_motion(self, q, v, port): ...
    def engine_spec(self): ...


def _contiguous(idx):
    """``idx`` as a slice when it is one contiguous run (cheaper to index with), else the index array."""
    idx = np.asarray(idx, int)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def _angle(R):
    return float(np.arctan2(R[1, 0], R[0, 0]))


_wrap = wrap_angle


class Plant:
    """The simulated system: physics only, no control.

    Parameters
    ----------
    scenario : Scenario
    source : str, optional
        The scenario file, for error messages.

    Notes
    -----
    The model and its parameters are immutable after construction; the
    Pinocchio ``data`` is scratch space reused by every evaluation.
    """

    def __init__(self, scenario, *, source=None):
        self.scenario = scenario
        self.geometry = space = scenario.geometry
        self.grasps = scenario.grasp_of_arm
        # first without the grasp rotations: the initial state fixes them (welds hold the initial relative orientation)
        self.model, self.layout, self.frames = build_model(scenario, source=source)
        self.data = self.model.createData()
        q0, v0 = self._initial_state(scenario, source)
        pin.framesForwardKinematics(self.model, self.data, q0)
        oMf = self.data.oMf
        rots = [None] * len(scenario.object.grasp_points)
        for i, g in enumerate(self.grasps):
            if g.type == "rigid":
                Rg = oMf[self.frames["grasp"][g.point - 1]].rotation
                rots[g.point - 1] = self.model.frames[self.frames["grasp"][g.point - 1]].placement.rotation @ Rg.T @ oMf[self.frames["ee"][i]].rotation
        if any(r is not None for r in rots):
            self.model, self.layout, self.frames = build_model(scenario, grasp_rotations=rots, source=source)
            self.data = self.model.createData()
        self.q0, self.v0 = q0, v0
        L = self.layout
        self.nq = self.model.nq
        self.nu = len(L.actuated)
        self.command_limit = self._limits(scenario)
        self._command_floor = -self.command_limit
        omega = scenario.simulation.baumgarte_frequency
        # critically damped Baumgarte: e'' + 2 w e' + w^2 e = 0
        self._bg_d, self._bg_p = 2.0 * omega, omega**2
        self._planar = space.name == "planar"
        self._dim = space.dim
        self._lin = np.asarray(space.linear_rows)
        self._ang = np.asarray(space.angular_rows)
        self._task = np.asarray(space.task_rows)
        # a weld's angular rows (the plane: 5; in space: 3, 4, 5), as a list and as a slice of the 6-D rows
        self._ang_list = list(space.angular_rows)
        self._ang_block = slice(space.angular_rows[0], space.angular_rows[-1] + 1)
        self._exact = [i for i, g in enumerate(self.grasps) if g.type in ("pivot", "rigid")]
        self._rcc = [i for i, g in enumerate(self.grasps) if g.type == "rcc"]
        self._rest = self._rest_offsets(scenario, q0)
        # per-grasp constants for the hot path: (kind, ee frame, grasp frame, rows, K, B, rest); kind "rcc" is the
        # end-effector-frame RCC, "rcc_inertial" the paper scenario's small-rotation form
        self._grasp_terms = []
        for i, g in enumerate(self.grasps):
            kind = "rcc_inertial" if g.type == "rcc" and g.compliance_frame == "inertial" else g.type
            K = np.asarray(g.stiffness, float) if g.type == "rcc" else None
            B = np.asarray(g.damping, float) if g.type == "rcc" else None
            rest = (self._centre.get(i) if kind == "rcc" else self._rest.get(i))
            if kind == "rcc_inertial":  # its law is evaluated in scalars: its constants as tuples of floats
                K, B, rest = (tuple(float(x) for x in a) for a in (K, B, rest))
            self._grasp_terms.append((kind, self.frames["ee"][i], self.frames["grasp"][g.point - 1], K, B, rest))
        self._n_lambda = sum(space.grasp_size(self.grasps[i].type) for i in self._exact)
        self._lambda_rows, row = [], 0
        for i in self._exact:
            k = space.grasp_size(self.grasps[i].type)
            self._lambda_rows.append((i, row, row + k))
            row += k
        # rows can be redundant when arms with fewer joints than a weld's rows hold a free object in 3-D (planar arms
        # constrain its out-of-plane motion twice): then J_c is reduced to its row space before the KKT solve
        self._row_basis = None
        self._reduce_rows = (not self._planar) and any(len(L.arms[i]) < space.grasp_size(self.grasps[i].type) for i in self._exact)
        self.walls = scenario.walls
        self._wall_terms = [(np.asarray(w.point, float), np.asarray(w.normal, float), w.stiffness, w.damping, self.frames["contact"][k])
                            for k, w in enumerate(self.walls)]
        self._n_contacts = sum(len(w.contact_points) for w in self.walls)
        flex = scenario.object.flexible
        self._segment_mass = np.array([scenario.object.mass] if flex is None else [sg.mass for sg in flex.segments])
        self._bushing_terms = []
        if flex is not None:
            for j, ((fa, fb), b) in enumerate(zip(self.frames["bushing"], flex.bushings)):
                K6, B6 = np.zeros(6), np.zeros(6)
                K6[self._task], B6[self._task] = b.stiffness, b.damping
                # (translational and rotational parts apart, and whether it damps at all: the hot path's constants)
                self._bushing_terms.append((fa, fb, (K6[:3], K6[3:], B6[:3], B6[3:], bool(B6.any())), K6))
        # in the plane: each bushing's two segment angles (coordinates), for the closed form
        self._bushing_angles = [(int(L.segments[j][-1]), int(L.segments[j + 1][-1])) for j in range(len(self._bushing_terms))]
        # what the sensors see of the object: one segment's pose, or the composite CM (and, in the plane, the angle of the
        # line through the first and last grasp points; in 3-D the measured segment's orientation)
        measured = 0 if flex is None else flex.measured_segment - 1
        self._measured_segment = measured
        self._composite = flex is not None and flex.measured_pose == "composite"
        gp = np.asarray(scenario.object.grasp_points, float)
        self._line_frames = (self.frames["grasp"][0], self.frames["grasp"][-1])
        self._line_angle0 = float(np.arctan2(gp[-1][1] - gp[0][1], gp[-1][0] - gp[0][0])) if len(gp) > 1 else 0.0
        # F_o of Eq. 7: a constant wrench on the object about its CM (a flexible object takes it on its first segment, about
        # that segment's CM), world frame; in the plane the object's coordinates are world-aligned and its generalised
        # force is F_o itself, in 3-D J^T F_o at each state
        self._load_frame = self.frames["segments"][0]
        self._F_o = np.asarray(scenario.external_wrench, float)
        self._tau_external = np.zeros(self.nq)
        if self._planar:
            self._tau_external[L.segments[0]] = self._F_o
        self._F_o6 = None
        if not self._planar and self._F_o.any():
            self._F_o6 = self._F_o
        self._rotor = np.asarray(scenario.object.rotor_momentum, float)
        self._has_rotor = bool(self._rotor.any())
        self._i_theta = int(L.segments[0][-1])
        # the command: on the actuated coordinates; a free-flying base's part is a wrench (f, n) at its CM, world frame,
        # which in 3-D acts through the base frame's Jacobian (in the plane its coordinates are world-aligned)
        self._actuated_index = _contiguous(L.actuated)
        self._robot_index = _contiguous(L.robot)
        self._base_wrench = scenario.base.mode == "free_flying" and not self._planar
        self._base_index = L.base
        self._joint_index = np.concatenate(L.arms).astype(int)
        self._n_base = len(L.base)
        # free bodies in Euler coordinates: the pitch of each, for the singularity check
        names = ["the object"] if flex is None else [f"object segment {k + 1}" for k in range(len(L.segments))]
        self._free_pitch = [] if self._planar else (
            [(n, int(idx[4])) for n, idx in zip(names, L.segments)] + ([("the base", int(L.base[4]))] if len(L.base) else []))

    # -- construction helpers ------------------------------------------------
    def _limits(self, scenario):
        lim = []
        if scenario.base.mode == "free_flying":
            b = scenario.base
            lim += [b.force_limit] * self.geometry.dim + [b.torque_limit] * self.geometry.rotation_size
        for idx in self.layout.arms:
            lim += list(self.model.effortLimit[idx])
        return np.array(lim, dtype=float)

    def _initial_state(self, scenario, source):
        """``(q0, v0)``: each arm at its ``q0``, or at the angles that close its grasp where ``q0`` is left out
        (:func:`~micbench.plant.closing.close_grasps`, kept as ``closure``), the object placed as the scenario says."""
        arm_q = [arm.q0 for arm in scenario.arms]
        self.closure = None
        if any(arm.q0 is None for arm in scenario.arms):
            self.closure = close_grasps(self.model, self.layout, self.frames, scenario)
            self.closure.check(scenario, source=source)  # ScenarioError: the grasp that cannot be reached, and by how much
            arm_q = self.closure.q0
        return initial_coordinates(self.model, self.data, self.layout, self.frames, scenario, arm_q)

    def _rest_offsets(self, scenario, q0):
        """Each RCC's rest offset d0 and compliance centre in the end-effector frame, at t = 0."""
        self._centre = {}
        pin.framesForwardKinematics(self.model, self.data, q0)
        rest = {}
        d = self.geometry.dim
        for i, g in enumerate(self.grasps):
            if g.type != "rcc":
                continue
            pe = self.data.oMf[self.frames["ee"][i]]
            pg = self.data.oMf[self.frames["grasp"][g.point - 1]]
            d0 = (pe.translation[:d] - pg.translation[:d]) if g.rest_offset == "initial" else np.asarray(g.rest_offset, float)
            rest[i] = d0
            # the compliance centre in the end-effector frame: p_c = p_E + R_E c_E = p_E - d0 at t = 0
            self._centre[i] = -pe.rotation[:d, :d].T @ d0
        return rest

    def initial_state(self):
        """``(q0, v0)`` from the scenario, each shape (nq,)."""
        return self.q0.copy(), self.v0.copy()

    @property
    def rcc_rest_offsets(self):
        """``{arm index: d0}`` for each RCC grasp, world frame, shape (2,)."""
        return {i: d.copy() for i, d in self._rest.items()}

    def check_initial_grasps(self, tol=1e-6, *, source=None):
        """Raise ScenarioError if a grasp is beyond its arm's reach, an exact grasp does not close at t = 0, or a free
        body starts at its Euler coordinates' singularity."""
        pin.framesForwardKinematics(self.model, self.data, self.q0)
        oMf, d = self.data.oMf, self.geometry.dim
        for i, g in enumerate(self.grasps):
            arm = self.scenario.arms[g.arm - 1]
            if arm.links is None:
                continue  # (the reach of a DH or URDF chain is not the sum of link lengths)
            shoulder = self.data.oMi[self.model.getJointId(f"arm{g.arm}_joint1")].translation[:d]
            point = oMf[self.frames["grasp"][g.point - 1]].translation[:d]
            reach = sum(link.length for link in arm.links)
            distance = float(np.linalg.norm(point - shoulder))
            if distance > reach * (1 + 1e-9):
                raise ScenarioError(f"grasp point {g.point} starts {distance:.4g} m from arm {g.arm}'s first joint, beyond its "
                                    f"reach of {reach:.4g} m (the sum of its link lengths); move the point or the arm's mount",
                                    source=source or self.scenario.name, field=f"grasps.{i}")
        for i in self._exact:
            g = self.grasps[i]
            gap = oMf[self.frames["ee"][i]].translation[:d] - oMf[self.frames["grasp"][g.point - 1]].translation[:d]
            angle = grasp_angle(self.model, self.data, self.frames, self.scenario, i, self.q0)
            if np.linalg.norm(gap) > tol or angle > tol:
                what = (f"puts grasp point {g.point} {np.linalg.norm(gap):.4g} m from arm {g.arm}'s end-effector" if np.linalg.norm(gap) > tol
                        else f"starts arm {g.arm}'s end-effector {angle:.4g} rad from grasp {g.point}'s orientation")
                raise ScenarioError(f"{what}; a {g.type} grasp must start closed: {self._closing_hint(i, source)}",
                                    source=source or self.scenario.name, field="object.initial.pose" if self._planar else "object.initial")
        reason = self.coordinate_singularity(self.q0)
        if reason:
            raise ScenarioError(f"starts with {reason}", source=source or self.scenario.name, field="object.initial")

    def _closing_hint(self, i, source):
        """What to do about arm ``i``'s grasp that does not close at its ``q0``: whether solving its angles closes it."""
        closure = close_grasps(self.model, self.layout, self.frames, self.scenario, solve=[i])
        if closure.residuals[i] <= closure.tolerance:
            return (f"leave out arms.{i}.q0 (or write q0: auto) and micbench solves angles that close it, or paste the ones "
                    f"micbench pose {source or 'SCENARIO'} prints")
        return (f"no angles of arm {i + 1} close it (the closest its end-effector comes is {closure.position[i]:.4g} m); move the "
                "point, the object or the arm's mount")

    def coordinate_names(self):
        """A label per coordinate of q, in order (e.g. ``object x``, ``object position z``, ``arm1 joint3``)."""
        parts = {"JointModelTranslation": ("x", "y", "z"), "JointModelSphericalZYX": ("yaw", "pitch", "roll")}
        names = []
        for j in range(1, self.model.njoints):
            name = self.model.names[j].replace("_", " ")
            sub = parts.get(self.model.joints[j].shortname())
            names += [f"{name} {c}" for c in sub] if sub else [name] * self.model.joints[j].nq
        return names

    def coordinate_singularity(self, q):
        """A message if a free body is at its Euler coordinates' singularity (pitch near +-90 deg), else ``""``."""
        for name, i in self._free_pitch:
            if abs(np.cos(q[i])) < COORDINATE_MARGIN:
                return (f"{name}'s pitch at {np.degrees(q[i]):.2f} deg, where the plant's ZYX Euler coordinates are singular "
                        f"(|cos(pitch)| < {COORDINATE_MARGIN:g})")
        return ""

    def robot_coordinates(self, z):
        """The robot's own part (base, then arms) of a coordinate vector ``z`` (q or v), a copy."""
        return z[self._robot_index].copy()

    # -- dynamics ------------------------------------------------------------
    def clip(self, u):
        """Apply the actuator limits to a command, shape (nu,)."""
        # np.clip's own definition, without its wrapper's overhead
        return np.minimum(np.maximum(u, self._command_floor), self.command_limit)

    def prepare(self, q, v, wrench=None):
        """Compute every torque-independent term at ``(q, v)``.

        Returns an opaque tuple for :meth:`solve` (its [1] is J_c); two
        solves at the same state (the held and the new command) share one call.
        ``wrench`` (a :class:`PortWrench`, or None) adds an external wrench at a port.
        """
        return self._terms(q, v, True, wrench)

    def _terms(self, q, v, full, wrench=None):
        # ``full`` False (the integrator's stages): only (tau_ext, Jc, gamma, base Jacobian) are needed; the sensors'
        # extras (grasp forces, the contact wrench and points, the constraint error) are skipped. Every number that is
        # computed is computed by the same operations in both cases.
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        oMf = data.oMf
        frame_jacobian, frame_acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
        tau_ext = self._tau_external.copy()
        if self._F_o6 is not None:  # F_o about the CM, world frame: generalised force J^T F_o
            tau_ext += frame_jacobian(model, data, self._load_frame, _LWA).T @ self._F_o6
        if wrench is not None:  # an analysis's port input: J^T (f, n) at the port's frame
            tau_ext += frame_jacobian(model, data, wrench.frame, _LWA)[self._task].T @ wrench.wrench
        if self._has_rotor:  # Eq. 7's F_omega of the rotor (the plane: its z row, zero for omega along z)
            i_theta = self._i_theta
            tau_ext[i_theta] -= gyroscopic_moment(q[i_theta], v[i_theta], self._rotor)[2]
        grasp_forces = [None] * len(self._grasp_terms)
        jc_rows, gamma = [], []  # the exact grasps' constraint rows and right-hand sides, in order
        err2 = 0.0
        bg_d, bg_p, d = self._bg_d, self._bg_p, self._dim
        for i, (kind, fe, fg, K, B, rest) in enumerate(self._grasp_terms):
            Je = frame_jacobian(model, data, fe, _LWA)
            Jg = frame_jacobian(model, data, fg, _LWA)
            if kind == "rcc":
                # RCC mounted on the wrist: its compliance centre p_c is fixed in the end-effector frame; f acts on the
                # object at p_g and -f on the end-effector's body at the same point, so the pair has no net moment
                # (angular momentum) and the spring's work balances its energy (isotropic stiffness)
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
            dv = dJ @ v
            if kind == "rcc_inertial":
                # f = K (p_E - p_g - d0) + B (v_E - v_g) with d0 fixed in the inertial frame (docs/paper-scenario.md); +f on
                # the object at p_g, -f on the end-effector at p_E (exact for energy; the pair's moment (p_g - p_E) x f is
                # not balanced, so angular momentum is not conserved on a floating base)
                # (elementwise, in scalars: the same IEEE operations as the arrays', cheaper for two rows)
                (k0, k1), (b0, b1), (r0, r1) = K, B, rest
                te, tg = oMf[fe].translation.tolist(), oMf[fg].translation.tolist()
                w0, w1 = dv[:2].tolist()
                f = np.array((k0 * (te[0] - tg[0] - r0) + b0 * w0, k1 * (te[1] - tg[1] - r1) + b1 * w1))
                tau_ext -= dJ[:2].T @ f
                grasp_forces[i] = f
                continue
            # the violation (position gap; a weld's angle too) and Baumgarte's right-hand side, row by row in scalars (a
            # handful of rows: cheaper than small arrays, and the same IEEE operations); the linear rows are 0 .. dim - 1
            te, tg = oMf[fe].translation.tolist(), oMf[fg].translation.tolist()
            acc = (frame_acc(model, data, fe, _LWA) - frame_acc(model, data, fg, _LWA)).vector.tolist()
            rates = dv.tolist()
            for k in range(d):
                ek = te[k] - tg[k]
                gamma.append(acc[k] + bg_d * rates[k] + bg_p * ek)
                if full:
                    err2 += ek * ek
            jc_rows.append(dJ[:d])
            if kind == "rigid":  # the angular violation: log3(R_g^T R_e) in the world frame (the plane: the wrapped angle)
                Rg = oMf[fg].rotation
                if self._planar:
                    angular = (_wrap(_angle(oMf[fe].rotation) - _angle(Rg)),)
                else:
                    angular = (Rg @ pin.log3(Rg.T @ oMf[fe].rotation)).tolist()
                for r, ek in zip(self._ang_list, angular):
                    gamma.append(acc[r] + bg_d * rates[r] + bg_p * ek)
                    if full:
                        err2 += ek * ek
                jc_rows.append(dJ[self._ang_block])
        if not jc_rows:
            Jc = np.empty((0, self.nq))
        elif len(jc_rows) == 1:
            # the integrator's stages hand Jc straight to the KKT solve (it reads the values only); what prepare returns
            # is an array of its own
            Jc = jc_rows[0].copy() if full else jc_rows[0]
        else:
            Jc = np.concatenate(jc_rows)
        gamma = np.array(gamma, float)
        if full:
            contact = np.zeros(self.geometry.pose_size)
            cps = np.empty((self._n_contacts, d))
            fns = np.zeros(self._n_contacts)
            x_G = None
        c = 0
        for w0, n, k_w, b_w, fids in self._wall_terms:
            for fid in fids:
                p = oMf[fid].translation[:d]
                if full:
                    cps[c] = p
                depth = (w0 - p) @ n
                if depth > 0.0:
                    J = frame_jacobian(model, data, fid, _LWA)[:d]
                    fn = max(k_w * depth - b_w * ((J @ v) @ n), 0.0)  # unilateral: never pulls
                    if fn > 0.0:
                        f = fn * n
                        tau_ext += J.T @ f
                        if full:
                            if x_G is None:
                                x_G = self._composite_cm(q)
                            r = p - x_G
                            contact[:d] += f
                            contact[d:] += (r[0] * f[1] - r[1] * f[0]) if self._planar else cross(r, f)
                            fns[c] = fn
                c += 1
        if full and wrench is not None and wrench.on_object:
            # the contact force is the environment's wrench on the object about its CM: the port's counts (at the
            # measured segment's CM: the same point for a rigid object)
            if x_G is None:
                x_G = self._composite_cm(q)
            r = oMf[wrench.frame].translation[:d] - x_G
            f = wrench.wrench[:d]
            contact[:d] += f
            contact[d:] += wrench.wrench[d:] + ((r[0] * f[1] - r[1] * f[0]) if self._planar else cross(r, f))
        if self._planar:
            for (fa, fb, K, _), (ia, ib) in zip(self._bushing_terms, self._bushing_angles):
                tau_ext -= self._bushing_force_planar(fa, fb, K, v, q, ia, ib)
        else:
            for fa, fb, K, _ in self._bushing_terms:
                tau_ext -= self._bushing_force(fa, fb, K, v)
        # a free-flying base's command in 3-D is a wrench (f, n) at its CM: generalised forces J_b^T (f, n)
        Jbb = frame_jacobian(model, data, self.frames["base"], _LWA)[:, self._base_index] if self._base_wrench else None
        if not full:
            return tau_ext, Jc, gamma, Jbb
        return tau_ext, Jc, gamma, grasp_forces, contact, cps, fns, float(np.sqrt(err2)), Jbb

    def _bushing_strain(self, fa, fb):
        """The bushing's strain (d, phi) at the current kinematics: d = R_a^T (p_b - p_a), phi = log3(R_a^T R_b)."""
        Ma, Mb = self.data.oMf[fa], self.data.oMf[fb]
        Ra = Ma.rotation
        return np.concatenate([Ra.T @ (Mb.translation - Ma.translation), pin.log3(Ra.T @ Mb.rotation)])

    def _bushing_force_planar(self, fa, fb, K, v, q, ia, ib):
        """:meth:`_bushing_force` in the plane, in closed form: the relative rotation is the angle theta_b - theta_a.

        The same potential and damper (``tests/test_plant.py`` holds the two
        forms together): the axial and lateral springs on d = R_a^T (p_b - p_a),
        the bending spring on the angle, and the anisotropy's moment
        d_x d_y (K_y - K_x) on segment a (its rotation turns d's axes).
        """
        model, data = self.model, self.data
        Kt, Kr, Bt, Br, damped = K
        Ja = pin.getFrameJacobian(model, data, fa, _LWA)[:2]
        Jb = pin.getFrameJacobian(model, data, fb, _LWA)[:2]
        Ra = data.oMf[fa].rotation[:2, :2]  # segment a's frame (frames are aligned with their segment)
        d = Ra.T @ (data.oMf[fb].translation[:2] - data.oMf[fa].translation[:2])
        local = Kt[:2] * d
        if damped:
            local = local + Bt[:2] * (Ra.T @ ((Jb - Ja) @ v))
        force = (Jb - Ja).T @ (Ra @ local)  # pulls b back toward a
        bend = Kr[2] * (q[ib] - q[ia]) + Br[2] * (v[ib] - v[ia])
        force[ib] += bend
        force[ia] -= bend + d[0] * d[1] * (Kt[1] - Kt[0])
        return force

    def _bushing_force(self, fa, fb, K, v):
        """The bushing's generalised force: the gradient of its potential 0.5 strain^T K strain plus its damping's (to
        be subtracted), shape (nv,). Requires the frame Jacobians at the current state.

        The gradient in wrench form: with f = R_a (K_t d) and m = R_b Jlog3(R_ab)^T (K_r phi) (world frame), it is
        (J_b - J_a)^T (f, m) + J_a,ang^T (f x r), r = p_b - p_a (segment a's rotation carries d's frame). In the plane
        it is the axial, lateral and bending springs' forces, the anisotropy's moment d_x d_y (K_y - K_x) included.
        Damping acts on the attachment points' relative velocity and the relative angular velocity, in segment a's
        axes, as (J_b - J_a)^T of its wrench.
        """
        model, data = self.model, self.data
        Ma, Mb = data.oMf[fa], data.oMf[fb]
        Ra, Rb = Ma.rotation, Mb.rotation
        RaT = Ra.T
        d = RaT @ (Mb.translation - Ma.translation)
        R_ab = RaT @ Rb
        Ja = pin.getFrameJacobian(model, data, fa, _LWA)
        dJ = pin.getFrameJacobian(model, data, fb, _LWA) - Ja
        Kt, Kr, Bt, Br, damped = K
        kd = Kt * d
        phi = pin.log3(R_ab)
        m = Rb @ (pin.Jlog3(R_ab).T @ (Kr * phi))
        if damped:
            rel = dJ @ v
            f = Ra @ (kd + Bt * (RaT @ rel[:3]))
            m = m + Ra @ (Br * (RaT @ rel[3:]))
        else:
            f = Ra @ kd
        # (f x r of the spring's force, in segment a's axes: (K_t d) x d, rotated to the world)
        return dJ.T @ np.concatenate([f, m]) + Ja[3:].T @ (Ra @ cross(kd, d))

    def _qdd(self, tau, Jc, gamma, u, Jbb):
        """qdd under command ``u`` (``tau``: this evaluation's own external forces, added to in place)."""
        if Jbb is None:
            tau[self._actuated_index] += u
        else:
            tau[self._base_index] += Jbb.T @ u[:self._n_base]
            tau[self._joint_index] += u[self._n_base:]
        if not self._n_lambda:
            # no exact grasp: plain H qdd = tau - C
            return np.linalg.solve(symmetric_mass_matrix(self.data.M), tau - self.data.nle)
        if self._reduce_rows:
            Jc, gamma, self._row_basis = independent_rows(Jc, gamma)
        return pin.forwardDynamics(self.model, self.data, tau, Jc, gamma).copy()

    def solve(self, prepared, u):
        """Accelerations and forces at the prepared state under command ``u``.

        Returns
        -------
        PlantEvaluation
        """
        tau_ext, Jc, gamma, grasp_forces, contact, cps, fns, err, Jbb = prepared
        self._row_basis = None
        qdd = self._qdd(tau_ext.copy(), Jc, gamma, u, Jbb)
        forces = list(grasp_forces)
        if self._n_lambda:
            lam = self.data.lambda_c
            if self._row_basis is not None:  # (the multipliers of the reduced rows, back on the grasps' own)
                lam = self._row_basis @ lam
            # M qdd = tau - b + J_c^T lambda with J_c = J_ee - J_grasp: the end-effector receives lambda, the object -lambda
            for i, a, b in self._lambda_rows:
                forces[i] = -lam[a:b]  # (a new array)
        return PlantEvaluation(qdd, forces, contact, cps, fns, err)

    def evaluate(self, q, v, u, wrench=None):
        """One-shot :meth:`prepare` + :meth:`solve` at ``(q, v)`` under ``u``."""
        return self.solve(self.prepare(q, v, wrench), u)

    # -- ports: where an analysis pushes on the plant and what it reads there ---------------------
    def ports(self):
        """The ports an external wrench can act at: ``"object"``, ``"ee1"`` .. ``"ee<n>"``, and ``"base"`` when the base
        moves (free-flying or free-floating)."""
        names = ["object"] + [f"ee{i + 1}" for i in range(len(self.frames["ee"]))]
        return tuple(names + (["base"] if len(self.layout.base) else []))

    def _port_frame(self, port):
        if port == "object":
            return self.frames["segments"][self._measured_segment]
        if port == "base" and len(self.layout.base):
            return self.frames["base"]
        if port.startswith("ee") and port[2:].isdigit() and 1 <= int(port[2:]) <= len(self.frames["ee"]):
            return self.frames["ee"][int(port[2:]) - 1]
        raise ScenarioError(f"no port {port!r}: this plant has {', '.join(self.ports())}", field="--port")

    def port_wrench(self, port, wrench):
        """A :class:`PortWrench` of ``wrench`` (shape (pose_size,): (f, n), world axes) at ``port`` (see :meth:`ports`)."""
        w = np.asarray(wrench, float).reshape(self.geometry.pose_size)
        return PortWrench(port, self._port_frame(port), w, port == "object")

    def port_motion(self, q, v, port):
        """The port frame's placement and twist at ``(q, v)``: ``(position (dim,), rotation (3, 3), twist (pose_size,))``,
        the twist (v, omega) world axes (the plane: v_x, v_y, omega_z), conjugate to :meth:`port_wrench`'s wrench."""
        fid = self._port_frame(port)
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v)
        M = pin.updateFramePlacement(model, data, fid)
        twist = pin.getFrameVelocity(model, data, fid, _LWA).vector[self._task]
        return M.translation[:self._dim].copy(), M.rotation.copy(), twist

    def acceleration(self, q, v, u, wrench=None):
        """``qdd`` at ``(q, v)`` under command ``u``, shape (nq,) (the integrator's path); ``wrench`` as :meth:`prepare`."""
        tau_ext, Jc, gamma, Jbb = self._terms(q, v, False, wrench)
        return self._qdd(tau_ext, Jc, gamma, u, Jbb)

    # -- the object as the controllers' sensors see it -------------------------
    def _composite_cm(self, q):
        m = self._segment_mass
        d = self._dim
        if len(m) == 1:
            return q[self.layout.segments[0][:d]]
        return sum(mk * q[seg[:d]] for mk, seg in zip(m, self.layout.segments)) / m.sum()

    def object_pose(self, q, v, qdd=None):
        """The object's measured pose, its rate (and acceleration, if ``qdd``), each shape (pose size,).

        Rigid: its pose, (x, y, theta) or (x, y, z, roll, pitch, yaw), and its
        rate (Euler-angle rates in 3-D, as a camera tracking the object would
        report). Flexible (``object.flexible.measured_pose``): ``segment`` --
        one segment's pose; ``composite`` -- the composite CM, with the angle
        of the line from the first to the last grasp point (minus its angle at
        rest) in the plane, as a marker-tracking camera would see it, and the
        measured segment's orientation in 3-D. Requires :meth:`prepare` at
        ``(q, v)`` for the planar composite angle (frame kinematics).
        """
        L = self.layout
        seg = L.segments[self._measured_segment]
        if self._planar:
            if not self._composite:
                return (q[seg], v[seg]) if qdd is None else (q[seg], v[seg], qdd[seg])
            return self._planar_composite(q, v, qdd)
        rows = seg[[0, 1, 2, 5, 4, 3]]  # (x, y, z, yaw, pitch, roll) -> (x, y, z, roll, pitch, yaw)
        if not self._composite:
            return (q[rows], v[rows]) if qdd is None else (q[rows], v[rows], qdd[rows])
        m = self._segment_mass / self._segment_mass.sum()
        out = []
        for z in ((q, v) if qdd is None else (q, v, qdd)):
            x = z[rows].copy()
            x[:3] = sum(mk * z[s[:3]] for mk, s in zip(m, L.segments))
            out.append(x)
        return tuple(out)

    def _planar_composite(self, q, v, qdd):
        """The planar composite measurement: CM of the segments and the grasp line's angle, its rate and acceleration."""
        m = self._segment_mass / self._segment_mass.sum()
        seg = self.layout.segments
        c = sum(mk * q[i[:2]] for mk, i in zip(m, seg))
        cd = sum(mk * v[i[:2]] for mk, i in zip(m, seg))
        model, data = self.model, self.data
        fa, fb = self._line_frames
        oMf = data.oMf
        d = oMf[fb].translation[:2] - oMf[fa].translation[:2]
        J = (pin.getFrameJacobian(model, data, fb, _LWA) - pin.getFrameJacobian(model, data, fa, _LWA))[:2]
        dd = J @ v
        n2 = d @ d
        crs = d[0] * dd[1] - d[1] * dd[0]
        # a continuous angle: the first segment's, plus the line's small offset from it
        theta0 = q[seg[0][2]]
        theta = theta0 + wrap_angle(np.arctan2(d[1], d[0]) - self._line_angle0 - theta0)
        x, xd = np.array([c[0], c[1], theta]), np.array([cd[0], cd[1], crs / n2])
        if qdd is None:
            return x, xd
        bias = (pin.getFrameClassicalAcceleration(model, data, fb, _LWA).linear[:2]
                - pin.getFrameClassicalAcceleration(model, data, fa, _LWA).linear[:2])
        ddd = J @ qdd + bias
        cdd = sum(mk * qdd[i[:2]] for mk, i in zip(m, seg))
        thdd = (d[0] * ddd[1] - d[1] * ddd[0]) / n2 - 2.0 * (d @ dd) * crs / n2**2
        return x, xd, np.array([cdd[0], cdd[1], thdd])

    # -- the exact grasps' violation (the linearisation's manifold, validation) -----
    def constraint_residual(self, q):
        """The exact grasps' violation c(q), in the rows of the constraint Jacobian J_c, shape (m,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf, d = self.data.oMf, self._dim
        out = []
        for kind, fe, fg, K, B, rest in self._grasp_terms:
            if kind in ("rcc", "rcc_inertial"):
                continue
            out.extend(oMf[fe].translation[:d] - oMf[fg].translation[:d])
            if kind == "rigid":
                Rg = oMf[fg].rotation
                if self._planar:
                    out.append(wrap_angle(_angle(oMf[fe].rotation) - _angle(Rg)))
                else:
                    out.extend(Rg @ pin.log3(Rg.T @ oMf[fe].rotation))
        return np.array(out)

    def constraint_error(self, q):
        """Norm of the exact grasps' position violation at ``q`` (m)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf, d = self.data.oMf, self._dim
        err = 0.0
        for i in self._exact:
            g = self.grasps[i]
            gap = oMf[self.frames["ee"][i]].translation[:d] - oMf[self.frames["grasp"][g.point - 1]].translation[:d]
            err += gap @ gap
        return float(np.sqrt(err))

    # -- energy and momentum (validation) -------------------------------------
    def kinetic_energy(self, q, v):
        """0.5 v^T H(q) v, from Pinocchio's mass matrix."""
        pin.crba(self.model, self.data, q)
        return 0.5 * v @ symmetric_mass_matrix(self.data.M) @ v

    def potential_energy(self, q):
        """Elastic energy of the RCC springs, walls and bushings, plus gravity's (zero in microgravity), J."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf, d = self.data.oMf, self._dim
        energy = 0.0
        for i in self._rcc:
            g = self.grasps[i]
            pe = oMf[self.frames["ee"][i]]
            pg = oMf[self.frames["grasp"][g.point - 1]].translation[:2]
            if g.compliance_frame == "end_effector":
                gap = pe.translation[:2] + pe.rotation[:2, :2] @ self._centre[i] - pg
            else:
                gap = pe.translation[:2] - pg - self._rest[i]
            energy += 0.5 * np.sum(np.asarray(g.stiffness) * gap**2)
        for w0, n, k_w, b_w, fids in self._wall_terms:
            for fid in fids:
                depth = (w0 - oMf[fid].translation[:d]) @ n
                if depth > 0:
                    energy += 0.5 * k_w * depth**2
        for fa, fb, _, K in self._bushing_terms:
            strain = self._bushing_strain(fa, fb)
            energy += 0.5 * float(strain @ (K * strain))
        if np.any(self.model.gravity.linear):
            energy += pin.computePotentialEnergy(self.model, self.data, q)
        return energy

    def momentum(self, q, v):
        """Total linear and angular momentum about the world origin: (p_x, p_y, L_z) in the plane, (p, L) in 3-D."""
        pin.forwardKinematics(self.model, self.data, q, v)
        h = np.zeros(6)
        for j in range(1, self.model.njoints):
            Y = self.model.inertias[j]
            if Y.mass == 0.0:
                continue
            h += self.data.oMi[j].act(Y * self.data.v[j]).vector  # body momentum, world frame, about the origin
        # an internal rotor's spin about z (its in-plane part is not a planar quantity)
        h[5] += self._rotor[2]
        return h.take(self._task)

    # -- the compiled engine's view ---------------------------------------------
    def engine_spec(self):
        """Every constant of this plant as plain data, for the compiled engine (:mod:`micbench.engine.compiled`).

        The engine rebuilds the Pinocchio model from ``model`` and evaluates
        the same grasp, wall and bushing terms as :meth:`prepare` from these
        constants, in the plane with its closed forms and in 3-D with the
        general ones; nothing else of the plant is read.
        """
        # (a rotor, object.rotor_momentum, adds nothing here: in the plane its gyroscopic moment has no z row, see
        # gyroscopic_moment, and neither the plant nor F_omega of the controllers carries more)
        def vec(a):  # a grasp term's 2-vector (zeros where the kind has none)
            return np.zeros(2) if a is None or np.ndim(a) == 0 else np.asarray(a, float)

        grasps = [{"kind": kind, "ee_frame": int(fe), "grasp_frame": int(fg), "K": vec(K), "B": vec(B), "rest": vec(rest),
                   "rest_angle": 0.0}  # (a weld's relative orientation at t = 0 is in its grasp frame's placement)
                  for kind, fe, fg, K, B, rest in self._grasp_terms]
        walls = [{"point": p, "normal": n, "stiffness": float(k), "damping": float(b), "frames": [int(f) for f in fids]}
                 for p, n, k, b, fids in self._wall_terms]
        L = self.layout
        bushings = [{"fa": int(fa), "fb": int(fb), "ia": [int(i) for i in L.segments[j]], "ib": [int(i) for i in L.segments[j + 1]],
                     "K": K6.take(self._task), "B": np.concatenate([Bt, Br]).take(self._task), "damped": bool(damped)}
                    for j, (fa, fb, (Kt, Kr, Bt, Br, damped), K6) in enumerate(self._bushing_terms)]
        # 3-D: F_o on the first segment, a free-flying base's wrench, rows to reduce, the free bodies' pitch coordinates
        spatial = {"F_o6": np.zeros(6) if self._F_o6 is None else np.asarray(self._F_o6, float), "has_F_o6": self._F_o6 is not None,
                   "load_frame": int(self._load_frame), "base_wrench": bool(self._base_wrench),
                   "base_frame": int(self.frames["base"]) if len(L.base) else -1, "base_index": [int(i) for i in L.base],
                   "joint_index": [int(i) for i in self._joint_index], "reduce_rows": bool(self._reduce_rows),
                   "free_pitch": [(name, int(i)) for name, i in self._free_pitch], "coordinate_margin": float(COORDINATE_MARGIN)}
        return {"space": self.geometry.name, **spatial,
                "model": model_spec(self.model), "actuated": [int(i) for i in L.actuated], "robot": [int(i) for i in L.robot],
                "segments": [[int(i) for i in seg] for seg in L.segments], "segment_mass": [float(m) for m in self._segment_mass],
                "bushings": bushings,
                # object_pose: one segment's pose ("segment"), or the composite CM and the grasp line's angle
                "measure_segment": -1 if len(L.segments) == 1 or self._composite else self._measured_segment,
                "measured_segment": int(self._measured_segment), "composite": bool(self._composite),
                "line_fa": int(self._line_frames[0]), "line_fb": int(self._line_frames[1]), "line_angle0": float(self._line_angle0),
                "object": [int(i) for i in L.segments[0]], "baumgarte_d": float(self._bg_d), "baumgarte_p": float(self._bg_p),
                "tau_external": self._tau_external.astype(float), "command_limit": self.command_limit.astype(float),
                "grasps": grasps, "walls": walls, "ee_frames": [int(f) for f in self.frames["ee"]]}

