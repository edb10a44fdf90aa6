"""Exceptions raised by micbench, each with a message that says what to do next."""

import difflib

__all__ = ["MicbenchError", "ScenarioError", "RegistrationError", "ControllerError", "NumericalError", "EngineError",
           "OutputError", "PluginError", "MemoryBudgetError", "shown", "one_line", "closest_names", "did_you_mean", "MAX_MESSAGE"]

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


def _edits(a, b):
    """The optimal-string-alignment distance of ``a`` and ``b``: deletions, insertions, substitutions and swaps of
    two adjacent characters, each one edit."""
    previous2, previous = None, list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        row = [i] + [0] * len(b)
        for j, cb in enumerate(b, 1):
            row[j] = min(previous[j] + 1, row[j - 1] + 1, previous[j - 1] + (ca != cb))
            if i > 1 and j > 1 and ca == b[j - 2] and a[i - 2] == cb:
                row[j] = min(row[j], previous2[j - 2] + 1)
        previous2, previous = previous, row
    return previous[-1]


def closest_names(name, known, cutoff=0.6):
    """The names of ``known`` closest to a mistyped ``name``, best first: one, or several equally close; ``[]`` if none is.

    Whole names are compared, ignoring case (``kp`` is ``K_p``'s neighbour,
    not ``K_d``'s): by the edit distance (a deletion, an insertion, a
    substitution or a swap of adjacent characters each count one), then by
    difflib's similarity ratio. A name is close when it is one edit away,
    or when its ratio is at least ``cutoff`` (difflib's
    ``get_close_matches`` default). Every name as few edits away as the best
    is returned when that is one edit or none (``dq0`` is one edit from both
    ``q0`` and ``qd0``: the message names both, the more similar first,
    rather than guess); farther, only the names as similar as the best.
    """
    typed = str(name).casefold()
    if not typed or len(typed) > 200:  # (a hostile key of a million characters is no typo: not compared)
        return []
    ranked = []
    for candidate in dict.fromkeys(str(k) for k in known):
        folded = candidate.casefold()
        distance = _edits(typed, folded) if abs(len(typed) - len(folded)) <= 1 else 2  # (2: more than one edit)
        ratio = difflib.SequenceMatcher(None, typed, folded, autojunk=False).ratio()
        if distance <= 1 or ratio >= cutoff:
            ranked.append((distance, -round(ratio, 9), candidate))
    if not ranked:
        return []
    ranked.sort(key=lambda r: r[:2])
    best = ranked[0]
    if best[0] <= 1:
        return [c for d, r, c in ranked if d == best[0]]
    return [c for d, r, c in ranked if (d, r) == best[:2]]


def did_you_mean(name, known, cutoff=0.6):
    """`` (did you mean 'mass'?)`` for the closest of ``known`` to a mistyped ``name`` (:func:`closest_names`), or ``""``;
    `` (did you mean 'K_d' or 'K_p'?)`` where two are equally close."""
    close = closest_names(name, known, cutoff)
    return f" (did you mean {' or '.join(repr(c) for c in close[:3])}?)" if close else ""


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
