"""Exceptions raised by micbench, each with a message that says what to do next."""

__all__ = ["MicbenchError", "ScenarioError", "RegistrationError", "ControllerError", "NumericalError", "EngineError",
           "OutputError", "PluginError", "MemoryBudgetError", "shown", "one_line", "MAX_MESSAGE"]

#: the longest error message micbench prints (characters): a message that quotes a value stays one readable line
MAX_MESSAGE = 400


def shown(value, limit=60):
    """``repr(value)`` on one line and at most ``limit`` characters (the middle elided), for error messages.

    A 2-million-entry list is quoted as ``[0.0, 0.0, ... 0.0] (2000000 entries)``, not echoed whole.
    """
    size = f" ({len(value)} entries)" if isinstance(value, (list, tuple, dict)) and len(value) > 8 else ""
    if isinstance(value, (list, tuple, dict)) and len(value) > 64:
        value = type(value)(list(value)[:64]) if not isinstance(value, dict) else dict(list(value.items())[:64])
    text = one_line(repr(value), limit)
    return text + size


def one_line(text, limit=MAX_MESSAGE):
    """``text`` with line breaks and other control characters escaped, cut to ``limit`` characters (the middle elided)."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
    if len(text) > limit:
        keep = max(limit - 5, 2)
        text = text[: keep - keep // 3] + " ... " + text[len(text) - keep // 3:]
    return text


class MicbenchError(Exception):
    """Base class of every error micbench raises on purpose."""


class ScenarioError(MicbenchError, ValueError):
    """A scenario file or override is invalid.

    The message is one line: ``file: field: what is wrong; what is allowed``.
    """

    def __init__(self, message, *, source=None, field=None):
        self.source = source
        self.field = field
        self.reason = message
        parts = [p for p in (source, field) if p]
        super().__init__(": ".join(parts + [message]))


class RegistrationError(MicbenchError, KeyError):
    """A controller name is unknown, duplicated or does not load."""

    def __str__(self):  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ControllerError(MicbenchError, RuntimeError):
    """A controller cannot act on this plant (e.g. a singular or non-square J_C)."""


class NumericalError(ControllerError):
    """A numerical failure during a run: a singular J_C or Euler-angle matrix, a non-finite command.

    The simulator reports it as divergence ("diverged at t = 2.31 s: ..."),
    a result of the run, not a failure to run it.
    """


class EngineError(MicbenchError, ValueError):
    """The engine asked for cannot run this scenario (``simulate(..., engine="compiled")``, ``--engine``).

    The message says why; ``engine="auto"`` runs it on the Python engine.
    """


class OutputError(MicbenchError, ValueError):
    """An output folder or file cannot be used: not a folder, not writable, holding other data, or in use.

    Raised before any simulation, so a run never computes results it cannot write.
    """


class PluginError(MicbenchError, RuntimeError):
    """A controller plug-in's own code raised while it was imported or built (``SystemExit`` included).

    The run could not be done (exit code 4); a name that does not resolve is a
    :class:`RegistrationError` (bad input) instead.
    """


class MemoryBudgetError(ScenarioError):
    """A run whose time series would not fit in the memory budget (``max_memory``, ``--max-memory``).

    Raised before the run starts, with the estimate and the bound; the
    message says which fields make the run long and how to raise the budget.
    """
