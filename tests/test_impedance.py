"""The closed loop's ports, the impedance each controller renders at the object, and the port's passivity (issue 25).

Closed forms: with rigid grasps, an exact model and the exact contact-force
estimate, OIC and MIC make the object obey M_d e'' + K_d e' + K_p e = -f
along x and y, so the rendered compliance is the target's; IC renders its
two end-effector impedances in parallel (2 K_p at dc); the target itself,
driven through a zero-order hold, is passive; a loop with a large
measurement delay is not.
"""

from __future__ import annotations

import subprocess
import sys

import control
import numpy as np
import pytest

from micbench.analysis.impedance import port_admittance, port_compliance, rendered_impedance, target_compliance
from micbench.analysis.passivity import port_passivity
from micbench.analysis.stability import closed_loop, equilibrium, linearize, state_matrix
from micbench.scenario.loading import load_scenario

pytestmark = pytest.mark.physics

RIGID = "scenarios/rigid_impact.yaml"
UNSAT = [f"arms.{a}.links.{k}.torque_limit=1e7" for a in (0, 1) for k in (0, 1, 2)]  # (no command at its limit: a linear loop)
K_P = 100.0  # rigid_impact's K_p, every row


def _loop(controller, extra=(), path=RIGID):
    """The loop at the free-motion equilibrium of rigid_impact (no wall), the desired motion frozen at 9 s."""
    loop = closed_loop(load_scenario(path, ["walls=[]", *UNSAT, *extra]), controller, at=9.0)
    equilibrium(loop)
    return loop


@pytest.fixture(scope="module")
def analysed():
    """``{case: (loop, sys, RenderedImpedance)}`` for the cases the tests compare."""
    cases = {"mic": ("mic", ["estimator.type=exact"]), "oic": ("oic", ["estimator.type=exact"]),
             "ic": ("ic", ["estimator.type=exact"]), "mic_14b": ("mic", []),
             "mic_delay": ("mic", ["estimator.type=exact", "sensors.delay=0.005"])}
    out = {}
    for name, (controller, extra) in cases.items():
        loop = _loop(controller, extra)
        sys_d, _ = linearize(loop, port="object")
        out[name] = loop, sys_d, rendered_impedance(loop, sys_d)
    return out


def test_the_linearised_loop_has_named_ports_that_python_control_takes_as_they_are(analysed):
    loop, sys_d, _ = analysed["mic"]
    assert isinstance(sys_d, control.StateSpace) and sys_d.dt == pytest.approx(loop.period)
    assert sys_d.input_labels == ["object_f_x", "object_f_y", "object_n"]
    assert sys_d.output_labels[:6] == ["object_x", "object_y", "object_theta", "object_v_x", "object_v_y", "object_omega"]
    assert sys_d.output_labels[6:12] == ["tau_1_1", "tau_1_2", "tau_1_3", "tau_2_1", "tau_2_2", "tau_2_3"]
    assert sys_d.output_labels[12:] == ["f_c_x", "f_c_y", "f_c_n"]
    # the same A as the model without ports; B, C, D filled in
    A, _ = state_matrix(loop)
    np.testing.assert_array_equal(np.asarray(sys_d.A), A)
    assert np.abs(sys_d.B).max() > 0 and np.abs(sys_d.C).max() > 0
    # a wrench on the object is contact: the contact force the sensors read is it (D = I), the port's pose has no
    # direct feedthrough, the commands do (the controller reads the wrench at once)
    D = np.asarray(sys_d.D)
    np.testing.assert_allclose(D[12:], np.eye(3), atol=1e-6)
    assert not D[:6].any() and np.abs(D[6:12]).max() > 1e-3
    # python-control's own functions on the labelled model
    siso = sys_d[["object_x"], ["object_f_x"]]
    response = control.frequency_response(siso, np.array([0.1, 1.0, 10.0]))
    assert response.magnitude.shape == (3,)
    gm, pm, *_ = control.stability_margins(siso)
    assert np.isfinite(pm) or np.isinf(pm)
    assert port_compliance(sys_d, "object").output_labels == ["object_x", "object_y", "object_theta"]


def test_the_port_input_pushes_where_it_says():
    """A force on the object moves the object's port along it at once (B), and an end-effector's port exists on each
    arm; no port on a fixed base."""
    loop = _loop("oic", ["estimator.type=exact"])
    assert loop.ports == ("object", "ee1", "ee2")
    A, B, C, D, T = __import__("micbench.analysis.stability", fromlist=["port_matrices"]).port_matrices(loop, "object")
    # one sample after a held force along x the object moves along +x, and not along y (the first order of both)
    step = C[:3] @ (A @ B)
    assert step[0, 0] > 0 and abs(step[1, 0]) < 1e-6 * step[0, 0]
    with pytest.raises(Exception, match="no port 'base'"):
        linearize(loop, port="base")


def test_oic_and_mic_render_the_target_compliance_at_the_object_with_an_exact_estimate(analysed):
    for name in ("oic", "mic"):
        r = analysed[name][2]
        low = r.frequency <= 1.0  # (a thousandth of the control rate)
        err = np.abs(r.achieved / r.target - 1.0)
        assert err[:2, low].max() < 0.01, name  # x and y: within 1 %
        assert abs(abs(r.achieved[0, 0]) * K_P - abs(r.target[0, 0]) * K_P) < 1e-6
    # OIC renders the rotation's too; MIC's end-effector impedances add stiffness to it (the grasps' lever arms):
    # the object turns about half as far as its target says (a finding, reported in the README)
    oic, mic = analysed["oic"][2], analysed["mic"][2]
    assert np.abs(oic.achieved[2, oic.frequency <= 1.0] / oic.target[2, oic.frequency <= 1.0] - 1).max() < 0.01
    assert abs(mic.achieved[2, 0]) < 0.7 * abs(mic.target[2, 0])


def test_ic_renders_its_two_end_effector_impedances_in_parallel(analysed):
    r = analysed["ic"][2]
    # at dc two springs K_p hold the object: compliance 1 / (2 K_p), against the target's 1 / K_p
    dc = control.dcgain(port_compliance(analysed["ic"][1], "object"))
    assert dc[0, 0] == pytest.approx(1 / (2 * K_P), rel=1e-3) and dc[1, 1] == pytest.approx(1 / (2 * K_P), rel=1e-3)
    assert np.isnan(r.holds_to(0.01)[:2]).all()  # not within 1 % anywhere


def test_the_paper_estimator_shrinks_the_band_where_mic_holds_its_target(analysed):
    exact, paper = analysed["mic"][2].holds_to(0.01), analysed["mic_14b"][2].holds_to(0.01)
    assert np.all(paper[:2] < 0.75 * exact[:2])  # measured: 2.2-2.4 Hz against 4.1 Hz
    assert np.all(paper[:2] > 0.1)


def test_the_target_impedance_through_a_hold_is_passive_and_a_delayed_loop_is_not(analysed):
    # the target, discretised by a zero-order hold, as a port: its displacement's increment per period is exactly the
    # work a held wrench does, so a passive continuous impedance stays passive
    dt = 1e-3
    tf = target_compliance([10.0], [300.0], [100.0], dt)[0]
    target = control.ss(tf)
    target = control.ss(target.A, target.B, target.C, target.D, dt=dt, inputs=["p_f_x"], outputs=["p_x"], name="target")
    result = port_passivity(port_admittance(target, "p"), rtol=1e-9)
    assert result.passive
    # OIC with an exact estimate is passive at the object; a 5 ms measurement delay makes MIC give energy back from
    # tens of hertz up
    assert port_passivity(port_admittance(analysed["oic"][1], "object"), rtol=1e-6).passive
    delayed = port_passivity(port_admittance(analysed["mic_delay"][1], "object"), rtol=1e-6)
    assert not delayed.passive
    lowest = min(lo for lo, _ in delayed.failing_bands) / (2 * np.pi)
    assert 1.0 < lowest < 100.0


def test_the_table_reports_the_band_and_the_crossings(analysed):
    r = analysed["mic_14b"][2]
    table = r.table()
    assert list(table["coordinate"]) == ["x", "y", "theta"]
    first = table["|mag| error > 10% from (Hz)"]
    # Eq. 14b: the magnitude passes 10 % between a few and a hundred hertz; the table's band is 0.01 Hz to Nyquist / 10
    assert 3.0 < first[0] < 100.0 and r.band == (0.01, 50.0)
    assert "rigid_impact" in r.to_markdown() and "| x " in r.to_markdown()


def test_impedance_command_writes_its_files_and_refuses_bad_input_in_one_line(tmp_path):
    cli = [sys.executable, "-m", "micbench.cli"]
    out = tmp_path / "imp"
    p = subprocess.run(cli + ["impedance", "rigid_impact", "--controller", "oic", "--set", "walls=[]", "--set",
                              "estimator.type=exact", "--set", "simulation.duration=2", "--band", "0.1:20", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["bode.png", "impedance.csv", "impedance.md"]
    assert "passivity at the object port" in p.stdout and "band 0.1-20 Hz" in (out / "impedance.md").read_text()
    for args, words in ((["--port", "base"], "--port"), (["--band", "5"], "--band"), (["--band", "3:1"], "--band")):
        p = subprocess.run(cli + ["impedance", "rigid_impact", "--set", "simulation.duration=0.5", "--out", str(tmp_path / "x"),
                                  *args], capture_output=True, text=True, timeout=300)
        assert p.returncode == 2 and words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
