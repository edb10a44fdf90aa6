"""What :func:`~micbench.sim.loop.simulate` is given, resolved before the loop: the controller and its target impedance.

Kept outside the loop, which the compiled engine mirrors, so that these
checks and their messages can change without a rebuild.
"""

from __future__ import annotations

import numpy as np

from micbench.controllers import controller_label
from micbench.controllers.base import Controller
from micbench.errors import ControllerError, MicbenchError, one_line, shown
from micbench.interrupts import plugin_raised
from micbench.sim.steps import UnbuiltController, controller_for_run

__all__ = ["ControllerChoice", "target_impedance"]


def _built(obj):
    return not isinstance(obj, type) and all(callable(getattr(obj, m, None)) for m in ("initial_state", "step"))


class ControllerChoice:
    """The controller :func:`~micbench.sim.loop.simulate` was given, checked at once and built by :meth:`build`.

    Parameters
    ----------
    controller : str, Controller subclass or Controller
        A registered name (``"mic"``), a ``"module:Class"`` string, a
        :class:`~micbench.controllers.base.Controller` subclass (built for
        the scenario, as a name is) or a built controller (run as it is, as
        ``controller_obj``).
    controller_obj : Controller, optional
        A built controller; given, it runs and ``controller`` is not read.

    Raises
    ------
    TypeError
        ``controller`` is none of these, or ``controller_obj`` not a built controller.
    """

    def __init__(self, controller, controller_obj=None):
        if controller_obj is not None and not _built(controller_obj):
            raise TypeError(f"simulate: controller_obj must be a built controller (initial_state and step, as "
                            f"micbench.controllers.base.Controller has them), got {type(controller_obj).__name__}")
        if controller_obj is None and _built(controller):
            controller_obj = controller
        if controller_obj is None and not (isinstance(controller, str) or isinstance(controller, type)
                                           and issubclass(controller, Controller)):
            what = (f"class {controller.__module__}.{controller.__qualname__}" if isinstance(controller, type)
                    else f"{type(controller).__name__} {shown(controller)}")
            raise TypeError(f"simulate: controller must be a registered name ('mic'), a 'module:Class' string, a subclass "
                            f"of micbench.controllers.base.Controller or a built controller, got {what}")
        self.controller, self.built = controller, controller_obj

    def build(self, scenario, *, source=None):
        """``(ctrl, name)``: the controller for ``scenario`` (:func:`~micbench.sim.steps.controller_for_run` unless it was
        given built) and the name that labels the run: the name given, else the class's label (:func:`controller_label`)."""
        if self.built is not None:
            return self.built, controller_label(self.built)
        name = self.controller if isinstance(self.controller, str) else controller_label(self.controller)
        ctrl = controller_for_run(scenario, self.controller, source=source)
        if isinstance(ctrl, UnbuiltController):  # (its failed run is labelled by the class's name, not the class object)
            ctrl.name = name
        return ctrl, name


def target_impedance(ctrl, scenario):
    """The target impedance the run of ``ctrl`` is measured against, as the result's ``extras["target_impedance"]``.

    The controller's :meth:`~micbench.controllers.base.Controller.target_impedance`
    (the scenario's ``impedance`` unless a law declares the one it renders);
    a controller without that method (a duck-typed one, or a plug-in that
    could not be built) is measured against the scenario's.

    Returns
    -------
    dict
        ``source`` (``"scenario"`` where the declared diagonals are the
        scenario's, else ``"controller"``) and ``M_d``, ``K_d``, ``K_p``,
        each an ndarray of shape (pose_size,).

    Raises
    ------
    ControllerError
        The method raised, or returned something other than three
        diagonals of the pose's size with M_d > 0 and K_d, K_p >= 0.
    """
    imp = scenario.impedance
    own = tuple(np.asarray(a, float) for a in (imp.M_d, imp.K_d, imp.K_p))
    method = getattr(ctrl, "target_impedance", None)
    if not callable(method):
        return {"source": "scenario", "M_d": own[0], "K_d": own[1], "K_p": own[2]}
    name = controller_label(ctrl)
    try:
        declared = method()
    except MicbenchError:
        raise
    except BaseException as exc:
        if not plugin_raised(exc):
            raise
        raise ControllerError(f"controller {name}: target_impedance() raised {type(exc).__name__}"
                              + (f": {one_line(exc, 200)}" if str(exc) else "")) from None
    rows = scenario.geometry.pose_size
    try:
        values = tuple(np.asarray(a, float) for a in declared)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3 or any(v.shape != (rows,) or not np.isfinite(v).all() for v in values):
        raise ControllerError(f"controller {name}: target_impedance() must return (M_d, K_d, K_p), three diagonals of "
                              f"{rows} finite numbers each (the pose's rows), got {shown(declared)}")
    if (values[0] <= 0).any() or (values[1] < 0).any() or (values[2] < 0).any():
        raise ControllerError(f"controller {name}: target_impedance() must return M_d > 0 and K_d, K_p >= 0, got "
                              f"{shown(tuple(v.tolist() for v in values))}")
    source = "scenario" if all(np.array_equal(a, b) for a, b in zip(values, own)) else "controller"
    return {"source": source, "M_d": values[0], "K_d": values[1], "K_p": values[2]}
