"""Loading a scenario: a file (or a mapping), its overrides, the schema of its space, one-line errors with line numbers."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from micbench.errors import ScenarioError, shown
from micbench.scenario.fields import build_spec, building_space
from micbench.scenario.overrides import apply_overrides, parse_override
from micbench.scenario.reading import line_of, read_text_file, read_yaml
from micbench.scenario.schema import Scenario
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
    space = data.get("space", "planar") if isinstance(data, dict) else "planar"
    if space not in SPACES:
        raise ScenarioError(f"must be planar or spatial, got {shown(space)}", source=source, field="space")
    with building_space(SPACES[space]):
        scn = build_spec(Scenario, data, source=source)
    return dataclasses.replace(scn, root=str(root))


def load_scenario(path, overrides=()) -> Scenario:
    """Load a scenario YAML file strictly, applying ``key=value`` overrides.

    Parameters
    ----------
    path : str or Path
        The YAML file.
    overrides : sequence of str
        ``"key.path=value"`` items, applied in order after the file.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        One line naming the file, the field and what is allowed.
    """
    return ScenarioFile(path).load(overrides)


class ScenarioFile:
    """A scenario file read and parsed once, from which :meth:`load` builds the scenario under any overrides.

    A sweep checks every point's scenario before its first run; this reads
    the file once for all of them.

    Raises
    ------
    ScenarioError
        The file cannot be read, is not UTF-8 YAML, or is not a mapping.
    """

    def __init__(self, path):
        self.path = Path(path)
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
