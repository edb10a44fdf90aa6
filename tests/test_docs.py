"""The README's metric table is the one the code documents."""

from pathlib import Path

import pytest

from micbench.analysis.metrics import METRICS, metrics_markdown

pytestmark = pytest.mark.unit


def test_readme_metric_table_is_generated():
    text = Path(__file__).resolve().parents[1].joinpath("README.md").read_text()
    start = text.index("<!-- metrics-table")
    start = text.index("\n", start) + 1
    end = text.index("<!-- end metrics-table -->")
    assert text[start:end] == metrics_markdown(), "README is stale: paste the output of `micbench metrics --format md`"


def test_every_metric_has_unit_and_definition():
    for m in METRICS:
        assert m.name and m.unit and len(m.definition) > 10, m.name


def test_readme_example_controller_is_the_tested_file():
    root = Path(__file__).resolve().parents[1]
    text = root.joinpath("README.md").read_text()
    start = text.index("```python\n", text.index("<!-- example: examples/jt_pd_example.py")) + len("```python\n")
    end = text.index("```\n<!-- end example -->")
    assert text[start:end] == root.joinpath("examples", "jt_pd_example.py").read_text()


def test_readme_two_mass_study_table_is_the_generated_one():
    from micbench.analysis.twomass import two_mass_study

    table = two_mass_study().to_markdown(index=False)
    readme = Path(__file__).resolve().parents[1].joinpath("README.md").read_text()
    assert table in readme, "regenerate with: micbench stability --model two-mass --study"


def test_every_name_the_package_exports_resolves():
    """``import micbench; micbench.X`` works for every X of ``__all__`` (the lazy table points at real modules)."""
    import micbench

    missing = [name for name in micbench.__all__ if getattr(micbench, name, None) is None]
    assert not missing
    assert micbench.load_scenario is micbench.scenario.load_scenario and micbench.simulate is micbench.sim.simulate
