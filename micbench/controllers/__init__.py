"""Controllers: the registry, the shared interface and the built-in laws.

Importing this package is cheap; a controller module is imported when its
name is first looked up (entry-point group ``micbench.controllers``).
"""

from .registry import ENTRY_POINT_GROUP, controller_names, describe_controllers, get_controller, register, unregister

__all__ = ["ENTRY_POINT_GROUP", "controller_names", "describe_controllers", "get_controller", "register", "unregister", "make_controller"]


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
    from ..errors import ControllerError

    cls = get_controller(name)
    space = getattr(scenario, "space", "planar")
    if space not in getattr(cls, "spaces", ("planar",)):
        form = getattr(cls, f"{space}_form", None)
        if form is None:
            raise ControllerError(f"controller {name!r} has no {space} form (its class lists spaces "
                                  f"{getattr(cls, 'spaces', ('planar',))}; give it a {space}_form or spaces = ('{space}',))")
        form = _load_form(form)
        form.name = getattr(cls, "name", name)
        cls = form
    return cls(scenario, **kwargs)


def _load_form(form):
    if isinstance(form, str):  # "module:Class", imported when first needed
        import importlib

        module, _, attr = form.partition(":")
        return getattr(importlib.import_module(module), attr)
    return form
