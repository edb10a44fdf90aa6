"""Grasps closed for you: q0 left out (or auto) is solved so that every grasp closes at t = 0 (micbench.plant.closing).

The shipped scenarios' hand-solved angles are found again where the solution
is unique (a 6-joint arm given its grasp's orientation, a 3-joint planar arm
given its weld's angle); every solved grasp closes to 1e-10; a grasp out of
reach is named with its distance; joint limits hold; the posture decides a
redundant arm; ``micbench pose`` prints angles that, pasted back, give the
same run; the same scenario gives the same numbers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from micbench.errors import ScenarioError
from micbench.plant.closing import CLOSING_TOLERANCE, close_grasps
from micbench.plant.model import build_model
from micbench.plant.plant import Plant
from micbench.rotations import rpy_matrix, rpy_of
from micbench.scenario import load_scenario, scenario_from_dict
from tests.robots_extra import scenario_params

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
SPATIAL_FILES = sorted((ROOT / "scenarios" / "spatial").glob("*.yaml"))


def _wrapped(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _auto_at_hand_solved_placement(scn, orientations=True):
    """The scenario with every q0 left out, the object at the pose its hand-solved q0 put it at and (``orientations``)
    each grasp given the end-effector orientation the hand-solved q0 had."""
    plant = Plant(scn)
    pose = plant.object_pose(plant.q0, plant.v0)[0]
    pin.framesForwardKinematics(plant.model, plant.data, plant.q0)
    Ro = rpy_matrix(pose[3:]) if scn.space == "spatial" else None
    grasps = []
    for g in scn.grasps:
        Re = plant.data.oMf[plant.frames["ee"][g.arm - 1]].rotation
        if scn.space == "spatial":
            orientation = tuple(rpy_of(Ro.T @ Re))
        else:
            orientation = float(np.arctan2(Re[1, 0], Re[0, 0]) - pose[2])
        grasps.append(dataclasses.replace(g, orientation=orientation) if orientations else g)
    init = dataclasses.replace(scn.object.initial, at_grasp=None, orientation=None, pose=tuple(pose))
    arms = tuple(dataclasses.replace(a, q0=None) for a in scn.arms)
    hand = [plant.q0[idx].copy() for idx in plant.layout.arms]
    return dataclasses.replace(scn, arms=arms, grasps=tuple(grasps), object=dataclasses.replace(scn.object, initial=init)), hand


@pytest.mark.parametrize("path", scenario_params(SPATIAL_FILES))
def test_auto_q0_finds_the_hand_solved_angles_of_the_shipped_3d_scenarios(path):
    """Each 6-joint arm given its grasp's orientation has one solution near its posture: the file's own angles, to
    1e-9 (modulo 2 pi, the DH joints having no limits); a robot's file (q0 left out, 7-joint arms among them) gives its
    solved angles again from the pose they put the object at; every grasp closes to 1e-10."""
    scn, hand = _auto_at_hand_solved_placement(load_scenario(path))
    plant = Plant(scn, source=str(path))
    closure = plant.closure
    assert all(closure.solved) and max(closure.residuals) <= CLOSING_TOLERANCE
    for a, idx in enumerate(plant.layout.arms):
        assert np.max(np.abs(_wrapped(plant.q0[idx] - hand[a]))) < 1e-9, (a, plant.q0[idx], hand[a])
    plant.check_initial_grasps(tol=CLOSING_TOLERANCE)  # (the plant's own check, at the tolerance)
    assert plant.constraint_error(plant.q0) < 2 * CLOSING_TOLERANCE


@pytest.mark.parametrize("path", scenario_params(SPATIAL_FILES))
def test_auto_q0_closes_the_shipped_3d_scenarios_with_the_orientation_left_free(path):
    """Without an orientation a weld keeps whatever it starts at: only the positions are solved, and they close."""
    scn, _ = _auto_at_hand_solved_placement(load_scenario(path), orientations=False)
    plant = Plant(scn)
    assert max(plant.closure.residuals) <= CLOSING_TOLERANCE
    assert np.max(np.abs(plant.constraint_residual(plant.q0))) <= CLOSING_TOLERANCE


def test_at_grasp_with_an_auto_q0_stands_that_arm_at_its_posture_and_solves_the_others():
    scn = load_scenario(ROOT / "scenarios/spatial/spatial_impact.yaml")
    given = Plant(scn)
    # arm 1 given (it places the object), arm 2 solved onto the object so placed, given its weld's orientation
    _, hand = _auto_at_hand_solved_placement(scn)
    pin.framesForwardKinematics(given.model, given.data, given.q0)
    Ro = given.data.oMf[given.frames["object"]].rotation
    R2 = given.data.oMf[given.frames["ee"][1]].rotation
    grasps = (scn.grasps[0], dataclasses.replace(scn.grasps[1], orientation=tuple(rpy_of(Ro.T @ R2))))
    one = dataclasses.replace(scn, arms=(scn.arms[0], dataclasses.replace(scn.arms[1], q0=None)), grasps=grasps)
    plant = Plant(one)
    assert plant.closure.solved == (False, True) and plant.closure.residuals[1] <= CLOSING_TOLERANCE
    assert np.max(np.abs(_wrapped(plant.q0[plant.layout.arms[1]] - hand[1]))) < 1e-9
    # both left out: arm 1 stands at its posture (zero: DH joints have no limits), the object at its end-effector
    both = dataclasses.replace(scn, arms=tuple(dataclasses.replace(a, q0=None) for a in scn.arms))
    plant = Plant(both)
    assert plant.closure.solved == (False, True)
    assert np.array_equal(plant.q0[plant.layout.arms[0]], np.zeros(6))
    assert max(plant.closure.residuals) <= CLOSING_TOLERANCE and plant.constraint_error(plant.q0) <= CLOSING_TOLERANCE


def test_a_planar_weld_finds_the_hand_solved_angles_and_a_redundant_arm_takes_its_posture():
    """rigid_impact.yaml's 3-joint arms given their welds' angles: the file's angles again. Holding a pivot (2 rows,
    3 joints) the arm is redundant: two postures give two closed solutions, each nearer its own posture."""
    scn, hand = _auto_at_hand_solved_placement(load_scenario(ROOT / "scenarios/rigid_impact.yaml"))
    # (a 3-link weld has two solutions, elbow up and down: the posture, the file's angles rounded to 0.1 rad, picks one)
    scn = dataclasses.replace(scn, arms=tuple(dataclasses.replace(a, posture=tuple(np.round(hand[k], 1))) for k, a in enumerate(scn.arms)))
    plant = Plant(scn)
    for a, idx in enumerate(plant.layout.arms):
        assert np.max(np.abs(_wrapped(plant.q0[idx] - hand[a]))) < 1e-9
    pivots = tuple(dataclasses.replace(g, type="pivot", orientation=None) for g in scn.grasps)
    solutions = []
    postures = [(2.4, -2.0, -0.4), (2.8, -2.3, -0.6)]
    for posture in postures:
        arms = (dataclasses.replace(scn.arms[0], posture=posture), scn.arms[1])
        p = Plant(dataclasses.replace(scn, arms=arms, grasps=pivots))
        assert p.closure.residuals[0] <= CLOSING_TOLERANCE
        solutions.append(p.q0[p.layout.arms[0]])
    assert np.max(np.abs(solutions[0] - solutions[1])) > 0.01  # (one redundant joint: the postures 0.3-0.4 rad apart move it this much)
    for k in range(2):
        assert np.linalg.norm(solutions[k] - postures[k]) < np.linalg.norm(solutions[1 - k] - postures[k])


def test_an_unreachable_grasp_is_one_line_naming_it_and_how_far():
    """A planar 2-link arm (0.7 m + 0.7 m from its first joint) cannot reach a point 2.4 m away: the closest its
    end-effector comes is 1.0 m, and the message says so, naming the grasp."""
    scn = load_scenario(ROOT / "scenarios/impact.yaml", ["arms.1.q0=auto"])
    plant = Plant(scn)
    shoulder = plant.data.oMi[plant.model.getJointId("arm2_joint1")].translation[:2]
    reach = sum(link.length for link in scn.arms[1].links)
    # grasp point 2 moved (in the object frame) to reach + 1 m from arm 2's shoulder, along the line from it to the object
    pose = plant.object_pose(plant.q0, plant.v0)[0]
    direction = (pose[:2] - shoulder) / np.linalg.norm(pose[:2] - shoulder)
    point = shoulder + direction * (reach + 1.0) - pose[:2]
    c, s = np.cos(-pose[2]), np.sin(-pose[2])
    local = [c * point[0] - s * point[1], s * point[0] + c * point[1]]
    far = dataclasses.replace(scn, object=dataclasses.replace(scn.object, grasp_points=(scn.object.grasp_points[0], tuple(local))))
    with pytest.raises(ScenarioError) as exc:
        Plant(far, source="impact.yaml")
    message = str(exc.value)
    assert message.startswith("impact.yaml: grasps.1: arm 2 cannot reach grasp point 2: the closest its end-effector comes "
                              "(within its joint limits) is 1 m") and "\n" not in message, message
    assert exc.value.field == "grasps.1"


def test_joint_limits_hold_and_a_limit_in_the_way_is_held_at(tmp_path):
    """six_dof_arm.urdf with joint 2 limited above the angle the unlimited solution takes: the solution closes with
    joint 2 at the limit's edge, every joint within its limits."""
    text = (ROOT / "robots/six_dof_arm.urdf").read_text()
    data = yaml.safe_load((ROOT / "scenarios/spatial/spatial_urdf_impact.yaml").read_text())
    data["arms"][1]["q0"] = "auto"
    free = scenario_from_dict(data, source="s.yaml", root=ROOT / "scenarios/spatial")
    unlimited = Plant(free).q0[Plant(free).layout.arms[1]]
    lower = float(unlimited[1]) + 0.1
    start = text.index('<joint name="joint2"')
    limit_at = text.index("<limit", start)
    end = text.index("/>", limit_at) + 2
    limited = text[:limit_at] + f'<limit effort="200.0" lower="{lower!r}" upper="{lower + 1.0!r}" velocity="3.0"/>' + text[end:]
    (tmp_path / "arm.urdf").write_text(limited)
    data["arms"][1]["urdf"] = str(tmp_path / "arm.urdf")
    data["arms"][1]["posture"] = [float(x) for x in unlimited]  # (clipped into the limits: joint 2 at its lower limit)
    plant = Plant(scenario_from_dict(data, source="s.yaml", root=ROOT / "scenarios/spatial"))
    idx = plant.layout.arms[1]
    q = plant.q0[idx]
    lo, hi = plant.model.lowerPositionLimit[idx], plant.model.upperPositionLimit[idx]
    assert plant.closure.residuals[1] <= CLOSING_TOLERANCE
    assert np.all(q >= lo) and np.all(q <= hi)
    assert q[1] == pytest.approx(lower, abs=1e-9)  # (the limit in the way: held at it)


def test_micbench_pose_prints_yaml_that_pasted_back_gives_the_same_run(capsys):
    from micbench.cli import main
    from micbench.sim import simulate

    path = ROOT / "scenarios/spatial/spatial_urdf_impact.yaml"
    sets = ["arms.1.q0=auto", "simulation.duration=0.05"]
    with pytest.raises(SystemExit) as exc:
        main(["pose", str(path), *sum((["--set", s] for s in sets), [])])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    printed = yaml.safe_load(out)
    q_arm2 = printed["arms"][1]["q0"]
    assert printed["arms"][1]["name"] == "arm2" and len(q_arm2) == 6
    assert "grasps.1 (arm 2, point 2, pivot):" in out and "NOT CLOSED" not in out
    auto = load_scenario(path, sets)
    pasted = load_scenario(path, [sets[1], f"arms.1.q0={q_arm2}"])
    assert np.array_equal(Plant(auto).q0, Plant(pasted).q0)
    runs = [simulate(s, "mic", engine="python") for s in (auto, pasted)]
    assert runs[0].status == runs[1].status == "ok"
    for key, series in runs[0].signals.items():
        assert np.array_equal(series, runs[1].signals[key], equal_nan=True), key


def test_micbench_pose_of_an_unreachable_grasp_prints_the_closest_angles_then_one_error_line(capsys):
    from micbench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["pose", str(ROOT / "scenarios/impact.yaml"), "--set", "object.grasp_points=[[-0.5, 0.0], [3.5, 0.0]]"])
    captured = capsys.readouterr()
    assert exc.value.code == 2 and "NOT CLOSED" in captured.out
    assert captured.err.count("\n") == 1 and "grasps.1: arm 2 cannot reach grasp point 2" in captured.err


def test_the_same_scenario_gives_the_same_angles():
    scn = load_scenario(ROOT / "scenarios/spatial/spatial_free_motion.yaml", ["arms.0.q0=auto", "arms.1.q0=auto",
                                                                              "object.initial.at_grasp=null",
                                                                              "object.initial.orientation=null",
                                                                              "object.initial.pose=[1.3, 0, 0, 0, 0, 0]"])
    first = [close_grasps(*build_model(scn), scn) for _ in range(2)]
    assert all(np.array_equal(a, b) for a, b in zip(first[0].q0, first[1].q0))
    assert np.array_equal(Plant(scn).q0, Plant(scn).q0)


def test_an_explicit_q0_that_does_not_close_says_what_to_do():
    path = ROOT / "scenarios/spatial/spatial_urdf_impact.yaml"
    scn = load_scenario(path, ["arms.1.q0=[0.2, 0.4, -0.15, 0.15, -0.24, 3.1]"])
    with pytest.raises(ScenarioError) as exc:
        Plant(scn).check_initial_grasps(source=str(path))
    message = str(exc.value)
    assert "m from arm 2's end-effector; a pivot grasp must start closed: leave out arms.1.q0 (or write q0: auto)" in message
    assert f"micbench pose {path}" in message
    far = load_scenario(path, ["arms.1.q0=[0.2, 0.4, -0.15, 0.15, -0.24, 3.1]", "object.grasp_points=[[0, 0.25, 0], [0, -5.0, 0]]"])
    with pytest.raises(ScenarioError, match=r"no angles of arm 2 close it \(the closest its end-effector comes is 3\.\d+ m\)"):
        Plant(far).check_initial_grasps(source=str(path))
    # a grasp's orientation is held at t = 0 by the check as well
    turned = load_scenario(path, ["grasps.1.orientation=[0.3, 0.0, 0.0]"])
    with pytest.raises(ScenarioError, match=r"starts arm 2's end-effector \d\.\d+ rad from grasp 2's orientation"):
        Plant(turned).check_initial_grasps(source=str(path))


@pytest.mark.parametrize("sets, field, words", [
    (["arms.0.q0=automatic"], "arms.0.q0", "or auto (left out: solved"),
    (["arms.0.posture=[0.1, 0.2]"], "arms.0.posture", "one angle per link (6), got 2"),
    (["grasps.0.orientation=[0.1, 0.2]"], "grasps.0.orientation", "list of 3 numbers"),
    (["grasps.0.orientation=[0.0, 0.0, 0.0]"], "grasps.0.orientation", "object.initial.at_grasp"),
])
def test_the_new_fields_are_checked(sets, field, words):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(ROOT / "scenarios/spatial/spatial_impact.yaml", sets)
    assert exc.value.field == field and words in str(exc.value), str(exc.value)


def test_an_rcc_grasp_takes_no_orientation():
    with pytest.raises(ScenarioError, match=r"grasps\.1\.orientation: applies to pivot and rigid grasps only"):
        load_scenario(ROOT / "scenarios/impact.yaml", ["grasps.1.orientation=0.5"])
