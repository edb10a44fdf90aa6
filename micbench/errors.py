"""Exceptions raised by micbench, each with a message that says what to do next."""

__all__ = ["MicbenchError", "ScenarioError", "RegistrationError", "ControllerError", "NumericalError", "EngineError"]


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
