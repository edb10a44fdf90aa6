"""The benchmark suite behind ``micbench bench`` (timing is a measurement here, never a test).

Measures, on this machine:

- the real-time factor of ``micbench run scenarios/impact.yaml --no-plot``
  (the whole command, one core) on the compiled and on the Python engine,
  and where the compiled engine's time goes;
- the cost of one Python-engine control step, split into the plant (sensing, the KKT
  solves and the RK stages of :func:`~micbench.sim.integrate_sample`) and the
  controller (its ``step`` alone, on recorded measurements), per controller;
- the real-time factor of every scenario (``simulate`` alone), on both engines;
- the wall time of the whole ``micbench compare ic oic mic``;
- how the step cost grows with the number of arms (2, 3, 4) and of joints
  per arm (2 to 7), on generated scenarios.

:func:`write_bench` writes ``results/bench.md`` with the machine it ran on.
Each timing is the median of ``repeats`` (the machine is shared: expect
±20 %).
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

__all__ = ["step_cost", "real_time_factors", "command_real_time_factor", "engine_profile", "one_core",
           "compare_wall_time", "generated_scenario", "generated_spatial_scenario", "scaling", "engine_scaling", "fitted_exponent",
           "machine",
           "write_bench", "TARGET_REAL_TIME", "TARGET_COMPARE_SECONDS"]

TARGET_REAL_TIME = 20.0
TARGET_SPATIAL_IMPACT = 40.0  # spatial_impact.yaml with MIC, simulate on one core
TARGET_SPATIAL = 25.0         # every other 3-D scenario
TARGET_PANDA_SERVICER = 15.0  # dual_panda_servicer.yaml with MIC (two 7-joint Pandas, redundant), compiled, one core
TARGET_COMPARE_SECONDS = 60.0


def machine():
    """One line: CPU model, core count, Python, numpy, Pinocchio."""
    import numpy
    import pinocchio

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"{cpu}, {cores} cores available, Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"Pinocchio {pinocchio.__version__}, {platform.system()} {platform.release()}")


def _record(scenario, controller, samples):
    """Run ``samples`` control samples; return the loop's pieces and what each sample saw."""
    from micbench.plant import make_plant
    from micbench.sim.sensors import SensorModel
    from micbench.sim.steps import build_controller, control_sample, integrate_sample

    plant = make_plant(scenario)
    ctrl = controller(scenario) if isinstance(controller, type) else build_controller(scenario, controller)
    sensors = SensorModel(scenario.sensors, scenario.simulation.control_rate, scenario.seed)
    q, v = plant.initial_state()
    u, state = np.zeros(plant.nu), None
    seen = []
    for k in range(samples):
        t = k / scenario.simulation.control_rate
        cs = control_sample(plant, ctrl, sensors, t, q, v, state, u)
        seen.append((t, cs.measurement, state if state is not None else ctrl.initial_state(cs.measurement), q, v, u))
        state = cs.state
        q, v = integrate_sample(plant, scenario.simulation, q, v, cs.u, cs.after.qdd)
        u = cs.u
    return plant, ctrl, sensors, seen


def step_cost(scenario, controller, *, samples=300, repeats=5):
    """Median cost (s) of one control step's plant part and controller part.

    The controller part is ``ctrl.step`` on the recorded measurements; the
    plant part is the rest of a sample: sensing (``Plant.prepare``, two
    solves, the measured pose) and :func:`~micbench.sim.integrate_sample`.

    Returns
    -------
    dict
        ``plant``, ``controller`` (s per step), ``samples``.
    """
    from micbench.sim.steps import integrate_sample

    plant, ctrl, _, seen = _record(scenario, controller, samples)
    sim = scenario.simulation
    ctrl_times, plant_times = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        for t, meas, state, q, v, u in seen:
            ctrl.step(t, meas, state)
        ctrl_times.append((time.perf_counter() - start) / len(seen))
        start = time.perf_counter()
        for t, meas, state, q, v, u in seen:
            prepared = plant.prepare(q, v)
            plant.solve(prepared, u)
            plant.object_pose(q, v)
            after = plant.solve(prepared, u)
            integrate_sample(plant, sim, q, v, u, after.qdd)
        plant_times.append((time.perf_counter() - start) / len(seen))
    return {"plant": statistics.median(plant_times), "controller": statistics.median(ctrl_times), "samples": len(seen)}


def real_time_factors(scenario_paths, controller="mic", *, repeats=1, engine="auto"):
    """``{scenario name: simulated time / wall time}`` of ``simulate`` (median of ``repeats``) on ``engine``."""
    return {name: rtf for name, (rtf, _) in _real_time_factors(scenario_paths, controller, repeats=repeats, engine=engine).items()}


def _real_time_factors(scenario_paths, controller, *, repeats, engine):
    from micbench.scenario.loading import load_scenario
    from micbench.sim.loop import simulate

    out = {}
    for path in scenario_paths:
        scn = load_scenario(path)
        walls = []
        for _ in range(repeats):
            res = simulate(scn, controller, source=str(path), engine=engine)
            walls.append(res.wall_time)
        out[scn.name] = (res.simulated_time / statistics.median(walls) if res.simulated_time else float("nan"), res.extras["engine"])
    return out


class one_core:
    """Pin this process to one core while timing (the issue's "on one core"); a no-op where affinity is unsupported."""

    def __enter__(self):
        self.before = None
        try:
            self.before = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {min(self.before)})
        except (AttributeError, OSError):
            self.before = None
        return self

    def __exit__(self, *exc):
        if self.before is not None:
            os.sched_setaffinity(0, self.before)


def command_real_time_factor(scenario_path="scenarios/impact.yaml", *, engine="auto", repeats=3):
    """Simulated time / wall time of the whole ``micbench run SCENARIO --no-plot`` (load, simulate, metrics,
    files), in process on one core, median of ``repeats`` after one warm-up; and the manifest's engine."""
    import contextlib
    import io
    import json
    import tempfile

    from micbench.cli import main
    from micbench.scenario.loading import load_scenario

    duration = load_scenario(scenario_path).simulation.duration
    walls = []
    with tempfile.TemporaryDirectory() as tmp, one_core():
        for r in range(repeats + 1):
            start = time.perf_counter()
            try:
                with contextlib.redirect_stdout(io.StringIO()):  # (--quiet prints the output folder)
                    main(["run", str(scenario_path), "--no-plot", "--quiet", "--engine", engine, "--out", tmp])
            except SystemExit as exc:
                if exc.code:
                    raise RuntimeError(f"micbench run {scenario_path} exited with {exc.code}") from None
            if r:  # the first is the warm-up (imports)
                walls.append(time.perf_counter() - start)
        used = json.loads((Path(tmp) / "manifest.json").read_text())["engine"]
    return duration / statistics.median(walls), used


def command_seconds(args, *, repeats=3):
    """Median wall time (s) of ``micbench ARGS`` as a whole process (start-up, imports, the work, exit), on one core,
    after one warm-up run (the operating system's file cache)."""
    import subprocess
    import sys

    exe = [sys.executable, "-c", "import sys; from micbench.cli import main; sys.argv[0] = 'micbench'; main()"]
    walls = []
    with one_core():  # (the child inherits the affinity)
        for r in range(repeats + 1):
            start = time.perf_counter()
            done = subprocess.run(exe + list(args), capture_output=True, text=True)
            if done.returncode:
                raise RuntimeError(f"micbench {' '.join(args)} exited with {done.returncode}: {done.stderr.strip()}")
            if r:
                walls.append(time.perf_counter() - start)
    return statistics.median(walls)


def engine_profile(scenario_path="scenarios/impact.yaml", controller="mic"):
    """Where the compiled engine's time goes in one ``simulate``: seconds in the plant (sensing, KKT solves, RK
    stages), the controller, the record, and outside the C++ loop (set-up, desired-motion tables, columns)."""
    from micbench.scenario.loading import load_scenario
    from micbench.sim.loop import simulate

    with one_core():
        res = simulate(load_scenario(scenario_path), controller, engine="compiled")
    timing = dict(res.extras["engine_timing"])
    timing["wall"] = res.wall_time
    timing["samples"] = len(res.signals["t"])
    timing["simulated"] = res.simulated_time
    return timing


def plugin_real_time_factors(scenario_path="scenarios/impact.yaml", *, repeats=3):
    """Real-time factors of controllers whose law runs in Python: the example plug-in and MIC's own law as a plug-in
    (a subclass of ``mic`` that changes nothing), on the Python engine and on the compiled plant, one core, back to back.

    Returns rows ``(label, python engine RTF, compiled plant RTF, control law reported)``.
    """
    from micbench.controllers.mic import MultipleImpedanceController
    from micbench.scenario.loading import load_scenario
    from micbench.sim.loop import simulate
    from micbench.sim.steps import build_controller

    class MICInPython(MultipleImpedanceController):  # (a subclass: the engine does not mirror it, so its law runs in Python)
        pass

    scn = load_scenario(scenario_path)
    makers = [("examples/jt_pd_example.py (JacobianTransposePD)",
               lambda: build_controller(scn, "examples.jt_pd_example:JacobianTransposePD")),
              ("MIC's law written in Python (a subclass of mic)", lambda: MICInPython(scn))]
    rows = []
    with one_core():
        for label, make in makers:
            rtf, law = {}, ""
            for eng in ("python", "compiled"):
                walls = []
                for _ in range(repeats):
                    res = simulate(scn, controller_obj=make(), engine=eng)
                    walls.append(res.wall_time)
                rtf[eng] = res.simulated_time / statistics.median(walls)
                law = res.extras["control_law"] if eng == "compiled" else law
            rows.append((label, rtf["python"], rtf["compiled"], law))
    return rows


def compare_wall_time(jobs=2, *, spatial=False):
    """Wall time (s) of ``micbench compare ic oic mic`` over every planar scenario (and the 3-D ones of
    ``scenarios/spatial`` with ``spatial``), with ``jobs`` workers."""
    from micbench.studies.compare import compare, scenario_files

    paths = scenario_files() + (scenario_files("scenarios/spatial") if spatial else [])
    start = time.perf_counter()
    compare(["ic", "oic", "mic"], paths, jobs=jobs)
    return time.perf_counter() - start


def generated_scenario(n_arms, joints, *, duration=1.0):
    """A valid scenario with ``n_arms`` planar arms of ``joints`` joints each holding one object, as a Scenario.

    The arms stand on a circle of mounts around the object, each folded the
    same way; the object's grasp points are where their end-effectors are at
    t = 0 (so every grasp closes exactly), pivot grasps, no wall. Link
    lengths shrink with the joint count so every arm reaches about 1.4 m.
    """
    from micbench.scenario.loading import scenario_from_dict

    link = 1.4 / joints
    mounts, q0s, ees = [], [], []
    for a in range(n_arms):
        ang = 2 * math.pi * a / n_arms
        mount = np.array([1.6 * math.cos(ang), 1.6 * math.sin(ang)])
        q = np.full(joints, 0.9 / (joints - 1) if joints > 1 else 0.0)
        q[0] = ang + math.pi - 0.45  # point back at the centre, folded by 0.9 rad in all (far from singular)
        phi, p = 0.0, mount.copy()
        for qi in q:
            phi += qi
            p += link * np.array([math.cos(phi), math.sin(phi)])
        mounts.append(mount)
        q0s.append(q)
        ees.append(p)
    centre = np.mean(ees, axis=0)
    grasp_points = [list(map(float, p - centre)) for p in ees]
    links = [{"length": link, "com": link / 2, "mass": 6.0 / joints, "inertia": 0.5 / joints**2, "torque_limit": 1e4}
             for _ in range(joints)]
    data = {
        "name": f"generated_{n_arms}x{joints}", "description": "benchmark: generated arms", "seed": 0, "gravity": [0.0, 0.0],
        "base": {"mode": "fixed", "mass": 500.0, "inertia": 100.0, "pose": [0.0, 0.0, 0.0]},
        "arms": [{"name": f"arm{a + 1}", "mount": [float(mounts[a][0]), float(mounts[a][1]), 0.0],
                  "q0": [float(x) for x in q0s[a]], "qd0": [0.0] * joints, "links": links} for a in range(n_arms)],
        "object": {"mass": 3.0, "inertia": 0.5, "grasp_points": grasp_points,
                   "initial": {"at_grasp": 1, "theta": 0.0, "velocity": [0.0, 0.0, 0.0]}},
        "grasps": [{"arm": a + 1, "point": a + 1, "type": "pivot"} for a in range(n_arms)],
        "walls": [],
        "external_wrench": [0.0, 0.0, 0.0],
        "trajectory": {"type": "exponential", "start": [float(centre[0]), float(centre[1]), 0.0],
                       "final": [float(centre[0]) + 0.05, float(centre[1]), 0.0], "time_constant": 1.0},
        "impedance": {"M_d": [10.0, 10.0, 10.0], "K_d": [300.0, 300.0, 300.0], "K_p": [100.0, 100.0, 100.0]},
        "estimator": {"type": "finite_difference", "formula": "second_difference", "dt": 0.01},
        "simulation": {"duration": duration, "control_rate": 1000.0, "integrator": "rk4", "step": 0.001,
                       "baumgarte_frequency": 50.0, "divergence_speed": 1000.0},
    }
    return scenario_from_dict(data, source=data["name"])


def generated_spatial_data(n_arms, joints, *, duration=0.3):
    """A valid 3-D scenario with ``n_arms`` DH arms of ``joints`` revolute joints each holding one box, as its raw mapping.

    The arms stand on a circle of mounts around the object, each facing the
    centre: joint 1 about the vertical, the others about horizontal axes,
    folded the same way; the object's grasp points are where the
    end-effectors are at t = 0 (pivot grasps, so every grasp closes
    exactly), no wall, a fixed base.
    """
    from micbench.plant.model import RobotModel
    from micbench.scenario.loading import scenario_from_dict

    link = 1.2 / max(joints - 1, 1)
    chain = [{"a": 0.0, "alpha": math.pi / 2, "d": 0.2, "theta0": 0.0, "mass": 4.0, "com": [0.0, 0.0, 0.1],
              "inertia": [0.02, 0.02, 0.01], "torque_limit": 1e4}]
    chain += [{"a": link, "alpha": 0.0, "d": 0.0, "theta0": 0.0, "mass": 6.0 / joints, "com": [-link / 2, 0.0, 0.0],
               "inertia": [0.005, 0.5 / joints**2, 0.5 / joints**2], "torque_limit": 1e4} for _ in range(joints - 1)]
    q0 = [0.0] + ([0.5] + [-1.0 / max(joints - 2, 1)] * (joints - 2) if joints > 1 else [])
    arms = []
    for a in range(n_arms):
        ang = 2 * math.pi * a / n_arms
        arms.append({"name": f"arm{a + 1}", "mount": [1.5 * math.cos(ang), 1.5 * math.sin(ang), 0.0, 0.0, 0.0, ang + math.pi],
                     "q0": q0, "qd0": [0.0] * joints, "dh": chain})
    data = {
        "space": "spatial", "name": f"generated_3d_{n_arms}x{joints}", "description": "benchmark: generated 3-D arms", "seed": 0,
        "gravity": [0.0, 0.0, 0.0],
        "base": {"mode": "fixed", "mass": 500.0, "inertia": [80.0, 80.0, 80.0], "pose": [0.0] * 6, "velocity": [0.0] * 6},
        "arms": arms,
        "object": {"mass": 3.0, "inertia": [0.05, 0.05, 0.05], "grasp_points": [[0.1 * a, 0.0, 0.0] for a in range(n_arms)],
                   "initial": {"at_grasp": 1, "orientation": [0.0, 0.0, 0.0], "velocity": [0.0] * 6}},
        "grasps": [{"arm": a + 1, "point": a + 1, "type": "pivot"} for a in range(n_arms)],
        "walls": [], "external_wrench": [0.0] * 6,
        "trajectory": {"type": "exponential", "start": [0.0] * 6, "final": [0.02, 0.0, 0.0, 0.0, 0.0, 0.0], "time_constant": 1.0},
        "impedance": {"M_d": [10.0, 10.0, 10.0, 1.0, 1.0, 1.0], "K_d": [300.0, 300.0, 300.0, 30.0, 30.0, 30.0],
                      "K_p": [100.0, 100.0, 100.0, 10.0, 10.0, 10.0], "orientation": "euler"},
        "estimator": {"type": "finite_difference", "formula": "second_difference", "dt": 0.01},
        "simulation": {"duration": duration, "control_rate": 1000.0, "integrator": "rk4", "step": 0.001,
                       "baumgarte_frequency": 50.0, "divergence_speed": 1000.0},
    }
    # where the end-effectors are at t = 0: the grasp points, about their centroid, and the desired motion from there
    robot = RobotModel(scenario_from_dict(data, source=data["name"]))
    q = np.concatenate([arm["q0"] for arm in arms])
    robot.update(q, np.zeros(len(q)))
    ees = np.array([robot.data.oMf[f].translation for f in robot.frames["ee"]])
    centre = ees.mean(axis=0)
    data["object"]["grasp_points"] = [[float(c) for c in p - centre] for p in ees]
    data["trajectory"]["start"] = [*map(float, centre), 0.0, 0.0, 0.0]
    data["trajectory"]["final"] = [float(centre[0]) + 0.02, *map(float, centre[1:]), 0.0, 0.0, 0.0]
    return data


def generated_spatial_scenario(n_arms, joints, *, duration=0.3):
    """:func:`generated_spatial_data` as a Scenario."""
    from micbench.scenario.loading import scenario_from_dict

    data = generated_spatial_data(n_arms, joints, duration=duration)
    return scenario_from_dict(data, source=data["name"])


class _ZeroLaw:
    """Zero commands from a plug-in the compiled plant calls: the plant's cost where no task-space law can run."""

    name = "zero"
    uses_estimator = False

    def __init__(self, nu, pose_size):
        self.nu, self.pose_size = nu, pose_size

    def initial_state(self, measurement):
        return np.zeros(0)

    def step(self, t, measurement, state):
        return np.zeros(self.nu), state, {"contact_force_estimate": np.full(self.pose_size, np.nan)}


def engine_scaling(arms=(2, 3, 4), joints=range(2, 8), controller="mic", *, repeats=3):
    """Step cost of the compiled engine against size, on generated scenarios in the plane and in 3-D.

    One row per (space, arms, joints): the degrees of freedom (the plant's
    coordinates), the plant's cost per control sample (sensing, the KKT
    solves, four RK4 stages) and the built-in law's where it runs (a square
    J_C: two joints per planar arm with pivots, three per 3-D arm with pivots
    and at least three arms); elsewhere the plant is timed under zero
    commands from a plug-in, and the law's column is empty. Medians of
    ``repeats`` runs of 300 samples on one core, from the engine's own
    counters.
    """
    from micbench.plant.plant import Plant
    from micbench.sim.loop import simulate
    from micbench.sim.steps import build_controller

    rows = []
    with one_core():
        for space, make in (("planar", lambda n, j: generated_scenario(n, j, duration=0.3)), ("spatial", generated_spatial_scenario)):
            for n in arms:
                for j in joints:
                    scn = make(n, j)
                    plant = Plant(scn)
                    ctrl = build_controller(scn, controller)
                    probe = simulate(scn, controller_obj=ctrl, engine="compiled")
                    law = controller if probe.extras["control_law"] == "compiled" and probe.status == "ok" else "zero"
                    plant_us, law_us = [], []
                    for _ in range(repeats):
                        obj = build_controller(scn, controller) if law != "zero" else _ZeroLaw(plant.nu, scn.geometry.pose_size)
                        res = simulate(scn, controller_obj=obj, engine="compiled")
                        samples = len(res.signals["t"])
                        plant_us.append(1e6 * res.extras["engine_timing"]["plant"] / samples)
                        law_us.append(1e6 * res.extras["engine_timing"]["controller"] / samples)
                    note = "" if law != "zero" else one_line_reason(probe, controller)
                    if plant._reduce_rows:  # (an arm with fewer joints than its grasp's rows: J_c's rows repeat)
                        note = ("over-constrained: J_c reduced to its row space (an SVD) at each evaluation; " + note).rstrip("; ")
                    rows.append({"space": space, "arms": n, "joints per arm": j, "dof": plant.nq, "reduced": plant._reduce_rows,
                                 "plant (µs)": statistics.median(plant_us),
                                 "controller (µs)": statistics.median(law_us) if law != "zero" else float("nan"), "note": note})
    return rows


def one_line_reason(result, controller):
    """Why a probe run's law could not be timed: its stop, or that the engine ran it in Python."""
    if result.status != "ok":
        text = result.message.split(": ", 1)[-1]  # ("controller failed at t = 0.000 s: mic: ...")
        return text if len(text) <= 70 else text[:67] + "..."
    return f"{controller}: its law ran in Python"


def fitted_exponent(dof, cost):
    """b of cost = a dof^b, the least-squares line through (log dof, log cost)."""
    return float(np.polyfit(np.log(np.asarray(dof, float)), np.log(np.asarray(cost, float)), 1)[0])


def scaling(arms=(2, 3, 4), joints=range(2, 8), controller="mic", *, samples=200, repeats=3):
    """Step cost (plant, controller) on generated scenarios, one row per (arms, joints).

    Planar pivot grasps control two coordinates per end-effector, so the
    task-space controllers (square J_C) run only with two joints per arm;
    for more the plant is timed under ``jt_pd`` style zero commands and the
    controller column says why it is empty.
    """
    from micbench.errors import MicbenchError

    rows = []
    for n in arms:
        for j in joints:
            scn = generated_scenario(n, j)
            try:
                cost = step_cost(scn, controller, samples=samples, repeats=repeats)
                rows.append({"arms": n, "joints per arm": j, "coordinates": len(scn.arms) * j + 3,
                             "plant (µs)": 1e6 * cost["plant"], "controller (µs)": 1e6 * cost["controller"], "note": ""})
            except MicbenchError as exc:
                cost = step_cost(scn, _ZeroTorque, samples=samples, repeats=repeats)
                rows.append({"arms": n, "joints per arm": j, "coordinates": len(scn.arms) * j + 3,
                             "plant (µs)": 1e6 * cost["plant"], "controller (µs)": float("nan"),
                             "note": (f"{controller}: J_C not square (plant timed under zero torques)" if "not square" in str(exc)
                                      else f"{controller}: {str(exc)[:60]}")})
    return rows


class _ZeroTorque:
    """A do-nothing controller (zero torques) to time the plant where a task-space law cannot run."""

    name = "zero"

    def __init__(self, scenario, **_):
        self.n = sum(len(a.links) for a in scenario.arms) + (3 if scenario.base.mode == "free_flying" else 0)

    def initial_state(self, measurement):
        return np.zeros(0)

    def step(self, t, measurement, state):
        return np.zeros(self.n), state, {"contact_force_estimate": np.zeros(3)}


def mujoco_mjcf(model, *, timestep=0.001, integrator="RK4"):
    """MJCF of an open-chain Pinocchio model of micbench's (a plant's ``model``): the same bodies and joints, for MuJoCo.

    One MuJoCo body per moving body: its placement in its parent's frame (Pinocchio's joint placement), its mass,
    centre of mass and inertia tensor (``fullinertia``, about the CM, in the joint's frame) and its joint: a revolute
    joint is a hinge about its axis, a planar body's prismatic joints slides, and a free body (micbench's translation
    joint followed by its spherical ZYX joint) MuJoCo's free joint, whose coordinates are a position and a quaternion
    (tests/test_independent_dynamics.py maps the two and checks this model against MuJoCo's reading of the scenario).
    A massless joint's only child at its origin shares its body (a planar body's x, y and theta joints: one body with
    three joints, applied in order, as MuJoCo does).
    Frames (end-effectors, grasp points) are left out; no geometry, no contact, no damping, no armature. The gravity is
    the model's.

    Raises
    ------
    ValueError
        For a joint micbench's model builder does not make.
    """
    import xml.etree.ElementTree as ElementTree

    import pinocchio as pin

    hinge = {"JointModelRX": (1, 0, 0), "JointModelRY": (0, 1, 0), "JointModelRZ": (0, 0, 1)}
    slide = {"JointModelPX": (1, 0, 0), "JointModelPY": (0, 1, 0)}
    body_of = {0: None}  # Pinocchio joint -> the MuJoCo body (an xml element) that carries it
    worldbody = ElementTree.Element("worldbody")

    def numbers(values):
        return " ".join(repr(float(x)) for x in values)

    def placement(element, M):
        quat = pin.Quaternion(M.rotation).coeffs()  # (x, y, z, w)
        element.set("pos", numbers(M.translation))
        element.set("quat", numbers([quat[3], quat[0], quat[1], quat[2]]))

    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        parent = body_of[int(model.parents[j])]
        M = model.jointPlacements[j]
        if kind == "JointModelTranslation":  # (a free body's first half: its body is the spherical joint's)
            if parent is not None or not M.isIdentity():
                raise ValueError(f"joint {model.names[j]}: a translation joint off the universe's origin")
            body_of[j] = "translation"
            continue
        if parent == "translation":
            if kind != "JointModelSphericalZYX" or not M.isIdentity():
                raise ValueError(f"joint {model.names[j]}: a translation joint not followed by a spherical ZYX joint")
            parent = None
        p = int(model.parents[j])
        if p and body_of[p] is not None and body_of[p] != "translation" and not model.inertias[p].mass and M.isIdentity() \
                and list(model.parents).count(p) == 1:
            body = body_of[p]  # (a massless joint's only child, at its origin: one body, its joints in order; a planar body)
        else:
            body = ElementTree.SubElement(worldbody if parent is None else parent, "body", name=model.names[j])
            placement(body, M)
        if kind == "JointModelSphericalZYX":
            if body_of[int(model.parents[j])] != "translation":
                raise ValueError(f"joint {model.names[j]}: a spherical joint without its translation")
            ElementTree.SubElement(body, "freejoint", name=model.names[j])
        elif kind in hinge or kind == "JointModelRevoluteUnaligned":
            axis = hinge.get(kind) or np.asarray(model.joints[j].axis, float)
            ElementTree.SubElement(body, "joint", name=model.names[j], type="hinge", axis=numbers(axis))
        elif kind in slide:
            ElementTree.SubElement(body, "joint", name=model.names[j], type="slide", axis=numbers(slide[kind]))
        else:
            raise ValueError(f"joint {model.names[j]}: MuJoCo's model of a {kind} is not written here")
        Y = model.inertias[j]
        if Y.mass > 0:
            I = Y.inertia
            ElementTree.SubElement(body, "inertial", pos=numbers(Y.lever), mass=repr(float(Y.mass)),
                                   fullinertia=numbers([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))
        body_of[j] = body
    root = ElementTree.Element("mujoco", model=model.name or "micbench")
    ElementTree.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", balanceinertia="false")
    ElementTree.SubElement(root, "option", timestep=repr(float(timestep)), integrator=integrator,
                           gravity=numbers(model.gravity.linear))
    root.append(worldbody)
    return ElementTree.tostring(root, encoding="unicode")


def mujoco_reference(scenario_path="scenarios/spatial/spatial_impact.yaml", *, steps=2000, repeats=5):
    """MuJoCo's step time beside micbench's plant evaluation on the same open-chain model, one core.

    The model: the scenario's plant model (base, arms and object as free bodies; no grasps, no wall) as MJCF
    (:func:`mujoco_mjcf`), at the scenario's time step, from the scenario's initial state with zero torques. Timed,
    each the median of ``repeats`` runs of ``steps`` calls: ``mj_forward`` (one evaluation of the dynamics),
    ``mj_step`` with MuJoCo's RK4 (four evaluations, like micbench's RK4) and with its default Euler; micbench's
    evaluation of the same open chain in Python (Pinocchio's computeAllTerms, H^-1 (tau - C): the plant's own
    solve where it has no grasp) and the plant's ``acceleration`` with its grasps (the KKT solve an RK4 stage makes).

    Returns
    -------
    dict
        ``available`` False and ``reason`` where ``mujoco`` cannot be imported; else ``mujoco`` (its version),
        ``dof``, ``timestep``, ``integrator`` (the scenario's), ``steps``, ``repeats`` and the costs in seconds per call: ``mj_forward``,
        ``mj_step_rk4``, ``mj_step_euler``, ``open_chain`` and ``plant``.
    """
    try:
        import mujoco
    except ImportError as exc:
        return {"available": False, "reason": f"mujoco is not installed ({exc}); it comes with the test extra: "
                                              "pip install -e '.[test]'"}
    import pinocchio as pin

    from micbench.plant import make_plant
    from micbench.plant.model import symmetric_mass_matrix
    from micbench.scenario.loading import load_scenario

    scn = load_scenario(scenario_path)
    plant = make_plant(scn)
    model, data = plant.model, plant.data
    dt = scn.simulation.step
    q0, v0 = plant.initial_state()
    u = np.zeros(plant.nu)
    out = {"available": True, "mujoco": mujoco.__version__, "dof": model.nv, "timestep": dt,
           "integrator": scn.simulation.integrator, "steps": steps, "repeats": repeats}

    def median_time(run):
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            run()
            walls.append((time.perf_counter() - start) / steps)
        return statistics.median(walls)

    with one_core():
        for name, integrator in (("rk4", "RK4"), ("euler", "Euler")):
            m = mujoco.MjModel.from_xml_string(mujoco_mjcf(model, timestep=dt, integrator=integrator))
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            out[f"mj_step_{name}"] = median_time(lambda m=m, d=d: mujoco.mj_step(m, d, steps))
        d = mujoco.MjData(m)
        out["mj_forward"] = median_time(lambda: [mujoco.mj_forward(m, d) for _ in range(steps)])

        def open_chain():
            tau = np.zeros(model.nv)
            for _ in range(steps):
                pin.computeAllTerms(model, data, q0, v0)
                np.linalg.solve(symmetric_mass_matrix(data.M), tau - data.nle)

        out["open_chain"] = median_time(open_chain)
        out["plant"] = median_time(lambda: [plant.acceleration(q0, v0, u) for _ in range(steps)])
    return out


def _mujoco_section(w, quick, engine_plant_per_sample=None):
    """results/bench.md's section of MuJoCo's step beside micbench's plant (``w``: the writer)."""
    ref = mujoco_reference(steps=500 if quick else 2000, repeats=3 if quick else 5)
    w("\n## MuJoCo's step beside micbench's plant (a reference)\n\n")
    if not ref["available"]:
        w(f"Not measured: {ref['reason']}.\n")
        return ref
    us = 1e6
    w(f"The open chain of `spatial_impact.yaml` ({ref['dof']} coordinates: the free-flying base, two 6-joint DH arms, "
      "the box as a free body; no grasps, no wall), written as MJCF from the plant's Pinocchio model "
      "(`benchmarks/bench.py: mujoco_mjcf`; `tests/test_independent_dynamics.py` holds it to the plant within 1e-8), "
      f"MuJoCo {ref['mujoco']}, time step {1e3 * ref['timestep']:g} ms, one core, from the initial state under zero "
      f"torques; medians of {ref['repeats']} runs of {ref['steps']} calls. A control sample of micbench's loop is one "
      f"{ref['integrator'].upper()} step of the plant plus the sensing.\n\n"
      "| what | per evaluation of the dynamics (µs) | per time step (µs) |\n|---|---|---|\n"
      f"| MuJoCo `mj_step`, RK4 (four evaluations) | {us * ref['mj_step_rk4'] / 4:.1f} | {us * ref['mj_step_rk4']:.1f} |\n"
      f"| MuJoCo `mj_step`, Euler (its default) | {us * ref['mj_step_euler']:.1f} | {us * ref['mj_step_euler']:.1f} |\n"
      f"| MuJoCo `mj_forward` | {us * ref['mj_forward']:.1f} | - |\n"
      f"| micbench in Python, the same open chain: Pinocchio's `computeAllTerms`, H^-1 (tau - C) | "
      f"{us * ref['open_chain']:.1f} | {4 * us * ref['open_chain']:.1f} (four, RK4) |\n"
      f"| micbench's Python plant with its grasps: `Plant.acceleration` (frames, KKT solve) | {us * ref['plant']:.1f} | "
      f"{4 * us * ref['plant']:.1f} (four, RK4) |\n")
    if engine_plant_per_sample is not None:
        w(f"| micbench's compiled plant with its grasps, per control sample of `spatial_impact.yaml` under MIC (sensing, "
          f"five KKT solves, four RK4 stages; the engine's counters, above) | - | {us * engine_plant_per_sample:.1f} |\n")
    w("\nMuJoCo evaluates the open chain only: micbench's grasps are exact constraints solved with the dynamics (a KKT "
      "system), where MuJoCo's equality constraints are soft. A reference for the cost of the dynamics, not a race.\n")
    return ref


def profile_run(scenario_path="scenarios/impact.yaml", controller="mic", top=12):
    """Where the time of one ``simulate`` goes: cProfile's top functions by own time, as (function, calls, share)."""
    import cProfile
    import pstats

    from micbench.scenario.loading import load_scenario
    from micbench.sim.loop import simulate

    scn = load_scenario(scenario_path)
    prof = cProfile.Profile()
    prof.enable()
    simulate(scn, controller, engine="python")
    prof.disable()
    stats = pstats.Stats(prof)
    total = sum(v[2] for v in stats.stats.values())
    rows = []
    for (file, line, func), (cc, nc, tt, ct, _) in sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]:
        where = f"{Path(file).name}:{line} {func}" if file != "~" else func
        rows.append((where, nc, tt / total))
    return rows


def _profile_table(w, prof, what):
    """The compiled engine's own counters of one run as a Markdown table (``w``: the writer)."""
    n = prof["samples"]
    w(f"\nWhere the compiled engine's time goes ({what}; {n} control samples, "
      f"{prof['simulated'] / prof['wall']:.1f}x real time in this run):\n\n"
      "| part | total (ms) | per control sample (µs) | share |\n|---|---|---|---|\n")
    kin, kkt = prof["plant_kinematics"], prof["plant_kkt"]
    parts = [("plant, Pinocchio's algorithms: nonLinearEffects, crba, frame placements (4 evaluations per sample: the sensed "
              "state, three RK4 stages)", kin),
             ("plant, the KKT solves (pinocchio::forwardDynamics, 5 per sample)", kkt),
             ("plant, the rest: grasp, wall and bushing forces, frame Jacobians, RK4 arithmetic", prof["plant"] - kin - kkt),
             ("controller: the law's object and system levels, its estimator, its own robot model", prof["controller"]),
             ("record: end-effector kinematics and the logged row", prof["record"]),
             ("outside the C++ loop: set-up, desired-motion tables, columns (Python)", prof["outside_loop"])]
    rest = prof["wall"] - sum(t for _, t in parts)
    parts.append(("the loop's own bookkeeping", rest))
    for label, sec in parts:
        w(f"| {label} | {1e3 * sec:.1f} | {1e6 * sec / n:.1f} | {100 * sec / prof['wall']:.0f} % |\n")


def write_bench(out=Path("results/bench.md"), *, quick=False, jobs=2, progress=print):
    """Run the whole suite and write ``out`` (Markdown), atomically. Returns the text.

    ``quick`` shortens it (two controllers' step costs, three scenarios, no
    comparison, a smaller scaling grid) for a smoke run.
    """
    import io

    from micbench.output.files import atomic_write_text
    from micbench.scenario.loading import load_scenario
    from micbench.studies.compare import scenario_files

    text = io.StringIO()
    w = text.write
    targets = []  # (what, figure, target, met or None when the target is to state the figure)
    planar_simulate = float("nan")
    w("# micbench benchmarks\n\nGenerated by `micbench bench`" + (" --quick" if quick else "") + f" on: {machine()}.\n")
    w("Medians of repeated timings on a shared machine: expect ±20 % between runs. "
      "Targets: at least 20x real time on impact.yaml; the full three-controller comparison under 60 s on 2 cores.\n\n")

    progress("micbench run scenarios/impact.yaml, the whole process ...")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        whole = command_seconds(["run", "scenarios/impact.yaml", "-q", "--out", tmp], repeats=2 if quick else 5)
        no_plot = command_seconds(["run", "scenarios/impact.yaml", "-q", "--no-plot", "--out", tmp], repeats=2 if quick else 5)
    helps = command_seconds(["--help"], repeats=2 if quick else 11)  # (0.15 s each: more repeats against the VM's noise)
    w("## The first command, as a whole process on one core\n\n"
      "Start-up, imports, the run, its files, exit; median of 5 after a warm-up (`--help`: of 11).\n\n"
      "| command | seconds | target |\n|---|---|---|\n"
      f"| `micbench run scenarios/impact.yaml` (figure included) | {whole:.2f} | 0.7 s: {'met' if whole <= 0.7 else 'missed'} |\n"
      f"| `micbench run scenarios/impact.yaml --no-plot` | {no_plot:.2f} | - |\n"
      f"| `micbench --help` | {helps:.2f} | 0.2 s: {'met' if helps <= 0.2 else 'missed'} |\n\n")
    targets.append(("`micbench run scenarios/impact.yaml`, the whole process with the figure, one core", f"{whole:.2f} s", "0.7 s",
                    whole <= 0.7))
    targets.append(("`micbench --help`, the whole process", f"{helps:.2f} s", "0.2 s", helps <= 0.2))

    progress("micbench run scenarios/impact.yaml --no-plot ...")
    from micbench.engine import compiled as fastloop

    w("## `micbench run scenarios/impact.yaml --no-plot` on one core (target: 20x real time)\n\n"
      "The whole command in process (load, simulate, metrics, the four files), median of 3 after a warm-up.\n\n"
      "| engine | real-time factor | 10 s simulated in (s) | target 20x |\n|---|---|---|---|\n")
    engines = ("compiled", "python") if fastloop.available() else ("python",)
    for eng in engines:
        f, _ = command_real_time_factor("scenarios/impact.yaml", engine=eng, repeats=2 if quick else 3)
        w(f"| {eng} | {f:.1f}x | {10.0 / f:.2f} | {'met' if f >= TARGET_REAL_TIME else 'missed'} |\n")
    if not fastloop.available():
        w(f"\nThe compiled engine is not available here: {fastloop.unavailable_reason()}\n")
    else:
        prof = engine_profile()
        _profile_table(w, prof, "`simulate` of impact.yaml with MIC, one core")
        planar_simulate = prof["simulated"] / prof["wall"]

    if fastloop.available():
        progress("plug-ins on the compiled plant ...")
        w("\n## Plug-ins on the compiled plant (impact.yaml, one core)\n\n"
          "A controller the engine does not mirror runs on the compiled plant and integrator, its `step` called in "
          "Python once per control sample (`control_law: python` in the manifest). Median of 3 `simulate` runs each.\n\n"
          "| controller | Python engine | compiled plant | speed-up | target 10x (the example) |\n|---|---|---|---|---|\n")
        for i, (label, f_py, f_c, _) in enumerate(plugin_real_time_factors(repeats=2 if quick else 3)):
            target = ("met" if f_c >= 10 else "missed") if i == 0 else "-"
            targets.append((f"{label} on impact.yaml, the compiled plant", f"{f_c:.1f}x real time (Python engine {f_py:.1f}x)",
                            "10x" if i == 0 else "state it", f_c >= 10 if i == 0 else None))
            w(f"| {label} | {f_py:.2f}x | {f_c:.2f}x | {f_c / f_py:.1f}x | {target} |\n")

    progress("step cost per controller (Python engine) ...")
    impact = load_scenario("scenarios/impact.yaml")
    w("\n## One Python-engine control step on impact.yaml (1 kHz, RK4 at 1 ms: four plant evaluations per step)\n\n")
    w("| controller | plant (µs) | controller (µs) | total (µs) | real-time factor of the loop | budget at 20x (µs) |\n"
      "|---|---|---|---|---|---|\n")
    for ctrl in (("ic", "mic") if quick else ("ic", "oic", "mic")):
        c = step_cost(impact, ctrl, samples=200 if quick else 500, repeats=3 if quick else 5)
        total = c["plant"] + c["controller"]
        w(f"| {ctrl} | {1e6 * c['plant']:.0f} | {1e6 * c['controller']:.0f} | {1e6 * total:.0f} | "
          f"{impact.simulation.control_period / total:.2f}x | {1e6 * impact.simulation.control_period / TARGET_REAL_TIME:.0f} |\n")

    progress("real-time factor per scenario ...")
    paths = scenario_files()
    if quick:
        paths = [p for p in paths if Path(p).stem in ("impact", "rigid_impact", "free_motion")]
    rtf_auto = _real_time_factors(paths, "mic", repeats=1, engine="auto")
    rtf_python = _real_time_factors(paths, "mic", repeats=1, engine="python")
    w("\n## Real-time factor of `simulate` per scenario (MIC)\n\n"
      "`auto` is what `micbench run` uses: the compiled engine where it can run the scenario.\n\n"
      "| scenario | auto | engine | python | speed-up | target 20x (auto) |\n|---|---|---|---|---|---|\n")
    for name, (f, eng) in rtf_auto.items():
        fp = rtf_python[name][0]
        w(f"| {name} | {f:.2f}x | {eng} | {fp:.2f}x | {f / fp:.1f}x | {'met' if f >= TARGET_REAL_TIME else 'missed'} |\n")

    progress("3-D scenarios ...")
    spatial_paths = scenario_files("scenarios/spatial")
    if quick:
        spatial_paths = [p for p in spatial_paths if Path(p).stem == "spatial_impact"] or spatial_paths[:1]
    with one_core():
        rtf3_auto = _real_time_factors(spatial_paths, "mic", repeats=1 if quick else 3, engine="auto")
        rtf3_python = _real_time_factors(spatial_paths, "mic", repeats=1, engine="python")
    w("\n## Real-time factor of `simulate` per 3-D scenario (MIC, one core)\n\n"
      "Simulated time (to the stop, for a run that diverges) over wall time, median of 3; the Python engine once.\n\n"
      "| scenario | auto | engine | python | speed-up | target |\n|---|---|---|---|---|---|\n")
    for name, (f, eng) in rtf3_auto.items():
        fp = rtf3_python[name][0]
        goal = {"spatial_impact": TARGET_SPATIAL_IMPACT, "dual_panda_servicer": TARGET_PANDA_SERVICER}.get(name, TARGET_SPATIAL)
        targets.append((f"`{name}.yaml` with MIC, `simulate` on one core", f"{f:.1f}x real time (Python engine {fp:.2f}x)",
                        f"{goal:g}x", f >= goal))
        w(f"| {name} | {f:.2f}x | {eng} | {fp:.2f}x | {f / fp:.1f}x | {goal:g}x: {'met' if f >= goal else 'missed'} |\n")
    spatial_plant = None  # (the compiled plant's cost per control sample of spatial_impact.yaml, for MuJoCo's section)
    if fastloop.available():
        step_name = next((Path(p) for p in spatial_paths if Path(p).stem == "spatial_impact"), Path(spatial_paths[0]))
        prof = engine_profile(str(step_name))
        _profile_table(w, prof, f"`simulate` of {step_name.name} with MIC, one core")
        if step_name.stem == "spatial_impact":
            spatial_plant = prof["plant"] / prof["samples"]

    progress("MuJoCo's step on the same open chain ...")
    ref = _mujoco_section(w, quick, spatial_plant)
    if ref["available"]:
        figure = f"{1e6 * ref['mj_step_rk4']:.1f} µs per RK4 step of {1e3 * ref['timestep']:g} ms"
        if spatial_plant is not None:
            figure += f" (micbench's compiled plant: {1e6 * spatial_plant:.1f} µs per control sample, with its grasps)"
        targets.append(("MuJoCo's `mj_step` on `spatial_impact.yaml`'s open chain, one core (a reference)", figure, "state it",
                        None))

    if not quick:
        progress("the whole comparison ...")
        wall = compare_wall_time(jobs=jobs)
        both = compare_wall_time(jobs=jobs, spatial=True)
        n_planar, n_spatial = len(scenario_files()), len(scenario_files("scenarios/spatial"))
        w(f"\n## `micbench compare ic oic mic`, {jobs} workers\n\n"
          f"Over the {n_planar} planar scenarios: {wall:.1f} s wall (target {TARGET_COMPARE_SECONDS:g} s: "
          f"{'met' if wall <= TARGET_COMPARE_SECONDS else 'missed'}). Over the {n_planar} planar and the {n_spatial} 3-D "
          f"scenarios: {both:.1f} s wall.\n")
        targets.append((f"`micbench compare ic oic mic` over the {n_planar} planar and {n_spatial} 3-D scenarios, {jobs} workers",
                        f"{both:.1f} s ({wall:.1f} s for the planar ones)", "state it", None))

    if fastloop.available():
        progress("step cost against size (compiled engine) ...")
        rows = engine_scaling(arms=(2, 3) if quick else (2, 3, 4), joints=(2, 3) if quick else range(2, 8), repeats=1 if quick else 3)
        w("\n## Step cost against size on generated scenarios (compiled engine, one core)\n\n"
          "Planar: arms of revolute joints on a circle around the object, pivots (`generated_scenario`); 3-D: DH arms "
          "(joint 1 vertical, the rest horizontal) on a circle, pivots (`generated_spatial_scenario`); fixed base, RK4 at "
          "1 ms. Per control sample, from the engine's counters (median of 3 runs of 300 samples): the plant (sensing, five "
          "KKT solves, four RK4 stages) and MIC where its law runs compiled (a square J_C); elsewhere the plant runs under "
          "zero commands.\n\n"
          "| space | arms | joints per arm | degrees of freedom | plant (µs) | MIC (µs) | note |\n|---|---|---|---|---|---|---|\n")
        for r in rows:
            ctrl = "-" if math.isnan(r["controller (µs)"]) else f"{r['controller (µs)']:.1f}"
            w(f"| {r['space']} | {r['arms']} | {r['joints per arm']} | {r['dof']} | {r['plant (µs)']:.1f} | {ctrl} | {r['note']} |\n")
        fits = []
        for space in ("planar", "spatial"):
            sel = [r for r in rows if r["space"] == space and not r["reduced"]]
            if len(sel) < 2:
                continue
            b = fitted_exponent([r["dof"] for r in sel], [r["plant (µs)"] for r in sel])
            fits.append(f"{'2-D' if space == 'planar' else '3-D'} {b:.2f} (DOF {min(r['dof'] for r in sel)}-{max(r['dof'] for r in sel)}, "
                        f"{len(sel)} sizes)")
        w(f"\nFitted exponent b of the plant's cost = a DOF^b (least squares in log-log), over the sizes whose grasps are not "
          f"over-constrained: {'; '.join(fits)}. The over-constrained ones (3-D arms of two joints on pivots) pay an SVD per "
          "evaluation and are left out of the fit.\n")
        targets.append(("Step cost against size, 2-4 arms, 2-7 joints, 2-D and 3-D", "exponent " + "; ".join(fits), "state it", None))

    progress("profile ...")
    w("\n## Where the Python engine's time goes (cProfile of one impact.yaml run with MIC, own time)\n\n| function | calls | share |\n|---|---|---|\n")
    for where, calls, share in profile_run():
        w(f"| `{where}` | {calls} | {100 * share:.1f} % |\n")
    if fastloop.available():
        targets.insert(0, ("Planar `impact.yaml` with MIC, `simulate` on one core", f"{planar_simulate:.1f}x real time", "80x",
                           planar_simulate >= 80))
    body = text.getvalue()
    head, _, rest = body.partition("## The first command")
    table = ("## Targets\n\nEach target of the engine's speed work, with the figure measured below.\n\n"
             "| what | figure | target | |\n|---|---|---|---|\n"
             + "".join(f"| {what} | {fig} | {goal} | {'met' if ok else 'missed' if ok is not None else 'stated'} |\n"
                       for what, fig, goal, ok in targets) + "\n")
    body = head + table + "## The first command" + rest
    atomic_write_text(Path(out), body)
    return body
