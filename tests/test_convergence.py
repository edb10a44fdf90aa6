"""The default integration step is converged: halving it moves no headline metric by more than 0.5 %."""

import pytest

from micbench.analysis.metrics import HEADLINE_METRICS, compute_metrics
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.physics


def test_halving_the_step_changes_no_headline_metric():
    base = load_scenario("scenarios/impact.yaml")
    h = base.simulation.step
    coarse = compute_metrics(simulate(base))
    fine = compute_metrics(simulate(load_scenario("scenarios/impact.yaml", [f"simulation.step={h / 2}"])))
    moved = {}
    for key in HEADLINE_METRICS:
        a, b = coarse[key], fine[key]
        assert a is not None and b is not None, key
        moved[key] = abs(a - b) / abs(b)
    worst = max(moved, key=moved.get)
    assert moved[worst] <= 0.005, f"{worst} moved {moved[worst]:.3%} when the step was halved"


@pytest.mark.parametrize("method", ["rk2", "euler"])
def test_lower_order_methods_run(method):
    # the cheaper methods exist for studies; they must still give a sane contact time
    m = compute_metrics(simulate(load_scenario("scenarios/impact.yaml", [f"simulation.integrator={method}", "simulation.duration=1.5"])))
    assert 0.9 <= m["first_contact_time"] <= 1.2
