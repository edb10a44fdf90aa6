"""Output folders that always hold one whole run: staged, swapped in whole, under an advisory lock.

Every command that writes results goes through here:

* :func:`run_folder` (``micbench run``, the run folders of ``report``): the
  run is written into a fresh staging folder beside the target
  (``.<name>.staging-*``) and swapped in whole at the end (one
  ``renameat2(RENAME_EXCHANGE)`` where the kernel has it, else two renames),
  so the target is always the previous whole run or the new one, never a mix;
* :func:`file_group` (``compare``, ``report``'s tables, stability sweeps):
  a set of files in a shared folder, staged the same way and moved in
  together, SIGINT and SIGTERM held for the few renames;
* :func:`claim_folder` (``sweep``): a folder that grows point by point and
  is resumed, so it is locked, not swapped.

Each takes an advisory lock (``fcntl.flock`` on the folder it writes, so no
lock file is left anywhere) before any work starts, so a second writer gets
a one-line :class:`~micbench.errors.OutputError` (exit 2) instead of mixing
its files with the first's, and the folder is checked to be writable before
a simulation spends time on results it could not keep. Holding the lock, a
writer removes the staging folders and temporary files a killed writer
(SIGKILL) left, so nothing stale is ever taken for data.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path

from micbench.errors import OutputError, shown
from micbench.interrupts import held

__all__ = ["output_path", "output_file", "run_folder", "file_group", "claim_folder", "FolderLock", "signals_deferred", "is_run_folder",
           "remove_stale", "STAGING", "MANIFEST"]

#: the infix of a staging folder's name: ``.<target>.staging-<random>``
STAGING = ".staging-"
#: the file that makes a folder a micbench run (written last, it lists every file of the run with its SHA-256)
MANIFEST = "manifest.json"


def _user_path(value, option, kind):
    """``value`` as a :class:`Path` and resolved; the empty string and system paths (/proc, /sys, /dev) refused."""
    text = os.fspath(value) if value is not None else ""
    if not str(text).strip():
        raise OutputError(f"{option}: give a {kind}, got {shown(text)}")
    path = Path(text)
    resolved = path.resolve()
    if resolved.parts[:2] in (("/", "proc"), ("/", "sys"), ("/", "dev")):
        raise OutputError(f"{option}: {resolved} is a system path (/proc, /sys, /dev), not a {kind} for results")
    return path, resolved


def output_path(value, *, option="--out"):
    """A user's output path as a :class:`Path`, refusing what cannot name an output folder.

    Refuses the empty string (which would mean the current folder), the
    current folder and its ancestors (a run swapped in whole would replace
    them), and paths under ``/proc``, ``/sys`` and ``/dev``.

    Raises
    ------
    OutputError
    """
    path, resolved = _user_path(value, option, "folder")
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise OutputError(f"{option}: {shown(str(value))} is the current folder or holds it; give a folder of its own "
                          "(e.g. results/my_run)")
    return path


def output_file(value, *, option="--out"):
    """A user's output file as a :class:`Path`: not empty, not a folder, not a system path, its folder creatable.

    Raises
    ------
    OutputError
    """
    path, _ = _user_path(value, option, "file")
    if path.is_dir():
        raise OutputError(f"{option}: {path} is a folder; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option}: cannot write in {path.parent} ({exc.strerror or exc})") from None
    if not path.parent.is_dir():
        raise OutputError(f"{option}: {path.parent} is not a folder")
    return path


#: SIGINT and SIGTERM held (delivered just after) while a commit of renames runs, so that it is never cut in two
signals_deferred = held


class FolderLock:
    """An exclusive advisory lock (``flock``) on the folder ``path`` itself, taken without waiting.

    The folder is made if it is missing. No lock file is written: the lock
    is on the folder's own inode, so it leaves nothing behind. A folder that
    another writer swaps for a new one while this one waits (:func:`run_folder`)
    is locked again under its new inode.

    Raises
    ------
    OutputError
        When another process holds the lock (its pid named where the system
        tells), or the folder cannot be made.
    """

    def __init__(self, path, *, what):
        self.path = Path(path)
        self.what = what
        self.created = []  # the folders this lock made, deepest first (removed again by :meth:`remove_created` if empty)
        self._fd = None

    def remove_created(self):
        """Remove the folders this lock made, where they are still empty (after a run that wrote nothing)."""
        for folder in self.created:
            try:
                folder.rmdir()
            except OSError:
                break

    def __enter__(self):
        for _ in range(100):
            try:
                if not self.path.is_dir():
                    missing = [p for p in (self.path, *self.path.parents) if not p.exists()]
                    self.path.mkdir(parents=True)
                    self.created = missing
                fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
            except FileExistsError:
                continue  # (made by another writer between the check and the mkdir)
            except OSError as exc:
                raise OutputError(f"{self.what}: cannot write there ({exc.strerror or exc})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _lock_holder(fd)
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise OutputError(f"{self.what}: another micbench is writing there" + (f" (pid {holder})" if holder else "")
                                      + "; wait for it to finish or give another --out") from None
                raise OutputError(f"{self.what}: cannot lock it ({exc.strerror or exc})") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except OSError:
                same = False
            if same:
                self._fd = fd
                return self
            os.close(fd)  # the folder was swapped for a new one meanwhile: lock that one
        raise OutputError(f"{self.what}: the folder keeps being replaced by another writer; try again")

    def __exit__(self, *exc):
        if self._fd is not None:
            os.close(self._fd)  # (closing releases the flock)
            self._fd = None
        return False


def _lock_holder(fd):
    """The pid holding an flock on ``fd``'s inode, from Linux's /proc/locks, or ""."""
    try:
        st = os.fstat(fd)
        key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks", encoding="ascii", errors="replace") as fh:
            for line in fh:
                parts = line.split()
                if len(parts) > 5 and parts[1] == "FLOCK" and parts[5] == key:
                    return parts[4]
    except OSError:
        pass
    return ""


def remove_stale(folder, name):
    """Remove ``name``'s staging folders and temporary files that a killed writer left in ``folder``.

    Only called with ``name``'s lock held: no live writer owns them then.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return
    for entry in folder.iterdir():
        if entry.name.startswith(f".{name}{STAGING}") or entry.name.startswith(f".{name}.old-"):
            shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)


def _remove_temporaries(folder):
    """The ``.<file>.<random>.tmp`` files of interrupted atomic writes (:func:`micbench.report.atomic_write_bytes`)."""
    for entry in Path(folder).glob(".*.tmp"):
        with contextlib.suppress(OSError):
            entry.unlink()


def is_run_folder(folder):
    """Whether ``folder`` is empty or holds a micbench run (a ``manifest.json`` that micbench wrote)."""
    folder = Path(folder)
    entries = [e for e in folder.iterdir()]
    if not entries:
        return True
    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(manifest, dict) and "micbench_version" in manifest


def _check_target(target, what):
    if target.exists() and not target.is_dir():
        raise OutputError(f"{what}: exists and is not a folder; give a folder")


def _make_staging(folder, name, what):
    try:
        folder.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{name}{STAGING}", dir=folder))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)  # (mkdtemp makes it 0700; the swapped-in folder gets a plain mkdir's mode)
        return staging
    except OSError as exc:
        raise OutputError(f"{what}: cannot write in {folder} ({exc.strerror or exc})") from None


def _fsync_folder(folder):
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _exchange(a, b):
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    return renameat2(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0


@contextlib.contextmanager
def run_folder(target, *, what=None):
    """Write one run into ``target`` as a whole: yields an empty staging folder; on success it becomes ``target``.

    ``target`` may be new, empty, or hold a previous micbench run (which
    the new one replaces whole); anything else is refused. Nothing is
    written into ``target`` until the block has finished: an exception or
    an interrupt leaves the previous run as it was.

    Raises
    ------
    OutputError
        Before the block runs: ``target`` is not a folder, holds other
        files, cannot be written, or another micbench is writing it.
    """
    target = Path(target)
    what = what or str(target)
    _check_target(target, what)
    parent = target.parent
    lock = FolderLock(target, what=what)  # (the target itself, made empty if new)
    with lock:
        remove_stale(parent, target.name)
        if not is_run_folder(target):
            raise OutputError(f"{what}: holds files that are not a micbench run (no manifest.json of micbench's); "
                              "give a new or empty folder")
        staging = _make_staging(parent, target.name, what)
        try:
            yield staging
            with signals_deferred():
                _fsync_folder(staging)
                if _exchange(staging, target):
                    old = staging  # (now holds the previous run, or the empty folder)
                else:
                    old = parent / f".{target.name}.old-{staging.name.rsplit('-', 1)[-1]}"
                    os.rename(target, old)
                    os.rename(staging, target)
                _fsync_folder(parent)
            shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            lock.remove_created()  # (a new target this run made for its lock and never filled)
            raise


class _Group:
    """The staging folder of a :func:`file_group` and the files to remove at its commit."""

    def __init__(self, folder, staging):
        self.folder = folder  # where the files go
        self.staging = staging
        self.remove = []  # names in the target folder that the new group replaces and does not rewrite

    def __truediv__(self, name):
        return self.staging / name


@contextlib.contextmanager
def file_group(folder, name, *, what=None, last=None):
    """Write a group of files into a shared ``folder`` together: yields a :class:`_Group` to write them into.

    On success every file written into the group's staging folder is moved
    into ``folder`` with SIGINT and SIGTERM held, ``last`` (a file name, the
    group's manifest) after the others, and the names in ``group.remove``
    are deleted. The lock is on ``folder``: another writer into it gets an
    :class:`OutputError` before doing any work.
    """
    folder = Path(folder)
    what = what or str(folder)
    _check_target(folder, what)
    lock = FolderLock(folder, what=what)
    with lock:
        remove_stale(folder, name)
        _remove_temporaries(folder)
        staging = _make_staging(folder, name, what)
        group = _Group(folder, staging)
        try:
            try:
                yield group
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                lock.remove_created()  # (nothing was written: a folder made for it goes again)
                raise
            names = sorted(p.name for p in staging.iterdir())
            if last in names:
                names.remove(last)
                names.append(last)
            with signals_deferred():
                _fsync_folder(staging)
                for n in names:
                    os.replace(staging / n, folder / n)
                for n in group.remove:
                    if n not in names:
                        with contextlib.suppress(OSError):
                            (folder / n).unlink()
                _fsync_folder(folder)
        finally:
            shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def claim_folder(folder, *, what=None):
    """Hold ``folder`` for one writer (a sweep, which grows and resumes in place) and clear a killed writer's temporaries.

    Raises
    ------
    OutputError
        ``folder`` is not a folder, cannot be written, or is in use.
    """
    folder = Path(folder)
    what = what or str(folder)
    _check_target(folder, what)
    lock = FolderLock(folder, what=what)
    with lock:
        try:
            probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".probe.", suffix=".tmp")
            probe.close()
        except OSError as exc:
            lock.remove_created()
            raise OutputError(f"{what}: cannot write in it ({exc.strerror or exc})") from None
        for sub in (folder, *[p for p in folder.iterdir() if p.is_dir()]):
            _remove_temporaries(sub)
        try:
            yield folder
        except BaseException:
            lock.remove_created()  # (only if nothing was written into it)
            raise
