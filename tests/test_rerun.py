"""Every run can be repeated from its folder: scenario.yaml, the manifest's command line and overrides, own folders.

A run folder holds the resolved scenario (``scenario.yaml``, after every
``--set``), and its manifest the command line, the overrides and the target
impedance; ``micbench run RUN_DIR/scenario.yaml`` with the same controller
and engine gives the same numbers, byte for byte, wherever the folder and
the working folder are. A run with overrides and no ``--out`` has a folder
of its own and leaves the plain run's as it was.
"""

import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from micbench.analysis.metrics import TIMING_METRICS
from micbench.output.files import (
    RUN_SCENARIO_MARK,
    default_out_dir,
    is_run_scenario,
    scenario_document,
    scenario_key,
    scenario_yaml,
)
from micbench.output.folders import run_problems
from micbench.scenario.loading import load_scenario
from micbench.scenario.shipped import library_scenarios

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parent.parent
#: the planar run with overrides: seeded sensor noise, so a seed the rerun lost would change every noisy column
NOISY = ["sensor_noise", "--set", "simulation.duration=0.3", "--set", "object.mass=4", "--set", "seed=7"]


def _micbench(*args, cwd, env=None):
    p = subprocess.run([sys.executable, "-c", "from micbench.cli import main; main()", *map(str, args)],
                       capture_output=True, text=True, timeout=300, cwd=cwd, env={**os.environ, **(env or {})})
    return p


def _ok(*args, cwd, env=None):
    p = _micbench(*args, cwd=cwd, env=env)
    assert p.returncode == 0, p.stderr
    return p


def _numbers(folder):
    """What a rerun must repeat: metrics.json but the timing metrics (parsed), and timeseries.csv (its bytes)."""
    metrics = json.loads((folder / "metrics.json").read_text())
    for name in TIMING_METRICS:
        assert name in metrics  # (else the comparison below would not leave them out: it would be vacuous about them)
        del metrics[name]
    return metrics, (folder / "timeseries.csv").read_bytes()


def _manifest(folder):
    return json.loads((Path(folder) / "manifest.json").read_text())


def _files(folder):
    return {p.name: p.read_bytes() for p in Path(folder).iterdir()}


# ---------------------------------------------------------------------------
# scenario.yaml is the scenario that ran
# ---------------------------------------------------------------------------
def _with_absolute_urdf(scn):
    arms = tuple(dataclasses.replace(a, urdf=os.path.realpath(scn.urdf_path(a))) if a.urdf is not None else a for a in scn.arms)
    return dataclasses.replace(scn, arms=arms)


@pytest.mark.parametrize("name", sorted(library_scenarios()))
def test_every_shipped_scenario_reads_back_from_its_scenario_yaml_as_the_same_scenario(name, tmp_path):
    scn = load_scenario(library_scenarios()[name])
    path = tmp_path / "scenario.yaml"
    path.write_text(scenario_yaml(scn, argv=["micbench", "run", name]), encoding="utf-8")
    again = load_scenario(path)
    # the same scenario in every field (URDF paths made absolute, so it loads from anywhere), only its folder differs
    assert again == dataclasses.replace(_with_absolute_urdf(scn), root=again.root)
    assert scenario_document(again) == scenario_document(scn)
    assert scenario_key(again) == scenario_key(scn)
    assert is_run_scenario(path) and not is_run_scenario(library_scenarios()[name])


def test_an_override_is_in_scenario_yaml_and_a_line_break_in_the_command_cannot_leave_its_comment(tmp_path):
    scn = load_scenario(REPO / "scenarios" / "impact.yaml", ["object.mass=6"])
    text = scenario_yaml(scn, argv=["micbench", "run", "impact", "--set", "object.mass=6", "--controller", "x\nname: evil"])
    assert text.startswith(RUN_SCENARIO_MARK)
    header = [line for line in text.splitlines() if line.startswith("#")]
    assert any("command: micbench run impact --set object.mass=6" in line for line in header)
    path = tmp_path / "scenario.yaml"
    path.write_text(text, encoding="utf-8")
    again = load_scenario(path)
    assert again.object.mass == 6.0 and again.name == "impact"


def test_a_changed_scenario_has_a_folder_of_its_own():
    assert default_out_dir("impact", "mic") == Path("results/impact/mic")
    assert default_out_dir("impact", "mic", "0123abcd") == Path("results/impact/mic+0123abcd")
    assert default_out_dir("impact", "a+b", "0123abcd").name == "a_b+0123abcd"  # (no controller's folder holds a +)
    plain = load_scenario(REPO / "scenarios" / "impact.yaml")
    assert scenario_key(plain) == scenario_key(load_scenario(REPO / "scenarios" / "impact.yaml", ["object.mass=3.0"]))
    assert scenario_key(plain) != scenario_key(load_scenario(REPO / "scenarios" / "impact.yaml", ["object.mass=6"]))


# ---------------------------------------------------------------------------
# the command line: the run folder, its rerun
# ---------------------------------------------------------------------------
def test_a_planar_run_with_overrides_is_repeated_byte_for_byte_from_its_scenario_yaml(tmp_path):
    p = _ok("run", *NOISY, "--no-plot", cwd=tmp_path)
    key = scenario_key(load_scenario(library_scenarios()["sensor_noise"], NOISY[2::2]))
    folder = tmp_path / "results" / "sensor_noise" / f"mic+{key}"
    assert f"wrote results/sensor_noise/mic+{key}/" in p.stdout
    assert sorted(p.name for p in (tmp_path / "results" / "sensor_noise").iterdir()) == [f"mic+{key}"]

    manifest = _manifest(folder)
    assert manifest["argv"] == ["micbench", "run", *NOISY, "--no-plot"]
    assert manifest["overrides"] == ["simulation.duration=0.3", "object.mass=4", "seed=7"]
    scn = load_scenario(folder / "scenario.yaml")
    imp = scn.impedance
    assert manifest["target_impedance"] == {"source": "scenario", "M_d": list(imp.M_d), "K_d": list(imp.K_d), "K_p": list(imp.K_p)}
    assert "scenario.yaml" in manifest["files"]
    assert manifest["sha256"]["scenario.yaml"] == hashlib.sha256((folder / "scenario.yaml").read_bytes()).hexdigest()
    assert run_problems(folder) == []
    assert (scn.object.mass, scn.seed, scn.simulation.duration) == (4.0, 7, 0.3)
    assert "command: micbench run sensor_noise --set simulation.duration=0.3" in (folder / "scenario.yaml").read_text()

    _ok("run", folder / "scenario.yaml", "--out", tmp_path / "again", "--no-plot", "-q", cwd=tmp_path)
    assert _numbers(tmp_path / "again") == _numbers(folder)
    again = _manifest(tmp_path / "again")
    assert (again["overrides"], again["engine"], again["seed"]) == ([], manifest["engine"], 7)
    # the comparison can fail: the same run but for its seed gives other numbers (the noise is seeded)
    _ok("run", *NOISY[:-2], "--out", tmp_path / "seed0", "--no-plot", "-q", cwd=tmp_path)
    assert _numbers(tmp_path / "seed0")[1] != _numbers(folder)[1]


def test_a_3d_urdf_run_is_repeated_from_a_copy_of_its_folder_moved_elsewhere(tmp_path):
    first = tmp_path / "first"
    _ok("run", "scenarios/spatial/spatial_urdf_impact.yaml", "--set", "simulation.duration=0.2", "--out", first, "--no-plot",
        "-q", cwd=REPO)
    text = (first / "scenario.yaml").read_text()
    urdfs = [line.split(":", 1)[1].strip() for line in text.splitlines() if line.strip().startswith("urdf:")]
    assert len(urdfs) == 2 and all(Path(u).is_absolute() and Path(u).is_file() for u in urdfs)

    moved = tmp_path / "elsewhere" / "copy"
    shutil.copytree(first, moved)
    shutil.rmtree(first)
    cwd = tmp_path / "somewhere_else"
    cwd.mkdir()
    _ok("run", "../elsewhere/copy/scenario.yaml", "--out", "again", "--no-plot", "-q", cwd=cwd)
    assert _numbers(cwd / "again") == _numbers(moved)
    assert run_problems(moved) == []  # (the copy it was read from is as it was)


def test_a_run_with_overrides_leaves_the_plain_run_as_it_was_and_the_same_overrides_find_their_folder(tmp_path):
    _ok("run", "impact", "--no-plot", "-q", cwd=tmp_path)
    plain = tmp_path / "results" / "impact" / "mic"
    before = _files(plain)
    assert _manifest(plain)["overrides"] == []

    short = ["--set", "simulation.duration=0.2", "--no-plot", "-q"]
    changed = Path(_ok("run", "impact", *short, cwd=tmp_path).stdout.strip())
    assert changed.parent == Path("results/impact") and changed.name.startswith("mic+") and changed.name != "mic"
    assert _files(plain) == before
    assert Path(_ok("run", "impact", *short, cwd=tmp_path).stdout.strip()) == changed  # the same overrides: the same folder
    # a rerun from the changed run's scenario.yaml replaces that run's folder, never the plain run's
    assert Path(_ok("run", changed / "scenario.yaml", "--no-plot", "-q", cwd=tmp_path).stdout.strip()) == changed
    other = Path(_ok("run", "impact", "--set", "simulation.duration=0.1", "--no-plot", "-q", cwd=tmp_path).stdout.strip())
    assert other not in (changed, Path("results/impact/mic"))
    assert sorted(p.name for p in (tmp_path / "results" / "impact").iterdir()) == sorted(["mic", changed.name, other.name])
    assert _files(plain) == before
    assert _numbers(tmp_path / changed)[1].count(b"\n") == 1 + 201 and _numbers(tmp_path / other)[1].count(b"\n") == 1 + 101


# ---------------------------------------------------------------------------
# the run's figures and its table
# ---------------------------------------------------------------------------
def test_format_writes_one_figure_file_each_and_the_manifest_lists_them(tmp_path):
    out = tmp_path / "run"
    _ok("run", "impact", "--set", "simulation.duration=0.1", "--format", "pdf,svg", "--format", "png", "--out", out, "-q",
        cwd=tmp_path)
    assert (out / "figure.pdf").read_bytes().startswith(b"%PDF")
    assert b"<svg" in (out / "figure.svg").read_bytes()[:2000]
    assert (out / "figure.png").read_bytes().startswith(b"\x89PNG")
    assert {"figure.pdf", "figure.svg", "figure.png"} <= set(_manifest(out)["files"])
    _ok("run", "impact", "--set", "simulation.duration=0.1", "--format", "svg", "--no-plot", "--out", out, "-q", cwd=tmp_path)
    assert not list(out.glob("figure.*"))  # (--no-plot still skips the figures)
    p = _micbench("run", "impact", "--format", "gif", "--out", tmp_path / "bad", cwd=tmp_path)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "--format: must be png, pdf or svg" in p.stderr and "'gif'" in p.stderr
    assert not (tmp_path / "bad").exists()


PLUGIN = '''
import numpy as np
from micbench.controllers.mic import MultipleImpedanceController


class StifferTarget(MultipleImpedanceController):
    """MIC, declaring a target twice as stiff as the scenario's."""

    def target_impedance(self):
        imp = self.scenario.impedance
        return np.asarray(imp.M_d, float), np.asarray(imp.K_d, float), 2 * np.asarray(imp.K_p, float)
'''


def test_the_run_table_says_which_metrics_are_against_the_target_impedance_and_which_target(tmp_path):
    p = _ok("run", "impact", "--set", "simulation.duration=0.2", "--no-plot", "--out", tmp_path / "a", cwd=tmp_path,
            env={"COLUMNS": "120"})
    assert "impedance_residual_rms_object *" in p.stdout and "contact_force_error_rms *" in p.stdout
    assert "final_error_x *" not in p.stdout and "peak_contact_force *" not in p.stdout
    assert "* vs target impedance: the scenario's" in " ".join(p.stdout.split())

    (tmp_path / "stiffer_target.py").write_text(PLUGIN)
    p = _ok("run", "impact", "--set", "simulation.duration=0.2", "--no-plot", "--out", tmp_path / "b", "--controller",
            "stiffer_target:StifferTarget", cwd=tmp_path, env={"COLUMNS": "200", "PYTHONPATH": str(tmp_path)})
    words = " ".join(p.stdout.split())  # (the caption wraps at the table's width)
    assert "* vs target impedance: the one controller stiffer_target:StifferTarget declares" in words
    assert "K_p 200, 200, 200" in words
    target = _manifest(tmp_path / "b")["target_impedance"]
    assert target == {"source": "controller", "M_d": [10.0] * 3, "K_d": [300.0] * 3, "K_p": [200.0] * 3}
