"""The spatial plant, scenarios and controllers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from micbench.controllers.base import Controller
from micbench.errors import NumericalError, ScenarioError
from micbench.scenario.loading import load_scenario, scenario_from_dict
from micbench.scenario.robots import robots_missing
from micbench.sim.loop import simulate
from micbench.sim.steps import integrate_sample
from tests.robots_extra import NEEDS_ROBOTS, names_a_robot, scenario_params

pytestmark = pytest.mark.physics

SPATIAL = Path("scenarios/spatial")
SCENARIOS = sorted(SPATIAL.glob("*.yaml"))


def _raw(name):
    return yaml.safe_load((SPATIAL / f"{name}.yaml").read_text())


# -- scenarios ------------------------------------------------------------------
@pytest.mark.parametrize("path", scenario_params(SCENARIOS))
def test_spatial_scenarios_load(path):
    scn = load_scenario(path)
    assert scn.space == "spatial"
    from micbench.plant import make_plant

    make_plant(scn).check_initial_grasps(source=str(path))


def test_the_spatial_scenarios_exist():
    assert {p.stem for p in SCENARIOS} >= {"spatial_impact", "spatial_free_motion", "spatial_urdf_impact", "spatial_flexible_object",
                                          "dual_panda_servicer", "dual_ur5_free_floating", "dual_xarm7_impact"}
    assert any(a.urdf for a in load_scenario(SPATIAL / "spatial_urdf_impact.yaml").arms)


@pytest.mark.parametrize("change, field, words", [
    (lambda d: d["object"].update(mas=3.0), "object.mas", "unknown key"),
    (lambda d: d.update(space="cubic"), "space", "planar or spatial"),
    (lambda d: d["arms"][0].update(urdf="x.urdf"), "arms.0.dh", "exactly one of dh"),
    (lambda d: d["object"].update(inertia=[1.0, 1.0, 3.0]), "object.inertia", "triangle inequality"),
    (lambda d: d["impedance"].update(orientation="quaternion"), "impedance.orientation", "euler, rotation_vector"),
    (lambda d: d["walls"][0].update(normal=[0.0, 0.0, 0.0]), "walls.0.normal", "non-zero"),
    (lambda d: d["arms"][0].update(q0=[0.0] * 5), "arms.0.q0", "one angle per link (6)"),
    (lambda d: d["trajectory"].update(start=[0.0] * 3), "trajectory.start", "list of 6"),
])
def test_spatial_fields_are_strict(change, field, words):
    data = _raw("spatial_impact")
    change(data)
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(data, source="s.yaml", root=SPATIAL)
    assert exc.value.field == field and words in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_missing_urdf_file_is_a_scenario_error():
    data = _raw("spatial_urdf_impact")
    data["arms"][0]["urdf"] = "no_such_arm.urdf"
    scn = scenario_from_dict(data, source="s.yaml", root=SPATIAL)
    from micbench.plant import make_plant

    with pytest.raises(ScenarioError, match="arms.0.urdf: URDF file .*not found"):
        make_plant(scn, source="s.yaml")


# -- the plant ---------------------------------------------------------------------
def _plant(name, overrides=()):
    from micbench.plant import make_plant

    return make_plant(load_scenario(SPATIAL / f"{name}.yaml", list(overrides)))


def test_the_urdf_arm_is_the_dh_arm():
    """The same system twice, arms from DH parameters and from robots/six_dof_arm.urdf: the same dynamics."""
    dh = _plant("spatial_impact", ["base.mode=fixed", "grasps.1.type=pivot", "impedance.orientation=rotation_vector"])
    urdf = _plant("spatial_urdf_impact")
    assert dh.nq == urdf.nq and dh.nu == urdf.nu
    np.testing.assert_array_equal(dh.command_limit, urdf.command_limit)
    rng = np.random.default_rng(1)
    q0, v0 = dh.initial_state()
    for _ in range(5):
        q, v, u = q0 + 0.05 * rng.standard_normal(dh.nq), rng.standard_normal(dh.nq), 20 * rng.standard_normal(dh.nu)
        a, b = dh.evaluate(q, v, u), urdf.evaluate(q, v, u)
        np.testing.assert_allclose(a.qdd, b.qdd, rtol=0, atol=1e-10)
        for fa, fb in zip(a.grasp_forces, b.grasp_forces):
            np.testing.assert_allclose(fa, fb, rtol=0, atol=1e-9)


def _spatial_twin(planar):
    """A planar scenario's raw mapping written as a spatial scenario (the same bodies, in the plane z = 0)."""
    d = yaml.safe_load(planar.read_text())
    out = {"space": "spatial", "name": d["name"] + "_3d", "seed": 0, "gravity": [0.0, 0.0, 0.0]}
    b = d["base"]
    out["base"] = {"mode": b["mode"], "mass": b["mass"], "inertia": [b["inertia"]] * 3,
                   "pose": [b["pose"][0], b["pose"][1], 0.0, 0.0, 0.0, b["pose"][2]]}
    out["arms"] = [{"mount": [a["mount"][0], a["mount"][1], 0.0, 0.0, 0.0, a["mount"][2]], "q0": a["q0"],
                    "dh": [{"a": k["length"], "alpha": 0.0, "d": 0.0, "mass": k["mass"], "com": [k["com"], 0.0, 0.0],
                            "inertia": [k["inertia"]] * 3, "torque_limit": k["torque_limit"]} for k in a["links"]]}
                   for a in d["arms"]]
    o = d["object"]
    out["object"] = {"mass": o["mass"], "inertia": [o["inertia"]] * 3, "grasp_points": [[*p, 0.0] for p in o["grasp_points"]],
                     "initial": {"at_grasp": o["initial"]["at_grasp"], "orientation": [0.0, 0.0, o["initial"]["theta"]]}}
    out["grasps"] = d["grasps"]
    out["walls"] = [{"point": [*w["point"], 0.0], "normal": [*w["normal"], 0.0], "stiffness": w["stiffness"], "damping": w["damping"],
                     "contact_points": [[*p, 0.0] for p in w["contact_points"]]} for w in d["walls"]]
    t = d["trajectory"]
    out["trajectory"] = {"type": "exponential", "start": [t["start"][0], t["start"][1], 0.0, 0.0, 0.0, t["start"][2]],
                         "final": [t["final"][0], t["final"][1], 0.0, 0.0, 0.0, t["final"][2]], "time_constant": t["time_constant"]}
    imp = d["impedance"]
    out["impedance"] = {k: [v[0]] * 3 + [v[2]] * 3 for k, v in imp.items()} | {"orientation": "euler"}
    out["estimator"] = d["estimator"]
    out["simulation"] = d["simulation"]
    return out


def test_the_spatial_plant_reduces_to_the_planar_one():
    """rigid_impact.yaml in 3-D (planar DH arms, a free object welded to them): the same trajectory to 1e-9 over 1 s (measured: 3e-13).

    Under constant joint torques that push the object into the wall; both
    plants are integrated by the simulator's RK4 at 1 ms. The spatial
    plant's welds constrain the object's out-of-plane motion twice (the
    redundant rows are removed before the KKT solve).
    """
    from micbench.plant import Plant, make_plant

    planar_scn = load_scenario("scenarios/rigid_impact.yaml")
    spatial_scn = scenario_from_dict(_spatial_twin(Path("scenarios/rigid_impact.yaml")), source="twin")
    planar, spatial = Plant(planar_scn), make_plant(spatial_scn)
    qp, vp = planar.initial_state()
    qs, vs = spatial.initial_state()
    u = np.array([-30.0, -20.0, -5.0, -30.0, -20.0, -5.0])  # carries the object into the wall at t = 0.41 s
    sim = planar_scn.simulation
    gap, touched = 0.0, False
    for _ in range(1000):
        qp, vp = integrate_sample(planar, sim, qp, vp, u, planar.acceleration(qp, vp, u))
        qs, vs = integrate_sample(spatial, sim, qs, vs, u, spatial.acceleration(qs, vs, u))
        xs, _ = spatial.object_pose(qs, vs)
        gap = max(gap, np.max(np.abs(qp[:6] - qs[:6])), np.max(np.abs(qp[6:9] - xs[[0, 1, 5]])), np.max(np.abs(xs[[2, 3, 4]])))
        touched |= bool(spatial.prepare(qs, vs)[3][0] != 0.0)
    assert touched, "the object should reach the wall within the second"
    assert gap < 1e-9, gap


def test_free_floating_momentum_is_conserved():
    """spatial_free_motion: a free-floating base, no walls, MIC's torques are internal: momentum stays zero."""
    scn = load_scenario(SPATIAL / "spatial_free_motion.yaml", ["simulation.duration=0.5"])
    r = simulate(scn, "mic")
    assert r.status == "ok", r.message
    from micbench.plant import make_plant

    plant = make_plant(scn)
    q, v = r.extras["final_state"]
    base_moved = np.linalg.norm(q[:3] - plant.q0[:3])
    assert base_moved > 1e-4  # the base does react
    assert np.max(np.abs(plant.momentum(q, v) - plant.momentum(*plant.initial_state()))) < 1e-8


def test_free_floating_energy_and_momentum_without_torques():
    """Zero commands, the object thrown (and the arms with it): kinetic energy and momentum are conserved over 0.5 s."""
    from micbench.plant import make_plant

    scn = load_scenario(SPATIAL / "spatial_free_motion.yaml", ["object.initial.velocity=[0.05, -0.1, 0.08, 0.3, -0.2, 0.4]",
                                                               "simulation.step=0.0005"])
    plant = make_plant(scn)
    q, v = plant.initial_state()
    Jc = plant.prepare(q, v)[1]
    v = v - np.linalg.pinv(Jc) @ (Jc @ v)  # the arms move with the thrown object (J_c v = 0)
    u = np.zeros(plant.nu)
    E0, h0 = plant.kinetic_energy(q, v), plant.momentum(q, v)
    for _ in range(500):
        q, v = integrate_sample(plant, scn.simulation, q, v, u, plant.acceleration(q, v, u))
    assert abs(plant.kinetic_energy(q, v) - E0) < 1e-6 * E0
    assert np.max(np.abs(plant.momentum(q, v) - h0)) < 1e-8
    assert np.linalg.norm(h0) > 0.1


# -- the controllers -----------------------------------------------------------------
@pytest.mark.parametrize("orientation", ["euler", "rotation_vector"])
def test_mic_eq22_holds_in_3d(orientation):
    """Exact model, exact contact force: object, both end-effectors and the base each obey M_d edd + K_d ed + K_p e + U_fc F_c = 0.

    Checked at every unsaturated sample of 1.2 s that includes the impact
    (first contact near 0.75 s). OIC, which does not impose the impedance on
    the base, leaves a residual seven orders larger there.
    """
    scn = load_scenario(SPATIAL / "spatial_impact.yaml", ["simulation.duration=1.2", "estimator.type=exact",
                                                          f"impedance.orientation={orientation}"])
    runs = {c: simulate(scn, c) for c in ("mic", "oic")}
    s = runs["mic"].signals
    assert runs["mic"].status == "ok"
    assert np.any(s["fc_x"] < -1.0), "the run must include the impact"
    unsaturated = np.ones(len(s["t"]), bool)
    for name, cmd, lim in zip(runs["mic"].extras["tau_names"], runs["mic"].extras["cmd_names"], runs["mic"].extras["limits"]):
        unsaturated &= np.abs(s[cmd]) < lim
    assert unsaturated.mean() > 0.8  # (the impact saturates wrist torques for about 0.15 s)
    assert np.sum(unsaturated & (s["fc_x"] < -1.0)) > 100  # in contact, unsaturated
    for body in ("object", "ee1", "ee2", "base"):
        worst = np.max(s[f"imp_res_{body}"][unsaturated])
        assert worst < 1e-6, (body, worst)
    # OIC: with rigid grasps its end-effectors move with the object (residuals zero too), but it holds
    # the base without the contact term, which leaves |U_fc F_c| in the base's residual in contact
    oic = runs["oic"].signals
    assert np.max(oic["imp_res_ee2"]) < 1e-6
    assert np.max(oic["imp_res_base"]) > 10.0


def _controller_at_start(name, overrides=()):
    from micbench.plant import make_plant
    from micbench.sim.sensors import SensorModel
    from micbench.sim.steps import build_controller, control_sample

    scn = load_scenario(SPATIAL / "spatial_impact.yaml", list(overrides))
    plant = make_plant(scn)
    ctrl = build_controller(scn, name)
    sensors = SensorModel(scn.sensors, scn.simulation.control_rate, scn.seed)
    q, v = plant.initial_state()
    first = control_sample(plant, ctrl, sensors, 0.0, q, v, None, np.zeros(plant.nu))
    return ctrl, first


@pytest.mark.parametrize("name", ["mic", "oic"])
def test_euler_angles_report_the_singularity_of_S(name):
    ctrl, first = _controller_at_start(name)
    near = dataclasses.replace(first.measurement, x=first.measurement.x + np.array([0, 0, 0, 0, np.pi / 2 - 1e-3, 0]))
    with pytest.raises(NumericalError, match=r"S\(delta\) of the object is singular .*pitch 89.9.*rotation_vector"):
        ctrl.step(0.001, near, first.state)
    free, first = _controller_at_start(name, ["impedance.orientation=rotation_vector"])
    near = dataclasses.replace(first.measurement, x=first.measurement.x + np.array([0, 0, 0, 0, np.pi / 2 - 1e-3, 0]))
    u, _, _ = free.step(0.001, near, free.initial_state(first.measurement))
    assert np.all(np.isfinite(u))


class PlanarOnly(Controller):
    """A plug-in whose law is written for the plane only, and says so."""

    name = "planar_only"
    spaces = ("planar",)


def test_a_planar_only_plugin_is_refused_on_a_spatial_scenario():
    from micbench.controllers import make_controller
    from micbench.errors import ControllerError

    with pytest.raises(ControllerError, match="is written for planar scenarios, not spatial ones"):
        make_controller("test_spatial:PlanarOnly", load_scenario(SPATIAL / "spatial_impact.yaml"))
    assert isinstance(make_controller("test_spatial:PlanarOnly", load_scenario("scenarios/impact.yaml")), PlanarOnly)


def test_the_weld_and_pivot_pair_needs_eq14a():
    """spatial_urdf_impact under MIC: Eq. 14b's 10 ms second difference is unstable, Eq. 14a is not.

    Measured, not derived: a real pole at z = 1.35 (growth 299 1/s) that
    moves arm 2's wrist, the pivot's arm; the simulation diverges slowly in
    the same way. (It is not the z = -1 sampling boundary of docs/control-laws.md.)
    """
    from micbench.analysis.stability import closed_loop, linearize, stability_report

    path = SPATIAL / "spatial_urdf_impact.yaml"
    verdicts = {}
    for formula in ("second_difference", "velocity_difference"):
        scn = load_scenario(path, [f"estimator.formula={formula}"])
        loop = closed_loop(scn, "mic", at=0.3)
        rep = stability_report(*linearize(loop), loop)
        verdicts[formula] = rep
    bad = verdicts["second_difference"]
    assert bad.verdict == "unstable" and bad.spectral_radius > 1.2
    worst = max(bad.modes, key=lambda m: m.magnitude)
    assert worst.pole.real > 1.2 and abs(worst.pole.imag) < 1e-9 and worst.label.startswith("arm2")
    assert verdicts["velocity_difference"].verdict == "stable"


# -- the commands, unchanged ------------------------------------------------------------
def _micbench(*args, cwd=None):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", "from micbench.cli import main; main()", *args], capture_output=True, text=True,
                          cwd=cwd)


def test_run_compare_and_stability_on_spatial_scenarios(tmp_path):
    short = ["--set", "simulation.duration=0.2"]
    run = _micbench("run", str(SPATIAL / "spatial_impact.yaml"), "--out", str(tmp_path / "run"), *short)
    assert run.returncode == 0, run.stderr
    assert {"figure.png", "metrics.json", "timeseries.csv", "manifest.json"} <= {p.name for p in (tmp_path / "run").iterdir()}
    cmp = _micbench("compare", "mic", "oic", "--scenario", str(SPATIAL / "spatial_impact.yaml"),
                    "--scenario", str(SPATIAL / "spatial_urdf_impact.yaml"), "--out", str(tmp_path / "cmp"), *short)
    assert cmp.returncode == 0, cmp.stderr
    import pandas as pd

    table = pd.read_csv(tmp_path / "cmp" / "mic_vs_oic.csv")
    assert len(table) > 10 and "spatial_urdf_impact" in open(tmp_path / "cmp" / "mic_vs_oic.md").read()
    stab = _micbench("stability", str(SPATIAL / "spatial_free_motion.yaml"), "--controller", "mic", "--at", "0.2")
    assert stab.returncode == 0, stab.stderr
    # a free-floating base conserves momentum: the analysis stays on its level set, and the verdict is marginal
    assert "marginal" in stab.stdout.splitlines()[0], stab.stdout


@pytest.mark.skipif(bool(robots_missing()) and any(names_a_robot(p) for p in SCENARIOS), reason=NEEDS_ROBOTS)
def test_report_tabulates_every_spatial_scenario(tmp_path):
    rep = _micbench("report", "--scenarios", str(SPATIAL), "--out", str(tmp_path / "rep"), "--no-figures",
                    "--set", "simulation.duration=0.2")
    assert rep.returncode == 0, rep.stderr
    summary = (tmp_path / "rep" / "summary.md").read_text()
    assert [summary.count(f"| {p.stem} ") for p in SCENARIOS] == [3] * len(SCENARIOS), summary
    assert f"from every file in `{SPATIAL.as_posix()}/`" in summary
    assert not (tmp_path / "rep" / "reproduction.md").exists()


# -- a flexible object in 3-D -------------------------------------------------------------
def test_a_flexible_objects_composite_must_be_the_rigid_model():
    data = _raw("spatial_flexible_object")
    data["object"]["mass"] = 3.5
    with pytest.raises(ScenarioError, match=r"object.mass: mass and inertia must be the segments' composite values .*mass 3 kg"):
        scenario_from_dict(data, source="s.yaml", root=SPATIAL)
    data = _raw("spatial_flexible_object")
    data["object"]["flexible"]["segments"][0]["com"] = [0.0, 0.125, 0.05]
    with pytest.raises(ScenarioError, match="composite CM must be the object frame's origin"):
        scenario_from_dict(data, source="s.yaml", root=SPATIAL)


def test_the_6d_bushing_conserves_energy_and_momentum():
    """The two halves thrown and ringing on a free-floating base, zero torques: the bushing's forces are its potential's gradient."""
    from micbench.plant import make_plant

    scn = load_scenario(SPATIAL / "spatial_flexible_object.yaml", ["base.mode=free_floating", "walls=[]", "simulation.step=0.00025"])
    plant = make_plant(scn)
    q, v = plant.initial_state()
    v = v + 0.3 * np.random.default_rng(0).standard_normal(len(v))
    Jc = plant.prepare(q, v)[1]
    v = v - np.linalg.pinv(Jc) @ (Jc @ v)
    u = np.zeros(plant.nu)
    E0, h0 = plant.kinetic_energy(q, v) + plant.potential_energy(q), plant.momentum(q, v)
    peak = 0.0
    for _ in range(500):
        q, v = integrate_sample(plant, scn.simulation, q, v, u, plant.acceleration(q, v, u))
        peak = max(peak, plant.potential_energy(q))
    assert peak > 0.1  # the bushing does store energy (J)
    assert abs(plant.kinetic_energy(q, v) + plant.potential_energy(q) - E0) < 1e-7 * E0
    assert np.max(np.abs(plant.momentum(q, v) - h0)) < 1e-9


def test_the_flexible_box_destabilises_the_object_level_controllers():
    """Measured: MIC and OIC (rigid model, Eq. 14b at 10 ms) diverge on the flexible box; IC does not; a 100x stiffer bushing saves MIC."""
    path = SPATIAL / "spatial_flexible_object.yaml"
    scn = load_scenario(path, ["simulation.duration=1.0"])
    runs = {c: simulate(scn, c) for c in ("mic", "oic", "ic")}
    assert runs["mic"].status == "diverged" and runs["oic"].status == "diverged", (runs["mic"].message, runs["oic"].message)
    assert runs["ic"].status == "ok"
    stiff = load_scenario(path, ["simulation.duration=1.0", "object.flexible.bushings.0.stiffness=[2e6, 2e6, 2e6, 5e4, 5e4, 5e4]"])
    assert simulate(stiff, "mic").status == "ok"


def test_spatial_runs_are_deterministic_with_noisy_sensors_and_model_error():
    """Same scenario, same seed: identical numbers, with seeded sensor noise and a model error on the links and the object."""
    from micbench.plant.model import RobotModel

    sets = ["simulation.duration=0.15", "sensors.pose_noise=[1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3]", "sensors.wrench_noise=0.1",
            "sensors.delay=0.002", "model_error.link_mass=1.2", "model_error.object_inertia=0.8"]
    scn = load_scenario(SPATIAL / "spatial_impact.yaml", sets)
    believed = scn.controller_model_scenario()
    assert believed.link_scale == (1.2, 1.0) and believed.object.inertia == tuple(0.8 * i for i in scn.object.inertia)
    true_model, model = RobotModel(scn), RobotModel(believed)
    q = np.linspace(0.1, 0.9, true_model.n)
    true_model.update(q, 0 * q)
    model.update(q, 0 * q)
    assert np.max(np.abs(model.H - true_model.H)) > 0.1  # the controllers' robot is heavier
    a, b = simulate(scn, "mic"), simulate(scn, "mic")
    assert a.status == "ok", a.message
    for k in a.signals:
        np.testing.assert_array_equal(a.signals[k], b.signals[k])
    quiet = simulate(load_scenario(SPATIAL / "spatial_impact.yaml", sets[:1]), "mic")
    assert not np.array_equal(quiet.signals["fc_est_x"], a.signals["fc_est_x"])


def test_arms_without_six_joints_are_a_run_that_could_not_be_done(tmp_path):
    data = _raw("spatial_impact")
    data["arms"] = [data["arms"][0]]
    data["arms"][0]["dh"] = data["arms"][0]["dh"][:5]
    data["arms"][0]["q0"] = data["arms"][0]["q0"][:5]
    data["grasps"], data["walls"], data["simulation"]["duration"] = [data["grasps"][0]], [], 0.1
    path = tmp_path / "five_joints.yaml"
    path.write_text(yaml.safe_dump(data))
    out = _micbench("run", str(path), "--out", str(tmp_path / "out"))
    # as in the plane (README, exit codes): the run's files say why, exit 4
    said = " ".join((out.stdout + out.stderr).split())  # (rich wraps the line at the terminal's width)
    assert out.returncode == 4 and "J_C is 12x11" in said and "only 11 actuated coordinates" in said, said
    assert "Traceback" not in said and (tmp_path / "out" / "manifest.json").exists()


def test_eq22_with_a_pivot_holds_until_contact_only():
    """A pivot's block gets only F_c's force part: in contact the bodies cannot all obey one impedance (measured 0.07 at impact)."""
    sets = ["simulation.duration=1.0", "estimator.type=exact"]
    pivot = simulate(load_scenario(SPATIAL / "spatial_urdf_impact.yaml", sets), "mic").signals
    weld = simulate(load_scenario(SPATIAL / "spatial_urdf_impact.yaml", sets + ["grasps.1.type=rigid"]), "mic").signals
    first = int(np.argmax(pivot["fc_x"] < 0.0))  # the first contact
    assert first > 500
    assert np.max(pivot["imp_res_object"][:first]) < 1e-6
    assert np.max(pivot["imp_res_object"][first:]) > 1e-2
    assert np.max(weld["imp_res_object"]) < 1e-5


def test_two_pivots_cannot_turn_the_object_and_the_run_says_so():
    scn = load_scenario(SPATIAL / "spatial_impact.yaml", ["grasps.0.type=pivot", "grasps.1.type=pivot", "simulation.duration=0.05"])
    for name in ("mic", "oic"):
        r = simulate(scn, name)
        assert r.status == "failed" and "grasp matrix has rank 5, not 6" in r.message, r.message
    assert simulate(scn, "ic").status == "ok"  # IC has no object model: it does not need G
