"""Scenarios: typed, frozen dataclasses loaded strictly from YAML.

A scenario carries every number of one experiment: the spacecraft base, the
arms (Table 1's format), the object, the grasps, the walls, the desired
trajectory, the target impedance, the contact-force estimator and the
simulation settings. Loading is strict: an unknown key, a wrong shape or a
non-physical value raises :class:`~micbench.errors.ScenarioError` whose
one-line message names the file, the field and what is allowed.

Overrides (``--set object.mass=6``) are applied to the raw YAML tree before
validation; values are parsed with :func:`yaml.safe_load`, never ``eval``.

Planar convention: positions are ``(x, y)``, poses ``(x, y, theta)`` with
``theta`` counter-clockwise from +x, wrenches ``(f_x, f_y, n_z)``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, ClassVar

from micbench.scenario.fields import (
    MAX_ARMS,
    MAX_CONTROL_RATE,
    MAX_LINKS,
    MAX_POINTS,
    MAX_SAMPLES,
    MAX_SUBSTEPS,
    MAX_WALLS,
    _f,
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

__all__ = ["LinkSpec", "ArmSpec", "BaseSpec", "ObjectSpec", "SegmentSpec", "BushingSpec", "FlexibleSpec", "ObjectInitialSpec",
           "GraspSpec", "WallSpec", "TrajectorySpec", "ImpedanceSpec", "EstimatorSpec", "SensorSpec", "ModelErrorSpec",
           "SimulationSpec", "Scenario"]


# --------------------------------------------------------------------------
# the scenario's parts
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkSpec:
    """One link of an arm, in Table 1's format (planar: lengths along the link)."""

    length: float = _f(positive, doc="joint-to-joint length", unit="m")
    com: float = _f(nonnegative, doc="distance of the centre of mass from the proximal joint, along the link", unit="m")
    mass: float = _f(positive, doc="link mass", unit="kg")
    inertia: float = _f(positive, doc="moment of inertia about the centre of mass", unit="kg m^2")
    torque_limit: float = _f(positive, doc="joint torque limit (commands are clipped)", unit="N m")


@dataclass(frozen=True)
class ArmSpec:
    """An arm: a chain of revolute joints mounted on the base."""

    links: tuple = _f(list_of(LinkSpec, 1, MAX_LINKS), doc="links from the base outward")
    q0: tuple = _f(vector(None, max_length=MAX_LINKS), doc="initial joint angles (q1 from the mount's x axis, then relative)", unit="rad")
    mount: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="joint 1 pose on the base (x, y, angle)", unit="m, rad")
    qd0: tuple | None = _f(optional(vector(None, max_length=MAX_LINKS)), default=None, doc="initial joint rates (default zero)", unit="rad/s")
    name: str | None = _f(optional(text), default=None, doc="label used in tables")

    def __post_init__(self):
        n = len(self.links)
        if len(self.q0) != n:
            raise _invalid("q0", f"must have one angle per link ({n}), got {len(self.q0)}")
        if self.qd0 is None:
            object.__setattr__(self, "qd0", (0.0,) * n)
        elif len(self.qd0) != n:
            raise _invalid("qd0", f"must have one rate per link ({n}), got {len(self.qd0)}")


@dataclass(frozen=True)
class BaseSpec:
    """The spacecraft base."""

    mode: str = _f(choice("fixed", "free_flying", "free_floating"), doc="fixed, free_flying (actuated base wrench) or free_floating (no base actuation)")
    mass: float = _f(positive, default=500.0, doc="base mass", unit="kg")
    inertia: float = _f(positive, default=100.0, doc="base moment of inertia about its centre of mass", unit="kg m^2")
    pose: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="initial pose of the base centre of mass (x, y, theta)", unit="m, rad")
    velocity: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="initial base velocity (vx, vy, omega)", unit="m/s, rad/s")
    force_limit: float = _f(positive, default=200.0, doc="free_flying: thruster force limit per axis", unit="N")
    torque_limit: float = _f(positive, default=100.0, doc="free_flying: base torque limit", unit="N m")
    desired_pose: tuple | None = _f(optional(vector(3)), default=None, doc="free_flying: the pose the controllers hold (default: the initial pose)", unit="m, rad")


@dataclass(frozen=True)
class ObjectInitialSpec:
    """Where the object starts: attached at a grasp, or at an explicit pose."""

    at_grasp: int | None = _f(optional(integer), default=None, doc="place the object so this grasp (1-based) closes exactly")
    pose: tuple | None = _f(optional(vector(3)), default=None, doc="explicit pose (x_G, y_G, theta)", unit="m, rad")
    theta: float = _f(real, default=0.0, doc="initial orientation when placed at a grasp", unit="rad")
    velocity: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="initial object rate", unit="m/s, rad/s")

    def __post_init__(self):
        if (self.at_grasp is None) == (self.pose is None):
            raise _invalid("at_grasp", "give exactly one of object.initial.at_grasp or object.initial.pose")


@dataclass(frozen=True)
class SegmentSpec:
    """One rigid segment of a flexible object."""

    mass: float = _f(positive, doc="segment mass", unit="kg")
    inertia: float = _f(positive, doc="moment of inertia about the segment's CM", unit="kg m^2")
    com: tuple = _f(vector(2), doc="the segment's CM in the object frame, at rest", unit="m")


@dataclass(frozen=True)
class BushingSpec:
    """A planar bushing joining segment i to segment i + 1 (in list order).

    Its translational spring acts on the separation of the two attachment
    points (coincident at rest), expressed in segment i's frame (axial: its
    x axis, lateral: its y axis); the bending spring on the relative angle.
    """

    point: tuple = _f(vector(2), doc="the joint in the object frame, at rest", unit="m")
    stiffness: tuple = _f(vector(3, nonnegative), doc="axial, lateral, bending", unit="N/m, N/m, N m/rad")
    damping: tuple = _f(vector(3, nonnegative), default=(0.0, 0.0, 0.0), doc="axial, lateral, bending", unit="N s/m, N s/m, N m s/rad")


@dataclass(frozen=True)
class FlexibleSpec:
    """A flexible object: rigid segments joined by bushings; the controllers keep the rigid model."""

    segments: tuple = _f(list_of(SegmentSpec, 2, MAX_POINTS), doc="the segments, in order")
    bushings: tuple = _f(list_of(BushingSpec, 1, MAX_POINTS), doc="one per consecutive pair of segments")
    grasp_segments: tuple = _f(vector(None, integer, "segment numbers", MAX_POINTS), doc="the segment (1-based) each grasp point is on")
    measured_pose: str = _f(choice("composite", "segment"), default="composite",
                            doc="what the controllers' sensors see: composite (the composite CM and the angle of the line "
                                "through the first and last grasp points, as a marker-tracking camera would) or segment")
    measured_segment: int = _f(integer, default=1, doc="segment: which segment's pose is measured (1-based)")

    def __post_init__(self):
        check_segments(self)


@dataclass(frozen=True)
class ObjectSpec:
    """The held object: a rigid body with grasp points in its own frame."""

    mass: float = _f(positive, doc="object mass m", unit="kg")
    inertia: float = _f(positive, doc="moment of inertia I_G about the centre of mass", unit="kg m^2")
    grasp_points: tuple = _f(vector(None, vector(2), "points [x, y]", MAX_POINTS), doc="grasp points r_e^0 in the object frame", unit="m")
    initial: ObjectInitialSpec = _f(nested(ObjectInitialSpec), doc="initial placement")
    rotor_momentum: tuple = _f(vector(3), default=(0.0, 0.0, 0.0),
                               doc="spin angular momentum h of an internal rotor, object frame (x, y, z)", unit="N m s")
    flexible: FlexibleSpec | None = _f(optional(nested(FlexibleSpec)), default=None,
                                       doc="segments and bushings (default: one rigid body)")

    def __post_init__(self):
        if not self.grasp_points:
            raise _invalid("grasp_points", "must list at least one point [x, y]")
        flex = self.flexible
        if flex is None:
            return
        if len(flex.grasp_segments) != len(self.grasp_points):
            raise _invalid("flexible.grasp_segments", f"must give a segment for each of the {len(self.grasp_points)} grasp points")
        if any(self.rotor_momentum):
            raise _invalid("rotor_momentum", "is not supported on a flexible object (put the rotor in a rigid one)")
        # the controllers' rigid model is the composite body: it must be this one
        m = sum(sg.mass for sg in flex.segments)
        cx = sum(sg.mass * sg.com[0] for sg in flex.segments) / m
        cy = sum(sg.mass * sg.com[1] for sg in flex.segments) / m
        inertia = sum(sg.inertia + sg.mass * ((sg.com[0] - cx) ** 2 + (sg.com[1] - cy) ** 2) for sg in flex.segments)
        if math.hypot(cx, cy) > 1e-9:
            raise _invalid("flexible.segments", f"the composite CM must be the object frame's origin; it is at ({cx:.6g}, {cy:.6g})")
        if abs(m - self.mass) > 1e-9 * m or abs(inertia - self.inertia) > 1e-9 * inertia:
            raise _invalid("mass", f"mass and inertia must be the segments' composite values (the controllers' rigid model): "
                                   f"mass {m:.10g} kg, inertia {inertia:.10g} kg m^2; got {self.mass:g} and {self.inertia:g}")


@dataclass(frozen=True)
class GraspSpec:
    """How an arm's end-effector holds a grasp point."""

    arm: int = _f(integer, doc="arm number (1-based)")
    point: int = _f(integer, doc="grasp point number (1-based)")
    type: str = _f(choice("pivot", "rigid", "rcc"), doc="pivot (force only, exact), rigid (weld, exact) or rcc (spring-damper, force only)")
    stiffness: tuple | None = _f(optional(vector(2, nonnegative)), default=None, doc="rcc: K_e diagonal", unit="N/m")
    damping: tuple | None = _f(optional(vector(2, nonnegative)), default=None, doc="rcc: B_e diagonal", unit="N s/m")
    rest_offset: Any = _f(lambda v: v if v == "initial" else vector(2)(v), default="initial",
                          doc="rcc: rest offset d0 = p_E - p_g (inertial, at t = 0), or 'initial' for tension-free at t = 0", unit="m")
    compliance_frame: str | None = _f(optional(choice("end_effector", "inertial")), default=None,
                                      doc="rcc: end_effector (the compliance centre is fixed in the end-effector frame and the force "
                                          "passes through one point: energy and angular momentum conserved) or inertial (the spec's "
                                          "f = K (p_E - p_g - d0) with d0 fixed in the inertial frame: energy conserved, angular "
                                          "momentum not); default end_effector")

    def __post_init__(self):
        if self.type == "rcc":
            for name in ("stiffness", "damping"):
                if getattr(self, name) is None:
                    raise _invalid(name, "is required for an rcc grasp (two numbers, diagonal)")
            if self.compliance_frame is None:
                object.__setattr__(self, "compliance_frame", "end_effector")
        else:
            for name in ("stiffness", "damping", "compliance_frame"):
                if getattr(self, name) is not None:
                    raise _invalid(name, f"applies to rcc grasps only, not {self.type}")


@dataclass(frozen=True)
class WallSpec:
    """A unilateral penalty wall (a line in the plane)."""

    point: tuple = _f(vector(2), doc="a point on the wall", unit="m")
    normal: tuple = _f(vector(2), doc="normal pointing from the wall into free space")
    stiffness: float = _f(positive, doc="penalty stiffness k_w", unit="N/m")
    contact_points: tuple = _f(vector(None, vector(2), "points [x, y]", MAX_POINTS), doc="object-frame points that can touch the wall", unit="m")
    damping: float = _f(nonnegative, default=0.0, doc="penalty damping (acts only while in contact, never pulls)", unit="N s/m")
    name: str = _f(text, default="wall", doc="label")

    def __post_init__(self):
        norm = math.hypot(*self.normal)
        if norm < 1e-12:
            raise _invalid("normal", "must be a non-zero vector")
        object.__setattr__(self, "normal", tuple(c / norm for c in self.normal))
        if not self.contact_points:
            raise _invalid("contact_points", "must list at least one object point [x, y]")


@dataclass(frozen=True)
class TrajectorySpec:
    """Desired object motion.

    ``exponential``: x_des(t) = final + (start - final) exp(-t / time_constant).
    ``quadratic``: x_des(t) = start + velocity t + acceleration t^2 / 2.
    """

    start: tuple = _f(vector(3), doc="x_des(0): (x_G, y_G, theta)", unit="m, rad")
    type: str = _f(choice("exponential", "quadratic"), default="exponential", doc="trajectory family")
    final: tuple | None = _f(optional(vector(3)), default=None, doc="exponential: x_des(infinity)", unit="m, rad")
    time_constant: float | None = _f(optional(positive), default=None, doc="exponential: time constant", unit="s")
    velocity: tuple | None = _f(optional(vector(3)), default=None, doc="quadratic: xd_des(0)", unit="m/s, rad/s")
    acceleration: tuple | None = _f(optional(vector(3)), default=None, doc="quadratic: constant xdd_des", unit="m/s^2, rad/s^2")

    def __post_init__(self):
        check_trajectory_family(self)


@dataclass(frozen=True)
class ImpedanceSpec:
    """Target impedance M_d edd + K_d ed + K_p e + F = 0, for the object and each body alike (diagonals)."""

    M_d: tuple = _f(vector(3, positive), doc="desired mass diagonal (x, y, theta)", unit="kg, kg m^2")
    K_d: tuple = _f(vector(3, nonnegative), doc="damping diagonal", unit="N s/m, N m s/rad")
    K_p: tuple = _f(vector(3, nonnegative), doc="stiffness diagonal", unit="N/m, N m/rad")


@dataclass(frozen=True)
class EstimatorSpec:
    """The contact-force estimator (Eq. 13-14)."""

    type: str = _f(choice("finite_difference", "low_pass", "exact"), doc="finite_difference, low_pass (finite difference + first-order filter) or exact (truth)")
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

    pose_noise: tuple = _f(vector(3, nonnegative), default=(0.0, 0.0, 0.0), doc="object pose noise std (x, y, theta)", unit="m, m, rad")
    pose_bias: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="object pose bias", unit="m, m, rad")
    rate_noise: tuple = _f(vector(3, nonnegative), default=(0.0, 0.0, 0.0), doc="object rate noise std", unit="m/s, m/s, rad/s")
    wrench_noise: float = _f(nonnegative, default=0.0, doc="wrist force noise std, each component", unit="N (N m for moments)")
    wrench_bias: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="wrist force bias (f_x, f_y, n_z; n_z for rigid grasps only)", unit="N, N, N m")
    delay: float = _f(nonnegative, default=0.0, doc="measurement delay, a whole number of control periods", unit="s")


@dataclass(frozen=True)
class ModelErrorSpec:
    """How far the controllers' model is from the plant: factors on the modelled inertias (1 = exact)."""

    object_mass: float = _f(positive, default=1.0, doc="factor on the object mass in the controllers' model")
    object_inertia: float = _f(positive, default=1.0, doc="factor on the object moment of inertia")
    link_mass: float = _f(positive, default=1.0, doc="factor on every arm link's mass")
    link_inertia: float = _f(positive, default=1.0, doc="factor on every arm link's moment of inertia")

    @property
    def exact(self):
        return (self.object_mass, self.object_inertia, self.link_mass, self.link_inertia) == (1.0, 1.0, 1.0, 1.0)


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


@dataclass(frozen=True)
class Scenario:
    """One experiment, every number explicit.

    Build with :func:`load_scenario` (from YAML, strict) or
    :func:`scenario_from_dict`; change with :func:`dataclasses.replace` or
    overrides.
    """

    name: str = _f(path_component, doc="short name: the results folder (letters, digits, . _ -)")
    base: BaseSpec = _f(nested(BaseSpec), doc="spacecraft base")
    arms: tuple = _f(list_of(ArmSpec, 1, MAX_ARMS), doc="the arms, arm 1 first")
    object: ObjectSpec = _f(nested(ObjectSpec), doc="the held object")
    grasps: tuple = _f(list_of(GraspSpec, 1, MAX_ARMS), doc="one grasp per arm")
    trajectory: TrajectorySpec = _f(nested(TrajectorySpec), doc="desired object motion")
    impedance: ImpedanceSpec = _f(nested(ImpedanceSpec), doc="target impedance")
    estimator: EstimatorSpec = _f(nested(EstimatorSpec), doc="contact-force estimator")
    simulation: SimulationSpec = _f(nested(SimulationSpec), doc="sampling and integration")
    description: str = _f(text, default="", doc="what the scenario tests")
    seed: int = _f(nonnegative_integer, default=0, doc="random seed (noise, sampling); same seed, same numbers")
    gravity: tuple = _f(vector(2), default=(0.0, 0.0), doc="gravity (microgravity by default)", unit="m/s^2")
    walls: tuple = _f(list_of(WallSpec, 0, MAX_WALLS), default=(), doc="penalty walls")
    external_wrench: tuple = _f(vector(3), default=(0.0, 0.0, 0.0), doc="F_o: other constant wrench on the object", unit="N, N m")
    controllers: dict = _f(mapping, default={}, doc="per-controller options, keyed by controller name")
    sensors: SensorSpec = _f(nested(SensorSpec), default=SensorSpec(), doc="measurement noise, bias and delay")
    model_error: ModelErrorSpec = _f(nested(ModelErrorSpec), default=ModelErrorSpec(), doc="the controllers' model error")
    #: planar (this schema) or spatial (:class:`~micbench.spatial_scenario.SpatialScenario`)
    space: ClassVar[str] = "planar"

    def __post_init__(self):
        check_grasp_assignment(self)
        ag = self.object.initial.at_grasp
        if ag is not None:
            types = {g.point: g.type for g in self.grasps}
            if ag not in types or types[ag] == "rcc":
                exact = sorted(p for p, t in types.items() if t != "rcc")
                raise _invalid("object.initial.at_grasp", f"must be a point held by a pivot or rigid grasp ({exact}), got {ag}")
        check_histories(self)

    # ---------------------------------------------------------------
    @property
    def grasp_of_arm(self) -> tuple:
        """``grasp_of_arm[i]`` is the :class:`GraspSpec` of arm ``i`` (0-based)."""
        by_arm = {g.arm: g for g in self.grasps}
        return tuple(by_arm[i + 1] for i in range(len(self.arms)))

    def controller_model_scenario(self):
        """This scenario as the controllers believe it: the inertias scaled by ``model_error``."""
        me = self.model_error
        if me.exact:
            return self
        arms = tuple(dataclasses.replace(a, links=tuple(dataclasses.replace(k, mass=k.mass * me.link_mass, inertia=k.inertia * me.link_inertia)
                                                          for k in a.links)) for a in self.arms)
        obj = dataclasses.replace(self.object, mass=self.object.mass * me.object_mass, inertia=self.object.inertia * me.object_inertia)
        return dataclasses.replace(self, arms=arms, object=obj)

    def to_dict(self) -> dict:
        """Plain-data form (lists and floats), as it would be written to YAML."""
        return _plain(dataclasses.asdict(self))

    def content_hash(self) -> str:
        """SHA-256 of the canonical, fully resolved scenario (after overrides)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()
