"""The controller conformance check: what every micbench controller must do.

The same checks run in the test suite over every registered controller and
behind ``micbench check-controller NAME`` for a plug-in author.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from micbench.controllers import controller_form, get_controller
from micbench.controllers.base import Measurement
from micbench.plant import make_plant
from micbench.scenario.loading import load_scenario
from micbench.sim.loop import simulate

__all__ = ["Check", "check_controller", "DEFAULT_CHECK_SCENARIO"]

DEFAULT_CHECK_SCENARIO = "scenarios/impact.yaml"


@dataclass(frozen=True)
class Check:
    """One conformance check and its outcome."""

    name: str
    passed: bool
    detail: str = ""


def _gains_checks(cls):
    out = []
    gains = getattr(cls, "Gains", None)
    ok = gains is not None and dataclasses.is_dataclass(gains) and gains.__dataclass_params__.frozen
    out.append(Check("gains are a frozen dataclass", ok, getattr(gains, "__name__", repr(gains))))
    if ok:
        try:
            gains()
            out.append(Check("gains have defaults", True))
        except TypeError as exc:
            out.append(Check("gains have defaults", False, str(exc)))
    out.append(Check("has a docstring and a summary", bool((cls.__doc__ or "").strip()) and bool(getattr(cls, "summary", "")),
                     getattr(cls, "summary", "")))
    return out


def check_controller(controller, scenario_path=DEFAULT_CHECK_SCENARIO, *, duration=0.3):
    """Run the conformance checks on one controller.

    Parameters
    ----------
    controller : str or type
        A registered name, a ``"module:Class"`` string, or the class.
    scenario_path : str
        The scenario to step on (default: the paper's impact scenario).
    duration : float
        Simulated seconds per run (s).

    Returns
    -------
    list of Check
    """
    cls = get_controller(controller) if isinstance(controller, str) else controller
    checks = _gains_checks(cls)
    scenario = load_scenario(scenario_path, [f"simulation.duration={duration}"])
    try:
        cls = controller_form(cls, scenario)  # (refused where the class does not list the scenario's space)
        ctrl = cls(scenario)
        checks.append(Check("builds on the scenario", True, scenario.name))
    except Exception as exc:  # a plug-in's own failure is a finding, not a crash
        checks.append(Check("builds on the scenario", False, f"{type(exc).__name__}: {exc}"))
        return checks

    # one step by hand: shapes, finiteness, explicit state, purity
    plant = make_plant(scenario)
    q, v = plant.initial_state()
    # a moving state (seeded), so that commands are non-zero and a hidden
    # memory shows as a different second answer
    v = v + 0.05 * np.random.default_rng(0).standard_normal(len(v))
    L = plant.layout
    ev = plant.evaluate(q, v, np.zeros(plant.nu))
    x, xd = plant.object_pose(q, v)
    m = Measurement(0.0, q[L.robot], v[L.robot], x, xd, tuple(ev.grasp_forces), ev.contact_force)
    try:
        state = np.asarray(ctrl.initial_state(m))
        u1, s1, info1 = ctrl.step(0.0, m, state.copy())
        u2, s2, info2 = ctrl.step(0.0, m, state.copy())
    except Exception as exc:
        checks.append(Check("steps", False, f"{type(exc).__name__}: {exc}"))
        return checks
    u1 = np.asarray(u1, float)
    checks.append(Check("command has the plant's shape", u1.shape == (plant.nu,), f"{u1.shape} vs ({plant.nu},)"))
    checks.append(Check("command is finite", bool(np.all(np.isfinite(u1)))))
    checks.append(Check("state is a flat array of state_size",
                        np.ndim(s1) == 1 and len(s1) == getattr(ctrl, "state_size", len(s1)), f"{np.shape(s1)}"))
    pure = np.array_equal(u1, np.asarray(u2, float)) and np.array_equal(np.asarray(s1), np.asarray(s2))
    checks.append(Check("step is pure in (t, measurement, state)", pure,
                        "" if pure else "the same inputs gave different outputs: hidden memory outside the state"))
    wrench = (len(x),)  # (3,) planar, (6,) spatial
    estimate = info1.get("contact_force_estimate") if isinstance(info1, dict) else None
    none = estimate is None or (np.size(estimate) > 0 and bool(np.isnan(np.asarray(estimate, float)).all()))
    checks.append(Check(f"info is a dict whose contact_force_estimate has shape {wrench} (or is NaN or absent: none)",
                        isinstance(info1, dict) and (none or np.shape(estimate) == wrench)))

    # closed loop: runs without error, deterministic
    a = simulate(scenario, controller_obj=cls(scenario))
    b = simulate(scenario, controller_obj=cls(scenario))
    checks.append(Check("closed loop runs", a.status == "ok", a.message or f"{duration:g} s"))
    same = all(np.array_equal(a.signals[k], b.signals[k], equal_nan=True) for k in a.signals)
    checks.append(Check("deterministic (two runs, identical signals)", same))
    return checks
