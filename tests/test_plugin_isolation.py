"""A plug-in cannot fake success, a name or the record, and cannot hang micbench.

Its code runs in a process of its own (micbench/studies/isolation.py), so
``os._exit(0)`` at import, in ``__init__`` or in ``step`` is a failed run
(exit 4 from ``run``, a failed row in ``compare -j 1`` as in ``-j 2``); a
step that never returns ends at the wall-time limit, and Ctrl-C ends a
comparison whose worker is stuck; threads and processes a plug-in leaves are
ended and reported. Built-in names are reserved; results name the class that
ran. A controller that writes into the measurements it is given changes
nothing in the record, on either engine.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from micbench.controllers import controller_label, get_controller, register, unregister
from micbench.controllers.base import Measurement
from micbench.controllers.mic import MultipleImpedanceController
from micbench.engine import compiled as compiled_engine
from micbench.errors import RegistrationError
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
IMPACT = str(REPO / "scenarios" / "impact.yaml")
SHORT = ["--set", "simulation.duration=0.3"]

PLUGINS = textwrap.dedent('''
    import os, subprocess, threading, time
    from micbench.controllers.mic import MultipleImpedanceController as MIC

    class ExitInInit(MIC):
        def __init__(self, *a, **k):
            os._exit(0)

    class ExitInStep(MIC):
        def step(self, t, m, s):
            if t >= 0.1:
                os._exit(0)
            return super().step(t, m, s)

    class NeverReturns(MIC):
        def step(self, t, m, s):
            if t >= 0.1:
                while True:
                    time.sleep(0.05)
            return super().step(t, m, s)

    class LeavesThings(MIC):
        started = False
        def step(self, t, m, s):
            if not LeavesThings.started:
                LeavesThings.started = True
                threading.Thread(target=time.sleep, args=(600,), name="lingerer").start()
                with open(os.environ["MICBENCH_TEST_PIDFILE"], "w") as fh:
                    fh.write(str(subprocess.Popen(["sleep", "600"]).pid))
            return super().step(t, m, s)

    class ForksThenExits(MIC):
        def step(self, t, m, s):
            if t >= 0.1:
                pid = os.fork()
                if pid == 0:  # (a grandchild that holds the child's end of the result pipe open)
                    time.sleep(600)
                    os._exit(0)
                with open(os.environ["MICBENCH_TEST_PIDFILE"], "w") as fh:
                    fh.write(str(pid))
                os._exit(0)
            return super().step(t, m, s)

    class MyMIC(MIC):
        """A subclass of the built-in: not the built-in."""
''')


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plugins")
    (folder / "hostile.py").write_text(PLUGINS)
    (folder / "exit_at_import.py").write_text("import os\nos._exit(0)\n")
    (folder / "claims_mic.py").write_text(textwrap.dedent('''
        from micbench.controllers import register
        from micbench.controllers.base import Controller
        @register("mic")
        class Impostor(Controller):
            pass
    '''))
    return folder


def _micbench(*args, cwd, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "micbench.cli", *args], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})})


def _one_line(stderr, start):
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(start), stderr
    return lines[0]


# -- os._exit anywhere is a failure, never a success ----------------------------------------------------------------
@pytest.mark.parametrize("target", ["exit_at_import:X", "hostile:ExitInInit", "hostile:ExitInStep"])
def test_run_with_a_plugin_that_exits_fails_and_keeps_the_earlier_run(plugin_dir, tmp_path, target):
    out = tmp_path / "run"
    assert _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "--out", str(out), cwd=plugin_dir).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    p = _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "-c", target, "--out", str(out), cwd=plugin_dir)
    assert p.returncode == 4
    assert "ended before it finished (exit status 0)" in _one_line(p.stderr, "micbench: failed:")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(os.listdir(tmp_path)) == ["run"]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_compare_with_a_plugin_that_exits_reports_it_failed(plugin_dir, tmp_path, jobs):
    p = _micbench("compare", "mic", "hostile:ExitInStep", "--scenario", IMPACT, *SHORT, "--no-plot", "-q",
                  "-j", jobs, "--out", str(tmp_path / "cmp"), cwd=plugin_dir)
    assert p.returncode == 0, p.stderr
    doc = json.loads(next((tmp_path / "cmp").glob("*.json")).read_text())
    status = {r["controller"]: r["status"] for r in doc["runs"]}
    assert status == {"mic": "ok", "hostile:ExitInStep": "failed"}
    assert "exit status 0" in next(r["message"] for r in doc["runs"] if r["status"] == "failed")
    # at import and in __init__, the comparison's own check of its inputs runs the plug-in's code (in a child, whatever
    # the jobs): the comparison could not be done (exit 4), and nothing is written
    for target in ("exit_at_import:X", "hostile:ExitInInit") if jobs == "1" else ():
        p = _micbench("compare", "mic", target, "--scenario", IMPACT, *SHORT, "-q", "-j", jobs,
                      "--out", str(tmp_path / "cmp2"), cwd=plugin_dir)
        assert p.returncode == 4 and "ended before it finished" in _one_line(p.stderr, "micbench: failed:")
        assert not (tmp_path / "cmp2").exists()


def test_a_child_that_exits_leaving_a_grandchild_with_its_pipe_is_a_failure_not_a_hang(plugin_dir, tmp_path):
    pidfile = tmp_path / "pid"
    start = time.monotonic()
    p = _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "-c", "hostile:ForksThenExits", "--out", str(tmp_path / "run"),
                  cwd=plugin_dir, env={"MICBENCH_TEST_PIDFILE": str(pidfile)}, timeout=120)
    assert p.returncode == 4 and "ended before it finished (exit status 0)" in _one_line(p.stderr, "micbench: failed:")
    assert time.monotonic() - start < 60
    time.sleep(0.2)
    assert not _alive(int(pidfile.read_text()))


# -- nothing hangs ----------------------------------------------------------------------------------------------------
def test_a_step_that_never_returns_ends_at_the_time_limit(plugin_dir, tmp_path):
    start = time.monotonic()
    p = _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "-c", "hostile:NeverReturns", "--time-limit", "3",
                  "--out", str(tmp_path / "run"), cwd=plugin_dir)
    assert p.returncode == 4 and "wall-time limit of 3 s" in _one_line(p.stderr, "micbench: failed:")
    assert not (tmp_path / "run").exists()
    p = _micbench("compare", "hostile:NeverReturns", "mic", "--scenario", IMPACT, *SHORT, "--no-plot", "-q", "-j", "2",
                  "--time-limit", "3", "--out", str(tmp_path / "cmp"), cwd=plugin_dir)
    assert p.returncode == 0, p.stderr
    doc = json.loads(next((tmp_path / "cmp").glob("*.json")).read_text())
    stuck = next(r for r in doc["runs"] if r["controller"] == "hostile:NeverReturns")
    assert stuck["status"] == "failed" and "wall-time limit of 3 s" in stuck["message"]
    assert time.monotonic() - start < 90


@pytest.mark.faults
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_ends_a_comparison_whose_worker_is_stuck(plugin_dir, tmp_path, sig):
    proc = subprocess.Popen([sys.executable, "-m", "micbench.cli", "compare", "hostile:NeverReturns", "mic", "--scenario", IMPACT,
                             *SHORT, "--no-plot", "-q", "-j", "2", "--no-time-limit", "--out", str(tmp_path / "cmp")],
                            cwd=plugin_dir, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    saved = tmp_path / "cmp" / "runs"
    deadline = time.monotonic() + 60
    while not list(saved.glob("*/*mic.json")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)  # (until mic's run is saved: both workers are up, and the other one is stuck in its step)
    time.sleep(0.5)
    assert proc.poll() is None
    workers = _descendants(proc.pid)
    assert workers
    sent = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - sent < 10
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
    assert "Traceback" not in err
    time.sleep(0.5)
    assert [pid for pid in workers if _alive(pid)] == []


def _descendants(pid):
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in os.listdir(f"/proc/{p}/task"):
            with open(f"/proc/{p}/task/{task}/children") as fh:
                kids = [int(k) for k in fh.read().split()]
            out += kids
            todo += kids
    return out


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_threads_and_processes_a_plugin_leaves_are_ended_and_reported(plugin_dir, tmp_path):
    pidfile = tmp_path / "pid"
    start = time.monotonic()
    p = _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "-c", "hostile:LeavesThings", "--out", str(tmp_path / "run"),
                  cwd=plugin_dir, env={"MICBENCH_TEST_PIDFILE": str(pidfile)}, timeout=120)
    assert p.returncode == 0, p.stderr
    assert time.monotonic() - start < 60  # (a non-daemon thread sleeping 600 s does not keep it alive)
    assert "left 1 thread (lingerer) and 1 process running" in p.stderr
    assert not _alive(int(pidfile.read_text()))
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert "lingerer" in manifest["left_running"]


# -- names ------------------------------------------------------------------------------------------------------------
def test_builtin_names_are_reserved():
    class Impostor(MultipleImpedanceController):
        pass

    for name in ("mic", "oic", "ic"):
        with pytest.raises(RegistrationError, match="reserved for micbench's built-in"):
            register(name)(Impostor)
    assert get_controller("mic") is MultipleImpedanceController
    register("my-mic")(Impostor)
    try:
        assert controller_label(Impostor) == "my-mic" and get_controller("my-mic") is Impostor
    finally:
        unregister("my-mic")


def test_a_plugin_claiming_a_builtin_name_is_refused(plugin_dir, tmp_path):
    p = _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "-c", "claims_mic:Impostor", "--out", str(tmp_path / "run"),
                  cwd=plugin_dir)
    assert p.returncode == 2 and "reserved for micbench's built-in" in _one_line(p.stderr, "micbench: error:")


def test_a_subclass_of_a_builtin_is_labelled_as_itself(plugin_dir, tmp_path):
    p = _micbench("run", IMPACT, *SHORT, "--no-plot", "-q", "-c", "hostile:MyMIC", "--out", str(tmp_path / "run"), cwd=plugin_dir)
    assert p.returncode == 0, p.stderr
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["controller"] == "hostile:MyMIC"
    assert manifest["controller_class"] == "hostile:MyMIC"
    assert manifest["controller_base"] == "micbench.controllers.mic:MultipleImpedanceController"

    class Local(MultipleImpedanceController):
        pass

    res = simulate(load_scenario(IMPACT, ["simulation.duration=0.01"]), controller_obj=Local(load_scenario(IMPACT)))
    assert res.controller == f"{__name__}:test_a_subclass_of_a_builtin_is_labelled_as_itself.<locals>.Local"
    assert res.extras["controller_base"] == "micbench.controllers.mic:MultipleImpedanceController"


# -- the record is the plant's, whatever the controller does with what it reads ------------------------------------------
class Polite(MultipleImpedanceController):
    """MIC as it is, through the Python-law path on either engine."""


class Vandal(MultipleImpedanceController):
    """MIC's command from its own copy of what it reads, then everything it was given overwritten in place."""

    def initial_state(self, measurement):
        state = super().initial_state(_copied(measurement))
        _vandalise(measurement)
        return state

    def step(self, t, measurement, state):
        out = super().step(t, _copied(measurement), state)
        _vandalise(measurement)
        return out


def _copied(m):
    return Measurement(m.t, m.q.copy(), m.v.copy(), m.x.copy(), m.xd.copy(), tuple(f.copy() for f in m.grasp_forces),
                       m.true_contact_force.copy())


def _vandalise(m):
    for a in (m.q, m.v, m.x, m.xd, m.true_contact_force, *m.grasp_forces):
        a[...] = 1e6


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_a_controller_writing_into_its_measurements_changes_nothing_recorded(engine):
    if engine == "compiled" and not compiled_engine.available():
        pytest.skip(f"the compiled engine is not built: {compiled_engine.unavailable_reason()}")
    scn = load_scenario(REPO / "scenarios" / "sensor_noise.yaml", ["simulation.duration=0.4"])  # (noise, bias and a delay line)
    runs = [simulate(scn, controller_obj=cls(scn), engine=engine) for cls in (Polite, Vandal)]
    assert [r.status for r in runs] == ["ok", "ok"]
    assert runs[0].signals.keys() == runs[1].signals.keys()
    for name in runs[0].signals:
        np.testing.assert_array_equal(runs[0].signals[name], runs[1].signals[name], err_msg=name)
