"""One conformance test over every registered controller, and a third-party plug-in."""

from dataclasses import dataclass

import numpy as np
import pytest

from micbench.controllers import controller_names, get_controller, register, unregister
from micbench.controllers.base import Controller
from micbench.studies.conformance import check_controller

pytestmark = pytest.mark.unit

EXAMPLE = "examples.jt_pd_example:JacobianTransposePD"


@dataclass(frozen=True)
class _HoldGains:
    K: float = 50.0


class ThirdPartyHold(Controller):
    """A plug-in written as a third party would: joint-space damping only."""

    name = "third_party_hold"
    summary = "joint damping (test plug-in)"
    Gains = _HoldGains
    uses_estimator = False

    def step(self, t, m, state):
        return -self.gains.K * self.actuated(m.v), state, {}  # no contact estimate: the record shows NaN


@pytest.mark.parametrize("name", sorted(set(controller_names()) | {EXAMPLE, "tests.test_conformance:ThirdPartyHold"}))
def test_controller_conforms(name):
    failed = [c for c in check_controller(name) if not c.passed]
    assert not failed, failed


@pytest.mark.parametrize("name", sorted(set(controller_names()) | {EXAMPLE, "tests.test_conformance:ThirdPartyHold"}))
def test_controller_conforms_in_3d(name):
    """The same classes, unchanged, pass the same checks on a 3-D scenario (one controller API for both spaces)."""
    failed = [c for c in check_controller(name, "scenarios/spatial/spatial_impact.yaml", duration=0.2) if not c.passed]
    assert not failed, failed


def test_an_estimate_of_the_other_space_is_caught():
    """A law that claims a planar (3,) estimate on a 3-D scenario fails the check and its run, naming the shape."""
    class PlanarEstimate(ThirdPartyHold):
        """Reports a zero planar estimate whatever the space."""

        def step(self, t, m, state):
            u, s, _ = super().step(t, m, state)
            return u, s, {"contact_force_estimate": np.zeros(3)}

    assert all(c.passed for c in check_controller(PlanarEstimate))
    failed = {c.name: c.detail for c in check_controller(PlanarEstimate, "scenarios/spatial/spatial_impact.yaml", duration=0.05)
              if not c.passed}
    assert any("shape (6,)" in name for name in failed)
    assert any("of shape (3,) (expected (6,)" in detail for detail in failed.values())


def test_builtin_controllers_are_registered_through_entry_points():
    assert {"ic", "oic", "mic"} <= set(controller_names())
    for name in ("ic", "oic", "mic"):
        cls = get_controller(name)
        assert cls.name == name and cls.summary and cls.__doc__


def test_a_hidden_memory_is_caught():
    class Leaky(ThirdPartyHold):
        """Keeps a counter outside its state (not allowed)."""

        calls = 0

        def step(self, t, m, state):
            self.calls += 1
            u, s, info = super().step(t, m, state)
            return u * self.calls, s, info

    checks = {c.name: c.passed for c in check_controller(Leaky)}
    assert checks["step is pure in (t, measurement, state)"] is False


def test_register_then_use_by_name():
    @register("test_registered_hold")
    class Registered(ThirdPartyHold):
        """Registered under a name."""

    try:
        assert "test_registered_hold" in controller_names()
        assert all(c.passed for c in check_controller("test_registered_hold"))
    finally:
        unregister("test_registered_hold")


class WrongShape(ThirdPartyHold):
    """Returns one command too many (for the CLI's failing case)."""

    def step(self, t, m, state):
        u, s, info = super().step(t, m, state)
        return np.append(u, 0.0), s, info


def test_wrong_shape_is_caught():
    checks = {c.name: c.passed for c in check_controller(WrongShape)}
    assert checks["command has the plant's shape"] is False
    assert checks["closed loop runs"] is False


def test_plugin_options_by_module_string_in_yaml(tmp_path):
    import yaml

    from micbench.scenario.loading import scenario_from_dict

    raw = yaml.safe_load(open("scenarios/impact.yaml"))
    raw["controllers"][EXAMPLE] = {"K_p": 123.0}
    ctrl = get_controller(EXAMPLE)(scenario_from_dict(raw))
    assert ctrl.gains.K_p == 123.0
    raw["controllers"][EXAMPLE] = {"K_q": 1.0}
    with pytest.raises(Exception, match=r"controllers\.examples\.jt_pd_example:JacobianTransposePD\.K_q"):
        get_controller(EXAMPLE)(scenario_from_dict(raw))
