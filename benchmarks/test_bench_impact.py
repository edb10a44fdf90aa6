"""Speed of ``micbench run scenarios/impact.yaml --no-plot``, as a real-time factor.

Run with::

    .venv/bin/python -m pytest benchmarks --benchmark-only -n 0 -s

(not part of the test suite: timing is a measurement, not a pass/fail test).
The command runs in-process on one core (CPU affinity and one BLAS thread);
the real-time factor is simulated time / wall time of the whole command
(load, simulate, metrics, files), excluding the interpreter's start-up, on
the compiled engine (the default) and on the Python one.
"""

import pytest

from benchmarks.bench import one_core
from micbench.cli import main
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

SCENARIO = "scenarios/impact.yaml"


@pytest.fixture(autouse=True)
def on_one_core():
    with one_core():  # the "on one core", as micbench bench measures it
        yield


def _run_command(out, engine):
    try:
        main(["run", SCENARIO, "--no-plot", "--quiet", "--engine", engine, "--out", str(out)])
    except SystemExit as exc:
        assert exc.code == 0


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_run_command_real_time_factor(benchmark, tmp_path, engine):
    """Issue 2's target: at least 20x real time for the whole command (the default engine is the compiled one)."""
    duration = load_scenario(SCENARIO).simulation.duration
    benchmark.pedantic(_run_command, args=(tmp_path, engine), rounds=3, iterations=1, warmup_rounds=1)
    mean = benchmark.stats.stats.mean
    benchmark.extra_info["real_time_factor"] = duration / mean
    print(f"\nmicbench run {SCENARIO} --no-plot --engine {engine}: {duration:g} s simulated in {mean:.2f} s "
          f"-> {duration / mean:.2f}x real time")


@pytest.mark.parametrize("engine", ["compiled", "python"])
@pytest.mark.parametrize("integrator", ["rk4", "rk2"])
def test_simulate_real_time_factor(benchmark, integrator, engine):
    scenario = load_scenario(SCENARIO, [f"simulation.integrator={integrator}"])
    result = benchmark.pedantic(simulate, args=(scenario,), kwargs={"engine": engine}, rounds=3, iterations=1)
    assert result.status == "ok"
    mean = benchmark.stats.stats.mean
    benchmark.extra_info["real_time_factor"] = scenario.simulation.duration / mean
    print(f"\nsimulate({integrator}, {engine}): {scenario.simulation.duration / mean:.2f}x real time")


@pytest.mark.parametrize("name", ["spatial_impact", "spatial_free_motion", "spatial_urdf_impact"])
def test_spatial_real_time_factor(benchmark, name):
    """The spatial scenarios, 1 s of each with MIC."""
    scenario = load_scenario(f"scenarios/spatial/{name}.yaml", ["simulation.duration=1.0"])
    result = benchmark.pedantic(simulate, args=(scenario,), rounds=2, iterations=1)
    assert result.status == "ok"
    mean = benchmark.stats.stats.mean
    benchmark.extra_info["real_time_factor"] = scenario.simulation.duration / mean
    print(f"\nsimulate({name}): {scenario.simulation.duration / mean:.2f}x real time")
