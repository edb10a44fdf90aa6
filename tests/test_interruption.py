"""Signals and concurrent writers: every output folder is one whole run or absent, resumes are exact, no orphans.

SIGINT, SIGTERM and SIGKILL land at seeded random moments of ``run``,
``compare`` and ``sweep``, into fresh folders and into folders that hold a
previous result; afterwards each folder is checked against the manifest it
carries (every file listed, every SHA-256 equal, nothing else). A killed
sweep resumed gives the uninterrupted table byte for byte, and its worker
processes do not outlive it. SIGHUP (a closed terminal), SIGQUIT, SIGUSR1
and SIGALRM are cleaned up as SIGTERM is, with exit code 128 + the signal
(long cases in the ``faults`` group), in a run and in a comparison whose
workers do not outlive it, sent to the parent or to the whole process
group. Two writers into one folder: the second gets a one-line error
(exit 2) and the first's result is whole.
"""

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.cli

CLI = [sys.executable, "-m", "micbench.cli"]
IMPACT = "scenarios/impact.yaml"
MOMENTS = random.Random(14)  # the signals' moments: random, and the same every run
MORE_MOMENTS = random.Random(22)  # (the moments of the signals added later: the earlier cases' moments stay as they were)
#: the signals, besides SIGTERM, that end a command with SIGTERM's clean-up
ENDING = (signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1, signal.SIGALRM)


def exit_code(sig):
    """The exit code of a command ``sig`` ended: 130 for Ctrl-C, 128 + the signal for one that asks it to end, -9 killed."""
    return {signal.SIGINT: 130, signal.SIGKILL: -signal.SIGKILL}.get(sig, 128 + sig)


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def whole_run(folder):
    """The manifest of the one whole run in ``folder``, or None when there is none (absent or empty)."""
    if not folder.exists() or not any(folder.iterdir()):
        return None
    manifest = json.loads((folder / "manifest.json").read_text())
    assert sorted(p.name for p in folder.iterdir()) == sorted(manifest["files"]), "a file that is not this run's"
    for name, digest in manifest["sha256"].items():
        assert _sha(folder / name) == digest, f"{name} is not the file this run wrote"
    return manifest


def whole_comparison(folder, stem):
    """The JSON of the one whole comparison ``stem`` in ``folder`` (each listed file there with its SHA-256), or None."""
    visible = [p.name for p in folder.glob(f"*{stem}*.*") if not p.name.startswith(".")]  # (not a killed writer's staging)
    if not (folder / f"{stem}.json").exists():
        assert not visible, "files of a comparison without its JSON"
        return None
    doc = json.loads((folder / f"{stem}.json").read_text())
    for name, digest in doc["files"].items():
        assert _sha(folder / name) == digest, f"{name} is not the file this comparison wrote"
    stray = set(visible) - set(doc["files"]) - {f"{stem}.json"}
    assert not stray, f"files of another comparison: {stray}"
    return doc


def staging_left(parent):
    return [p.name for p in Path(parent).iterdir() if ".staging-" in p.name or p.name.endswith(".tmp")]


def _signal_at(cmd, sig, moment, timeout=180):
    """Start ``cmd``, send ``sig`` after ``moment`` seconds (if it still runs), return (returncode, stderr, pid)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + moment
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err, proc.pid


RUN = CLI + ["run", IMPACT, "--no-plot", "-q"]
CASES = [(sig, occupied, MOMENTS.uniform(0.3, 3.0)) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
         for occupied in (False, True) for _ in range(2)]
MORE_CASES = [(sig, occupied, MORE_MOMENTS.uniform(0.3, 3.0)) for sig in ENDING for occupied in (False, True)]


def _case_id(case):
    sig, occupied, moment = case
    return f"{sig.name}-{'occupied' if occupied else 'fresh'}-{moment:.2f}s"


@pytest.mark.parametrize("sig, occupied, moment", CASES + [pytest.param(*c, marks=pytest.mark.faults) for c in MORE_CASES],
                         ids=[_case_id(c) for c in CASES + MORE_CASES])
def test_a_signalled_run_leaves_one_whole_run_or_none(tmp_path, sig, occupied, moment):
    out = tmp_path / "run"
    old = None
    if occupied:
        assert subprocess.run(RUN + ["--set", "simulation.duration=0.5", "--out", str(out)], capture_output=True).returncode == 0
        old = whole_run(out)
    code, err, _ = _signal_at(RUN + ["--set", "simulation.duration=60", "--out", str(out)], sig, moment)
    assert "Traceback" not in err
    found = whole_run(out)
    if code == 0:
        assert found["simulated_time"] == pytest.approx(60.0)
    elif code == -sig and sig != signal.SIGKILL:
        # the signal came while Python was still starting, before micbench had its handlers (a loaded machine takes
        # longer than the earliest moments drawn): its default action ended the process, which had written nothing
        assert found == old and err == "", err
    else:
        assert code == exit_code(sig), err
        if sig in ENDING:
            assert err.strip().splitlines()[-1] == (f"micbench: terminated ({sig.name}); files already written are complete, "
                                                    "none is half-written")
        # the previous run untouched (or still none), or, for a signal held during the swap, the new run whole
        assert found == old or found["simulated_time"] == pytest.approx(60.0)
    if sig != signal.SIGKILL:
        assert staging_left(tmp_path) == []
    else:  # a killed run's staging folder is removed by the next run into the same folder
        assert subprocess.run(RUN + ["--set", "simulation.duration=0.2", "--out", str(out)], capture_output=True).returncode == 0
        assert staging_left(tmp_path) == [] and whole_run(out)["simulated_time"] == pytest.approx(0.2)


COMPARE = CLI + ["compare", "mic", "ic", "--scenario", IMPACT, "--scenario", "scenarios/free_motion.yaml", "--jobs", "2", "-q"]
COMPARE_CASES = [(sig, occupied, MOMENTS.uniform(1.0, 6.0)) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
                 for occupied in (False, True)]


@pytest.mark.parametrize("sig, occupied, moment", COMPARE_CASES,
                         ids=[f"{s.name}-{'occupied' if o else 'fresh'}-{m:.2f}s" for s, o, m in COMPARE_CASES])
def test_a_signalled_comparison_leaves_one_whole_comparison_or_none(tmp_path, sig, occupied, moment):
    out = tmp_path / "cmp"
    old = None
    if occupied:
        assert subprocess.run(COMPARE + ["--set", "simulation.duration=0.3", "--out", str(out)], capture_output=True).returncode == 0
        old = whole_comparison(out, "mic_vs_ic")
    code, err, _ = _signal_at(COMPARE + ["--set", "simulation.duration=8", "--out", str(out)], sig, moment)
    assert "Traceback" not in err
    found = whole_comparison(out, "mic_vs_ic")
    if code == 0:
        assert found["overrides"] == ["simulation.duration=8"]
    else:
        assert code == exit_code(sig), err
        assert found == old or found["overrides"] == ["simulation.duration=8"]  # (a signal held while the files moved in)
    for saved in (out / "runs" / "mic_vs_ic").glob("*.json") if (out / "runs" / "mic_vs_ic").exists() else []:
        assert json.loads(saved.read_text())["status"] == "ok"  # each saved run whole
    if sig != signal.SIGKILL and out.exists():
        assert staging_left(out) == []


def _children(pid):
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


SWEEP = CLI + ["sweep", IMPACT, "--grid", "object.mass=2:4:6", "--set", "simulation.duration=1.5", "--jobs", "2"]


@pytest.fixture(scope="module")
def uninterrupted_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "ref"
    p = subprocess.run(SWEEP + ["--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return (out / "sweep.csv").read_bytes()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_a_signalled_sweep_resumes_to_the_uninterrupted_table_and_leaves_no_orphan(tmp_path, uninterrupted_sweep, sig):
    out = tmp_path / "sw"
    proc = subprocess.Popen(SWEEP + ["--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and len(list((out / "points").glob("*.json"))) < 2:
        time.sleep(0.02)
    workers = _children(proc.pid)
    assert len(workers) >= 2  # (the pool's two workers, at least: the orphan check below is not vacuous)
    time.sleep(MOMENTS.uniform(0.0, 0.5))
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err
    if proc.returncode != 0:
        assert proc.returncode == exit_code(sig), err
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "a worker outlived its sweep"
    p = subprocess.run(SWEEP + ["--out", str(out), "--resume"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert (out / "sweep.csv").read_bytes() == uninterrupted_sweep
    assert staging_left(out) == [] and staging_left(out / "points") == []


ENDING_COMPARE = [(signal.SIGHUP, "group"), (signal.SIGHUP, "parent"), (signal.SIGQUIT, "parent"), (signal.SIGUSR1, "parent"),
                  (signal.SIGALRM, "parent")]


@pytest.mark.faults
@pytest.mark.parametrize("sig, to", ENDING_COMPARE, ids=[f"{s.name}-{to}" for s, to in ENDING_COMPARE])
def test_a_comparison_ended_by_another_signal_cleans_up_and_leaves_no_worker(tmp_path, sig, to):
    # "group": a closed terminal sends SIGHUP to the whole foreground group, workers included; "parent": kill -HUP <pid>
    out = tmp_path / "cmp"
    proc = subprocess.Popen(COMPARE + ["--set", "simulation.duration=8", "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and len(_children(proc.pid)) < 3:  # (two workers, a resource tracker)
        time.sleep(0.02)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    time.sleep(MORE_MOMENTS.uniform(0.0, 1.0))
    if to == "group":
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err
    assert proc.returncode == exit_code(sig), err
    assert err.strip().splitlines()[-1].startswith(f"micbench: terminated ({sig.name});")
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "a worker outlived its comparison"
    if out.exists():  # (a fresh folder: no comparison in it, finished runs perhaps, nothing half-written)
        assert whole_comparison(out, "mic_vs_ic") is None and staging_left(out) == []
        for saved in (out / "runs" / "mic_vs_ic").glob("*.json") if (out / "runs" / "mic_vs_ic").exists() else []:
            assert json.loads(saved.read_text())["status"] == "ok"
    assert staging_left(tmp_path) == []


def test_every_ending_signal_is_held_during_a_commit_and_delivered_after_it():
    from micbench.interrupts import Terminated, held, install, uninstall

    previous = install()
    try:
        for sig in (signal.SIGTERM, *ENDING):
            with pytest.raises(Terminated) as caught:
                inside = False
                with held():
                    # (to this thread: held() masks the calling thread, and a process-directed signal may go to another
                    # thread an earlier test left in this process, whose handler then runs here at once)
                    signal.pthread_kill(threading.get_ident(), sig)
                    time.sleep(0.05)  # (held: nothing is raised inside the block)
                    inside = True
                time.sleep(0.05)
            assert inside and caught.value.signum == sig
    finally:
        uninstall(previous)
    assert signal.getsignal(signal.SIGHUP) == previous[signal.SIGHUP]


def _wait_for(predicate, proc, timeout=60):
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and not predicate():
        time.sleep(0.02)
    return predicate()


def test_a_second_writer_into_a_run_folder_is_refused_and_the_first_is_whole(tmp_path):
    out = tmp_path / "run"
    first = subprocess.Popen(RUN + ["--set", "simulation.duration=40", "--out", str(out)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: any(".staging-" in p.name for p in tmp_path.iterdir()), first)
    second = subprocess.run(RUN + ["--set", "simulation.duration=0.2", "--out", str(out)], capture_output=True, text=True)
    assert second.returncode == 2 and len(second.stderr.strip().splitlines()) == 1
    assert "another micbench is writing" in second.stderr and str(first.pid) in second.stderr
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert whole_run(out)["simulated_time"] == pytest.approx(40.0)


def test_a_report_while_a_comparison_writes_the_same_folder_is_refused(tmp_path):
    results = tmp_path / "results"
    cmp = subprocess.Popen(CLI + ["compare", "ic", "oic", "mic", "--scenario", IMPACT, "--set", "simulation.duration=40", "--jobs", "1",
                                  "--no-plot", "-q", "--out", str(results / "compare")],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: (results / "compare").exists() and any(".staging-" in p.name for p in (results / "compare").iterdir()), cmp)
    rep = subprocess.run(CLI + ["report", "--quick", "--out", str(results)], capture_output=True, text=True, timeout=120)
    assert rep.returncode == 2 and "another micbench is writing" in rep.stderr and len(rep.stderr.strip().splitlines()) == 1
    assert not (results / "summary.md").exists()  # refused before any work
    _, err = cmp.communicate(timeout=300)
    assert cmp.returncode == 0, err
    assert whole_comparison(results / "compare", "ic_vs_oic_vs_mic")["overrides"] == ["simulation.duration=40"]


def _sigint_disposition():
    return int(signal.getsignal(signal.SIGINT))


def test_workers_start_ignoring_ctrl_c_and_the_parent_still_gets_it():
    # a Ctrl-C reaches the whole process group: a worker still in multiprocessing's bootstrap must not raise it there
    # (a traceback on the terminal), and the parent must still receive one that arrives while its workers start
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from micbench.studies.isolation import spawning as _spawning

    before = signal.getsignal(signal.SIGINT)
    with _spawning():
        pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=_sigint_disposition)
        future = pool.submit(_sigint_disposition)  # (the worker starts here; its initializer runs before any of our code)
    try:
        assert future.result(timeout=60) == int(signal.SIG_IGN)
    finally:
        pool.shutdown()
    assert signal.getsignal(signal.SIGINT) is before
    # the command line starts with Python's own SIGINT handler and the signal unblocked; in the test process an earlier
    # test may have left either changed (seen once in a full run: DID NOT RAISE), so the starting state is set here
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        with pytest.raises(KeyboardInterrupt):
            with _spawning():
                # held while the workers start, delivered just after; sent to this thread, which holds it (a
                # process-directed signal may go to a thread an earlier test left, which ignores it meanwhile)
                signal.pthread_kill(threading.get_ident(), signal.SIGINT)
            time.sleep(0.1)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, handler)
