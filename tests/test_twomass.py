"""The two-mass flexible object of docs/control-laws.md: boundaries, remedies, sampling and the measurement point."""

import math

import numpy as np
import pytest

from micbench.analysis.twomass import ILL_POSED, stability_boundary, two_mass_model, two_mass_report, two_mass_sweep, two_mass_system
from micbench.errors import ScenarioError

pytestmark = pytest.mark.physics

SAMPLED_FD = ["period=0.001", "acceleration=finite_difference"]  # 1 kHz, Eq. 14b at 10 ms, held force
NEARLY_RIGID = ["m1=2.999", "m2=0.001", "b=5"]  # same m = 3 kg, (almost) no far mass


def boundaries(sweep, sets):
    table = two_mass_sweep([sweep], sets)
    return stability_boundary(table, sweep.partition("=")[0])


def test_oic_polynomial_is_the_derived_one():
    # docs/control-laws.md: (M_d - m2) m2 s^4 + K_d m2 s^3 + (K_p m2 + M_d k) s^2 + K_d k s + K_p k   (b = 0)
    p = two_mass_model(["controller=oic", "M_d=4", "m2=1.2", "m1=0.7", "k=3000", "K_d=50", "K_p=80"])
    sys, _ = two_mass_system(p)
    ours = np.poly(np.asarray(sys.A))
    M_d, m2, k, K_d, K_p = 4.0, 1.2, 3000.0, 50.0, 80.0
    derived = np.array([(M_d - m2) * m2, K_d * m2, K_p * m2 + M_d * k, K_d * k, K_p * k])
    np.testing.assert_allclose(ours, derived / derived[0], rtol=1e-9)


@pytest.mark.parametrize("m1, m2", [(1.5, 1.5), (1.0, 2.0), (2.5, 0.5)])
def test_oic_boundary_is_at_the_far_mass_with_an_ideal_estimate(m1, m2):
    step = 0.05
    found = boundaries("M_d=0.05:4:80", ["controller=oic", f"m1={m1}", f"m2={m2}"])
    assert len(found) == 1
    lo, hi, below, above = found[0]
    assert (below, above) == ("unstable", "stable")
    assert lo - 1e-9 <= m2 <= hi + 1e-9 and hi - lo <= 2 * step + 1e-9  # hi - lo spans the ill-posed point itself


def test_exactly_on_the_boundary_the_loop_is_ill_posed():
    table = two_mass_sweep(["M_d=1:2:3"], ["controller=oic"])
    assert list(table["verdict"]) == ["unstable", ILL_POSED, "stable"]


def test_the_low_pass_filter_moves_the_boundary_down_as_the_cut_off_drops():
    found = {}
    for cutoff in (400, 200, 100, 50):
        (lo, hi, below, above), = boundaries("M_d=0.0125:2:160", ["controller=oic", f"cutoff={cutoff}"])
        assert (below, above) == ("unstable", "stable")
        found[cutoff] = hi
    assert found[400] > found[200] > found[100] > found[50]
    assert found[400] < 1.5  # below the unfiltered boundary M_d = m2
    # and at 20 Hz the boundary has gone below 0.0125 kg
    assert boundaries("M_d=0.0125:2:160", ["controller=oic", "cutoff=20"]) == []


def test_the_sampled_lower_boundary_is_a_sampling_effect():
    # the flexible object and a nearly rigid one of the same mass lose stability at the same M_d,
    # m / 2 = 1.5 kg: the held-force feedthrough with gain (m / M_d - 1) at the Nyquist frequency
    flexible = boundaries("M_d=0.25:4:16", ["controller=oic"] + SAMPLED_FD)
    rigid = boundaries("M_d=0.25:4:16", ["controller=oic"] + SAMPLED_FD + NEARLY_RIGID)
    assert flexible[0][:2] == rigid[0][:2] == (1.5, 1.75)
    assert flexible[0][2:] == rigid[0][2:] == ("unstable", "stable")


@pytest.mark.parametrize("m_e", [0.0, 1.0, 3.0, 10.0, 30.0])
def test_the_sampling_boundary_follows_the_end_effector_inertia(m_e):
    # A rigid mass M = m_e + m under an alternating held command (-1)^k U: the sampled position does
    # not alternate, the 10 ms second difference sees nothing, the velocity alternates with -U T / (2 M),
    # and F_e = (m / M) u_(k-1). The loop gain at z = -1 is K_d T / (2 M_d) + (M / M_d - 1) m / M,
    # which is 1 at M_d = (m + K_d T / 2) M / (M + m)  (m / 2 for m_e = 0 and T -> 0).
    m, K_d, T = 3.0, 300.0, 1e-3
    M = m_e + m
    predicted = (m + K_d * T / 2) * M / (M + m)
    (lo, hi, below, above), = [b for b in boundaries("M_d=0.25:4:16", ["controller=oic", f"m_e={m_e}"] + SAMPLED_FD + NEARLY_RIGID)
                               if b[2] == "unstable"]
    assert lo <= predicted <= hi


def test_the_nyquist_pole_of_the_sampled_loop():
    # below the boundary the dominant pole is real and negative (alternating, period 2 T)
    rep = two_mass_report(two_mass_model(["controller=oic", "M_d=1.0"] + SAMPLED_FD + NEARLY_RIGID))
    assert rep.verdict == "unstable"
    top = rep.modes[0]
    assert top.pole.real < -1 and abs(top.pole.imag) < 1e-9
    # beyond the z = -1 loop gain |m / M_d - 1| + K_d T / (2 M_d) = 2.15 (the pole moves as z leaves -1)
    assert 2.15 <= top.magnitude < 2.3


def test_sampled_finite_difference_has_an_upper_boundary_without_end_effector_inertia():
    # with m_e = 0 the 10 ms second difference also fails for large M_d (an estimator-delay effect,
    # present for the nearly rigid object too); an end-effector inertia removes it
    flexible = boundaries("M_d=0.5:30:60", ["controller=oic"] + SAMPLED_FD)
    rigid = boundaries("M_d=0.5:30:60", ["controller=oic"] + SAMPLED_FD + NEARLY_RIGID)
    assert [b[2:] for b in flexible] == [b[2:] for b in rigid] == [("unstable", "stable"), ("stable", "unstable")]
    assert 6.0 <= flexible[1][0] <= 7.0 and 9.0 <= rigid[1][0] <= 9.5
    heavy_ee = boundaries("M_d=0.5:30:60", ["controller=oic", "m_e=3"] + SAMPLED_FD)
    assert [b[2:] for b in heavy_ee] == [("unstable", "stable")]


def test_measured_at_the_centre_of_mass_the_flexible_mode_is_marginal():
    # Fc_hat = m xdd_cm - F_e = 0 exactly: nothing OIC measures sees the mode
    for law in ("oic", "mic"):
        rep = two_mass_report(two_mass_model([f"controller={law}", "measured=cm"]))
        assert rep.verdict == "marginal"
        assert abs(rep.least_damped.frequency - math.sqrt(2e4 * (1 / 1.5 + 1 / 1.5))) < 1e-6
    # MIC with an end-effector inertia: still marginal, the mode (m_e + m1) x1 + m2 x2 = 0 in which
    # its end-effector term and its object term cancel exactly; OIC feeds it back and goes unstable
    mic = two_mass_report(two_mass_model(["controller=mic", "measured=cm", "m_e=0.5"]))
    oic = two_mass_report(two_mass_model(["controller=oic", "measured=cm", "m_e=0.5"]))
    assert mic.verdict == "marginal" and oic.verdict == "unstable"
    assert abs(mic.least_damped.frequency - math.sqrt(2e4 * (1 / 2.0 + 1 / 1.5))) < 1e-6
    # physical damping in the object makes both stable
    for law in ("oic", "mic"):
        assert two_mass_report(two_mass_model([f"controller={law}", "measured=cm", "b=5"])).verdict == "stable"


def test_measured_at_the_grasp_mic_and_oic_are_one_law():
    for sets in ([], SAMPLED_FD, ["m_e=2"] + SAMPLED_FD):
        a = np.asarray(two_mass_system(two_mass_model(["controller=oic"] + sets))[0].A)
        b = np.asarray(two_mass_system(two_mass_model(["controller=mic"] + sets))[0].A)
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_ic_is_stable_for_every_desired_mass_and_needs_an_end_effector_inertia():
    table = two_mass_sweep(["M_d=0.25:20:12"], ["controller=ic", "m_e=0.5"])
    assert set(table["verdict"]) == {"stable"}
    with pytest.raises(ScenarioError, match="algebraic loop"):
        two_mass_report(two_mass_model(["controller=ic"]))


def _simulate_sampled(p, x1_0, samples, substeps=20):
    """An independent sampled simulation: RK4 substeps, Eq. 14b from a list of past positions, held force."""
    m = p.m1 + p.m2

    def rates(s, u):
        x1, v1, x2, v2 = s
        spring = p.k * (x2 - x1) + p.b * (v2 - v1)
        return np.array([v1, (u + spring) / (p.m_e + p.m1), v2, -spring / p.m2])

    s = np.array([x1_0, 0.0, x1_0, 0.0])
    n = int(round(p.dt / p.period))
    history = [s[0]] * (2 * n)  # measured at the grasp; at rest before t = 0
    u_held = 0.0
    out = []
    for _ in range(samples):
        a1 = rates(s, u_held)[1]
        F_e = p.m1 * a1 - (p.k * (s[2] - s[0]) + p.b * (s[3] - s[1]))
        xdd_hat = (s[0] - 2 * history[n - 1] + history[2 * n - 1]) / p.dt**2
        fc = m * xdd_hat - F_e
        a = (-p.K_d * s[1] - p.K_p * s[0] + fc) / p.M_d
        u = (p.m_e + m) * a - fc
        history = [s[0]] + history[:-1]
        h = p.period / substeps
        for _ in range(substeps):
            k1 = rates(s, u)
            k2 = rates(s + h / 2 * k1, u)
            k3 = rates(s + h / 2 * k2, u)
            k4 = rates(s + h * k3, u)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        u_held = u
        out.append(np.abs(s).max())
    return np.array(out)


@pytest.mark.parametrize("M_d", [1.0, 3.0])
def test_sampled_model_agrees_with_an_independent_simulation(M_d):
    p = two_mass_model(["controller=oic", f"M_d={M_d}", "b=5"] + SAMPLED_FD)
    rep = two_mass_report(p)
    if rep.verdict == "unstable":  # growth per sample over the last 50 of 300 samples
        peak = _simulate_sampled(p, 1e-3, 300)
        rate = math.log(peak[-1] / peak[-51]) / 50
        assert abs(rate - math.log(rep.spectral_radius)) < 0.02 * abs(math.log(rep.spectral_radius))
    else:
        peak = _simulate_sampled(p, 1e-3, 3000)
        assert rep.verdict == "stable" and peak[-1] < peak[0]
        # decay at the slowest mode's rate over the last second
        rate = math.log(peak[-1] / peak[-1001]) / 1.0
        assert abs(rate + rep.slowest.rate) < 0.05 * rep.slowest.rate


def test_two_mass_cli(tmp_path):
    from micbench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["stability", "--model", "two-mass", "--sweep", "M_d=1:2:11", "--out", str(tmp_path)])
    assert exc.value.code in (0, None)
    csv = (tmp_path / "sweep.csv").read_text()
    assert csv.splitlines()[0] == "M_d,spectral_abscissa,verdict"
    for bad in (["--set", "mm=3"], ["--set", "acceleration=finite_difference"], ["--controller", "jt_pd"],
                ["scenarios/impact.yaml"]):
        with pytest.raises(SystemExit) as exc:
            main(["stability", "--model", "two-mass"] + bad)
        assert exc.value.code == 2
