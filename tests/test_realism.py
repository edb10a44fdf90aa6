"""Measurement realism, model error, free-floating and free-flying bases."""

import numpy as np
import pytest

from micbench.analysis.metrics import compute_metrics
from micbench.controllers.base import Measurement
from micbench.plant import Plant
from micbench.plant.model import RobotModel
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate
from micbench.sim.sensors import SensorModel

pytestmark = pytest.mark.physics


def _truth(t=0.0):
    return Measurement(t, np.zeros(4), np.zeros(4), np.array([0.4, 0.4, 0.0]), np.zeros(3),
                       (np.array([1.0, 2.0]), np.array([3.0, 4.0])), np.zeros(3))


def test_sensor_noise_has_the_stated_statistics_and_is_seeded():
    spec = load_scenario("scenarios/sensor_noise.yaml").sensors
    spec = type(spec)(pose_noise=(1e-3, 2e-3, 0.0), pose_bias=(0.01, 0.0, 0.0), wrench_noise=0.5,
                      wrench_bias=(0.2, -0.1, 0.0))
    a, b = SensorModel(spec, 1000.0, seed=7), SensorModel(spec, 1000.0, seed=7)
    xs, fs = [], []
    for _ in range(4000):
        ma, mb = a.read(_truth()), b.read(_truth())
        assert np.array_equal(ma.x, mb.x) and np.array_equal(ma.grasp_forces[1], mb.grasp_forces[1])
        xs.append(ma.x)
        fs.append(ma.grasp_forces[0])
    xs, fs = np.array(xs), np.array(fs)
    assert xs[:, 0].mean() == pytest.approx(0.41, abs=1e-4)      # bias (std of the mean: 1.6e-5)
    assert xs[:, 1].std() == pytest.approx(2e-3, rel=0.05)
    assert np.all(xs[:, 2] == 0.0)
    assert fs.mean(axis=0) == pytest.approx([1.2, 1.9], abs=0.03)
    assert fs.std(axis=0) == pytest.approx([0.5, 0.5], rel=0.05)
    c = SensorModel(spec, 1000.0, seed=8).read(_truth())
    assert not np.array_equal(c.x, xs[0])


def test_delay_hands_over_the_measurement_of_k_samples_ago():
    spec = load_scenario("scenarios/impact.yaml", ["sensors.delay=0.003"]).sensors
    s = SensorModel(spec, 1000.0, seed=0)
    seen = []
    for k in range(6):
        m = _truth(k / 1000)
        m = Measurement(m.t, m.q, m.v, m.x + k, m.xd, m.grasp_forces, m.true_contact_force)
        seen.append(s.read(m).x[0] - 0.4)
    assert seen == pytest.approx([0, 0, 0, 0, 1, 2])  # the t = 0 sample until 3 samples exist


def test_delay_must_be_whole_control_periods():
    with pytest.raises(Exception, match="sensors.delay"):
        load_scenario("scenarios/impact.yaml", ["sensors.delay=0.0015"])


def test_same_seed_same_numbers_with_noise():
    ov = ["simulation.duration=0.5"]
    a = simulate(load_scenario("scenarios/sensor_noise.yaml", ov))
    b = simulate(load_scenario("scenarios/sensor_noise.yaml", ov))
    c = simulate(load_scenario("scenarios/sensor_noise.yaml", ov + ["seed=1"]))
    assert np.array_equal(a.signals["tau_1_1"], b.signals["tau_1_1"])
    assert not np.array_equal(a.signals["tau_1_1"], c.signals["tau_1_1"])


def test_model_error_changes_the_controller_not_the_plant():
    s = load_scenario("scenarios/model_error.yaml")
    believed = s.controller_model_scenario()
    assert believed.object.mass == pytest.approx(4.5) and s.object.mass == 3.0
    # the arms' links are scaled where the controllers' model is built (Scenario.link_scale), not in the spec
    assert believed.arms[1].links[1].mass == 8.0 and believed.link_scale[0] == pytest.approx(1.1)
    rob = RobotModel(believed).model
    assert rob.inertias[rob.getJointId("arm2_joint2")].mass == pytest.approx(8.8)
    assert Plant(s).model.inertias[Plant(s).model.getJointId("arm2_joint2")].mass == 8.0
    assert Plant(s).initial_state()[0] == pytest.approx(Plant(load_scenario("scenarios/impact.yaml")).initial_state()[0])
    exact = simulate(load_scenario("scenarios/impact.yaml", ["simulation.duration=0.5"]))
    wrong = simulate(load_scenario("scenarios/model_error.yaml", ["simulation.duration=0.5"]))
    assert not np.allclose(exact.signals["tau_1_2"], wrong.signals["tau_1_2"])
    assert wrong.status == "ok"


def _floating(*extra):
    return load_scenario("scenarios/rigid_impact.yaml", ["base.mode=free_floating", "base.mass=200.0", "base.inertia=50.0",
                                                         "walls=[]", "estimator.type=exact", "simulation.duration=4", *extra])


@pytest.mark.parametrize("controller", ["mic", "oic"])
def test_generalised_jacobian_gives_the_exact_impedance_on_a_floating_base(controller):
    # exact model and force, rigid grasps, no saturation: Eq. 22 at the object and end-effectors
    r = simulate(_floating(), controller)
    m = compute_metrics(r)
    assert r.status == "ok"
    scale = float(np.sqrt(np.mean(r.signals["err_x"] ** 2))) * r.scenario.impedance.K_p[0]  # RMS K_p e, N
    for key in ("impedance_residual_rms_object", "impedance_residual_rms_ee1", "impedance_residual_rms_ee2"):
        assert m[key] < 1e-6 * scale, (key, m[key])


def test_free_floating_closed_loop_conserves_momentum():
    # no external force: the joints' torques are internal, the base absorbs them, momentum stays zero
    s = _floating("simulation.duration=2")
    plant = Plant(s)
    q0, v0 = plant.initial_state()
    assert np.allclose(plant.momentum(q0, v0), 0.0)
    r = simulate(s, "mic")
    assert r.status == "ok"
    q, v = r.extras["final_state"]
    assert np.linalg.norm(q[plant.layout.base] - q0[plant.layout.base]) > 1e-3  # the base moved in reaction
    # scale: total mass x the object's peak speed (kg m/s)
    mass = s.base.mass + s.object.mass + sum(k.mass for a in s.arms for k in a.links)
    scale = mass * np.max(np.abs(np.gradient(r.signals["obj_x"], r.signals["t"])))
    assert np.max(np.abs(plant.momentum(q, v))) < 1e-8 * scale


def test_free_flyer_holds_a_desired_base_pose():
    s = load_scenario("scenarios/free_flyer_impact.yaml", ["walls=[]", "base.desired_pose=[0.0, 0.0, 0.0]",
                                                           "simulation.duration=2"])
    r = simulate(s, "mic")
    assert r.status == "ok"
    assert np.max(np.abs(r.signals["f_base_x"])) > 0.0


def test_planar_rotor_changes_nothing_in_the_plane():
    from micbench.plant.model import gyroscopic_moment

    # the 3-D gyroscopic moment is real, but out of the plane
    g = gyroscopic_moment(0.3, 1.5, (0.0, 2.0, 0.0))
    assert g[2] == 0.0 and np.hypot(g[0], g[1]) == pytest.approx(3.0)
    ov = ["simulation.duration=1.5"]
    a = simulate(load_scenario("scenarios/impact.yaml", ov))
    b = simulate(load_scenario("scenarios/momentum_source.yaml", ov))
    for key in ("err_x", "err_theta", "fc_x", "fc_est_x", "tau_1_1", "tau_2_2"):
        assert np.array_equal(a.signals[key], b.signals[key])


def _flexible_raw():
    import yaml

    raw = yaml.safe_load(open("scenarios/flexible_object.yaml"))
    raw["walls"] = []
    return raw


def test_flexible_object_conserves_energy_and_momentum_with_its_bushing():
    from micbench.scenario.loading import scenario_from_dict
    from micbench.sim.steps import _rk_step

    raw = _flexible_raw()
    raw["grasps"][1]["damping"] = [0.0, 0.0]
    raw["object"]["flexible"]["bushings"][0]["damping"] = [0.0, 0.0, 0.0]
    raw["object"]["flexible"]["bushings"][0]["stiffness"] = [2.0e4, 8.0e3, 500.0]  # anisotropic: the frame term matters
    raw["base"].update(mode="free_floating", mass=50.0, inertia=10.0)
    raw["grasps"][1]["compliance_frame"] = "end_effector"
    raw["arms"][1]["qd0"] = [0.4, -0.7]  # arm 2 only touches the object through the RCC: any rate is consistent
    plant = Plant(scenario_from_dict(raw))
    q, v = plant.initial_state()
    seg2 = plant.layout.segments[1]
    v[seg2] += [0.0, 0.05, 0.3]  # the free half moves (bends the bushing); grasp 2 is on an RCC
    u = np.zeros(plant.nu)

    def energy(q, v):
        return plant.kinetic_energy(q, v) + plant.potential_energy(q)

    e0, p0 = energy(q, v), plant.momentum(q, v)
    for _ in range(2000):  # 0.5 s at h = 2.5e-4
        q, v = _rk_step(plant, q, v, u, 2.5e-4, plant.acceleration(q, v, u), "rk4")
    assert abs(q[seg2[2]] - q[plant.layout.segments[0][2]]) > 1e-4  # it did bend
    assert abs(energy(q, v) - e0) / e0 < 1e-6
    assert np.max(np.abs(plant.momentum(q, v) - p0)) < 1e-8 * max(np.linalg.norm(p0), 1.0)


def test_flexible_object_measured_pose_is_the_composite_at_rest():
    from micbench.scenario.loading import scenario_from_dict

    plant = Plant(scenario_from_dict(_flexible_raw()))
    q, v = plant.initial_state()
    plant.prepare(q, v)
    x, xd = plant.object_pose(q, v)
    rigid = Plant(load_scenario("scenarios/impact.yaml"))
    assert x == pytest.approx(rigid.object_pose(*rigid.initial_state())[0], abs=1e-12)
    assert xd == pytest.approx(np.zeros(3), abs=1e-12)


def test_flexible_object_mass_must_be_the_composite():
    from micbench.scenario.loading import scenario_from_dict

    raw = _flexible_raw()
    raw["object"]["mass"] = 3.5
    with pytest.raises(Exception, match=r"object\.mass: mass and inertia must be the segments' composite values .*: mass 3 kg, inertia 0.5 kg m\^2"):
        scenario_from_dict(raw)


@pytest.mark.parametrize("controller", ["ic", "oic", "mic"])
def test_flexible_object_impact_runs(controller):
    r = simulate(load_scenario("scenarios/flexible_object.yaml", ["simulation.duration=2"]), controller)
    assert r.status == "ok", r.message
    assert 0.9 < compute_metrics(r)["first_contact_time"] < 1.2
    assert compute_metrics(r)["constraint_drift_max"] < 1e-6


def test_mic_gives_the_free_flying_base_the_same_impedance():
    # Eq. 18-19 with the base rows: exact model and force, no saturation -> Eq. 22 holds at the base too
    ov = ["base.mode=free_flying", "base.mass=200.0", "base.inertia=50.0", "base.force_limit=1e5", "base.torque_limit=1e5",
          "estimator.type=exact", "simulation.duration=4"] + [f"arms.{a}.links.{k}.torque_limit=1e4" for a in (0, 1) for k in (0, 1, 2)]
    scenario = load_scenario("scenarios/rigid_impact.yaml", ov)
    mic, oic = simulate(scenario, "mic"), simulate(scenario, "oic")
    fc_rms = float(np.sqrt(np.mean(mic.signals["fc_x"] ** 2)))
    assert fc_rms > 1.0
    assert compute_metrics(mic)["impedance_residual_rms_base"] < 1e-6 * fc_rms
    assert np.ptp(mic.signals["base_x"]) > 0.01          # the base yields like the object
    # OIC holds the base with an impedance that has no contact term: its residual is the contact force itself
    assert compute_metrics(oic)["impedance_residual_rms_base"] == pytest.approx(float(np.sqrt(np.mean(
        oic.signals["fc_x"] ** 2 + oic.signals["fc_y"] ** 2 + oic.signals["fc_n"] ** 2))), rel=1e-3)
    assert np.ptp(oic.signals["base_x"]) < 1e-5
