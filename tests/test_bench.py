"""The benchmark suite's parts work (their timings are measurements, asserted nowhere)."""

import math

import pytest

from benchmarks.bench import engine_scaling, fitted_exponent, generated_scenario, generated_spatial_scenario, scaling, step_cost
from micbench.analysis.metrics import compute_metrics
from micbench.sim.loop import simulate

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("arms", [2, 3, 4])
def test_generated_scenarios_are_valid_and_run(arms):
    scn = generated_scenario(arms, 2, duration=0.05)
    res = simulate(scn, "mic")
    assert res.status == "ok" and compute_metrics(res)["constraint_drift_max"] < 1e-9


def test_redundant_arms_time_the_plant_and_the_controller():
    rows = scaling(arms=(2,), joints=(2, 4), samples=5, repeats=1)
    assert [r["joints per arm"] for r in rows] == [2, 4]
    assert all(r["note"] == "" and r["controller (µs)"] > 0 for r in rows)  # (4 joints: the redundant law)
    assert all(r["plant (µs)"] > 0 for r in rows)


@pytest.mark.parametrize("arms, joints", [(2, 2), (3, 3), (4, 7)])
def test_generated_3d_scenarios_are_valid_and_run(arms, joints):
    # every grasp closes at t = 0; with three joints and three arms or more MIC runs (position-only end-effectors); with
    # seven the wrist is a task too, which these arms cannot turn (joints 2 to 7 are parallel): J_C is singular at t = 0
    scn = generated_spatial_scenario(arms, joints, duration=0.05)
    res = simulate(scn, "mic")
    assert compute_metrics(res)["constraint_drift_max"] < 1e-9 if res.status == "ok" else True
    assert (res.status == "ok") == (arms >= 3 and joints == 3), res.message
    if joints == 7:
        assert res.status == "diverged" and "J_C is singular at t = 0.000 s" in res.message, res.message


def test_engine_scaling_times_both_spaces_and_fits_an_exponent():
    from micbench.engine import compiled

    if not compiled.available():
        pytest.skip("the compiled engine is not built")
    rows = engine_scaling(arms=(3,), joints=(2, 3), repeats=1)
    assert [(r["space"], r["joints per arm"]) for r in rows] == [("planar", 2), ("planar", 3), ("spatial", 2), ("spatial", 3)]
    assert all(r["plant (µs)"] > 0 for r in rows)
    assert rows[0]["controller (µs)"] > 0 and rows[3]["controller (µs)"] > 0  # square J_C: the law is timed
    # a planar pivot with a joint to spare: the engine does not mirror that layout, so only the plant is timed, and why
    assert math.isnan(rows[1]["controller (µs)"]) and rows[1]["note"] == "mic: its law ran in Python"
    # 3-D arms of two joints on pivots over-constrain the object: J_c's rows are reduced, and the note says so
    assert [r["reduced"] for r in rows] == [False, False, True, False] and rows[2]["note"].startswith("over-constrained")
    assert fitted_exponent([10, 20, 40], [1.0, 4.0, 16.0]) == pytest.approx(2.0)


def test_step_cost_splits_plant_and_controller():
    cost = step_cost(generated_scenario(2, 2), "ic", samples=5, repeats=1)
    assert cost["samples"] == 5 and cost["plant"] > 0 and cost["controller"] > 0


def test_step_cost_runs_on_a_spatial_scenario():
    from micbench.scenario.loading import load_scenario

    cost = step_cost(load_scenario("scenarios/spatial/spatial_impact.yaml"), "mic", samples=5, repeats=1)
    assert cost["samples"] == 5 and cost["plant"] > 0 and cost["controller"] > 0
