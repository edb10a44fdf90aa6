"""Controller code in a process of its own: nothing it does to its process can fake a result or hang micbench.

A controller plug-in is arbitrary code. Run in micbench's own process, it
could end that process with exit status 0 (``os._exit(0)``) after an empty
folder was claimed, leave a thread that keeps the process alive after its
files are written, or never return from ``step``. Two tools keep the
command line honest:

* :func:`run_isolated` runs one piece of work (``micbench run``'s
  simulation and files) in a forked child. The parent counts it done only
  when the child sent its result, and the run's files are then verified by
  the caller; a child that ends otherwise, or outlives its wall-time limit,
  is a :class:`RunAborted` (exit 4) naming what happened. Whatever the child
  left running (threads, processes, its own process group) ends with it.
* :class:`WorkerPool` runs many tasks (a comparison's runs, a sweep's
  points) on spawned worker processes, one task at a time each, with a
  wall-time limit per task: a worker that dies or overruns is killed and its
  task becomes a failed record; the others go on. Ctrl-C or SIGTERM ends
  every worker (SIGTERM, then SIGKILL after :data:`GRACE` seconds) before
  the interrupt propagates.

Every child runs in a process group of its own (so that killing it reaches
what its plug-in started) and dies with its parent however the parent dies
(the kernel's ``PR_SET_PDEATHSIG``; elsewhere a watchdog thread).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from multiprocessing.connection import wait as wait_for

from micbench import errors
from micbench.errors import MicbenchError, PluginError
from micbench.interrupts import HANDLED, held

__all__ = ["run_isolated", "WorkerPool", "RunAborted", "default_time_limit", "GRACE", "leftovers", "end_leftovers"]

#: seconds a worker gets to end after SIGTERM before it is killed
GRACE = 2.0
#: the default wall-time limit of one run in a comparison or sweep: this much ...
TIME_LIMIT_BASE = 120.0
#: ... plus this many seconds per simulated second (a floor of 1/20 real time, far below the slowest engine's)
TIME_LIMIT_PER_SECOND = 20.0


def default_time_limit(duration):
    """The wall-time limit of a run of ``duration`` simulated seconds: ``120 s + 20 x duration``."""
    return TIME_LIMIT_BASE + TIME_LIMIT_PER_SECOND * float(duration)


class RunAborted(PluginError):
    """Work in a child process ended without its result: the process died, or it overran its wall-time limit.

    The run could not be done (exit code 4); nothing it wrote is kept.
    """


# --------------------------------------------------------------------------
# what a plug-in leaves behind
# --------------------------------------------------------------------------
def _children(pid=None):
    """The pids of a process's children (Linux ``/proc/<pid>/task/*/children``; empty elsewhere)."""
    pid = os.getpid() if pid is None else pid
    out = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError), open(f"/proc/{pid}/task/{task}/children", encoding="ascii") as fh:
                out += [int(p) for p in fh.read().split()]
    return out


def _descendants(pid=None):
    found, todo = [], _children(pid)
    while todo:
        p = todo.pop()
        if p not in found:
            found.append(p)
            todo += _children(p)
    return found


def leftovers(keep_threads=()):
    """``{"threads": [names], "processes": [pids]}``: what is still running in this process besides its main thread.

    Non-daemon threads (which would keep the process alive) and child
    processes (with their descendants), ignoring the threads named in ``keep_threads``.
    """
    threads = [t.name for t in threading.enumerate()
               if t is not threading.main_thread() and not t.daemon and t.is_alive() and t.name not in keep_threads]
    return {"threads": threads, "processes": _descendants()}


def end_leftovers(pids):
    """Kill the processes ``pids`` (SIGKILL) and reap those that are this process's children."""
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.waitpid(pid, 0)


def describe_leftovers(left):
    """``"2 threads (worker-1, poller) and 1 process"`` or ``""``."""
    parts = []
    if left.get("threads"):
        names = ", ".join(left["threads"][:3]) + (", ..." if len(left["threads"]) > 3 else "")
        parts.append(f"{len(left['threads'])} thread{'s' if len(left['threads']) > 1 else ''} ({names})")
    if left.get("processes"):
        n = len(left["processes"])
        parts.append(f"{n} process{'es' if n > 1 else ''}")
    return " and ".join(parts)


# --------------------------------------------------------------------------
# a child's start
# --------------------------------------------------------------------------
def _die_with_parent(parent_pid):
    """End this process when ``parent_pid`` goes (``PR_SET_PDEATHSIG``, else a watchdog thread)."""
    try:
        PR_SET_PDEATHSIG = 1
        if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0:
            raise OSError("prctl")
        watch = False
    except (OSError, AttributeError):
        watch = True
    if parent_pid is not None and os.getppid() != parent_pid:  # the parent died before the kernel was told
        os._exit(1)
    if watch and parent_pid is not None:
        def watchdog():
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watchdog, daemon=True, name="micbench-parent-watchdog").start()


#: the signals a child leaves to its parent (it is ended by the parent, which cleans up): those the command line handles
_PARENT_SIGNALS = tuple(s for s in HANDLED if s != signal.SIGTERM)


def _child_start(parent_pid):
    """A child's first steps: its own process group, the parent's signals ignored, SIGTERM its default, none held."""
    with contextlib.suppress(OSError):
        os.setpgid(0, 0)
    for sig in _PARENT_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_SETMASK, set())
    _die_with_parent(parent_pid)


def _kill_group(pid, sig=signal.SIGKILL):
    """Send ``sig`` to the process group ``pid`` leads (a child and what it started), else to the process."""
    try:
        os.killpg(pid, sig)
    except OSError:
        with contextlib.suppress(OSError):
            os.kill(pid, sig)


def _error_message(exc):
    """What the parent needs to raise ``exc`` again: a micbench error by its class, anything else as an internal error."""
    if isinstance(exc, BrokenPipeError) or isinstance(exc.__context__, BrokenPipeError):  # (rich ends a closed pipe with exit 1)
        return ("pipe", "BrokenPipeError", "", None)
    if isinstance(exc, OSError):  # (a fault of the system's: raised again as itself, path and errno included)
        cls = next(c for c in type(exc).__mro__ if c.__module__ == "builtins")
        return ("os", cls.__name__, str(exc), (exc.errno, exc.strerror, exc.filename, exc.filename2))
    if isinstance(exc, MicbenchError):
        cls = next(c for c in type(exc).__mro__ if c.__module__ == "micbench.errors")
        return ("error", cls.__name__, str(exc), {k: v for k, v in vars(exc).items() if isinstance(v, (str, int, float, type(None)))})
    text = str(exc).strip().splitlines()
    return ("internal", type(exc).__name__, text[0] if text else "", traceback.format_exc())


def _raise_again(message):
    kind, name, text, extra = message
    if kind == "pipe":  # (the child's output went to a closed pipe: this process reports it as its own)
        raise BrokenPipeError(errno.EPIPE, os.strerror(errno.EPIPE))
    if kind == "os":
        import builtins  # noqa: PLC0415

        cls = getattr(builtins, name, OSError)
        number, strerror, filename, filename2 = extra
        raise cls(number, strerror, filename, None, filename2) if number is not None else cls(text)
    if kind == "error":
        cls = getattr(errors, name, MicbenchError)
        exc = cls.__new__(cls)
        Exception.__init__(exc, text)
        vars(exc).update(extra)
        raise exc
    exc = ChildError(f"{name}: {text}")
    exc.traceback = extra
    raise exc


class ChildError(RuntimeError):
    """An unexpected exception in a child's work (a bug): its type and message, and ``traceback``."""


# --------------------------------------------------------------------------
# one piece of work in a forked child
# --------------------------------------------------------------------------
def _become_subreaper():
    """Adopt the orphans of this process's descendants (Linux ``PR_SET_CHILD_SUBREAPER``); False where the system cannot."""
    try:
        PR_SET_CHILD_SUBREAPER = 36
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def run_isolated(work, *, time_limit=None, progress=None, what="the run", adopt_orphans=False):
    """Run ``work(report)`` in a forked child process and return what it returns (it must pickle).

    ``report(k, n)`` sends progress to ``progress(k, n)`` in this process.
    The child runs in a process group of its own, ignores the signals the
    command line handles (this process ends it instead) and ends with
    ``os._exit`` as soon as its result is sent, so no thread it leaves keeps
    anything alive; every process left in its group, or adopted by this one
    meanwhile, is killed when it is done.

    Returns
    -------
    (value, leftovers)
        ``work``'s value, and what was still running in the child when it
        finished (:func:`leftovers`: thread names and pids, all ended since).

    Raises
    ------
    MicbenchError
        The one ``work`` raised (bad input found in the child: same class, same message).
    RunAborted
        The child ended without a result (``os._exit``, a crash, a signal)
        or overran ``time_limit`` seconds.

    ChildError
        ``work`` raised anything else (its traceback attached).

    Notes
    -----
    ``adopt_orphans`` (for a process of micbench's own: the command line)
    makes this process the subreaper of its descendants, so that a process
    the child's plug-in detached (a double fork) is adopted here and ended
    too, rather than left running under init.
    """
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError("run_isolated must be called from the main thread")
    adopt = adopt_orphans and _become_subreaper()
    before = set(_children())
    reader, writer = multiprocessing.Pipe(duplex=False)
    parent = os.getpid()
    with held():  # (no signal between the fork and the child's own handlers)
        pid = os.fork()
        if pid == 0:  # ---- the child
            code = 0
            try:
                reader.close()
                _child_start(parent)

                def report(k, n):  # (the loop calls it every 100 samples)
                    writer.send(("progress", k, n))

                captured = _capture_unless_real()

                try:
                    value = work(report)
                    left = leftovers()
                    message = ("done", value, left)
                except BaseException as exc:  # noqa: BLE001 -- everything goes to the parent, which decides
                    message = _error_message(exc)
                    left = leftovers()
                if captured is not None:
                    writer.send(("output", captured[0].getvalue(), captured[1].getvalue()))
                with contextlib.suppress(BaseException):  # (all it printed is out before the parent hears it is done)
                    sys.stdout.flush()
                    sys.stderr.flush()
                try:
                    writer.send(message)
                except (pickle.PicklingError, TypeError, AttributeError) as exc:
                    writer.send(_error_message(exc))
                end_leftovers(left["processes"])
            except BaseException:  # noqa: BLE001 -- a child never returns into the parent's code
                code = 1
            finally:
                with contextlib.suppress(BaseException):
                    sys.stdout.flush()
                    sys.stderr.flush()
                os._exit(code)
        with contextlib.suppress(OSError):
            os.setpgid(pid, pid)  # (also done by the child; whichever comes first)
    writer.close()
    child = _Child(pid)
    deadline = None if time_limit is None else time.monotonic() + float(time_limit)
    reached = [0, 0]
    result = None
    try:
        while result is None:
            timeout = 1.0 if deadline is None else min(max(deadline - time.monotonic(), 0.0), 1.0)
            if not reader.poll(timeout):
                if child.ended() and not reader.poll(0):  # (gone, though something it started may hold the pipe open)
                    raise RunAborted(f"{what} ended before it finished ({_exit_text(_status_of(child))}): a plug-in that calls "
                                     "os._exit or exits its process, or a crash in compiled code; nothing it wrote is kept")
                if deadline is not None and time.monotonic() >= deadline:
                    where = f" (it had reached sample {reached[0]} of {reached[1]})" if reached[1] else ""
                    raise RunAborted(f"{what} did not finish within its wall-time limit of {time_limit:g} s{where}: a controller "
                                     "whose step never returns, or a run far slower than expected; it was ended, nothing it "
                                     "wrote is kept (raise the limit with --time-limit)")
                continue
            try:
                message = reader.recv()
            except (EOFError, OSError):
                raise RunAborted(f"{what} ended before it finished ({_exit_text(_status_of(child))}): a plug-in that calls os._exit "
                                 "or exits its process, or a crash in compiled code; nothing it wrote is kept") from None
            if message[0] == "progress":
                reached[:] = message[1] + 1, message[2]
                if progress is not None:
                    progress(message[1], message[2])
            elif message[0] == "output":  # (what the child printed, for a caller whose streams are not files)
                sys.stdout.write(message[1])
                sys.stderr.write(message[2])
            else:
                result = message
    finally:
        reader.close()
        if result is not None:  # done: it ends by itself at once (it has flushed its output); give it a moment
            end = time.monotonic() + GRACE
            while not child.ended() and time.monotonic() < end:
                time.sleep(0.005)
        _kill_group(pid)  # (done: what it left in its group goes with it; not done: it is ended)
        while not child.ended():
            time.sleep(0.005)
        _kill_group(pid)  # (and what was still starting in its group meanwhile: the zombie still holds the group)
        child.reap()
        if adopt:
            end_leftovers([p for p in _children() if p not in before])  # orphans of the child's, adopted (subreaper)
    if result[0] == "done":
        return result[1], result[2]
    _raise_again(result)


class _Child:
    """A forked child: whether it has ended, looked at without reaping it (a zombie keeps its pid and its process group,
    so that killing the group afterwards cannot reach a process that took the pid since), and its reaping."""

    def __init__(self, pid):
        self.pid, self.status = pid, None

    def ended(self):
        """Whether it has ended (not reaped: see :meth:`reap`)."""
        if self.status is not None:
            return True
        try:
            return os.waitid(os.P_PID, self.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
        except ChildProcessError:
            return True

    def reap(self):
        """Its wait status, waiting for it to end, and reaping it."""
        if self.status is None:
            try:
                self.status = os.waitpid(self.pid, 0)[1]
            except ChildProcessError:
                self.status = 1 << 8
        return self.status


def _capture_unless_real():
    """In a child: where this process's ``sys.stdout`` or ``sys.stderr`` is not a file (a test's capture, a notebook),
    print into buffers instead, which the parent writes out; ``(out, err)`` buffers, or None where both are files."""
    import io  # noqa: PLC0415

    def real(stream):
        try:
            return stream.fileno() >= 0
        except (AttributeError, OSError, ValueError):
            return False

    if real(sys.stdout) and real(sys.stderr):
        return None
    sys.stdout, sys.stderr = io.StringIO(), io.StringIO()
    return sys.stdout, sys.stderr


def _status_of(child):
    """The wait status of a child that has ended, from ``waitid`` without reaping it (as ``waitpid`` would give it)."""
    info = os.waitid(os.P_PID, child.pid, os.WEXITED | os.WNOWAIT)
    if info.si_code == os.CLD_EXITED:
        return (info.si_status & 0xFF) << 8
    return info.si_status & 0x7F


def _exit_text(status):
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"killed by {name}"
    return f"exit status {os.WEXITSTATUS(status)}"


# --------------------------------------------------------------------------
# many tasks on spawned workers
# --------------------------------------------------------------------------
@contextlib.contextmanager
def spawning():
    """Start workers ignoring SIGINT from their first instruction.

    A Ctrl-C reaches the whole process group; a worker still in
    multiprocessing's bootstrap would raise it there, as a traceback on the
    terminal, before its own start could ignore it. An ignored signal stays
    ignored across the spawn's exec (a handler would not), so SIGINT is
    ignored here while workers start, and held (blocked) meanwhile, so that
    a Ctrl-C arriving then is delivered to the parent just after (Linux
    keeps a blocked signal pending even while it is ignored).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with held():
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)


def _worker_main(conn, sys_path, parent_pid, target):
    """A worker's loop: receive ``(key, payload)``, send ``(key, target(payload), leftovers)``, until told to stop.

    A task that leaves a thread running retires the worker after its result
    is sent (a thread cannot be stopped; the worker's end stops it); the
    processes it leaves are killed at once.
    """
    sys.path[:] = sys_path
    _child_start(parent_pid)
    try:
        while True:
            try:
                task = conn.recv()
            except (EOFError, OSError):
                break
            if task is None:
                break
            key, payload = task
            try:
                fields = target(payload)
            except BaseException as exc:  # noqa: BLE001 -- the task's failure, not the worker's
                fields = _failure_fields(f"the worker raised {type(exc).__name__}: {str(exc).strip()[:200]}", traceback.format_exc())
            left = leftovers()
            end_leftovers(left["processes"])
            try:
                conn.send((key, fields, left))
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                conn.send((key, _failure_fields(f"its result could not be sent back ({type(exc).__name__}: {exc})"), left))
            if left["threads"]:
                break
    finally:
        with contextlib.suppress(BaseException):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(0)


def _failure_fields(message, trace=""):
    return {"status": "failed", "message": f"failed: {message}", "metrics": {"status": "failed"}, "signals": {},
            "wall_time": 0.0, "simulated_time": 0.0, "traceback": trace}


class _Worker:
    def __init__(self, ctx, target, sys_path):
        self.conn, child_conn = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child_conn, sys_path, os.getpid(), target), daemon=True)
        with spawning():
            self.proc.start()
        child_conn.close()
        self.key = None
        self.deadline = None
        self.limit = None
        self.reaped = False

    def stop(self, sig=signal.SIGKILL):
        _kill_group(self.proc.pid, sig)

    def exited(self):
        """Whether the worker has ended, without reaping it (its zombie keeps its pid and process group reserved)."""
        try:
            return os.waitid(os.P_PID, self.proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
        except ChildProcessError:
            return True

    def end(self, timeout=0.0):
        """Let it end by itself for up to ``timeout`` seconds, then kill its process group (it and what its tasks
        started) and reap it; its exit code is then ``proc.exitcode``."""
        if self.reaped:
            return
        deadline = time.monotonic() + timeout
        while not self.exited() and time.monotonic() < deadline:
            time.sleep(0.005)
        self.stop()
        self.proc.join()
        self.reaped = True
        with contextlib.suppress(OSError):
            self.conn.close()


class WorkerPool:
    """Spawned worker processes that run ``target(payload)`` one task at a time, each task under a wall-time limit.

    Parameters
    ----------
    target : callable
        A module-level function (workers import it): ``payload -> dict`` of
        a record's fields; it should not raise.
    workers : int
        How many processes run at once.
    time_limit : callable, optional
        ``key -> seconds or None``: the wall-time limit of a task.

    Notes
    -----
    Workers start with the ``spawn`` method (Pinocchio and forked threads
    do not mix) and get this process's ``sys.path``. A worker that dies
    while running a task (a crash in compiled code, ``os._exit``, the
    out-of-memory killer) fails that task alone; one that overruns its
    task's limit is killed with what it started, and the task fails with
    the limit in its message. Either way a new worker takes the remaining
    tasks.
    """

    def __init__(self, target, workers, *, time_limit=None):
        self.target = target
        self.n = max(int(workers), 1)
        self.time_limit = time_limit or (lambda key: None)
        self.ctx = multiprocessing.get_context("spawn")
        self.sys_path = [os.path.abspath(p) if p == "" or not os.path.isabs(p) else p for p in sys.path]

    def run(self, order, payload, finish):
        """Run the tasks ``order`` (keys; ``payload(key)`` is what a worker gets) and call ``finish(key, fields)`` for each.

        ``fields`` carries a ``left_running`` note when the task left threads or
        processes running (ended since). Interrupted (Ctrl-C, SIGTERM), it ends
        every worker before the interrupt propagates.
        """
        queue = list(order)
        busy, idle, lost = [], [], {}
        try:
            while queue or busy:
                while queue and len(busy) < self.n:
                    worker = idle.pop() if idle else _Worker(self.ctx, self.target, self.sys_path)
                    key = queue.pop(0)
                    worker.key, worker.limit = key, self.time_limit(key)
                    worker.deadline = None if worker.limit is None else time.monotonic() + worker.limit
                    try:
                        worker.conn.send((key, payload(key)))
                    except (OSError, EOFError):  # (it died before it took its task: a fresh one takes it, twice at most)
                        worker.end()
                        lost[key] = lost.get(key, 0) + 1
                        if lost[key] < 3:
                            queue.insert(0, key)
                        else:
                            finish(key, _failure_fields(_died(worker.proc.exitcode) + " (three workers died before taking it)"))
                        continue
                    busy.append(worker)
                deadlines = [w.deadline for w in busy if w.deadline is not None]
                timeout = None if not deadlines else max(min(deadlines) - time.monotonic(), 0.0)
                ready = wait_for([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout)
                now = time.monotonic()
                for worker in list(busy):
                    fields, retire = None, False
                    if worker.conn in ready:
                        try:
                            key, fields, left = worker.conn.recv()
                            note = describe_leftovers(left)
                            if note:
                                fields = dict(fields, left_running=f"the controller left {note} running; ended")
                                retire = bool(left["threads"])
                        except (EOFError, OSError):
                            fields = None
                    if fields is None and (worker.proc.sentinel in ready or worker.conn in ready):
                        worker.end(GRACE)
                        fields = _failure_fields(_died(worker.proc.exitcode))
                        retire = True
                    elif fields is None and worker.deadline is not None and now >= worker.deadline:
                        worker.stop()
                        fields = _failure_fields(f"did not finish within its wall-time limit of {worker.limit:g} s (--time-limit): "
                                                 "a controller whose step never returns, or a run far slower than expected; "
                                                 "its worker process was ended")
                        retire = True
                    if fields is None:
                        continue
                    busy.remove(worker)
                    key = worker.key
                    if retire:
                        worker.end(GRACE)
                    else:
                        idle.append(worker)
                    finish(key, fields)
        except BaseException:
            self._end(busy + idle, interrupted=True)
            raise
        self._end(busy + idle)

    def _end(self, workers, interrupted=False):
        """Stop ``workers``: asked to (or SIGTERM when interrupted), then SIGKILL after :data:`GRACE` seconds."""
        with held():
            for w in workers:
                if interrupted:
                    w.stop(signal.SIGTERM)
                else:
                    with contextlib.suppress(OSError, ValueError):
                        w.conn.send(None)
            end = time.monotonic() + GRACE
            for w in workers:
                w.end(max(end - time.monotonic(), 0.0))  # (what its tasks started in its group goes with it)


def _died(exitcode):
    how = f"exit status {exitcode}"
    if exitcode is not None and exitcode < 0:
        try:
            how = f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            how = f"killed by signal {-exitcode}"
    return (f"the worker process died while running it ({how}: os._exit or an exit in the plug-in, a crash in compiled "
            "code, or out of memory); rerun it alone with micbench run to see more")
