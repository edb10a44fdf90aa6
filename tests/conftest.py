"""Shared fixtures: the reference scenario, as a path and as a raw YAML tree."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
IMPACT_PATH = REPO / "scenarios" / "impact.yaml"

_IMPACT_RAW = yaml.safe_load(IMPACT_PATH.read_text())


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
