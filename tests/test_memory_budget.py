"""Memory is bounded before a run starts: the time series' size is estimated and a run that would not fit is refused.

The estimate (micbench.sim.memory.memory_estimate: samples x values per sample
x PEAK_BYTES_PER_VALUE) is held above the memory a run really takes as it
grows, and not absurdly above it; a run beyond --max-memory, the memory the
machine has available or the address space ``ulimit -v`` leaves is one line,
exit 2, before any work, where it would otherwise end in a MemoryError.
"""

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from micbench.errors import MemoryBudgetError
from micbench.plant.plant import Plant
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate
from micbench.sim.memory import PEAK_BYTES_PER_VALUE, check_memory, memory_bound, memory_estimate
from micbench.sim.records import make_record

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]
SPATIAL = str(REPO / "scenarios" / "spatial" / "spatial_impact.yaml")
IMPACT = str(REPO / "scenarios" / "impact.yaml")

PEAK = """
import resource, sys
from micbench.cli import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(code, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""


def _micbench(*args, preexec_fn=None):
    return subprocess.run([sys.executable, "-m", "micbench.cli", *args], capture_output=True, text=True, timeout=600,
                          cwd=REPO, preexec_fn=preexec_fn, env={**os.environ, "PYTHONPATH": str(REPO)})


def _peak(scenario, duration, tmp_path):
    """The peak resident memory of the process that ran the run (micbench run's child), bytes."""
    p = subprocess.run([sys.executable, "-c", PEAK, "run", scenario, "--set", f"simulation.duration={duration}", "-q",
                        "--out", str(tmp_path / f"run_{duration}")], capture_output=True, text=True, timeout=600, cwd=REPO)
    code, peak = p.stdout.split()[-2:]
    assert code == "0", p.stderr
    return int(peak)


def test_a_run_beyond_the_budget_is_refused_before_it_starts(tmp_path):
    scn = load_scenario(IMPACT)
    need = memory_estimate(scn)
    record = make_record(scn, Plant(scn), 0)  # (a planar sample holds its columns and its joint angles, nothing else)
    assert need == (scn.simulation.samples + 1) * (len(record.columns) + len(record.joints.names)) * PEAK_BYTES_PER_VALUE
    with pytest.raises(MemoryBudgetError, match=r"needs about 39.7 MiB for its time series, more than the memory budget"):
        simulate(scn, "mic", max_memory=need - 1)
    check_memory(scn, need)  # (exactly at the budget: allowed)
    p = _micbench("run", IMPACT, "--max-memory", "0.01", "-q")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "simulation.duration" in lines[0] and "--max-memory" in lines[0], p.stderr
    p = _micbench("compare", "mic", "ic", "--scenario", IMPACT, "--max-memory", "0.01", "-q", "--out", str(tmp_path / "cmp"))
    assert p.returncode == 2 and "needs about" in p.stderr and not (tmp_path / "cmp").exists()


@pytest.mark.faults
def test_the_estimate_holds_the_memory_a_run_takes(tmp_path):
    # the growth of the peak between a short and a long run is the time series' share; the estimate must cover it
    # (an underestimate would let a run past its budget), and stay within a factor of four of it (or it refuses
    # runs that would fit; measured: 1.4-1.7 on the compiled engine, 1.4-3.2 on the Python one)
    for scenario, short, long in ((SPATIAL, 2.0, 22.0), (IMPACT, 10.0, 110.0)):
        grown = _peak(scenario, long, tmp_path) - _peak(scenario, short, tmp_path)
        estimated = (memory_estimate(load_scenario(scenario, [f"simulation.duration={long}"]))
                     - memory_estimate(load_scenario(scenario, [f"simulation.duration={short}"])))
        assert grown <= estimated <= 4 * grown, (scenario, grown, estimated)


@pytest.mark.faults
def test_under_ulimit_v_a_run_that_would_not_fit_is_refused_and_one_that_fits_runs(tmp_path):
    limit = 1200 * 2**20  # (micbench's process, with numpy and Pinocchio, takes about 300 MB of address space)

    def limited():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    long = _micbench("run", SPATIAL, "--set", "simulation.duration=100", "-q", "--no-plot", "--out", str(tmp_path / "long"),
                     preexec_fn=limited)
    lines = long.stderr.strip().splitlines()
    assert long.returncode == 2 and len(lines) == 1 and "ulimit -v" in lines[0] and "MemoryError" not in long.stderr, long.stderr
    assert not (tmp_path / "long").exists()
    short = _micbench("run", SPATIAL, "--set", "simulation.duration=0.5", "-q", "--out", str(tmp_path / "short"), preexec_fn=limited)
    assert short.returncode == 0, short.stderr


def test_the_bound_names_what_limits_it():
    bound, why = memory_bound(2**60)
    assert why in ("the memory this machine has available now", "the address space ulimit -v leaves this process")
    assert memory_bound(2**20) == (2**20, "the memory budget (--max-memory)")
