"""Real robots (robot: panda, ur5, xarm7, jaco2): each read from its URDF in example-robot-data with its own numbers.

The values are compared with the URDF's XML read here, apart from the loader:
joint counts, position and torque limits, masses (the fingers' and the hand's
fixed on the last body), the mount, the end-effector link; a missing extra is
one line naming the field; the URDF loader's rules that real files need
(continuous joints, joints off the chain locked, massless links written out)
are checked on the shipped six_dof_arm.urdf, which needs no extra.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from micbench.errors import ScenarioError
from micbench.plant.model import build_model
from micbench.plant.plant import Plant
from micbench.scenario import load_scenario, scenario_from_dict
from micbench.scenario import robots as robots_module
from micbench.scenario.robots import ROBOTS, robots_missing
from tests.robots_extra import NEEDS_ROBOTS, names_a_robot

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
SPATIAL = ROOT / "scenarios" / "spatial"
ROBOT_SCENARIOS = [p for p in sorted(SPATIAL.glob("*.yaml")) if names_a_robot(p)]  # the shipped files that name a robot
needs_robots = pytest.mark.skipif(bool(robots_missing()), reason=NEEDS_ROBOTS)


def _with_robot(name, mount=(0.5, 0.35, 0.0, 0.0, 0.0, 0.0), base="fixed", **arm):
    """spatial_urdf_impact.yaml with arm 1 a real robot (q0 left out), the file's arm 2 kept."""
    scn = load_scenario(SPATIAL / "spatial_urdf_impact.yaml", [f"base.mode={base}"])
    a1 = dataclasses.replace(scn.arms[0], **{"urdf": None, "ee_link": None, "robot": name, "q0": None, "qd0": None, "mount": mount,
                                            **arm})
    return dataclasses.replace(scn, arms=(a1, scn.arms[1]))


def _chain(root, ee_link):
    """The URDF's joints from its root to ``ee_link``, root first, as XML elements."""
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    chain, link = [], ee_link
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    return chain[::-1]


def _mass(link):
    m = link.find("inertial/mass")
    return 0.0 if m is None else float(m.get("value"))


@needs_robots
@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_each_robot_is_read_with_its_urdf_numbers(name):
    """Joint count, limits and torque limits along the chain, and every link's mass, as the XML says; the plant's
    actuator limits are the URDF's efforts."""
    robot = ROBOTS[name]
    scn = _with_robot(name)
    path = scn.urdf_path(scn.arms[0])
    xml = ElementTree.parse(path).getroot()
    moving = [j for j in _chain(xml, robot.ee_link) if j.get("type") != "fixed"]
    model, layout, frames = build_model(scn, include_object=False)
    idx = layout.arms[0]
    assert len(idx) == len(moving) == robot.joints
    assert model.frames[frames["ee"][0]].name == f"arm1_{robot.ee_link}"
    effort = [float(j.find("limit").get("effort")) for j in moving]
    assert np.array_equal(model.effortLimit[idx], effort)
    for k, j in enumerate(moving):
        lim = j.find("limit")
        if j.get("type") == "continuous":  # a revolute joint without limits
            assert model.lowerPositionLimit[idx[k]] == -np.inf and model.upperPositionLimit[idx[k]] == np.inf
        else:
            assert model.lowerPositionLimit[idx[k]] == float(lim.get("lower"))
            assert model.upperPositionLimit[idx[k]] == float(lim.get("upper"))
    # every link's mass is somewhere: the root's on the base (the universe, on a fixed base), the rest on the chain's
    # bodies; the last body carries its link's, the fixed links' beyond it and the locked fingers'
    total = sum(_mass(link) for link in xml.findall("link"))
    arm_bodies = sum(model.inertias[model.joints[j].id].mass for j in range(1, model.njoints) if model.names[j].startswith("arm1_"))
    root_link = moving[0].find("parent").get("link")
    on_root = _mass(next(link for link in xml.findall("link") if link.get("name") == root_link))
    assert arm_bodies == pytest.approx(total - on_root, rel=1e-12) and arm_bodies > 1.0
    assert model.inertias[0].mass >= on_root  # (the root link fixed to the fixed base: the universe)
    last = moving[-1].find("child").get("link")
    assert model.inertias[model.getJointId(f"arm1_{moving[-1].get('name')}")].mass >= _mass(
        next(link for link in xml.findall("link") if link.get("name") == last))
    plant = Plant(scn)
    assert np.array_equal(plant.command_limit[:robot.joints], effort)


@needs_robots
def test_the_panda_hand_and_fingers_are_fixed_mass_on_link_7():
    """The hand (fixed, 0.73 kg) and the two prismatic fingers (locked, 15 g each) are link 7's: 0.735522 + 0.73 + 0.03."""
    model, layout, _ = build_model(_with_robot("panda"), include_object=False)
    assert model.inertias[model.getJointId("arm1_panda_joint7")].mass == pytest.approx(0.735522 + 0.73 + 2 * 0.015, rel=1e-12)
    assert not any("finger" in model.names[j] for j in range(1, model.njoints))
    assert len(layout.arms[0]) == 7 and model.existFrame("arm1_panda_leftfinger")  # (its frame kept, on link 7)


@needs_robots
def test_a_robot_is_mounted_where_the_mount_says_on_a_moving_base():
    """The end-effector's world pose is base pose * mount * the URDF's own forward kinematics, on a free-flying base."""
    mount = (0.4, -0.2, 0.3, 0.2, 1.1, -0.4)
    scn = _with_robot("ur5", mount=mount, base="free_flying", posture=(0.3, -1.2, 1.4, -0.5, 0.7, 0.1))
    scn = dataclasses.replace(scn, base=dataclasses.replace(scn.base, pose=(0.1, 0.2, -0.3, 0.05, -0.1, 0.2)))
    model, layout, frames = build_model(scn, include_object=False)
    q = np.zeros(model.nq)
    from micbench.plant.model import free_coordinates, pose_se3

    q[layout.base] = free_coordinates(scn.base.pose)
    qa = np.array([0.3, -1.2, 1.4, -0.5, 0.7, 0.1])
    q[layout.arms[0]] = qa
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    alone = pin.buildModelFromUrdf(str(scn.urdf_path(scn.arms[0])))
    d2 = alone.createData()
    pin.framesForwardKinematics(alone, d2, qa)
    expected = pose_se3(scn.base.pose) * pose_se3(mount) * d2.oMf[alone.getFrameId("tool0")]
    assert np.allclose(data.oMf[frames["ee"][0]].homogeneous, expected.homogeneous, atol=1e-12)


@needs_robots
def test_ee_link_overrides_the_default_and_an_unknown_link_is_named():
    scn = _with_robot("panda", ee_link="panda_link8")
    model, _, frames = build_model(scn, include_object=False)
    assert model.frames[frames["ee"][0]].name == "arm1_panda_link8"
    with pytest.raises(ScenarioError, match=r"panda\.urdf: has no link 'flange' for the end-effector"):
        build_model(_with_robot("panda", ee_link="flange"), include_object=False)


@needs_robots
def test_a_robot_s_urdf_is_among_the_input_files():
    """Sweeps and manifests fingerprint a robot's URDF as they do a urdf arm's."""
    scn = _with_robot("xarm7")
    files = scn.input_files()
    path = str(scn.urdf_path(scn.arms[0]))
    assert path.endswith("xarm7.urdf") and len(files[path]) == 64
    assert str(ROOT / "scenarios" / "spatial" / "../../robots/six_dof_arm.urdf") in files


def _raw(name="spatial_urdf_impact.yaml"):
    import yaml

    return yaml.safe_load((SPATIAL / name).read_text())


def test_a_missing_extra_is_one_line_naming_the_field_and_what_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(robots_module, "_distribution", lambda: None)
    data = _raw()
    for key in ("urdf", "ee_link", "q0"):
        del data["arms"][0][key]
    data["arms"][0]["robot"] = "panda"
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(data, source="s.yaml", root=SPATIAL)
    assert str(exc.value) == "s.yaml: arms.0.robot: the robot models need the robots extra: pip install 'micbench[robots]'"
    # from the command line: that line, exit 2, no traceback
    import yaml

    from micbench.cli import main

    path = tmp_path / "s.yaml"
    data["arms"][1]["urdf"] = str(ROOT / "robots" / "six_dof_arm.urdf")
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SystemExit) as code:
        main(["pose", str(path)])
    err = capsys.readouterr().err
    assert code.value.code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "arms.0.robot: the robot models need the robots extra: pip install 'micbench[robots]'" in err


def test_an_unknown_robot_lists_the_catalogue():
    data = _raw()
    del data["arms"][0]["urdf"], data["arms"][0]["ee_link"]
    data["arms"][0]["robot"] = "canadarm2"
    with pytest.raises(ScenarioError, match=r"arms\.0\.robot: must be one of panda, ur5, xarm7, jaco2; got 'canadarm2'"):
        scenario_from_dict(data, source="s.yaml", root=SPATIAL)


# --------------------------------------------------------------------------
# the loader's rules for real files, on the shipped arm (no extra needed)
# --------------------------------------------------------------------------
URDF_TEXT = (ROOT / "robots" / "six_dof_arm.urdf").read_text()


def _six_dof(tmp_path, text):
    (tmp_path / "arm.urdf").write_text(text)
    data = _raw()
    for arm in data["arms"]:
        arm["urdf"] = str(tmp_path / "arm.urdf")
    return scenario_from_dict(data, source="s.yaml", root=SPATIAL)


def _terms(scn, q):
    model, layout, _ = build_model(scn, include_object=False)
    data = model.createData()
    pin.crba(model, data, q)
    M = data.M.copy()
    M[np.tril_indices(len(q), -1)] = M.T[np.tril_indices(len(q), -1)]
    return model, layout, M, pin.rnea(model, data, q, np.linspace(-1, 1, len(q)), np.zeros(len(q)))


def test_a_continuous_joint_is_a_revolute_joint_without_limits(tmp_path):
    """The same arm with joints 1 and 6 continuous: one angle each, the same mass matrix and bias forces, no limits."""
    (tmp_path / "a").mkdir()
    base = _six_dof(tmp_path / "a", URDF_TEXT)
    text = URDF_TEXT.replace('<joint name="joint1" type="revolute">', '<joint name="joint1" type="continuous">') \
                    .replace('<joint name="joint6" type="revolute">', '<joint name="joint6" type="continuous">')
    assert text != URDF_TEXT
    (tmp_path / "b").mkdir()
    cont = _six_dof(tmp_path / "b", text)
    q = np.random.default_rng(3).uniform(-2, 2, 12)
    m1, l1, M1, b1 = _terms(base, q)
    m2, l2, M2, b2 = _terms(cont, q)
    assert m2.nq == m2.nv == 12
    assert np.allclose(M1, M2, rtol=0, atol=1e-12) and np.allclose(b1, b2, rtol=0, atol=1e-12)
    lo = m2.lowerPositionLimit[l2.arms[0]]
    assert lo[0] == -np.inf and lo[5] == -np.inf and np.isfinite(lo[1:5]).all()


def test_joints_off_the_chain_are_locked_their_links_fixed_on_the_chain(tmp_path):
    """A prismatic finger on link 6 (0.2 kg) is locked: six joints still, link 6 carries 0.5 + 0.2 kg."""
    finger = ('<link name="finger"><inertial><origin xyz="0 0 0.05"/><mass value="0.2"/>'
              '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>'
              '<joint name="finger_joint" type="prismatic"><parent link="link6"/><child link="finger"/>'
              '<origin xyz="0 0.02 0.1"/><axis xyz="0 1 0"/><limit effort="20" lower="0" upper="0.04" velocity="0.1"/></joint>'
              '<link name="massless_frame"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
              '</inertial></link><joint name="frame_joint" type="fixed"><parent link="link6"/><child link="massless_frame"/>'
              '<axis xyz="0 0 0"/></joint>')
    text = URDF_TEXT.replace("</robot>", finger + "</robot>")
    scn = _six_dof(tmp_path, text)
    model, layout, _ = build_model(scn, include_object=False)
    assert len(layout.arms[0]) == 6 and not model.existJointName("arm1_finger_joint")
    assert model.inertias[model.getJointId("arm1_joint6")].mass == pytest.approx(0.7, rel=1e-12)
    # a finger with 0 mass but an inertia is still refused by name
    bad = text.replace('<mass value="0.2"/>', '<mass value="0"/>')
    with pytest.raises(ScenarioError, match=r"link 'finger': inertial mass: must be a positive number"):
        build_model(_six_dof(tmp_path, bad), include_object=False)


# --------------------------------------------------------------------------
# the robot scenarios run: the plant and the loop take 7-joint arms
# --------------------------------------------------------------------------
class _AnyArmLaw:
    """A Jacobian-transpose law that never forms J_C, on nothing but the plant layer's RobotModel: each end-effector's
    spring-damper toward its initial pose carried by the desired object translation (an exponential trajectory), a
    free-flying base held by a spring-damper (its wrench through the base frame's Jacobian)."""

    def __init__(self, scn):
        from micbench.plant.model import RobotModel

        self.robot, self.traj = RobotModel(scn), scn.trajectory

    def _desired(self, t):
        start, final = np.asarray(self.traj.start[:3]), np.asarray(self.traj.final[:3])
        decay = np.exp(-t / self.traj.time_constant)
        return final + (start - final) * decay, -(start - final) * decay / self.traj.time_constant

    def initial_state(self, m):
        rob = self.robot
        rob.update(m.q, m.v)
        poses, _, _ = rob.ee_terms()
        self.p0, self.R0 = poses[:, :3].copy(), rob.ee_rotations()
        self.base0 = rob.base_terms()[0].copy() if rob.base_actuated else None
        return np.zeros(0)

    def step(self, t, m, state):
        rob = self.robot
        rob.update(m.q, m.v)
        x_des, xd_des = self._desired(t)
        poses, J, _ = rob.ee_terms()
        R = rob.ee_rotations()
        Q = np.zeros(rob.n)
        K, D = np.array([800.0] * 3 + [80.0] * 3), np.array([120.0] * 3 + [12.0] * 3)
        for a in range(rob.n_arms):
            Ja = J[6 * a:6 * a + 6]
            e = np.concatenate([self.p0[a] + x_des - self._desired(0.0)[0] - poses[a, :3], pin.log3(self.R0[a] @ R[a].T)])
            Q += Ja.T @ (K * e + D * (np.concatenate([xd_des, np.zeros(3)]) - Ja @ m.v))
        nb = len(rob.layout.base)
        if self.base0 is None:
            return Q[nb:], state, {"contact_force_estimate": np.full(6, np.nan)}
        Mb, Jb, _ = rob.base_terms()
        wrench = 2000.0 * np.concatenate([self.base0.translation - Mb.translation, pin.log3(self.base0.rotation @ Mb.rotation.T)]) \
            - 2000.0 * (Jb @ m.v)
        Jbb = Jb[:, :nb]
        # the base's command is the wrench at its frame; the arms' generalised force from the base's spring is its joints'
        Q += Jb.T @ wrench
        return np.concatenate([np.linalg.solve(Jbb.T, Q[:nb]), Q[nb:]]), state, {"contact_force_estimate": np.full(6, np.nan)}


@needs_robots
@pytest.mark.parametrize("path", ROBOT_SCENARIOS, ids=lambda p: p.stem)
def test_the_robot_scenarios_close_their_grasps_and_run_under_a_law_without_j_c(path):
    """Each file's q0 is left out and solved (to 1e-10, within the limits); 0.3 s under the law above is ok, the exact
    grasps hold, and the object follows the desired motion."""
    from micbench.sim import simulate

    scn = load_scenario(path, ["simulation.duration=0.3"])
    assert all(arm.q0 is None for arm in scn.arms)
    plant = Plant(scn, source=str(path))
    assert max(plant.closure.residuals) <= 1e-10 and all(plant.closure.solved)
    for a, idx in enumerate(plant.layout.arms):
        q = plant.q0[idx]
        assert np.all(q >= plant.model.lowerPositionLimit[idx]) and np.all(q <= plant.model.upperPositionLimit[idx])
    result = simulate(scn, "jt_any_arm", controller_obj=_AnyArmLaw(scn), engine="python")
    assert result.status == "ok", result.message
    assert np.max(result.signals["constraint_drift"]) < 1e-6
    # the desired x moves 0.045-0.052 m in 0.3 s in these files: the object follows, at least a fifth of the way
    moved = result.signals["obj_x"][-1] - result.signals["obj_x"][0]
    assert moved > 0.01, moved
