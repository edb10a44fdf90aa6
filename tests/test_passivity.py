"""Passivity of a port admittance (micbench/analysis/passivity.py) on cases whose answer is known in closed form."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from micbench.analysis.passivity import passivity_grid, port_passivity

pytestmark = pytest.mark.unit

T = 1e-3  # the control period of the shipped scenarios (s)


def target_admittance(M_d=10.0, K_d=300.0, K_p=100.0):
    """The paper's target impedance as an admittance, velocity per force: s / (M_d s^2 + K_d s + K_p)."""
    return control.tf([1.0, 0.0], [M_d, K_d, K_p])


def test_the_target_impedance_is_passive_in_continuous_time_and_its_index_is_zero_at_dc():
    # Re Y(jw) = K_d w^2 / ((K_p - M_d w^2)^2 + (K_d w)^2) >= 0, zero only at w = 0 and w -> infinity
    r = port_passivity(target_admittance())
    assert r.passive and not r.failing_bands
    assert r.index == pytest.approx(0.0, abs=1e-12)
    w = r.omega[1:]
    expected = 300.0 * w**2 / ((100.0 - 10.0 * w**2) ** 2 + (300.0 * w) ** 2)
    np.testing.assert_allclose(r.min_eigenvalue[1:], expected, rtol=1e-9, atol=1e-15)


def test_tustin_keeps_it_passive_and_a_delay_of_a_few_samples_does_not():
    # the bilinear map takes the imaginary axis onto the unit circle, so a positive-real Y stays positive-real sampled;
    # a delay z^-d turns Re Y(e^{jwT}) e^{-jwdT} negative where wdT passes pi/2 against Y's own phase
    sampled = control.sample_system(target_admittance(), T, method="tustin")
    assert port_passivity(sampled).passive
    delayed = sampled * control.tf([1.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], T)  # z^-5
    r = port_passivity(delayed)
    assert not r.passive and r.index < 0
    low, high = r.failing_bands[0]
    # the first band where it fails starts where the phase of Y e^{-jw 5T} passes -90 degrees
    phase = np.angle(np.squeeze(control.frequency_response(delayed, r.omega).complex))
    first = r.omega[np.argmax(phase < -np.pi / 2)]
    assert low == pytest.approx(first, rel=0.02)
    assert high <= np.pi / T


def test_the_sampled_grid_ends_at_nyquist_and_the_continuous_one_spans_the_dynamics():
    g = passivity_grid(control.sample_system(target_admittance(), T, method="tustin"), points=100)
    assert g[0] == 0.0 and g[-1] == pytest.approx(np.pi / T) and np.all(np.diff(g) > 0)
    c = passivity_grid(target_admittance(), points=100)
    poles = np.abs(target_admittance().poles())
    assert c[1] <= 0.1 * poles.min() * 1.0000001 and c[-1] >= 10 * poles.max() * 0.9999999


def test_a_non_square_system_and_a_pole_on_the_axis_are_refused():
    with pytest.raises(ValueError, match="square"):
        port_passivity(control.ss(np.zeros((1, 1)), np.ones((1, 2)), np.ones((1, 1)), np.zeros((1, 2))))
    with pytest.raises(ValueError, match="infinite"):
        port_passivity(control.tf([1.0], [1.0, 0.0]), omega_limits=(0.1, 10))  # an integrator: a pole at w = 0


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.1, 100.0), b=st.floats(0.1, 100.0), c=st.floats(0.05, 100.0))
def test_first_order_admittances_against_their_closed_form(a, b, c):
    # b / (s + a): Re = a b / (a^2 + w^2) > 0 everywhere, index at the top of the grid; (s - c) / (s + a) has
    # Re = (w^2 - a c) / (a^2 + w^2), negative below w = sqrt(a c): not passive, index -c / a at w = 0
    r = port_passivity(control.tf([b], [1.0, a]))
    assert r.passive and r.index > 0
    assert r.index == pytest.approx(a * b / (a**2 + r.omega[-1] ** 2), rel=1e-9)
    r = port_passivity(control.tf([1.0, -c], [1.0, a]))
    assert not r.passive and r.index == pytest.approx(-c / a, rel=1e-9) and r.worst_frequency == 0.0
    low, high = r.failing_bands[0]
    assert low == 0.0 and high <= np.sqrt(a * c) * 1.0000001


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), coupling=st.floats(-50.0, 50.0))
def test_a_lossless_coupling_between_passive_ports_leaves_them_passive_and_the_index_unchanged(seed, coupling):
    # a skew-symmetric (gyroscopic) coupling adds nothing to the Hermitian part: the two-port's index is the smaller
    # of the two ports' own
    rng = np.random.default_rng(seed)
    M, D, K = rng.uniform(1, 20, 2), rng.uniform(1, 300, 2), rng.uniform(1, 500, 2)
    ports = [target_admittance(M[i], D[i], K[i]) for i in range(2)]
    skew = control.ss([], [], [], [[0.0, coupling], [-coupling, 0.0]])
    two_port = control.append(control.tf2ss(ports[0]), control.tf2ss(ports[1])) + skew
    alone = [port_passivity(p) for p in ports]
    both = port_passivity(two_port, omega_limits=(min(a.omega[1] for a in alone), max(a.omega[-1] for a in alone)))
    assert both.passive
    assert both.index == pytest.approx(0.0, abs=1e-9)  # (each port's Hermitian part vanishes at dc)
