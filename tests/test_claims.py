"""The paper's claims, tested on the scenario library: the direction physics gives.

Where physics contradicts the paper, the test asserts what is true and the
README's "what we found" says so with the numbers. The yardstick is the
impedance residual at the object, |M_d edd + K_d ed + K_p e + F_c| (RMS):
how far the object is from the behaviour every controller is asked for.
"""

from functools import lru_cache

import pytest

from micbench.analysis.metrics import compute_metrics
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

pytestmark = pytest.mark.paper


@lru_cache(maxsize=None)
def run(path, controller, *overrides):
    r = simulate(load_scenario(f"scenarios/{path}", list(overrides)), controller)
    return r.status, compute_metrics(r)


def res(path, controller, *overrides):
    status, m = run(path, controller, *overrides)
    assert status == "ok"
    return m


def test_massive_object_ic_is_worse_once_the_estimate_is_fit_for_the_object():
    # paper: IC "yields unacceptable results when the object is massive"
    ic, mic = res("massive_object.yaml", "ic", "estimator.type=exact"), res("massive_object.yaml", "mic", "estimator.type=exact")
    assert ic["impedance_residual_rms_object"] > 5 * mic["impedance_residual_rms_object"]
    assert ic["rms_error_theta"] > 10 * mic["rms_error_theta"]


def test_massive_object_mic_chatters_with_the_papers_estimator():
    # what physics adds: with Eq. 14b at 10 ms and m / M_d - 1 = 2 > 1 the sampled loop is unstable
    # at the Nyquist frequency (docs/control-laws.md, caution 1); the torque limits hold it, so it does not diverge
    ic, mic = res("massive_object.yaml", "ic"), res("massive_object.yaml", "mic")
    assert mic["control_effort"] > 10 * ic["control_effort"]
    assert mic["estimate_error_rms"] > 100.0  # N, against 2.5 N on impact.yaml
    assert mic["impedance_residual_rms_object"] > 5 * ic["impedance_residual_rms_object"]


def test_fast_trajectory_ic_is_worse():
    # paper: IC is unacceptable "when it experiences large accelerations"
    ic, mic = res("fast_trajectory.yaml", "ic"), res("fast_trajectory.yaml", "mic")
    assert ic["impedance_residual_rms_object"] > 1.4 * mic["impedance_residual_rms_object"]
    assert ic["rms_error_theta"] > 2 * mic["rms_error_theta"]


SOFT = "object.flexible.bushings.0.stiffness=[500.0, 500.0, 10.0]"


def test_flexibility_does_not_make_oic_worse_relative_to_mic_here():
    # paper: "the more flexible the object is, the worse the performance of the OIC will be";
    # here (M_d = 10 kg well above each 1.5 kg half) softening the bushing 40x does not widen OIC's gap to MIC
    def ratio(*ov):
        return (res("flexible_object.yaml", "oic", *ov)["impedance_residual_rms_object"]
                / res("flexible_object.yaml", "mic", *ov)["impedance_residual_rms_object"])

    stiff, soft = ratio(), ratio(SOFT)
    assert stiff < 1.1 and soft <= stiff


def test_mic_is_not_the_smoothest_through_impact():
    # paper: MIC's response "is smooth, even in the occurrence of an impact"; its object is the
    # steadiest (least rotation), but its torques vary the most after impact (the estimate's
    # transient enters every block through U_fc)
    ic, oic, mic = (res("impact.yaml", c) for c in ("ic", "oic", "mic"))
    assert mic["peak_error_theta"] < min(ic["peak_error_theta"], oic["peak_error_theta"])
    assert mic["torque_variation_after_impact"] > max(ic["torque_variation_after_impact"], oic["torque_variation_after_impact"])


def test_on_a_free_flying_base_mic_lets_the_base_yield():
    # MIC gives the base the object's impedance, contact force term included (Eq. 18): the base moves
    # under the impact and the object turns more than under OIC, for the same contact force
    oic, mic = res("free_flyer_impact.yaml", "oic"), res("free_flyer_impact.yaml", "mic")
    assert mic["final_contact_force_x"] == pytest.approx(oic["final_contact_force_x"], rel=0.01)
    assert mic["peak_error_theta"] > 2 * oic["peak_error_theta"]
