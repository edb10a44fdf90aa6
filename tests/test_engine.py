"""The compiled engine (micbench/engine/_engine.cpp, micbench.engine.compiled) against the Python loop.

The two engines run the same loop with the same Pinocchio algorithms; what
may differ is the order of floating-point operations (Eigen's products and
LU against numpy's and LAPACK's), so the records agree to rounding, not
bit for bit. Every planar scenario the compiled engine supports is run on
both, with each built-in controller, through its impact (2 s), and every
signal is compared sample by sample.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from micbench.analysis.metrics import TIMING_METRICS, compute_metrics
from micbench.engine import compiled as fastloop
from micbench.engine.fingerprint import bytes_digest, code_fingerprint
from micbench.errors import EngineError
from micbench.plant.plant import Plant
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate
from micbench.studies.compare import scenario_files
from tests.robots_extra import scenario_params

pytestmark = pytest.mark.engine

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = [Path(p) for p in scenario_files(str(ROOT / "scenarios"))]


def test_the_compiled_engine_is_built():
    # an install with a C++17 compiler builds it (setup.py); without one every run takes the Python engine
    assert fastloop.available(), fastloop.unavailable_reason()


def test_an_engine_built_from_other_sources_is_refused():
    # the build records the fingerprints of the Python files the engine mirrors; an edited control law refuses it
    same = f"micbench/sim/loop.py={code_fingerprint((ROOT / 'micbench/sim/loop.py').read_bytes())}"
    assert fastloop.stale_sources(same) == []
    edited = f"{same};micbench/controllers/mic.py={'0' * 16};micbench/gone.py=0123456789abcdef"
    assert fastloop.stale_sources(edited) == ["micbench/controllers/mic.py", "micbench/gone.py"]
    assert fastloop.stale_sources("") == []
    # the bytes' digest recognises an unchanged file without parsing it; a stale one falls back to the syntax tree
    source = (ROOT / "micbench/sim/loop.py").read_bytes()
    fp, raw = code_fingerprint(source), bytes_digest(source)
    assert fastloop.stale_sources(f"micbench/sim/loop.py={fp}:{raw}") == []
    assert fastloop.stale_sources(f"micbench/sim/loop.py={fp}:{'0' * 16}") == []  # (reworded since: the code is the same)
    assert fastloop.stale_sources(f"micbench/sim/loop.py={'0' * 16}:{'0' * 16}") == ["micbench/sim/loop.py"]
    if fastloop._engine() is not None:  # this install's own record is complete and current
        recorded = fastloop._engine().mirrored_sources
        assert "micbench/controllers/mic.py=" in recorded and "micbench/plant/model.py=" in recorded
        assert fastloop.stale_sources(recorded) == []


def test_the_fingerprint_is_the_code_not_its_docstrings_or_comments():
    source = (ROOT / "micbench/controllers/mic.py").read_text()
    base = code_fingerprint(source)
    tree = ast.parse(source)
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "MultipleImpedanceController")
    doc = ast.get_docstring(cls, clean=False)
    assert doc and doc in source
    reworded = source.replace(doc, doc + " (reworded)", 1).replace("\n", "\n# a new comment\n", 1)
    assert reworded != source and code_fingerprint(reworded) == base  # a docstring, a comment: the engine stays usable
    assert code_fingerprint(source.replace("return", "return  1 and", 1)) != base  # code: it does not
    assert code_fingerprint(source.replace("1.0", "1.000001", 1) if "1.0" in source else source + "\nx = 1\n") != base


needs_engine = pytest.mark.skipif(not fastloop.available(), reason="the compiled engine is not built")


def assert_same_run(python, compiled, rel=1e-8):
    """Status, message, sample count and every signal equal to rounding (relative to each signal's scale)."""
    assert python.extras["engine"] == "python" and compiled.extras["engine"] == "compiled"
    assert (compiled.status, compiled.message) == (python.status, python.message)
    assert compiled.signals.keys() == python.signals.keys()
    for name, a in python.signals.items():
        b = compiled.signals[name]
        assert a.shape == b.shape, name
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        scale = 1.0 + np.nanmax(np.abs(a)) if a.size and not np.isnan(a).all() else 1.0
        diff = a - b
        if re.fullmatch(r"(ee\d+|base)_(roll|pitch|yaw)", name):  # a frame's Euler angles, read off its rotation: roll = +-pi alike
            diff = (diff + np.pi) % (2 * np.pi) - np.pi
        worst = np.nanmax(np.abs(diff)) if a.size and not np.isnan(a).all() else 0.0
        assert worst <= rel * scale, f"{name}: the engines differ by {worst:.3g} (scale {scale:.3g})"
    assert compiled.simulated_time == python.simulated_time


SPATIAL = [Path(p) for p in scenario_files(str(ROOT / "scenarios" / "spatial"))]  # (a robot's file is skipped without the extra)


@needs_engine
@pytest.mark.parametrize("path", scenario_params(SCENARIOS + SPATIAL))
def test_the_engine_rebuilds_every_model_the_builder_makes(path):
    # the plant's and the controllers' models, planar and 3-D (free bodies, DH and URDF arms): the engine's own model,
    # rebuilt joint by joint from model_spec, gives the Python model's M, nonlinear terms and every frame's placement,
    # Jacobian and acceleration at random states
    import pinocchio as pin

    from micbench.plant.model import model_spec
    from micbench.sim.steps import build_controller

    scn = load_scenario(path)
    rng = np.random.default_rng(7)
    for model in (Plant(scn).model, build_controller(scn, "mic").robot.model):
        data = model.createData()
        for _ in range(3):
            q = pin.integrate(model, pin.neutral(model), rng.uniform(-0.6, 0.6, model.nv))
            v = rng.uniform(-1.0, 1.0, model.nv)
            out = fastloop._engine().model_terms(model_spec(model), q, v)
            pin.computeAllTerms(model, data, q, v)
            pin.updateFramePlacements(model, data)
            M = np.triu(data.M) + np.triu(data.M, 1).T
            np.testing.assert_allclose(out["M"], M, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(out["nle"], data.nle, rtol=1e-12, atol=1e-12)
            assert len(out["placements"]) == model.nframes
            for f in range(model.nframes):
                np.testing.assert_allclose(out["placements"][f], data.oMf[f].homogeneous, atol=1e-12)
                np.testing.assert_allclose(out["jacobians"][f], pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED),
                                           atol=1e-12)
                np.testing.assert_allclose(out["accelerations"][f],
                                           pin.getFrameClassicalAcceleration(model, data, f, pin.LOCAL_WORLD_ALIGNED).vector,
                                           atol=1e-10)


@needs_engine
@pytest.mark.parametrize("controller", ["mic", "oic", "ic"])
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_engines_agree_on_every_planar_scenario(path, controller):
    from micbench.sim.steps import build_controller

    scn = load_scenario(path, ["simulation.duration=2.0"])
    assert fastloop.unsupported_reason(Plant(scn), build_controller(scn, controller)) == ""  # every shipped planar scenario
    assert_same_run(simulate(scn, controller, engine="python"), simulate(scn, controller, engine="compiled"))


@needs_engine
@pytest.mark.parametrize("controller", ["mic", "oic", "ic"])
@pytest.mark.parametrize("path", scenario_params(SPATIAL))
def test_engines_agree_on_every_spatial_scenario(path, controller):
    # the compiled 3-D plant (welds and pivots, walls, bushings, free-flying and free-floating bases, DH and URDF arms):
    # the Python engine's run, signal by signal, through the impact, and the same stop where there is one
    scn = load_scenario(path, ["simulation.duration=1.0"])
    python, compiled = simulate(scn, controller, engine="python"), simulate(scn, controller, engine="compiled")
    assert compiled.extras["engine"] == "compiled"
    assert_same_run(python, compiled)
    lp, lc = python.extras["loop_state"], compiled.extras["loop_state"]
    for key in ("q", "v", "u_held"):
        np.testing.assert_allclose(lc[key], lp[key], rtol=1e-8, atol=1e-9, err_msg=key)


@needs_engine
def test_the_engines_stop_a_3d_run_at_the_plants_coordinate_singularity_alike():
    # the object pitched towards 90 deg: the plant's ZYX Euler coordinates give out, and both engines stop there with one reason
    scn = load_scenario(ROOT / "scenarios/spatial/spatial_free_motion.yaml",
                        ["impedance.orientation=rotation_vector", "trajectory.final=[1.3, 0.0, 0.0, 0.0, 2.5, 0.0]",
                         "trajectory.time_constant=0.3", "simulation.duration=0.5"])
    python, compiled = simulate(scn, "mic", engine="python"), simulate(scn, "mic", engine="compiled")
    assert python.status == "diverged" and "the object's pitch at 89." in python.message
    assert python.message.endswith("deg, where the plant's ZYX Euler coordinates are singular (|cos(pitch)| < 0.01)")
    assert_same_run(python, compiled)


@needs_engine
@pytest.mark.slow
def test_engines_agree_over_the_whole_impact_run():
    scn = load_scenario(ROOT / "scenarios/impact.yaml")
    python, compiled = simulate(scn, "mic", engine="python"), simulate(scn, "mic")
    assert compiled.extras["engine"] == "compiled"  # auto picks it
    assert_same_run(python, compiled)
    mp, mc = compute_metrics(python), compute_metrics(compiled)
    assert mc.keys() == mp.keys()
    for key in mp:
        if key in TIMING_METRICS:  # (the machine's: wall time, the controller's compute time)
            continue
        if mp[key] is None or isinstance(mp[key], (str, list)):  # not applicable; the status; saturation intervals (to the ms)
            assert mc[key] == mp[key], key
            continue
        assert mc[key] == pytest.approx(mp[key], rel=1e-9, abs=1e-12), key
    assert compiled.real_time_factor > python.real_time_factor  # (the benchmark measures by how much)


@pytest.mark.parametrize("overrides, message", [
    (["simulation.divergence_speed=0.5"], "diverged at t = 0.033 s (a rate exceeded 0.5 or became non-finite)"),
    # 100 Hz with a 10 ms step: the pin's Baumgarte correction cannot keep up
    (["simulation.step=0.01", "simulation.control_rate=100"],
     "diverged at t = 0.060 s (the exact grasps drifted 0.0606 m, beyond divergence_drift = 0.01 m)"),
    # arm 2 starts stretched out (its RCC grasp need not close): J_C singular at the first sample
    (["arms.1.q0=[1.0, 0.0]"], "diverged at t = 0.000 s: mic: J_C is singular at t = 0.000 s (an arm is at a kinematic singularity)"),
    # both grasps on one point: G has rank 2 (G W^-1 G^T of Eq. 12 would be singular), found before the first command
    (["object.grasp_points=[[-0.3, 0.0], [-0.3, 0.0]]"],
     "controller failed at t = 0.000 s: mic: the grasp matrix has rank 2, not 3: these grasps (pivot, rcc) cannot apply every wrench"),
])
@needs_engine
def test_engines_stop_the_same_way(overrides, message):
    scn = load_scenario(ROOT / "scenarios/impact.yaml", overrides + ["simulation.duration=1.0"])
    python, compiled = simulate(scn, "mic", engine="python"), simulate(scn, "mic", engine="compiled")
    if message.startswith("controller failed"):  # it cannot act at all: the first sample fails, the Python loop says why
        assert python.status == "failed" and python.message.startswith(message), python.message
        assert (compiled.status, compiled.message, compiled.extras["engine"]) == (python.status, python.message, "python")
        assert compiled.extras["engine_note"] == "the first sample failed; the Python engine reports why"
        return
    assert (python.status, python.message) == ("diverged", message)
    assert_same_run(python, compiled)


@needs_engine
def test_unsupported_runs_take_the_python_engine_and_say_why():
    from micbench.controllers.mic import MultipleImpedanceController
    from micbench.sim.steps import build_controller

    class TunedMIC(MultipleImpedanceController):  # a subclass may change any law: the compiled engine does not run it
        pass

    scn = load_scenario(ROOT / "scenarios/impact.yaml", ["simulation.duration=0.05"])
    auto = simulate(scn, controller_obj=TunedMIC(scn))
    assert (auto.extras["engine"], auto.extras["control_law"]) == ("compiled", "python")  # the compiled plant, its law in Python
    assert auto.extras["engine_note"].startswith("the control law ran in Python, called once per control sample (it runs the "
                                                 "built-in ic, oic and mic only, not ")
    assert auto.extras["engine_note"].endswith("TunedMIC)")
    full = simulate(scn, controller_obj=build_controller(scn, "mic"))
    assert (full.extras["engine"], full.extras["control_law"], full.extras["engine_note"]) == ("compiled", "compiled", "")
    with pytest.raises(EngineError, match="engine must be one of"):
        simulate(scn, "mic", engine="fast")



def test_engine_compiled_is_refused_where_the_engine_cannot_be_used(monkeypatch):
    scn = load_scenario(ROOT / "scenarios/spatial/spatial_impact.yaml", ["simulation.duration=0.01"])
    monkeypatch.setattr(fastloop, "unavailable_reason", lambda: "the compiled engine is not built (a test)")
    with pytest.raises(EngineError, match="engine compiled cannot run spatial_impact with mic: the compiled engine is not built"):
        simulate(scn, "mic", engine="compiled")
    auto = simulate(scn, "mic")
    assert (auto.extras["engine"], auto.extras["engine_note"]) == ("python", "the compiled engine is not built (a test)")


class _Faulty:
    """A plug-in that fails at a chosen time, one way or another (the Python loop's reasons, from the compiled plant too)."""

    @staticmethod
    def make(scn, how, at=0.3):
        from micbench.controllers.mic import MultipleImpedanceController

        class Faulty(MultipleImpedanceController):
            def step(self, t, measurement, state):
                u, state, info = super().step(t, measurement, state)
                if t >= at and how == "nan":
                    u = u * np.nan
                if t >= at and how == "raise":
                    raise RuntimeError("a bug in the plug-in")
                if t >= at and how == "shape":
                    u = u[:-1]
                return u, state, info

        return Faulty(scn)


PYTHON_LAW_CASES = [("scenarios/impact.yaml", "examples.jt_pd_example:JacobianTransposePD"), ("scenarios/impact.yaml", "tuned_mic"),
                    ("scenarios/sensor_noise.yaml", "tuned_mic"), ("scenarios/flexible_object.yaml", "tuned_oic"),
                    ("scenarios/free_floating.yaml", "tuned_mic"), ("scenarios/free_flyer_impact.yaml", "tuned_ic"),
                    ("scenarios/spatial/spatial_impact.yaml", "examples.jt_pd_example:JacobianTransposePD"),
                    ("scenarios/spatial/spatial_urdf_impact.yaml", "tuned_oic")]


def _python_law_controller(scn, name):
    """A controller the engine does not mirror: the example plug-in, or a subclass of a built-in that changes nothing."""
    from micbench.sim.steps import build_controller

    if not name.startswith("tuned_"):
        return build_controller(scn, name)
    base = type(build_controller(scn, name.removeprefix("tuned_")))
    return type(f"Tuned{base.__name__}", (base,), {})(scn)


@needs_engine
@pytest.mark.parametrize("path, controller", PYTHON_LAW_CASES, ids=[f"{Path(p).stem}-{c.split(':')[-1]}" for p, c in PYTHON_LAW_CASES])
def test_a_python_law_on_the_compiled_plant_agrees_with_the_python_engine(path, controller):
    # the compiled plant and integrator, the law called in Python once per sample: the Python loop's run, signal by signal
    scn = load_scenario(ROOT / path, ["simulation.duration=2.0"])
    python = simulate(scn, controller_obj=_python_law_controller(scn, controller), engine="python")
    compiled = simulate(scn, controller_obj=_python_law_controller(scn, controller), engine="compiled")
    assert compiled.extras["control_law"] == "python" and python.extras["control_law"] == "python"
    assert_same_run(python, compiled)
    lp, lc = python.extras["loop_state"], compiled.extras["loop_state"]  # the state a linearisation starts from
    assert lp["t"] == lc["t"]
    np.testing.assert_allclose(lc["controller_state"], lp["controller_state"], rtol=1e-8, atol=1e-8)
    if controller.startswith("tuned_"):  # a subclass that changes nothing is the built-in law: the fully compiled run agrees
        assert_same_run(python, simulate(scn, controller.removeprefix("tuned_"), engine="compiled"))


@needs_engine
@pytest.mark.parametrize("how, status, message", [
    ("nan", "diverged", "diverged at t = 0.300 s: {label} returned a non-finite command (a singular matrix in its model?)"),
    ("raise", "failed", "controller failed at t = 0.300 s: it raised RuntimeError: a bug in the plug-in"),
    ("shape", "failed", "controller failed at t = 0.300 s: {label} returned a command of shape (3,) (expected (4,))"),
])
def test_a_python_law_stops_the_compiled_plant_as_it_stops_the_python_loop(how, status, message):
    scn = load_scenario(ROOT / "scenarios/impact.yaml", ["simulation.duration=1.0"])
    python = simulate(scn, controller_obj=_Faulty.make(scn, how), engine="python")
    compiled = simulate(scn, controller_obj=_Faulty.make(scn, how), engine="compiled")
    label = f"{_Faulty.__module__}:_Faulty.make.<locals>.Faulty"  # (a subclass of mic is named as itself, not as mic)
    assert (python.status, python.message) == (status, message.format(label=label)), python.message
    assert_same_run(python, compiled)
    assert ("traceback" in compiled.extras) == ("traceback" in python.extras)


@needs_engine
def test_a_controller_that_cannot_act_fails_as_on_the_python_engine():
    # a 2-joint arm welded to the object: J_C has more rows than joints; the engine does not mirror that layout, so
    # MIC's law runs in Python on the compiled plant, and the run fails at t = 0 the way the Python loop says
    scn = load_scenario(ROOT / "scenarios/rigid_impact.yaml", [
        "arms.0.links=[{length: 1.0, com: 0.5, mass: 5.0, inertia: 0.4, torque_limit: 100.0}, {length: 1.0, com: 0.5, "
        "mass: 5.0, inertia: 0.4, torque_limit: 100.0}]", "arms.0.q0=[2.0, -2.0]", "arms.0.qd0=[0.0, 0.0]", "arms.1.q0=auto", "walls=[]",
        "simulation.duration=0.1"])
    res, python = simulate(scn, "mic"), simulate(scn, "mic", engine="python")
    assert res.status == "failed" and "only 5 actuated coordinates" in res.message
    assert (res.status, res.message) == (python.status, python.message)
    assert (res.extras["engine"], res.extras["control_law"]) == ("compiled", "python")


@needs_engine
@pytest.mark.parametrize("controller", ["mic", "oic", "ic"])
def test_engines_agree_on_3d_end_effectors_that_control_their_position_only(controller):
    # three arms of three joints on pivots: each end-effector controls its position (no orientation rows), U_fc passes
    # the contact force only, F_e lands in the position rows
    from benchmarks.bench import generated_spatial_scenario

    scn = generated_spatial_scenario(3, 3, duration=0.4)
    python, compiled = simulate(scn, controller, engine="python"), simulate(scn, controller, engine="compiled")
    assert python.status == "ok" and compiled.extras["control_law"] == "compiled"
    assert_same_run(python, compiled)


@needs_engine
def test_a_3d_plugin_that_fails_at_the_first_sample_fails_as_on_the_python_engine():
    scn = load_scenario(ROOT / "scenarios/spatial/spatial_impact.yaml", ["simulation.duration=0.1"])
    python = simulate(scn, controller_obj=_Faulty.make(scn, "raise", at=0.0), engine="python")
    compiled = simulate(scn, controller_obj=_Faulty.make(scn, "raise", at=0.0), engine="compiled")
    assert python.status == "failed" and "a bug in the plug-in" in python.message
    assert_same_run(python, compiled)


@needs_engine
def test_compiled_runs_are_repeatable_and_report_progress():
    scn = load_scenario(ROOT / "scenarios/impact.yaml", ["simulation.duration=1.5"])
    seen = []
    a = simulate(scn, "mic", engine="compiled", progress=lambda k, n: seen.append((k, n)))
    b = simulate(scn, "mic", engine="compiled")
    for name in a.signals:
        assert a.signals[name].tobytes() == b.signals[name].tobytes(), name
    assert seen[0] == (0, 1501) and seen[-1] == (1500, 1501) and len(seen) == 16


@needs_engine
def test_the_loop_state_matches_for_the_linearisation():
    # stability and sweeps read extras["loop_state"]: the same (q, v, controller state, held command) from both engines
    scn = load_scenario(ROOT / "scenarios/impact.yaml", ["simulation.duration=1.2"])
    p, c = simulate(scn, "mic", engine="python"), simulate(scn, "mic", engine="compiled")
    for key in ("q", "v", "controller_state", "u_held"):
        np.testing.assert_allclose(c.extras["loop_state"][key], p.extras["loop_state"][key], rtol=1e-8, atol=1e-9, err_msg=key)
    assert c.extras["loop_state"]["t"] == p.extras["loop_state"]["t"]


def _cli(*args, cwd=ROOT):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", "from micbench.cli import main; main()", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


@needs_engine
def test_run_records_the_engine_and_refuses_one_it_cannot_use(tmp_path):
    import json
    import subprocess
    import sys

    p = _cli("run", "scenarios/impact.yaml", "--set", "simulation.duration=0.5", "--no-plot", "-q", "--out", str(tmp_path / "a"))
    assert p.returncode == 0, p.stderr
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert (manifest["engine"], manifest["control_law"], manifest["engine_note"]) == ("compiled", "compiled", "")
    p = _cli("run", "scenarios/impact.yaml", "--set", "simulation.duration=0.5", "--no-plot", "-q", "--out", str(tmp_path / "p"),
             "-c", "examples.jt_pd_example:JacobianTransposePD")
    assert p.returncode == 0, p.stderr
    manifest = json.loads((tmp_path / "p" / "manifest.json").read_text())
    assert (manifest["engine"], manifest["control_law"]) == ("compiled", "python")
    assert manifest["engine_note"].startswith("the control law ran in Python, called once per control sample (it runs the built-in")
    p = _cli("run", "scenarios/spatial/spatial_impact.yaml", "--set", "simulation.duration=0.01", "--no-plot", "-q", "--out",
             str(tmp_path / "b"))
    assert p.returncode == 0, p.stderr
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert (manifest["engine"], manifest["control_law"], manifest["engine_note"]) == ("compiled", "compiled", "")  # 3-D: all in C++ too
    # where the engine cannot be used (here: made to say it is not built), --engine compiled is refused in one line
    p = subprocess.run([sys.executable, "-c", "import micbench.engine.compiled as c; c.unavailable_reason = lambda: 'not built (a test)'; "
                        "from micbench.cli import main; main()", "run", "scenarios/spatial/spatial_impact.yaml", "--engine", "compiled",
                        "--no-plot", "-q", "--out", str(tmp_path / "c")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "Traceback" not in p.stderr
    assert "engine compiled cannot run spatial_impact with mic: not built (a test)" in p.stderr
    assert not (tmp_path / "c").exists()
    p = _cli("run", "scenarios/impact.yaml", "--engine", "fast", "--no-plot", "-q", "--out", str(tmp_path / "d"))
    assert p.returncode == 2 and "engine must be one of auto, compiled, python" in p.stderr


@needs_engine
def test_the_compiled_csv_rows_are_numpys_byte_for_byte():
    import io

    rng = np.random.default_rng(7)
    table = rng.standard_normal((200, 9)) * 10.0 ** rng.integers(-320, 300, (200, 9))
    table[0] = [np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, 1e-5, 123456789012.0]
    table[1] = [0.1, 1 / 3, 2.0, 1e16, 1e-4, 99999.99999, 9999999999.5, -1.0, 1e100]
    buf = io.StringIO()
    np.savetxt(buf, table, fmt="%.10g", delimiter=",")
    assert fastloop._engine().format_rows(table, 10) == buf.getvalue().encode()
    assert fastloop._engine().format_rows(np.zeros((0, 3)), 10) == b""


@needs_engine
@pytest.mark.parametrize("overrides", [
    [],  # sensor_noise.yaml: pose and rate noise, wrist noise and bias, a 2 ms delay
    ["sensors.delay=0.0"],
    ["sensors.delay=0.005", "sensors.pose_bias=[0.001, -0.002, 0.003]", "estimator.type=exact"],
    ["spatial", "sensors.delay=0.003", "sensors.pose_noise=[1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3]",
     "sensors.rate_noise=[1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2]", "sensors.wrench_noise=0.5",
     "sensors.wrench_bias=[0.1, -0.1, 0.2, 0.01, 0.0, -0.01]", "sensors.pose_bias=[0.001, 0.0, -0.001, 0.0, 0.002, 0.0]"],
])
def test_engines_agree_with_noisy_biased_delayed_sensors(overrides):
    if overrides and overrides[0] == "spatial":  # 3-D: six pose rows of noise and bias, six-component wrist sensors
        scn = load_scenario(ROOT / "scenarios/spatial/spatial_impact.yaml", overrides[1:] + ["simulation.duration=0.6"])
    else:
        scn = load_scenario(ROOT / "scenarios/sensor_noise.yaml", overrides + ["simulation.duration=1.5"])
    python, compiled = simulate(scn, "mic", engine="python"), simulate(scn, "mic", engine="compiled")
    assert_same_run(python, compiled)
    ps, cs = python.extras["loop_state"]["sensor_state"], compiled.extras["loop_state"]["sensor_state"]
    if scn.sensors.delay:
        np.testing.assert_allclose(cs, ps, rtol=1e-8, atol=1e-9)
    else:
        assert ps is None and cs is None


@needs_engine
@pytest.mark.parametrize("controller, overrides", [
    ("mic", ["grasps.1.compliance_frame=end_effector"]),  # the wrist-mounted RCC
    ("mic", ["estimator.type=low_pass", "estimator.cutoff=20.0"]),
    ("mic", ["estimator.formula=velocity_difference"]),  # Eq. 14a
    ("mic", ["controllers.mic.W=[1.0, 2.0, 0.5, 1.5]", "controllers.mic.F_int=[5.0, 0.0, -5.0, 0.0]"]),  # Eq. 12, 15
    ("oic", ["controllers.oic.W=[1.0, 2.0, 0.5, 1.5]", "controllers.oic.F_int=[5.0, 0.0, -5.0, 0.0]"]),
    ("ic", ["controllers.ic.M_d=[5.0, 5.0, 5.0]"]),  # a controller's own impedance
    ("mic", ["simulation.integrator=rk2"]),
    ("mic", ["simulation.integrator=euler", "simulation.step=0.0002"]),
    ("mic", ["simulation.step=0.00025"]),  # four RK4 substeps per sample
    ("mic", ["gravity=[0.0, -1.0]"]),
    ("mic", ["external_wrench=[1.0, -2.0, 0.3]"]),  # F_o
])
def test_engines_agree_on_every_option_of_the_loop(controller, overrides):
    # the paths no shipped scenario takes, each through the impact
    scn = load_scenario(ROOT / "scenarios/impact.yaml", overrides + ["simulation.duration=1.5"])
    assert_same_run(simulate(scn, controller, engine="python"), simulate(scn, controller, engine="compiled"))


@needs_engine
@pytest.mark.parametrize("path, controller, overrides", [
    ("spatial_impact", "mic", ["impedance.orientation=rotation_vector"]),  # the rotation vector with a moving base
    ("spatial_impact", "oic", ["impedance.orientation=rotation_vector", "estimator.formula=velocity_difference"]),
    ("spatial_impact", "mic", ["estimator.type=low_pass", "estimator.cutoff=20.0"]),
    ("spatial_impact", "mic", ["impedance.orientation=rotation_vector", "estimator.type=low_pass", "estimator.cutoff=20.0"]),
    ("spatial_impact", "mic", ["estimator.type=exact"]),
    ("spatial_impact", "mic", ["estimator.formula=velocity_difference"]),  # Eq. 14a in Euler angles
    ("spatial_impact", "mic", ["controllers.mic.W=[1, 2, 1, 1, 1, 1, 1, 1, 2, 1, 1, 1]",
                               "controllers.mic.F_int=[0, 5, 0, 0, 0, 0, 0, -5, 0, 0, 0, 0]"]),  # Eq. 12, 15
    ("spatial_impact", "oic", ["controllers.oic.W=[1, 2, 1, 1, 1, 1, 1, 1, 2, 1, 1, 1]"]),
    ("spatial_impact", "ic", ["controllers.ic.M_d=[5.0, 5.0, 5.0, 0.5, 0.5, 0.5]"]),
    ("spatial_impact", "mic", ["external_wrench=[1.0, -2.0, 0.3, 0.05, 0.0, -0.02]", "gravity=[0.0, 0.0, -0.5]"]),  # F_o, gravity
    ("spatial_impact", "mic", ["simulation.integrator=rk2"]),
    ("spatial_free_motion", "mic", ["impedance.orientation=rotation_vector"]),  # the generalised Jacobian, the rotation vector
    ("spatial_urdf_impact", "mic", ["impedance.orientation=euler"]),  # a pivot's end-effector in Euler angles
    ("spatial_flexible_object", "ic", ["simulation.integrator=euler", "simulation.step=0.0002"]),
])
def test_engines_agree_on_every_3d_option(path, controller, overrides):
    # the 3-D paths no shipped scenario takes, each through the impact
    scn = load_scenario(ROOT / f"scenarios/spatial/{path}.yaml", overrides + ["simulation.duration=0.8"])
    python, compiled = simulate(scn, controller, engine="python"), simulate(scn, controller, engine="compiled")
    assert compiled.extras["control_law"] == "compiled"
    assert_same_run(python, compiled)


@needs_engine
@pytest.mark.parametrize("case", ["planar", "planar_floating", "spatial", "spatial_zero_gains"])
@pytest.mark.parametrize("controller", ["mic", "oic", "ic"])
def test_engines_agree_on_redundant_arms(case, controller):
    # the dynamically consistent law with its null-space posture, in C++ as in Python: the planar rigid arms with a
    # joint to spare (fixed and free-floating base: the generalised Jacobian) and the 3-D arms with a seventh joint
    from tests.test_redundancy import rigid_redundant, spatial_redundant

    if case == "planar":
        scn = rigid_redundant(["simulation.duration=2.0"])
    elif case == "planar_floating":
        scn = rigid_redundant(["walls=[]", "simulation.duration=1.0"], base={"mode": "free_floating", "mass": 200.0, "inertia": 50.0})
    else:
        gains = [f"controllers.{controller}.null_stiffness=0", f"controllers.{controller}.null_damping=0"] if case.endswith("gains") else []
        scn = spatial_redundant(["simulation.duration=1.0", "base.force_limit=1e5", "base.torque_limit=1e5", *gains])
    compiled, python = simulate(scn, controller), simulate(scn, controller, engine="python")
    assert compiled.extras["control_law"] == "compiled", compiled.extras.get("engine_note")
    assert_same_run(python, compiled)


@needs_engine
@pytest.mark.parametrize("controller", ["mic", "examples.jt_pd_example:JacobianTransposePD"])
def test_both_engines_time_the_controllers_step_at_every_sample(controller):
    """One compute time per sample, from the C++ loop (the built-in law, or the call of a plug-in's Python step) and from
    the Python loop (which shadows the controller's step for the run and leaves it as it was), as the metrics read."""
    from micbench.sim.steps import build_controller

    scn = load_scenario(ROOT / "scenarios/impact.yaml", ["simulation.duration=0.2"])
    ctrl = build_controller(scn, controller)
    for engine in ("python", "compiled"):
        result = simulate(scn, controller_obj=ctrl, engine=engine)
        times = result.extras["controller_times"]
        assert result.extras["engine"] == engine and times.shape == (201,) and np.all(times > 0) and np.all(times < 1.0)
        m = compute_metrics(result)
        assert 0 < m["controller_time_median"] <= m["controller_time_p99"] <= times.max()
        assert "step" not in vars(ctrl)  # (the Python loop's timer is gone)
