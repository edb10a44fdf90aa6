"""Scenarios: one typed, frozen schema for the plane and for 3-D, loaded strictly from YAML.

A scenario carries every number of one experiment: the spacecraft base, the
arms, the object, the grasps, the walls, the desired trajectory, the target
impedance, the contact-force estimator and the simulation settings. Loading
is strict: an unknown key, a wrong shape or a non-physical value raises
:class:`~micbench.errors.ScenarioError` whose one-line message names the
file, the field and what is allowed.

``space: planar`` (the default: a file without the key is planar) or
``space: spatial`` chooses the :class:`~micbench.scenario.space.Space`, and
with it the sizes of poses, points and wrenches: planar poses are
``(x, y, theta)`` with ``theta`` counter-clockwise from +x and wrenches
``(f_x, f_y, n_z)``; spatial poses ``(x, y, z, roll, pitch, yaw)`` with
R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF convention), velocities and
wrenches ``(linear, angular)`` in the world frame. A few fields apply in
one space only (a URDF arm, the RCC grasp), and say so when given in the
other.

Overrides (``--set object.mass=6``) are applied to the raw YAML tree before
validation; values are parsed as YAML, never evaluated. In Python,
``scenario.with_overrides("object.mass=6")`` (:meth:`Scenario.with_overrides`)
does the same to a loaded scenario and validates exactly as the loader does;
:func:`dataclasses.replace` checks nothing, so a bad value there fails later
and less clearly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from micbench.errors import ScenarioError
from micbench.scenario.fields import (
    MAX_ARMS,
    MAX_CONTROL_RATE,
    MAX_LINKS,
    MAX_MODEL_BYTES,
    MAX_POINTS,
    MAX_SAMPLES,
    MAX_SUBSTEPS,
    MAX_WALLS,
    SpaceDefault,
    _f,
    _Invalid,
    _invalid,
    _plain,
    check_grasp_assignment,
    check_histories,
    check_segments,
    check_trajectory_family,
    choice,
    cross_checked,
    current_space,
    integer,
    list_of,
    mapping,
    nested,
    nonnegative,
    nonnegative_integer,
    optional,
    path_component,
    points,
    positive,
    principal_moments,
    real,
    sized,
    text,
    vector,
)
from micbench.scenario.overrides import apply_overrides
from micbench.scenario.robots import ROBOTS, robot_urdf, robots_missing
from micbench.scenario.space import SPACES

#: the most seeds a comparison runs one scenario with
MAX_SEEDS = 1000


def comparison_seeds(value):
    """A seed count: an integer from 1 to :data:`MAX_SEEDS`."""
    value = nonnegative_integer(value)
    if not 1 <= value <= MAX_SEEDS:
        raise _Invalid(f"must be an integer from 1 to {MAX_SEEDS}, got {value}")
    return value

__all__ = ["LinkSpec", "DHLinkSpec", "ArmSpec", "BaseSpec", "ObjectSpec", "SegmentSpec", "BushingSpec", "FlexibleSpec",
           "ObjectInitialSpec", "GraspSpec", "WallSpec", "TrajectorySpec", "ImpedanceSpec", "EstimatorSpec", "SensorSpec",
           "ModelErrorSpec", "SimulationSpec", "Scenario", "ORIENTATIONS"]

#: orientation representations of the controllers' errors (the same in the plane: one angle)
ORIENTATIONS = ("euler", "rotation_vector")
_SPATIAL = ("spatial",)
_PLANAR = ("planar",)


def _inertia(value):
    """A body's rotational inertia: a positive moment about z (planar), or three principal moments (spatial) that
    satisfy the triangle inequality (each at most the sum of the other two), as a physical body's must."""
    if current_space().name == "planar":
        return positive(value)
    return principal_moments(value)


# --------------------------------------------------------------------------
# the scenario's parts
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkSpec:
    """One link of a planar chain, in Table 1's format: lengths along the link, joints about the mount's z axis."""

    length: float = _f(positive, doc="joint-to-joint length", unit="m")
    com: float = _f(nonnegative, doc="distance of the centre of mass from the proximal joint, along the link", unit="m")
    mass: float = _f(positive, doc="link mass", unit="kg")
    inertia: float = _f(positive, doc="moment of inertia about the centre of mass (about z)", unit="kg m^2")
    torque_limit: float = _f(positive, doc="joint torque limit (commands are clipped)", unit="N m")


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
    inertia: tuple = _f(_inertia, doc="principal moments about the centre of mass, along joint i's axes", unit="kg m^2")
    torque_limit: float = _f(positive, doc="joint torque limit (commands are clipped)", unit="N m")
    theta0: float = _f(real, default=0.0, doc="joint angle offset theta_i at q_i = 0", unit="rad")


def _q0(value):
    """Initial joint angles: a list of numbers, or ``auto`` (None: solved so that every grasp closes at t = 0)."""
    if value is None or value == "auto":
        return None
    try:
        return vector(None, max_length=MAX_LINKS)(value)
    except _Invalid as exc:
        raise _Invalid(f"{exc}; or auto (left out: solved so that every grasp closes)") from None


@cross_checked
@dataclass(frozen=True)
class ArmSpec:
    """An arm: a chain of revolute joints mounted on the base (a planar chain, DH parameters, a URDF file or a real robot)."""

    q0: tuple | None = _f(_q0, default=None,
                          doc="initial joint angles (q1 from the mount's x axis, then relative), or auto (the default: solved so "
                              "that every grasp closes at t = 0, micbench pose prints them)", unit="rad")
    links: tuple | None = _f(optional(list_of(LinkSpec, 1, MAX_LINKS)), default=None,
                             doc="a planar chain in Table 1's format, from the base outward (planar: required)")
    mount: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6),
                      doc="joint 1's frame on the base: (x, y, angle), or (x, y, z, roll, pitch, yaw)", unit="m, rad")
    dh: tuple | None = _f(optional(list_of(DHLinkSpec, 1, MAX_LINKS)), default=None, spaces=_SPATIAL,
                          doc="links from the base outward, Denavit-Hartenberg (or give links, urdf or robot)")
    urdf: str | None = _f(optional(text), default=None, spaces=_SPATIAL,
                          doc="URDF file of the arm, relative to the scenario file (or give links, dh or robot)")
    robot: str | None = _f(optional(choice(*ROBOTS)), default=None, spaces=_SPATIAL,
                           doc="a real robot read from its URDF in example-robot-data (the robots extra: pip install "
                               "'micbench[robots]'): " + ", ".join(f"{r.name} ({r.title}, {r.joints} joints)" for r in ROBOTS.values())
                               + " (or give links, dh or urdf)")
    ee_link: str | None = _f(optional(text), default=None, spaces=_SPATIAL,
                             doc="urdf or robot: the link whose frame is the end-effector (a robot's default: "
                                 + ", ".join(f"{r.name} {r.ee_link}" for r in ROBOTS.values()) + ")")
    qd0: tuple | None = _f(optional(vector(None, max_length=MAX_LINKS)), default=None, doc="initial joint rates (default zero)", unit="rad/s")
    posture: tuple | None = _f(optional(vector(None, max_length=MAX_LINKS)), default=None,
                               doc="auto q0: the configuration the solver starts from and keeps closest to (its secondary task); "
                                   "default a robot's neutral posture, else the middle of each joint's limits (zero where a "
                                   "joint has none)", unit="rad")
    name: str | None = _f(optional(text), default=None, doc="label used in tables")

    def __post_init__(self):
        given = [k for k in ("links", "dh", "urdf", "robot") if getattr(self, k) is not None]
        if len(given) != 1:
            if current_space().name == "planar":
                raise _invalid("links", "is required (links from the base outward, in Table 1's format)")
            both = f"; got {' and '.join(given)}" if given else ""
            raise _invalid("dh", "give exactly one of dh (a list of links), urdf (a file), robot (a real robot: "
                                 f"{', '.join(ROBOTS)}) or links (a planar chain){both}")
        if self.robot is not None and robots_missing():
            raise _invalid("robot", robots_missing())
        if self.urdf is not None and self.ee_link is None:
            raise _invalid("ee_link", "is required with urdf: the URDF link whose frame is the end-effector")
        if self.urdf is None and self.robot is None and self.ee_link is not None:
            raise _invalid("ee_link", "applies to urdf and robot arms only (a dh or links arm's end-effector is after its last link)")
        chain = self.links if self.links is not None else self.dh
        count = len(chain) if chain is not None else ROBOTS[self.robot].joints if self.robot is not None and self.ee_link is None else None
        what = "link" if chain is not None else f"joint of {self.robot}"
        for name in ("q0", "posture"):
            value = getattr(self, name)
            if value is not None and count is not None and len(value) != count:
                raise _invalid(name, f"must have one angle per {what} ({count}), got {len(value)}")
        if self.q0 is not None and self.posture is not None and len(self.posture) != len(self.q0):
            raise _invalid("posture", f"must have one angle per joint ({len(self.q0)}, as q0), got {len(self.posture)}")
        size = len(self.q0) if self.q0 is not None else count
        if self.qd0 is None:
            if size is not None:
                object.__setattr__(self, "qd0", (0.0,) * size)
        elif size is not None and len(self.qd0) != size:
            raise _invalid("qd0", f"must have one rate per joint ({size}), got {len(self.qd0)}")

    @property
    def auto(self) -> bool:
        """Whether the initial joint angles are solved (``q0`` left out, or ``auto``)."""
        return self.q0 is None

    @property
    def model_ee_link(self):
        """The end-effector link of a URDF or robot arm (a robot's default where ``ee_link`` is left out), else None."""
        if self.ee_link is not None or self.robot is None:
            return self.ee_link
        return ROBOTS[self.robot].ee_link


@dataclass(frozen=True)
class BaseSpec:
    """The spacecraft base."""

    mode: str = _f(choice("fixed", "free_flying", "free_floating"),
                   doc="fixed, free_flying (actuated base wrench) or free_floating (no base actuation)")
    mass: float = _f(positive, default=500.0, doc="base mass", unit="kg")
    inertia: Any = _f(_inertia, default=SpaceDefault(100.0, (100.0, 100.0, 100.0)),
                      doc="about its CM: a moment (planar) or three principal moments along the base axes (spatial)", unit="kg m^2")
    pose: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6), doc="initial pose of the base CM", unit="m, rad")
    velocity: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6),
                         doc="initial base velocity: (vx, vy, omega), or (linear, angular) in the world frame", unit="m/s, rad/s")
    force_limit: float = _f(positive, default=200.0, doc="free_flying: thruster force limit per axis", unit="N")
    torque_limit: float = _f(positive, default=100.0, doc="free_flying: base torque limit (per axis)", unit="N m")
    desired_pose: tuple | None = _f(optional(sized("pose")), default=None,
                                    doc="free_flying: the pose the controllers hold (default: the initial pose)", unit="m, rad")


@cross_checked
@dataclass(frozen=True)
class ObjectInitialSpec:
    """Where the object starts: attached at a grasp, or at an explicit pose."""

    at_grasp: int | None = _f(optional(integer), default=None, doc="place the object so this grasp (1-based) closes exactly")
    pose: tuple | None = _f(optional(sized("pose")), default=None, doc="explicit pose of the object's CM", unit="m, rad")
    theta: float = _f(real, default=0.0, spaces=_PLANAR, doc="at_grasp: the object's initial orientation", unit="rad")
    orientation: tuple | None = _f(optional(vector(3)), default=None, spaces=_SPATIAL,
                                   doc="at_grasp: the object's (roll, pitch, yaw); default: the grasping end-effector's, for a "
                                       "rigid grasp (it must be), else zero", unit="rad")
    velocity: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6),
                         doc="initial object velocity: its rate (planar), or (linear, angular) in the world frame", unit="m/s, rad/s")

    def __post_init__(self):
        if (self.at_grasp is None) == (self.pose is None):
            raise _invalid("at_grasp", "give exactly one of object.initial.at_grasp or object.initial.pose")
        if self.pose is not None and self.orientation is not None:
            raise _invalid("orientation", "applies with at_grasp only (a pose carries its orientation)")


@dataclass(frozen=True)
class SegmentSpec:
    """One rigid segment of a flexible object (its axes along the object's at rest)."""

    mass: float = _f(positive, doc="segment mass", unit="kg")
    inertia: Any = _f(_inertia, doc="about the segment's CM: a moment, or three principal moments along the object axes", unit="kg m^2")
    com: tuple = _f(sized("point"), doc="the segment's CM in the object frame, at rest", unit="m")


@dataclass(frozen=True)
class BushingSpec:
    """A bushing joining segment i to segment i + 1 (in list order).

    Its translational spring acts on the separation d of the two attachment
    points (coincident at rest), expressed in segment i's frame; its
    rotational spring on the relative rotation (the relative angle in the
    plane; the rotation vector of R_i^T R_(i+1) in 3-D). The potential
    0.5 d^T K_t d + 0.5 phi^T K_r phi is exact: the forces are its gradient,
    and without damping the bushing conserves energy. Damping acts on the
    attachment points' relative velocity and the relative angular velocity,
    in segment i's axes.
    """

    point: tuple = _f(sized("point"), doc="the joint in the object frame, at rest", unit="m")
    stiffness: tuple = _f(sized("pose", nonnegative), doc="planar: axial, lateral, bending; spatial: along and about segment i's x, y, z",
                          unit="N/m (translation), N m/rad (rotation)")
    damping: tuple = _f(sized("pose", nonnegative), default=SpaceDefault((0.0,) * 3, (0.0,) * 6), doc="the same rows",
                        unit="N s/m, N m s/rad")


@cross_checked
@dataclass(frozen=True)
class FlexibleSpec:
    """A flexible object: rigid segments joined by bushings; the controllers keep the rigid model."""

    segments: tuple = _f(list_of(SegmentSpec, 2, MAX_POINTS), doc="the segments, in order")
    bushings: tuple = _f(list_of(BushingSpec, 1, MAX_POINTS), doc="one per consecutive pair of segments")
    grasp_segments: tuple = _f(vector(None, integer, "segment numbers", MAX_POINTS), doc="the segment (1-based) each grasp point is on")
    measured_pose: str = _f(choice("composite", "segment"), default="composite",
                            doc="what the controllers' sensors see: composite (the composite CM, with the angle of the line through "
                                "the first and last grasp points in the plane, as a marker-tracking camera would, and the "
                                "orientation of measured_segment in 3-D) or segment (that segment's pose)")
    measured_segment: int = _f(integer, default=1, doc="the segment whose pose (segment) or 3-D orientation (composite) is measured")

    def __post_init__(self):
        check_segments(self)


def _composite(flex):
    """The segments' composite mass, CM and inertia about it: a moment (planar) or a 3x3 tensor (spatial)."""
    m = sum(sg.mass for sg in flex.segments)
    dim = len(flex.segments[0].com)
    c = [sum(sg.mass * sg.com[k] for sg in flex.segments) / m for k in range(dim)]
    if dim == 2:
        inertia = sum(sg.inertia + sg.mass * ((sg.com[0] - c[0]) ** 2 + (sg.com[1] - c[1]) ** 2) for sg in flex.segments)
        return m, c, inertia
    tensor = [[0.0] * 3 for _ in range(3)]
    for sg in flex.segments:  # parallel axes: I_k + m_k (|r|^2 1 - r r^T)
        r = [sg.com[k] - c[k] for k in range(3)]
        rr = sum(x * x for x in r)
        for i in range(3):
            for j in range(3):
                tensor[i][j] += (sg.inertia[i] if i == j else 0.0) + sg.mass * ((rr if i == j else 0.0) - r[i] * r[j])
    return m, c, tensor


@cross_checked
@dataclass(frozen=True)
class ObjectSpec:
    """The held object: a rigid body with grasp points in its own frame (origin at its CM), or flexible."""

    mass: float = _f(positive, doc="object mass m", unit="kg")
    inertia: Any = _f(_inertia, doc="about the CM: I_G (planar), or three principal moments along the object axes (spatial)",
                      unit="kg m^2")
    grasp_points: tuple = _f(points(), doc="grasp points r_e^0 in the object frame", unit="m")
    initial: ObjectInitialSpec = _f(nested(ObjectInitialSpec), doc="initial placement")
    rotor_momentum: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), spaces=_PLANAR,
                               doc="spin angular momentum h of an internal rotor, object frame (x, y, z)", unit="N m s")
    flexible: FlexibleSpec | None = _f(optional(nested(FlexibleSpec)), default=None,
                                       doc="segments and bushings (default: one rigid body)")

    def __post_init__(self):
        if not self.grasp_points:
            raise _invalid("grasp_points", f"must list at least one point [{', '.join(current_space().pose_labels[:current_space().dim])}]")
        flex = self.flexible
        if flex is None:
            return
        if len(flex.grasp_segments) != len(self.grasp_points):
            raise _invalid("flexible.grasp_segments", f"must give a segment for each of the {len(self.grasp_points)} grasp points")
        if any(self.rotor_momentum):
            raise _invalid("rotor_momentum", "is not supported on a flexible object (put the rotor in a rigid one)")
        # the controllers' rigid model is the composite body: it must be this one
        m, c, inertia = _composite(flex)
        if math.sqrt(sum(x * x for x in c)) > 1e-9:
            raise _invalid("flexible.segments", f"the composite CM must be the object frame's origin; it is at "
                                                f"({', '.join(f'{x:.6g}' for x in c)})")
        if len(c) == 2:
            if abs(m - self.mass) > 1e-9 * m or abs(inertia - self.inertia) > 1e-9 * inertia:
                raise _invalid("mass", f"mass and inertia must be the segments' composite values (the controllers' rigid model): "
                                       f"mass {m:.10g} kg, inertia {inertia:.10g} kg m^2; got {self.mass:g} and {self.inertia:g}")
            return
        diag = [inertia[i][i] for i in range(3)]
        off = max(abs(inertia[i][j]) for i in range(3) for j in range(3) if i != j)
        scale = max(diag)
        if (abs(m - self.mass) > 1e-9 * m or off > 1e-9 * scale
                or any(abs(a - b) > 1e-9 * scale for a, b in zip(diag, self.inertia))):
            raise _invalid("mass", f"mass and inertia must be the segments' composite values (the controllers' rigid model): "
                                   f"mass {m:.10g} kg, inertia [{diag[0]:.10g}, {diag[1]:.10g}, {diag[2]:.10g}] kg m^2 "
                                   f"(off-diagonal {off:.3g}); got {self.mass:g} and {list(self.inertia)}")


def _orientation(value):
    """A frame's orientation: an angle (planar), or (roll, pitch, yaw) (spatial)."""
    if current_space().name == "planar":
        return real(value)
    return vector(3)(value)


def _rest_offset(value):
    return value if value == "initial" else sized("point")(value)


@cross_checked
@dataclass(frozen=True)
class GraspSpec:
    """How an arm's end-effector holds a grasp point."""

    arm: int = _f(integer, doc="arm number (1-based)")
    point: int = _f(integer, doc="grasp point number (1-based)")
    type: str = _f(choice("pivot", "rigid", "rcc"),
                   doc="pivot (force only, exact: a spherical joint in 3-D), rigid (weld, exact) or rcc (spring-damper, force only; "
                       "planar)")
    stiffness: tuple | None = _f(optional(sized("point", nonnegative)), default=None, spaces=_PLANAR, doc="rcc: K_e diagonal", unit="N/m")
    damping: tuple | None = _f(optional(sized("point", nonnegative)), default=None, spaces=_PLANAR, doc="rcc: B_e diagonal", unit="N s/m")
    rest_offset: Any = _f(_rest_offset, default="initial", spaces=_PLANAR,
                          doc="rcc: rest offset d0 = p_E - p_g (inertial, at t = 0), or 'initial' for tension-free at t = 0", unit="m")
    compliance_frame: str | None = _f(optional(choice("end_effector", "inertial")), default=None, spaces=_PLANAR,
                                      doc="rcc: end_effector (the compliance centre is fixed in the end-effector frame and the force "
                                          "passes through one point: energy and angular momentum conserved) or inertial "
                                          "(f = K (p_E - p_g - d0) with d0 fixed in the inertial frame, docs/paper-scenario.md: "
                                          "energy conserved, angular momentum not); default end_effector")
    orientation: Any = _f(optional(_orientation), default=None,
                          doc="pivot or rigid: the end-effector frame's orientation in the object frame at t = 0, an angle "
                              "(planar) or (roll, pitch, yaw); the solver of an auto q0 closes it and the check at t = 0 holds "
                              "the arm to it (default: free, the arm's posture decides; a weld keeps whatever it starts at)",
                          unit="rad")
    wrist: str = _f(choice("auto", "task", "posture"), default="auto",
                    doc="pivot or rcc: whether the controllers hold the end-effector's orientation as a task coordinate "
                        "(task: at its initial angle relative to the object) or leave it to the arm's null-space posture "
                        "(posture: the end-effector controls its position only, and the arm's joints beyond them are "
                        "redundant); auto: task where the arm has a joint for every pose coordinate, else posture. A weld's "
                        "end-effector always controls its orientation")

    def __post_init__(self):
        if self.wrist != "auto" and self.type == "rigid":
            raise _invalid("wrist", "applies to pivot and rcc grasps only (a weld's end-effector controls its orientation)")
        if self.orientation is not None and self.type == "rcc":
            raise _invalid("orientation", "applies to pivot and rigid grasps only (an rcc passes force only)")
        if self.type == "rcc":
            if current_space().name != "planar":
                raise _invalid("type", "rcc grasps are planar; in 3-D hold a point with pivot or rigid")
            for name in ("stiffness", "damping"):
                if getattr(self, name) is None:
                    raise _invalid(name, "is required for an rcc grasp (two numbers, diagonal)")
            if self.compliance_frame is None:
                object.__setattr__(self, "compliance_frame", "end_effector")
        else:
            for name in ("stiffness", "damping", "compliance_frame"):
                if getattr(self, name) is not None:
                    raise _invalid(name, f"applies to rcc grasps only, not {self.type}")


@cross_checked
@dataclass(frozen=True)
class WallSpec:
    """A unilateral penalty wall: a line (planar) or a plane (spatial) through a point, its normal into free space."""

    point: tuple = _f(sized("point"), doc="a point on the wall", unit="m")
    normal: tuple = _f(sized("point"), doc="normal pointing from the wall into free space")
    stiffness: float = _f(positive, doc="penalty stiffness k_w", unit="N/m")
    contact_points: tuple = _f(points(), doc="object-frame points that can touch the wall", unit="m")
    damping: float = _f(nonnegative, default=0.0, doc="penalty damping (acts only while in contact, never pulls)", unit="N s/m")
    name: str = _f(text, default="wall", doc="label")

    def __post_init__(self):
        norm = math.sqrt(sum(c * c for c in self.normal))
        if norm < 1e-12:
            raise _invalid("normal", "must be a non-zero vector")
        object.__setattr__(self, "normal", tuple(c / norm for c in self.normal))
        if not self.contact_points:
            raise _invalid("contact_points", "must list at least one object point")


@cross_checked
@dataclass(frozen=True)
class TrajectorySpec:
    """Desired object motion, each coordinate of the pose.

    ``exponential``: x_des(t) = final + (start - final) exp(-t / time_constant).
    ``quadratic``: x_des(t) = start + velocity t + acceleration t^2 / 2.
    In 3-D the angles' rates are Euler-angle rates; the desired angular
    velocity is S(delta_des) delta_des' (Eq. 10).
    """

    start: tuple = _f(sized("pose"), doc="x_des(0): (x_G, y_G, theta), or (x, y, z, roll, pitch, yaw)", unit="m, rad")
    type: str = _f(choice("exponential", "quadratic"), default="exponential", doc="trajectory family")
    final: tuple | None = _f(optional(sized("pose")), default=None, doc="exponential: x_des(infinity)", unit="m, rad")
    time_constant: float | None = _f(optional(positive), default=None, doc="exponential: time constant", unit="s")
    velocity: tuple | None = _f(optional(sized("pose")), default=None, doc="quadratic: xd_des(0)", unit="m/s, rad/s")
    acceleration: tuple | None = _f(optional(sized("pose")), default=None, doc="quadratic: constant xdd_des", unit="m/s^2, rad/s^2")

    def __post_init__(self):
        check_trajectory_family(self)


@dataclass(frozen=True)
class ImpedanceSpec:
    """Target impedance M_d edd + K_d ed + K_p e + F = 0, for the object and each body alike (diagonals over the pose)."""

    M_d: tuple = _f(sized("pose", positive), doc="desired mass diagonal", unit="kg, kg m^2")
    K_d: tuple = _f(sized("pose", nonnegative), doc="damping diagonal", unit="N s/m, N m s/rad")
    K_p: tuple = _f(sized("pose", nonnegative), doc="stiffness diagonal", unit="N/m, N m/rad")
    orientation: str = _f(choice(*ORIENTATIONS), default="euler",
                          doc="euler: errors in the Euler angles (roll, pitch, yaw) as in the paper (Eq. 10; an error is raised "
                              "where S(delta) is singular, pitch near +-90 deg); rotation_vector: the error log(R_des R^T) and "
                              "angular-velocity errors, singularity-free; in the plane the two are one angle")


@cross_checked
@dataclass(frozen=True)
class EstimatorSpec:
    """The contact-force estimator (Eq. 13-14)."""

    type: str = _f(choice("finite_difference", "low_pass", "exact"),
                   doc="finite_difference, low_pass (finite difference + first-order filter) or exact (truth)")
    dt: float = _f(positive, default=0.010, doc="finite-difference spacing Delta t of Eq. 14", unit="s")
    formula: str = _f(choice("second_difference", "velocity_difference"), default="second_difference",
                      doc="Eq. 14b (poses) or Eq. 14a (rates)")
    cutoff: float | None = _f(optional(positive), default=None, doc="low_pass: cut-off frequency", unit="Hz")

    def __post_init__(self):
        if self.type == "low_pass" and self.cutoff is None:
            raise _invalid("cutoff", "is required for a low_pass estimator (Hz)")
        if self.type != "low_pass" and self.cutoff is not None:
            raise _invalid("cutoff", f"applies to the low_pass estimator only, not {self.type}")


@dataclass(frozen=True)
class SensorSpec:
    """Measurement realism, drawn from the scenario's seed; every entry defaults to an ideal sensor.

    Noise is zero-mean Gaussian (the value is its standard deviation), added
    each sample to the object pose and rate (a vision system) and to each
    wrist's force components; biases are constant offsets. Joint encoders are
    exact. A delay hands the controller the measurement taken that long ago.
    """

    pose_noise: tuple = _f(sized("pose", nonnegative), default=SpaceDefault((0.0,) * 3, (0.0,) * 6), doc="object pose noise std",
                           unit="m, rad")
    pose_bias: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6), doc="object pose bias", unit="m, rad")
    rate_noise: tuple = _f(sized("pose", nonnegative), default=SpaceDefault((0.0,) * 3, (0.0,) * 6),
                           doc="object rate noise std (Euler-angle rates in 3-D)", unit="m/s, rad/s")
    wrench_noise: float = _f(nonnegative, default=0.0, doc="wrist force noise std, each component", unit="N (N m for moments)")
    wrench_bias: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6),
                            doc="wrist force bias (force, then moment; the moment for rigid grasps only)", unit="N, N m")
    delay: float = _f(nonnegative, default=0.0, doc="measurement delay, a whole number of control periods", unit="s")


@dataclass(frozen=True)
class ModelErrorSpec:
    """How far the controllers' model is from the plant: factors on the modelled inertias (1 = exact)."""

    object_mass: float = _f(positive, default=1.0, doc="factor on the object mass in the controllers' model")
    object_inertia: float = _f(positive, default=1.0, doc="factor on the object's rotational inertia")
    link_mass: float = _f(positive, default=1.0, doc="factor on every arm link's mass")
    link_inertia: float = _f(positive, default=1.0, doc="factor on every arm link's rotational inertia")

    @property
    def exact(self):
        return (self.object_mass, self.object_inertia, self.link_mass, self.link_inertia) == (1.0, 1.0, 1.0, 1.0)


@cross_checked
@dataclass(frozen=True)
class SimulationSpec:
    """Sampling, integration and stop conditions."""

    duration: float = _f(positive, doc="simulated time", unit="s")
    control_rate: float = _f(positive, default=1000.0, doc="controller sampling rate (zero-order hold)", unit="Hz")
    step: float = _f(positive, default=0.001, doc="fixed integration step of the plant", unit="s")
    integrator: str = _f(choice("rk4", "rk2", "euler"), default="rk4", doc="fixed-step method")
    baumgarte_frequency: float = _f(positive, default=50.0, doc="Baumgarte stabilisation natural frequency of exact grasps", unit="rad/s")
    divergence_speed: float = _f(positive, default=1.0e3, doc="a state rate above this is called divergence", unit="m/s or rad/s")
    divergence_drift: float = _f(positive, default=1.0e-2, doc="an exact grasp's violation above this is called divergence",
                                 unit="m (rad for a rigid grasp's angle)")

    def __post_init__(self):
        if self.control_rate > MAX_CONTROL_RATE:
            raise _invalid("control_rate", f"must be at most {MAX_CONTROL_RATE:g} Hz, got {self.control_rate:g}")
        period = 1.0 / self.control_rate
        ratio = period / self.step
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise _invalid("step", f"must divide the control period {period:g} s into a whole number of steps, got {self.step:g} s")
        if ratio > MAX_SUBSTEPS:
            raise _invalid("step", f"must be at least 1/{MAX_SUBSTEPS} of the control period ({period / MAX_SUBSTEPS:g} s), got {self.step:g} s")
        samples = self.duration * self.control_rate
        if samples < 1 - 1e-9:
            raise _invalid("duration", f"must be at least one control period ({period:g} s), got {self.duration:g} s")
        if abs(samples - round(samples)) > 1e-6:
            raise _invalid("duration", f"must be a whole number of control periods ({period:g} s), got {self.duration:g} s")
        if samples > MAX_SAMPLES:
            raise _invalid("duration", f"gives {samples:.3g} control samples; at most {MAX_SAMPLES:g} per run (split the run)")

    @property
    def control_period(self) -> float:
        return 1.0 / self.control_rate

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.step))

    @property
    def samples(self) -> int:
        return int(round(self.duration * self.control_rate))


@cross_checked
@dataclass(frozen=True)
class Scenario:
    """One experiment, every number explicit, in the plane or in 3-D (``space``).

    Build with :func:`~micbench.scenario.load_scenario` (from YAML, strict)
    or :func:`~micbench.scenario.scenario_from_dict`; change with
    :meth:`with_overrides` (``scn.with_overrides("object.mass=6")``), which
    validates as loading does. :func:`dataclasses.replace` skips every
    check (a mass of -1 then fails only when the run does), so prefer
    :meth:`with_overrides`.
    """

    name: str = _f(path_component, doc="short name: the results folder (letters, digits, . _ -)")
    base: BaseSpec = _f(nested(BaseSpec), doc="spacecraft base")
    arms: tuple = _f(list_of(ArmSpec, 1, MAX_ARMS), doc="the arms, arm 1 first")
    object: ObjectSpec = _f(nested(ObjectSpec), doc="the held object")
    grasps: tuple = _f(list_of(GraspSpec, 1, MAX_ARMS), doc="one grasp per arm")
    trajectory: TrajectorySpec = _f(nested(TrajectorySpec), doc="desired object motion")
    impedance: ImpedanceSpec = _f(nested(ImpedanceSpec), doc="target impedance (and, in 3-D, its orientation representation)")
    estimator: EstimatorSpec = _f(nested(EstimatorSpec), doc="contact-force estimator")
    simulation: SimulationSpec = _f(nested(SimulationSpec), doc="sampling and integration")
    space: str = _f(choice("planar", "spatial"), default="planar", doc="planar (the default) or spatial: the space's sizes and rows")
    description: str = _f(text, default="", doc="what the scenario tests")
    seed: int = _f(nonnegative_integer, default=0, doc="random seed (noise, sampling); same seed, same numbers")
    seeds: int = _f(comparison_seeds, default=1, doc="how many seeds micbench compare runs this scenario with where its sensors "
                    "are noisy (this seed and ones derived from it; --seeds overrides); a noiseless scenario runs once")
    gravity: tuple = _f(sized("point"), default=SpaceDefault((0.0, 0.0), (0.0, 0.0, 0.0)), doc="gravity (microgravity by default)",
                        unit="m/s^2")
    walls: tuple = _f(list_of(WallSpec, 0, MAX_WALLS), default=(), doc="penalty walls")
    external_wrench: tuple = _f(sized("pose"), default=SpaceDefault((0.0,) * 3, (0.0,) * 6),
                                doc="F_o: other constant wrench on the object (world frame, about its CM)", unit="N, N m")
    controllers: dict = _f(mapping, default={}, doc="per-controller options, keyed by controller name")
    sensors: SensorSpec = _f(nested(SensorSpec), default=SpaceDefault(SensorSpec, SensorSpec), doc="measurement noise, bias and delay")
    model_error: ModelErrorSpec = _f(nested(ModelErrorSpec), default=ModelErrorSpec(), doc="the controllers' model error")
    #: the folder of the scenario file (URDF paths are relative to it); not a YAML key
    root: str = dataclasses.field(default=".", metadata={"internal": True})
    #: the controllers' model error on the arms' links (mass, rotational inertia), applied where the model is built
    #: (``controller_model_scenario``); not a YAML key
    link_scale: tuple = dataclasses.field(default=(1.0, 1.0), metadata={"internal": True})

    def __post_init__(self):
        check_grasp_assignment(self)
        ag = self.object.initial.at_grasp
        if ag is not None:
            types = {g.point: g.type for g in self.grasps}
            if ag not in types or types[ag] == "rcc":
                exact = sorted(p for p, t in types.items() if t != "rcc")
                raise _invalid("object.initial.at_grasp", f"must be a point held by a pivot or rigid grasp ({exact}), got {ag}")
            k = next(i for i, g in enumerate(self.grasps) if g.point == ag)
            if self.grasps[k].orientation is not None and (self.object.initial.orientation is not None or self.space == "planar"):
                where = "object.initial.orientation" if self.space == "spatial" else "object.initial.theta"
                raise _invalid(f"grasps.{k}.orientation", f"the object is placed at this grasp (object.initial.at_grasp): its "
                                                         f"orientation is {where}'s; leave this one out")
        check_histories(self)

    # ---------------------------------------------------------------
    @property
    def geometry(self):
        """The :class:`~micbench.scenario.space.Space` this scenario lives in (sizes, labels, rows)."""
        return SPACES[self.space]

    @property
    def grasp_of_arm(self) -> tuple:
        """``grasp_of_arm[i]`` is the :class:`GraspSpec` of arm ``i`` (0-based)."""
        by_arm = {g.arm: g for g in self.grasps}
        return tuple(by_arm[i + 1] for i in range(len(self.arms)))

    def urdf_path(self, arm) -> Path:
        """The URDF file of ``arm`` (an :class:`ArmSpec` of this scenario): a ``urdf`` resolved against the scenario's
        folder, or a ``robot``'s file in the installed example-robot-data (:func:`~micbench.scenario.robots.robot_urdf`).

        Raises
        ------
        ScenarioError
            A robot arm where example-robot-data is not installed, naming ``arms.<i>.robot`` and what to install.
        """
        if arm.robot is not None:
            i = next((k for k, a in enumerate(self.arms) if a is arm), None)
            if i is None:
                i = next((k for k, a in enumerate(self.arms) if a == arm), 0)
            return robot_urdf(arm.robot, source=self.name, field=f"arms.{i}.robot")
        p = Path(arm.urdf)
        return p if p.is_absolute() else Path(self.root) / p

    @property
    def stochastic(self):
        """Whether a run's numbers depend on the seed: noise on the sensors (the only random draws of a run)."""
        sn = self.sensors
        return bool(any(sn.pose_noise) or any(sn.rate_noise) or sn.wrench_noise)

    def controller_model_scenario(self):
        """This scenario as the controllers believe it: the inertias scaled by ``model_error``."""
        me = self.model_error
        if me.exact:
            return self
        inertia = self.object.inertia
        inertia = inertia * me.object_inertia if self.space == "planar" else tuple(i * me.object_inertia for i in inertia)
        obj = dataclasses.replace(self.object, mass=self.object.mass * me.object_mass, inertia=inertia)
        return dataclasses.replace(self, object=obj, link_scale=(me.link_mass, me.link_inertia))

    def with_overrides(self, *overrides) -> Scenario:
        """This scenario with ``key.path=value`` overrides applied, validated exactly as the loader validates a file.

        The same as ``micbench.load_scenario(path, overrides)`` (or ``--set``
        on the command line) for the file this scenario was loaded from:
        the overrides are applied in order to :meth:`to_document` (the
        fields as a file writes them) and the result is built by
        :func:`~micbench.scenario.scenario_from_dict` with this scenario's
        ``root``, so relative URDF paths resolve as before. Prefer it to
        :func:`dataclasses.replace`, which checks nothing.

        Parameters
        ----------
        *overrides : str
            ``"object.mass=6"``, ``"simulation.duration=2"``, ... (values
            parsed as YAML); or one list of them.

        Returns
        -------
        Scenario
            A new scenario; this one is unchanged.

        Raises
        ------
        ScenarioError
            One line naming the field and what is allowed (``object.mass:
            must be > 0, got -1``), as loading the file with the override
            says; also for an override that is not a ``key.path=value`` string.

        Examples
        --------
        >>> scn = load_scenario("impact").with_overrides("object.mass=6", "simulation.duration=2")  # doctest: +SKIP
        """
        # (the loader imports this module; imported when called: see the acyclic contract in pyproject.toml)
        from micbench.scenario.loading import scenario_from_dict  # noqa: PLC0415

        items = list(overrides[0]) if len(overrides) == 1 and isinstance(overrides[0], (list, tuple)) else list(overrides)
        for i, item in enumerate(items):
            if not isinstance(item, str):
                raise ScenarioError(f"must be a 'key.path=value' string, got {type(item).__name__} {item!r:.60}",
                                    source="Scenario.with_overrides", field=f"overrides entry {i}")
        data = apply_overrides(self.to_document(), items)
        return scenario_from_dict(data, source=f"scenario {self.name} (with_overrides)", root=self.root)

    def to_document(self) -> dict:
        """The scenario as a scenario file writes it: the fields of its space that are set, as plain data.

        Every field that applies in ``space`` (defaults included) and is not
        None, URDF paths as written (relative to ``root``); the internal
        fields left out. ``scenario_from_dict(s.to_document(), root=s.root)``
        equals ``s`` (``tests/test_notebook.py`` holds it for every shipped
        scenario). :meth:`to_dict` writes every field, the other space's too.
        """
        return _document(self, self.space)

    def to_dict(self) -> dict:
        """Plain-data form (lists and floats), as it would be written to YAML (the internal fields left out)."""
        data = _plain(dataclasses.asdict(self))
        for f in dataclasses.fields(self):
            if f.metadata.get("internal"):
                data.pop(f.name, None)
        return data

    def content_hash(self) -> str:
        """SHA-256 of the canonical, fully resolved scenario (after overrides): its values, not the files it names.

        A URDF arm enters by its path as written; the file's contents are
        :meth:`input_files`' (a run's inputs are both: the manifest records
        each). So the hash needs no file system, is the same wherever the
        scenario is loaded from, and cannot fail.
        """
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    def input_files(self) -> dict:
        """Every file a run of this scenario reads besides the scenario's own: ``{path: SHA-256 of its bytes}``.

        Today these are the URDF files of the URDF and robot arms, each once,
        in arm order, keyed by the path the plant opens (:meth:`urdf_path`:
        resolved against ``root``, the scenario file's folder, or a robot's
        file in example-robot-data). With
        :meth:`content_hash` they identify a run's input by content: a sweep
        point computed before a URDF file was edited is not taken as done.

        Returns
        -------
        dict of str to str
            Hex digests; empty for a scenario of DH or planar arms only.

        Raises
        ------
        ScenarioError
            Naming ``arms.<i>.urdf``: a file that is missing, not a regular
            file, larger than ``MAX_MODEL_BYTES`` or unreadable; naming
            ``arms.<i>.robot``: example-robot-data is not installed.
        """
        files = {}
        for i, arm in enumerate(self.arms):
            if arm.urdf is None and arm.robot is None:
                continue
            path = self.urdf_path(arm)
            if str(path) not in files:
                files[str(path)] = _file_digest(path, source=self.name, field=f"arms.{i}.{'urdf' if arm.robot is None else 'robot'}")
        return files


def _document(spec, space):
    """The fields of a spec dataclass that the loader reads in ``space`` and that are set (not None), as plain data."""
    out = {}
    for f in dataclasses.fields(spec):
        if "parse" not in f.metadata or space not in f.metadata["spaces"]:  # (no parser: internal, never read from YAML)
            continue
        value = getattr(spec, f.name)
        if value is not None:
            out[f.name] = _document_value(value, space)
    return out


def _document_value(value, space):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _document(value, space)
    if isinstance(value, dict):
        return {str(k): _document_value(v, space) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_document_value(v, space) for v in value]
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # (a numpy array or scalar: plain numbers for YAML)
        return value.tolist()
    return value


def _file_digest(path, *, source, field):
    """The SHA-256 hex digest of a model file's bytes, or a one-line :class:`ScenarioError` naming the field."""
    digest = hashlib.sha256()
    try:
        info = os.stat(path)
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(info.st_mode):  # (looked at before opening: opening a FIFO waits for a writer, a device never ends)
            raise ScenarioError(f"{str(path)!r} is not a regular file", source=source, field=field)
        if info.st_size > MAX_MODEL_BYTES:
            raise ScenarioError(f"{str(path)!r} is larger than {MAX_MODEL_BYTES} bytes; a model file this large is not one "
                                "micbench reads", source=source, field=field)
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except FileNotFoundError:
        raise ScenarioError(f"URDF file {str(path)!r} not found (paths are relative to the scenario file)", source=source,
                            field=field) from None
    except IsADirectoryError:
        raise ScenarioError(f"{str(path)!r} is a folder, not a URDF file", source=source, field=field) from None
    except OSError as exc:
        raise ScenarioError(f"URDF file {str(path)!r} cannot be read ({exc.strerror or type(exc).__name__})", source=source,
                            field=field) from None
    return digest.hexdigest()
