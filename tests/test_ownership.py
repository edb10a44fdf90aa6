"""micbench never deletes or overwrites what it did not write; each command writes only a folder of its own kind.

A run folder is replaced only when it holds exactly one earlier run (every
entry a file its manifest lists, with the SHA-256 it records). Anything else
in it (a note, a subfolder, a changed file, a folder whose manifest merely
looks like micbench's) makes the run refuse it, leaving it byte for byte as
it was; content that appears during the run is found at the commit, the
folder is swapped back and the new run kept beside it. compare and sweep
accept only folders of their own kind. A symlinked --out is followed, never
replaced, and leaves nothing behind.
"""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from micbench.errors import OutputError
from micbench.output.folders import file_group, foreign_entries, run_folder, run_problems

pytestmark = pytest.mark.cli

SHORT = ["--set", "simulation.duration=0.05", "--no-plot", "-q"]


def _micbench(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "micbench.cli", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})


def _snapshot(folder):
    """Every path under ``folder`` (links not followed) with its bytes, link target or ``<dir>``."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            rel = str(p.relative_to(folder))
            out[rel] = ("link", os.readlink(p)) if p.is_symlink() else "<dir>" if p.is_dir() else p.read_bytes()
    return out


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    """A finished run's folder, to copy."""
    out = tmp_path_factory.mktemp("earlier") / "run"
    p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out


def _copy_run(src, dst):
    dst.mkdir(parents=True)
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def _fake_run(folder, names=("metrics.json",)):
    """Files a micbench run would have, each listed with its true digest."""
    folder.mkdir(parents=True, exist_ok=True)
    digests = {}
    for n in names:
        (folder / n).write_bytes(n.encode())
        digests[n] = hashlib.sha256(n.encode()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps({"micbench_version": "0.1.0", "files": [*names, "manifest.json"],
                                                      "sha256": digests}))


# -- what counts as one whole run ------------------------------------------------------------------------------
def test_a_whole_earlier_run_is_recognised_and_replaced(tmp_path, earlier_run):
    target = _copy_run(earlier_run, tmp_path / "run")
    assert run_problems(target) == []
    p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(target))
    assert p.returncode == 0, p.stderr
    assert run_problems(target) == []
    assert sorted(os.listdir(tmp_path)) == ["run"]  # (no staging or old folder left beside it)


@pytest.mark.parametrize("damage", ["note", "subfolder", "changed", "lookalike", "symlink", "manifest_only_lists"])
def test_a_folder_holding_anything_else_is_refused_and_left_as_it_was(tmp_path, earlier_run, damage):
    target = _copy_run(earlier_run, tmp_path / "run")
    if damage == "note":
        (target / "notes.txt").write_text("my notes")
    elif damage == "subfolder":
        (target / "data").mkdir()
        (target / "data" / "raw.bin").write_bytes(b"\x00\x01")
    elif damage == "changed":
        (target / "metrics.csv").write_text("metric,value\nedited,1\n")
    elif damage == "lookalike":  # a manifest that merely looks like micbench's: it lists files the folder does not hold
        for f in target.iterdir():
            f.unlink()
        (target / "manifest.json").write_text(json.dumps({"micbench_version": "0.1.0", "files": ["a.csv"], "sha256": {}}))
        (target / "thesis.tex").write_text("\\chapter{}")
    elif damage == "symlink":
        (target / "metrics.csv").unlink()
        (target / "metrics.csv").symlink_to(tmp_path / "elsewhere.csv")
    elif damage == "manifest_only_lists":  # every listed file present, but one more it does not list
        (target / "figure-annotated.png").write_bytes(b"png")
    before = _snapshot(target)
    if damage == "note":  # (the command line once, end to end; the other kinds through the folder it writes with)
        p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(target))
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("micbench: error:") and "new or empty --out" in lines[0]
    else:
        with pytest.raises(OutputError, match="new or empty --out"):
            with run_folder(target):
                raise AssertionError("the block must not run")
    assert _snapshot(target) == before
    assert sorted(os.listdir(tmp_path)) == ["run"]


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(extra=st.lists(st.tuples(st.sampled_from(["file", "dir", "link", "edit"]),
                                st.text(alphabet="abcdefghij_.-", min_size=1, max_size=12)), min_size=1, max_size=4))
def test_any_foreign_content_is_found_and_nothing_is_touched(tmp_path_factory, extra):
    folder = tmp_path_factory.mktemp("prop") / "run"
    _fake_run(folder, ("metrics.json", "timeseries.csv"))
    changed = False
    for what, name in extra:
        if name in (".", "..") or name.startswith(".") and name.endswith(".tmp"):
            continue
        path = folder / name
        if what == "edit":
            (folder / "timeseries.csv").write_bytes(b"edited " + name.encode())
        elif os.path.lexists(path):
            continue
        elif what == "file":
            path.write_bytes(b"x")
        elif what == "dir":
            path.mkdir()
        else:
            path.symlink_to("/nonexistent")
        changed = True
    if not changed:
        return
    before = _snapshot(folder)
    assert run_problems(folder)
    with pytest.raises(OutputError, match="new or empty --out"):
        with run_folder(folder):
            raise AssertionError("the block must not run")
    assert _snapshot(folder) == before


def test_content_appearing_during_the_run_is_put_back_and_the_run_kept_aside(tmp_path):
    target = tmp_path / "run"
    _fake_run(target)
    with pytest.raises(OutputError, match="appeared in it during the run") as info:
        with run_folder(target) as stage:
            (stage / "metrics.json").write_text("new")
            (stage / "manifest.json").write_text("{}")
            (target / "notes.txt").write_text("written meanwhile")  # another program writes into the folder
    assert (target / "notes.txt").read_text() == "written meanwhile"
    assert (target / "metrics.json").read_text() == "metrics.json"  # the earlier run, as it was
    kept = [p for p in tmp_path.iterdir() if ".unsaved-" in p.name]
    assert len(kept) == 1 and str(kept[0]) in str(info.value)
    assert (kept[0] / "metrics.json").read_text() == "new"
    assert not [p for p in tmp_path.iterdir() if ".staging-" in p.name or ".old-" in p.name]


def test_a_folder_removed_during_the_run_gets_the_run(tmp_path):
    target = tmp_path / "run"
    with run_folder(target) as stage:
        (stage / "manifest.json").write_text("{}")
        os.rmdir(target)  # (the empty folder the lock made, removed by someone meanwhile)
    assert (target / "manifest.json").exists()


# -- each command its own kind -----------------------------------------------------------------------------------
def test_commands_refuse_each_others_folders(tmp_path, earlier_run):
    run_dir = _copy_run(earlier_run, tmp_path / "a_run")
    before = _snapshot(run_dir)
    p = _micbench("compare", "mic", "ic", "--scenario", "scenarios/impact.yaml", "--set", "simulation.duration=0.05",
                  "--no-plot", "-q", "--out", str(run_dir))
    assert p.returncode == 2 and "comparisons" in p.stderr, p.stderr
    p = _micbench("sweep", "scenarios/impact.yaml", "--grid", "object.mass=1:2:2", "--set", "simulation.duration=0.05",
                  "--out", str(run_dir))
    assert p.returncode == 2 and "a sweep" in p.stderr, p.stderr
    assert _snapshot(run_dir) == before

    cmp_dir = tmp_path / "cmp"
    p = _micbench("compare", "mic", "ic", "--scenario", "scenarios/impact.yaml", "--set", "simulation.duration=0.05",
                  "--no-plot", "-q", "--out", str(cmp_dir))
    assert p.returncode == 0, p.stderr
    assert foreign_entries(cmp_dir, "comparison") == [] and foreign_entries(cmp_dir, "run")
    before = _snapshot(cmp_dir)
    p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(cmp_dir))
    assert p.returncode == 2 and "a run" in p.stderr, p.stderr
    assert _snapshot(cmp_dir) == before


def test_a_comparison_never_replaces_a_file_it_did_not_write(tmp_path):
    folder = tmp_path / "cmp"
    folder.mkdir()
    (folder / "mic_vs_ic.md").write_text("my own table")
    with pytest.raises(OutputError, match="not a micbench comparison's"):
        with file_group(folder, "mic_vs_ic", last="mic_vs_ic.json", kind="comparison"):
            raise AssertionError("the block must not run")
    assert (folder / "mic_vs_ic.md").read_text() == "my own table"
    # a file of an earlier comparison's that was edited since it was written: refused before anything runs
    doc = {"micbench_version": "0.1.0", "controllers": ["mic", "ic"],
           "files": {"mic_vs_ic.md": hashlib.sha256(b"written by micbench").hexdigest()}}
    (folder / "mic_vs_ic.json").write_text(json.dumps(doc))
    with pytest.raises(OutputError, match="changed since micbench wrote it"):
        with file_group(folder, "mic_vs_ic", last="mic_vs_ic.json", kind="comparison"):
            raise AssertionError("the block must not run")
    # ... and one edited while the comparison runs: the commit replaces nothing and keeps the new files aside
    (folder / "mic_vs_ic.md").write_text("written by micbench")
    with pytest.raises(OutputError, match="did not write"):
        with file_group(folder, "mic_vs_ic", last="mic_vs_ic.json", kind="comparison") as group:
            (group / "mic_vs_ic.md").write_text("new table")
            (group / "mic_vs_ic.json").write_text(json.dumps(doc))
            (folder / "mic_vs_ic.md").write_text("my own table")
    assert (folder / "mic_vs_ic.md").read_text() == "my own table"
    assert len([p for p in folder.iterdir() if ".unsaved-" in p.name]) == 1


# -- symlinks, long names, tmpfs ---------------------------------------------------------------------------------
def test_a_symlinked_out_is_followed_and_leaves_nothing_behind(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    for _ in range(2):  # (the second replaces the first through the link)
        p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(link))
        assert p.returncode == 0, p.stderr
        assert link.is_symlink() and os.readlink(link) == str(real)
        assert run_problems(real) == [] and (real / "manifest.json").exists()
        assert sorted(os.listdir(tmp_path)) == ["link", "real"]
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(dangling))
    assert p.returncode == 2 and "does not exist" in p.stderr
    assert dangling.is_symlink() and not (tmp_path / "nowhere").exists()


def test_long_legal_names_and_dev_shm(tmp_path):
    long_name = "r" * 250  # (a file name may have 255 bytes; the staging name is shortened, not the folder's)
    for out in (tmp_path / long_name, Path("/dev/shm") / f"micbench-test-{os.getpid()}"):
        try:
            for _ in range(2):
                p = _micbench("run", "scenarios/impact.yaml", *SHORT, "--out", str(out))
                assert p.returncode == 0, p.stderr
                assert run_problems(out) == []
            assert [p.name for p in out.parent.iterdir() if p.name.startswith(".r") or ".staging-" in p.name] == []
        finally:
            if out.parent == Path("/dev/shm"):
                subprocess.run(["rm", "-rf", str(out)], check=False)
