"""Spatial scenarios (``space: spatial``): the paper's general formulation in 3-D.

The same strict loader as the planar scenarios (:mod:`micbench.scenario`),
with 3-D fields. Conventions:

* positions ``(x, y, z)``; poses ``(x, y, z, roll, pitch, yaw)`` with the
  rotation R = Rz(yaw) Ry(pitch) Rx(roll) (URDF's ``rpy``);
* velocities ``(vx, vy, vz, wx, wy, wz)``: the linear velocity and the
  angular velocity, both in the world frame;
* wrenches ``(f_x, f_y, f_z, n_x, n_y, n_z)``, world frame, moments about
  the body's centre of mass;
* the controllers' object pose is x = (x_G, delta) with delta the same
  Euler angles (roll, pitch, yaw) and omega = S(delta) delta_dot (Eq. 10),
  or, with ``impedance.orientation: rotation_vector``, an orientation error
  log(R_des R^T) that has no singularity (see :mod:`micbench.controllers.spatial`).

Arms are revolute chains given by Denavit-Hartenberg parameters (``dh``) or
by a URDF file (``urdf`` + ``ee_link``), mounted on the base at a pose.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

from micbench.scenario.fields import (
    MAX_ARMS,
    MAX_LINKS,
    MAX_POINTS,
    MAX_WALLS,
    _f,
    _Invalid,
    _invalid,
    _plain,
    check_grasp_assignment,
    check_histories,
    check_segments,
    check_trajectory_family,
    choice,
    integer,
    list_of,
    mapping,
    nested,
    nonnegative,
    nonnegative_integer,
    optional,
    path_component,
    positive,
    real,
    text,
    vector,
)
from micbench.scenario.schema import EstimatorSpec, ModelErrorSpec, SimulationSpec

__all__ = ["SpatialScenario", "SpatialBaseSpec", "SpatialArmSpec", "DHLinkSpec", "SpatialObjectSpec", "SpatialObjectInitialSpec",
           "SpatialSegmentSpec", "SpatialBushingSpec", "SpatialFlexibleSpec",
           "SpatialGraspSpec", "SpatialWallSpec", "SpatialTrajectorySpec", "SpatialImpedanceSpec", "SpatialSensorSpec",
           "ORIENTATIONS"]

#: orientation representations of the controllers' errors
ORIENTATIONS = ("euler", "rotation_vector")


def _principal_inertia(value):
    """Three principal moments of a rigid body: positive, and each at most the sum of the other two."""
    moments = vector(3, positive)(value)
    a, b, c = moments
    if a > b + c + 1e-12 * (a + b + c) or b > a + c + 1e-12 * (a + b + c) or c > a + b + 1e-12 * (a + b + c):
        raise _Invalid(f"principal moments must satisfy the triangle inequality (each at most the sum of the other two) "
                       f"to be a physical body, got {list(moments)}")
    return moments


@dataclass(frozen=True)
class DHLinkSpec:
    """One revolute joint and its link, Denavit-Hartenberg (standard, distal).

    Joint i turns about its own z axis; the next joint's frame is reached by
    Rz(theta0) Tz(d) Tx(a) Rx(alpha) from joint i's frame after its rotation.
    """

    a: float = _f(real, doc="link length a_i", unit="m")
    alpha: float = _f(real, doc="link twist alpha_i", unit="rad")
    d: float = _f(real, doc="link offset d_i", unit="m")
    mass: float = _f(positive, doc="link mass", unit="kg")
    com: tuple = _f(vector(3), doc="centre of mass in joint i's frame", unit="m")
    inertia: tuple = _f(_principal_inertia, doc="principal moments about the centre of mass, along joint i's axes", unit="kg m^2")
    torque_limit: float = _f(positive, doc="joint torque limit (commands are clipped)", unit="N m")
    theta0: float = _f(real, default=0.0, doc="joint angle offset theta_i at q_i = 0", unit="rad")


@dataclass(frozen=True)
class SpatialArmSpec:
    """An arm: a revolute chain from DH parameters or a URDF file, mounted on the base."""

    q0: tuple = _f(vector(None, max_length=MAX_LINKS), doc="initial joint angles", unit="rad")
    mount: tuple = _f(vector(6), default=(0.0,) * 6, doc="joint 1 frame on the base frame (x, y, z, roll, pitch, yaw)", unit="m, rad")
    dh: tuple | None = _f(optional(list_of(DHLinkSpec, 1, MAX_LINKS)), default=None, doc="links from the base outward (or give urdf)")
    urdf: str | None = _f(optional(text), default=None, doc="URDF file of the arm, relative to the scenario file (or give dh)")
    ee_link: str | None = _f(optional(text), default=None, doc="urdf: the link whose frame is the end-effector")
    qd0: tuple | None = _f(optional(vector(None, max_length=MAX_LINKS)), default=None, doc="initial joint rates (default zero)", unit="rad/s")
    name: str | None = _f(optional(text), default=None, doc="label used in tables")

    def __post_init__(self):
        if (self.dh is None) == (self.urdf is None):
            raise _invalid("dh", "give exactly one of dh (a list of links) or urdf (a file)")
        if self.urdf is not None and self.ee_link is None:
            raise _invalid("ee_link", "is required with urdf: the URDF link whose frame is the end-effector")
        if self.dh is not None and self.ee_link is not None:
            raise _invalid("ee_link", "applies to urdf arms only (a dh arm's end-effector is after its last link)")
        if self.dh is not None and len(self.q0) != len(self.dh):
            raise _invalid("q0", f"must have one angle per link ({len(self.dh)}), got {len(self.q0)}")
        if self.qd0 is None:
            object.__setattr__(self, "qd0", (0.0,) * len(self.q0))
        elif len(self.qd0) != len(self.q0):
            raise _invalid("qd0", f"must have one rate per joint ({len(self.q0)}), got {len(self.qd0)}")


@dataclass(frozen=True)
class SpatialBaseSpec:
    """The spacecraft base, a rigid body with six degrees of freedom."""

    mode: str = _f(choice("fixed", "free_flying", "free_floating"),
                   doc="fixed, free_flying (actuated base wrench) or free_floating (no base actuation)")
    mass: float = _f(positive, doc="base mass", unit="kg")
    inertia: tuple = _f(_principal_inertia, doc="principal moments about the base CM, along the base axes", unit="kg m^2")
    pose: tuple = _f(vector(6), default=(0.0,) * 6, doc="initial pose of the base CM (x, y, z, roll, pitch, yaw)", unit="m, rad")
    velocity: tuple = _f(vector(6), default=(0.0,) * 6, doc="initial base velocity (linear, angular; world frame)", unit="m/s, rad/s")
    force_limit: float = _f(positive, default=200.0, doc="free_flying: thruster force limit per axis", unit="N")
    torque_limit: float = _f(positive, default=100.0, doc="free_flying: base torque limit per axis", unit="N m")
    desired_pose: tuple | None = _f(optional(vector(6)), default=None,
                                    doc="free_flying: the pose the controllers hold (default: the initial pose)", unit="m, rad")


@dataclass(frozen=True)
class SpatialObjectInitialSpec:
    """Where the object starts: attached at a grasp, or at an explicit pose."""

    at_grasp: int | None = _f(optional(integer), default=None, doc="place the object so this grasp (1-based) closes exactly")
    pose: tuple | None = _f(optional(vector(6)), default=None, doc="explicit pose (x, y, z, roll, pitch, yaw)", unit="m, rad")
    orientation: tuple | None = _f(optional(vector(3)), default=None,
                                   doc="at_grasp: the object's (roll, pitch, yaw); default: the grasping end-effector's, for a "
                                       "rigid grasp (it must be), else zero", unit="rad")
    velocity: tuple = _f(vector(6), default=(0.0,) * 6, doc="initial object velocity (linear, angular; world frame)", unit="m/s, rad/s")

    def __post_init__(self):
        if (self.at_grasp is None) == (self.pose is None):
            raise _invalid("at_grasp", "give exactly one of object.initial.at_grasp or object.initial.pose")
        if self.pose is not None and self.orientation is not None:
            raise _invalid("orientation", "applies with at_grasp only (a pose carries its orientation)")


@dataclass(frozen=True)
class SpatialSegmentSpec:
    """One rigid segment of a flexible object (its axes along the object's at rest)."""

    mass: float = _f(positive, doc="segment mass", unit="kg")
    inertia: tuple = _f(_principal_inertia, doc="principal moments about the segment's CM, along the object axes", unit="kg m^2")
    com: tuple = _f(vector(3), doc="the segment's CM in the object frame, at rest", unit="m")


@dataclass(frozen=True)
class SpatialBushingSpec:
    """A 6-D bushing joining segment i to segment i + 1 (in list order).

    Translational spring on the separation d of the two attachment points
    (coincident at rest), in segment i's frame; rotational spring on the
    rotation vector of the relative rotation log(R_i^T R_(i+1)), in the same
    axes. The potential 0.5 d^T K_t d + 0.5 phi^T K_r phi is exact (its
    generalised forces are its gradient), so the bushing conserves energy
    without damping.
    """

    point: tuple = _f(vector(3), doc="the joint in the object frame, at rest", unit="m")
    stiffness: tuple = _f(vector(6, nonnegative), doc="along and about segment i's x, y, z axes", unit="N/m (x3), N m/rad (x3)")
    damping: tuple = _f(vector(6, nonnegative), default=(0.0,) * 6, doc="the same rows", unit="N s/m (x3), N m s/rad (x3)")


@dataclass(frozen=True)
class SpatialFlexibleSpec:
    """A flexible object: rigid segments joined by bushings; the controllers keep the rigid model."""

    segments: tuple = _f(list_of(SpatialSegmentSpec, 2, MAX_POINTS), doc="the segments, in order")
    bushings: tuple = _f(list_of(SpatialBushingSpec, 1, MAX_POINTS), doc="one per consecutive pair of segments")
    grasp_segments: tuple = _f(vector(None, integer, "segment numbers", MAX_POINTS), doc="the segment (1-based) each grasp point is on")
    measured_pose: str = _f(choice("composite", "segment"), default="composite",
                            doc="what the controllers' sensors see: composite (the composite CM, with the orientation of "
                                "measured_segment) or segment (that segment's pose)")
    measured_segment: int = _f(integer, default=1, doc="the segment whose orientation (segment: pose) is measured (1-based)")

    def __post_init__(self):
        check_segments(self)


@dataclass(frozen=True)
class SpatialObjectSpec:
    """The held object: a rigid body with grasp points in its own frame (origin at its CM), or flexible."""

    mass: float = _f(positive, doc="object mass m", unit="kg")
    inertia: tuple = _f(_principal_inertia, doc="principal moments about the CM, along the object axes", unit="kg m^2")
    grasp_points: tuple = _f(vector(None, vector(3), "points [x, y, z]", MAX_POINTS), doc="grasp points r_e^0 in the object frame", unit="m")
    initial: SpatialObjectInitialSpec = _f(nested(SpatialObjectInitialSpec), doc="initial placement")
    flexible: SpatialFlexibleSpec | None = _f(optional(nested(SpatialFlexibleSpec)), default=None,
                                              doc="segments and bushings (default: one rigid body)")

    def __post_init__(self):
        if not self.grasp_points:
            raise _invalid("grasp_points", "must list at least one point [x, y, z]")
        flex = self.flexible
        if flex is None:
            return
        if len(flex.grasp_segments) != len(self.grasp_points):
            raise _invalid("flexible.grasp_segments", f"must give a segment for each of the {len(self.grasp_points)} grasp points")
        # the controllers' rigid model is the composite body: it must be this one
        m = sum(sg.mass for sg in flex.segments)
        c = [sum(sg.mass * sg.com[k] for sg in flex.segments) / m for k in range(3)]
        if math.sqrt(sum(x * x for x in c)) > 1e-9:
            raise _invalid("flexible.segments", f"the composite CM must be the object frame's origin; it is at "
                                                f"({c[0]:.6g}, {c[1]:.6g}, {c[2]:.6g})")
        inertia = [[0.0] * 3 for _ in range(3)]
        for sg in flex.segments:  # parallel axes: I_k + m_k (|r|^2 1 - r r^T)
            r = sg.com
            rr = sum(x * x for x in r)
            for i in range(3):
                for j in range(3):
                    inertia[i][j] += (sg.inertia[i] if i == j else 0.0) + sg.mass * ((rr if i == j else 0.0) - r[i] * r[j])
        diag = [inertia[i][i] for i in range(3)]
        off = max(abs(inertia[i][j]) for i in range(3) for j in range(3) if i != j)
        scale = max(diag)
        if (abs(m - self.mass) > 1e-9 * m or off > 1e-9 * scale
                or any(abs(a - b) > 1e-9 * scale for a, b in zip(diag, self.inertia))):
            raise _invalid("mass", f"mass and inertia must be the segments' composite values (the controllers' rigid model): "
                                   f"mass {m:.10g} kg, inertia [{diag[0]:.10g}, {diag[1]:.10g}, {diag[2]:.10g}] kg m^2 "
                                   f"(off-diagonal {off:.3g}); got {self.mass:g} and {list(self.inertia)}")


@dataclass(frozen=True)
class SpatialGraspSpec:
    """How an arm's end-effector holds a grasp point: pivot (spherical joint, force only) or rigid (weld)."""

    arm: int = _f(integer, doc="arm number (1-based)")
    point: int = _f(integer, doc="grasp point number (1-based)")
    type: str = _f(choice("pivot", "rigid"), doc="pivot (a spherical joint: force only, exact) or rigid (a weld, exact)")


@dataclass(frozen=True)
class SpatialWallSpec:
    """A unilateral penalty wall: a plane through a point, with the normal into free space."""

    point: tuple = _f(vector(3), doc="a point on the plane", unit="m")
    normal: tuple = _f(vector(3), doc="normal pointing from the wall into free space")
    stiffness: float = _f(positive, doc="penalty stiffness k_w", unit="N/m")
    contact_points: tuple = _f(vector(None, vector(3), "points [x, y, z]", MAX_POINTS), doc="object-frame points that can touch the wall", unit="m")
    damping: float = _f(nonnegative, default=0.0, doc="penalty damping (acts only while in contact, never pulls)", unit="N s/m")
    name: str = _f(text, default="wall", doc="label")

    def __post_init__(self):
        norm = math.sqrt(sum(c * c for c in self.normal))
        if norm < 1e-12:
            raise _invalid("normal", "must be a non-zero vector")
        object.__setattr__(self, "normal", tuple(c / norm for c in self.normal))
        if not self.contact_points:
            raise _invalid("contact_points", "must list at least one object point [x, y, z]")


@dataclass(frozen=True)
class SpatialTrajectorySpec:
    """Desired object motion in (x, y, z, roll, pitch, yaw), each coordinate.

    ``exponential``: x_des(t) = final + (start - final) exp(-t / time_constant).
    ``quadratic``: x_des(t) = start + velocity t + acceleration t^2 / 2.
    The angles' rates are Euler-angle rates; the desired angular velocity is
    S(delta_des) delta_des' (Eq. 10).
    """

    start: tuple = _f(vector(6), doc="x_des(0): (x, y, z, roll, pitch, yaw)", unit="m, rad")
    type: str = _f(choice("exponential", "quadratic"), default="exponential", doc="trajectory family")
    final: tuple | None = _f(optional(vector(6)), default=None, doc="exponential: x_des(infinity)", unit="m, rad")
    time_constant: float | None = _f(optional(positive), default=None, doc="exponential: time constant", unit="s")
    velocity: tuple | None = _f(optional(vector(6)), default=None, doc="quadratic: xd_des(0) (Euler-angle rates)", unit="m/s, rad/s")
    acceleration: tuple | None = _f(optional(vector(6)), default=None, doc="quadratic: constant xdd_des", unit="m/s^2, rad/s^2")

    def __post_init__(self):
        check_trajectory_family(self)


@dataclass(frozen=True)
class SpatialImpedanceSpec:
    """Target impedance M_d edd + K_d ed + K_p e + F = 0 (diagonals over x, y, z and three orientation rows)."""

    M_d: tuple = _f(vector(6, positive), doc="desired mass diagonal", unit="kg, kg m^2")
    K_d: tuple = _f(vector(6, nonnegative), doc="damping diagonal", unit="N s/m, N m s/rad")
    K_p: tuple = _f(vector(6, nonnegative), doc="stiffness diagonal", unit="N/m, N m/rad")
    orientation: str = _f(choice(*ORIENTATIONS),
                          doc="euler: errors in the Euler angles (roll, pitch, yaw) as in the paper (Eq. 10; an error is raised "
                              "where S(delta) is singular, pitch near +-90 deg); rotation_vector: the error log(R_des R^T) and "
                              "angular-velocity errors, singularity-free")


@dataclass(frozen=True)
class SpatialSensorSpec:
    """Measurement realism, as in the planar scenarios, in six components (see :class:`~micbench.scenario.SensorSpec`)."""

    pose_noise: tuple = _f(vector(6, nonnegative), default=(0.0,) * 6, doc="object pose noise std (x, y, z, roll, pitch, yaw)", unit="m, rad")
    pose_bias: tuple = _f(vector(6), default=(0.0,) * 6, doc="object pose bias", unit="m, rad")
    rate_noise: tuple = _f(vector(6, nonnegative), default=(0.0,) * 6, doc="object rate noise std (Euler-angle rates)", unit="m/s, rad/s")
    wrench_noise: float = _f(nonnegative, default=0.0, doc="wrist wrench noise std, each component", unit="N (N m for moments)")
    wrench_bias: tuple = _f(vector(6), default=(0.0,) * 6, doc="wrist wrench bias (f, n; n for rigid grasps only)", unit="N, N m")
    delay: float = _f(nonnegative, default=0.0, doc="measurement delay, a whole number of control periods", unit="s")


@dataclass(frozen=True)
class SpatialScenario:
    """One spatial experiment, every number explicit (``space: spatial`` in the YAML file).

    Build with :func:`micbench.scenario.load_scenario`; change with
    :func:`dataclasses.replace` or overrides.
    """

    space: str = _f(choice("spatial"), doc="spatial (this schema); planar scenarios leave it out")
    name: str = _f(path_component, doc="short name: the results folder (letters, digits, . _ -)")
    base: SpatialBaseSpec = _f(nested(SpatialBaseSpec), doc="spacecraft base")
    arms: tuple = _f(list_of(SpatialArmSpec, 1, MAX_ARMS), doc="the arms, arm 1 first")
    object: SpatialObjectSpec = _f(nested(SpatialObjectSpec), doc="the held object")
    grasps: tuple = _f(list_of(SpatialGraspSpec, 1, MAX_ARMS), doc="one grasp per arm")
    trajectory: SpatialTrajectorySpec = _f(nested(SpatialTrajectorySpec), doc="desired object motion")
    impedance: SpatialImpedanceSpec = _f(nested(SpatialImpedanceSpec), doc="target impedance and orientation representation")
    estimator: EstimatorSpec = _f(nested(EstimatorSpec), doc="contact-force estimator")
    simulation: SimulationSpec = _f(nested(SimulationSpec), doc="sampling and integration")
    description: str = _f(text, default="", doc="what the scenario tests")
    seed: int = _f(nonnegative_integer, default=0, doc="random seed (noise); same seed, same numbers")
    gravity: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="gravity (microgravity by default)", unit="m/s^2")
    walls: tuple = _f(list_of(SpatialWallSpec, 0, MAX_WALLS), default=(), doc="penalty walls (planes)")
    external_wrench: tuple = _f(vector(6), default=(0.0,) * 6, doc="F_o: other constant wrench on the object (world frame, about its CM)", unit="N, N m")
    controllers: dict = _f(mapping, default={}, doc="per-controller options, keyed by controller name")
    sensors: SpatialSensorSpec = _f(nested(SpatialSensorSpec), default=SpatialSensorSpec(), doc="measurement noise, bias and delay")
    model_error: ModelErrorSpec = _f(nested(ModelErrorSpec), default=ModelErrorSpec(), doc="the controllers' model error")
    #: the folder of the scenario file (URDF paths are relative to it); not a YAML key
    root: str = dataclasses.field(default=".", metadata={"internal": True})
    #: the controllers' model error on the arms, applied by the model builder (``controller_model_scenario``); not a YAML key
    link_scale: tuple = dataclasses.field(default=(1.0, 1.0), metadata={"internal": True})

    def __post_init__(self):
        check_grasp_assignment(self)
        ag = self.object.initial.at_grasp
        held = sorted(g.point for g in self.grasps)
        if ag is not None and ag not in held:
            raise _invalid("object.initial.at_grasp", f"must be a held grasp point ({held}), got {ag}")
        check_histories(self)

    # ---------------------------------------------------------------
    @property
    def grasp_of_arm(self) -> tuple:
        """``grasp_of_arm[i]`` is the :class:`SpatialGraspSpec` of arm ``i`` (0-based)."""
        by_arm = {g.arm: g for g in self.grasps}
        return tuple(by_arm[i + 1] for i in range(len(self.arms)))

    def urdf_path(self, arm) -> Path:
        """The URDF file of ``arm`` (a :class:`SpatialArmSpec`), resolved against the scenario's folder."""
        p = Path(arm.urdf)
        return p if p.is_absolute() else Path(self.root) / p

    def controller_model_scenario(self):
        """This scenario as the controllers believe it: the inertias scaled by ``model_error``."""
        me = self.model_error
        if me.exact:
            return self
        obj = dataclasses.replace(self.object, mass=self.object.mass * me.object_mass,
                                  inertia=tuple(i * me.object_inertia for i in self.object.inertia))
        return dataclasses.replace(self, object=obj, link_scale=(me.link_mass, me.link_inertia))

    def to_dict(self) -> dict:
        """Plain-data form (lists and floats), as it would be written to YAML (the internal fields left out)."""
        data = _plain(dataclasses.asdict(self))
        for f in dataclasses.fields(self):
            if f.metadata.get("internal"):
                data.pop(f.name, None)
        return data

    def content_hash(self) -> str:
        """SHA-256 of the canonical, fully resolved scenario (after overrides)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()
