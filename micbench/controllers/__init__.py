"""Controllers: the registry, the shared interface and the built-in laws.

Importing this package is cheap; a controller module is imported when its
name is first looked up (entry-point group ``micbench.controllers``).
"""

from .registry import ENTRY_POINT_GROUP, controller_names, describe_controllers, get_controller, register, unregister

__all__ = ["ENTRY_POINT_GROUP", "controller_names", "describe_controllers", "get_controller", "register", "unregister", "make_controller", "controller_form"]


def make_controller(name, scenario, **kwargs):
    """Build the controller ``name`` (registered, or ``"module:Class"``) for a scenario.

    A class lists the spaces it works in (``spaces``, default ``("planar",)``);
    on a spatial scenario a planar class's ``spatial_form`` is used instead
    (the built-in ``ic``, ``oic`` and ``mic`` name theirs).

    Raises
    ------
    ControllerError
        When the controller has no form for the scenario's space.
    """
    return controller_form(get_controller(name), scenario)(scenario, **kwargs)


def controller_form(cls, scenario):
    """The class that runs ``cls``'s law on ``scenario``: ``cls`` itself, or its ``<space>_form`` (see :func:`make_controller`)."""
    from ..errors import ControllerError

    space = getattr(scenario, "space", "planar")
    spaces = getattr(cls, "spaces", ("planar",))
    if space in spaces:
        return cls
    form = getattr(cls, f"{space}_form", None)
    if form is None:
        raise ControllerError(f"controller {getattr(cls, 'name', cls.__name__)!r} has no {space} form (its class lists spaces "
                              f"{spaces}; give it a {space}_form or spaces = ('{space}',))")
    if isinstance(form, str):  # "module:Class", imported when first needed
        import importlib

        module, _, attr = form.partition(":")
        form = getattr(importlib.import_module(module), attr)
    form.name = getattr(cls, "name", form.name)
    return form
