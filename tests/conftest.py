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
