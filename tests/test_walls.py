"""The stable range of walls (issue 25, item 5): the largest wall stiffness per damping whose in-contact equilibrium is
stable, on the paper's impact scenario."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from micbench.analysis.zwidth import stable_wall_range

pytestmark = pytest.mark.physics

IMPACT = "scenarios/impact.yaml"


@pytest.fixture(scope="module")
def ranges():
    return {c: stable_wall_range(IMPACT, c, damping=[0.0, 300.0], stiffness=(1e5, 1e8), points=4, refine=6)
            for c in ("mic", "ic")}


def test_the_boundary_found_is_between_a_stable_and_an_unstable_equilibrium(ranges):
    for controller, result in ranges.items():
        for b, k_max in result.limits:
            assert np.isfinite(k_max), (controller, b)
            rows = result.grid[result.grid["damping"] == b]
            stable = rows[rows["verdict"] == "stable"]["stiffness"]
            above = rows[(rows["verdict"] != "stable") & (rows["stiffness"] > k_max)]["stiffness"]
            assert k_max in set(stable) and (stable <= k_max).all()
            # the bisection closes in to a factor 10 ** (1 / 64): 6 halvings of the decade between two grid points
            assert above.min() / k_max < 10 ** (1 / 2**6) * 1.0001, (controller, b)


def test_the_papers_wall_is_inside_and_ic_takes_stiffer_walls_than_mic(ranges):
    mic, ic = (dict(ranges[c].limits) for c in ("mic", "ic"))
    assert ranges["mic"].nominal_stiffness == 1e5 and ranges["mic"].nominal_stable()
    # measured: MIC 4.0e6 N/m without wall damping, 6.7e6 with 300 N s/m; IC 2.0e7 both
    assert 1e6 < mic[0.0] < 1e7 and mic[300.0] > 1.3 * mic[0.0]
    assert ic[0.0] > 3 * mic[0.0]


def test_walls_command_writes_its_files_and_refuses_bad_input(tmp_path):
    cli = [sys.executable, "-m", "micbench.cli", "walls", "impact"]
    out = tmp_path / "w"
    p = subprocess.run(cli + ["--damping", "0", "--stiffness", "1e5:1e7", "--points", "3", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["map_mic.png", "walls.csv", "walls.md"]
    assert "largest stable stiffness" in (out / "walls.md").read_text()
    for args, words in ((["--stiffness", "5"], "--stiffness"), (["--damping", "-1"], "--damping"), (["--wall", "3"], "--wall")):
        p = subprocess.run(cli + args + ["--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=300)
        assert p.returncode == 2 and words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
