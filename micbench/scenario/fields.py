"""The scenario schema's building blocks: field parsers, bounds, the strict builder and the cross-field checks.

Each parser takes a raw YAML value and returns the typed value or raises
:class:`_Invalid` with what is allowed; :func:`_f` declares a dataclass field
with its parser, default, meaning and unit; :func:`build_spec` builds a
frozen dataclass from a mapping strictly (unknown keys refused, with "did
you mean"), raising a one-line :class:`~micbench.errors.ScenarioError` that
names the dotted field path. The bounds keep any input's work and memory
bounded (README, Robustness).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import math
import re
from dataclasses import dataclass, field
from typing import Callable

from micbench.errors import ScenarioError, did_you_mean, one_line, shown
from micbench.scenario.space import PLANAR

__all__ = ["build_spec", "MAX_MAGNITUDE", "MIN_POSITIVE", "MAX_INTEGER", "MAX_FILE_BYTES", "MAX_MODEL_BYTES", "MAX_DEPTH", "MAX_VALUES", "MAX_LIST",
           "MAX_TEXT", "MAX_ARMS", "MAX_LINKS", "MAX_POINTS", "MAX_WALLS", "NAME_PATTERN", "MAX_CONTROL_RATE", "MAX_SUBSTEPS",
           "MAX_SAMPLES", "MAX_HISTORY", "real", "positive", "nonnegative", "integer", "nonnegative_integer", "text",
           "path_component", "choice", "vector", "optional", "nested", "list_of", "mapping", "check_segments",
           "check_trajectory_family", "check_grasp_assignment", "check_histories", "current_space", "building_space", "sized",
           "points", "SpaceDefault", "principal_moments", "checked", "cross_checked"]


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
MAX_MODEL_BYTES = 10_000_000  # a model file a scenario names (a URDF; the shipped ones are about 4 kB)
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


def principal_moments(value):
    """Three principal moments of inertia about a body's centre of mass (kg m^2): each a positive number, and each at
    most the sum of the other two (the triangle inequality), as a physical body's are.

    The one rule for every rotational inertia micbench reads in 3-D: a DH link's, the base's, the object's and its
    segments' ``inertia``, and the principal moments of a URDF link's ``<inertia>`` tensor.
    """
    moments = vector(3, positive)(value)
    a, b, c = moments
    tol = 1e-12 * (a + b + c)
    if a > b + c + tol or b > a + c + tol or c > a + b + tol:
        raise _Invalid(f"principal moments must satisfy the triangle inequality (each at most the sum of the other two) "
                       f"to be a physical body, got {list(moments)}")
    return moments


def checked(parser, value, *, source, field=None):
    """``parser(value)``, or a one-line :class:`ScenarioError` naming ``source`` and ``field``.

    Applies a scenario field's rule (one of this module's parsers, with its bounds) to a value read from elsewhere:
    a model file's mass, inertia or origin is held to the same bounds as the scenario field it stands for.
    """
    try:
        return parser(value)
    except _Invalid as exc:
        raise ScenarioError(str(exc), source=source, field=field) from None


def choice(*options):
    def parse(value):
        if value not in options:
            hint = did_you_mean(value, [o for o in options if isinstance(o, str)]) if isinstance(value, str) else ""
            raise _Invalid(f"must be one of {', '.join(map(str, options))}; got {shown(value)}{hint}")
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


#: the space of the scenario being built (``space:``): parsers whose sizes depend on it read it here
_SPACE = contextvars.ContextVar("micbench_scenario_space", default=PLANAR)


def current_space():
    """The :class:`~micbench.scenario.space.Space` of the scenario being built (planar outside a build)."""
    return _SPACE.get()


@contextlib.contextmanager
def building_space(space):
    """Build fields for ``space`` (a :class:`~micbench.scenario.space.Space`) inside the block."""
    token = _SPACE.set(space)
    try:
        yield space
    finally:
        _SPACE.reset(token)


def sized(what, element=None, name="numbers"):
    """A list whose length is the current space's: ``pose`` (3 or 6: a pose, a rate, a wrench or an impedance diagonal)
    or ``point`` (2 or 3: a position, a direction)."""
    element = element or real

    def parse(value):
        space = current_space()
        n = space.dim if what == "point" else space.pose_size
        return vector(n, element, name)(value)

    return parse


def points(max_length=MAX_POINTS):
    """A list of positions of the current space's size (``[x, y]`` or ``[x, y, z]``)."""
    def parse(value):
        space = current_space()
        return vector(None, vector(space.dim), "points [" + ", ".join(space.pose_labels[:space.dim]) + "]", max_length)(value)

    return parse


@dataclass(frozen=True)
class SpaceDefault:
    """A field's default that depends on the space: ``planar`` and ``spatial`` values (a nested spec: built from ``{}``)."""

    planar: object
    spatial: object

    def value(self, space, cls=None):
        v = self.planar if space.name == "planar" else self.spatial
        return _build(v, {}) if isinstance(v, type) else v


def _f(parser: Callable, default=dataclasses.MISSING, doc: str = "", unit: str = "", spaces=("planar", "spatial")):
    """A scenario field: its parser, default, one-line meaning and unit, and the spaces it applies in.

    ``default`` may be a :class:`SpaceDefault`; the dataclass's own default
    is then its planar value.
    """
    kwargs = {"metadata": {"parse": parser, "doc": doc, "unit": unit, "spaces": tuple(spaces), "space_default": None}}
    if isinstance(default, SpaceDefault):
        kwargs["metadata"]["space_default"] = default
        planar = default.planar
        kwargs["default_factory" if isinstance(planar, type) else "default"] = planar
    elif default is not dataclasses.MISSING:
        if isinstance(default, (list, dict)):
            kwargs["default_factory"] = lambda d=default: type(d)(d)
        else:
            kwargs["default"] = default
    return field(**kwargs)


def _build(cls, data):
    """Build dataclass ``cls`` from a YAML mapping, strictly (sizes and defaults of the current space)."""
    space = current_space()
    # (fields without a parser are internal: set by the loader, never read from YAML)
    fields = {f.name: f for f in dataclasses.fields(cls) if "parse" in f.metadata}
    if not isinstance(data, dict):
        raise _Invalid(f"must be a mapping with keys {', '.join(n for n, f in fields.items() if space.name in f.metadata['spaces'])}; "
                       f"got {shown(data)}")
    for key in data:
        if key not in fields:
            hint = did_you_mean(key, fields)
            name = one_line(key, 60) if str(key).isprintable() and str(key).strip() else shown(key)  # the message stays one line
            allowed = [n for n, f in fields.items() if space.name in f.metadata["spaces"]]
            raise _FieldInvalid(name, f"unknown key{hint}; allowed: {', '.join(allowed)}")
        if space.name not in fields[key].metadata["spaces"]:
            other = fields[key].metadata["spaces"][0]
            raise _FieldInvalid(key, f"applies to {other} scenarios only" + (" (space: spatial)" if other == "spatial" else ""))
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.metadata["space_default"] is not None:
                kwargs[name] = f.metadata["space_default"].value(space)
                continue
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                if space.name not in f.metadata["spaces"]:
                    continue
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
    except ScenarioError as exc:  # the same, made public by cross_checked: the path is added to by the caller's
        raise _FieldInvalid(exc.field or "?", exc.reason) from None


def cross_checked(cls):
    """Class decorator of a schema dataclass: its ``__post_init__``'s cross-field checks raise a public error.

    Built from YAML (:func:`build_spec`) the check's complaint gets the file and the dotted field path; built
    directly or changed with :func:`dataclasses.replace` it is a one-line :class:`ScenarioError` naming the class and
    the field (``SimulationSpec: duration: must be at least one control period ...``), never this module's private
    exception. (``dataclasses.replace`` runs these checks, not the fields' parsers.)
    """
    check = cls.__post_init__

    @functools.wraps(check)
    def __post_init__(self):
        try:
            check(self)
        except _Invalid as exc:
            raise ScenarioError(str(exc), source=cls.__name__, field=getattr(exc, "path", None)) from None

    cls.__post_init__ = __post_init__
    return cls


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


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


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
