"""Spatial arm building blocks (issue 8, first part): DH and URDF arms reduce to the planar plant's arms."""

import numpy as np
import pinocchio as pin
import pytest

from micbench.errors import ScenarioError
from micbench.plant.model import RobotModel
from micbench.plant.spatial import DHLink, add_dh_arm, add_urdf_arm, dh_transform
from micbench.scenario import load_scenario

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
    model = pin.Model()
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
    dh = pin.Model()
    _, dh_ee = add_dh_arm(dh, 0, _mount(arm), _planar_links(arm), "arm1")
    urdf, joints, urdf_ee = add_urdf_arm(pin.Model(), "robots/two_link_planar.urdf", 0, _mount(arm), "ee", "arm1")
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
        add_urdf_arm(pin.Model(), bad, 0, pin.SE3.Identity(), "ee", "arm1")
    with pytest.raises(ScenarioError, match="no link 'tool'"):
        add_urdf_arm(pin.Model(), "robots/two_link_planar.urdf", 0, pin.SE3.Identity(), "tool", "arm1")
    prismatic = tmp_path / "prismatic.urdf"
    prismatic.write_text(open("robots/two_link_planar.urdf").read().replace('name="joint2" type="revolute"', 'name="joint2" type="prismatic"'))
    with pytest.raises(ScenarioError, match="revolute"):
        add_urdf_arm(pin.Model(), prismatic, 0, pin.SE3.Identity(), "ee", "arm1")
