"""Loading a scenario: a file (or a mapping), its overrides, the schema of its space, one-line errors with line numbers."""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

from micbench.errors import ScenarioError, shown
from micbench.scenario.fields import build_spec, building_space
from micbench.scenario.overrides import apply_overrides, parse_override
from micbench.scenario.reading import line_of, read_text_file, read_yaml
from micbench.scenario.schema import Scenario
from micbench.scenario.shipped import resolve_scenario
from micbench.scenario.space import SPACES

__all__ = ["load_scenario", "scenario_from_dict", "ScenarioFile"]


def scenario_from_dict(data: dict, *, source: str = "<dict>", root=".") -> Scenario:
    """Build a :class:`~micbench.scenario.schema.Scenario` from a raw mapping, strictly, in the space its ``space`` names.

    ``root`` is the folder that relative paths (URDF files) are resolved against.

    Raises
    ------
    ScenarioError
        With ``source`` and the dotted field path, on any invalid entry.
    """
    if isinstance(data, (str, bytes, os.PathLike)):
        raise ScenarioError(f"takes a mapping of scenario fields, got a path ({shown(data)}); for a YAML file use "
                            "load_scenario(path)", source="scenario_from_dict", field="data")
    space = data.get("space", "planar") if isinstance(data, dict) else "planar"
    if not isinstance(space, str) or space not in SPACES:  # (a list or a mapping is no space, and no dict key)
        raise ScenarioError(f"must be planar or spatial, got {shown(space)}", source=source, field="space")
    with building_space(SPACES[space]):
        scn = build_spec(Scenario, data, source=source)
    return dataclasses.replace(scn, root=str(root))


def load_scenario(path, overrides=()) -> Scenario:
    """Load a scenario YAML file strictly, applying ``key=value`` overrides.

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file, or where no such file exists the name of a scenario
        micbench ships (``"impact"``, ``"spatial_impact"``:
        :func:`~micbench.scenario.shipped.resolve_scenario`), from any
        folder. A mapping of fields is built by :func:`scenario_from_dict`.
    overrides : sequence of str
        ``"key.path=value"`` items, applied in order after the file (None: none).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line naming the file, the field and what is allowed; also for a
        ``path`` that is neither a file nor a shipped scenario (with the
        closest names), one that is not a path (None, a mapping, a number) or
        ``overrides`` that are not a list of strings, saying what it takes.
    """
    return ScenarioFile(path).load(overrides)


def _file_path(path):
    """``path`` as a :class:`Path`, or a one-line error saying what :func:`load_scenario` takes."""
    if isinstance(path, os.PathLike):
        path = os.fspath(path)
    if isinstance(path, str):
        return Path(path)
    hint = ("; for a mapping of fields use micbench.scenario.scenario_from_dict(data)" if isinstance(path, dict)
            else "; decode bytes to str" if isinstance(path, bytes) else "")
    raise ScenarioError(f"takes a path to a scenario YAML file (str or os.PathLike), got {_kind(path)}{hint}",
                        source="load_scenario", field="path")


def _kind(value):
    return "None" if value is None else f"{type(value).__name__} {shown(value, 40)}"


def _override_list(overrides):
    """``overrides`` as a list of strings, or a one-line error saying what they must be."""
    if overrides is None:
        return []
    if isinstance(overrides, (str, bytes)):
        raise ScenarioError(f"must be a list of 'key.path=value' strings, got one {_kind(overrides)}; wrap it in a list",
                            source="load_scenario", field="overrides")
    if isinstance(overrides, dict):
        raise ScenarioError(f"must be a list of 'key.path=value' strings, got a dict {shown(overrides, 40)}; write each entry "
                            "as 'key.path=value'", source="load_scenario", field="overrides")
    try:
        items = list(overrides)
    except TypeError:
        raise ScenarioError(f"must be a list of 'key.path=value' strings, got {_kind(overrides)}",
                            source="load_scenario", field="overrides") from None
    for i, item in enumerate(items):
        if not isinstance(item, str):
            raise ScenarioError(f"must be a 'key.path=value' string, got {_kind(item)}",
                                source="load_scenario", field=f"overrides entry {i}")
    return items


class ScenarioFile:
    """A scenario file read and parsed once, from which :meth:`load` builds the scenario under any overrides.

    A sweep checks every point's scenario before its first run; this reads
    the file once for all of them. ``path`` is a file, or a shipped
    scenario's name where no such file exists (:func:`load_scenario`);
    :attr:`path` is the file read.

    Raises
    ------
    ScenarioError
        The file cannot be read, is not UTF-8 YAML, or is not a mapping.
    """

    def __init__(self, path):
        self.path = resolve_scenario(_file_path(path))
        self.source = str(self.path)
        self.text = read_text_file(self.path)
        data = read_yaml(self.text, source=self.source)
        if not isinstance(data, dict):
            raise ScenarioError("must be a YAML mapping of scenario fields", source=self.source)
        # the file's stem names the results folder unless the file names it: made a safe path component
        data.setdefault("name", re.sub(r"[^A-Za-z0-9._-]+", "_", self.path.stem).lstrip(".-") or "scenario")
        self.data = data

    def load(self, overrides=()) -> Scenario:
        """The scenario with ``key=value`` overrides applied in order (see :func:`load_scenario`)."""
        overrides = _override_list(overrides)
        data = apply_overrides(self.data, overrides)
        overridden = [parse_override(o)[0] for o in overrides]
        source = f"{self.source} (with --set)" if overrides else self.source
        try:
            return scenario_from_dict(data, source=source, root=self.path.parent)
        except ScenarioError as exc:
            line = line_of(self.text, exc.field) if exc.field else None
            touched = exc.field and any(".".join(map(str, p)).startswith(exc.field) or exc.field.startswith(".".join(map(str, p)))
                                        for p in overridden)
            if line is None or touched:  # an override's value has no line in the file
                raise
            raise ScenarioError(exc.reason, source=f"{source}: line {line}", field=exc.field) from None
