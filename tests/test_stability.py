"""Linearisation of the sampled closed loop, checked against the nonlinear map."""

import numpy as np
import pytest

from micbench.scenario import load_scenario
from micbench.stability import closed_loop, linearize, stability_report

REST = [0.3959278579829388, 0.42737988023382977, 0.0]  # impact.yaml's initial object pose
UNSAT = [f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1)]


@pytest.fixture(scope="module")
def stable():
    loop = closed_loop(load_scenario("scenarios/impact.yaml"), "mic", at=8.0)
    sys, T = linearize(loop)
    return loop, sys, T, stability_report(sys, T, loop)


@pytest.fixture(scope="module")
def unstable():
    # massive object, the paper's 10 ms estimator: the Nyquist instability of controllers.md (m / M_d - 1 = 2)
    ov = [f"trajectory.start={REST}", f"trajectory.final={REST}", "walls=[]"] + UNSAT
    loop = closed_loop(load_scenario("scenarios/massive_object.yaml", ov), "mic", at=0.0)
    sys, T = linearize(loop)
    return loop, sys, T, stability_report(sys, T, loop)


def test_mic_on_impact_is_stable_with_the_impedance_slow_pole(stable):
    loop, sys, T, rep = stable
    assert rep.verdict == "stable"
    assert sys.dt == pytest.approx(1e-3)
    # the target impedance's slow root of M_d s^2 + K_d s + K_p (10, 300, 100): 0.3370 1/s
    slow = min(abs(np.roots([10.0, 300.0, 100.0])))
    assert rep.slowest.rate == pytest.approx(slow, rel=0.02)


def test_massive_object_is_unstable_at_the_nyquist_frequency(unstable):
    loop, sys, T, rep = unstable
    assert rep.verdict == "unstable"
    assert 1.5 < rep.spectral_radius < 3.0
    top = rep.modes[0]
    assert top.pole.real < 0 and top.frequency > 0.8 * np.pi / loop.period  # alternating sign: the Nyquist band


def test_constrained_directions_are_removed(stable):
    loop, sys, T, rep = stable
    q, v, _, _ = loop.split(loop.z0)
    Jc = loop.plant.prepare(q, v)[1]
    assert T.shape[1] == T.shape[0] - 2 * Jc.shape[0]
    assert np.abs(Jc @ T[:loop.nq]).max() < 1e-9  # no position-constraint violation in the basis


@pytest.mark.parametrize("case,steps", [("stable", 300), ("unstable", 8)])
def test_nonlinear_growth_agrees_with_the_dominant_pole(case, steps, request):
    loop, sys, T, rep = request.getfixturevalue(case)
    w, V = np.linalg.eig(np.asarray(sys.A))
    k = int(np.argmax(np.abs(w)))
    d = np.real(V[:, k]) if abs(w[k].imag) < 1e-12 else np.real(V[:, k] + V[:, k].conj())
    eps = 1e-6 / np.abs(T @ d).max()
    a, b = loop.z0.copy(), loop.z0 + eps * (T @ d)
    for _ in range(steps):
        a, b = loop.step(a), loop.step(b)
    growth = np.linalg.norm(T.T @ (b - a)) / np.linalg.norm(eps * d)
    assert growth == pytest.approx(abs(w[k]) ** steps, rel=0.05)


def test_sweep_finds_the_sampling_boundary_along_M_d(tmp_path):
    # massive object (30 kg), Eq. 14b at 10 ms: unstable at M_d = 10 kg, stable at 25 kg
    from micbench.cli import main

    ov = [f"trajectory.start={REST}", f"trajectory.final={REST}", "walls=[]"] + UNSAT
    args = ["stability", "scenarios/massive_object.yaml", "--at", "0", "--sweep", "impedance.M_d[3]=10:25:2", "--out", str(tmp_path)]
    for o in ov:
        args += ["--set", o]
    try:
        main(args)
    except SystemExit as exc:
        assert exc.code == 0
    import pandas as pd

    table = pd.read_csv(tmp_path / "sweep.csv")
    assert list(table["verdict"]) == ["unstable", "stable"]
    assert table["spectral_radius"].iloc[0] > 1.5 > 1.0 > table["spectral_radius"].iloc[1]


def test_two_key_sweep_draws_a_map(tmp_path):
    from micbench.stability import parse_sweep, plot_stability_map, stability_sweep

    ov = [f"trajectory.start={REST}", f"trajectory.final={REST}", "walls=[]"] + UNSAT
    table = stability_sweep("scenarios/massive_object.yaml", "mic", ["impedance.M_d[3]=10:25:2", "object.mass=20:30:2"], at=0.0,
                            overrides=ov)
    assert len(table) == 4 and set(table.columns) == {"impedance.M_d", "object.mass", "spectral_radius", "verdict"}
    fig = plot_stability_map(table, ["impedance.M_d", "object.mass"])
    assert fig.axes
    key, values, template = parse_sweep("impedance.K_p[3]=1:2:3")
    assert key == "impedance.K_p" and list(values) == [1.0, 1.5, 2.0] and template(1.5) == "impedance.K_p=[1.5, 1.5, 1.5]"
