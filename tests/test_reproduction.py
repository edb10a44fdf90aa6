"""Reproduction of the paper's Figure 4 (targets in docs/paper-scenario.md, "Figure 4 targets").

One run of ``scenarios/impact.yaml`` with MIC, shared by every test here.
"""

import numpy as np
import pytest

from micbench.analysis.metrics import IMPACT_WINDOW, compute_metrics
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.paper

SCENARIO = "scenarios/impact.yaml"


@pytest.fixture(scope="module")
def run():
    result = simulate(load_scenario(SCENARIO))
    assert result.status == "ok", result.message
    return result, compute_metrics(result)


def test_contact_at_about_one_second(run):
    _, m = run
    assert 0.9 <= m["first_contact_time"] <= 1.2


def test_fcy_stays_zero(run):
    r, _ = run
    assert np.max(np.abs(r.signals["fc_y"])) < 0.01


def test_ex_settles_at_the_blocked_distance(run):
    r, _ = run
    assert abs(r.signals["err_x"][-1] - 0.1) < 2e-3


def test_fcx_follows_the_closed_form(run):
    # steady contact under MIC: f_cx = -(M_d x''_des + k_d x'_des + k_p e_x) = -(10 + 190 exp(-t))
    r, _ = run
    t, fcx = r.signals["t"], r.signals["fc_x"]
    window = (t >= 4.0) & (t <= 10.0)
    closed = -(10.0 + 190.0 * np.exp(-t[window]))
    assert np.max(np.abs(fcx[window] - closed) / np.abs(closed)) < 0.02
    assert abs(fcx[-1] - (-10.0)) < 0.15


def test_ey_keeps_its_sign_and_decays(run):
    r, _ = run
    ey = r.signals["err_y"]
    assert ey[0] > 0 and np.all(ey > 0)
    assert abs(ey[-1]) < 0.05 * abs(ey[0])


def test_orientation_error_grows_and_returns(run):
    r, _ = run
    eth = r.signals["err_theta"]
    assert eth[0] == 0.0
    peak = np.max(np.abs(eth))
    assert peak > 1e-3
    assert abs(eth[-1]) < 0.1 * peak


def test_torques_saturate_at_start_and_around_contact(run):
    r, m = run
    t_contact = m["first_contact_time"]
    intervals = [iv for name in r.extras["tau_names"] for iv in m[f"saturation_intervals_{name}"]]
    assert any(start == 0.0 for start, _ in intervals), "no saturation at start-up"
    assert any(abs(start - t_contact) < 0.1 for start, _ in intervals), "no saturation around contact"


def test_estimate_matches_except_just_after_impact(run):
    r, m = run
    s = r.signals
    err = np.hypot(s["fc_x"] - s["fc_est_x"], s["fc_y"] - s["fc_est_y"])
    after = s["t"] > m["first_contact_time"] + 1.0
    assert np.max(err[after]) < 0.05  # N: the estimate matches once the impact transient is over
    # in the window the difference is noticeable but bounded (paper: ~10 %; Eq. 14b at 10 ms: somewhat more)
    assert 0.05 < m["estimate_error_relative_after_impact"] < 0.3
    assert IMPACT_WINDOW == 0.5


def test_pivot_drift_stays_tiny(run):
    _, m = run
    assert m["constraint_drift_max"] < 1e-6


def test_same_seed_same_numbers(run):
    r, m = run
    again = simulate(load_scenario(SCENARIO, ["simulation.duration=1.5"]))
    n = len(again.signals["t"])
    for key in ("err_x", "err_theta", "fc_x", "fc_est_x", "tau_2_2"):
        assert np.array_equal(again.signals[key], r.signals[key][:n])


def test_readme_reproduction_table_is_the_generated_one(run):
    from pathlib import Path

    from micbench.analysis.reproduction import reproduction_markdown

    r, m = run
    table = reproduction_markdown(r, m)
    assert "**no**" not in table
    readme = Path(__file__).resolve().parents[1].joinpath("README.md").read_text()
    assert table in readme, "README is stale: paste results/reproduction.md's table (micbench report)"
