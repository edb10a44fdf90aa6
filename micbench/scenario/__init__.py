"""Scenarios: the typed, strictly validated description of one experiment, loaded from YAML.

The lowest layer above the shared errors: it knows nothing of physics or
control. :func:`load_scenario` reads a file (UTF-8, safe YAML, no duplicate
keys, bounded size and nesting), applies ``--set`` overrides and builds the
frozen dataclasses, or raises a one-line
:class:`~micbench.errors.ScenarioError` naming the file, the line, the field
and what is allowed.
"""

from micbench.scenario.schema import *  # noqa: F401,F403
from micbench.scenario.schema import __all__  # noqa: F401
