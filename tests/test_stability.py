"""Linearisation of the sampled closed loop, checked against the nonlinear map."""

import numpy as np
import pytest

from micbench.analysis.stability import closed_loop, linearize, stability_report
from micbench.scenario.loading import load_scenario

pytestmark = pytest.mark.physics

REST = [0.3959278579829388, 0.42737988023382977, 0.0]  # impact.yaml's initial object pose
UNSAT = [f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1)]


@pytest.fixture(scope="module")
def stable():
    loop = closed_loop(load_scenario("scenarios/impact.yaml"), "mic", at=8.0)
    sys, T = linearize(loop)
    return loop, sys, T, stability_report(sys, T, loop)


@pytest.fixture(scope="module")
def unstable():
    # massive object, the paper's 10 ms estimator: the Nyquist instability of docs/control-laws.md (caution 1) (m / M_d - 1 = 2)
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
    from micbench.analysis.stability import stability_sweep
    from micbench.output.figures import plot_stability_map
    from micbench.scenario.overrides import parse_sweep

    ov = [f"trajectory.start={REST}", f"trajectory.final={REST}", "walls=[]"] + UNSAT
    table = stability_sweep("scenarios/massive_object.yaml", "mic", ["impedance.M_d[3]=10:25:2", "object.mass=20:30:2"], at=0.0,
                            overrides=ov)
    assert len(table) == 4 and set(table.columns) == {"impedance.M_d", "object.mass", "spectral_radius", "verdict"}
    fig = plot_stability_map(table, ["impedance.M_d", "object.mass"])
    assert fig.axes
    key, values, template = parse_sweep("impedance.K_p[3]=1:2:3")
    assert key == "impedance.K_p" and list(values) == [1.0, 1.5, 2.0] and template(1.5) == "impedance.K_p=[1.5, 1.5, 1.5]"


def test_equilibrium_solver_finds_a_fixed_point_of_the_sample_map(stable):
    import copy

    from micbench.analysis.stability import equilibrium

    loop = copy.copy(stable[0])  # shares the plant and controller; its own z0
    start = loop.z0.copy()
    before = np.max(np.abs(loop.step(start) - start) / loop.scales)
    residual = equilibrium(loop)
    after = np.max(np.abs(loop.step(loop.z0) - loop.z0) / loop.scales)
    assert residual < 1e-9 and after == pytest.approx(residual)
    assert before > 1e3 * after  # at t = 8 s the run is still settling: not a fixed point yet
    q, v, _, _ = loop.split(loop.z0)
    assert np.max(np.abs(loop.plant.constraint_residual(q))) < 1e-12
    assert np.max(np.abs(loop.plant.prepare(q, v)[1] @ v)) < 1e-12
    rep = stability_report(*linearize(loop), loop)
    assert rep.verdict == "stable" and abs(rep.slowest.rate - stable[3].slowest.rate) < 0.01


def test_continuous_model_matches_the_sampled_one_for_a_memoryless_controller():
    from micbench.analysis.stability import linearize_continuous
    from micbench.errors import ControllerError

    loop = closed_loop(load_scenario("scenarios/rigid_impact.yaml", ["estimator.type=exact"]), "mic", at=2.0)
    sys_c, T_c = linearize_continuous(loop)
    assert sys_c.dt == 0 and T_c.shape[0] == 2 * loop.nq
    cont = stability_report(sys_c, T_c, loop)
    disc = stability_report(*linearize(loop), loop)
    assert cont.continuous and cont.verdict == disc.verdict == "stable"
    # the slow impedance poles: s = ln(z) / T within 0.1 %; every continuous pole has a sampled twin within 5 %
    s_c = np.linalg.eigvals(np.asarray(sys_c.A))
    z = np.linalg.eigvals(np.asarray(linearize(loop)[0].A))
    s_d = np.log(z[np.abs(z) > 1e-6].astype(complex)) / loop.period
    for s in s_c:
        nearest = np.min(np.abs(s_d - s))
        assert nearest < (1e-3 if abs(s) < 1 else 0.05) * abs(s)
    with pytest.raises(ControllerError, match="sampled memory"):
        linearize_continuous(closed_loop(load_scenario("scenarios/rigid_impact.yaml"), "mic", at=0.0))


def test_stability_command_notes_saturation_and_prints_the_continuous_model(capsys):
    from micbench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["stability", "scenarios/impact.yaml", "--at", "0", "--poles", "2"])
    assert exc.value.code == 0
    assert "commands are at their actuator limits at the operating point" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["stability", "scenarios/rigid_impact.yaml", "--at", "0.5", "--set", "estimator.type=exact", "--continuous"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "continuous time" in out and "dt = 0.001 s" in out
    with pytest.raises(SystemExit) as exc:  # a sampled estimator has no continuous form: one line, exit 2
        main(["stability", "scenarios/rigid_impact.yaml", "--at", "0", "--continuous"])
    assert exc.value.code == 2


def test_flexible_object_changes_verdict_along_M_d_at_the_sampling_boundary():
    # full planar loop, OIC, Eq. 14b at 10 ms, each M_d at its equilibrium from the paper-gain run's state:
    # unstable at 1.70 kg through a real pole beyond z = -1 (the Nyquist feedthrough), stable at 1.75 kg
    from micbench.analysis.stability import ClosedLoop, equilibrium

    nominal = closed_loop(load_scenario("scenarios/flexible_object.yaml"), "oic", at=10.0)
    q, v, s, u = nominal.split(nominal.z0)
    start = {"t": nominal.t0, "q": q, "v": v, "controller_state": s, "u_held": u}
    verdicts = {}
    for M_d in (1.70, 1.75):
        loop = ClosedLoop(load_scenario("scenarios/flexible_object.yaml", [f"impedance.M_d={[M_d] * 3}"]), "oic",
                          loop_state=start)
        assert equilibrium(loop) < 1e-9
        rep = stability_report(*linearize(loop), loop)
        verdicts[M_d] = rep.verdict
        if rep.verdict == "unstable":
            assert rep.modes[0].pole.real < -1 and abs(rep.modes[0].pole.imag) < 1e-9
    assert verdicts == {1.70: "unstable", 1.75: "stable"}


def test_a_sensor_delay_is_loop_state_and_costs_damping():
    # sensor_noise.yaml: a 2 ms delay on every measurement; the delay line is part of z, so the map stays exact
    delayed = closed_loop(load_scenario("scenarios/sensor_noise.yaml"), "mic", at=8.0)
    prompt = closed_loop(load_scenario("scenarios/sensor_noise.yaml", ["sensors.delay=0"]), "mic", at=8.0)
    assert delayed.nd > 0 and prompt.nd == 0
    sys, T = linearize(delayed)
    rep, rep0 = stability_report(sys, T, delayed), stability_report(*linearize(prompt), prompt)
    assert rep.verdict == rep0.verdict == "stable"
    assert rep.least_damped.damping < 0.9 * rep0.least_damped.damping  # the RCC mode: 0.095 against 0.126
    d = T @ np.random.default_rng(0).standard_normal(T.shape[1]) * 1e-7
    predicted = np.asarray(sys.A) @ (T.T @ d)
    actual = T.T @ (delayed.step(delayed.z0 + d) - delayed.step(delayed.z0))
    assert np.linalg.norm(actual - predicted) < 1e-4 * np.linalg.norm(actual)
