"""A controller may declare the target impedance it renders (Controller.target_impedance); a run's impedance residuals
(imp_res_*, impedance_residual_rms_*) and contact_force_error_rms are then measured against it, and micbench compare's
tables say which target each run was measured against."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from micbench.analysis.metrics import OVERVIEW_METRICS, TIMING_METRICS, compute_metrics
from micbench.controllers.mic import MultipleImpedanceController
from micbench.errors import ControllerError
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate
from micbench.studies.compare import compare

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
#: briefly, through the first contact (at 1.09 s on the impact, 1.07 s on the free flyer, 0.75 s in 3-D)
CASES = {"impact": (ROOT / "scenarios" / "impact.yaml", ["simulation.duration=1.4"]),
         "free_flyer_impact": (ROOT / "scenarios" / "free_flyer_impact.yaml", ["simulation.duration=1.4"]),
         "spatial_impact": (ROOT / "scenarios" / "spatial" / "spatial_impact.yaml", ["simulation.duration=1.0"])}
#: the declared target: the scenario's diagonals scaled row by row (mass, damping, stiffness), none equal to it
SCALE = (2.0, 0.5, 3.0)


class DeclaresItsOwn(MultipleImpedanceController):
    """MIC's law, declaring a target other than the scenario's (as a law that renders another impedance would)."""

    def target_impedance(self):
        imp = self.scenario.impedance
        return tuple(k * np.asarray(v, float) for k, v in zip(SCALE, (imp.M_d, imp.K_d, imp.K_p)))


class DeclaresTheScenarios(MultipleImpedanceController):
    """MIC's law, declaring the scenario's target in arrays of its own: measured exactly as plain MIC is."""

    def target_impedance(self):
        imp = self.scenario.impedance
        return [list(map(float, v)) for v in (imp.M_d, imp.K_d, imp.K_p)]


class DeclaresTooFewRows(MultipleImpedanceController):
    def target_impedance(self):
        return (np.ones(2), np.ones(2), np.ones(2))


class DeclaresANegativeMass(MultipleImpedanceController):
    def target_impedance(self):
        rows = self.scenario.geometry.pose_size
        return (-np.ones(rows), np.ones(rows), np.ones(rows))


class RaisesInItsDeclaration(MultipleImpedanceController):
    def target_impedance(self):
        raise ValueError("no target here")


def _run(case, controller, engine="python"):
    path, overrides = CASES[case]
    return simulate(load_scenario(path, overrides), controller, engine=engine)


def _columns(s, prefix, names):
    return np.column_stack([s[f"{prefix}{c}"] for c in names])


def _by_hand(M_d, K_d, K_p, s, prefix, names, force):
    """|M_d edd + K_d ed + K_p e + F| of one body from the logged error columns (Eq. 8, 18, 22's residual)."""
    k = len(names)
    e, ed, edd = (_columns(s, f"{prefix}{pre}", names) for pre in ("err_", "derr_", "dderr_"))
    return np.linalg.norm(M_d[:k] * edd + K_d[:k] * ed + K_p[:k] * e + force[:, :k], axis=1)


@pytest.fixture(scope="module")
def pairs():
    """Per case: plain MIC and MIC declaring its own target, both on the Python engine (the same law, the same steps)."""
    return {case: (_run(case, "mic"), _run(case, DeclaresItsOwn)) for case in CASES}


@pytest.mark.parametrize("case", list(CASES))
def test_a_declared_target_is_what_the_residuals_are_measured_against(pairs, case):
    plain, own = pairs[case]
    scn = plain.scenario
    imp = scn.impedance
    M_d, K_d, K_p = (k * np.asarray(v, float) for k, v in zip(SCALE, (imp.M_d, imp.K_d, imp.K_p)))
    assert own.status == plain.status == "ok"
    assert own.extras["target_impedance"]["source"] == "controller" and own.metrics.target_impedance == "controller"
    assert plain.extras["target_impedance"]["source"] == "scenario" and plain.metrics.target_impedance == "scenario"
    for key in ("M_d", "K_d", "K_p"):
        assert np.array_equal(own.extras["target_impedance"][key], {"M_d": M_d, "K_d": K_d, "K_p": K_p}[key])
    s = own.signals
    for c in s:  # the same law: every logged signal but the residuals is plain MIC's
        if not c.startswith("imp_res_"):
            assert np.array_equal(s[c], plain.signals[c]), c
    bodies = [b for b in s if b.startswith("imp_res_")]
    assert "imp_res_object" in bodies and len(bodies) >= 3
    for b in bodies:
        assert not np.allclose(s[b], plain.signals[b]), b  # (the declared target gives other residuals)
    m = own.metrics
    for b in bodies:
        assert m[f"impedance_residual_rms_{b[len('imp_res_'):]}"] == pytest.approx(math.sqrt(np.mean(s[b] ** 2)), rel=1e-12)
    if scn.space == "planar":  # every body's residual by hand from the logged errors (3-D's rotations: the record's own form)
        fc = _columns(s, "fc_", ("x", "y", "n"))
        assert np.allclose(s["imp_res_object"], _by_hand(M_d, K_d, K_p, s, "", ("x", "y", "theta"), fc), rtol=1e-12, atol=1e-9)
        for a, g in enumerate(scn.grasp_of_arm):
            names = ("x", "y", "phi") if g.type == "rigid" else ("x", "y")
            assert np.allclose(s[f"imp_res_ee{a + 1}"], _by_hand(M_d, K_d, K_p, s, f"ee{a + 1}_", names, fc), rtol=1e-12, atol=1e-9)
        if "imp_res_base" in s:
            assert np.allclose(s["imp_res_base"], _by_hand(M_d, K_d, K_p, s, "base_", ("x", "y", "theta"), fc), rtol=1e-12,
                               atol=1e-9)
    # the contact force error: from the first contact, the position rows against the declared target
    axes = ("x", "y", "z") if scn.space == "spatial" else ("x", "y")
    i = int(np.searchsorted(s["t"], m["first_contact_time"]))
    assert 0 < i < len(s["t"]) - 10
    tail = {c: v[i:] for c, v in s.items()}
    by_hand = _by_hand(M_d, K_d, K_p, tail, "", axes, _columns(tail, "fc_", axes))
    assert m["contact_force_error_rms"] == pytest.approx(math.sqrt(np.mean(by_hand**2)), rel=1e-12)
    assert m["contact_force_error_rms"] != pytest.approx(plain.metrics["contact_force_error_rms"], rel=1e-3)


@pytest.mark.parametrize("case", ["impact", "spatial_impact"])
def test_the_compiled_loop_measures_against_the_declared_target_too(pairs, case):
    # (the compiled loop with the plug-in's law in Python: its record's residuals are formed at finish, as the
    # Python loop's are, from the declared diagonals)
    own = _run(case, DeclaresItsOwn, engine="auto")
    assert own.extras["engine"] == "compiled" and own.metrics.target_impedance == "controller"
    s, imp = own.signals, own.scenario.impedance
    M_d, K_d, K_p = (k * np.asarray(v, float) for k, v in zip(SCALE, (imp.M_d, imp.K_d, imp.K_p)))
    axes = ("x", "y", "z") if own.scenario.space == "spatial" else ("x", "y")
    i = int(np.searchsorted(s["t"], own.metrics["first_contact_time"]))
    tail = {c: v[i:] for c, v in s.items()}
    by_hand = _by_hand(M_d, K_d, K_p, tail, "", axes, _columns(tail, "fc_", axes))
    assert own.metrics["contact_force_error_rms"] == pytest.approx(math.sqrt(np.mean(by_hand**2)), rel=1e-12)
    if own.scenario.space == "planar":
        fc = _columns(s, "fc_", ("x", "y", "n"))
        assert np.allclose(s["imp_res_object"], _by_hand(M_d, K_d, K_p, s, "", ("x", "y", "theta"), fc), rtol=1e-12, atol=1e-9)
    python = pairs[case][1]  # (the same declared target on the Python loop: the two engines agree)
    for b in (c for c in s if c.startswith("imp_res_")):
        key = f"impedance_residual_rms_{b[len('imp_res_'):]}"
        assert own.metrics[key] == pytest.approx(python.metrics[key], rel=1e-6), key


def test_declaring_the_scenarios_target_changes_no_number():
    plain, same = _run("impact", "mic"), _run("impact", DeclaresTheScenarios)
    assert same.extras["target_impedance"]["source"] == "scenario"
    for c in plain.signals:
        assert np.array_equal(plain.signals[c], same.signals[c]), c
    a, b = compute_metrics(plain), compute_metrics(same)
    assert [k for k in a if k not in TIMING_METRICS] == [k for k in b if k not in TIMING_METRICS]
    for k in a:
        if k not in TIMING_METRICS:
            assert repr(a[k]) == repr(b[k]), k  # (bit for bit)


@pytest.mark.parametrize("controller, words", [
    (DeclaresTooFewRows, "target_impedance() must return (M_d, K_d, K_p), three diagonals of 3 finite numbers each"),
    (DeclaresANegativeMass, "target_impedance() must return M_d > 0 and K_d, K_p >= 0"),
    (RaisesInItsDeclaration, "target_impedance() raised ValueError: no target here"),
])
def test_a_malformed_declaration_is_a_one_line_controller_error(controller, words):
    with pytest.raises(ControllerError) as info:
        _run("impact", controller, engine="auto")
    text = str(info.value)
    assert words in text and controller.__name__ in text and "\n" not in text


# -- the compare tables -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def comparison():
    path, overrides = CASES["impact"]
    return compare(["mic", f"{__name__}:DeclaresItsOwn"], [path], overrides=overrides, jobs=1)


def test_the_tables_say_which_target_each_run_was_measured_against(comparison):
    own = f"{__name__}:DeclaresItsOwn"
    assert comparison.run("impact", own).target_impedance == "controller"
    assert comparison.run("impact", "mic").target_impedance == "scenario"
    note = comparison.target_note()
    assert f"measured against the controller's declared target impedance (Controller.target_impedance) for `{own}`" in note
    md = comparison.to_markdown()
    assert md.count(note) == 2  # (under the overview and above the per-scenario tables)
    assert re.search(r"^\| target_impedance +\| +\| +scenario \| +controller \|$", md.split("## impact", 1)[1], re.M)
    table = comparison.to_pandas().set_index("metric")
    assert table.loc["target_impedance", "mic"] == "scenario" and table.loc["target_impedance", own] == "controller"
    assert "impact,target_impedance,,scenario,controller," in comparison.to_csv()
    for header in ("impedance residual vs target", "contact force error vs target"):
        assert f"{header}: `mic`" in comparison.overview_markdown()
    assert dict(OVERVIEW_METRICS)["impedance residual vs target"] == "impedance_residual_rms_object"
    rendered = [str(getattr(x, "plain", "")) for x in comparison.rich_tables(width=200)]
    assert any("declared target impedance" in r for r in rendered)
    rendered = [str(getattr(x, "plain", "")) for x in comparison.rich_overview(width=400)]
    assert any("declared target impedance" in r for r in rendered)


def test_tables_of_the_built_in_laws_name_no_target():
    # (the built-ins render the scenario's target: no row, no note, the committed tables unchanged)
    from tests.test_compare import _synthetic

    res = _synthetic({"impact": {"mic": (0.1, 0.02, 30.0, 4.0, 2000.0), "oic": (0.2, 0.01, 60.0, 5.0, 2000.0)}})
    assert res.target_note() == "" and res.declared_targets() == {}
    assert "target_impedance" not in res.to_csv() and "declared target" not in res.to_markdown()
