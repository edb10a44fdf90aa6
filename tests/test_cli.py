"""The command line, as a user meets it."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from micbench.analysis.metrics import TIMING_METRICS
from micbench.cli import main

pytestmark = pytest.mark.cli

REQUIRED = ["t", "obj_x", "obj_y", "obj_theta", "err_x", "err_y", "err_theta", "fc_x", "fc_y", "fc_est_x", "fc_est_y",
            "tau_1_1", "tau_1_2", "tau_2_1", "tau_2_2"]


def _micbench(*args):
    return subprocess.run([sys.executable, "-c", "from micbench.cli import main; main()", *args],
                          capture_output=True, text=True, timeout=300)


def test_run_writes_every_file(tmp_path):
    out = tmp_path / "run"
    p = _micbench("run", "scenarios/impact.yaml", "--set", "simulation.duration=0.3", "--out", str(out))
    assert p.returncode == 0, p.stderr
    for name in ("metrics.json", "metrics.csv", "timeseries.csv", "figure.png", "manifest.json"):
        assert (out / name).stat().st_size > 0, name
    assert not list(out.glob(".*.tmp"))
    ts = pd.read_csv(out / "timeseries.csv")
    assert set(REQUIRED) <= set(ts.columns)
    assert len(ts) == 301 and ts["t"].iloc[-1] == 0.3
    man = json.loads((out / "manifest.json").read_text())
    for key in ("micbench_version", "scenario_sha256", "seed", "wall_time", "real_time_factor"):
        assert key in man
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert "impact -- mic" in p.stdout


def test_same_run_same_files(tmp_path):
    args = ["run", "scenarios/impact.yaml", "--set", "simulation.duration=0.2", "--no-plot", "--quiet"]
    for d in ("a", "b"):
        assert _micbench(*args, "--out", str(tmp_path / d)).returncode == 0
    for name in ("timeseries.csv", "metrics.csv"):
        a = (tmp_path / "a" / name).read_text().splitlines()
        b = (tmp_path / "b" / name).read_text().splitlines()
        if name == "metrics.csv":  # timing differs by nature
            timing = tuple(f"{m}," for m in TIMING_METRICS)  # (wall time, the controller's compute time)
            a = [x for x in a if not x.startswith(timing)]
            b = [x for x in b if not x.startswith(timing)]
        assert a == b


def test_bad_override_is_one_line_exit_2():
    p = _micbench("run", "scenarios/impact.yaml", "--set", "object.mass=-3")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "object.mass" in lines[0] and "positive" in lines[0]
    assert "Traceback" not in p.stderr


def test_unknown_controller_lists_the_known_ones():
    p = _micbench("run", "scenarios/impact.yaml", "--controller", "nope")
    assert p.returncode == 2
    assert "unknown controller 'nope'" in p.stderr and "mic" in p.stderr


def test_bad_gain_names_the_field(tmp_path):
    p = _micbench("run", "scenarios/impact.yaml", "--set", "controllers.mic.Wx=[1,1,1,1]")
    assert p.returncode == 2 and "controllers.mic.Wx" in p.stderr


def test_help_explains_run():
    p = _micbench("run", "--help")
    assert p.returncode == 0
    for word in ("--controller", "--set", "--out", "--no-plot"):
        assert word in p.stdout


def test_missing_file_exit_2(capsys):
    try:
        main(["run", "no/such.yaml"])
    except SystemExit as exc:
        assert exc.code == 2
    assert "no/such.yaml: file not found" in capsys.readouterr().err


def test_gain_of_wrong_size_is_a_load_error():
    p = _micbench("run", "scenarios/impact.yaml", "--set", "controllers.mic.W=[1,1,1]")
    assert p.returncode == 2
    assert "controllers.mic.W: must be a list of 4 numbers" in p.stderr


def test_list_shows_controllers_and_scenarios():
    p = _micbench("list")
    assert p.returncode == 0
    for word in ("ic", "oic", "mic", "Multiple Impedance", "scenarios/impact.yaml"):
        assert word in p.stdout


def test_check_controller_passes_the_example_and_fails_a_broken_one(tmp_path):
    p = _micbench("check-controller", "examples.jt_pd_example:JacobianTransposePD")
    assert p.returncode == 0 and "FAIL" not in p.stdout
    p = _micbench("check-controller", "tests.test_conformance:ThirdPartyHold", "--scenario", "scenarios/rigid_impact.yaml")
    assert p.returncode == 0
    p = _micbench("check-controller", "nope")
    assert p.returncode == 2 and "unknown controller" in p.stderr


def test_check_controller_exit_1_on_a_failing_check():
    p = _micbench("check-controller", "tests.test_conformance:WrongShape")
    assert p.returncode == 1 and "FAIL" in p.stdout


def test_stability_command_reports_a_verdict():
    p = _micbench("stability", "scenarios/impact.yaml", "--at", "8", "--poles", "3")
    assert p.returncode == 0, p.stderr
    assert "stable (spectral radius 0.9996" in p.stdout and "slowest mode" in p.stdout
    p = _micbench("stability", "scenarios/impact.yaml", "--at", "20")
    assert p.returncode == 2 and "--at: must be within the run" in p.stderr


@pytest.mark.parametrize("sets, code, text", [
    (["simulation.divergence_speed=0.05"], 3, "diverged at t = "),
    (["arms.0.q0=[0.0, 0.0]"], 3, "diverged at t = 0.000 s"),
    (["object.grasp_points=[[-0.3, 0.0], [3.3, 0.0]]"], 2, "beyond its reach"),
])
def test_exit_codes_tell_diverged_from_bad_input(sets, code, text, tmp_path):
    cmd = [sys.executable, "-c", "from micbench.cli import main; main()", "run", "scenarios/impact.yaml", "--no-plot", "-q",
           "--out", str(tmp_path)] + [a for s in sets for a in ("--set", s)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == code, p.stderr
    assert text in p.stderr and "Traceback" not in p.stderr
    if code == 3:  # a result: its files are there
        assert json.loads((tmp_path / "manifest.json").read_text())["status"] == "diverged"


def test_debug_shows_the_traceback_and_internal_errors_are_one_line(tmp_path):
    base = [sys.executable, "-c", "from micbench.cli import main; main()"]
    p = subprocess.run(base + ["--debug", "run", "scenarios/impact.yaml", "--set", "object.mass=-1"], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" in p.stderr and p.stderr.strip().endswith("got -1")
    plugin = tmp_path / "broken_plugin.py"
    plugin.write_text("from micbench.controllers.ic import ImpedanceController\n"
                      "class Broken(ImpedanceController):\n"
                      "    def step(self, t, m, s):\n"
                      "        raise KeyError('oops')\n")
    p = subprocess.run(base + ["run", str(Path.cwd() / "scenarios/impact.yaml"), "-c", "broken_plugin:Broken", "--no-plot", "-q",
                               "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode in (4, 5), p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


def _interrupt(cmd, ready, timeout=120):
    """Start ``cmd``, send SIGINT once ``ready()`` holds, return (returncode, stderr)."""
    import signal
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + timeout
    while time.time() < deadline and not ready() and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err


def test_ctrl_c_during_compare_keeps_the_finished_runs(tmp_path):
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "micbench.cli", "compare", "mic", "ic", "--scenario", "scenarios/impact.yaml",
           "--scenario", "scenarios/free_motion.yaml", "--set", "simulation.duration=60", "--jobs", "1", "--no-plot",
           "--out", str(out)]
    code, err = _interrupt(cmd, lambda: len(list((out / "runs" / "mic_vs_ic").glob("*.json"))) >= 1)
    assert code == 130, err
    runs = sorted((out / "runs" / "mic_vs_ic").glob("*.json"))
    assert 1 <= len(runs) < 4
    for r in runs:
        assert json.loads(r.read_text())["status"] == "ok"
    assert not (out / "mic_vs_ic.csv").exists()  # no table of a comparison that did not finish
    assert [p for p in out.rglob("*") if p.name.endswith(".tmp")] == []


def test_ctrl_c_during_run_leaves_no_partial_file(tmp_path):
    import time

    out = tmp_path / "run"
    start = time.time()
    # 150 s simulated: several seconds of loop even on the compiled engine, so the signal lands inside it
    code, err = _interrupt([sys.executable, "-m", "micbench.cli", "run", "scenarios/impact.yaml", "--no-plot", "--out", str(out),
                            "--set", "simulation.duration=150"], lambda: time.time() - start > 2.5)
    assert code == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not out.exists() or list(out.rglob("*")) == []
