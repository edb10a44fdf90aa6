"""A result at home in a notebook: a short repr and an HTML view, .metrics with the same keys whatever the status,
.plot() returning the Figure, to_pandas() indexed by time with units, simulate() taking a class or an instance, and
Scenario.with_overrides validating exactly as the loader does."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import matplotlib.figure
import numpy as np
import pytest

from micbench.analysis.metrics import HEADLINE_METRICS, OVERVIEW_METRICS
from micbench.controllers import make_controller
from micbench.controllers.mic import MultipleImpedanceController
from micbench.errors import ScenarioError
from micbench.output.files import format_rows, write_run
from micbench.scenario.loading import load_scenario, scenario_from_dict
from micbench.sim.columns import UnknownColumnError, column_unit
from micbench.sim.loop import simulate
from micbench.sim.result import SimulationResult
from tests.robots_extra import scenario_params

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
IMPACT = ROOT / "scenarios" / "impact.yaml"
SHORT = ["simulation.duration=1.3"]  # (the first contact is at 1.09 s)
#: the impact made unstable (a light target mass past the sampled loop's limit; the torques unlimited): it diverges
#: a few samples in (tests/test_compare.py's)
DIVERGE = ["impedance.M_d=[0.2,0.2,0.2]", "simulation.duration=2"] + [
    f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1)]
SHIPPED = sorted((ROOT / "scenarios").rglob("*.yaml"))


class Unbuildable(MultipleImpedanceController):
    """A plug-in whose own constructor raises: its run is failed before the first sample."""

    def __init__(self, *args, **kwargs):
        raise RuntimeError("this law cannot be built")


class StepsThenFails(MultipleImpedanceController):
    """MIC until t = 0.1 s, then an exception of its own: a run failed part-way."""

    def step(self, t, m, state):
        if t > 0.1:
            raise RuntimeError("gave up")
        return super().step(t, m, state)


@pytest.fixture(scope="module")
def impact():
    return load_scenario(IMPACT, SHORT)


@pytest.fixture(scope="module")
def runs(impact):
    """One run of each status on the same scenario: ok, diverged part-way, diverged at t = 0 (a mass of -1 set with
    dataclasses.replace, which checks nothing), failed at start (a plug-in that cannot be built), failed part-way."""
    diverging = load_scenario(IMPACT, DIVERGE)
    negative = dataclasses.replace(impact, object=dataclasses.replace(impact.object, mass=-1.0))
    out = {"ok": simulate(impact, "mic"), "diverged": simulate(diverging, "mic"), "diverged at 0": simulate(negative, "mic"),
           "failed at start": simulate(impact, Unbuildable), "failed": simulate(impact, StepsThenFails)}
    assert out["diverged"].status == "diverged" and out["diverged"].samples > 1
    assert out["diverged at 0"].status == "diverged" and out["diverged at 0"].samples == 0
    assert out["failed at start"].status == "failed" and out["failed at start"].samples == 0
    assert out["failed"].status == "failed" and 50 < out["failed"].samples < 200
    return out


# -- repr and the HTML view ---------------------------------------------------------------------------------------------
def test_repr_is_one_short_line_for_every_status(runs):
    for kind, r in runs.items():
        text = repr(r)
        assert len(text) <= 200 and "\n" not in text, (kind, text)
        assert text.startswith("<SimulationResult impact with ") and r.status in text
        assert f"{r.samples} samples" in text
        if r.status != "ok":  # (the reason starts the message: it is kept whole or elided in the middle)
            assert r.message[:20] in text


def test_the_html_view_shows_status_real_time_factor_and_headline_metrics(runs):
    r = runs["ok"]
    page = r._repr_html_()
    assert page.startswith("<table") and page.endswith("</table>")
    assert ">status<" in page and ">ok<" in page
    assert ">real-time factor<" in page and f"{r.real_time_factor:.3g}x" in page
    for label, key in OVERVIEW_METRICS:
        assert label in page and f"<code>{key}</code>" in page
        assert f"{r.metrics[key]:.4g}" in page  # (every headline metric of this run is a number)
    assert "impedance residual vs target" in page and "contact force error vs target" in page
    failed = runs["failed at start"]._repr_html_()
    assert "failed: controller failed at t = 0.000 s" in failed and "n/a" in failed and "nan" not in failed
    assert "&lt;" not in page and "<script" not in failed  # (escaped text, no markup from a message)


# -- metrics ------------------------------------------------------------------------------------------------------------
def test_metrics_have_the_same_keys_for_every_status_with_nan_and_the_reason(runs):
    keys = list(runs["ok"].metrics)
    assert len(keys) > 30 and "impedance_residual_rms_object" in keys
    for kind, r in runs.items():
        m = r.metrics
        assert list(m) == keys, kind
        assert m.status == r.status == m["status"] and m.reason == r.message
        for key in (*HEADLINE_METRICS, *(k for _, k in OVERVIEW_METRICS)):
            m[key]  # (never a KeyError)  # noqa: B018
        assert m.target_impedance == "scenario"
    for kind in ("diverged at 0", "failed at start"):
        m = runs[kind].metrics
        assert m.reason and all(isinstance(m[k], float) and math.isnan(m[k]) for k in keys if k != "status"), kind
    for kind in ("diverged", "failed"):  # measured over the samples before the stop, as the run's files are
        assert math.isfinite(runs[kind].metrics["rms_error_position"])
    assert runs["ok"].metrics["first_contact_time"] is None or math.isfinite(runs["ok"].metrics["rms_error_position"])


def test_metrics_are_computed_once_and_read_only(runs):
    r = runs["ok"]
    assert r.metrics is r.metrics
    with pytest.raises(TypeError):
        r.metrics["status"] = "changed"  # type: ignore[index]


# -- the figure ---------------------------------------------------------------------------------------------------------
def test_plot_returns_the_figure_and_never_shows_it(runs, monkeypatch):
    import matplotlib.pyplot as plt

    def shown(*args, **kwargs):
        raise AssertionError("plot() called pyplot.show")

    monkeypatch.setattr(plt, "show", shown)
    before = plt.get_fignums()
    for kind in ("ok", "failed at start", "failed"):
        fig = runs[kind].plot()
        assert isinstance(fig, matplotlib.figure.Figure) and fig.axes, kind
        assert plt.get_fignums() == before  # (no pyplot figure registered: a notebook shows the returned one once)


# -- the DataFrame ------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", scenario_params(SHIPPED))
def test_to_pandas_is_indexed_by_time_with_a_unit_for_every_column(path):
    r = simulate(load_scenario(path, ["simulation.duration=0.02"]), "mic")
    df = r.to_pandas()
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), r.signals["t"])
    assert list(df.columns) == [c for c in r.signals if c != "t"]
    units = df.attrs["units"]
    assert list(units) == list(r.signals) and all(isinstance(u, str) and u for u in units.values())
    assert units["t"] == "s" and units["fc_x"] == "N" and units["err_x"] == "m" and units["err_theta"] == "rad"
    assert units["derr_x"] == "m/s" and units["dderr_x"] == "m/s^2" and units["tau_1_1"] == "N m" and units["q_1_1"] == "rad"
    if "base_err_x" in units:
        assert units["base_err_x"] == "m" and units.get("base_err_theta", units.get("base_err_angle")) == "rad"
    if "f_base_x" in units:
        assert units["f_base_x"] == "N" and units.get("n_base", units.get("n_base_x")) == "N m"


def test_an_unknown_column_has_no_unit():
    with pytest.raises(UnknownColumnError, match="no unit known for the time-series column 'not_a_column'"):
        column_unit("not_a_column")
    with pytest.raises(UnknownColumnError):
        column_unit("err_w")  # (no such axis)


def test_the_run_folder_writes_the_time_series_from_the_signals_not_the_dataframe(runs, tmp_path, monkeypatch):
    r = runs["ok"]

    def refuse(self):
        raise AssertionError("the run's files must not go through to_pandas")

    monkeypatch.setattr(SimulationResult, "to_pandas", refuse)
    write_run(r, tmp_path / "run", plot=False)
    columns = list(r.signals)
    expected = (",".join(columns) + "\n").encode() + format_rows([r.signals[c] for c in columns])
    assert (tmp_path / "run" / "timeseries.csv").read_bytes() == expected
    assert expected.startswith(b"t,obj_x,")  # (the time is the first column of the file, not an index)


# -- simulate's controller ----------------------------------------------------------------------------------------------
def test_simulate_takes_a_controller_class_or_an_instance(impact, runs):
    by_name = runs["ok"]
    by_class = simulate(impact, MultipleImpedanceController)
    built = make_controller("mic", impact)
    by_instance = simulate(impact, built)
    assert by_class.status == by_instance.status == "ok"
    for r in (by_class, by_instance):
        assert r.controller == "mic"  # (the class's registered name labels the run)
        assert list(r.signals) == list(by_name.signals)
        for c in by_name.signals:
            assert np.array_equal(r.signals[c], by_name.signals[c]), c
    sub = simulate(impact, StepsThenFails)
    assert sub.controller == f"{__name__}:StepsThenFails"  # (a subclass is not the built-in it extends: module:Class)


@pytest.mark.parametrize("bad, words", [
    (42, "got int 42"),
    (dict, "got class builtins.dict"),
    (None, "got NoneType"),
    (MultipleImpedanceController.step, "got function"),
])
def test_simulate_refuses_what_is_no_controller_saying_what_it_takes(impact, bad, words):
    with pytest.raises(TypeError) as info:
        simulate(impact, bad)
    text = str(info.value)
    assert text.startswith("simulate: controller must be a registered name ('mic'), a 'module:Class' string, a subclass of "
                           "micbench.controllers.base.Controller or a built controller")
    assert words in text and "\n" not in text


def test_simulate_refuses_a_controller_obj_that_is_not_built(impact):
    with pytest.raises(TypeError, match="controller_obj must be a built controller"):
        simulate(impact, "mic", controller_obj=MultipleImpedanceController)


# -- with_overrides -----------------------------------------------------------------------------------------------------
def test_with_overrides_validates_as_the_loader_does(impact):
    with pytest.raises(ScenarioError) as wo:
        impact.with_overrides("object.mass=-1")
    with pytest.raises(ScenarioError) as ld:
        load_scenario(IMPACT, [*SHORT, "object.mass=-1"])
    assert wo.value.field == ld.value.field == "object.mass"
    assert wo.value.reason == ld.value.reason and "got -1" in wo.value.reason
    assert "with_overrides" in str(wo.value) and "\n" not in str(wo.value)
    with pytest.raises(ScenarioError, match="overrides entry 0"):
        impact.with_overrides(6)
    with pytest.raises(ScenarioError, match="objekt"):  # (an unknown key, named)
        impact.with_overrides("objekt.mass=6")
    assert impact.object.mass != 6  # (a new scenario; this one is unchanged)


@pytest.mark.parametrize("path", scenario_params(SHIPPED))
def test_with_overrides_gives_the_scenario_load_scenario_gives(path):
    plain = load_scenario(path)
    assert scenario_from_dict(plain.to_document(), root=plain.root) == plain
    overrides = ["simulation.duration=0.5", "seed=7", "impedance.K_p.0=55"]
    changed = plain.with_overrides(*overrides)
    assert changed == load_scenario(path, overrides) and changed.root == plain.root
    assert changed.simulation.duration == 0.5 and changed.impedance.K_p[0] == 55
    assert plain.with_overrides(overrides) == changed  # (one list, as load_scenario takes them)
    mass = plain.with_overrides("object.mass=6") if plain.object.flexible is None else None
    if mass is not None:
        assert mass == load_scenario(path, ["object.mass=6"])


def test_with_overrides_resolves_urdf_files_against_the_scenario_folder(tmp_path, monkeypatch):
    path = ROOT / "scenarios" / "spatial" / "spatial_urdf_impact.yaml"
    plain = load_scenario(path)
    monkeypatch.chdir(tmp_path)  # (elsewhere: a relative URDF path resolves against the scenario's folder, not here)
    changed = plain.with_overrides("simulation.duration=0.01")
    assert changed.input_files() == plain.input_files() and changed.input_files()
    assert simulate(changed, "mic").status == "ok"
