"""The compiled engine: the planar loop of :func:`micbench.sim.simulate` in C++.

``micbench/_engine.cpp`` runs the same sampled loop as the Python engine
(sense under the held command, the controller, the actuator limits, the
fixed-step integration, the divergence checks) with Pinocchio's C++
algorithms, which the Python plant calls through its bindings (the C++
side computes the mass matrix, nonlinear terms, Jacobians and frame
accelerations with ``crba``, ``nonLinearEffects``, ``forwardKinematics``
and ``computeJointJacobians`` instead of ``computeAllTerms``, which adds
quantities nothing reads). It is built at install time (``setup.py``,
header-only Pinocchio, pybind11).

It is an engine, not a second model: every number it uses is read here off
the Python :class:`~micbench.plant.Plant` and the built controller (after
its :meth:`~micbench.controllers.Controller.initial_state`), and its
Pinocchio model is rebuilt joint by joint and frame by frame from the
Python one. The desired motion (object and every controlled end-effector
coordinate) is tabulated here, with the functions the controllers use, and
so are the sensors' noise draws (:meth:`~micbench.sensors.SensorModel.noise_table`).

It runs what it reproduces exactly and nothing else
(:func:`unsupported_reason`): planar scenarios (rigid or flexible objects,
any sensors), and the built-in ``ic``, ``oic`` and ``mic`` (the
classes themselves, not subclasses) with the built-in estimators. Anything
else runs on the Python engine. ``tests/test_engine.py`` runs every
supported scenario on both engines and compares them sample by sample.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from micbench.controllers.estimators import ExactEstimator, FiniteDifferenceEstimator, LowPassEstimator
from micbench.controllers.ic import ImpedanceController
from micbench.controllers.mic import MultipleImpedanceController
from micbench.controllers.oic import ObjectImpedanceController
from micbench.controllers.task import trajectory_table
from micbench.engine.fingerprint import code_fingerprint
from micbench.plant.model import ObjectModel, RobotModel

__all__ = ["available", "unavailable_reason", "unsupported_reason", "stale_sources", "run", "ENGINES"]

#: the values of ``simulate(..., engine=)`` and ``micbench run --engine``
ENGINES = ("auto", "compiled", "python")

_module = None
_import_error = None


def _engine():
    global _module, _import_error
    if _module is None and _import_error is None:
        try:
            from micbench.engine import _engine as module  # noqa: PLC0415 (optional: built only where a compiler was)
        except ImportError as exc:  # not built (no compiler at install time)
            _import_error = str(exc)
        else:
            _module = module
    return _module


_stale = None


def stale_sources(recorded):
    """The files of ``recorded`` ("path=fingerprint;...", as the build saw them) whose code differs now, in order.

    The compiled engine mirrors these Python files (setup.py's
    ``MIRRORED_SOURCES``); a change to the code of one since the build (an
    edited control law, say) would make the two engines disagree, so the
    engine is then refused. The fingerprint is of the syntax tree without
    docstrings (:func:`~micbench.engine.fingerprint.code_fingerprint`): an
    edited comment or docstring does not count. Paths are relative to the
    folder that holds ``micbench/``.
    """
    root = Path(__file__).resolve().parents[2]  # (the folder that holds micbench/)
    changed = []
    for item in filter(None, recorded.split(";")):
        rel, _, digest = item.partition("=")
        try:
            now = code_fingerprint((root / rel).read_bytes())
        except OSError:
            now = None
        if now != digest:
            changed.append(rel)
    return changed


def available():
    """Whether the compiled engine was built with this installation, from the Python code it mirrors."""
    return not unavailable_reason()


def unavailable_reason():
    """Why the compiled engine cannot be used ("" when it can): not built, or built from other sources."""
    global _stale
    _engine()
    if _module is None:
        return (f"the compiled engine is not built ({_import_error}); reinstall with a C++17 compiler "
                f"(`pip install -e .` builds micbench/_engine.cpp)")
    if _stale is None:
        _stale = stale_sources(getattr(_module, "mirrored_sources", ""))
    if _stale:
        return (f"the compiled engine was built from another version of {', '.join(_stale)} (the code it mirrors); "
                f"rebuild it with `pip install -e .`")
    return ""


def unsupported_reason(scenario, ctrl):
    """Why the compiled engine cannot run this scenario with this controller ("" when it can)."""
    if getattr(scenario, "space", "planar") != "planar":
        return "it runs planar scenarios only"
    if type(ctrl) not in (MultipleImpedanceController, ObjectImpedanceController, ImpedanceController):
        return f"it runs the built-in ic, oic and mic only, not {type(ctrl).__module__}:{type(ctrl).__qualname__}"
    if type(ctrl.robot) is not RobotModel or type(ctrl.object) is not ObjectModel:
        return "it runs the built-in robot and object models only"
    est = ctrl.estimator
    inner = est.inner if type(est) is LowPassEstimator else est
    if ctrl.uses_estimator and not (type(inner) in (FiniteDifferenceEstimator, ExactEstimator) and getattr(inner, "dim", 3) == 3):
        return f"it runs the built-in estimators only, not {type(est).__qualname__}"
    return ""


def _model_spec(model):
    """The joints (with their bodies' inertias) and frames of a planar Pinocchio model, in order."""
    joints = []
    for j in range(1, model.njoints):
        shortname = model.joints[j].shortname()
        kind = {"JointModelPX": "PX", "JointModelPY": "PY", "JointModelRZ": "RZ"}.get(shortname)
        if kind is None:
            raise ValueError(f"the compiled engine has no joint of type {shortname}")
        Y = model.inertias[j]
        joints.append({"type": kind, "parent": int(model.parents[j]), "placement": model.jointPlacements[j].homogeneous,
                       "name": model.names[j], "mass": float(Y.mass), "lever": np.array(Y.lever), "inertia": np.array(Y.inertia)})
    frames = [{"name": f.name, "parent_joint": int(f.parentJoint), "parent_frame": int(f.parentFrame),
               "placement": f.placement.homogeneous, "type": int(f.type)} for f in list(model.frames)[1:]]
    return {"joints": joints, "frames": frames, "gravity": np.array(model.gravity.vector)}


def _plant_spec(plant):
    # (a rotor, object.rotor_momentum, adds nothing here: in the plane its gyroscopic moment has no z row,
    # see plant.model.gyroscopic_moment, and neither the plant nor F_omega of the controllers carries more)
    def vec(a):  # a grasp term's 2-vector (zeros where the kind has none)
        return np.zeros(2) if a is None or np.ndim(a) == 0 else np.asarray(a, float)

    grasps = []
    for kind, fe, fg, K, B, rest in plant._grasp_terms:
        grasps.append({"kind": kind, "ee_frame": int(fe), "grasp_frame": int(fg), "K": vec(K), "B": vec(B), "rest": vec(rest),
                       "rest_angle": float(rest) if kind == "rigid" else 0.0})
    walls = [{"point": p, "normal": n, "stiffness": float(k), "damping": float(b), "frames": [int(f) for f in fids]}
             for p, n, k, b, fids in plant._wall_terms]
    L = plant.layout
    bushings = [{"fa": int(fa), "fb": int(fb), "ia": [int(i) for i in ia], "ib": [int(i) for i in ib], "K": np.asarray(K, float),
                 "B": np.asarray(B, float)} for fa, fb, ia, ib, K, B in plant._bushing_terms]
    measured = plant._measure_segment
    flexible = {"segments": [[int(i) for i in seg] for seg in L.segments], "segment_mass": [float(m) for m in plant._segment_mass],
                "bushings": bushings,
                # Plant.object_pose: one segment's pose ("segment"), or the composite CM and the grasp line's angle
                "measure_segment": -1 if measured is None else next(k for k, seg in enumerate(L.segments)
                                                                    if np.array_equal(seg, measured)),
                "line_fa": int(plant._line_frames[0]), "line_fb": int(plant._line_frames[1]),
                "line_angle0": float(plant._line_angle0)}
    return {"model": _model_spec(plant.model), "actuated": [int(i) for i in L.actuated], "robot": [int(i) for i in L.robot],
            **flexible,
            "object": [int(i) for i in L.segments[0]], "baumgarte_d": float(plant._bg_d), "baumgarte_p": float(plant._bg_p),
            "tau_external": plant._tau_external.astype(float), "command_limit": plant.command_limit.astype(float),
            "grasps": grasps, "walls": walls, "ee_frames": [int(f) for f in plant.frames["ee"]]}


def _controller_spec(ctrl, x0):
    est = ctrl.estimator
    inner = est.inner if type(est) is LowPassEstimator else est
    if not ctrl.uses_estimator or type(inner) is ExactEstimator:
        estimator = {"type": "exact", "formula": "second_difference", "m": 1, "dt": 1.0, "alpha": 0.0}
    else:
        estimator = {"type": "low_pass" if type(est) is LowPassEstimator else "finite_difference", "formula": inner.formula,
                     "m": int(inner.m), "dt": float(inner.dt), "alpha": float(getattr(est, "alpha", 0.0))}
    object_level = not isinstance(ctrl, ImpedanceController)
    k = sum(3 if t == "rigid" else 2 for t in ctrl.grasp_types)
    F_int = getattr(ctrl, "_F_int", None)
    rob = ctrl.robot
    return {
        "name": ctrl.name,
        "kind": "mic" if isinstance(ctrl, MultipleImpedanceController) else ("oic" if object_level else "ic"),
        "robot": {"model": _model_spec(rob.model), "ee_frames": [int(f) for f in rob.frames["ee"]]},
        "estimator": estimator,
        "floating": bool(ctrl._floating), "base_actuated": bool(rob.base_actuated), "n_base_rows": int(ctrl._n_base_rows),
        "n_base": len(rob.layout.base),
        "ee_index": [int(i) for i in ctrl._ee_index], "ufc_index": [int(i) for i in ctrl._ufc_index],
        "angle_rows": [int(i) for i in ctrl._angle_rows], "grasp_rigid": [int(t == "rigid") for t in ctrl.grasp_types],
        "M_d": ctrl.M_d, "K_d": ctrl.K_d, "K_p": ctrl.K_p, "F_o": ctrl.F_o,
        "md_t": ctrl._md_t, "kd_t": ctrl._kd_t, "kp_t": ctrl._kp_t,
        "W": np.asarray(getattr(ctrl, "_W", np.ones(k)), float), "F_int": np.zeros(k) if F_int is None else np.asarray(F_int, float),
        "has_F_int": F_int is not None,
        "M_object": np.asarray(ctrl.object.mass_matrix(x0), float) if object_level else np.eye(3),
        "grasp_points": ctrl.grasp_points,
        "base_hold": np.asarray(ctrl.base_hold, float) if ctrl.base_hold is not None and len(ctrl.base_hold) == 3 else np.zeros(3),
    }


def _desired_tables(ctrl, n, rate):
    """The desired object motion and x~_des, its rate and acceleration at every sample time, shape (n, .)."""
    t = np.arange(n) / rate  # the simulator's sample times k / rate
    x, xd, xdd = trajectory_table(ctrl.trajectory, t)
    p, v, a = ctrl.task_desired_table(x, xd, xdd)
    return {"x_des": x, "xd_des": xd, "xdd_des": xdd, "xt_des": np.ascontiguousarray(p), "vt_des": np.ascontiguousarray(v),
            "at_des": np.ascontiguousarray(a)}


def run(plant, ctrl, loop, progress=None):
    """Run the sampled loop on the compiled engine: the plant's and the controller's constants, the loop's ``loop``.

    ``loop`` is what the loop (:func:`micbench.sim.loop.simulate`) hands the
    engine: the sample count, rate, step, integrator and divergence limits,
    the initial state, the controller's initial state, the sensors' noise
    table and the first measurement's object pose ``x0``. Returns the
    records as arrays (the loop turns them into its columns) and the
    engine's own ``timing``.
    """
    loop = dict(loop)
    x0 = loop.pop("x0")
    loop.update(_desired_tables(ctrl, loop["samples"] + 1, loop["control_rate"]))
    return _engine().run(_plant_spec(plant), _controller_spec(ctrl, x0), loop, progress)
