"""Strictness of the scenario loader, overrides, the content hash and the CLI's error path."""

from __future__ import annotations

import copy
import re
import subprocess
import sys

import pytest
import yaml

from micbench.errors import ScenarioError
from micbench.scenario.loading import load_scenario, scenario_from_dict
from micbench.scenario.overrides import apply_overrides
from micbench.scenario.schema import Scenario

pytestmark = pytest.mark.unit


def write(tmp_path, data, name="scn.yaml"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def load_error(path, overrides=()) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    return info.value


def assert_one_line(exc, *fragments):
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, msg
    assert msg == msg.strip() and msg
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    return msg


# --------------------------------------------------------------------------
# the reference scenario
# --------------------------------------------------------------------------
def test_impact_loads(impact_path):
    scn = load_scenario(impact_path)
    assert isinstance(scn, Scenario)
    assert scn.name == "impact"
    assert scn.base.mode == "fixed"
    assert len(scn.arms) == 2 and [len(a.links) for a in scn.arms] == [2, 2]
    assert scn.arms[1].links[1].mass == 8.0
    assert scn.object.mass == 3.0 and scn.object.inertia == 0.5
    assert scn.object.grasp_points == ((-0.3, 0.0), (0.3, 0.0))
    assert [g.type for g in scn.grasps] == ["pivot", "rcc"]
    assert scn.walls[0].stiffness == 1.0e5 and scn.walls[0].normal == (-1.0, 0.0)
    assert scn.impedance.K_p == (100.0, 100.0, 100.0)
    assert scn.simulation.substeps == 1 and scn.simulation.samples == 10000


def test_yaml11_exponent_literal_is_a_number(impact_path, impact_raw, tmp_path):
    # PyYAML (YAML 1.1) reads 2.0e4 as the string '2.0e4'; the loader must take it as 20000.
    assert impact_raw["grasps"][1]["stiffness"] == ["2.0e4", "2.0e4"]
    scn = load_scenario(impact_path)
    assert scn.grasps[1].stiffness == (20000.0, 20000.0)
    assert all(type(k) is float for k in scn.grasps[1].stiffness)
    text = impact_path.read_text().replace("mass: 3.0\n", "mass: 3e0\n", 1)
    assert "mass: 3e0" in text
    assert load_scenario(write(tmp_path, text)).object.mass == 3.0
    assert load_scenario(impact_path, ["object.mass=6e0"]).object.mass == 6.0


# --------------------------------------------------------------------------
# strictness: every bad input is one line naming file, field and what is allowed
# --------------------------------------------------------------------------
def _mutate(raw, path, value=None, delete=False):
    node = raw
    for part in path[:-1]:
        node = node[part]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value


BAD = {
    # id: (key path in the YAML tree, value or DELETE, field path in the message, fragments saying what is allowed)
    "unknown_top_level_key": (["controler"], {}, "controler", ["unknown key", "allowed:", "controllers"]),
    "mistyped_nested_key": (["object", "mas"], 3.0, "object.mas", ["unknown key", "did you mean 'mass'", "allowed: mass, inertia"]),
    "wrong_shape": (["impedance", "K_p"], [1, 2], "impedance.K_p", ["must be a list of 3 numbers", "got 2"]),
    "negative_mass": (["object", "mass"], -1.0, "object.mass", ["must be a positive number", "-1"]),
    "negative_link_mass": (["arms", 1, "links", 0, "mass"], -2.0, "arms.1.links.0.mass", ["must be a positive number"]),
    "zero_wall_stiffness": (["walls", 0, "stiffness"], 0, "walls.0.stiffness", ["must be a positive number", "got 0"]),
    "negative_rcc_stiffness": (["grasps", 1, "stiffness"], [2e4, -1.0], "grasps.1.stiffness", ["entry 1", "must be a number >= 0"]),
    "string_mass": (["object", "mass"], "heavy", "object.mass", ["must be a positive number", "'heavy'"]),
    "bool_mass": (["object", "mass"], True, "object.mass", ["must be a positive number"]),
    "infinite_mass": (["object", "mass"], float("inf"), "object.mass", ["finite"]),
    "rcc_without_stiffness": (["grasps", 1, "stiffness"], "DELETE", "grasps.1.stiffness", ["is required for an rcc grasp"]),
    "grasp_names_arm_3": (["grasps", 1, "arm"], 3, "grasps.1.arm", ["must be an arm number 1..2", "got 3"]),
    "missing_required": (["object", "mass"], "DELETE", "object.mass", ["is required"]),
    "bad_choice": (["base", "mode"], "floating", "base.mode", ["must be one of fixed, free_flying, free_floating"]),
    "q0_length": (["arms", 0, "q0"], [2.7], "arms.0.q0", ["one angle per link (2)"]),
    "step_not_dividing": (["simulation", "step"], 0.0003, "simulation.step", ["whole number of steps"]),
    "stiffness_on_pivot": (["grasps", 0, "stiffness"], [1.0, 1.0], "grasps.0.stiffness", ["applies to rcc grasps only"]),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_scenario_file_raises_one_line_error(case, impact_raw, tmp_path):
    path_in_tree, value, field, fragments = BAD[case]
    _mutate(impact_raw, path_in_tree, delete=value == "DELETE", value=value)
    path = write(tmp_path, impact_raw, name=f"{case}.yaml")
    exc = load_error(path)
    assert exc.field == field
    msg = assert_one_line(exc, f"{case}.yaml", f": {field}: ", *fragments)
    assert msg.startswith(str(path))
    # the same tree from a dict reports the given source and the same field
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(impact_raw, source="mydict")
    # (the file's message also says on which line the field, or its nearest parent, is)
    assert re.match(re.escape(str(path)) + r": line \d+: ", msg)
    assert str(info.value) == re.sub(r": line \d+: ", ": ", msg, count=1).replace(str(path), "mydict", 1)


def test_yaml_syntax_error(tmp_path):
    path = write(tmp_path, "name: x\nobject: {mass: 3\nbase: [\n", name="broken.yaml")
    exc = load_error(path)
    assert_one_line(exc, "broken.yaml", "line 3", "not valid YAML")


def test_yaml_python_tag_is_rejected_not_executed(tmp_path):
    marker = tmp_path / "executed"
    path = write(tmp_path, f'name: !!python/object/apply:os.system ["touch {marker}"]\n', name="tagged.yaml")
    exc = load_error(path)
    assert_one_line(exc, "tagged.yaml", "not valid YAML")
    assert not marker.exists()


def test_missing_file(tmp_path):
    path = tmp_path / "does_not_exist.yaml"
    exc = load_error(path)
    assert_one_line(exc, "does_not_exist.yaml", "file not found")


def test_top_level_not_a_mapping(tmp_path):
    exc = load_error(write(tmp_path, "- 1\n- 2\n", name="list.yaml"))
    assert_one_line(exc, "list.yaml", "mapping")


# --------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------
def test_override_changes_values(impact_path):
    base = load_scenario(impact_path)
    scn = load_scenario(impact_path, ["object.mass=6", "arms.0.links.1.mass=7", "grasps.1.stiffness=[1.0e4, 3e4]"])
    assert scn.object.mass == 6.0 and type(scn.object.mass) is float
    assert scn.arms[0].links[1].mass == 7.0
    assert scn.grasps[1].stiffness == (1.0e4, 3.0e4)
    # nothing else moved
    assert scn.arms[0].links[0] == base.arms[0].links[0] and scn.arms[1] == base.arms[1]
    assert scn.object.inertia == base.object.inertia and scn.walls == base.walls


def test_overrides_apply_in_order_and_do_not_mutate(impact_raw):
    before = copy.deepcopy(impact_raw)
    out = apply_overrides(impact_raw, ["object.mass=6", "object.mass=8"])
    assert out["object"]["mass"] == 8
    assert impact_raw == before


@pytest.mark.parametrize("override, field, fragment", [
    ("object.mass=-1", "object.mass", "must be a positive number"),
    ("object.mass=heavy", "object.mass", "must be a positive number"),
    ("arms.0.links.1.mass=0", "arms.0.links.1.mass", "must be a positive number"),
    ("impedance.K_p=[1, 2]", "impedance.K_p", "must be a list of 3 numbers"),
    ("object.mas=3", "object.mas", "unknown key"),
])
def test_override_with_bad_value_names_field(impact_path, override, field, fragment):
    exc = load_error(impact_path, [override])
    assert exc.field == field
    assert_one_line(exc, "impact.yaml", f": {field}: ", fragment)


@pytest.mark.parametrize("override, fragment", [
    ("object.mass", "key.path=value"),
    ("arms.5.name=x", "out of range"),
    ("object.mass.x=1", "cannot set"),
    ("object..mass=1", "empty"),
])
def test_malformed_override(impact_path, override, fragment):
    exc = load_error(impact_path, [override])
    assert_one_line(exc, "--set", fragment)


def test_overrides_never_evaluate_python(impact_path, tmp_path):
    exc = load_error(impact_path, ["object.mass=__import__('os')"])
    assert exc.field == "object.mass"
    assert_one_line(exc, "object.mass", "must be a positive number", "\"__import__('os')\"")

    marker = tmp_path / "executed"
    exc = load_error(impact_path, [f"object.mass=__import__('pathlib').Path('{marker}').touch()"])
    assert exc.field == "object.mass"
    assert not marker.exists()

    exc = load_error(impact_path, [f'name=!!python/object/apply:os.system ["touch {marker}"]'])
    assert_one_line(exc, "name", "not valid YAML")
    assert not marker.exists()


# --------------------------------------------------------------------------
# content hash
# --------------------------------------------------------------------------
def test_content_hash(impact_path, impact_raw, tmp_path):
    h = load_scenario(impact_path).content_hash()
    assert len(h) == 64 and int(h, 16) >= 0
    # stable: same file, same dict, same values spelled differently, keys reordered
    assert load_scenario(impact_path).content_hash() == h
    assert scenario_from_dict(copy.deepcopy(impact_raw)).content_hash() == h
    assert load_scenario(impact_path, ["object.mass=3"]).content_hash() == h
    assert load_scenario(impact_path, ["grasps.1.stiffness=[20000, 20000]"]).content_hash() == h
    reordered = dict(reversed(list(impact_raw.items())))
    reordered["object"] = dict(reversed(list(reordered["object"].items())))
    assert scenario_from_dict(reordered).content_hash() == h
    assert load_scenario(write(tmp_path, impact_raw)).content_hash() == h
    # changes with any value
    changed = {
        load_scenario(impact_path, [o]).content_hash()
        for o in ("object.mass=3.0001", "arms.1.links.0.inertia=1.5000001", "walls.0.damping=1",
                  "simulation.duration=5", "controllers.mic.W=[1, 1, 1, 2]", "name=other", "seed=1")
    }
    assert h not in changed and len(changed) == 7


# --------------------------------------------------------------------------
# the command line: bad input is exit code 2 and one line on stderr
# --------------------------------------------------------------------------
def _cli(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "micbench.cli", "run", *map(str, args)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("kind", ["bad_value", "unknown_key", "missing_file", "bad_override"])
def test_cli_run_bad_input_exits_2_with_one_line(kind, impact_raw, impact_path, tmp_path):
    if kind == "bad_value":
        impact_raw["object"]["mass"] = -3.0
        args, fragments = [write(tmp_path, impact_raw, "bad.yaml")], ["bad.yaml", "object.mass", "must be a positive number"]
    elif kind == "unknown_key":
        impact_raw["object"]["mas"] = 3.0
        args, fragments = [write(tmp_path, impact_raw, "bad.yaml")], ["bad.yaml", "object.mas", "unknown key"]
    elif kind == "missing_file":
        args, fragments = [tmp_path / "nothing.yaml"], ["nothing.yaml", "file not found"]
    else:
        args, fragments = [impact_path, "--set", "object.mass=-1"], ["impact.yaml", "object.mass", "must be a positive number"]
    proc = _cli(tmp_path, *args)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("micbench: error: ")
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert not (tmp_path / "results").exists()  # nothing was run or written


def test_the_fast_yaml_parser_reads_every_scenario_as_safe_load_does():
    # load_scenario parses with libyaml (yaml.CSafeLoader) where PyYAML has it: the values must be safe_load's
    import glob

    if not getattr(yaml, "__with_libyaml__", False):
        pytest.skip("this PyYAML has no libyaml")
    files = sorted(glob.glob("scenarios/**/*.yaml", recursive=True))
    assert len(files) >= 15
    for f in files:
        text = open(f).read()
        assert yaml.load(text, Loader=yaml.CSafeLoader) == yaml.safe_load(text), f


# --------------------------------------------------------------------------
# aliases are copied apart (issue 22, item 7)
# --------------------------------------------------------------------------
ALIASED = "scenarios/spatial/spatial_free_motion.yaml"  # arm 2's `dh: *six_dof_arm` is arm 1's list


def test_the_shipped_3d_file_shares_arm_1s_links_through_an_alias():
    text = open(ALIASED).read()
    assert "dh: &six_dof_arm" in text and "dh: *six_dof_arm" in text
    scn = load_scenario(ALIASED)
    assert scn.arms[0].dh == scn.arms[1].dh and len(scn.arms[1].dh) == 6  # the alias is read as arm 1's links


@pytest.mark.parametrize("arm, other", [(0, 1), (1, 0)])
def test_an_override_through_an_alias_changes_only_the_path_it_names(arm, other):
    before = load_scenario(ALIASED)
    after = load_scenario(ALIASED, [f"arms.{arm}.dh.0.mass=9", f"arms.{arm}.dh.5.com=[0.0, 0.0, 0.07]"])
    assert after.arms[arm].dh[0].mass == 9.0 and after.arms[arm].dh[5].com == (0.0, 0.0, 0.07)
    assert after.arms[other].dh == before.arms[other].dh  # the other arm keeps the file's links
    assert after.arms[other].dh[0].mass == 8.0 and after.arms[other].dh[5].com == (0.0, 0.0, 0.06)


def test_a_file_read_once_gives_every_load_its_own_tree():
    from micbench.scenario.loading import ScenarioFile

    source = ScenarioFile(ALIASED)
    assert source.data["arms"][0]["dh"] is not source.data["arms"][1]["dh"]
    assert source.load(["arms.1.dh.0.mass=9"]).arms[0].dh[0].mass == 8.0
    assert source.load().arms[1].dh[0].mass == 8.0  # an override of one load leaves the file's tree alone


def test_aliases_of_mappings_and_scalars_are_copied_apart_and_the_value_bound_still_holds():
    from micbench.scenario.reading import read_yaml

    data = read_yaml("a: &m {x: [1, 2], y: {z: 3}}\nb: *m\nc: [*m, *m]\n", source="t")
    nodes = [data["a"], data["b"], *data["c"]]
    assert all(n == {"x": [1, 2], "y": {"z": 3}} for n in nodes)
    assert len({id(n) for n in nodes}) == 4 and len({id(n["x"]) for n in nodes}) == 4 and len({id(n["y"]) for n in nodes}) == 4
    assert list(data) == ["a", "b", "c"] and list(data["b"]) == ["x", "y"]  # key order kept
    # an alias of its own ancestor, with its entries before it: refused by the bound, not copied for ever
    with pytest.raises(ScenarioError, match="more than 100000 values"):
        read_yaml("a: &a [" + "1, " * 1000 + "*a]", source="t")


# --------------------------------------------------------------------------
# the wrong type given to the API, and dataclasses.replace (issue 22, item 10)
# --------------------------------------------------------------------------
@pytest.mark.parametrize("path, hint", [(None, "got None"), ({"name": "x"}, "scenario_from_dict"), (3, "got int 3"),
                                        (["scenarios/impact.yaml"], "got list"), (b"scenarios/impact.yaml", "decode bytes"),
                                        (3.5, "got float")])
def test_load_scenario_given_something_that_is_not_a_path_says_what_it_takes(path, hint):
    exc = load_error(path)
    assert_one_line(exc, "load_scenario: path: takes a path to a scenario YAML file (str or os.PathLike)", hint)


def test_load_scenario_takes_a_path_like_and_its_overrides_as_a_list_of_strings(impact_path):
    import pathlib

    assert load_scenario(pathlib.Path(impact_path)).name == "impact"
    assert load_scenario(str(impact_path), ("object.mass=4",)).object.mass == 4.0
    assert load_scenario(impact_path, None) == load_scenario(impact_path)
    for overrides, fragment in (("object.mass=4", "got one str"), (4, "got int 4"), ([4], "overrides entry 0"),
                                ({"object.mass": 4}, "got a dict")):
        assert_one_line(load_error(impact_path, overrides), "load_scenario: overrides", fragment)


def test_scenario_from_dict_given_a_path_points_to_load_scenario(impact_path):
    with pytest.raises(ScenarioError, match=r"scenario_from_dict: data: takes a mapping .*load_scenario\(path\)"):
        scenario_from_dict(str(impact_path))


def test_dataclasses_replace_raises_a_public_error_naming_the_class_and_the_field(impact_path):
    import dataclasses

    from micbench.scenario import fields

    scn = load_scenario(impact_path)
    cases = [(lambda: dataclasses.replace(scn.simulation, duration=-1.0), "SimulationSpec: duration: must be at least one control"),
             (lambda: dataclasses.replace(scn.simulation, step=0.0003), "SimulationSpec: step: must divide the control period"),
             (lambda: dataclasses.replace(scn, grasps=scn.grasps[:1]), "Scenario: grasps: every arm must hold a grasp point"),
             (lambda: dataclasses.replace(scn.arms[0], q0=(0.1,)), "ArmSpec: q0: must have one angle per link (2)"),
             (lambda: dataclasses.replace(scn.estimator, type="low_pass"), "EstimatorSpec: cutoff: is required"),
             (lambda: dataclasses.replace(scn.walls[0], normal=(0.0, 0.0)), "WallSpec: normal: must be a non-zero vector"),
             (lambda: dataclasses.replace(scn.trajectory, final=None), "TrajectorySpec: final: is required")]
    for change, message in cases:
        with pytest.raises(ScenarioError) as info:
            change()
        assert type(info.value) is ScenarioError and not isinstance(info.value, fields._Invalid)
        assert_one_line(info.value, message)
    # the same checks, reached from YAML, still name the file and the dotted path
    assert_one_line(load_error(impact_path, ["simulation.duration=0.0001"]), "simulation.duration: must be at least one control")
    # a valid replace still works
    assert dataclasses.replace(scn.simulation, duration=2.0).samples == 2000
