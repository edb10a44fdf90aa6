"""Scenarios: the typed, strictly validated description of one experiment, loaded from YAML.

The lowest layer above the shared errors: it knows nothing of physics or
control. :func:`load_scenario` reads a file (UTF-8, safe YAML, no duplicate
keys, bounded size and nesting: :mod:`~micbench.scenario.reading`), applies
``--set`` overrides (:mod:`~micbench.scenario.overrides`) and builds the
frozen dataclasses of :mod:`~micbench.scenario.schema` in the scenario's
space (:mod:`~micbench.scenario.space`: the plane is a special case of 3-D),
from the parsers of :mod:`~micbench.scenario.fields`, or raises a one-line
:class:`~micbench.errors.ScenarioError` naming the file, the line, the field
and what is allowed.
"""

from micbench.scenario.loading import ScenarioFile, load_scenario, scenario_from_dict
from micbench.scenario.overrides import apply_overrides, parse_override
from micbench.scenario.reading import read_text_file, read_yaml
from micbench.scenario.schema import *  # noqa: F401,F403
from micbench.scenario.schema import __all__ as _schema_all
from micbench.scenario.space import PLANAR, SPACES, SPATIAL, Space

__all__ = ["load_scenario", "scenario_from_dict", "ScenarioFile", "apply_overrides", "parse_override", "read_text_file", "read_yaml",
           "Space", "PLANAR", "SPATIAL", "SPACES", *_schema_all]
