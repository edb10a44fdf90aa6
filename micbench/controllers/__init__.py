"""Controllers: the registry, the shared interface and the built-in laws.

Importing this package is cheap; a controller module is imported when its
name is first looked up (entry-point group ``micbench.controllers``).
"""

from .registry import ENTRY_POINT_GROUP, controller_names, describe_controllers, get_controller, register, unregister

__all__ = ["ENTRY_POINT_GROUP", "controller_names", "describe_controllers", "get_controller", "register", "unregister", "make_controller"]


def make_controller(name, scenario, **kwargs):
    """Build the controller ``name`` (registered, or ``"module:Class"``) for a scenario."""
    return get_controller(name)(scenario, **kwargs)
