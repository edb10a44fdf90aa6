"""Speed of ``micbench run scenarios/impact.yaml --no-plot``, as a real-time factor.

Run with::

    .venv/bin/python -m pytest benchmarks --benchmark-only

(not part of the test suite: timing is a measurement, not a pass/fail test).
The real-time factor is simulated time / wall time of the simulation loop.
"""

import os

from micbench.scenario import load_scenario
from micbench.sim import simulate


def test_impact_real_time_factor(benchmark, tmp_path):
    scenario = load_scenario("scenarios/impact.yaml")
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    except (AttributeError, OSError):
        pass
    result = benchmark.pedantic(simulate, args=(scenario,), rounds=3, iterations=1, warmup_rounds=0)
    assert result.status == "ok"
    mean = benchmark.stats.stats.mean
    benchmark.extra_info["simulated_s"] = scenario.simulation.duration
    benchmark.extra_info["real_time_factor"] = scenario.simulation.duration / mean
    print(f"\nimpact.yaml: {scenario.simulation.duration:g} s simulated in {mean:.2f} s wall "
          f"-> {scenario.simulation.duration / mean:.1f}x real time")
