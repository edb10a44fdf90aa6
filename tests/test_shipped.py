"""The scenario library ships with micbench: names, from any folder, copies to edit, plug-ins in the working folder."""

from __future__ import annotations

import dataclasses
import fnmatch
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from micbench.cli import main
from micbench.errors import RegistrationError, ScenarioError
from micbench.scenario.loading import load_scenario
from micbench.scenario.shipped import (
    SPATIAL_FOLDER,
    copy_plan,
    default_scenarios,
    library_entries,
    library_folder,
    library_name,
    library_scenarios,
    resolve_scenario,
)

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
#: the console script, as a user runs it: unlike ``python -c``, it does not put the working folder on sys.path
MICBENCH = Path(sys.executable).with_name("micbench")
#: a plug-in a user writes beside their scenarios: the example controller, unregistered, under a module name of its own
PLUGIN = (REPO / "examples" / "jt_pd_example.py").read_text().replace('@register("jt_pd")\n', "").replace(
    'name = "jt_pd"', 'name = "mine"')
SHORT = ["--set", "simulation.duration=0.05"]


def _micbench(args, cwd, env=None, timeout=600):
    if not MICBENCH.exists():  # pragma: no cover - micbench installed without its console script
        pytest.skip(f"no console script at {MICBENCH}")
    return subprocess.run([str(MICBENCH), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "COLUMNS": "80", **(env or {})})


def _in_process(args, capsys):
    """``main(args)`` in this process: its exit code and its output."""
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


# --------------------------------------------------------------------------
# the library
# --------------------------------------------------------------------------
def test_every_shipped_file_has_a_name_of_its_own():
    files = sorted(library_folder().rglob("*.yaml"))
    assert len(files) >= 19
    stems = [p.stem for p in files]
    assert len(set(stems)) == len(stems), sorted(s for s in stems if stems.count(s) > 1)
    assert sorted(library_scenarios()) == sorted(stems)
    assert {p.parent for p in files} == {library_folder(), library_folder() / SPATIAL_FOLDER}


def test_the_package_data_ships_every_scenario_and_every_urdf_they_read():
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    globs = config["tool"]["setuptools"]["package-data"]["micbench.scenario"]
    package = REPO / "micbench" / "scenario"
    shipped = [p.relative_to(package).as_posix() for p in list((package / "library").rglob("*")) + list((package / "robots").rglob("*"))
               if p.is_file()]
    assert shipped and all(any(fnmatch.fnmatch(rel, g) for g in globs) for rel in shipped), shipped
    # (every URDF file a shipped scenario names is among them; a `robot:` arm's comes with the robots extra)
    named = [Path(scn.root, arm.urdf).resolve() for scn in map(load_scenario, library_scenarios().values()) for arm in scn.arms
             if arm.urdf]
    assert named and all(p.is_relative_to((package / "robots").resolve()) for p in named), named


@pytest.mark.parametrize("name", sorted(library_scenarios()))
def test_every_shipped_scenario_loads_by_name_as_by_path(name):
    path = library_scenarios()[name]
    by_path = load_scenario(path)
    assert load_scenario(name) == by_path
    assert load_scenario(f"{name}.yaml") == by_path
    if path.parent.name == SPATIAL_FOLDER:
        assert load_scenario(f"spatial/{name}") == by_path


def test_a_file_wins_over_a_name_and_a_stranger_is_one_line_with_the_closest(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("impact.yaml").write_text(library_scenarios()["impact"].read_text().replace("mass: 3.0", "mass: 4.0"))
    assert resolve_scenario("impact.yaml") == Path("impact.yaml")
    assert load_scenario("impact.yaml").object.mass == 4.0
    assert load_scenario("impact").object.mass == 3.0  # (no file is called "impact": the shipped one)
    assert library_name("other/impact.yaml") is None and library_name("spatial/impact") is None
    with pytest.raises(ScenarioError) as info:
        load_scenario("impakt")
    message = str(info.value)
    assert message.startswith("impakt: file not found, and not the name of a scenario micbench ships (did you mean 'impact'?)")
    assert "`micbench scenarios` lists them" in message and "\n" not in message


def test_the_default_set_is_the_working_folders_scenarios_else_the_library(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)  # (the repository: the relative paths the committed tables name)
    assert default_scenarios()[0] == Path("scenarios/fast_trajectory.yaml")
    assert all(p.parent == Path("scenarios/spatial") for p in default_scenarios(spatial=True))
    monkeypatch.chdir(tmp_path)
    assert default_scenarios() == sorted(library_folder().glob("*.yaml"))
    assert default_scenarios(spatial=True) == sorted((library_folder() / SPATIAL_FOLDER).glob("*.yaml"))
    (tmp_path / "scenarios").mkdir()
    with pytest.raises(ScenarioError, match="no \\*.yaml scenario files here"):
        default_scenarios()
    Path("scenarios/mine.yaml").write_text(library_scenarios()["impact"].read_text())
    assert default_scenarios() == [Path("scenarios/mine.yaml")]
    assert default_scenarios(spatial=True) == []  # (one's own set is the whole set: no shipped 3-D ones beside it)


def test_load_scenario_by_name_works_from_any_folder(tmp_path):
    code = ("import micbench; s = micbench.load_scenario('impact'); t = micbench.load_scenario('spatial_urdf_impact'); "
            "print(s.name, s.object.mass, t.name, len(t.input_files()))")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["impact", "3.0", "spatial_urdf_impact", "1"]


# --------------------------------------------------------------------------
# the commands, from a folder of one's own
# --------------------------------------------------------------------------
def test_run_by_name_from_any_folder(tmp_path):
    p = _micbench(["run", "impact", "--out", "out", "-q", "--no-plot", *SHORT], cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "out"
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    shipped = str(library_scenarios()["impact"])
    assert shipped in manifest.get("input_files", {}), manifest.get("input_files")  # (the file read, not the bare name)


def test_compare_with_no_scenario_runs_the_shipped_set_and_finds_a_plug_in_in_the_working_folder(tmp_path):
    (tmp_path / "myctrl.py").write_text(PLUGIN)
    p = _micbench(["compare", "mic", "myctrl:JacobianTransposePD", "--out", "cmp", "-q", "--no-plot", *SHORT], cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "cmp" / "mic_vs_myctrl_JacobianTransposePD.json").read_text())
    files = [s["file"] for s in doc["scenarios"]]
    assert files == [str(f) for f in sorted(library_folder().glob("*.yaml"))]
    statuses = {(r["controller"], r["status"]) for r in doc["runs"]}
    assert ("myctrl:JacobianTransposePD", "ok") in statuses and ("mic", "ok") in statuses


def test_run_finds_a_plug_in_in_the_working_folder(tmp_path):
    (tmp_path / "myctrl.py").write_text(PLUGIN)
    p = _micbench(["run", "impact", "--controller", "myctrl:JacobianTransposePD", "--out", "out", "-q", "--no-plot", *SHORT],
                  cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["status"] == "ok"


def test_a_module_of_the_working_folder_never_shadows_an_installed_one(tmp_path, monkeypatch):
    from micbench.controllers.registry import get_controller

    installed, here = tmp_path / "site", tmp_path / "work"
    installed.mkdir(), here.mkdir()
    (installed / "shadowed_ctrl.py").write_text(PLUGIN)
    (here / "shadowed_ctrl.py").write_text("raise SystemExit('the working folder shadowed an installed module')\n")
    (here / "only_here_ctrl.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(installed))
    monkeypatch.chdir(here)
    for name in ("shadowed_ctrl", "only_here_ctrl"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    assert Path(sys.modules[get_controller("shadowed_ctrl:JacobianTransposePD").__module__].__file__).parent == installed
    assert Path(sys.modules[get_controller("only_here_ctrl:JacobianTransposePD").__module__].__file__).parent == here


def test_a_plug_in_that_is_nowhere_says_where_it_was_looked_for(tmp_path, monkeypatch):
    from micbench.controllers.registry import get_controller

    monkeypatch.chdir(tmp_path)
    with pytest.raises(RegistrationError) as info:
        get_controller("no_such_ctrl:Mine")
    assert str(info.value) == (f"cannot load controller 'no_such_ctrl:Mine': no module named 'no_such_ctrl' (looked in the "
                               f"working folder {tmp_path} and on sys.path; is the file no_such_ctrl.py there?)")
    with pytest.raises(RegistrationError, match=r"no module named 'no_such_pkg' \(.*is the package no_such_pkg/ there\?\)"):
        get_controller("no_such_pkg.mod:Mine")


def test_check_controller_steps_on_the_shipped_impact_by_default(tmp_path):
    p = _micbench(["check-controller", "mic"], cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "FAIL" not in p.stdout and "pass" in p.stdout


# --------------------------------------------------------------------------
# micbench scenarios
# --------------------------------------------------------------------------
def test_scenarios_lists_every_name_whole_at_80_columns(tmp_path):
    p = _micbench(["scenarios"], cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "…" not in p.stdout and "..." not in p.stdout
    lines = p.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    for e in library_entries():
        assert any(line.startswith(f"│ {e.name} ") for line in lines), e.name
    assert {e.space for e in library_entries()} == {"planar", "spatial"}


def test_copy_one_then_refuse_to_overwrite_then_force(tmp_path, capsys):
    dest = tmp_path / "mine"
    code, out, err = _in_process(["scenarios", "copy", "impact", "--to", str(dest)], capsys)
    assert code == 0, err
    assert out == f"wrote {dest / 'impact.yaml'}\n"
    assert (dest / "impact.yaml").read_bytes() == library_scenarios()["impact"].read_bytes()
    assert not [p for p in dest.iterdir() if p.name.startswith(".")]  # (no temporary file left)
    (dest / "impact.yaml").write_text("# mine\n")
    code, out, err = _in_process(["scenarios", "copy", "impact", "rigid_impact", "--to", str(dest)], capsys)
    assert code == 2 and out == ""
    assert f"{dest / 'impact.yaml'} exists already; nothing was copied (--force replaces it)" in err
    assert (dest / "impact.yaml").read_text() == "# mine\n" and not (dest / "rigid_impact.yaml").exists()
    code, out, err = _in_process(["scenarios", "copy", "impact", "--to", str(dest), "--force"], capsys)
    assert code == 0 and (dest / "impact.yaml").read_bytes() == library_scenarios()["impact"].read_bytes()


def test_copy_all_copies_the_library_layout_and_every_copy_loads_to_the_same_scenario(tmp_path, capsys):
    dest = tmp_path / "all"
    code, out, err = _in_process(["scenarios", "copy", "--all", "--to", str(dest)], capsys)
    assert code == 0, err
    written = sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file())
    expected = sorted([n + ".yaml" for n in library_scenarios() if library_scenarios()[n].parent == library_folder()]
                      + [f"spatial/{n}.yaml" for n in library_scenarios() if library_scenarios()[n].parent != library_folder()]
                      + ["spatial/six_dof_arm.urdf"])
    assert written == expected
    assert sorted(line.removeprefix("wrote ") for line in out.splitlines()) == sorted(str(dest / w) for w in expected)
    for name, path in library_scenarios().items():
        copy = dest / path.relative_to(library_folder())
        shipped, copied = load_scenario(path), load_scenario(copy)
        if name != "spatial_urdf_impact":
            assert dataclasses.replace(copied, root=shipped.root) == shipped, name
    # the URDF scenario: its copy reads the URDF beside it, the same bytes, and moves as the shipped one does
    urdf = load_scenario(dest / "spatial" / "spatial_urdf_impact.yaml")
    assert list(urdf.input_files()) == [str(dest / "spatial" / "six_dof_arm.urdf")]
    assert list(urdf.input_files().values()) == list(load_scenario("spatial_urdf_impact").input_files().values())
    from micbench.sim.loop import simulate

    runs = [simulate(load_scenario(p, ["simulation.duration=0.02"]), "mic", engine="python")
            for p in ("spatial_urdf_impact", dest / "spatial" / "spatial_urdf_impact.yaml")]
    assert runs[0].status == runs[1].status == "ok"
    assert runs[0].signals.keys() == runs[1].signals.keys()
    for key in runs[0].signals:
        assert np.array_equal(runs[0].signals[key], runs[1].signals[key]), key


def test_copy_plan_rewrites_the_urdf_lines_only():
    (scenario, model) = sorted(copy_plan(["spatial_urdf_impact"]), key=lambda f: f.relative.suffix, reverse=True)
    assert scenario.relative == Path("spatial/spatial_urdf_impact.yaml") and model.relative == Path("spatial/six_dof_arm.urdf")
    original = library_scenarios()["spatial_urdf_impact"].read_text()
    assert scenario.data.decode() == original.replace("urdf: ../../robots/six_dof_arm.urdf", "urdf: six_dof_arm.urdf")
    assert original.count("urdf: ../../robots/six_dof_arm.urdf") == 2


def test_copy_of_a_stranger_is_exit_2_with_the_closest_name(tmp_path, capsys):
    code, out, err = _in_process(["scenarios", "copy", "spatial_impakt", "--to", str(tmp_path)], capsys)
    assert code == 2 and out == ""
    assert "is not a scenario micbench ships (did you mean 'spatial_impact'?)" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
    code, out, err = _in_process(["scenarios", "copy", "--to", str(tmp_path)], capsys)
    assert code == 2 and "or --all" in err
