"""Telling a real Ctrl-C or SIGTERM from a ``KeyboardInterrupt`` or ``SystemExit`` that plug-in code raises.

The command line installs :func:`install`: a SIGINT or SIGTERM is then
recorded before it becomes an exception (``KeyboardInterrupt``, or
:class:`Terminated` for SIGTERM, so that the same clean-up runs for both).
Code that runs a plug-in asks :func:`is_real_interrupt`: an interrupt no
signal delivered was raised by the plug-in itself, and its run fails honestly
instead of ending the process. Without :func:`install` (micbench used as a
library) every ``KeyboardInterrupt`` is taken as real.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["Terminated", "install", "uninstall", "is_real_interrupt", "plugin_raised", "last_signal", "held"]


class Terminated(KeyboardInterrupt):
    """The process was sent SIGTERM; it stops as on Ctrl-C, cleaning up, with exit code 143."""


_received: list = []
_installed = False


def _on_signal(signum, frame):
    _received.append(signum)
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def install():
    """Record SIGINT and SIGTERM as they arrive, then raise them as ``KeyboardInterrupt`` / :class:`Terminated`.

    For the command line's main thread; the library never calls it.
    """
    global _installed
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    _installed = True


def uninstall(sigint_handler=signal.default_int_handler, sigterm_handler=signal.SIG_DFL):
    """Undo :func:`install`, putting the given handlers back (for a caller that ran the command line in-process)."""
    global _installed
    signal.signal(signal.SIGINT, sigint_handler)
    signal.signal(signal.SIGTERM, sigterm_handler)
    _installed = False
    _received.clear()


def last_signal():
    """The last SIGINT or SIGTERM delivered since :func:`install`, or None."""
    return _received[-1] if _received else None


def is_real_interrupt(exc):
    """Whether ``exc`` is an interrupt a signal delivered (always true for one when :func:`install` was not called)."""
    return isinstance(exc, KeyboardInterrupt) and (not _installed or bool(_received))


def plugin_raised(exc):
    """Whether ``exc``, caught around plug-in code, is the plug-in's own failure (not a real Ctrl-C or SIGTERM).

    ``SystemExit``, ``GeneratorExit`` and a ``KeyboardInterrupt`` that no signal
    delivered are the plug-in's; so is every ``Exception``.
    """
    if isinstance(exc, KeyboardInterrupt):
        return not is_real_interrupt(exc)
    return isinstance(exc, (Exception, SystemExit, GeneratorExit))


@contextlib.contextmanager
def held():
    """Hold SIGINT and SIGTERM while the block runs; one that arrives meanwhile is delivered just after it.

    For what must not be cut in two: a commit of renames
    (:mod:`micbench.output.folders`), and the command line's imports of
    numpy, Pinocchio and the rest (an interrupt inside a half-done import of
    a C extension ends the interpreter by the signal instead of the clean
    exit code). Outside the main thread, or where the system has no signal
    masks, the block runs unheld.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
