"""Spatial arm building blocks: DH and URDF arms reduce to the planar plant's arms."""

import numpy as np
import pinocchio as pin
import pytest

from micbench.errors import ScenarioError
from micbench.plant.building import DHLink, add_dh_arm, add_urdf_arm, dh_transform, new_model
from micbench.plant.model import RobotModel
from micbench.scenario.loading import load_scenario

pytestmark = pytest.mark.physics

SCENARIO = load_scenario("scenarios/impact.yaml")  # fixed base, Table 1's arms
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
PLANAR_ROWS = [0, 1, 5]  # x, y, rotation about z


def _mount(arm):
    x, y, theta = arm.mount
    return pin.SE3(pin.utils.rotate("z", theta), np.array([x, y, 0.0]))


def _planar_links(arm):
    # in the plane: a = length, alpha = d = theta0 = 0; the CM on the link's x axis, I_zz the planar inertia
    return [DHLink(a=k.length, alpha=0.0, d=0.0, theta0=0.0, mass=k.mass, com=(k.com, 0.0, 0.0),
                   inertia=(0.01, k.inertia, k.inertia), torque_limit=k.torque_limit) for k in arm.links]


def _planar_reference(q, v):
    robot = RobotModel(SCENARIO)
    robot.update(q, v)
    _, J, _ = robot.ee_terms()
    return robot.H, robot.C, J


def _spatial_terms(model, ee_frames, q, v):
    data = model.createData()
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    H = np.triu(data.M) + np.triu(data.M, 1).T
    J = np.vstack([pin.getFrameJacobian(model, data, f, LWA)[PLANAR_ROWS] for f in ee_frames])
    return H, data.nle.copy(), J


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dh_arms_in_the_plane_are_the_planar_arms(seed):
    model = new_model()
    ee = []
    for a, arm in enumerate(SCENARIO.arms):
        _, frame = add_dh_arm(model, 0, _mount(arm), _planar_links(arm), f"arm{a + 1}")
        ee.append(frame)
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-3, 3, model.nq), rng.uniform(-2, 2, model.nv)
    H, C, J = _spatial_terms(model, ee, q, v)
    H_ref, C_ref, J_ref = _planar_reference(q, v)
    np.testing.assert_allclose(H, H_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(C, C_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-12)
    assert list(model.effortLimit) == [100.0] * 4


def test_a_urdf_arm_is_the_same_arm():
    arm = SCENARIO.arms[0]  # robots/two_link_planar.urdf is Table 1's arm 1
    dh = new_model()
    _, dh_ee = add_dh_arm(dh, 0, _mount(arm), _planar_links(arm), "arm1")
    urdf, joints, urdf_ee = add_urdf_arm(new_model(), "robots/two_link_planar.urdf", 0, _mount(arm), "ee", "arm1")
    assert [urdf.names[j] for j in joints] == ["arm1_joint1", "arm1_joint2"]
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        for a, b in zip(_spatial_terms(dh, [dh_ee], q, v), _spatial_terms(urdf, [urdf_ee], q, v)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_dh_transform_is_the_standard_convention():
    T = dh_transform(a=0.4, alpha=np.pi / 2, d=0.3, theta0=np.pi / 2)
    # Rz(pi/2) Tz(0.3) Tx(0.4) Rx(pi/2): the next origin is at Rz(pi/2) (0.4, 0, 0) + (0, 0, 0.3) = (0, 0.4, 0.3),
    # and its axes are rotated by Rz(pi/2) Rx(pi/2)
    np.testing.assert_allclose(T.translation, [0.0, 0.4, 0.3], atol=1e-15)
    np.testing.assert_allclose(T.rotation @ [0, 0, 1], pin.utils.rotate("z", np.pi / 2) @ pin.utils.rotate("x", np.pi / 2) @ [0, 0, 1])


def test_bad_urdf_files_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/>")
    with pytest.raises(ScenarioError):
        add_urdf_arm(new_model(), bad, 0, pin.SE3.Identity(), "ee", "arm1")
    with pytest.raises(ScenarioError, match="no link 'tool'"):
        add_urdf_arm(new_model(), "robots/two_link_planar.urdf", 0, pin.SE3.Identity(), "tool", "arm1")
    prismatic = tmp_path / "prismatic.urdf"
    prismatic.write_text(open("robots/two_link_planar.urdf").read().replace('name="joint2" type="revolute"', 'name="joint2" type="prismatic"'))
    with pytest.raises(ScenarioError, match="revolute"):
        add_urdf_arm(new_model(), prismatic, 0, pin.SE3.Identity(), "ee", "arm1")


def _spatial_copy_of(scenario, plant):
    """The planar scenario's arms, object and exact grasps, built with the spatial blocks (frames closed at t = 0)."""
    from micbench.plant.building import Grasp, add_free_body

    model = new_model()
    ee = [add_dh_arm(model, 0, _mount(arm), _planar_links(arm), f"arm{a + 1}")[1] for a, arm in enumerate(scenario.arms)]
    obj = scenario.object
    joint, _ = add_free_body(model, "object", obj.mass, (0.05, 0.05, obj.inertia))
    q0, _ = plant.initial_state()
    x, y, th = q0[plant.layout.object]
    data = model.createData()
    qs = _to_spatial(plant, q0, np.zeros_like(q0))[0]
    pin.framesForwardKinematics(model, data, qs)
    grasps = []
    for g in scenario.grasps:
        R_obj = pin.utils.rotate("z", th)
        p = np.array([*obj.grasp_points[g.point - 1], 0.0])
        R_rel = R_obj.T @ data.oMf[ee[g.arm - 1]].rotation  # the grasp frame matches the end-effector's at t = 0
        fid = model.addFrame(pin.Frame(f"grasp{g.point}", joint, 0, pin.SE3(R_rel, p), pin.FrameType.OP_FRAME))
        grasps.append(Grasp(ee[g.arm - 1], fid, g.type))
    return model, grasps


def _to_spatial(plant, q, v):
    """Planar (joints, x, y, theta) and rates -> spatial joints + free-flyer (position, quaternion; body twist)."""
    arms = np.concatenate(plant.layout.arms)
    x, y, th = q[plant.layout.object]
    xd, yd, thd = v[plant.layout.object]
    c, s = np.cos(th), np.sin(th)
    q_s = np.concatenate([q[arms], [x, y, 0.0, 0.0, 0.0, np.sin(th / 2), np.cos(th / 2)]])
    v_s = np.concatenate([v[arms], [c * xd + s * yd, -s * xd + c * yd, 0.0, 0.0, 0.0, thd]])
    return q_s, v_s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spatial_grasps_reduce_to_the_planar_plant(seed):
    # rigid_impact.yaml: two rigid grasps, fixed base; planar states that satisfy the grasps, random torques
    from micbench.plant import Plant
    from micbench.plant.building import constrained_acceleration, grasp_rows

    scenario = load_scenario("scenarios/rigid_impact.yaml")
    plant = Plant(scenario)
    model, grasps = _spatial_copy_of(scenario, plant)
    data = model.createData()
    rng = np.random.default_rng(seed)
    q, _ = plant.initial_state()
    Jc = plant.prepare(q, np.zeros_like(q))[1]
    N = np.linalg.svd(Jc)[2][Jc.shape[0]:].T  # the grasps' null space
    v = N @ rng.standard_normal(N.shape[1])
    u = rng.uniform(-50, 50, plant.nu)
    qdd = plant.acceleration(q, v, u)

    q_s, v_s = _to_spatial(plant, q, v)
    pin.computeAllTerms(model, data, q_s, v_s)
    pin.updateFramePlacements(model, data)
    _, _, violation = grasp_rows(model, data, v_s, grasps, 50.0)
    assert np.max(np.abs(violation)) < 1e-12  # the same closed grasps
    tau = np.concatenate([u, np.zeros(6)])
    a = constrained_acceleration(model, data, q_s, v_s, tau, grasps)
    arms = np.concatenate(plant.layout.arms)
    np.testing.assert_allclose(a[:len(arms)], qdd[arms], rtol=1e-9, atol=1e-9)
    # the object: world acceleration from the body twist's rate, a_world = R (a_lin + w x v_lin)
    th = q[plant.layout.object][2]
    R = pin.utils.rotate("z", th)
    lin = R @ (a[len(arms):len(arms) + 3] + np.cross(v_s[-3:], v_s[len(arms):len(arms) + 3]))
    np.testing.assert_allclose([lin[0], lin[1], a[-1]], qdd[plant.layout.object], rtol=1e-9, atol=1e-9)
    assert abs(lin[2]) < 1e-9 and np.max(np.abs(a[len(arms) + 3:len(arms) + 5])) < 1e-9  # it stays in the plane


def _spatial_system(floating):
    """Two 3-D arms (non-planar DH links) on a base (fixed, or a free 200 kg body) holding a free object by two pivots."""
    from micbench.plant.building import Grasp, add_free_body

    model = new_model()
    base = 0
    if floating:
        base, _ = add_free_body(model, "base", 200.0, (40.0, 50.0, 60.0))
    links = [DHLink(0.0, np.pi / 2, 0.4, 0.0, 8.0, (0.0, -0.2, 0.0), (0.3, 0.05, 0.3), 100.0),
             DHLink(0.9, 0.0, 0.0, 0.3, 6.0, (0.45, 0.0, 0.0), (0.02, 0.5, 0.5), 100.0),
             DHLink(0.8, -np.pi / 2, 0.1, -0.2, 4.0, (0.4, 0.0, 0.05), (0.02, 0.3, 0.3), 100.0)]
    ee = []
    for a, y in enumerate((-0.6, 0.6)):
        mount = pin.SE3(pin.utils.rotate("z", 0.4 if a == 0 else -0.4), np.array([0.0, y, 0.5]))
        ee.append(add_dh_arm(model, base, mount, links, f"arm{a + 1}")[1])
    obj, _ = add_free_body(model, "object", 3.0, (0.3, 0.4, 0.5))
    q = pin.neutral(model)
    rng = np.random.default_rng(5)
    arm_q = [model.joints[model.getJointId(f"arm{a}_joint{j}")].idx_q for a in (1, 2) for j in (1, 2, 3)]
    q[arm_q] = rng.uniform(-0.8, 0.8, 6)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    points = [data.oMf[f].translation.copy() for f in ee]
    centre = np.mean(points, axis=0)
    oq = model.joints[obj].idx_q
    q[oq:oq + 3] = centre
    grasps = []
    for a, p in enumerate(points):
        fid = model.addFrame(pin.Frame(f"grasp{a + 1}", obj, 0, pin.SE3(np.eye(3), p - centre), pin.FrameType.OP_FRAME))
        grasps.append(Grasp(ee[a], fid, "pivot"))
    return model, grasps, q


@pytest.mark.parametrize("floating", [False, True])
def test_spatial_grasped_system_conserves_energy_and_momentum(floating):
    from micbench.plant.building import constrained_acceleration, grasp_rows, rkmk4_step

    model, grasps, q = _spatial_system(floating)
    data = model.createData()
    pin.computeAllTerms(model, data, q, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    Jc, _, violation = grasp_rows(model, data, np.zeros(model.nv), grasps, 50.0)
    assert np.max(np.abs(violation)) < 1e-12
    N = np.linalg.svd(Jc)[2][np.linalg.matrix_rank(Jc):].T
    v = N @ np.random.default_rng(1).standard_normal(N.shape[1]) * 0.3

    def kinetic(q, v):
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        return 0.5 * v @ M @ v

    def momentum(q, v):
        return pin.computeCentroidalMomentum(model, data, q, v).vector.copy()

    def acc(qq, vv):
        return constrained_acceleration(model, data, qq, vv, np.zeros(model.nv), grasps)

    E0, h0 = kinetic(q, v), momentum(q, v)
    drift = 0.0
    for _ in range(1000):  # 1 s at 1 ms, no torques, no gravity
        q, v = rkmk4_step(model, q, v, 1e-3, acc)
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        drift = max(drift, np.max(np.abs(grasp_rows(model, data, v, grasps, 50.0)[2])))
    assert abs(kinetic(q, v) - E0) < 1e-6 * E0
    assert drift < 1e-6
    if floating:  # nothing outside acts: linear and angular momentum stay
        assert np.max(np.abs(momentum(q, v) - h0)) < 1e-8 * max(1.0, np.max(np.abs(h0)))


def test_rkmk4_is_fourth_order_on_a_tumbling_body():
    # a torque-free asymmetric body: halving the step divides the error by about 16 (the naive average of
    # tangent vectors from different configurations would give 4)
    from micbench.plant.building import add_free_body, rkmk4_step

    model = new_model()
    add_free_body(model, "body", 3.0, (0.3, 0.4, 0.5))
    data = model.createData()

    def acc(q, v):
        return pin.aba(model, data, q, v, np.zeros(6)).copy()

    def run(h):
        q, v = pin.neutral(model), np.array([0.1, 0.2, 0.3, 1.0, 2.0, 0.5])
        for _ in range(int(round(1.0 / h))):
            q, v = rkmk4_step(model, q, v, h, acc)
        return q

    reference = run(1e-3)
    errors = [np.linalg.norm(pin.difference(model, reference, run(h))) for h in (0.04, 0.02)]
    assert 12 < errors[0] / errors[1] < 20


def _trajectory_gap(step, seconds=1.0):
    """Largest difference of joint angles and object pose between the planar and spatial rigid_impact systems."""
    from micbench.plant import Plant
    from micbench.plant.building import constrained_acceleration, rkmk4_step
    from micbench.sim.steps import integrate_sample

    scenario = load_scenario("scenarios/rigid_impact.yaml", [f"simulation.step={step}"])
    sim = scenario.simulation
    plant = Plant(scenario)
    model, grasps = _spatial_copy_of(scenario, plant)
    data = model.createData()
    q, _ = plant.initial_state()
    Jc = plant.prepare(q, np.zeros_like(q))[1]
    N = np.linalg.svd(Jc)[2][Jc.shape[0]:].T
    v = N @ np.random.default_rng(0).standard_normal(N.shape[1]) * 0.2
    u = np.random.default_rng(1).uniform(-20, 20, plant.nu)  # held torques
    q_s, v_s = _to_spatial(plant, q, v)
    tau = np.concatenate([u, np.zeros(6)])
    arms, obj = np.concatenate(plant.layout.arms), plant.layout.object
    n = len(arms)
    gap = 0.0
    for _ in range(int(round(seconds / sim.control_period))):
        q, v = integrate_sample(plant, sim, q, v, u, plant.acceleration(q, v, u))
        for _ in range(sim.substeps):
            q_s, v_s = rkmk4_step(model, q_s, v_s, sim.step,
                                  lambda qq, vv: constrained_acceleration(model, data, qq, vv, tau, grasps, sim.baumgarte_frequency))
        theta = 2 * np.arctan2(q_s[n + 5], q_s[n + 6])  # a rotation about z only
        diff = np.concatenate([q_s[:n] - q[arms], q_s[n:n + 2] - q[obj][:2], [theta - q[obj][2]]])
        gap = max(gap, float(np.max(np.abs(diff))), abs(q_s[n + 2]))
    return gap


def test_spatial_and_planar_trajectories_agree():
    # rigid_impact.yaml's welded system under held torques for 1 s, planar RK4 against spatial RKMK4: the
    # gap is the two integrators' truncation error (it falls 16x per halving of the step), below 1e-9 at 0.5 ms
    coarse, fine = _trajectory_gap(1e-3), _trajectory_gap(5e-4)
    assert fine < 1e-9
    assert 12 < coarse / fine < 20
