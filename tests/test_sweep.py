"""micbench sweep: grids and seeded Monte Carlo, resume, Ctrl-C, executors that agree."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from micbench.errors import ScenarioError
from micbench.studies.sweep import parse_random, run_sweep, sweep_points

pytestmark = pytest.mark.cli

SCENARIO = "scenarios/impact.yaml"
SHORT = ["simulation.duration=0.2"]
GRID = ["object.mass=2:4:3"]
RANDOM = ["impedance.K_p[3]=uniform(50,150)"]


def test_points_are_seeded_and_complete():
    a = sweep_points(GRID, RANDOM, samples=2, seed=7)
    b = sweep_points(GRID, RANDOM, samples=2, seed=7)
    c = sweep_points(GRID, RANDOM, samples=2, seed=8)
    assert a == b and a != c and len(a) == 6
    assert [v["object.mass"] for v, _ in a] == [2.0, 2.0, 3.0, 3.0, 4.0, 4.0]
    values, sets = a[0]
    assert sets[1] == f"impedance.K_p={[values['impedance.K_p']] * 3}"
    assert all(50 <= v["impedance.K_p"] <= 150 for v, _ in a)


@pytest.mark.parametrize("spec", ["K_p=uniform(3,1)", "K_p=lognormal(1,2)", "K_p=normal(1)", "K_p=loguniform(0,1)",
                                  "K_p=choice()", "uniform(1,2)", "K_p=uniform(a,b)"])
def test_bad_random_specs_are_one_line_errors(spec):
    with pytest.raises(ScenarioError):
        parse_random(spec)


def test_bad_points_are_caught_before_any_run(tmp_path):
    with pytest.raises(ScenarioError, match="object.mass"):
        run_sweep(SCENARIO, "mic", sweep_points(["object.mass=-1:1:3"]), tmp_path, overrides=SHORT)
    assert not (tmp_path / "points").exists()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    res = run_sweep(SCENARIO, "mic", sweep_points(GRID, RANDOM, samples=2, seed=1), out, overrides=SHORT)
    assert len(res.rows) == 6 and {r["status"] for r in res.rows} == {"ok"}
    return out


def test_local_workers_give_the_same_table(reference, tmp_path):
    run_sweep(SCENARIO, "mic", sweep_points(GRID, RANDOM, samples=2, seed=1), tmp_path, overrides=SHORT, jobs=2)
    assert (tmp_path / "sweep.csv").read_bytes() == (reference / "sweep.csv").read_bytes()
    import pandas as pd

    assert pd.read_parquet(tmp_path / "sweep.parquet").equals(pd.read_parquet(reference / "sweep.parquet"))


def test_dask_local_cluster_gives_the_same_table(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        run_sweep(SCENARIO, "mic", sweep_points(GRID, RANDOM, samples=2, seed=1), tmp_path, overrides=SHORT,
                  executor="dask", scheduler=cluster.scheduler_address)
    assert (tmp_path / "sweep.csv").read_bytes() == (reference / "sweep.csv").read_bytes()


def test_resume_skips_finished_points_and_refuses_another_sweep(reference, tmp_path):
    import shutil

    shutil.copytree(reference / "points", tmp_path / "points")
    for name in ("000001.json", "000004.json"):
        (tmp_path / "points" / name).unlink()
    done = []
    points = sweep_points(GRID, RANDOM, samples=2, seed=1)
    with pytest.raises(ScenarioError, match="--resume"):
        run_sweep(SCENARIO, "mic", points, tmp_path, overrides=SHORT)
    run_sweep(SCENARIO, "mic", points, tmp_path, overrides=SHORT, resume=True, progress=lambda d, t: done.append(d))
    assert done == [4, 5, 6]  # two points run, four taken from the files
    assert (tmp_path / "sweep.csv").read_bytes() == (reference / "sweep.csv").read_bytes()
    with pytest.raises(ScenarioError, match="different sweep"):
        run_sweep(SCENARIO, "mic", sweep_points(GRID, RANDOM, samples=2, seed=2), tmp_path, overrides=SHORT, resume=True)


def test_ctrl_c_keeps_finished_points_and_leaves_no_partial_file(tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "micbench.cli", "sweep", SCENARIO, "--grid", "object.mass=2:4:12",
           "--set", "simulation.duration=0.6", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=Path(__file__).resolve().parents[1])
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "points").glob("*.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()
    finished = sorted((out / "points").glob("*.json"))
    assert 2 <= len(finished) < 12
    for f in finished:
        json.loads(f.read_text())  # each finished point is whole
    lines = (out / "sweep.csv").read_text().splitlines()
    assert len(lines) == 1 + len(finished)
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []
    proc = subprocess.run(cmd + ["--resume"], capture_output=True, cwd=Path(__file__).resolve().parents[1], timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()
    assert len((out / "sweep.csv").read_text().splitlines()) == 13


def test_sweep_command_bad_input_exits_2(tmp_path):
    from micbench.cli import main

    for bad in (["--grid", "object.mass=1:2"], ["--random", "object.mass=uniform(2,1)", "-n", "3"], ["--random", "object.mass=uniform(1,2)"],
                ["--grid", "object.mass=1:2:2", "--executor", "ray"], ["--grid", "object.mass=1:2:2", "--executor", "dask"]):
        with pytest.raises(SystemExit) as exc:
            main(["sweep", SCENARIO, "--out", str(tmp_path / "x")] + bad)
        assert exc.value.code == 2, bad
