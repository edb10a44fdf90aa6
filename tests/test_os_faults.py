"""Faults of the system, injected: each is one line on stderr and the right exit code, never "internal error".

A file-size limit (RLIMIT_FSIZE, as ``ulimit -f`` sets it), a small tmpfs
(no space left; mounted only where the tests run as root), a tmpfs mounted
at the output folder (busy), standard output on /dev/full, names longer than
the file system allows, symbolic links in a loop, the working folder removed
before and during a run: exit 2 and one line that starts with
``micbench: error:``, names the path and says what to do. A run that meets the
fault leaves the folder's previous run whole and no staging folder beside it.
Standard output into a closed pipe: exit 141 and not a word (not even
Python's "Exception ignored" at shutdown).
"""

import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "micbench.cli"]
IMPACT = str(REPO / "scenarios" / "impact.yaml")
RUN = CLI + ["run", IMPACT, "--no-plot", "-q"]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}  # (-m micbench.cli from any working folder)


def _micbench(args, **kw):
    kw.setdefault("timeout", 300)
    return subprocess.run(args, capture_output=True, text=True, env=kw.pop("env", ENV), **kw)


def _one_error_line(p, code=2):
    """The one line ``p`` printed on stderr, which starts with "micbench: error:", and exit ``code``."""
    lines = p.stderr.strip().splitlines()
    assert p.returncode == code, p.stderr
    assert len(lines) == 1 and lines[0].startswith("micbench: error: "), p.stderr
    assert "internal error" not in p.stderr and "Traceback" not in p.stderr
    return lines[0]


def _whole_run(folder):
    """The manifest of the one whole run in ``folder`` (every listed file there with its SHA-256, nothing else)."""
    manifest = json.loads((folder / "manifest.json").read_text())
    assert sorted(p.name for p in folder.iterdir()) == sorted(manifest["files"])
    for name, digest in manifest["sha256"].items():
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest, name
    return manifest


def _leftovers(parent):
    return [p.name for p in Path(parent).iterdir() if ".staging-" in p.name or ".old-" in p.name or p.name.endswith(".tmp")]


def _previous_run(out, duration=0.1):
    p = _micbench(RUN + ["--set", f"simulation.duration={duration}", "--out", str(out)])
    assert p.returncode == 0, p.stderr
    return _whole_run(out)


# --------------------------------------------------------------------------
# a file-size limit (ulimit -f): EFBIG, SIGXFSZ ignored by micbench itself
# --------------------------------------------------------------------------
def _file_size_limit(limit):
    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_file_beyond_ulimit_f_is_one_line_and_the_previous_run_survives(tmp_path):
    out = tmp_path / "run"
    old = _previous_run(out)  # (about 80 kB: within the limit below, which the 1 s run's time series exceeds)
    p = _micbench(RUN + ["--set", "simulation.duration=1", "--out", str(out)], preexec_fn=_file_size_limit(200_000))
    line = _one_error_line(p)  # (not killed by SIGXFSZ, which would be -25)
    assert "File too large [EFBIG]" in line and "ulimit -f" in line
    assert _whole_run(out) == old
    assert _leftovers(tmp_path) == []


# --------------------------------------------------------------------------
# a small tmpfs: no space left on the device
# --------------------------------------------------------------------------
@pytest.fixture
def tmpfs(tmp_path):
    """A mount point of a 300 kB tmpfs (skipped where one cannot be mounted: not root, no mount)."""
    def mount(where, size="300k"):
        where.mkdir(exist_ok=True)
        if os.geteuid() != 0 or shutil.which("mount") is None:
            pytest.skip("mounting a tmpfs needs root (the tests run as uid %d)" % os.geteuid())
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True, text=True)
        if p.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
        mounted.append(where)
        return where

    mounted = []
    yield mount
    for where in mounted:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


@pytest.mark.faults
def test_no_space_left_is_one_line_and_the_previous_run_survives(tmp_path, tmpfs):
    disk = tmpfs(tmp_path / "disk")
    out = disk / "run"
    old = _previous_run(out)
    p = _micbench(RUN + ["--set", "simulation.duration=1", "--out", str(out)])
    line = _one_error_line(p)
    assert "No space left on device [ENOSPC]" in line and "free some space" in line
    assert _whole_run(out) == old
    assert _leftovers(disk) == []


@pytest.mark.faults
def test_a_mount_point_as_the_output_folder_is_refused_before_the_run(tmp_path, tmpfs):
    out = tmpfs(tmp_path / "mnt", size="10m")
    p = _micbench(RUN + ["--set", "simulation.duration=0.1", "--out", str(out)])
    # (a run is swapped in by renaming its folder, which a mount point refuses (EBUSY): so it is refused before the run)
    line = _one_error_line(p)
    assert "is a mount point" in line and str(out) in line and "give a folder inside it" in line
    assert list(out.iterdir()) == [] and _leftovers(tmp_path) == []


# --------------------------------------------------------------------------
# standard output on a full device
# --------------------------------------------------------------------------
@pytest.mark.parametrize("args", [["list"], ["metrics"], ["--help"], ["stability", IMPACT]], ids=lambda a: a[0])
def test_standard_output_on_a_full_device_is_one_line(args):
    with open("/dev/full", "w") as full:
        p = subprocess.run(CLI + args, stdout=full, stderr=subprocess.PIPE, text=True, env=ENV, timeout=300)
    line = _one_error_line(p)
    assert line.startswith("micbench: error: standard output: No space left on device [ENOSPC]")


def test_a_run_whose_standard_output_is_full_keeps_its_folder(tmp_path):
    out = tmp_path / "run"
    with open("/dev/full", "w") as full:
        p = subprocess.run(CLI + ["run", IMPACT, "--no-plot", "--set", "simulation.duration=0.2", "--out", str(out)], stdout=full,
                           stderr=subprocess.PIPE, text=True, env=ENV, timeout=300)
    assert "standard output" in _one_error_line(p)
    assert _whole_run(out)["simulated_time"] == pytest.approx(0.2)  # (the table is printed after the folder is in place)


# --------------------------------------------------------------------------
# names too long, links in a loop
# --------------------------------------------------------------------------
def test_a_name_longer_than_the_file_system_allows_is_one_line(tmp_path):
    long = tmp_path / ("n" * 300)
    line = _one_error_line(_micbench(RUN + ["--out", str(long)]))
    assert "File name too long" in line and "shorten the name" in line
    deep = tmp_path.joinpath(*["d" * 200] * 25)  # (each name legal, the path beyond PATH_MAX)
    line = _one_error_line(_micbench(RUN + ["--out", str(deep)]))
    assert "File name too long" in line
    assert "File name too long" in _one_error_line(_micbench(CLI + ["run", str(long) + ".yaml"]))
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["loop", "loop/run"])
@pytest.mark.parametrize("command", ["run", "compare", "sweep"])
def test_a_symlink_loop_is_one_line(tmp_path, command, where):
    (tmp_path / "loop").symlink_to(tmp_path / "back")
    (tmp_path / "back").symlink_to(tmp_path / "loop")
    args = {"run": RUN, "compare": CLI + ["compare", "mic", "ic", "--scenario", IMPACT, "-j", "1", "--no-plot", "-q"],
            "sweep": CLI + ["sweep", IMPACT, "--grid", "object.mass=2:4:2"]}[command]
    line = _one_error_line(_micbench(args + ["--set", "simulation.duration=0.1", "--out", str(tmp_path / where)]))
    assert "Too many levels of symbolic links [ELOOP]" in line and str(tmp_path / "loop") in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["back", "loop"]


def test_a_scenario_behind_a_symlink_loop_is_one_line(tmp_path):
    (tmp_path / "a.yaml").symlink_to(tmp_path / "b.yaml")
    (tmp_path / "b.yaml").symlink_to(tmp_path / "a.yaml")
    line = _one_error_line(_micbench(CLI + ["run", str(tmp_path / "a.yaml")]))
    assert str(tmp_path / "a.yaml") in line and "symbolic links" in line


# --------------------------------------------------------------------------
# the working folder removed
# --------------------------------------------------------------------------
@pytest.mark.parametrize("out", ["absolute", "default"])
def test_a_working_folder_removed_before_the_run_is_one_line(tmp_path, out):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    args = RUN + ["--set", "simulation.duration=0.1"] + (["--out", str(tmp_path / "out")] if out == "absolute" else [])
    p = _micbench(args, cwd=cwd, preexec_fn=lambda: os.rmdir(cwd))  # (the child enters cwd, then removes it, then micbench starts)
    line = _one_error_line(p)
    assert "the working folder" in line and "cd into a folder that exists" in line
    assert list(tmp_path.iterdir()) == []


def test_micbench_list_in_a_removed_working_folder_lists_the_controllers(tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    p = _micbench(CLI + ["list"], cwd=cwd, preexec_fn=lambda: os.rmdir(cwd))
    assert p.returncode == 0 and "mic" in p.stdout and p.stderr == ""


def test_a_working_folder_removed_during_the_run_is_one_line(tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    proc = subprocess.Popen(RUN + ["--set", "simulation.duration=40", "--out", "rel"], cwd=cwd, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not any(".staging-" in p.name for p in cwd.iterdir()):
        time.sleep(0.02)
    shutil.rmtree(cwd)
    out, err = proc.communicate(timeout=300)
    line = _one_error_line(subprocess.CompletedProcess(proc.args, proc.returncode, out, err))
    assert "working folder was removed" in line and "cd into a folder that exists" in line
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------
# a closed pipe: 141, quietly
# --------------------------------------------------------------------------
@pytest.mark.parametrize("args", [["list"], ["metrics"], ["--help"], ["run", "--help"], ["stability", IMPACT],
                                  ["compare", "mic", "oic", "--scenario", IMPACT, "--set", "simulation.duration=0.2", "-j", "2",
                                   "--no-plot", "--out", "{tmp}/cmp"]], ids=lambda a: "-".join(a[:2]))
def test_a_closed_pipe_exits_141_without_a_word(tmp_path, args):
    proc = subprocess.Popen(CLI + [a.format(tmp=tmp_path) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
    proc.stdout.close()  # (the reader is gone before micbench writes its first byte, as `| head -0` would)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, err
    assert err == ""  # (no "Exception ignored ... BrokenPipeError", no message)


def test_a_run_into_a_closed_pipe_keeps_its_folder(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(CLI + ["run", IMPACT, "--no-plot", "--set", "simulation.duration=0.2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141 and err == ""
    assert _whole_run(out)["simulated_time"] == pytest.approx(0.2)


def test_micbench_list_into_head_is_quiet_through_a_shell():
    p = subprocess.run(["bash", "-c", f"{' '.join(CLI)} list | head -1; exit ${{PIPESTATUS[0]}}"], capture_output=True, text=True,
                       env=ENV, timeout=120)
    assert p.returncode in (0, 141) and p.stderr == ""  # (0 when the table fit in the pipe before head closed it)
    assert len(p.stdout.splitlines()) == 1
