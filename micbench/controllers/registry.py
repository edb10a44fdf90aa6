"""The controller registry: ``@register("name")``, entry points and ``"module:Class"`` strings.

Built-in controllers are declared in the ``micbench.controllers`` entry-point
group like any third-party plug-in (one code path); their modules register
themselves with :func:`register` when imported. A name containing ``:`` is
imported directly (``"my_package.my_module:MyController"``), with no
installation step.
"""

from __future__ import annotations

import importlib
import os
import sys
from importlib import metadata

from ..errors import RegistrationError

__all__ = ["register", "get_controller", "controller_names", "unregister", "describe_controllers", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "micbench.controllers"
_REGISTRY: dict[str, type] = {}
_ENTRY_POINTS: dict[str, metadata.EntryPoint] | None = None


def _entry_points():
    global _ENTRY_POINTS
    if _ENTRY_POINTS is None:
        _ENTRY_POINTS = {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}
    return _ENTRY_POINTS


def register(name):
    """Class decorator: register a controller class under ``name``.

    Raises
    ------
    RegistrationError
        If another class already holds ``name``.
    """

    def deco(cls):
        existing = _REGISTRY.get(name)
        if existing is not None and existing is not cls and (existing.__module__, existing.__qualname__) != (cls.__module__, cls.__qualname__):
            raise RegistrationError(
                f"controller name {name!r} is already registered by {existing.__module__}:{existing.__qualname__}; "
                "choose another name")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def unregister(name):
    """Remove ``name`` from the registry (for tests)."""
    _REGISTRY.pop(name, None)


def controller_names():
    """Names of every known controller (registered or declared as entry points), sorted."""
    return sorted(set(_REGISTRY) | set(_entry_points()))


def get_controller(name):
    """The controller class for a registered name or a ``"module:Class"`` string.

    Raises
    ------
    RegistrationError
        For an unknown name (the message lists the known ones) or a string
        that does not import.
    """
    if ":" in name:
        module, _, attr = name.partition(":")
        # like "python -m", let a module in the current folder be found
        # (console scripts do not put it on sys.path)
        cwd = os.getcwd()
        if cwd not in sys.path:
            sys.path.append(cwd)
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise RegistrationError(f"cannot load controller {name!r}: {exc}") from None
        return obj
    if name not in _REGISTRY:
        ep = _entry_points().get(name)
        if ep is None:
            raise RegistrationError(f"unknown controller {name!r}; known: {', '.join(controller_names()) or '(none)'}")
        try:
            cls = ep.load()
        except Exception as exc:  # a broken plug-in must not look like a micbench crash
            raise RegistrationError(f"controller {name!r} ({ep.value}) failed to load: {exc}") from None
        _REGISTRY.setdefault(name, cls)
    return _REGISTRY[name]


def describe_controllers():
    """``(name, summary, source)`` of every known controller, sorted by name.

    ``source`` is the entry point's ``module:Class`` and the distribution
    that declares it, or the module of a class registered at run time. A
    controller that fails to load is listed with its error as the summary.
    """
    rows = []
    eps = _entry_points()
    for name in controller_names():
        ep = eps.get(name)
        try:
            cls = get_controller(name)
            summary = getattr(cls, "summary", "") or (cls.__doc__ or "").strip().splitlines()[0]
        except RegistrationError as exc:
            cls, summary = None, f"(does not load: {exc})"
        if ep is not None:
            dist = getattr(getattr(ep, "dist", None), "name", None)
            source = f"{ep.value}" + (f" [{dist}]" if dist else "")
        else:
            source = f"{cls.__module__}:{cls.__qualname__} (registered at run time)"
        rows.append((name, summary, source))
    return rows
