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
(:func:`unsupported_reason`): what declares its constants to it, through
``Plant.engine_spec()`` and ``Controller.engine_spec()`` (the planar plant,
rigid or flexible objects, any sensors; the built-in ``ic``, ``oic`` and
``mic``, the classes themselves, not subclasses, with the built-in
estimators). The engine reads nothing else of them. Anything else runs on
the Python engine. ``tests/test_engine.py`` runs every
supported scenario on both engines and compares them sample by sample.
"""

from __future__ import annotations

from pathlib import Path

from micbench.engine.fingerprint import bytes_digest, code_fingerprint
from micbench.interrupts import held

__all__ = ["available", "unavailable_reason", "plant_unsupported_reason", "unsupported_reason", "stale_sources", "run", "ENGINES"]

#: the values of ``simulate(..., engine=)`` and ``micbench run --engine``
ENGINES = ("auto", "compiled", "python")

_module = None
_import_error = None


def _engine():
    global _module, _import_error
    if _module is None and _import_error is None:
        try:
            with held():  # (a C extension's import is not to be cut in two by an interrupt)
                from micbench.engine import _engine as module  # noqa: PLC0415 (optional: built only where a compiler was)
        except ImportError as exc:  # not built (no compiler at install time)
            _import_error = str(exc)
        else:
            _module = module
    return _module


_stale = None


def stale_sources(recorded):
    """The files of ``recorded`` ("path=fingerprint[:bytes];...", as the build saw them) whose code differs now, in order.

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
        rel, _, digests = item.partition("=")
        digest, _, raw = digests.partition(":")  # (the bytes' digest: an unchanged file is not parsed)
        try:
            source = (root / rel).read_bytes()
        except OSError:
            changed.append(rel)
            continue
        if raw and bytes_digest(source) == raw:
            continue
        if code_fingerprint(source) != digest:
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


def plant_unsupported_reason(plant):
    """Why the compiled engine cannot run this plant, with any controller ("" when it can).

    The engine runs a plant that declares its constants to it through
    ``engine_spec()``: micbench's plant, in the plane and in 3-D. A
    controller it does not mirror runs on it in Python
    (:func:`unsupported_reason`).
    """
    if not callable(getattr(plant, "engine_spec", None)):
        return f"it runs micbench's own plant only, not {type(plant).__qualname__}"
    return ""


def unsupported_reason(plant, ctrl):
    """Why the compiled engine cannot run this controller's law in C++ ("" when it can).

    The engine mirrors the controllers that declare their constants to it: a
    controller whose ``engine_spec(x0)`` is not None (the built-in ``ic``,
    ``oic`` and ``mic`` classes themselves, with the built-in estimators).
    Any other controller, on a plant the engine runs
    (:func:`plant_unsupported_reason`), runs on the compiled plant and
    integrator with its law called in Python once per control sample.
    """
    reason = plant_unsupported_reason(plant)
    if reason:
        return reason
    declared = getattr(ctrl, "engine_unsupported", None)
    if declared is None:
        return f"it runs the built-in ic, oic and mic only, not {type(ctrl).__module__}:{type(ctrl).__qualname__}"
    return declared()


def run(plant, ctrl, loop, progress=None, *, law=None):
    """Run the sampled loop on the compiled engine: the plant's and the controller's constants, the loop's ``loop``.

    ``loop`` is what the loop (:func:`micbench.sim.loop.simulate`) hands the
    engine: the sample count, rate, step, integrator and divergence limits,
    the initial state, the controller's initial state, the sensors' noise
    table and the first measurement's object pose ``x0``. ``law`` None runs
    the controller's law in C++ (it must be one the engine mirrors:
    :func:`unsupported_reason` ""); otherwise ``law(k, t, q, v, x, xd,
    grasp_forces, contact_force)`` is called once per control sample with
    what the controller reads and returns ``(status, message, u_cmd,
    contact_force_estimate)`` (the loop's ``python_law``). Returns the
    records as arrays (the loop turns them into its columns) and the
    engine's own ``timing``.
    """
    loop = dict(loop)
    x0 = loop.pop("x0")
    if law is None:
        loop.update(ctrl.engine_tables(loop["samples"] + 1, loop["control_rate"]))
        ctrl_spec = ctrl.engine_spec(x0)
    else:  # (no desired-motion tables: the Python law computes its own)
        ctrl_spec = {"kind": "python", "law": law}
    return _engine().run(plant.engine_spec(), ctrl_spec, loop, progress)
