"""Telling a real Ctrl-C or SIGTERM from a ``KeyboardInterrupt`` or ``SystemExit`` that plug-in code raises.

The command line installs :func:`install`: a SIGINT, or one of the signals
that ask a process to end (:data:`TERMINATING`: SIGTERM, SIGHUP from a
closed terminal, SIGQUIT, SIGUSR1, SIGALRM), is then recorded before it
becomes an exception (``KeyboardInterrupt``, or :class:`Terminated` for the
others, so that the same clean-up runs for all). Code that runs a plug-in
asks :func:`is_real_interrupt`: an interrupt no signal delivered was raised
by the plug-in itself, and its run fails honestly instead of ending the
process. Without :func:`install` (micbench used as a library) every
``KeyboardInterrupt`` is taken as real.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["Terminated", "TERMINATING", "HANDLED", "install", "uninstall", "is_real_interrupt", "plugin_raised", "last_signal",
           "held"]

#: the signals that ask the process to end, each cleaned up as SIGTERM is (exit code 128 + its number): SIGTERM,
#: SIGHUP (the terminal was closed), SIGQUIT (Ctrl-backslash), SIGUSR1 and SIGALRM (whose default action ends a process too)
TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGALRM") if hasattr(signal, name))
#: every signal :func:`install` turns into an exception, and :func:`held` holds
HANDLED = (signal.SIGINT, *TERMINATING)


class Terminated(KeyboardInterrupt):
    """The process was sent SIGTERM (or another of :data:`TERMINATING`); it stops as on Ctrl-C, cleaning up.

    ``signum`` is the signal; the command line exits with 128 + it (143 for SIGTERM, 129 for SIGHUP).
    """

    def __init__(self, signum=signal.SIGTERM):
        super().__init__()
        self.signum = signal.Signals(signum)


_received: list = []
_installed = False


def _on_signal(signum, frame):
    _received.append(signal.Signals(signum))
    raise Terminated(signum) if signum != signal.SIGINT else KeyboardInterrupt()


def install():
    """Record the signals of :data:`HANDLED` as they arrive, then raise them as ``KeyboardInterrupt`` / :class:`Terminated`.

    SIGXFSZ (a file beyond ``ulimit -f``) is ignored, so that the write
    fails with EFBIG, an error the command line reports and cleans up after,
    instead of the signal ending the process where it stands. For the
    command line's main thread; the library never calls it. Returns the
    handlers it replaced, for :func:`uninstall`.
    """
    global _installed
    previous = {sig: signal.getsignal(sig) for sig in HANDLED}
    for sig in HANDLED:
        signal.signal(sig, _on_signal)
    if hasattr(signal, "SIGXFSZ"):
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    _installed = True
    return previous


def uninstall(previous=None):
    """Undo :func:`install`, putting back the handlers it returned (default: Python's own; for an in-process caller)."""
    global _installed
    if previous is None:
        previous = {sig: signal.SIG_DFL for sig in HANDLED}
        previous[signal.SIGINT] = signal.default_int_handler
    for sig, handler in previous.items():
        signal.signal(sig, signal.SIG_DFL if handler is None else handler)  # (None: a handler not set from Python)
    _installed = False
    _received.clear()


def last_signal():
    """The last signal of :data:`HANDLED` delivered since :func:`install` (a ``signal.Signals``), or None."""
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
    """Hold SIGINT, SIGTERM and the rest of :data:`HANDLED` while the block runs; one that arrives meanwhile is delivered just after it.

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
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, set(HANDLED))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
