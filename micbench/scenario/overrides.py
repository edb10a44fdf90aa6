"""Overrides: ``--set key.path=value`` items applied to a scenario's raw YAML tree before it is validated."""

from __future__ import annotations

import copy
import itertools
import math
from typing import Any

import numpy as np

from micbench.errors import ScenarioError, one_line, shown
from micbench.scenario.fields import MAX_LIST
from micbench.scenario.reading import read_yaml

__all__ = ["parse_override", "apply_overrides", "override_template", "parse_sweep", "parse_sweep_count", "grid_points",
           "MAX_SWEEP_COUNT", "MAX_GRID_POINTS"]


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


def parse_sweep(text, *, source="--sweep"):
    """``"key=start:stop:count"`` (or ``"key[n]=..."`` to broadcast each value to an n-vector).

    Returns
    -------
    key : str
    values : ndarray
    template : callable
        value -> the ``--set`` override string.
    """
    key, start, stop, count = parse_sweep_count(text, source=source)
    key, template = override_template(key, source=source)
    return key, np.linspace(start, stop, count), template


#: the most values one swept key may take (a grid's size is bounded as a whole by the sweep's --max-points)
MAX_SWEEP_COUNT = 1_000_000


def parse_sweep_count(text, *, source="--sweep"):
    """``"key=start:stop:count"`` -> ``(key, start, stop, count)``, checked, without making the values.

    Raises
    ------
    ScenarioError
        A malformed spec, non-finite bounds, or a count below 2 or above ``MAX_SWEEP_COUNT``.
    """
    field = one_line(text, 80)
    key, sep, rng = text.partition("=")
    parts = rng.split(":")
    if not sep or len(parts) != 3 or not key.strip():
        raise ScenarioError("a sweep must look like key=start:stop:count (e.g. impedance.M_d[3]=5:30:6)", source=source, field=field)
    try:
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ScenarioError("start and stop must be numbers and count an integer", source=source, field=field) from None
    if not (np.isfinite(start) and np.isfinite(stop)):
        raise ScenarioError("start and stop must be finite numbers", source=source, field=field)
    if not 2 <= count <= MAX_SWEEP_COUNT:
        raise ScenarioError(f"count must be 2 to {MAX_SWEEP_COUNT}, got {count}", source=source, field=field)
    return key.strip(), start, stop, count


#: the most points of a grid (its product of counts) unless the caller gives another bound
MAX_GRID_POINTS = 100_000


def grid_points(specs, *, max_points=MAX_GRID_POINTS, source="--sweep"):
    """The product grid of ``key=start:stop:count`` specs, in order (the first key slowest).

    Returns
    -------
    list of (dict, list)
        Per point: ``{key: value}`` and its ``--set`` overrides.

    Raises
    ------
    ScenarioError
        A malformed spec, or a grid of more than ``max_points`` points
        (refused before any value is made).
    """
    total = math.prod(parse_sweep_count(s, source=source)[3] for s in specs)
    if total > max_points:
        raise ScenarioError(f"the grid has {total:,} points, more than the bound of {max_points:,}", source=source)
    parsed = [parse_sweep(s, source=source) for s in specs]
    return [({key: float(v) for (key, _, _), v in zip(parsed, combo)},
             [template(v) for (_, _, template), v in zip(parsed, combo)])
            for combo in itertools.product(*[values for _, values, _ in parsed])]


def override_template(key, *, source="--sweep"):
    """``"a.b"`` or ``"a.b[n]"`` -> ``(key, template)``: value -> the ``--set`` string (an n-vector of it for ``[n]``)."""
    n = None
    if key.endswith("]") and "[" in key:
        key, _, dim = key[:-1].partition("[")
        if not dim.isdigit() or not 1 <= int(dim) <= MAX_LIST:
            raise ScenarioError(f"[n] broadcasts to an n-vector, n a whole number 1 to {MAX_LIST}; got [{one_line(dim, 20)}]",
                                source=source, field=one_line(key, 80))
        n = int(dim)

    def template(value):
        return f"{key}={[float(value)] * n}" if n else f"{key}={float(value)!r}"

    return key, template
