"""Scenario files as test parameters: a file that names a real robot is skipped where the robots extra is missing.

The shipped scenarios in scenarios/spatial/ include real robots (``robot: panda``, read from example-robot-data,
the optional ``micbench[robots]`` extra). A test that runs over every spatial scenario takes its files through
``scenario_params``, so that without the extra those files are skipped with the reason saying what to install, and the
others still run; CI installs the extra and runs them all.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from micbench.scenario.robots import robots_missing

#: the skip reason, the same words as tests/test_robots.py's
NEEDS_ROBOTS = "needs the robots extra: pip install 'micbench[robots]'"


def names_a_robot(path) -> bool:
    """Whether the scenario file at ``path`` has an arm that names a real robot (``robot:``), read as plain YAML."""
    data = yaml.safe_load(Path(path).read_text())
    arms = data.get("arms") if isinstance(data, dict) else None
    return any(isinstance(arm, dict) and arm.get("robot") is not None for arm in arms or ())


def scenario_params(paths):
    """``paths`` as ``pytest.param``s named by their stems, a file naming a robot marked to skip without the extra."""
    missing = bool(robots_missing())
    return [pytest.param(Path(p), id=Path(p).stem,
                         marks=pytest.mark.skipif(missing and names_a_robot(p), reason=NEEDS_ROBOTS))
            for p in paths]
