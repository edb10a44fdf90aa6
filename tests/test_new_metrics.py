"""The internal force, the momentum drift and the base disturbance on simulated runs whose answer is known.

Two arms pushing toward each other on a held object (a constant Jacobian-transpose squeeze, nothing moves) give the
internal force sqrt(2) F; a free-floating run with no contact, no gravity and no external wrench conserves its momentum
to the integrator's truncation error (which falls as h^4); the metrics that do not apply to a run are absent (None), not 0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from micbench.analysis.metrics import compute_metrics
from micbench.controllers.base import Controller
from micbench.scenario import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.physics

SQUEEZE = 25.0  # N, each arm's push along the line between the grasp points


class Squeeze(Controller):
    """tau = J_C^T (F u, 0, -F u, 0): each end-effector pushes on its grasp point with F toward the other grasp point."""

    name = "squeeze"
    summary = "a constant squeeze through the grasps (test)"
    uses_estimator = False

    def step(self, t, m, state):
        self.robot.update(m.q, m.v)
        _, J, _ = self.task_jacobian(t, m.q)
        c, s = math.cos(m.x[2]), math.sin(m.x[2])
        r1, r2 = (np.array([c * p[0] - s * p[1], s * p[0] + c * p[1]]) for p in self.grasp_points)
        u = (r2 - r1) / np.linalg.norm(r2 - r1)
        wrench = np.concatenate([SQUEEZE * u, [0.0], -SQUEEZE * u, [0.0]])  # (x, y, phi) of each welded end-effector
        return self.actuated(J.T @ wrench), state, {"contact_force_estimate": np.full(3, np.nan)}


def test_two_arms_pushing_toward_each_other_squeeze_the_object_with_sqrt2_F():
    scenario = load_scenario("scenarios/rigid_impact.yaml").with_overrides(["simulation.duration=0.2"])
    result = simulate(scenario, Squeeze)
    assert result.status == "ok"
    m = compute_metrics(result)
    n = len(result.signals["t"])
    # the first sample is read before anything is commanded (the held command is 0): no force at t = 0, then the squeeze
    assert m["internal_force_peak"] == pytest.approx(math.sqrt(2) * SQUEEZE, rel=1e-9)
    assert m["internal_force_rms"] == pytest.approx(math.sqrt(2) * SQUEEZE * math.sqrt((n - 1) / n), rel=1e-9)
    assert m["rms_error_position"] < 1.0  # (the object held where it started, as the run's errors show)
    assert np.ptp(result.signals["obj_x"]) < 1e-9 and np.ptp(result.signals["obj_theta"]) < 1e-9  # nothing moved


def _momentum_run(path, overrides=()):
    scenario = load_scenario(path).with_overrides(["simulation.duration=1.0", *overrides])
    result = simulate(scenario, "mic")
    assert result.status == "ok"
    return result, compute_metrics(result)


@pytest.mark.parametrize(("path", "overrides"), [
    ("scenarios/spatial/spatial_free_motion.yaml", ()),
    # (the shipped planar free-floating scenario's RCC acts in the inertial frame, whose force pair is not internal)
    ("scenarios/free_floating.yaml", ("grasps.1.compliance_frame=end_effector",)),
])
def test_a_free_floating_run_with_no_contact_conserves_its_momentum(path, overrides):
    result, m = _momentum_run(path, overrides)
    s = result.signals
    assert np.max(s["momentum_scale_linear"]) > 0.1 and np.max(s["momentum_scale_angular"]) > 0.01  # the bodies exchange momentum
    # conserved to the integrator's truncation error (RK4, 1 ms): orders of magnitude below the momentum exchanged
    assert 0.0 <= m["momentum_drift_linear"] < 1e-8
    assert 0.0 <= m["momentum_drift_angular"] < 1e-8
    assert m["base_rotation_peak"] > 0 and m["base_rate_peak"] > 0 and m["base_displacement_peak"] > 0  # the base is moved


def test_the_momentum_drift_is_the_integrators_truncation_error():
    """Halving the step divides the planar run's drift by about 2^4 (RK4's local error is O(h^5) per step, O(h^4) over the
    run): what drifts is the integration, not a force the plant forgets (which would not shrink with the step)."""
    overrides = ("grasps.1.compliance_frame=end_effector",)
    _, coarse = _momentum_run("scenarios/free_floating.yaml", overrides)
    _, fine = _momentum_run("scenarios/free_floating.yaml", (*overrides, "simulation.step=0.0005"))
    for name in ("momentum_drift_linear", "momentum_drift_angular"):
        assert coarse[name] / fine[name] > 10.0, (name, coarse[name], fine[name])


def test_the_momentum_metrics_are_absent_where_momentum_is_not_conserved():
    for path in ("scenarios/free_floating.yaml", "scenarios/free_flyer_impact.yaml"):  # an inertial RCC; a thruster base
        _, m = _momentum_run(path, ["simulation.duration=0.05"])
        assert m["momentum_drift_linear"] is None and m["momentum_drift_angular"] is None
        assert m["base_rotation_peak"] is not None
    _, m = _momentum_run("scenarios/impact.yaml", ["simulation.duration=0.05"])  # a fixed base
    assert m["momentum_drift_linear"] is None and m["base_rotation_peak"] is None and m["base_rate_peak"] is None
