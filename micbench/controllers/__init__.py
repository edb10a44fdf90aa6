"""Controllers: the registry, the shared interface and the built-in laws.

Importing this package is cheap; a controller module is imported when its
name is first looked up (entry-point group ``micbench.controllers``).
"""

import traceback

from micbench.controllers.registry import (
    BUILTIN_CONTROLLERS,
    ENTRY_POINT_GROUP,
    PLUGIN_PATTERN,
    _check_controller_class,
    builtin_base,
    controller_label,
    controller_names,
    describe_controllers,
    did_you_mean,
    get_controller,
    register,
    unregister,
)
from micbench.errors import ControllerError, MicbenchError, PluginError, ScenarioError, one_line, shown
from micbench.interrupts import plugin_raised

__all__ = ["BUILTIN_CONTROLLERS", "ENTRY_POINT_GROUP", "builtin_base", "controller_label", "controller_names", "describe_controllers",
           "get_controller", "register", "unregister", "make_controller", "controller_form", "check_controller_sections"]


def make_controller(name, scenario, **kwargs):
    """Build the controller ``name`` (registered, or ``"module:Class"``, or a Controller subclass itself) for a scenario.

    A class lists the spaces its law is written for (``spaces``; the
    :class:`~micbench.controllers.base.Controller` default is both).

    Raises
    ------
    ControllerError
        When the controller's class does not list the scenario's space.
    ScenarioError
        When the scenario's ``controllers:`` section names a controller that
        is not known (a typo there would silently drop the settings).
    PluginError
        When a plug-in's own code raises while it is built (``SystemExit``
        included): the run cannot be done.
    """
    if isinstance(name, type):  # (a class given as itself: checked as get_controller checks a "module:Class" one)
        cls, name = name, controller_label(name)
        _check_controller_class(cls, name)
    else:
        cls = get_controller(name)
    check_controller_sections(scenario, running=(name, getattr(cls, "name", "")), source=kwargs.get("source"))
    form = controller_form(cls, scenario)
    if form.__module__.split(".")[0] == "micbench":
        return form(scenario, **kwargs)
    try:  # plug-in code: whatever it raises is its failure, not micbench's, and never ends the process
        return form(scenario, **kwargs)
    except MicbenchError:
        raise
    except BaseException as exc:
        if not plugin_raised(exc):
            raise

        error = PluginError(f"controller {name!r}: building it raised {type(exc).__name__}" + (f": {one_line(exc, 200)}" if str(exc) else ""))
        error.traceback = traceback.format_exc()
        raise error from None


def check_controller_sections(scenario, *, running=(), source=None):
    """Every key of the scenario's ``controllers:`` section names a known controller.

    Known: the registered and entry-point names, the controller being run
    (``running``: its name and registered name) and any ``module:Class`` key
    (a plug-in's own section, not imported here).

    Raises
    ------
    ScenarioError
        For an unknown name, with the closest known one ("did you mean").
    """
    sections = getattr(scenario, "controllers", None) or {}
    known = set(controller_names()) | {n for n in running if n}
    for key in sections:
        if isinstance(key, str) and (key in known or PLUGIN_PATTERN.match(key)):
            continue
        raise ScenarioError(f"no controller is named {shown(key)}{did_you_mean(key, known)}; a section is keyed by a "
                            f"registered name ({', '.join(sorted(known))}) or by 'package.module:Class'",
                            source=source or scenario.name, field=f"controllers.{one_line(key, 60)}")


def controller_form(cls, scenario):
    """The class that runs ``cls``'s law on ``scenario``: ``cls`` itself, when its ``spaces`` list the scenario's space.

    Raises
    ------
    ControllerError
        When they do not (a plug-in written for one space).
    """
    space = getattr(scenario, "space", "planar")
    spaces = getattr(cls, "spaces", ("planar", "spatial"))
    if space not in spaces:
        raise ControllerError(f"controller {getattr(cls, 'name', cls.__name__)!r} is written for {' and '.join(spaces)} scenarios, "
                              f"not {space} ones (its class's spaces = {tuple(spaces)!r})")
    return cls
