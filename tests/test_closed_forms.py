"""Closed forms each controller must reproduce (docs/control-laws.md)."""

import numpy as np
import pytest

from micbench.analysis.metrics import compute_metrics
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.physics

NO_SATURATION = [f"arms.{a}.links.{k}.torque_limit=1e4" for a in (0, 1) for k in (0, 1)]


@pytest.fixture(scope="module")
def impact_runs():
    s = load_scenario("scenarios/impact.yaml")
    return {c: simulate(s, c) for c in ("ic", "oic", "mic")}


def _implied_force(r, prefixes):
    """-(sum over bodies of M_d e'' + K_d e' + K_p e) in x at the end: the contact force the impedance implies."""
    imp = r.scenario.impedance
    s = r.signals
    return -sum(imp.M_d[0] * s[f"{p}dderr_x"][-1] + imp.K_d[0] * s[f"{p}derr_x"][-1] + imp.K_p[0] * s[f"{p}err_x"][-1]
                for p in prefixes)


@pytest.mark.parametrize("controller", ["oic", "mic"])
def test_steady_contact_force_is_the_object_impedance(impact_runs, controller):
    r = impact_runs[controller]
    assert r.status == "ok"
    assert r.signals["fc_x"][-1] == pytest.approx(_implied_force(r, [""]), rel=2e-3)


def test_ic_steady_contact_force_is_the_sum_over_end_effectors(impact_runs):
    r = impact_runs["ic"]
    assert r.status == "ok"
    assert r.signals["fc_x"][-1] == pytest.approx(_implied_force(r, ["ee1_", "ee2_"]), rel=2e-3)
    # the two end-effector impedances act in parallel: about twice MIC's force
    ratio = r.signals["fc_x"][-1] / impact_runs["mic"].signals["fc_x"][-1]
    assert 1.9 < ratio < 2.1


def test_ic_steady_error_under_constant_acceleration():
    # rigid grasps, two equal arms, x_des'' = a: (n M_d + m) e'' + n K_d e' + n K_p e = m a -> e = m a / (n K_p)
    a, K_p = 0.05, 400.0
    ov = ["walls=[]", "simulation.duration=3",
          f"trajectory={{type: quadratic, start: [0.6, 0.5, 0.0], velocity: [0.0, 0.0, 0.0], acceleration: [{a}, 0.0, 0.0]}}",
          f"impedance.K_p=[{K_p},{K_p},{K_p}]", "impedance.K_d=[200,200,200]"]
    scenario = load_scenario("scenarios/rigid_impact.yaml", ov)
    expected = scenario.object.mass * a / (2 * K_p)
    ic = simulate(scenario, "ic")
    assert ic.status == "ok"
    assert ic.signals["err_x"][-1] == pytest.approx(expected, rel=0.01)
    # MIC compensates the object's inertia: no such error
    mic = simulate(scenario, "mic")
    assert abs(mic.signals["err_x"][-1]) < 0.01 * expected


@pytest.fixture(scope="module")
def ideal_rigid_runs():
    s = load_scenario("scenarios/rigid_impact.yaml", ["estimator.type=exact"])
    return {c: simulate(s, c) for c in ("ic", "oic", "mic")}


def _residuals(r):
    m = compute_metrics(r)
    scale = float(np.sqrt(np.mean(r.signals["fc_x"] ** 2)))  # RMS contact force, N
    assert m["saturation_fraction_tau_1_1"] == 0.0 and scale > 1.0
    return [m[k] / scale for k in ("impedance_residual_rms_object", "impedance_residual_rms_ee1", "impedance_residual_rms_ee2")]


def test_mic_obeys_eq22_at_object_and_every_end_effector(ideal_rigid_runs):
    # exact model, exact contact force, no saturation (rigid_impact.yaml: consistent impedances)
    assert max(_residuals(ideal_rigid_runs["mic"])) < 1e-5


def test_ic_does_not_obey_eq22(ideal_rigid_runs):
    assert min(_residuals(ideal_rigid_runs["ic"])) > 0.3


def test_oic_on_rigid_grasps_also_obeys_eq22(ideal_rigid_runs):
    # what physics gives (README): with rigid grasps the end-effector errors are the object's,
    # so OIC's rigid-grasp feedforward is the end-effector impedance too
    assert max(_residuals(ideal_rigid_runs["oic"])) < 1e-5
