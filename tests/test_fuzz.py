"""Property: a mutated scenario either runs (ok, diverged or failed: a result) or is a ScenarioError, never another exception."""

import copy
import math
import os

import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from micbench.errors import ScenarioError
from micbench.scenario.loading import scenario_from_dict
from micbench.sim.loop import simulate

pytestmark = pytest.mark.unit

BASES = {name: yaml.safe_load(open(f"scenarios/{name}.yaml")) for name in ("impact", "flexible_object", "free_floating")}


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


PATHS = {name: [p for p in _paths(data) if p] for name, data in BASES.items()}

junk = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3), st.sampled_from([0, 0.0, -1.0, 1e-12, 1e12]),
    st.text(max_size=6), st.sampled_from(["pivot", "rcc", "rigid", "exact", "low_pass", "free_flying", "initial", "2e4"]),
    st.lists(st.floats(-10, 10), max_size=5), st.lists(st.lists(st.floats(-2, 2), max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(["a", "mass", "type", "x"]), st.integers(-3, 3), max_size=2),
)


def _mutate(data, path, how, value):
    node = data
    for part in path[:-1]:
        node = node[part]
    last = path[-1]
    if how == "delete":
        if isinstance(node, dict):
            del node[last]
        else:
            node.pop(last)
    elif how == "add_key" and isinstance(node, dict):
        node["unknown_" + str(value)[:4]] = value
    elif how == "scale" and isinstance(node[last], (int, float)) and not isinstance(node[last], bool):
        node[last] = node[last] * (value if isinstance(value, (int, float)) and not isinstance(value, bool) else -1)
    else:
        node[last] = value


@st.composite
def mutated(draw, bases=BASES):
    name = draw(st.sampled_from(sorted(bases)))
    data = copy.deepcopy(bases[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(data) if p]
        if not paths:
            break
        how = draw(st.sampled_from(["replace", "delete", "add_key", "scale", "scale", "scale"]))
        value = draw(st.sampled_from([0, -1, 0.5, 2, 10, 1e3, 1e-3, 1e6]) if how == "scale" else junk)
        _mutate(data, draw(st.sampled_from(paths)), how, value)
    return name, data


def _run_or_reject(name, data, controller, root="."):
    """The property: a ScenarioError of one line (at load or at the plant), or a run with a status."""
    sim = data.get("simulation") if isinstance(data, dict) else None
    if isinstance(sim, dict) and isinstance(sim.get("duration"), (int, float)) and not isinstance(sim.get("duration"), bool):
        sim["duration"] = min(sim["duration"], 0.004) if math.isfinite(sim["duration"]) else sim["duration"]  # a few samples
    try:
        scn = scenario_from_dict(data, source=f"{name} (mutated)", root=root)
    except ScenarioError as exc:
        assert str(exc).count("\n") == 0
        event("rejected at load")
        return
    try:
        res = simulate(scn, controller, source=name)
    except ScenarioError as exc:
        assert str(exc).count("\n") == 0
        event("rejected at the plant")
        return
    assert res.status in ("ok", "diverged", "failed")
    event(f"ran: {res.status}")


# 500 examples, the same ones every run (CI must not turn red by chance); explore more with
# HYPOTHESIS_PROFILE=explore python -m pytest tests/test_fuzz.py  (random, 5000 examples)
EXPLORE = os.environ.get("HYPOTHESIS_PROFILE") == "explore"
_PROFILE = {"max_examples": 5000, "derandomize": False} if EXPLORE else {"max_examples": 500, "derandomize": True}


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large], **_PROFILE)
@given(mutated(), st.sampled_from(["mic", "oic", "ic"]))
def test_mutated_scenarios_run_or_raise_scenario_error(case, controller):
    _run_or_reject(*case, controller)


SPATIAL_BASES = {name: yaml.safe_load(open(f"scenarios/spatial/{name}.yaml"))
                 for name in ("spatial_impact", "spatial_urdf_impact", "spatial_flexible_object")}


_SPATIAL_PROFILE = {"max_examples": 1500, "derandomize": False} if EXPLORE else {"max_examples": 150, "derandomize": True}


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large], **_SPATIAL_PROFILE)
@given(mutated(SPATIAL_BASES), st.sampled_from(["mic", "oic", "ic"]))
def test_mutated_spatial_scenarios_run_or_raise_scenario_error(case, controller):
    """The same property on the spatial schema (URDF paths resolved against scenarios/spatial)."""
    _run_or_reject(*case, controller, root="scenarios/spatial")
