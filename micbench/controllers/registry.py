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
import re
import sys
from importlib import metadata

from micbench.controllers.base import Controller
from micbench.errors import MicbenchError, PluginError, RegistrationError, did_you_mean, one_line, shown
from micbench.interrupts import plugin_raised

__all__ = ["register", "get_controller", "controller_names", "unregister", "describe_controllers", "ENTRY_POINT_GROUP",
           "NAME_PATTERN", "PLUGIN_PATTERN", "BUILTIN_CONTROLLERS", "did_you_mean", "controller_label", "builtin_base"]

#: a registered name: it names result folders (results/<scenario>/<name>/), so one safe path component
NAME_PATTERN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,99}$")
#: ``package.module:Class`` (the class may be nested: ``module:Outer.Inner``), Python identifiers only
PLUGIN_PATTERN = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*$")

ENTRY_POINT_GROUP = "micbench.controllers"
#: the names micbench's own controllers hold, reserved: no other class may register under them (a plug-in that
#: did would make the "mic" column its own law, or MIC's, depending on which process imported it first)
BUILTIN_CONTROLLERS = {
    "ic": "micbench.controllers.ic:ImpedanceController",
    "oic": "micbench.controllers.oic:ObjectImpedanceController",
    "mic": "micbench.controllers.mic:MultipleImpedanceController",
}
_REGISTRY: dict[str, type] = {}
_ENTRY_POINTS: dict[str, metadata.EntryPoint] | None = None


def _entry_points():
    global _ENTRY_POINTS
    if _ENTRY_POINTS is None:  # (another package's entry point under a built-in's name is not taken)
        _ENTRY_POINTS = {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)
                         if ep.name not in BUILTIN_CONTROLLERS or ep.value == BUILTIN_CONTROLLERS[ep.name]}
    return _ENTRY_POINTS


def register(name):
    """Class decorator: register a controller class under ``name``.

    Raises
    ------
    RegistrationError
        If another class already holds ``name``.
    """

    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise RegistrationError(f"controller name {shown(name)} must be 1 to 100 letters, digits, '.', '_' or '-' "
                                "(it names result folders), not starting with '.' or '-'")

    def deco(cls):
        _check_controller_class(cls, name)
        reserved = BUILTIN_CONTROLLERS.get(name)
        if reserved is not None and f"{cls.__module__}:{cls.__qualname__}" != reserved:
            raise RegistrationError(f"controller name {name!r} is reserved for micbench's built-in {reserved}; register "
                                    f"{cls.__module__}:{cls.__qualname__} under a name of its own")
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
    if not isinstance(name, str):
        raise RegistrationError(f"a controller is named by a string, got {shown(name)}")
    if ":" in name:
        if not PLUGIN_PATTERN.match(name):
            raise RegistrationError(f"controller {shown(name)}: a plug-in is named 'package.module:Class' "
                                    "(dotted Python identifiers on both sides of one ':')")
        module, _, attr = name.partition(":")
        _look_in_working_folder()
        obj = _import_attribute(module, attr, name)
        _check_controller_class(obj, name)
        return obj
    if name not in _REGISTRY and name in BUILTIN_CONTROLLERS:  # (micbench's own, whatever another package declares)
        module, _, attr = BUILTIN_CONTROLLERS[name].partition(":")
        _REGISTRY.setdefault(name, getattr(importlib.import_module(module), attr))
    if name not in _REGISTRY:
        ep = _entry_points().get(name)
        if ep is None:
            raise RegistrationError(f"unknown controller {shown(name)}{did_you_mean(name, controller_names())}; "
                                    f"known: {', '.join(controller_names()) or '(none)'}")
        try:
            cls = ep.load()
        except BaseException as exc:  # a broken plug-in must not look like a micbench crash, nor end the process
            if not plugin_raised(exc):
                raise
            raise RegistrationError(f"controller {name!r} ({ep.value}) failed to load: {type(exc).__name__}: "
                                    f"{one_line(exc, 200)}") from None
        _check_controller_class(cls, name)
        _REGISTRY.setdefault(name, cls)
    return _REGISTRY[name]


def controller_label(controller):
    """The name that labels a controller (a class or an instance) in results, manifests and messages.

    Its registered name where the class itself holds it (``"mic"``), else
    ``"module:Class"``: a subclass of a built-in inherits the built-in's
    ``name`` attribute, but it is not the built-in and is never labelled as one.
    """
    cls = controller if isinstance(controller, type) else type(controller)
    own = vars(cls).get("name")
    if isinstance(own, str) and own and _REGISTRY.get(own) is cls:
        return own
    return f"{cls.__module__}:{cls.__qualname__}"


def builtin_base(controller):
    """``"module:Class"`` of the built-in controller (ic, oic, mic) that ``controller``'s class derives from, or ``""``.

    ``""`` also for a built-in itself.
    """
    cls = controller if isinstance(controller, type) else type(controller)
    builtins = set(BUILTIN_CONTROLLERS.values())
    if f"{cls.__module__}:{cls.__qualname__}" in builtins:
        return ""
    for base in cls.__mro__[1:]:
        spec = f"{base.__module__}:{base.__qualname__}"
        if spec in builtins:
            return spec
    return ""


def _working_folder():
    """The working folder, or None where it no longer exists."""
    try:
        return os.getcwd()
    except OSError:
        return None


def _look_in_working_folder():
    """Put the working folder at the end of ``sys.path`` (once), so that a ``"module:Class"`` plug-in is found there.

    The ``micbench`` console script, unlike ``python -m``, does not put the
    working folder on the path, yet ``myctrl.py`` beside one's scenario is
    where a plug-in usually is. It goes last: a module of the working folder
    is found only where no installed module has its name, so a stray
    ``control.py`` or ``numpy.py`` there never replaces a library a
    controller imports. The folder is put there in the process that looks the
    plug-in up, so it holds in every process a run happens in: the forked
    child of :func:`~micbench.studies.isolation.run_isolated` inherits the
    path, and each spawned worker of a comparison or sweep
    (:class:`~micbench.studies.isolation.WorkerPool`, which starts in the same
    working folder) looks the controller up itself, through this function.
    """
    cwd = _working_folder()
    if cwd is not None and cwd not in sys.path and "" not in sys.path:  # ("": the working folder, for python -c and -m)
        sys.path.append(cwd)
    importlib.invalidate_caches()  # (a file written after this process first looked in that folder is seen)


def _not_found(module, missing):
    """Where a plug-in's module was looked for, and the file that would have been found, for the message of a miss."""
    cwd = _working_folder()
    where = f"the working folder {cwd} and " if cwd is not None else ""
    path = missing.replace(".", "/")
    wanted = f"the file {path}.py" if missing == module else f"the package {path}/"
    return f"looked in {where}on sys.path; is {wanted} there?"


def _import_attribute(module, attr, name):
    """``module``'s attribute ``attr`` (dotted), importing the module; a module that is not there is bad input,
    a module whose own code raises (``SystemExit`` included) is a :class:`PluginError`."""
    try:
        obj = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if missing == module or module.startswith(missing + "."):
            raise RegistrationError(f"cannot load controller {name!r}: no module named {missing!r} "
                                    f"({_not_found(module, missing)})") from None
        raise PluginError(f"controller {name!r}: importing {module} failed: {type(exc).__name__}: {one_line(exc, 200)}") from None
    except MicbenchError:
        raise  # (e.g. a plug-in registering itself under a reserved name: the message says what to do)
    except BaseException as exc:
        if not plugin_raised(exc):
            raise  # a real Ctrl-C
        raise PluginError(f"controller {name!r}: importing {module} raised {type(exc).__name__}"
                          + (f": {one_line(exc, 200)}" if str(exc) else "")) from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise RegistrationError(f"cannot load controller {name!r}: {module} has no attribute {attr!r}") from None
    return obj


def _check_controller_class(obj, name):
    """Refuse, before anything calls it, an object that is not a subclass of :class:`~micbench.controllers.base.Controller`."""
    if not (isinstance(obj, type) and issubclass(obj, Controller)):
        what = type(obj).__name__ if not isinstance(obj, type) else f"class {obj.__module__}.{obj.__qualname__}"
        raise RegistrationError(f"controller {shown(name)} is not a Controller subclass (it is a {what}); a controller "
                                "derives from micbench.controllers.base.Controller")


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
