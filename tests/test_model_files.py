"""Model files are checked like scenario fields: a URDF's masses, inertias, origins, axes and limits are held to the
bounds of the DH fields they stand for, and any complaint of the URDF parser is a one-line error naming the file and
the element (issue 22, item 6)."""

import copy
import re

import numpy as np
import pinocchio as pin
import pytest
import yaml

from micbench.errors import ScenarioError
from micbench.plant.building import add_urdf_arm, new_model
from micbench.scenario import scenario_from_dict
from micbench.scenario.fields import MAX_MAGNITUDE, MIN_POSITIVE

pytestmark = pytest.mark.unit

URDF = open("robots/six_dof_arm.urdf").read()
LINK2_INERTIAL = '<mass value="6.0"/>\n      <inertia ixx="0.011" ixy="0" ixz="0" iyy="0.185" iyz="0" izz="0.185"/>'
DH_SCENARIO = yaml.safe_load(open("scenarios/spatial/spatial_impact.yaml"))


def _urdf(tmp_path, old, new, name="arm.urdf"):
    assert old in URDF, old
    path = tmp_path / name
    path.write_text(URDF.replace(old, new, 1))
    return path


def _load(path):
    return add_urdf_arm(new_model(), path, 0, pin.SE3.Identity(), "tool", "arm1")


def _urdf_with_link2(tmp_path, mass="6.0", inertia=("0.011", "0", "0", "0.185", "0", "0.185")):
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return _urdf(tmp_path, LINK2_INERTIAL, f'<mass value="{mass}"/>\n      <inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" '
                                           f'iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>')


@pytest.mark.parametrize("old, new, element", [
    ('<mass value="6.0"/>', '<mass value="nan"/>', r"link 'link2': inertial mass: must be a positive number \(finite\), got nan"),
    ('<mass value="6.0"/>', '<mass value="inf"/>', r"link 'link2': inertial mass: .*finite"),
    ('<mass value="6.0"/>', '<mass value="-inf"/>', r"link 'link2': inertial mass: "),
    ('<mass value="6.0"/>', '<mass value="1e30"/>', r"link 'link2': inertial mass: .*at most 1e\+12, got 1e\+30"),
    ('<mass value="6.0"/>', '<mass value="-1"/>', r"link 'link2': inertial mass: must be a positive number, got -1"),
    ('<mass value="6.0"/>', '<mass value="0"/>', r"link 'link2': inertial mass: must be a positive number"),
    ('<mass value="6.0"/>', '<mass value="six"/>', r"link 'link2': inertial mass: must be a positive number, got 'six'"),
    ('<mass value="6.0"/>', '', r"link 'link2': inertial: has no <mass"),
    ('ixx="0.011"', 'ixx="nan"', r"link 'link2': inertial inertia ixx: .*finite"),
    ('iyz="0" izz="0.185"', 'iyz="inf" izz="0.185"', r"link 'link2': inertial inertia iyz: .*finite"),
    ('ixx="0.011"', 'ixx="5"', r"link 'link2': inertial inertia's principal moments.*triangle inequality"),
    ('ixx="0.073" ixy="0"', 'ixx="0.073" ixy="0.5"', r"link 'link1': inertial inertia's principal moments.*positive number"),
    ('<origin xyz="0.3 0.0 0.0" rpy="0 0 0"/>', '<origin xyz="nan 0.0 0.0" rpy="0 0 0"/>',
     r"link 'link2': inertial origin xyz: entry 0: .*finite"),
    ('xyz="0.6 0.0 0.0" rpy="0.0 0.0 0.0"', 'xyz="0.6 0.0 0.0" rpy="0.0 inf 0.0"', r"joint 'joint3': origin rpy: entry 1: .*finite"),
    ('xyz="0.6 0.0 0.0" rpy="0.0 0.0 0.0"', 'xyz="0.6 nan 0.0" rpy="0.0 0.0 0.0"', r"joint 'joint3': origin xyz: entry 1: .*finite"),
    ('xyz="0.6 0.0 0.0" rpy="0.0 0.0 0.0"', 'xyz="0.6 1e13 0.0" rpy="0.0 0.0 0.0"', r"joint 'joint3': origin xyz: .*at most 1e\+12"),
    ('xyz="0.6 0.0 0.0" rpy="0.0 0.0 0.0"', 'xyz="0.6 0.0" rpy="0.0 0.0 0.0"', r"joint 'joint3': origin xyz: must be a list of 3"),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', r"joint 'joint1': axis xyz: must be a non-zero vector"),
    ('<axis xyz="0 0 1"/>', '<axis xyz="0 nan 1"/>', r"joint 'joint1': axis xyz: entry 1: .*finite"),
    ('<limit effort="200.0"', '<limit effort="nan"', r"joint 'joint1': limit effort: .*finite"),
    ('<limit effort="200.0"', '<limit effort="0"', r"joint 'joint1': limit effort: must be a positive number"),
    ('<limit effort="200.0"', '<limit effort="1e300"', r"joint 'joint1': limit effort: .*at most 1e\+12"),
    ('velocity="10.0" lower="-6.3"', 'velocity="-1" lower="-6.3"', r"joint 'joint1': limit velocity: must be a number >= 0"),
    ('lower="-6.3" upper="6.3"', 'lower="-inf" upper="6.3"', r"joint 'joint1': limit lower: .*finite"),
    ('<link name="tool"/>', '<link name="tool"><visual><origin xyz="0 0 nan"/><geometry><box size="1 1 1"/></geometry></visual></link>',
     r"link 'tool': visual origin xyz: entry 2: .*finite"),
])
def test_a_bad_number_in_a_urdf_is_a_one_line_error_naming_the_file_and_the_element(tmp_path, old, new, element):
    path = _urdf(tmp_path, old, new)
    with pytest.raises(ScenarioError) as caught:
        _load(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert re.search(element, message), message


def test_the_shipped_urdfs_pass_the_checks():
    for path, ee in (("robots/six_dof_arm.urdf", "tool"), ("robots/two_link_planar.urdf", "ee")):
        model, joints, _ = add_urdf_arm(new_model(), path, 0, pin.SE3.Identity(), ee, "arm1")
        assert len(joints) in (2, 6) and all(np.isfinite(model.inertias[j].mass) and model.inertias[j].mass > 0 for j in joints)


def _dh_refuses(field, value):
    data = copy.deepcopy(DH_SCENARIO)
    data["arms"][0]["dh"][1][field] = value
    try:
        scenario_from_dict(data, root="scenarios/spatial")
    except ScenarioError as exc:
        assert exc.field == f"arms.0.dh.1.{field}", exc
        return True
    return False


def _urdf_refuses(path):
    try:
        _load(path)
    except ScenarioError:
        return True
    return False


MASSES = [6.0, MIN_POSITIVE, MIN_POSITIVE * 0.999, MAX_MAGNITUDE, MAX_MAGNITUDE * 1.001, 0.0, -6.0, 1e30, float("nan"),
          float("inf"), -float("inf")]


@pytest.mark.parametrize("mass", MASSES)
def test_a_urdf_mass_is_refused_exactly_where_a_dh_mass_is(tmp_path, mass):
    """One definition of the bounds: the URDF loader refuses a link mass if and only if the DH schema does."""
    dh = _dh_refuses("mass", mass)
    assert dh == (not MIN_POSITIVE <= mass <= MAX_MAGNITUDE)  # (the bound itself, so that the comparison is not vacuous)
    assert _urdf_refuses(_urdf_with_link2(tmp_path, mass=repr(mass))) == dh


MOMENTS = [(0.011, 0.185, 0.185), (1.0, 1.0, 2.0), (1.0, 1.0, 2.0 * (1 + 1e-9)), (1.0, 1.0, 1.0), (3.0, 1.0, 1.0),
           (1.0, 2.0, 3.0000001), (0.0, 1.0, 1.0), (-1.0, 1.0, 1.0), (MIN_POSITIVE * 0.5, 1.0, 1.0), (1e13, 1e13, 1e13)]


@pytest.mark.parametrize("moments", MOMENTS)
@pytest.mark.parametrize("rotated", [False, True])
def test_a_urdf_inertia_is_refused_exactly_where_dh_principal_moments_are(tmp_path, moments, rotated):
    """The tensor's principal moments obey the DH rule (positive, triangle inequality), whatever axes it is given in."""
    dh = _dh_refuses("inertia", list(moments))
    tensor = np.diag(moments)
    if rotated:  # the same body in axes turned about an oblique axis: off-diagonal entries, the same principal moments
        R = pin.exp3(np.array([0.3, -0.5, 0.7]))
        tensor = R @ tensor @ R.T
    # (the rotation's rounding, about 1e-16 of the largest moment, is far inside the cases' margins of 1e-9)
    entries = [repr(float(tensor[i, j])) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
    assert _urdf_refuses(_urdf_with_link2(tmp_path, inertia=entries)) == dh


def test_a_parser_complaint_is_an_error_naming_the_element_and_nothing_reaches_stderr(tmp_path, capfd):
    # '1_0' is a number to Python but not to urdfdom, which says so on stderr and would load the link massless
    path = _urdf(tmp_path, '<mass value="6.0"/>', '<mass value="1_0"/>')
    with pytest.raises(ScenarioError, match=r"link 'link2': the URDF parser \(urdfdom\) complains: .*mass \[1_0\] is not a float"):
        _load(path)
    bogus = _urdf(tmp_path, '<joint name="joint6" type="revolute">', '<joint name="joint6" type="bogus">', "bogus.urdf")
    with pytest.raises(ScenarioError, match=r"bogus.urdf: joint 'joint6': the URDF parser \(urdfdom\) complains: .*bogus"):
        _load(bogus)
    assert capfd.readouterr().err == ""


def test_a_nan_urdf_mass_stops_a_run_before_it_starts(tmp_path):
    """Before this check the run reported ok with the link massless; now simulate refuses it, naming file and link."""
    from micbench.sim.loop import simulate

    (tmp_path / "arm.urdf").write_text(URDF.replace('<mass value="6.0"/>', '<mass value="nan"/>'))
    data = yaml.safe_load(open("scenarios/spatial/spatial_urdf_impact.yaml"))
    for arm in data["arms"]:
        arm["urdf"] = "arm.urdf"
    data["simulation"]["duration"] = 0.01
    scenario = scenario_from_dict(data, root=tmp_path)  # (the scenario is valid: it is the model file that is not)
    with pytest.raises(ScenarioError, match=r"arm.urdf: link 'link2': inertial mass: must be a positive number \(finite\), got nan"):
        simulate(scenario, "mic")
