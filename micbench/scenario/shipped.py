"""The scenario library that ships with micbench: its names, its files, a scenario argument resolved, copies to edit.

The scenarios are package data (``micbench/scenario/library/``: the planar
ones at the top, the 3-D ones in ``spatial/``), and so are the URDF files
they name (``micbench/scenario/robots/``), so ``micbench run impact`` and
``micbench.load_scenario("impact")`` find them from any folder after
``pip install``. In the repository, ``scenarios/`` and ``robots/`` are
symbolic links to these two folders, so every path that says
``scenarios/impact.yaml`` still names the same file.

This module is the one place that knows where the library is and what a
scenario's name is: its file's stem, unique across the library
(:func:`library_scenarios`). :func:`resolve_scenario` turns what a user
wrote (a path, or a name) into the file to read; :func:`copy_plan` says what
``micbench scenarios copy`` writes (the command writes it).
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from micbench.errors import ScenarioError, did_you_mean, shown
from micbench.scenario.reading import read_text_file, read_yaml

__all__ = ["library_folder", "library_scenarios", "library_entries", "default_scenarios", "resolve_scenario", "library_name",
           "copy_plan", "LibraryEntry", "CopiedFile", "SPATIAL_FOLDER"]

#: the subfolder of the library (and of a copy of it) that holds the 3-D scenarios
SPATIAL_FOLDER = "spatial"


def library_folder() -> Path:
    """The folder of the shipped scenarios (planar ones at the top, 3-D ones in ``spatial/``), wherever micbench is installed.

    Raises
    ------
    ScenarioError
        micbench is installed in a form whose data are not files (a zipped
        package): the URDF files a scenario names must be files to be read.
    """
    folder = resources.files("micbench.scenario") / "library"
    if not isinstance(folder, Path):  # (a zip import: importlib gives a Traversable that is no path)
        raise ScenarioError(f"micbench's scenario library is inside {shown(str(folder))}, not a folder of files; install micbench "
                            "unzipped (pip install does)", source="micbench.scenario.library")
    return folder


def library_scenarios() -> dict:
    """``{name: path}`` of every shipped scenario: the planar ones sorted by name, then the 3-D ones (``spatial/``) sorted.

    A scenario's name is its file's stem; no two files of the library share
    one (a test holds it), so a name alone picks the file.
    """
    folder = library_folder()
    files = sorted(folder.glob("*.yaml")) + sorted((folder / SPATIAL_FOLDER).glob("*.yaml"))
    return {p.stem: p for p in files}


def default_scenarios(spatial=False, directory="scenarios"):
    """The scenario set a command runs when it is given none: the working folder's ``scenarios/`` where there is one,
    else the shipped library; its planar scenarios (the folder's ``*.yaml``), or with ``spatial`` its 3-D ones (its
    ``spatial/*.yaml``), sorted by name.

    In the repository ``scenarios/`` is the library (a symbolic link), and the
    paths stay the relative ones the committed tables name
    (``scenarios/impact.yaml``). In a folder of one's own, a ``scenarios/``
    folder (e.g. made by ``micbench scenarios copy --all --to scenarios``) is
    the set to edit and run, the whole of it: its 3-D set is its own
    ``spatial/`` (none where it has none), never the library's beside one's
    own planar files.

    Returns
    -------
    list of Path
        Relative to the working folder (``scenarios/...``), or the library's
        absolute paths.

    Raises
    ------
    ScenarioError
        The working folder's ``scenarios/`` holds no planar ``*.yaml`` file
        (asked for the planar set).
    """
    local = Path(directory)
    if local.is_dir():
        files = sorted((local / SPATIAL_FOLDER if spatial else local).glob("*.yaml"))
        if not files and not spatial:
            raise ScenarioError("no *.yaml scenario files here; pass --scenario FILE (or remove the folder to use the "
                                "scenarios micbench ships)", source=str(local))
        return files
    folder = library_folder() / SPATIAL_FOLDER if spatial else library_folder()
    return sorted(folder.glob("*.yaml"))


@dataclass(frozen=True)
class LibraryEntry:
    """One shipped scenario: its name, its space, its description (one line) and its file."""

    name: str
    space: str
    description: str
    path: Path


def library_entries() -> list:
    """A :class:`LibraryEntry` for every shipped scenario, in :func:`library_scenarios`' order.

    Each file is read as the loader reads it (UTF-8, safe YAML); only its
    ``space`` and ``description`` are taken.
    """
    entries = []
    for name, path in library_scenarios().items():
        data = read_yaml(read_text_file(path), source=str(path))
        data = data if isinstance(data, dict) else {}
        description = " ".join(str(data.get("description", "")).split())
        entries.append(LibraryEntry(name, str(data.get("space", "planar")), description, path))
    return entries


def library_name(text, names=None):
    """The library name that ``text`` spells (``impact``, ``impact.yaml``, ``spatial/spatial_impact``,
    ``spatial/spatial_impact.yaml``), or None.

    ``spatial/`` may prefix only a 3-D scenario, and nothing else may prefix
    a name: ``other/impact.yaml`` is a path, not a name.
    """
    names = library_scenarios() if names is None else names
    text = str(text)
    stem = text[:-5] if text.endswith(".yaml") else text
    prefix, _, bare = stem.rpartition("/")
    if bare not in names:
        return None
    if prefix == "" or prefix == SPATIAL_FOLDER and names[bare].parent.name == SPATIAL_FOLDER:
        return bare
    return None


def resolve_scenario(arg) -> Path:
    """The scenario file ``arg`` names: a path to a file (as today), else a shipped scenario's name.

    A path that exists and is not a folder wins, so a file of one's own
    called ``impact.yaml`` is read rather than the library's; otherwise a name
    of :func:`library_scenarios` (in any form :func:`library_name` takes) is
    the library's file. A path that exists but is a folder, and is no name, is
    returned as it is (the reader then says it is a folder).

    Parameters
    ----------
    arg : str or os.PathLike

    Returns
    -------
    Path

    Raises
    ------
    ScenarioError
        ``arg`` is neither an existing file nor a shipped scenario: one line,
        with the closest names and how to list them.
    """
    path = Path(os.fspath(arg))
    try:
        info = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        info = None
    except (OSError, ValueError):  # (a name too long, a loop of links, a NUL: the reader says which, as for any path)
        return path
    if info is not None and not stat.S_ISDIR(os.stat(path).st_mode if stat.S_ISLNK(info.st_mode) and os.path.exists(path)
                                              else info.st_mode):
        return path
    names = library_scenarios()
    name = library_name(os.fspath(arg), names)
    if name is not None:
        return names[name]
    if info is not None:
        return path
    stem = path.name[:-5] if path.name.endswith(".yaml") else path.name
    hint = did_you_mean(stem, names)
    raise ScenarioError(f"file not found, and not the name of a scenario micbench ships{hint}; `micbench scenarios` lists "
                        "them", source=str(path))


@dataclass(frozen=True)
class CopiedFile:
    """A file :func:`copy_plan` would write: its path relative to the destination folder, its bytes, and where it comes from."""

    relative: Path
    data: bytes
    source: Path


def copy_plan(names) -> list:
    """The files that copy the shipped scenarios ``names`` into a folder to edit, as :class:`CopiedFile` s.

    The layout is the library's: a planar scenario at the top, a 3-D one in
    ``spatial/``. A scenario that names a URDF file by a relative path gets
    that file beside it, and its ``urdf:`` lines are rewritten to the file's
    name, textually (every comment and the rest of the file kept as they
    are), so the copy loads where it is, and loads to the same scenario.
    Each file is listed once, even where several scenarios name it.

    Raises
    ------
    ScenarioError
        A name that is not a shipped scenario (with the closest ones).
    """
    library = library_scenarios()
    plan = {}
    for given in names:
        name = library_name(given, library)
        if name is None:
            given_stem = str(given)[:-5] if str(given).endswith(".yaml") else str(given)
            hint = did_you_mean(given_stem.rpartition("/")[2], library)
            raise ScenarioError(f"is not a scenario micbench ships{hint}; `micbench scenarios` lists them",
                                source=shown(str(given), 80))
        path = library[name]
        where = Path(SPATIAL_FOLDER) if path.parent.name == SPATIAL_FOLDER else Path()
        text = read_text_file(path)
        data = read_yaml(text, source=str(path))
        arms = data.get("arms") if isinstance(data, dict) else None
        renamed = {}
        for arm in arms if isinstance(arms, list) else []:
            urdf = arm.get("urdf") if isinstance(arm, dict) else None
            if isinstance(urdf, str) and not os.path.isabs(urdf) and urdf not in renamed:
                renamed[urdf] = Path(urdf).name
                model = path.parent / urdf
                plan.setdefault(where / renamed[urdf], CopiedFile(where / renamed[urdf], model.read_bytes(), model))
        for old, new in renamed.items():
            text = _rewrite_urdf(text, old, new, source=str(path))
        plan.setdefault(where / path.name, CopiedFile(where / path.name, text.encode(), path))
    return list(plan.values())


def _rewrite_urdf(text, old, new, *, source):
    """``text`` with every ``urdf: <old>`` value written ``<new>`` (quotes, indentation and comments kept); checked by
    reading the result back."""
    pattern = re.compile(r"^(\s*(?:-\s+)?urdf:\s*)([\"']?)" + re.escape(old) + r"\2(?=\s|$)", re.MULTILINE)
    rewritten = pattern.sub(lambda m: f"{m.group(1)}{m.group(2)}{new}{m.group(2)}", text)
    data = read_yaml(rewritten, source=source)
    left = [a.get("urdf") for a in data.get("arms", []) if isinstance(a, dict) and a.get("urdf") == old]
    if left:  # (a flow-style arm the line pattern does not reach; no shipped scenario has one: tests/test_shipped.py)
        raise ScenarioError(f"cannot rewrite its urdf: {old} for the copy", source=source)
    return rewritten
