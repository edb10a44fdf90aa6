"""MuJoCo's step on the open chain of ``spatial_impact.yaml`` beside micbench's evaluation of the same model (a reference).

Run with::

    .venv/bin/python -m pytest benchmarks/test_bench_mujoco.py --benchmark-only -n 0 -s

(not part of the test suite: timing is a measurement). The model is the plant's, as MJCF
(:func:`benchmarks.bench.mujoco_mjcf`; ``tests/test_independent_dynamics.py`` holds the two to 1e-8), at the
scenario's 1 ms step, on one core; ``micbench bench`` writes the same figures into results/bench.md.
"""

import numpy as np
import pinocchio as pin
import pytest

from benchmarks.bench import mujoco_mjcf, one_core
from micbench.plant import make_plant
from micbench.plant.model import symmetric_mass_matrix
from micbench.scenario.loading import load_scenario

mujoco = pytest.importorskip("mujoco", reason="needs mujoco, in the test extra: pip install -e '.[test]'")

SCENARIO = "scenarios/spatial/spatial_impact.yaml"
STEPS = 1000


@pytest.fixture(autouse=True)
def on_one_core():
    with one_core():
        yield


@pytest.fixture(scope="module")
def plant():
    return make_plant(load_scenario(SCENARIO))


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_mujoco_step(benchmark, plant, integrator):
    m = mujoco.MjModel.from_xml_string(mujoco_mjcf(plant.model, timestep=plant.scenario.simulation.step, integrator=integrator))
    d = mujoco.MjData(m)
    benchmark.pedantic(mujoco.mj_step, args=(m, d, STEPS), rounds=5, iterations=1, warmup_rounds=1)
    per_step = benchmark.stats.stats.median / STEPS
    benchmark.extra_info["us_per_step"] = 1e6 * per_step
    print(f"\nMuJoCo {mujoco.__version__} mj_step ({integrator}), {m.nv} dof: {1e6 * per_step:.1f} µs per step")


def test_micbench_open_chain(benchmark, plant):
    model, data = plant.model, plant.data
    q, v = plant.initial_state()
    tau = np.zeros(model.nv)

    def evaluate():
        for _ in range(STEPS):
            pin.computeAllTerms(model, data, q, v)
            np.linalg.solve(symmetric_mass_matrix(data.M), tau - data.nle)

    benchmark.pedantic(evaluate, rounds=5, iterations=1, warmup_rounds=1)
    per_call = benchmark.stats.stats.median / STEPS
    benchmark.extra_info["us_per_evaluation"] = 1e6 * per_call
    print(f"\nmicbench (Python), the same open chain: {1e6 * per_call:.1f} µs per evaluation, {4e6 * per_call:.1f} µs per RK4 step")
