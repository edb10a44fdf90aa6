"""The ``micbench`` command line: thin, it parses and calls the library.

One module per command group (:mod:`~micbench.cli.run`,
:mod:`~micbench.cli.compare`, :mod:`~micbench.cli.stability`,
:mod:`~micbench.cli.sweep`, :mod:`~micbench.cli.info`,
:mod:`~micbench.cli.bench`, :mod:`~micbench.cli.pose`,
:mod:`~micbench.cli.scenarios`) registers its commands on the one typer app
(:mod:`~micbench.cli.app`). Heavy modules (numpy, Pinocchio, pandas,
matplotlib) are imported inside the commands, so ``micbench --help``
answers at once. :func:`main` turns micbench's errors into one line and an
exit code.
"""

from __future__ import annotations

import os
import sys

import typer

# isort: off
# (the commands are listed by --help in the order their modules register them)
from micbench.cli import run  # noqa: F401
from micbench.cli import compare  # noqa: F401
from micbench.cli import stability  # noqa: F401
from micbench.cli import impedance  # noqa: F401
from micbench.cli import walls  # noqa: F401
from micbench.cli import sweep  # noqa: F401
from micbench.cli import info  # noqa: F401
from micbench.cli import bench  # noqa: F401
from micbench.cli import pose  # noqa: F401
from micbench.cli import scenarios  # noqa: F401
# isort: on
from micbench.cli.app import (
    EXIT_BAD_INPUT,
    EXIT_BROKEN_PIPE,
    EXIT_FAILED,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_SIGNAL_BASE,
    OPTIONS,
    app,
)

__all__ = ["app", "main"]


def main(argv=None):
    """Console entry point: micbench errors become one line and exit code 2 (4 for a plug-in that cannot be run).

    Also one line and exit 2: a fault of the system (an ``OSError``: no space
    left, a file beyond ``ulimit -f``, a name too long, a link loop, a busy
    mount point, the working folder removed), which names the path, the cause
    and what to do. A closed pipe on standard output ends the command quietly
    with 141; a signal that asks the process to end is cleaned up as Ctrl-C
    is, with 128 + its number. Standard output and error write any text in
    any encoding (ASCII stand-ins for the symbols it lacks); matplotlib runs
    on Agg, with its caches in a temporary folder removed at the end.
    """
    import signal
    import warnings

    from micbench.errors import MicbenchError, PluginError, one_line
    from micbench.interrupts import TERMINATING, Terminated, install, last_signal

    try:
        # typer >= 0.20 vendors click; its exceptions live there
        from typer._click.exceptions import ClickException
    except ImportError:  # pragma: no cover - older typer with a separate click
        from click.exceptions import ClickException

    # a real Ctrl-C or SIGTERM (or SIGHUP, ...) is told from an interrupt a plug-in raises; each cleans up as Ctrl-C
    # does. Called in a process of its own (argv None) the command's end ignores late signals; called in-process
    # (tests) it puts the caller's handlers, streams and environment back
    state = {"own_process": argv is None, "argv": argv, "showwarning": warnings.showwarning, "stdout": sys.stdout, "stderr": sys.stderr}
    state["handlers"] = install()
    # the command line as given, for the records of what ran (a run's manifest.json): the library never reads sys.argv
    OPTIONS["argv"] = ["micbench", *(sys.argv[1:] if argv is None else [str(a) for a in argv])]
    _quiet_warnings()
    _streams(state)
    _environment(state)
    try:
        code = app(args=argv, prog_name="micbench", standalone_mode=False)
    except MicbenchError as exc:
        if OPTIONS["debug"]:
            import traceback

            traceback.print_exc()
        if isinstance(exc, PluginError):
            _say(f"micbench: failed: {one_line(exc)}")
            _exit(state, EXIT_FAILED)
        _say(f"micbench: error: {one_line(exc)}")
        _exit(state, EXIT_BAD_INPUT)
    except typer.Exit as exc:
        _exit(state, exc.exit_code)
    except (typer.Abort, KeyboardInterrupt) as exc:
        # (click turns Ctrl-C into an abort, the signal's exception its cause)
        signalled = exc if isinstance(exc, Terminated) else exc.__cause__
        code = EXIT_SIGNAL_BASE + signalled.signum if isinstance(signalled, Terminated) else EXIT_INTERRUPTED
    except ClickException as exc:  # usage errors: unknown option, missing argument, a value out of range: one line
        _usage_error(exc, state)
    except SystemExit as exc:
        # typer ends a command whose output went into a closed pipe with sys.exit(1) (the regression code); the pipe's
        # error is the exit's context
        if _closed_pipe(exc.__context__):
            _exit(state, EXIT_BROKEN_PIPE)
        raise
    except OSError as exc:  # a fault of the system or of the user's environment, not a bug: one line
        if OPTIONS["debug"]:
            import traceback

            traceback.print_exc()
        if _closed_pipe(exc):
            _exit(state, EXIT_BROKEN_PIPE)
        _say(f"micbench: error: {_os_error(exc)}")
        _exit(state, EXIT_BAD_INPUT)
    except Exception as exc:  # noqa: BLE001 -- a bug: one line, not a traceback, unless --debug
        if OPTIONS["debug"]:
            if getattr(exc, "traceback", ""):  # (a forked child's: where the bug is)
                print(exc.traceback, file=sys.stderr)
            raise
        fault = _link_loop(exc)
        if fault is not None:
            if _closed_pipe(fault):
                _exit(state, EXIT_BROKEN_PIPE)
            _say(f"micbench: error: {_os_error(fault)}")
            _exit(state, EXIT_BAD_INPUT)
        text = str(exc).strip().splitlines()
        _say(f"micbench: internal error: {type(exc).__name__}: {one_line(text[0] if text else '')} "
             "(a bug in micbench or a plug-in; rerun with --debug for the traceback)")
        _exit(state, EXIT_INTERNAL)
    if code == EXIT_INTERRUPTED and last_signal() in TERMINATING:  # (typer reports any interrupt as 130)
        code = EXIT_SIGNAL_BASE + last_signal()
    if code == EXIT_INTERRUPTED or code in {EXIT_SIGNAL_BASE + s for s in TERMINATING}:
        what = "interrupted" if code == EXIT_INTERRUPTED else f"terminated ({signal.Signals(code - EXIT_SIGNAL_BASE).name})"
        _say(f"micbench: {what}; files already written are complete, none is half-written")
    _exit(state, code if isinstance(code, int) else 0)


def _exit(state, code):
    """Exit with ``code``: the command is over, so a signal arriving during the interpreter's shutdown changes nothing.

    Standard output is flushed here, not at the interpreter's shutdown (where
    an error would print Python's "Exception ignored" lines): into a closed
    pipe that is the quiet 141, onto a full device one line and 2.
    """
    import signal

    from micbench.interrupts import HANDLED, uninstall

    if state["own_process"]:
        for sig in HANDLED:
            signal.signal(sig, signal.SIG_IGN)
    try:
        sys.stdout.flush()
    except OSError as exc:
        _discard_stdout()
        if _closed_pipe(exc):
            code = EXIT_BROKEN_PIPE
        elif code in (0, None):
            _say(f"micbench: error: {_os_error(exc)}")
            code = EXIT_BAD_INPUT
    _remove_mpl_folder(state)
    if not state["own_process"]:
        import warnings

        uninstall(state["handlers"])
        warnings.showwarning = state["showwarning"]
        sys.stdout, sys.stderr = state["stdout"], state["stderr"]
        for stream, errors in state.get("errors", []):
            try:
                stream.reconfigure(errors=errors)
            except (OSError, ValueError, AttributeError):
                pass
        if "rich_render_str" in state:
            import rich.console

            rich.console.Console.render_str = state["rich_render_str"]
        for name, value in state.get("environ", {}).items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    sys.exit(code)


def _say(text):
    """Print one line on standard error; if standard error cannot be written either, say nothing."""
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _usage_error(exc, state):
    """A usage error of click's as one line: what is wrong and where the help is; a bare ``micbench`` prints the help."""
    from micbench.errors import one_line

    message = exc.format_message().strip()
    if type(exc).__name__ == "NoArgsIsHelpError":
        # the command's help (typer's rich help has printed it already, and the message is empty): help only, and
        # click's code for it, the usage error's 2 (git says 1)
        if message:
            print(message)
        _exit(state, exc.exit_code)
    ctx = getattr(exc, "ctx", None)
    if ctx is not None and ctx.command_path:
        command = ctx.command_path
    else:  # (the parser's errors carry no context: the command is the first word that is not an option, the root's being flags)
        words = [a for a in (state["argv"] if state["argv"] is not None else sys.argv[1:]) if not str(a).startswith("-")]
        command = f"micbench {one_line(words[0], 40)}" if words else "micbench"
    _say(f"micbench: error: {one_line(message) or 'the command line is incomplete'} ({command} --help tells what is allowed)")
    _exit(state, exc.exit_code)


# --------------------------------------------------------------------------
# the system's faults
# --------------------------------------------------------------------------
#: what to do about each fault of the system, by errno name
_ADVICE = {
    "ENOSPC": "free some space on that file system, or write elsewhere with --out",
    "EDQUOT": "the disk quota is used up: free some space, or write elsewhere with --out",
    "EFBIG": "the file would exceed the file-size limit (ulimit -f): raise the limit, or write less (a shorter run, --no-plot)",
    "ENAMETOOLONG": "shorten the name (a file system allows 255 bytes a name, Linux 4095 a path)",
    "ELOOP": "symbolic links there point at each other in a loop: fix or remove the link",
    "EBUSY": "it is busy (a mount point, or held by another program): choose another --out",
    "ENOENT": "it does not exist (moved or removed while micbench ran?): check the path and run again",
    "EACCES": "permission denied: choose a path you may write, or change its permissions",
    "EPERM": "not permitted: choose a path you may write, or change its permissions",
    "EROFS": "the file system is read-only: write elsewhere with --out",
    "ENOTDIR": "a part of the path is a file, not a folder: check the path",
    "EISDIR": "it is a folder where a file is needed: check the path",
    "EEXIST": "it exists already: remove it or choose another name",
    "ENOTEMPTY": "the folder is not empty: remove what is in it or choose another --out",
    "EXDEV": "it is on another file system: write the output next to where it is staged",
    "EMFILE": "too many open files: raise the limit (ulimit -n) or use fewer --jobs",
    "ENFILE": "the system has too many open files: close some programs, or use fewer --jobs",
    "ENOMEM": "the system is out of memory: close some programs, or use fewer --jobs",
    "EIO": "the device reported an input/output error: check the disk or the file system",
    "ESTALE": "a stale network file handle: remount the file system or write elsewhere",
    "ETIMEDOUT": "it did not answer in time: check that it is reachable",
    "ECONNREFUSED": "nothing answers there: check the address and that the server runs",
}
#: the name a fault writing standard output or error is reported under (the exception's own filename is None)
_STREAM_NAMES = {"<stdout>": "standard output", "<stderr>": "standard error"}


def _os_error(exc):
    """One line for an ``OSError``: the path, the cause (the system's words, its errno's name) and what to do."""
    import errno

    from micbench.errors import one_line

    code = errno.errorcode.get(exc.errno, "") if isinstance(exc.errno, int) else ""
    cause = exc.strerror or str(exc) or type(exc).__name__
    if code:
        cause = f"{cause} [{code}]"
    if exc.filename is None and code == "ENOENT" and _cwd_gone():  # (os.getcwd() names nothing)
        pwd = os.environ.get("PWD")  # (the shell's name for it; not when it names a folder that still exists)
        pwd = pwd if pwd and not os.path.isdir(pwd) else None
        return (f"the working folder{f' {one_line(pwd, 200)}' if pwd else ''} no longer exists: {cause}; "
                "cd into a folder that exists and run again")
    where = exc.filename if exc.filename is not None else _file_in_traceback(exc)
    if where in _STREAM_NAMES:
        return f"{_STREAM_NAMES[where]}: {cause}; send it somewhere it can be written (a file with space, or > /dev/null)"
    if isinstance(where, (str, bytes, os.PathLike)):
        where = one_line(os.fsdecode(where), 200)
        if exc.filename2 is not None:
            where = f"{where} -> {one_line(os.fsdecode(exc.filename2), 200)}"
    else:
        where = None
    advice = _ADVICE.get(code, "check the path and the file system, then run again")
    if code == "ENOENT" and _cwd_gone():
        advice = "the working folder was removed: cd into a folder that exists and run again"
    return f"{where}: {cause}; {advice}" if where is not None else f"{cause} (the system named no file); {advice}"


def _file_in_traceback(exc):
    """The file an ``OSError`` without a filename hit (a write or close reports none): the innermost open file object
    of the frames it passed through, else the innermost ``path``; None when there is neither."""
    import io

    tb, frames = exc.__traceback__, []
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        values = frame.f_locals
        for value in values.values():
            if isinstance(value, io.IOBase) and isinstance(getattr(value, "name", None), str):
                return value.name
        for key in ("path", "tmp", "target"):
            if isinstance(values.get(key), (str, os.PathLike)):
                return values[key]
    return None


def _link_loop(exc):
    """The ``OSError`` (ELOOP) behind the ``RuntimeError("Symlink loop from ...")`` of ``Path.resolve``, or None."""
    import errno

    cause = exc.__context__
    if type(exc) is RuntimeError and isinstance(cause, OSError) and cause.errno == errno.ELOOP and str(exc).startswith("Symlink loop"):
        return cause
    return None


def _cwd_gone():
    try:
        os.getcwd()
    except FileNotFoundError:
        return True
    return False


def _closed_pipe(exc):
    """Whether ``exc`` is writing into a closed pipe: a pipe's error on standard output (or error), which ends quietly."""
    import errno

    if not (isinstance(exc, OSError) and exc.errno == errno.EPIPE):
        return False
    if getattr(exc, "filename", None) in _STREAM_NAMES:
        return True
    # (typer's own output, and anything that does not pass through micbench's streams: ask the descriptors)
    return _pipe_closed(1) or _pipe_closed(2)


def _pipe_closed(fd):
    """Whether ``fd`` is the writing end of a pipe its reader closed (poll says POLLERR)."""
    import select

    try:
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        return any(event & select.POLLERR for _, event in poll.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


def _discard_stdout():
    """Point standard output at /dev/null: what is still buffered is dropped, and the interpreter's shutdown is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass


# --------------------------------------------------------------------------
# the streams and the environment
# --------------------------------------------------------------------------
#: ASCII stand-ins for the symbols micbench prints, where the stream's encoding has none (else "?")
_ASCII = {"×": "x", "±": "+/-", "θ": "theta", "≥": ">=", "≤": "<=", "…": "...", "—": "--", "–": "-", "→": "->", "←": "<-",
          "°": " deg", "²": "^2", "³": "^3", "·": "*", "µ": "u", "μ": "u", "≈": "~", "≠": "!=", "√": "sqrt", "∞": "inf",
          "†": "+", "‖": "||", "′": "'", "“": '"', "”": '"', "‘": "'", "’": "'", "✓": "ok", "✗": "x", "•": "*", "█": "#",
          "━": "-", "─": "-", "│": "|", "┃": "|", "═": "=", "║": "|", "Δ": "d", "Ω": "Ohm", "λ": "lambda", "ρ": "rho",
          "ω": "omega", "τ": "tau", "σ": "sigma", "π": "pi", "ε": "eps", "η": "eta", "ζ": "zeta", "α": "alpha", "β": "beta",
          "γ": "gamma", "δ": "delta", "φ": "phi", "ψ": "psi", "∇": "grad", "∑": "sum", "∫": "int", "⁻¹": "^-1", "¹": "^1",
          "⁻": "^-", "ᵀ": "^T", "∈": " in ", "∠": "angle ", "−": "-", "Σ": "Sum"}
#: the same on the stream itself, after rich's layout: its own ellipsis (a cell cut short) keeps its one column
_STREAM_ASCII = {**_ASCII, "…": "."}
_ERRORS = "micbench-ascii"


def _ascii_fallback(exc):
    """The codec error handler of micbench's streams: each character the encoding lacks as its stand-in (else "?")."""
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    c = exc.object[exc.start]
    if "\udc80" <= c <= "\udcff":  # (a byte the C locale's surrogateescape carried in, e.g. from a file name: as it was)
        return bytes([ord(c) - 0xDC00]), exc.start + 1
    return _stand_in(c, _STREAM_ASCII), exc.start + 1


def _stand_in(c, table):
    if c in table:
        return table[c]
    if "\u2500" <= c <= "\u257f":  # box drawing: the joints and corners rich does not replace itself
        return "+"
    return "?"


def _to_encoding(text, encoding):
    """``text`` with each character ``encoding`` lacks replaced by its ASCII stand-in (before rich measures it)."""
    try:
        text.encode(encoding)
        return text
    except UnicodeEncodeError:
        return "".join(c if _encodes(c, encoding) else _stand_in(c, _ASCII) for c in text)
    except LookupError:
        return text


def _encodes(c, encoding):
    try:
        c.encode(encoding)
        return True
    except UnicodeEncodeError:
        return False


def _rich_in(state):
    """rich's text in the streams' encoding before it lays a table out (so that "±" as "+/-" keeps the columns straight).

    Only where a stream is not UTF-8 (rich is not imported otherwise); rich
    itself draws ASCII boxes there.
    """
    import rich.console

    render_str = rich.console.Console.render_str

    def render_str_in_encoding(self, text, **options):
        return render_str(self, _to_encoding(text, self.encoding), **options)

    rich.console.Console.render_str = render_str_in_encoding
    state["rich_render_str"] = render_str


def _streams(state):
    """Standard output and error as micbench writes them.

    A character the stream's encoding cannot write (an ASCII or Latin-1
    terminal, PYTHONIOENCODING=ascii) becomes an ASCII stand-in (``×`` x,
    ``±`` +/-, ``θ`` theta, ``≥`` >=) instead of an error; rich draws its
    tables with ASCII boxes by itself where the encoding is not UTF-8. A
    write that fails names the stream in its error.
    """
    import codecs

    try:
        codecs.lookup_error(_ERRORS)
    except LookupError:
        codecs.register_error(_ERRORS, _ascii_fallback)
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is None or isinstance(stream, _Stream):
            continue
        if getattr(stream, "errors", None) in ("strict", "backslashreplace", "replace", "surrogateescape") and hasattr(stream, "reconfigure"):
            try:
                previous = stream.errors
                stream.reconfigure(errors=_ERRORS)
                state.setdefault("errors", []).append((stream, previous))
            except (OSError, ValueError, AttributeError):
                pass
        setattr(sys, name, _Stream(stream, f"<{name}>"))
    encodings = [_encoding_name(getattr(getattr(sys, name), "encoding", None)) for name in ("stdout", "stderr")]
    if any(not e.startswith("utf") for e in encodings):
        _rich_in(state)


class _Stream:
    """A text stream whose ``OSError`` names it (a write's error has no filename: ``<stdout>``, ``<stderr>``).

    Everything else is the stream's own. Where its encoding is ASCII it shows
    no ``buffer``, so that click writes through it (with the stand-ins)
    instead of writing UTF-8 bytes under the stream.
    """

    def __init__(self, stream, name):
        self._stream = stream
        self._name = name

    def _named(self, exc):
        if exc.filename is None:
            exc.filename = self._name
        return exc

    def write(self, text):
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise self._named(exc) from None

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def flush(self):
        try:
            return self._stream.flush()
        except OSError as exc:
            raise self._named(exc) from None

    def __getattr__(self, name):
        if name == "buffer" and _is_ascii(getattr(self._stream, "encoding", None)):
            raise AttributeError(name)
        return getattr(self._stream, name)


def _encoding_name(encoding):
    import codecs

    try:
        return codecs.lookup(encoding or "utf-8").name
    except LookupError:
        return "utf-8"


def _is_ascii(encoding):
    import codecs

    try:
        return codecs.lookup(encoding or "ascii").name == "ascii"
    except LookupError:
        return False


#: the temporary folders micbench points MPLCONFIGDIR at: this prefix, then the process id and a random token
_MPL_PREFIX = "micbench-matplotlib-"


def _environment(state):
    """matplotlib on Agg whatever MPLBACKEND says, and its font list and config in a folder of micbench's, removed at the end.

    micbench never shows a figure: an interactive or invalid ``MPLBACKEND``
    (an invalid one fails matplotlib's import) is replaced by Agg for this
    process and its workers. Unless ``MPLCONFIGDIR`` is set, matplotlib would
    write its font list into ~/.cache/matplotlib and make
    ~/.config/matplotlib; a process of its own points it at a folder in the
    system's temporary folder instead, which matplotlib creates only if the
    command draws or imports it (building the font list there costs about
    0.16 s once per process that does), and which :func:`_exit` removes. One
    that a killed micbench left is removed by the next.
    """
    saved = {name: os.environ.get(name) for name in ("MPLBACKEND", "MPLCONFIGDIR")}
    os.environ["MPLBACKEND"] = "agg"
    if state["own_process"] and not os.environ.get("MPLCONFIGDIR"):
        import secrets
        import tempfile

        try:
            temp = tempfile.gettempdir()
        except OSError:  # (no temporary folder: matplotlib finds its own way)
            temp = None
        if temp is not None:
            _remove_stale_mpl_folders(temp)
            state["mpl_folder"] = os.path.join(temp, f"{_MPL_PREFIX}{os.getpid()}-{secrets.token_hex(8)}")
            os.environ["MPLCONFIGDIR"] = state["mpl_folder"]
    state["environ"] = saved


def _remove_mpl_folder(state):
    folder = state.pop("mpl_folder", None)
    if folder is not None and os.path.isdir(folder):
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


def _remove_stale_mpl_folders(temp):
    """Remove the matplotlib folders of micbench processes that are gone (killed before they could), this user's only."""
    import shutil

    try:
        entries = [e for e in os.scandir(temp) if e.name.startswith(_MPL_PREFIX)]
    except OSError:
        return
    for entry in entries:
        pid = entry.name[len(_MPL_PREFIX):].split("-", 1)[0]
        try:
            if not pid.isdigit() or entry.is_symlink() or entry.stat(follow_symlinks=False).st_uid != os.getuid():
                continue
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(entry.path, ignore_errors=True)
        except (OSError, ValueError, OverflowError):
            continue


def _quiet_warnings():
    """Warnings print as one line each (``micbench: warning: ...``), once per message, never as a stack excerpt."""
    import warnings

    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        from micbench.errors import one_line

        text = f"micbench: warning: {category.__name__}: {one_line(message, 200)}"
        if text not in seen:
            seen.add(text)
            _say(text)

    warnings.showwarning = show
