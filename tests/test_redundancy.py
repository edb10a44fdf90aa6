"""Redundant arms: the dynamically consistent task-space law (docs/control-laws.md, "Redundant arms").

Where an arm has more joints than its end-effector controls, every law acts
through task_space_command: Q = J^T Lambda (rhs + J H^-1 C) + J^T F +
(I - J^T Jbar^T) tau_0. It gives the task exactly the acceleration asked for
whatever the null-space torque, a square J_C gives today's law operation for
operation, MIC keeps Eq. 22 at the object and the end-effectors through the
impact, the posture torque changes the joints and not the task, and without
it the null space drifts, which the joint-excursion metric reports.
"""


import numpy as np
import pytest
import yaml

from micbench.analysis.metrics import compute_metrics
from micbench.controllers.base import task_space_command
from micbench.errors import NumericalError
from micbench.plant.plant import Plant
from micbench.scenario.loading import scenario_from_dict
from micbench.scenario.overrides import apply_overrides
from micbench.sim.loop import simulate
from micbench.sim.sensors import SensorModel
from micbench.sim.steps import build_controller, control_sample

pytestmark = pytest.mark.physics

RIGID = "scenarios/rigid_impact.yaml"


class _Law:
    name = "test"

    @staticmethod
    def solve_task(t, J, rhs):
        return np.linalg.solve(J, rhs)


def _random_problem(rng, m, n):
    A = rng.normal(size=(n, n))
    H = A @ A.T + n * np.eye(n)
    return H, rng.normal(size=n), rng.normal(size=(m, n)), rng.normal(size=m), rng.normal(size=m), rng.normal(size=n)


@pytest.mark.parametrize("m, n", [(2, 3), (3, 4), (6, 7), (6, 9), (12, 14)])
def test_the_task_gets_its_acceleration_whatever_the_null_torque(m, n):
    rng = np.random.default_rng(m * 100 + n)
    H, C, J, rhs, wrench, tau0 = _random_problem(rng, m, n)
    for null in (None, tau0, 1e3 * tau0):
        Q = task_space_command(_Law, 0.0, H, C, J, rhs, wrench, null)
        qdd = np.linalg.solve(H, Q - C - J.T @ wrench)  # the end-effectors feel -wrench back
        np.testing.assert_allclose(J @ qdd, rhs, rtol=0, atol=1e-9 * (1 + np.abs(rhs).max()))
    with_torque = np.linalg.solve(H, task_space_command(_Law, 0.0, H, C, J, rhs, wrench, tau0))
    without = np.linalg.solve(H, task_space_command(_Law, 0.0, H, C, J, rhs, wrench, None))
    assert np.linalg.norm(with_torque - without) > 1e-3  # (the joints do move differently: the torque is not nothing)
    np.testing.assert_allclose(J @ with_torque, J @ without, rtol=0, atol=1e-10 * np.abs(J @ without).max())


def test_a_square_task_is_todays_law_operation_for_operation():
    rng = np.random.default_rng(7)
    H, C, J, rhs, wrench, tau0 = _random_problem(rng, 6, 6)
    today = H @ _Law.solve_task(0.0, J, rhs) + C + J.T @ wrench
    assert np.array_equal(task_space_command(_Law, 0.0, H, C, J, rhs, wrench, tau0), today)


def test_a_rank_deficient_redundant_task_is_a_singularity():
    rng = np.random.default_rng(3)
    H, C, J, rhs, wrench, _ = _random_problem(rng, 3, 4)
    J[2] = J[0] + J[1]
    with pytest.raises(NumericalError, match="J_C is singular"):
        task_space_command(_Law, 0.0, H, C, J, rhs, wrench)


def rigid_redundant(extra=(), *, base=None):
    """rigid_impact.yaml with each arm's last link split in two (straight at t = 0): the same motion, one joint more."""
    with open(RIGID, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    data["name"] = "rigid_redundant"
    for arm in data["arms"]:
        last = arm["links"][-1]
        half = {"length": last["length"] / 2, "com": last["length"] / 4, "mass": last["mass"] / 2, "inertia": last["inertia"] / 4,
                "torque_limit": 1e4}
        arm["links"] = [dict(link, torque_limit=1e4) for link in arm["links"][:-1]] + [dict(half), dict(half)]
        arm["q0"] = list(arm["q0"]) + [0.0]
        arm["qd0"] = [0.0] * len(arm["links"])
    if base is not None:
        data["base"].update(base)
    data["estimator"] = {"type": "exact"}
    return scenario_from_dict(apply_overrides(data, list(extra)), source="rigid_redundant", root="scenarios")


#: the planar rigid scenario's floor of the Eq. 22 residual, RMS over the run / RMS contact force: 6.9e-7 with the square
#: 3-link arms (rigid_impact.yaml, exact estimate), 2.6e-6 with the split 4-link ones, whatever the integration step (1 ms
#: to 0.25 ms), the Baumgarte frequency or the posture gains, and the same to three digits when the square arms' law is
#: computed through the redundant formula: a floor of the planar plant's, not of the law's (it grows from 1e-12 N at t = 0
#: to about 1e-6 N before contact in both; in 3-D the ratio is 3.4e-9)
PLANAR_FLOOR = 1e-5


@pytest.mark.parametrize("controller", ["mic", "oic"])
def test_the_target_impedance_holds_through_the_impact_on_redundant_arms(controller):
    # exact model and contact force, rigid grasps, no saturation: Eq. 22 at the object and at both end-effectors, at
    # the planar plant's floor (PLANAR_FLOOR); 3-D below holds it to 1e-6
    r = simulate(rigid_redundant(["simulation.duration=3"]), controller)
    m = compute_metrics(r)
    assert r.status == "ok", r.message
    fc = float(np.sqrt(np.mean(r.signals["fc_x"] ** 2)))
    assert fc > 10.0 and m["first_contact_time"] is not None  # (through the impact)
    for key in ("impedance_residual_rms_object", "impedance_residual_rms_ee1", "impedance_residual_rms_ee2"):
        assert m[key] < PLANAR_FLOOR * fc, (key, m[key], fc)


@pytest.mark.parametrize("controller", ["mic", "oic"])
def test_the_generalised_jacobian_law_is_redundant_too_on_a_floating_base(controller):
    r = simulate(rigid_redundant(["walls=[]", "simulation.duration=2"], base={"mode": "free_floating", "mass": 200.0, "inertia": 50.0}),
                 controller)
    m = compute_metrics(r)
    assert r.status == "ok", r.message
    scale = float(np.sqrt(np.mean(r.signals["err_x"] ** 2))) * r.scenario.impedance.K_p[0]
    for key in ("impedance_residual_rms_object", "impedance_residual_rms_ee1", "impedance_residual_rms_ee2"):
        assert m[key] < PLANAR_FLOOR * scale, (key, m[key])


def test_the_posture_torque_moves_the_joints_and_not_the_end_effectors():
    # the plant itself (grasps closed, the wall touching): the same state, the same law with and without its posture torque
    # (at t = 0, moving, with a posture away from the initial joints: the posture torque is far from zero)
    scn = rigid_redundant(["simulation.duration=1.5", "arms.0.qd0=[0.3, -0.2, 0.1, 0.4]", "arms.1.qd0=[-0.1, 0.2, 0.3, -0.4]"])
    plant = Plant(scn)
    q, v = plant.initial_state()
    posture = [float(x) + 0.2 for arm in scn.arms for x in arm.q0]
    outcomes = []
    for gains in ([f"controllers.mic.posture={posture}"], ["controllers.mic.null_stiffness=0", "controllers.mic.null_damping=0"]):
        variant = rigid_redundant(["simulation.duration=1.5", "arms.0.qd0=[0.3, -0.2, 0.1, 0.4]",
                                   "arms.1.qd0=[-0.1, 0.2, 0.3, -0.4]", *gains])
        ctrl = build_controller(variant, "mic")
        sensors = SensorModel(variant.sensors, variant.simulation.control_rate, variant.seed)
        step = control_sample(plant, ctrl, sensors, 0.0, q, v, None, np.zeros(plant.nu))
        assert ctrl.redundant
        ctrl.robot.update(step.measurement.q, step.measurement.v)
        _, J, Jdv = ctrl.task_jacobian(0.0, step.measurement.q)
        robot = plant._robot_index
        outcomes.append((step.u, step.after.qdd[robot], J @ step.after.qdd[robot] + Jdv))
    (u0, qdd0, a0), (u1, qdd1, a1) = outcomes
    assert np.abs(u0 - u1).max() > 1e-3 and np.abs(qdd0 - qdd1).max() > 1e-6  # the posture torque acts on the joints ...
    np.testing.assert_allclose(a0, a1, rtol=0, atol=1e-9 * np.abs(a0).max())  # ... and not on the end-effectors


def test_without_a_posture_torque_the_null_space_drifts_and_the_metric_says_how_far():
    held = simulate(rigid_redundant(["simulation.duration=3"]), "mic")
    free = simulate(rigid_redundant(["simulation.duration=3", "controllers.mic.null_stiffness=0", "controllers.mic.null_damping=0"]),
                    "mic")
    assert held.status == "ok" and free.status in ("ok", "diverged")  # (a result either way, with its message)
    # held: the joints move as the task needs (the largest excursion is arm 2's shoulder); free: two joints of each arm
    # counter-rotate without bound (6.6 rad in 3 s)
    ex_held, ex_free = compute_metrics(held)["joint_excursion_max"], compute_metrics(free)["joint_excursion_max"]
    assert ex_held < 3.5 and ex_free > 2 * ex_held, (ex_held, ex_free)
    assert np.ptp(free.signals["q_1_4"]) > 3.0 and np.ptp(held.signals["q_1_4"]) < 0.5  # (the split joint: the null space)


def spatial_redundant(extra=()):
    """spatial_impact.yaml's 6-joint DH arms with a seventh joint: a second forearm roll, coaxial with the fourth (zero
    length: the same arm at t = 0, with a one-dimensional null space), torque limits out of reach."""
    with open("scenarios/spatial/spatial_impact.yaml", encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    data["name"] = "spatial_redundant"
    for arm in data["arms"]:
        dh = [dict(link, torque_limit=1e4) for link in arm["dh"]]
        roll = {"a": 0.0, "alpha": 0.0, "d": 0.0, "theta0": 0.0, "mass": 0.5, "com": [0.0, 0.0, 0.0],
                "inertia": [0.001, 0.001, 0.001], "torque_limit": 1e4}
        arm["dh"] = dh[:3] + [roll] + dh[3:]
        arm["q0"] = list(arm["q0"][:3]) + [0.0] + list(arm["q0"][3:])
    data["estimator"] = {"type": "exact"}
    return scenario_from_dict(apply_overrides(data, list(extra)), source="spatial_redundant", root="scenarios/spatial")


@pytest.mark.parametrize("controller", ["mic", "oic"])
def test_a_3d_redundant_arm_holds_the_impedance_through_the_impact(controller):
    # (the base's thrusters out of reach too: nothing saturates)
    r = simulate(spatial_redundant(["simulation.duration=2.5", "base.force_limit=1e5", "base.torque_limit=1e5"]), controller)
    m = compute_metrics(r)
    assert r.status == "ok", r.message
    fc = float(np.sqrt(np.mean(r.signals["fc_x"] ** 2)))
    assert fc > 1.0 and m["first_contact_time"] is not None
    for key in ("impedance_residual_rms_object", "impedance_residual_rms_ee1", "impedance_residual_rms_ee2"):
        assert m[key] < 1e-6 * fc, (key, m[key], fc)


def test_a_redundant_arm_needs_no_square_jacobian_in_a_law_that_does_not_use_one():
    r = simulate(rigid_redundant(["simulation.duration=0.5"]), "examples.jt_pd_example:JacobianTransposePD")
    assert r.status == "ok", r.message


def test_a_law_that_does_not_invert_j_c_runs_on_an_arm_with_too_few_joints():
    # a 2-joint arm welded to the object: its end-effector controls three coordinates with two joints. MIC cannot invert
    # J_C (a failed run, the reason given); the Jacobian-transpose plug-in needs no inverse and runs
    from micbench.scenario.loading import load_scenario

    scn = load_scenario(RIGID, ["arms.0.links=[{length: 1.0, com: 0.5, mass: 5.0, inertia: 0.4, torque_limit: 100.0}, {length: 1.0, "
                                "com: 0.5, mass: 5.0, inertia: 0.4, torque_limit: 100.0}]", "arms.0.q0=[2.0, -2.0]",
                                "arms.0.qd0=[0.0, 0.0]", "arms.1.q0=auto", "walls=[]", "simulation.duration=0.3"])
    mic = simulate(scn, "mic")
    assert mic.status == "failed" and "only 5 actuated coordinates" in mic.message
    jt = simulate(scn, "examples.jt_pd_example:JacobianTransposePD")
    assert jt.status == "ok", jt.message


def test_oic_holds_the_object_impedance_exactly_with_two_redundant_pandas():
    # dual_panda_servicer.yaml: two 7-joint Pandas (real URDFs) welded to the payload on a free-flying bus, through the
    # impact on the docking face, exact estimate, thrusters out of reach (nothing saturates). OIC imposes the object's
    # impedance only: its residual there is rounding. (MIC's, 2.4e-5 of the contact force at the payload, is not: the
    # payload turns a little in contact, and with finite rotation the end-effectors' impedances and the object's cannot
    # all hold at once, square arms or redundant: on spatial_impact.yaml a turning desired motion leaves 0.03 N.)
    from micbench.scenario.loading import load_scenario
    from micbench.scenario.robots import robots_missing
    from tests.robots_extra import NEEDS_ROBOTS

    if robots_missing():
        pytest.skip(NEEDS_ROBOTS)
    scn = load_scenario("scenarios/spatial/dual_panda_servicer.yaml", ["estimator.type=exact", "base.force_limit=1e6",
                                                                        "base.torque_limit=1e6", "simulation.duration=2"])
    r = simulate(scn, "oic")
    m = compute_metrics(r)
    assert r.status == "ok" and m["first_contact_time"] is not None
    assert max(v for k, v in m.items() if k.startswith("saturation_fraction")) == 0.0
    fc = float(np.sqrt(np.mean(r.signals["fc_x"] ** 2)))
    assert m["impedance_residual_rms_object"] < 1e-6 * fc, (m["impedance_residual_rms_object"], fc)
