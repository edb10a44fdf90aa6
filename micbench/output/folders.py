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

None of them deletes or overwrites what micbench did not write. A run
folder is replaced only when it holds exactly one earlier run: every entry
listed in its ``manifest.json`` with the SHA-256 it has (:func:`run_problems`),
checked when the folder is claimed and again on the folder swapped out at
the commit, which is swapped back if anything appeared meanwhile. Each
command accepts only a folder of its own kind, or a new or empty one
(``kind`` "run", "comparison" or "sweep": :func:`foreign_entries`). A
symbolic link given as the folder is followed, never replaced.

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
import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from micbench.errors import OutputError, shown
from micbench.interrupts import held

__all__ = ["output_path", "output_file", "run_folder", "file_group", "claim_folder", "FolderLock", "signals_deferred", "is_run_folder",
           "run_problems", "foreign_entries", "file_sha256", "remove_stale", "staging_prefix", "STAGING", "MANIFEST", "KINDS"]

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
    resolved = path.resolve()  # (symbolic links in a loop: the command line names the fault, ELOOP)
    if resolved.parts[:2] in (("/", "proc"), ("/", "sys"), ("/", "dev")) and resolved.parts[:3] != ("/", "dev", "shm"):
        raise OutputError(f"{option}: {resolved} is a system path (/proc, /sys, /dev; /dev/shm is allowed), not a {kind} for results")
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


def staging_prefix(name):
    """``.<name>``, the start of the staging and leftover names of a target called ``name``.

    A name so long that ``.<name>.staging-<random>`` would pass the file
    system's 255 bytes is cut and given a digest of the whole, so a long but
    legal folder name is written like any other.
    """
    if len(os.fsencode(name)) <= 200:
        return f".{name}"
    digest = hashlib.sha256(os.fsencode(name)).hexdigest()[:16]
    return f".{os.fsdecode(os.fsencode(name)[:150]).rstrip(chr(0xFFFD))}~{digest}"


def remove_stale(folder, name):
    """Remove ``name``'s staging folders and temporary files that a killed writer left in ``folder``.

    Only called with ``name``'s lock held: no live writer owns them then. A
    leftover that is a symbolic link is unlinked, never followed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return
    prefix = staging_prefix(name)
    for entry in folder.iterdir():
        if entry.name.startswith(f"{prefix}{STAGING}") or entry.name.startswith(f"{prefix}.old-"):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    entry.unlink()


def _remove_temporaries(folder):
    """The ``.<file>.<random>.tmp`` files of interrupted atomic writes (:func:`micbench.report.atomic_write_bytes`)."""
    for entry in Path(folder).glob(".*.tmp"):
        with contextlib.suppress(OSError):
            entry.unlink()


def file_sha256(path):
    """The SHA-256 of a file's bytes (hex), read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read_json(path):
    try:
        with open(path, "rb") as fh:
            return json.loads(fh.read(64 << 20).decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None


def _entry_kind(entry):
    if entry.is_symlink():
        return "a symbolic link"
    return "a subfolder" if entry.is_dir() else "a file" if entry.is_file() else "a special file"


def run_problems(folder):
    """Why ``folder`` is not exactly one whole micbench run (a list of short reasons; empty: it is one, or it is empty).

    A whole run is a ``manifest.json`` that micbench wrote (its version, its
    file list, each other file's SHA-256) and nothing else: every entry is a
    regular file the manifest lists, with the SHA-256 it records.
    """
    folder = Path(folder)
    entries = {e.name: e for e in folder.iterdir()}
    if not entries:
        return []
    manifest = _read_json(folder / MANIFEST) if MANIFEST in entries and entries[MANIFEST].is_file() else None
    listed = manifest.get("files") if isinstance(manifest, dict) and "micbench_version" in manifest else None
    digests = manifest.get("sha256") if isinstance(manifest, dict) else None
    if not isinstance(listed, list) or not isinstance(digests, dict) or not all(isinstance(n, str) for n in listed):
        names = sorted(entries)
        return [f"no {MANIFEST} of micbench's lists {_names(names)}"]
    problems = []
    for name in sorted(entries):
        entry = entries[name]
        if name not in listed:
            problems.append(f"{name} ({_entry_kind(entry)}) is not one of the run's files")
        elif entry.is_symlink() or not entry.is_file():
            problems.append(f"{name} is {_entry_kind(entry)}, not the file the run wrote")
        elif name != MANIFEST:
            try:
                same = digests.get(name) == file_sha256(entry)
            except OSError:
                same = False
            if not same:
                problems.append(f"{name} was changed since micbench wrote it")
    return problems


def is_run_folder(folder):
    """Whether ``folder`` is empty or holds exactly one whole micbench run (:func:`run_problems`)."""
    return not run_problems(folder)


def _names(names, limit=4):
    shown_names = ", ".join(names[:limit]) + (f" and {len(names) - limit} more" if len(names) > limit else "")
    return shown_names or "nothing"


#: what each writer's folder may hold: a run (``micbench run``), comparisons (``compare``), a sweep (``sweep``)
KINDS = ("run", "comparison", "sweep")
_SWEEP_FILES = {"sweep.csv", "sweep.parquet"}
_POINT = re.compile(r"^\d{6}\.json$")


def _comparison_docs(folder):
    """``{name: files}`` of the comparison JSON documents in ``folder`` (each lists its group's files with their SHA-256)."""
    docs = {}
    for entry in Path(folder).glob("*.json"):
        doc = _read_json(entry) if entry.is_file() and not entry.is_symlink() else None
        if isinstance(doc, dict) and isinstance(doc.get("files"), dict) and "controllers" in doc and "micbench_version" in doc:
            docs[entry.name] = doc["files"]
    return docs


def foreign_entries(folder, kind):
    """What in ``folder`` is not of a ``kind`` folder micbench wrote (short reasons; empty: new, empty or its own kind).

    ``"run"``: :func:`run_problems`. ``"comparison"``: every entry is a
    comparison's JSON, a file one of them lists, or ``runs/`` (the runs a
    comparison saved as it went). ``"sweep"``: ``points/`` (finished points
    only), ``sweep.csv`` and ``sweep.parquet``. Hidden temporaries of a
    killed writer do not count (the writer removes them under its lock).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    if kind == "run":
        return run_problems(folder)
    entries = [e for e in folder.iterdir() if not (e.name.startswith(".") and (STAGING in e.name or e.name.endswith(".tmp")
                                                                             or ".old-" in e.name))]
    if kind == "comparison":
        docs = _comparison_docs(folder)
        digests = {}
        for files in docs.values():
            for n, d in files.items():
                digests.setdefault(n, set()).add(d)
        bad, changed = [], []
        for e in entries:
            if e.name == "runs" and e.is_dir() and not e.is_symlink():
                bad += [f"runs/{p.relative_to(e)}" for p in e.rglob("*")
                        if not (p.is_dir() and p.parent == e or p.is_file() and p.suffix in (".json", ".tmp") and p.parent.parent == e)]
            elif e.name in docs:
                continue
            elif e.name not in digests or e.is_symlink() or not e.is_file():
                bad.append(f"{e.name} ({_entry_kind(e)})")
            elif file_sha256(e) not in digests[e.name]:
                changed.append(e.name)
        return ([f"{_names(bad)} {'is' if len(bad) == 1 else 'are'} not a micbench comparison's"] if bad else []) + (
            [f"{_names(changed)} {'was' if len(changed) == 1 else 'were'} changed since micbench wrote {'it' if len(changed) == 1 else 'them'}"]
            if changed else [])
    if kind == "sweep":
        bad = []
        for e in entries:
            if e.name == "points" and e.is_dir() and not e.is_symlink():
                bad += [f"points/{p.name}" for p in e.iterdir() if not (p.is_file() and (_POINT.match(p.name) or p.name.endswith(".tmp")))]
            elif e.name not in _SWEEP_FILES or e.is_symlink() or not e.is_file():
                bad.append(f"{e.name} ({_entry_kind(e)})")
        return [f"{_names(bad)} {'is' if len(bad) == 1 else 'are'} not a micbench sweep's"] if bad else []
    raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")


_WHO = {"run": "a run", "comparison": "comparisons", "sweep": "a sweep"}


def _refuse(what, kind, problems):
    raise OutputError(f"{what}: holds what this command did not write ({'; '.join(problems)}); it replaces only a folder "
                      f"holding {_WHO[kind]} of micbench's, exactly as written, and leaves this one as it is: give a new or "
                      "empty --out, or move those files away")


def _check_target(target, what):
    if target.is_symlink() and not target.exists():
        raise OutputError(f"{what}: is a symbolic link to {os.readlink(target)}, which does not exist; give a folder")
    if target.exists() and not target.is_dir():
        raise OutputError(f"{what}: exists and is not a folder; give a folder")


def _absolute(target):
    """``target`` made absolute now (a working folder removed later cannot move it), a symbolic link followed."""
    target = Path(os.path.abspath(target))
    return Path(os.path.realpath(target)) if target.is_symlink() else target


def _make_staging(folder, name, what):
    try:
        folder.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f"{staging_prefix(name)}{STAGING}", dir=folder))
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


def _keep_aside(staging, folder, name):
    """Move a finished run's staging folder to a visible ``<name>.unsaved-<random>`` in ``folder``; its path."""
    kept = Path(tempfile.mkdtemp(prefix=f"{name[:150]}.unsaved-", dir=folder))
    os.rmdir(kept)
    os.rename(staging, kept)
    return kept


@contextlib.contextmanager
def run_folder(target, *, what=None):
    """Write one run into ``target`` as a whole: yields an empty staging folder; on success it becomes ``target``.

    ``target`` may be new, empty, or hold exactly one earlier micbench run
    (:func:`run_problems`: its manifest's files, unchanged, and nothing
    else), which the new one replaces whole; anything else is refused and
    left as it is. Nothing is written into ``target`` until the block has
    finished: an exception or an interrupt leaves the previous run as it
    was. At the commit the folder swapped out is checked again; if anything
    appeared in it meanwhile, it is swapped back as it was, and the new run
    is kept beside it (``<name>.unsaved-*``, named in the error). A symbolic
    link ``target`` is followed: the folder it points to is the one written.

    Raises
    ------
    OutputError
        Before the block runs: ``target`` is not a folder, holds other
        files, cannot be written, or another micbench is writing it; at the
        commit: files appeared in it during the run.
    """
    what = what or str(target)
    _check_target(Path(target), what)
    target = _absolute(target)
    if os.path.ismount(target):
        raise OutputError(f"{what}: is a mount point, which a run folder cannot be (a run is swapped in whole, by renaming "
                          "the folder); give a folder inside it, e.g. --out " + str(target / "run"))
    parent = target.parent
    lock = FolderLock(target, what=what)  # (the target itself, made empty if new)
    with lock:
        remove_stale(parent, target.name)
        problems = run_problems(target)
        if problems:
            _refuse(what, "run", problems)
        staging = _make_staging(parent, target.name, what)
        try:
            yield staging
            with signals_deferred():
                _fsync_folder(staging)
                old = _commit_run(staging, target, parent, what)
                _fsync_folder(parent)
            shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            lock.remove_created()  # (a new target this run made for its lock and never filled)
            raise


def _commit_run(staging, target, parent, what):
    """Swap the finished run in; the path now holding the previous content (to remove), or raise having changed nothing."""
    if not os.path.lexists(target):  # (removed during the run: the run is simply put there)
        try:
            os.rename(staging, target)
        except OSError as exc:
            kept = _keep_aside(staging, parent, target.name)
            raise OutputError(f"{what}: could not be written ({exc.strerror or exc}); this run is kept in {kept}") from None
        return staging
    exchanged = _exchange(staging, target)
    if exchanged:
        old = staging  # (now holds the previous run, or the empty folder)
    else:
        problems = run_problems(target)
        if problems:
            _foreign_at_commit(staging, parent, target, what, problems)
        old = parent / f"{staging_prefix(target.name)}.old-{staging.name.rsplit('-', 1)[-1]}"
        os.rename(target, old)
        os.rename(staging, target)
    problems = run_problems(old)
    if problems:  # something appeared during the run: put the folder back as it was
        if exchanged:
            _exchange(staging, target)
        else:
            os.rename(target, staging)
            os.rename(old, target)
        _foreign_at_commit(staging, parent, target, what, problems)
    return old


def _foreign_at_commit(staging, parent, target, what, problems):
    kept = _keep_aside(staging, parent, target.name)
    raise OutputError(f"{what}: files appeared in it during the run ({'; '.join(problems)}); it was left as it is, and this "
                      f"run is kept in {kept}")


class _Group:
    """The staging folder of a :func:`file_group` and the files to remove at its commit."""

    def __init__(self, folder, staging):
        self.folder = folder  # where the files go
        self.staging = staging
        self.remove = []  # names in the target folder that the new group replaces and does not rewrite

    def __truediv__(self, name):
        return self.staging / name


@contextlib.contextmanager
def file_group(folder, name, *, what=None, last=None, kind=None):
    """Write a group of files into a shared ``folder`` together: yields a :class:`_Group` to write them into.

    On success every file written into the group's staging folder is moved
    into ``folder`` with SIGINT and SIGTERM held, ``last`` (a file name, the
    group's manifest) after the others, and the names in ``group.remove``
    are deleted. The lock is on ``folder``: another writer into it gets an
    :class:`OutputError` before doing any work.

    ``kind="comparison"``: ``folder`` must be new, empty or hold only
    comparisons (:func:`foreign_entries`), and a file is replaced or removed
    only where the group's previous ``last`` document lists it with the
    SHA-256 it still has; a file in the way that micbench did not write (or
    that was changed since) stops the commit with an :class:`OutputError`,
    the new files kept in ``<name>.unsaved-*`` in ``folder``.
    """
    what = what or str(folder)
    _check_target(Path(folder), what)
    folder = Path(os.path.abspath(folder))
    lock = FolderLock(folder, what=what)
    with lock:
        remove_stale(folder, name)
        _remove_temporaries(folder)
        if kind is not None:
            problems = foreign_entries(folder, kind)
            if problems:
                lock.remove_created()
                _refuse(what, kind, problems)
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
                remove = list(group.remove)
                if kind is not None:
                    owned = _owned(folder, last)
                    in_the_way = [n for n in names if os.path.lexists(folder / n) and not owned(n)]
                    if in_the_way:
                        kept = _keep_aside(staging, folder, name)
                        raise OutputError(f"{what}: {_names(in_the_way)} would be replaced, but micbench did not write "
                                          f"{'it' if len(in_the_way) == 1 else 'them'} (or they changed since); nothing was "
                                          f"replaced, and this comparison's files are kept in {kept}")
                    remove = [n for n in remove if owned(n)]
                _fsync_folder(staging)
                for n in names:
                    os.replace(staging / n, folder / n)
                for n in remove:
                    if n not in names:
                        with contextlib.suppress(OSError):
                            (folder / n).unlink()
                _fsync_folder(folder)
        finally:
            shutil.rmtree(staging, ignore_errors=True)


def _owned(folder, last):
    """``name -> bool``: whether ``folder/name`` is a file the group's previous document ``last`` lists, unchanged
    (``last`` itself: when it is such a document)."""
    previous = _comparison_docs(folder).get(last) if last else None

    def owned(name):
        path = folder / name
        if path.is_symlink() or not path.is_file():
            return False
        if name == last:
            return previous is not None
        digest = (previous or {}).get(name)
        try:
            return isinstance(digest, str) and digest == file_sha256(path)
        except OSError:
            return False

    return owned


@contextlib.contextmanager
def claim_folder(folder, *, what=None, kind=None):
    """Hold ``folder`` for one writer (a sweep, which grows and resumes in place) and clear a killed writer's temporaries.

    ``kind="sweep"``: ``folder`` must be new, empty or a sweep's (:func:`foreign_entries`).

    Raises
    ------
    OutputError
        ``folder`` is not a folder, cannot be written, is in use, or holds what is not of its kind.
    """
    what = what or str(folder)
    _check_target(Path(folder), what)
    folder = Path(os.path.abspath(folder))
    lock = FolderLock(folder, what=what)
    with lock:
        try:
            probe = tempfile.NamedTemporaryFile(dir=folder, prefix=".probe.", suffix=".tmp")
            probe.close()
        except OSError as exc:
            lock.remove_created()
            raise OutputError(f"{what}: cannot write in it ({exc.strerror or exc})") from None
        for sub in (folder, *[p for p in folder.iterdir() if p.is_dir() and not p.is_symlink()]):
            _remove_temporaries(sub)
        if kind is not None:
            problems = foreign_entries(folder, kind)
            if problems:
                lock.remove_created()
                _refuse(what, kind, problems)
        try:
            yield folder
        except BaseException:
            lock.remove_created()  # (only if nothing was written into it)
            raise
