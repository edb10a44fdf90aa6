"""What counts as the same input, end to end: the files a scenario reads are known by content (a sweep resumed after a
URDF was edited runs its points again), a sweep through a YAML alias changes one place, a bad model file stops a run
with exit 2, and an unreachable Dask scheduler is one line within a stated time (issue 22, items 6 to 9)."""

import hashlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from micbench.errors import ScenarioError
from micbench.scenario import load_scenario
from micbench.studies import sweep as sweep_module
from micbench.studies.sweep import DASK_CONNECT_TIMEOUT, run_sweep, sweep_points

pytestmark = pytest.mark.cli

ROOT = Path(__file__).resolve().parents[1]
URDF = (ROOT / "robots/six_dof_arm.urdf").read_text()
URDF_SCENARIO = ROOT / "scenarios/spatial/spatial_urdf_impact.yaml"


def _scenario_with_urdf(folder, urdf_text, duration=0.01):
    """spatial_urdf_impact with both arms read from ``folder/arm.urdf`` (a copy to edit), ``duration`` long."""
    (folder / "arm.urdf").write_text(urdf_text)
    data = yaml.safe_load(URDF_SCENARIO.read_text())
    for arm in data["arms"]:
        arm["urdf"] = "arm.urdf"
    data["simulation"]["duration"] = duration
    path = folder / "urdf_scenario.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# --------------------------------------------------------------------------
# Scenario.input_files
# --------------------------------------------------------------------------
def test_input_files_are_the_urdf_files_by_content_and_content_hash_is_the_values():
    scn = load_scenario(URDF_SCENARIO)
    path = str(scn.urdf_path(scn.arms[0]))
    assert scn.input_files() == {path: hashlib.sha256((ROOT / "robots/six_dof_arm.urdf").read_bytes()).hexdigest()}
    assert os.path.samefile(path, ROOT / "robots/six_dof_arm.urdf")  # the file the plant opens, resolved against root
    assert load_scenario(ROOT / "scenarios/spatial/spatial_impact.yaml").input_files() == {}  # DH arms read no file


def test_editing_a_urdf_changes_input_files_not_content_hash(tmp_path):
    path = _scenario_with_urdf(tmp_path, URDF)
    before = load_scenario(path)
    files_before = before.input_files()
    (tmp_path / "arm.urdf").write_text(URDF.replace('<mass value="6.0"/>', '<mass value="7.0"/>'))
    after = load_scenario(path)
    assert after.content_hash() == before.content_hash()  # the scenario's values did not change ...
    assert list(after.input_files()) == list(files_before) == [str(tmp_path / "arm.urdf")]
    assert after.input_files() != files_before  # ... the file it reads did, and is read again each time
    assert before.input_files() == after.input_files()


def test_input_files_of_a_missing_or_special_file_is_a_one_line_error(tmp_path):
    path = _scenario_with_urdf(tmp_path, URDF)
    scn = load_scenario(path)
    (tmp_path / "arm.urdf").unlink()
    with pytest.raises(ScenarioError, match=r"arms.0.urdf: URDF file .*arm.urdf' not found"):
        scn.input_files()
    os.mkfifo(tmp_path / "arm.urdf")  # opening a FIFO would wait for a writer for ever: refused without opening it
    started = time.monotonic()
    with pytest.raises(ScenarioError, match=r"arms.0.urdf: .*is not a regular file"):
        scn.input_files()
    assert time.monotonic() - started < 5


# --------------------------------------------------------------------------
# sweep --resume knows the files by content
# --------------------------------------------------------------------------
GRID = ["object.mass=2.5:3.5:2"]


def test_a_resumed_sweep_runs_again_the_points_computed_before_the_urdf_was_edited(tmp_path):
    path = _scenario_with_urdf(tmp_path, URDF)
    out = tmp_path / "sweep"
    points = sweep_points(GRID)
    first = run_sweep(path, "mic", points, out)
    assert first.recomputed == 0 and {r["status"] for r in first.rows} == {"ok"}
    table = (out / "sweep.csv").read_bytes()
    records = {p.name: json.loads(p.read_text()) for p in (out / "points").glob("*.json")}

    done = []  # unchanged: both points taken from their files, none run
    again = run_sweep(path, "mic", points, out, resume=True, progress=lambda d, t: done.append(d))
    assert again.recomputed == 0 and done == [2] and (out / "sweep.csv").read_bytes() == table

    (tmp_path / "arm.urdf").write_text(URDF.replace('<mass value="6.0"/>', '<mass value="9.0"/>'))  # link 2, both arms
    done.clear()
    edited = run_sweep(path, "mic", points, out, resume=True, progress=lambda d, t: done.append(d))
    assert edited.recomputed == 2 and done == [0, 1, 2]  # both run again, from the edited file
    assert [r["point"] for r in edited.rows] == [0, 1]
    assert any(edited.rows[k][m] != first.rows[k][m] for k in (0, 1) for m in ("rms_error_position", "peak_joint_torque")
               if m in first.rows[k])
    for name, rec in records.items():
        new = json.loads((out / "points" / name).read_text())
        assert new["fingerprint"] == rec["fingerprint"] and new["inputs"] != rec["inputs"]  # the same point, other files

    done.clear()  # and now the files are those points': taken as they are
    assert run_sweep(path, "mic", points, out, resume=True, progress=lambda d, t: done.append(d)).recomputed == 0
    assert done == [2]


def test_points_of_a_sweep_without_model_files_written_before_the_inputs_entry_are_still_taken(tmp_path):
    """A DH scenario reads no file: its points' "inputs" is null, and a point file from before that entry matches."""
    out = tmp_path / "sweep"
    points = sweep_points(GRID)
    run_sweep(ROOT / "scenarios/impact.yaml", "mic", points, out, overrides=["simulation.duration=0.05"])
    for p in (out / "points").glob("*.json"):
        rec = json.loads(p.read_text())
        assert rec["inputs"] is None
        del rec["inputs"]
        p.write_text(json.dumps(rec))
    done = []
    res = run_sweep(ROOT / "scenarios/impact.yaml", "mic", points, out, overrides=["simulation.duration=0.05"], resume=True,
                    progress=lambda d, t: done.append(d))
    assert res.recomputed == 0 and done == [2]


# --------------------------------------------------------------------------
# a sweep through a YAML alias changes one arm
# --------------------------------------------------------------------------
def test_a_sweep_axis_through_an_alias_changes_only_the_arm_it_names(tmp_path):
    """spatial_free_motion's arm 2 is 'dh: *six_dof_arm'; its sweep must match the same file with the alias written out."""
    aliased = ROOT / "scenarios/spatial/spatial_free_motion.yaml"
    assert "dh: *six_dof_arm" in aliased.read_text()
    spelled_out = tmp_path / "spatial_free_motion.yaml"  # a JSON round trip gives each arm its own list: no alias left
    spelled_out.write_text(yaml.safe_dump(json.loads(json.dumps(yaml.safe_load(aliased.read_text()))), sort_keys=False))
    assert "*" not in spelled_out.read_text()
    points = sweep_points(["arms.1.dh.0.mass=8:12:2"])  # point 0 is the file's mass, point 1 arm 2's first link at 12 kg
    for _, sets in points:  # the overrides the sweep makes load as they would from the spelled-out file
        assert load_scenario(aliased, sets).to_dict() == load_scenario(spelled_out, sets).to_dict()
    assert load_scenario(aliased, points[1][1]).arms[0].dh[0].mass == 8.0
    short = ["simulation.duration=0.05"]
    a = run_sweep(aliased, "mic", points, tmp_path / "a", overrides=short)
    b = run_sweep(spelled_out, "mic", points, tmp_path / "b", overrides=short)
    assert (tmp_path / "a" / "sweep.csv").read_bytes() == (tmp_path / "b" / "sweep.csv").read_bytes()
    assert a.rows[0] != a.rows[1]  # (the heavier link does change the run: the comparison above is not vacuous)
    assert b.rows == a.rows


# --------------------------------------------------------------------------
# a bad model file through the command line
# --------------------------------------------------------------------------
def test_a_nan_urdf_mass_stops_the_run_command_with_exit_2(tmp_path):
    """Before the check the run reported ok with the link massless; now it is refused in one line naming file and link."""
    path = _scenario_with_urdf(tmp_path, URDF.replace('<mass value="6.0"/>', '<mass value="nan"/>'))
    proc = subprocess.run([sys.executable, "-m", "micbench.cli", "run", str(path), "-c", "mic", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "arm.urdf: link 'link2': inertial mass: must be a positive number (finite), got nan" in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


# --------------------------------------------------------------------------
# an unreachable Dask scheduler
# --------------------------------------------------------------------------
def _silent_listener():
    """A socket that accepts connections (the kernel's backlog) and never says a word: a scheduler that hangs."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    return server, f"tcp://127.0.0.1:{server.getsockname()[1]}"


def _closed_port():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now: connections are refused
    return f"tcp://127.0.0.1:{port}"


def test_an_unreachable_or_silent_scheduler_is_one_line_within_the_timeout(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(sweep_module, "DASK_CONNECT_TIMEOUT", 1.0)
    server, silent = _silent_listener()
    try:
        for address in (_closed_port(), silent, "nonsense", "foo://10.0.0.5:8786"):
            started = time.monotonic()
            with pytest.raises(ScenarioError) as caught:
                run_sweep(ROOT / "scenarios/impact.yaml", "mic", sweep_points(GRID), tmp_path / "out", executor="dask",
                          scheduler=address, overrides=["simulation.duration=0.05"])
            elapsed = time.monotonic() - started
            message = str(caught.value)
            assert message.startswith("--scheduler: cannot reach a Dask scheduler at") and "\n" not in message, message
            assert "it is given 1 s to answer" in message and address in message
            assert elapsed < 1.0 + 6.0, (address, elapsed)  # the timeout, and the points' checks, not a minute
            assert not list((tmp_path / "out").glob("points/*.json"))
    finally:
        server.close()


def test_the_scheduler_help_states_the_timeout():
    from typer.testing import CliRunner

    from micbench.cli import app

    text = " ".join(CliRunner().invoke(app, ["sweep", "--help"], terminal_width=200).output.replace("│", " ").split())
    assert f"does not answer within {DASK_CONNECT_TIMEOUT:g} s is an error (exit 2)" in text


@pytest.mark.faults
def test_the_sweep_command_gives_up_on_an_unreachable_scheduler_in_one_line_and_exit_2(tmp_path):
    """The default timeout, end to end: exit 2 and one line after about DASK_CONNECT_TIMEOUT s (it took up to a minute)."""
    pytest.importorskip("distributed")
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "micbench.cli", "sweep", "scenarios/impact.yaml", "--grid", GRID[0], "--set",
                           "simulation.duration=0.05", "--executor", "dask", "--scheduler", _closed_port(), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120, cwd=ROOT)
    elapsed = time.monotonic() - started
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach a Dask scheduler" in lines[0] and f"{DASK_CONNECT_TIMEOUT:g} s" in lines[0], proc.stderr
    assert DASK_CONNECT_TIMEOUT <= elapsed < DASK_CONNECT_TIMEOUT + 20, elapsed
