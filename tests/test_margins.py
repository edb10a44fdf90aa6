"""Margins of the loop broken at each actuator (issue 25, item 4), checked on the loop itself.

The broken loop closed again gives the whole loop's poles back; the gain
margin is where the real loop, its controller's command in that entry
scaled by k, loses stability (linearised independently, through the
controller); the delay margin is where python-control's own feedback of the
delayed loop does; the phase margin is never below the disk margin's phase.
"""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import control
import numpy as np
import pytest

from micbench.analysis.margins import actuator_loop, actuator_margins
from micbench.analysis.stability import ClosedLoop, loop_stability, state_matrix
from micbench.controllers import register
from micbench.controllers.mic import MultipleImpedanceController
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.physics

IMPACT = "scenarios/impact.yaml"


@register("test_margins_scaled_mic")
class ScaledMIC(MultipleImpedanceController):
    """MIC with one command entry's departure from ``NOMINAL`` scaled by ``SCALE`` (set before the loop is built): the
    loop gain the margin is of, at the operating point's own command (so no scaling pushes it into its limit)."""

    ACTUATOR, SCALE, NOMINAL = 0, 1.0, 0.0

    def step(self, t, m, state):
        u, state, info = super().step(t, m, state)
        u = np.array(u, float)
        u[self.ACTUATOR] = self.NOMINAL + self.SCALE * (u[self.ACTUATOR] - self.NOMINAL)
        return u, state, info


@pytest.fixture(scope="module")
def impact():
    """The MIC loop where the paper's run ends (in contact), its state, and its margins."""
    scn = load_scenario(IMPACT)
    state = simulate(scn, "mic").extras["loop_state"]
    loop = ClosedLoop(scn, "mic", loop_state=state)
    return scn, state, loop, actuator_margins(loop)


def test_closing_the_broken_loop_gives_the_whole_loop_back(impact):
    _, _, loop, _ = impact
    whole = state_matrix(loop)[0]  # (the same tangent basis as the broken loop's: the same coordinates)
    for i in range(loop.nu):
        L = actuator_loop(loop, i)
        closed = np.asarray(L.A) - np.asarray(L.B) @ np.asarray(L.C)  # v = u: negative feedback of L = -u / v
        # to the finite differences' accuracy (each about 1e-8 of the largest entry)
        np.testing.assert_allclose(closed, whole, rtol=0, atol=1e-6 * np.abs(whole).max())
        assert L.input_labels == [f"{L.output_labels[0]}_applied"] and L.dt == loop.period


def test_the_gain_margin_is_where_the_real_loop_goes_unstable(impact):
    scn, state, loop, report = impact
    checked = 0
    for i, m in enumerate(report.margins):
        if not math.isfinite(m.gain_margin_up):
            continue
        ScaledMIC.ACTUATOR, ScaledMIC.NOMINAL = i, float(loop.sample(loop.z0).u_cmd[i])
        verdicts = []
        for k in (0.98 * m.gain_margin_up, 1.02 * m.gain_margin_up):
            ScaledMIC.SCALE = k
            verdicts.append(loop_stability(ClosedLoop(scn, "test_margins_scaled_mic", loop_state=state)).verdict)
        assert verdicts == ["stable", "unstable"], (m.actuator, m.gain_margin_up, verdicts)
        checked += 1
    assert checked >= 2  # (impact: every actuator's margin is finite but one's)


def test_the_delay_margin_is_where_python_controls_feedback_of_the_delayed_loop_goes_unstable(impact):
    _, _, loop, report = impact
    finite = [(i, m) for i, m in enumerate(report.margins) if math.isfinite(m.delay_margin)]
    assert finite
    for i, m in finite:
        L = actuator_loop(loop, i)
        d = round(m.delay_margin / loop.period)

        def radius(samples):
            delayed = L * control.tf([1.0], [1.0] + [0.0] * samples, loop.period)
            return np.abs(control.feedback(delayed, 1).poles()).max()

        assert radius(d - 1) < 1.0 < radius(d), (m.actuator, d)


def test_the_phase_margin_is_never_below_what_the_disk_margin_guarantees(impact):
    _, _, _, report = impact
    for m in report.margins:
        assert m.disk_margin > 0 and m.phase_margin >= m.disk_phase_margin - 1e-6, m
    name, worst = report.worst("disk_margin")
    assert worst == min(m.disk_margin for m in report.margins) and name in {m.actuator for m in report.margins}


def test_an_unstable_loop_is_refused_and_the_command_prints_the_table(tmp_path):
    # massive object with the paper's estimator: the Nyquist instability of the control-law notes
    rest = [0.3959278579829388, 0.42737988023382977, 0.0]
    ov = [f"trajectory.start={rest}", f"trajectory.final={rest}", "walls=[]"] + [
        f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1)]
    unstable = ClosedLoop(load_scenario("scenarios/massive_object.yaml", ov), "mic")
    with pytest.raises(Exception, match="margins are measured on a stable one"):
        actuator_margins(unstable)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = subprocess.run([sys.executable, "-m", "micbench.cli", "stability", "impact", "--margins", "--set",
                            "simulation.duration=3"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "margins of the loop broken at each actuator" in p.stdout and "worst delay margin" in p.stdout
