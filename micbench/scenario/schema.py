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
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

from micbench.errors import ScenarioError, one_line, shown

__all__ = [
    "LinkSpec",
    "ArmSpec",
    "BaseSpec",
    "ObjectSpec",
    "SegmentSpec",
    "BushingSpec",
    "FlexibleSpec",
    "ObjectInitialSpec",
    "GraspSpec",
    "WallSpec",
    "TrajectorySpec",
    "ImpedanceSpec",
    "EstimatorSpec",
    "SensorSpec",
    "ModelErrorSpec",
    "SimulationSpec",
    "Scenario",
    "load_scenario",
    "ScenarioFile",
    "read_yaml",
    "read_text_file",
    "scenario_from_dict",
    "apply_overrides",
    "parse_override",
]


class _Invalid(Exception):
    """Raised by a field parser; the loader adds the file and the field path."""


# --------------------------------------------------------------------------
# field parsers: each takes the raw YAML value and returns the typed value
# --------------------------------------------------------------------------
#: the largest size of any number in a scenario (SI units)
MAX_MAGNITUDE = 1e12
#: the smallest value of a strictly positive quantity (a mass, a rate, a step, a time constant): with
#: MAX_MAGNITUDE it keeps every ratio and product of two of them (a sample count, a frequency) finite
MIN_POSITIVE = 1e-12
#: the largest integer (a seed, an index)
MAX_INTEGER = 2**63 - 1
#: bounds on the input's size, so that no file or override makes a run take minutes or memory before it fails
MAX_FILE_BYTES = 1_000_000  # a scenario file (the shipped ones are about 3 kB)
MAX_DEPTH = 32  # nesting of mappings and lists
MAX_VALUES = 100_000  # values in the whole tree, aliases expanded
MAX_LIST = 1000  # entries of any list not bounded more tightly below
MAX_TEXT = 10_000  # characters of any string
MAX_ARMS = 16
MAX_LINKS = 64  # joints per arm
MAX_POINTS = 64  # grasp points, a wall's contact points, a flexible object's segments
MAX_WALLS = 64
#: a scenario's name becomes a folder of results/: one safe path component
NAME_PATTERN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,99}$")
#: limits that keep a run's memory bounded (the logged samples, the estimator's and the delay line's history)
MAX_CONTROL_RATE = 1e5  # Hz
MAX_SUBSTEPS = 1000  # integration steps per control period
MAX_SAMPLES = 1e7  # control samples per run
MAX_HISTORY = 1.0  # s: estimator spacing and sensor delay

_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _number(value, what="a number"):
    # PyYAML follows YAML 1.1, which reads 2e4 or 2.0e4 (no exponent sign)
    # as text; accept such literals as the numbers a researcher meant.
    if isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Invalid(f"must be {what}, got {shown(value)}")
    if isinstance(value, int) and abs(value) > MAX_MAGNITUDE:  # (float() of a 400-digit integer overflows)
        raise _Invalid(f"must be {what} of size at most {MAX_MAGNITUDE:g}, got {shown(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise _Invalid(f"must be {what} (finite), got {shown(value)}")
    if abs(value) > MAX_MAGNITUDE:  # beyond anything physical here; squares would overflow downstream
        raise _Invalid(f"must be {what} of size at most {MAX_MAGNITUDE:g}, got {shown(value)}")
    return value


def real(value):
    return _number(value)


def positive(value):
    v = _number(value, "a positive number")
    if v <= 0:
        raise _Invalid(f"must be a positive number, got {shown(value)}")
    if v < MIN_POSITIVE:  # a denormal step or rate would make the derived counts infinite
        raise _Invalid(f"must be a positive number of at least {MIN_POSITIVE:g}, got {shown(value)}")
    return v


def nonnegative(value):
    v = _number(value, "a number >= 0")
    if v < 0:
        raise _Invalid(f"must be a number >= 0, got {shown(value)}")
    return v


def integer(value):
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Invalid(f"must be an integer, got {shown(value)}")
    if abs(value) > MAX_INTEGER:
        raise _Invalid(f"must be an integer of size at most 2**63 - 1, got {shown(value)}")
    return value


def nonnegative_integer(value):
    value = integer(value)
    if value < 0:
        raise _Invalid(f"must be an integer >= 0, got {shown(value)}")
    return value


def text(value):
    if not isinstance(value, str):
        raise _Invalid(f"must be a string, got {shown(value)}")
    if len(value) > MAX_TEXT:
        raise _Invalid(f"must be a string of at most {MAX_TEXT} characters, got {len(value)}")
    return value


def path_component(value):
    """A name that becomes one folder of a results path: letters, digits, ``.``, ``_`` and ``-``, not hidden."""
    value = text(value)
    if not NAME_PATTERN.match(value):
        raise _Invalid("must be 1 to 100 letters, digits, '.', '_' or '-', not starting with '.' or '-' (it names the "
                       f"results folder), got {shown(value)}")
    return value


def choice(*options):
    def parse(value):
        if value not in options:
            raise _Invalid(f"must be one of {', '.join(map(str, options))}; got {shown(value)}")
        return value

    parse.options = options
    return parse


def vector(length, element=real, what="numbers", max_length=MAX_LIST):
    def parse(value):
        if isinstance(value, (int, float)) and not isinstance(value, bool) and length is None:
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise _Invalid(f"must be a list of {length or 'any number of'} {what}, got {shown(value)}")
        if length is None and len(value) > max_length:
            raise _Invalid(f"must be a list of at most {max_length} {what}, got {len(value)}")
        if length is not None and len(value) != length:
            raise _Invalid(f"must be a list of {length} {what}, got {len(value)}: {shown(value)}")
        out = []
        for i, v in enumerate(value):
            try:
                out.append(element(v))
            except _Invalid as exc:
                raise _Invalid(f"entry {i}: {exc}") from None
        return tuple(out)

    return parse


def optional(parser):
    def parse(value):
        return None if value is None else parser(value)

    return parse


def nested(cls):
    def parse(value):
        return _build(cls, value)

    return parse


def list_of(cls, min_length=0, max_length=MAX_LIST):
    def parse(value):
        if not isinstance(value, list):
            raise _Invalid(f"must be a list of mappings, got {shown(value)}")
        if len(value) < min_length:
            raise _Invalid(f"must have at least {min_length} entries, got {len(value)}")
        if len(value) > max_length:
            raise _Invalid(f"must have at most {max_length} entries, got {len(value)}")
        out = []
        for i, v in enumerate(value):
            try:
                out.append(_build(cls, v))
            except _FieldInvalid as exc:
                raise _FieldInvalid(f"{i}.{exc.path}", exc.message) from None
            except _Invalid as exc:
                raise _FieldInvalid(str(i), str(exc)) from None
        return tuple(out)

    return parse


def mapping(value):
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise _Invalid(f"must be a mapping, got {shown(value)}")
    return dict(value)


class _FieldInvalid(Exception):
    def __init__(self, path, message):
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message


def _f(parser: Callable, default=dataclasses.MISSING, doc: str = "", unit: str = ""):
    """A scenario field: its parser, default, one-line meaning and unit."""
    kwargs = {"metadata": {"parse": parser, "doc": doc, "unit": unit}}
    if default is not dataclasses.MISSING:
        if isinstance(default, (list, dict)):
            kwargs["default_factory"] = lambda d=default: type(d)(d)
        else:
            kwargs["default"] = default
    return field(**kwargs)


def _build(cls, data):
    """Build dataclass ``cls`` from a YAML mapping, strictly."""
    if not isinstance(data, dict):
        raise _Invalid(f"must be a mapping with keys {', '.join(f.name for f in dataclasses.fields(cls) if 'parse' in f.metadata)}; got {shown(data)}")
    # (fields without a parser are internal: set by the loader, never read from YAML)
    fields = {f.name: f for f in dataclasses.fields(cls) if "parse" in f.metadata}
    for key in data:
        if key not in fields:
            close = [n for n in fields if _similar(str(key), n)]
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            name = one_line(key, 60) if str(key).isprintable() and str(key).strip() else shown(key)  # the message stays one line
            raise _FieldInvalid(name, f"unknown key{hint}; allowed: {', '.join(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise _FieldInvalid(name, f"is required ({f.metadata.get('doc', '')})".replace(" ()", ""))
            continue
        try:
            kwargs[name] = f.metadata["parse"](data[name])
        except _FieldInvalid as exc:
            raise _FieldInvalid(f"{name}.{exc.path}", exc.message) from None
        except _Invalid as exc:
            raise _FieldInvalid(name, str(exc)) from None
    try:
        return cls(**kwargs)
    except _FieldInvalid:
        raise
    except _Invalid as exc:  # a cross-field check in __post_init__
        raise _FieldInvalid(getattr(exc, "path", "?"), str(exc)) from None


def _similar(a, b):
    a, b = a.lower(), b.lower()
    if a == b:
        return True
    if abs(len(a) - len(b)) > 2:
        return False
    # one edit or a transposition apart, or same letters
    return sorted(a) == sorted(b) or sum(x != y for x, y in zip(a, b)) <= 1 and abs(len(a) - len(b)) <= 1


def _invalid(path, message):
    exc = _Invalid(message)
    exc.path = path
    return exc


# --------------------------------------------------------------------------
# cross-field checks shared by the planar and the spatial schema
# --------------------------------------------------------------------------
def check_segments(flex):
    """A flexible object's segments, bushings and grasp and measured segment numbers agree."""
    n = len(flex.segments)
    if len(flex.bushings) != n - 1:
        raise _invalid("bushings", f"must have {n - 1} entries (one per consecutive pair of {n} segments), got {len(flex.bushings)}")
    for i, k in enumerate(flex.grasp_segments):
        if not 1 <= k <= n:
            raise _invalid(f"grasp_segments.{i}", f"must be a segment number 1..{n}, got {k}")
    if not 1 <= flex.measured_segment <= n:
        raise _invalid("measured_segment", f"must be a segment number 1..{n}, got {flex.measured_segment}")


def check_trajectory_family(traj):
    """A trajectory has exactly the fields of its type."""
    needs = {"exponential": ("final", "time_constant"), "quadratic": ("velocity", "acceleration")}
    for kind, names in needs.items():
        for name in names:
            given = getattr(traj, name) is not None
            if kind == traj.type and not given:
                raise _invalid(name, f"is required for a {kind} trajectory")
            if kind != traj.type and given:
                raise _invalid(name, f"applies to {kind} trajectories only, not {traj.type}")


def check_grasp_assignment(scenario):
    """Every arm holds exactly one grasp point, and no point is held twice."""
    n_arms = len(scenario.arms)
    n_points = len(scenario.object.grasp_points)
    seen_arms, seen_points = set(), set()
    for i, g in enumerate(scenario.grasps):
        if not 1 <= g.arm <= n_arms:
            raise _invalid(f"grasps.{i}.arm", f"must be an arm number 1..{n_arms}, got {g.arm}")
        if not 1 <= g.point <= n_points:
            raise _invalid(f"grasps.{i}.point", f"must be a grasp point number 1..{n_points}, got {g.point}")
        if g.arm in seen_arms:
            raise _invalid(f"grasps.{i}.arm", f"arm {g.arm} already holds a grasp point; each arm holds one")
        if g.point in seen_points:
            raise _invalid(f"grasps.{i}.point", f"grasp point {g.point} is already held")
        seen_arms.add(g.arm)
        seen_points.add(g.point)
    if seen_arms != set(range(1, n_arms + 1)):
        missing = sorted(set(range(1, n_arms + 1)) - seen_arms)
        raise _invalid("grasps", f"every arm must hold a grasp point; arm(s) {missing} hold none")


def check_histories(scenario):
    """The sensor delay and the estimator's spacing: bounded, and whole numbers of control periods."""
    sensors, estimator, sim = scenario.sensors, scenario.estimator, scenario.simulation
    if sensors.delay > MAX_HISTORY:
        raise _invalid("sensors.delay", f"must be at most {MAX_HISTORY:g} s, got {sensors.delay:g} s")
    if estimator.type != "exact" and estimator.dt > MAX_HISTORY:
        raise _invalid("estimator.dt", f"must be at most {MAX_HISTORY:g} s (an acceleration from samples further apart "
                                       f"is no estimate), got {estimator.dt:g} s")
    d = sensors.delay * sim.control_rate
    if abs(d - round(d)) > 1e-6:
        raise _invalid("sensors.delay", f"must be a whole number of control periods ({sim.control_period:g} s), got {sensors.delay:g} s")
    if estimator.type != "exact":
        ratio = estimator.dt * sim.control_rate
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise _invalid("estimator.dt", f"must be a whole number of control periods ({sim.control_period:g} s), got {estimator.dt:g} s")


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


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


# --------------------------------------------------------------------------
# loading and overrides
# --------------------------------------------------------------------------
def scenario_from_dict(data: dict, *, source: str = "<dict>", root=".") -> Scenario:
    """Build a :class:`Scenario` (or, with ``space: spatial``, a
    :class:`~micbench.spatial_scenario.SpatialScenario`) from a raw mapping, strictly.

    ``root`` is the folder that relative paths in a spatial scenario (URDF
    files) are resolved against.

    Raises
    ------
    ScenarioError
        With ``source`` and the dotted field path, on any invalid entry.
    """
    if isinstance(data, dict) and "space" in data:
        space = data["space"]
        if space == "spatial":
            from micbench.scenario.spatial import SpatialScenario

            scn = build_spec(SpatialScenario, data, source=source)
            return dataclasses.replace(scn, root=str(root))
        if space != "planar":
            raise ScenarioError(f"must be planar or spatial, got {shown(space)}", source=source, field="space")
        data = {k: v for k, v in data.items() if k != "space"}
    return build_spec(Scenario, data, source=source)


def build_spec(cls, data, *, source):
    """Build the typed dataclass ``cls`` (fields made with this module's parsers) from a mapping, strictly.

    Raises
    ------
    ScenarioError
        With ``source`` and the dotted field path, on any invalid entry.
    """
    try:
        return _build(cls, data)
    except _FieldInvalid as exc:
        raise ScenarioError(exc.message, source=source, field=exc.path) from None
    except _Invalid as exc:
        raise ScenarioError(str(exc), source=source, field=getattr(exc, "path", None)) from None


def parse_override(text_: str) -> tuple[list, Any]:
    """Split ``"a.b.0.c=value"`` into a key path and a value read as YAML (:func:`read_yaml`)."""
    if "=" not in text_:
        raise ScenarioError("an override must look like key.path=value (e.g. object.mass=6)", source="--set", field=text_)
    key, _, raw = text_.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ScenarioError("the key path is empty or has an empty part", source="--set", field=text_)
    value = read_yaml(raw, source="--set", field=key) if raw.strip() else None
    path = [int(p) if p.lstrip("-").isdigit() else p for p in key.split(".")]
    return path, value


def apply_overrides(data: dict, overrides) -> dict:
    """Return a deep copy of ``data`` with each ``key.path=value`` override applied, in order."""
    import copy

    data = copy.deepcopy(data)
    for item in overrides:
        path, value = parse_override(item)
        node = data
        for depth, part in enumerate(path[:-1]):
            where = ".".join(map(str, path[: depth + 1]))
            if isinstance(node, dict):
                if part not in node or node[part] is None:
                    node[part] = {}
                node = node[part]
            elif isinstance(node, list) and isinstance(part, int):
                if not -len(node) <= part < len(node):
                    raise ScenarioError(f"index {part} is out of range (the list has {len(node)} entries)", source="--set", field=where)
                node = node[part]
            else:
                raise ScenarioError(f"cannot index {type(node).__name__} with {shown(part)}", source="--set", field=where)
        last = path[-1]
        if isinstance(node, dict):
            node[last] = value
        elif isinstance(node, list) and isinstance(last, int) and -len(node) <= last < len(node):
            node[last] = value
        else:
            raise ScenarioError(f"cannot set {shown(last)} here", source="--set", field=".".join(map(str, path)))
    return data


def load_scenario(path, overrides=()) -> Scenario:
    """Load a scenario YAML file strictly, applying ``key=value`` overrides.

    Parameters
    ----------
    path : str or Path
        The YAML file.
    overrides : sequence of str
        ``"key.path=value"`` items, applied in order after the file.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line naming the file, the field and what is allowed.
    """
    return ScenarioFile(path).load(overrides)


class ScenarioFile:
    """A scenario file read and parsed once, from which :meth:`load` builds the scenario under any overrides.

    A sweep checks every point's scenario before its first run; this reads
    the file once for all of them.

    Raises
    ------
    ScenarioError
        The file cannot be read, is not UTF-8 YAML, or is not a mapping.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.source = str(self.path)
        self.text = read_text_file(self.path)
        data = read_yaml(self.text, source=self.source)
        if not isinstance(data, dict):
            raise ScenarioError("must be a YAML mapping of scenario fields", source=self.source)
        # the file's stem names the results folder unless the file names it: made a safe path component
        data.setdefault("name", re.sub(r"[^A-Za-z0-9._-]+", "_", self.path.stem).lstrip(".-") or "scenario")
        self.data = data

    def load(self, overrides=()) -> Scenario:
        """The scenario with ``key=value`` overrides applied in order (see :func:`load_scenario`)."""
        data = apply_overrides(self.data, overrides)
        overridden = [parse_override(o)[0] for o in overrides]
        source = f"{self.source} (with --set)" if overrides else self.source
        try:
            return scenario_from_dict(data, source=source, root=self.path.parent)
        except ScenarioError as exc:
            line = _line_of(self.text, exc.field) if exc.field else None
            touched = exc.field and any(".".join(map(str, p)).startswith(exc.field) or exc.field.startswith(".".join(map(str, p)))
                                        for p in overridden)
            if line is None or touched:  # an override's value has no line in the file
                raise
            raise ScenarioError(exc.reason, source=f"{source}: line {line}", field=exc.field) from None


def read_text_file(path, *, what="file", max_bytes=MAX_FILE_BYTES):
    """The text of a UTF-8 input file, or a one-line :class:`ScenarioError` naming it.

    Refuses a missing or unreadable file, one larger than ``max_bytes``, and
    one that is not UTF-8 text (Latin-1, UTF-16, binary), saying where.
    """
    source = str(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise ScenarioError(f"{what} not found", source=source) from None
    except IsADirectoryError:
        raise ScenarioError(f"is a folder, not a {what}", source=source) from None
    except OSError as exc:
        raise ScenarioError(f"cannot read ({exc.strerror})", source=source) from None
    if len(raw) > max_bytes:
        raise ScenarioError(f"is larger than {max_bytes} bytes; a {what} this large is not one micbench reads", source=source)
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ScenarioError("is UTF-16 text; save it as UTF-8", source=source)
    if b"\x00" in raw:
        raise ScenarioError(f"is a binary file (it holds NUL bytes), not a {what} of text", source=source)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ScenarioError(f"is not UTF-8 text (byte 0x{raw[exc.start]:02x} at line {line}); save it as UTF-8",
                            source=source) from None


class _DuplicateKey(Exception):
    pass


def _strict_loader():
    """PyYAML's safe loader (libyaml's parser where built: the same values as ``yaml.safe_load``) that refuses duplicate keys."""
    import yaml

    base = yaml.CSafeLoader if getattr(yaml, "__with_libyaml__", False) else yaml.SafeLoader

    class StrictSafeLoader(base):
        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                first = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":  # '<<' merges: later keys override them, as YAML says
                        continue
                    key, mark = self.construct_object(key_node, deep=True), key_node.start_mark
                    try:
                        if key in first:
                            where = (f"line {mark.line + 1}, columns {first[key].column + 1} and {mark.column + 1}"
                                     if first[key].line == mark.line else f"lines {first[key].line + 1} and {mark.line + 1}")
                            raise _DuplicateKey(f"key {shown(key)} is given twice ({where}); keep one", mark.line + 1)
                        first[key] = mark
                    except TypeError:  # an unhashable key: the constructor's own error says so
                        continue
            return super().construct_mapping(node, deep=deep)

    return StrictSafeLoader


_LOADER = None


def read_yaml(text_, *, source, field=None):
    """Parse YAML text strictly and safely: the values of ``yaml.safe_load``, or a one-line :class:`ScenarioError`.

    Beyond ``safe_load`` it refuses duplicate keys in a mapping (naming both
    lines), nesting deeper than ``MAX_DEPTH``, more than ``MAX_VALUES`` values
    (aliases expanded: no "billion laughs") and text longer than
    ``MAX_FILE_BYTES``. Errors name the line: ``source: line 12: ...``.
    """
    import yaml

    global _LOADER
    if _LOADER is None:
        _LOADER = _strict_loader()

    def error(message, line=None):
        where = ", ".join(p for p in (field, f"line {line}" if line else None) if p) or None
        return ScenarioError(message, source=source, field=where)

    if len(text_) > MAX_FILE_BYTES:
        raise error(f"is longer than {MAX_FILE_BYTES} characters")
    def check_depth(loader):
        # from the parser's events (iterative), so the recursive composer never meets a deep tree
        depth = 0
        for event in yaml.parse(text_, Loader=loader):
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise error(f"is nested deeper than {MAX_DEPTH} levels of mappings and lists", event.start_mark.line + 1)
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1

    try:
        check_depth(_LOADER)
        data = yaml.load(text_, Loader=_LOADER)
    except _DuplicateKey as exc:
        raise error(exc.args[0], exc.args[1]) from None
    except yaml.YAMLError as exc:
        if not isinstance(exc, yaml.constructor.ConstructorError):
            # libyaml's parser errors are terse: the pure-Python parser's (iterative, with the line) say more
            try:
                check_depth(yaml.SafeLoader)
            except yaml.YAMLError as python_exc:
                exc = python_exc
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"not valid YAML: {problem}", mark.line + 1 if mark else None) from None
    except (ValueError, OverflowError) as exc:  # e.g. an integer of more than 4300 digits
        raise error(f"not valid YAML: {exc}") from None
    except RecursionError:  # (the depth bound above keeps this out of reach; belt and braces)
        raise error(f"is nested deeper than {MAX_DEPTH} levels of mappings and lists") from None
    count, stack = 0, [data]
    while stack:
        node = stack.pop()
        count += 1
        if count > MAX_VALUES:
            raise error(f"holds more than {MAX_VALUES} values (aliases expanded)")
        if isinstance(node, dict):
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return data


def _line_of(text, field_path):
    """The 1-based line of ``field_path`` (``"a.b.0.c"``) in a YAML document, or of its deepest existing parent."""
    import yaml

    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    line = None
    for part in str(field_path).split("."):
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                if key.value == part:
                    line, node = key.start_mark.line + 1, value
                    break
            else:
                return line
        elif isinstance(node, yaml.SequenceNode) and part.lstrip("-").isdigit() and -len(node.value) <= int(part) < len(node.value):
            node = node.value[int(part)]
            line = node.start_mark.line + 1
        else:
            return line
    return line
