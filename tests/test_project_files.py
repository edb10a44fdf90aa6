"""The project files a researcher looks for: the licence pyproject.toml names, and how to cite micbench."""

import tomllib
from pathlib import Path

import pytest
import yaml

from micbench import __version__

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]


def test_the_licence_file_is_the_licence_pyproject_names():
    declared = tomllib.loads(ROOT.joinpath("pyproject.toml").read_text())["project"]["license"]["text"]
    assert declared == "BSD-3-Clause"
    text = ROOT.joinpath("LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License")
    # the three clauses, and the disclaimer, are all there
    assert text.count("\n1. ") == text.count("\n2. ") == text.count("\n3. ") == 1
    assert "THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS" in text


def test_citation_file_cites_this_version_and_the_paper_without_guessed_details():
    cff = yaml.safe_load(ROOT.joinpath("CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["version"] == __version__
    assert cff["license"] == tomllib.loads(ROOT.joinpath("pyproject.toml").read_text())["project"]["license"]["text"]
    (paper,) = cff["references"]
    assert paper["title"] == "On the Control of Space Free-Flyers Using Multiple Impedance Control"
    assert [a["family-names"] for a in paper["authors"]] == ["Moosavian", "Papadopoulos"]
    # the paper's text gives no year, venue or DOI: none is stated
    assert not {"year", "doi", "journal", "conference", "volume", "pages"} & set(paper)
