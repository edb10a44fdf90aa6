"""Shared fixtures: the reference scenario, as a path and as a raw YAML tree."""

from __future__ import annotations

import atexit
import copy
import os
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
IMPACT_PATH = REPO / "scenarios" / "impact.yaml"

_IMPACT_RAW = yaml.safe_load(IMPACT_PATH.read_text())

# matplotlib's font list built once per test process and shared by the commands the tests start, as a user who sets
# MPLCONFIGDIR has it (each micbench process would otherwise build it in a folder of its own: a few tenths of a second
# each, hundreds of times); tests/test_environment.py unsets it where micbench's own folder is what it checks
if not os.environ.get("MPLCONFIGDIR"):
    _MPL_FOLDER = tempfile.mkdtemp(prefix="micbench-tests-matplotlib-")
    os.environ["MPLCONFIGDIR"] = _MPL_FOLDER
    atexit.register(shutil.rmtree, _MPL_FOLDER, True)


@pytest.fixture
def impact_path() -> Path:
    """Path of the reference scenario scenarios/impact.yaml."""
    return IMPACT_PATH


@pytest.fixture
def impact_raw() -> dict:
    """A fresh, freely mutable copy of impact.yaml's YAML tree (yaml.safe_load)."""
    return copy.deepcopy(_IMPACT_RAW)


#: the groups a test belongs to by what it proves (pyproject's markers); every test is in exactly one
GROUPS = ("unit", "physics", "paper", "engine", "cli")


def pytest_collection_modifyitems(config, items):
    for item in items:
        groups = [g for g in GROUPS if item.get_closest_marker(g) is not None]
        if len(groups) != 1:
            raise pytest.UsageError(f"{item.nodeid}: a test belongs to exactly one group of {', '.join(GROUPS)} "
                                    f"(pytestmark = pytest.mark.<group> in its module), not {groups or 'none'}")
