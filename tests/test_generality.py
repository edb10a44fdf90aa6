"""The plant and MIC beyond the paper's two arms: rigid grasps, three arms, a free-flying base."""

import numpy as np
import pytest
import yaml

from micbench.analysis.metrics import compute_metrics
from micbench.plant import Plant
from micbench.scenario.loading import scenario_from_dict
from micbench.sim.loop import simulate

pytestmark = pytest.mark.physics


def _base_dict():
    raw = yaml.safe_load(open("scenarios/impact.yaml"))
    raw["walls"] = []
    for arm in raw["arms"]:  # no saturation: the impedance is then the only dynamics MIC leaves
        for link in arm["links"]:
            link["torque_limit"] = 1e4
    raw["estimator"] = {"type": "exact"}
    raw["simulation"]["duration"] = 3.0
    raw.pop("controllers")
    return raw


def _link(length, mass=4.0):
    return {"length": length, "com": length / 2, "mass": mass, "inertia": 0.3, "torque_limit": 500.0}


def test_rigid_grasp_three_link_arm_holds_the_weld():
    raw = _base_dict()
    raw["arms"] = [{"name": "arm1", "mount": [0.0, 0.0, 0.0], "q0": [1.2, -1.0, -0.6],
                    "links": [_link(0.8), _link(0.7), _link(0.4, 2.0)]}]
    raw["object"]["grasp_points"] = [[-0.3, 0.0]]
    raw["grasps"] = [{"arm": 1, "point": 1, "type": "rigid"}]
    scn = scenario_from_dict(raw)
    x0 = Plant(scn).initial_state()[0][-3:]
    raw["trajectory"] = {"start": x0.tolist(), "final": (x0 + [0.2, -0.1, 0.3]).tolist(), "time_constant": 0.5}
    r = simulate(scenario_from_dict(raw))
    assert r.status == "ok", r.message
    m = compute_metrics(r)
    assert m["constraint_drift_max"] < 1e-6          # position and relative angle of the weld
    assert abs(m["final_error_theta"]) < 0.02        # the object's angle is controlled through the moment
    assert m["final_error_position"] < 0.02
    assert np.ptp(r.signals["obj_theta"]) > 0.2      # and it did turn


def test_three_arms_pivots():
    raw = _base_dict()
    raw["arms"].append({"name": "arm3", "mount": [0.6, 1.6, 0.0], "q0": [-1.2, -0.9],
                        "links": [_link(0.7), _link(0.7)]})
    scn = scenario_from_dict({**raw, "object": {**raw["object"], "grasp_points": [[-0.3, 0.0], [0.3, 0.0], [0.0, 0.2]]},
                              "grasps": raw["grasps"] + [{"arm": 3, "point": 3, "type": "rcc", "stiffness": [2e4, 2e4],
                                                          "damping": [500, 500], "compliance_frame": "inertial"}]})
    plant = Plant(scn)
    assert len(plant.layout.arms) == 3 and plant.nu == 6
    r = simulate(scn)
    assert r.status == "ok", r.message
    _assert_follows_target_impedance(r)


def test_free_flying_base_gives_the_base_the_same_impedance():
    raw = _base_dict()
    raw["base"].update(mode="free_flying", mass=200.0, inertia=50.0, force_limit=1e4, torque_limit=1e4)
    r = simulate(scenario_from_dict(raw))
    assert r.status == "ok", r.message
    assert np.max(np.abs(r.signals["f_base_x"])) > 0.1  # the base's thrusters act
    _assert_follows_target_impedance(r)


def _assert_follows_target_impedance(r, tol=0.02):
    """e_y (y_des constant, e_y'(0) = 0, no contact) must follow M_d e'' + K_d e' + K_p e = 0 (Eq. 8):
    e(t) = e0 (s2 exp(s1 t) - s1 exp(s2 t)) / (s2 - s1), s1, s2 the roots of M_d s^2 + K_d s + K_p."""
    imp = r.scenario.impedance
    s1, s2 = np.roots([imp.M_d[1], imp.K_d[1], imp.K_p[1]]).real
    t, e = r.signals["t"], r.signals["err_y"]
    closed = e[0] * (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s2 - s1)
    worst = np.max(np.abs(e - closed)) / abs(e[0])
    assert worst < tol, f"e_y leaves the target impedance by {worst:.2%} of e_y(0)"
