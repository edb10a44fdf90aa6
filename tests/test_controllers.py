"""MIC, the contact estimators and the registry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from micbench.analysis.metrics import compute_metrics
from micbench.controllers import controller_names, get_controller, register, unregister
from micbench.controllers.base import Controller, general_grasp_matrix, grasp_matrix, weighted_pseudoinverse
from micbench.controllers.estimators import ExactEstimator, FiniteDifferenceEstimator, LowPassEstimator
from micbench.controllers.task import desired_ee_motion, object_motion, point_motion
from micbench.errors import RegistrationError
from micbench.scenario.loading import load_scenario
from micbench.scenario.space import PLANAR, SPATIAL
from micbench.sim.loop import simulate

pytestmark = pytest.mark.unit

M = np.diag([3.0, 3.0, 0.5])
ZERO = np.zeros(3)


def _run_estimator(est, xs, xds, G_Fe):
    state = est.initial_state(xs[0], xds[0])
    out = []
    for x, xd in zip(xs, xds):
        fc, state = est.estimate(state, x=x, xd=xd, M=M, F_omega=ZERO, F_o=ZERO, G_Fe=G_Fe, true_force=np.array([1.0, 2.0, 3.0]))
        assert state.shape == (est.state_size,)
        out.append(fc)
    return np.array(out)


def test_second_difference_is_exact_for_constant_acceleration():
    T, dt = 1e-3, 1e-2
    a = np.array([0.7, -0.2, 0.1])
    t = np.arange(60) * T
    xs = 0.5 * a * t[:, None] ** 2
    est = FiniteDifferenceEstimator(dt, T, "second_difference")
    assert est.state_size == 3 * 20
    fc = _run_estimator(est, xs, a * t[:, None], G_Fe=np.array([1.0, 0.0, 0.0]))
    # after 2 dt of history the estimate is M a - G F_e exactly
    assert np.allclose(fc[20:], M @ a - [1.0, 0.0, 0.0], atol=1e-9)
    # A4: the history before t = 0 is the t = 0 pose, so the first estimate sees no motion
    assert np.allclose(fc[0], -np.array([1.0, 0.0, 0.0]))


def test_velocity_difference_is_exact_for_constant_acceleration():
    T, dt = 1e-3, 5e-3
    a = np.array([0.3, 0.4, -0.5])
    t = np.arange(30) * T
    fc = _run_estimator(FiniteDifferenceEstimator(dt, T, "velocity_difference"), 0.5 * a * t[:, None] ** 2, a * t[:, None], ZERO)
    assert np.allclose(fc[5:], M @ a, atol=1e-9)


def test_low_pass_reaches_a_step_with_its_time_constant():
    T, fcut = 1e-3, 5.0
    est = LowPassEstimator(1e-2, T, fcut)
    n = 400
    xs = np.zeros((n, 3))
    fc = _run_estimator(est, xs, xs, G_Fe=np.array([-2.0, 0.0, 0.0]))  # raw estimate: a step of +2 N
    tau = 1.0 / (2 * np.pi * fcut)
    k = int(round(tau / T))
    assert fc[k - 1, 0] == pytest.approx(2.0 * (1 - np.exp(-1)), rel=0.02)
    assert fc[-1, 0] == pytest.approx(2.0, rel=1e-4)


def test_exact_estimator_returns_the_truth():
    fc = _run_estimator(ExactEstimator(), np.zeros((3, 3)), np.zeros((3, 3)), ZERO)
    assert np.array_equal(fc[-1], [1.0, 2.0, 3.0])


def test_grasp_matrix_and_pseudoinverse():
    G = grasp_matrix(0.3, [(-0.3, 0.0), (0.3, 0.0)], ["pivot", "rcc"])
    assert G.shape == (3, 4)
    r = 0.3 * np.array([np.cos(0.3), np.sin(0.3)])
    assert np.allclose(G[:, 2:], [[1, 0], [0, 1], [-r[1], r[0]]])
    Gp = weighted_pseudoinverse(G, np.ones(4))
    assert np.allclose(G @ Gp, np.eye(3))
    assert np.allclose(Gp, np.linalg.pinv(G))  # W = I: the Moore-Penrose inverse
    Gw = weighted_pseudoinverse(G, [1.0, 1.0, 4.0, 4.0])
    assert np.allclose(G @ Gw, np.eye(3)) and not np.allclose(Gw, Gp)
    Gr = grasp_matrix(0.0, [(0.2, 0.1)], ["rigid"])
    assert np.allclose(Gr, [[1, 0, 0], [0, 1, 0], [-0.1, 0.2, 1]])


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-4.0, 4.0), points=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=1, max_size=4),
       kinds=st.lists(st.sampled_from(["pivot", "rcc", "rigid"]), min_size=4, max_size=4))
def test_the_planar_grasp_matrix_is_the_general_one_in_closed_form(theta, points, kinds):
    """The plane's closed-form G is the 6-D grasp blocks' rows (x, y, n_z) and each grasp's columns (one implementation
    of Eq. 7; the closed form only saves time)."""
    kinds = kinds[:len(points)]
    R = np.array([[np.cos(theta), -np.sin(theta), 0.0], [np.sin(theta), np.cos(theta), 0.0], [0.0, 0.0, 1.0]])
    general = general_grasp_matrix(R, points, kinds, PLANAR)
    assert np.allclose(grasp_matrix(theta, points, kinds), general, atol=1e-14)
    assert general_grasp_matrix(R, [(*p, 0.0) for p in points], kinds, SPATIAL).shape == (6, sum(6 if k == "rigid" else 3 for k in kinds))


@settings(max_examples=60, deadline=None)
@given(motion=st.lists(st.floats(-3.0, 3.0), min_size=9, max_size=9), point=st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
def test_the_planar_desired_ee_motion_is_the_rigid_point_motion_of_3d(motion, point):
    """desired_ee_motion (the plane, vectorised) gives what point_motion (3-D) gives for a body turning about z."""
    x, xd, xdd = np.array(motion[:3]), np.array(motion[3:6]), np.array(motion[6:])
    p, v, a = desired_ee_motion(x, xd, xdd, np.array([point]), np.zeros((1, 3)))
    lift = (lambda u: np.array([u[0], u[1], 0.0, 0.0, 0.0, u[2]]))  # yaw is theta
    general = point_motion(object_motion(lift(x), lift(xd), lift(xdd)), np.array([*point, 0.0]))
    np.testing.assert_allclose(p[0, :2], general[0][:2], atol=1e-12)
    np.testing.assert_allclose(v[0, :2], general[2][:2], atol=1e-12)
    np.testing.assert_allclose(a[0, :2], general[4][:2], atol=1e-11)
    np.testing.assert_allclose([v[0, 2], a[0, 2]], [general[3][2], general[5][2]], atol=1e-12)


@pytest.mark.parametrize("path", ["scenarios/free_flyer_impact.yaml", "scenarios/spatial/spatial_impact.yaml"])
def test_the_base_rows_are_the_base_frame_and_the_plane_has_them_in_closed_form(path):
    """An actuated base's rows of x~, J_C and Jdot_C qdot are its frame's (Pinocchio's), in the plane in closed form."""
    from micbench.sim.steps import build_controller

    ctrl = build_controller(load_scenario(path), "mic")
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v = rng.uniform(-0.5, 0.5, ctrl.robot.n), rng.uniform(-1, 1, ctrl.robot.n)
        ctrl.robot.update(q, v)
        x, J, bias = ctrl.base_terms(q)
        M, J_frame, bias_frame = ctrl.robot.base_terms()
        np.testing.assert_allclose(x, ctrl._frame_coordinates(M.translation, M.rotation), atol=1e-12)
        np.testing.assert_allclose(J, J_frame, atol=1e-12)
        np.testing.assert_allclose(bias, bias_frame, atol=1e-12)


def test_mic_under_exact_estimate_holds_the_object_impedance_in_steady_contact():
    # with the exact contact force, the steady contact force is -K_p e_x of the object (Eq. 8)
    r = simulate(load_scenario("scenarios/impact.yaml", ["estimator.type=exact", "simulation.duration=6"]))
    assert r.status == "ok"
    s = r.signals
    t, e_x = s["t"][-1], s["err_x"][-1]
    xd_des, xdd_des = np.exp(-t), -np.exp(-t)  # x_Gdes = 1 - exp(-t); the object is blocked (x' = x'' = 0)
    implied = -(10.0 * xdd_des + 300.0 * xd_des + 100.0 * e_x)  # Eq. 8: M_d e'' + K_d e' + K_p e + F_c = 0
    assert s["fc_x"][-1] == pytest.approx(implied, rel=2e-3)


def test_mic_on_free_flying_base_runs_and_holds_the_base():
    r = simulate(load_scenario("scenarios/impact.yaml", ["base.mode=free_flying", "simulation.duration=1.5"]))
    assert r.status == "ok", r.message
    assert 0.9 <= compute_metrics(r)["first_contact_time"] <= 1.2
    assert "f_base_x" in r.signals


def _planar_arm(n_links):
    link = "{length: 0.4, com: 0.2, mass: 4.0, inertia: 0.3, torque_limit: 100.0}"
    q0 = [2.0, -1.5, -0.2, 0.3][:n_links]
    return [f"arms.0.links=[{', '.join([link] * n_links)}]", f"arms.0.q0={q0}", f"arms.0.qd0={[0.0] * n_links}"]


def test_a_wrist_with_a_joint_to_spare_holds_its_orientation_relative_to_the_object():
    """A pivoted 3-link planar arm: its end-effector controls x, y and its angle (as a 3-D arm's wrist does), held at
    its initial angle relative to the object; J_C is square and MIC runs."""
    r = simulate(load_scenario("scenarios/impact.yaml", _planar_arm(3) + ["simulation.duration=1.0"]))
    assert r.status == "ok", r.message
    s = r.signals
    relative = s["ee1_phi"] - s["obj_theta"]
    assert abs(relative[0] - 0.3) < 1e-12  # q0 sums to 0.3 rad; the object starts at theta = 0
    assert np.max(np.abs(relative - relative[0])) < 0.05  # held near there (the impact disturbs it), not driven to 0


def test_an_arm_with_a_joint_to_spare_runs_in_the_null_space_of_its_task():
    # a 4-joint arm's pivoted end-effector controls 3 coordinates: J_C is 3x4 for that arm, and the law acts through the
    # dynamically consistent inverse with the posture held in the null space
    r = simulate(load_scenario("scenarios/impact.yaml", _planar_arm(4) + ["simulation.duration=0.3"]))
    assert r.status == "ok", r.message


def test_an_arm_with_too_few_joints_for_its_grasp_is_a_clear_failure_not_garbage():
    # a 2-joint arm welded to the object controls 3 coordinates with 2 joints: J_C has more rows than the robot has joints
    r = simulate(load_scenario("scenarios/rigid_impact.yaml", ["arms.0.links=[{length: 1.0, com: 0.5, mass: 5.0, inertia: 0.4, "
                                                               "torque_limit: 100.0}, {length: 1.0, com: 0.5, mass: 5.0, inertia: 0.4, "
                                                               "torque_limit: 100.0}]", "arms.0.q0=[2.0, -2.0]", "arms.0.qd0=[0.0, 0.0]",
                                                               "object.initial.at_grasp=1", "arms.1.q0=auto", "walls=[]",
                                                               "simulation.duration=0.1"]))
    assert r.status == "failed"
    assert "only 5 actuated coordinates" in r.message and "at t = 0.000 s" in r.message, r.message


def test_divergence_is_a_result():
    ov = ["impedance.M_d=[0.2,0.2,0.2]", "simulation.duration=2"]
    ov += [f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1)]
    r = simulate(load_scenario("scenarios/impact.yaml", ov))
    assert r.status == "diverged"
    assert r.message.startswith("diverged at t = ")
    assert len(r.signals["t"]) >= 1 and np.all(np.isfinite(r.signals["err_x"]))


def test_registry_knows_mic_through_its_entry_point():
    assert "mic" in controller_names()
    assert get_controller("mic").__name__ == "MultipleImpedanceController"
    assert get_controller("micbench.controllers.mic:MultipleImpedanceController") is get_controller("mic")


def test_registry_errors():
    with pytest.raises(RegistrationError, match="known: .*mic"):
        get_controller("nope")
    with pytest.raises(RegistrationError, match="cannot load"):
        get_controller("no_such_module:Thing")

    @register("test_dummy")
    class Dummy(Controller):
        pass

    try:
        with pytest.raises(RegistrationError, match="already registered"):
            @register("test_dummy")
            class Other(Controller):
                pass
    finally:
        unregister("test_dummy")
    with pytest.raises(RegistrationError, match="not a Controller subclass"):
        register("test_not_a_controller")(type("NotAController", (), {}))
    with pytest.raises(RegistrationError, match="letters, digits"):
        register("../escape")
