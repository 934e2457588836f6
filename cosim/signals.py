"""What a signal does to a `rifi` command: the process's handler of SIGINT, SIGTERM and SIGHUP
(:class:`StopSignals`, installed first thing by cosim.cli.main, before the slow imports),
the spawned workers' own (:func:`ignore_in_spawned_worker`, :func:`spawn_with_signals_blocked`),
and the parent-death signal that ends a child with its parent, even by SIGKILL (the log
writer, a pool's workers).  Only the standard library, imported when first needed: this
module is imported before anything else of rifi (docs/cli.md, Signals)."""

from __future__ import annotations

import contextlib
import os
import signal
import sys

__all__ = ["StopSignals", "ignore_in_spawned_worker", "spawned_worker", "say",
           "set_parent_death_signal", "start_parent_watchdog", "spawn_with_signals_blocked",
           "pool_spawns", "signals_held", "BLOCKED_AT_SPAWN", "POOL_BLOCKED"]


class StopSignals:
    """The command's handler of SIGINT, SIGTERM and SIGHUP, installed first thing in
    cosim.cli.main: the first signal raises KeyboardInterrupt (named: 'SIGTERM') wherever the
    command is (imports, parsing, loading), later ones are only recorded, and the third
    restores the default actions (a fourth ends the process at once, as during a run).

    hold(): record without raising; the signals held are handed to the next handler that
    takes them (cosim.sim.slave.defer_signals calls take_pending()): `rifi run` holds from
    just before the run, so a signal is the master's (the run ends at its next step, the log
    finished) or comes after the log is finished, and never interrupts the finishing."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self):
        self.received = []          # every signal, in order
        self.pending = []           # held ones not yet taken
        self.holding = False
        self.armed = True           # the next signal raises (once)
        self.in_hook = False
        self.raised = False
        self.status = None          # the command's exit status, once it has returned one
        self.command = None         # its name, once parsed
        self.old = {}
        self.old_hook = sys.unraisablehook

    def install(self):
        """In the main thread (elsewhere signal.signal refuses: nothing is installed).  An
        ignored signal stays ignored (`nohup rifi ...`: SIGHUP; a script's `rifi ... &`:
        SIGINT), as Python itself leaves SIGINT when it starts ignored.  One by one into
        self.old: a signal in between raises, and uninstall still undoes what was done."""
        try:
            for sig in self.SIGNALS:
                if signal.getsignal(sig) != signal.SIG_IGN:
                    previous = signal.signal(sig, self)
                    self.old[sig] = previous
        except ValueError:              # not the main thread
            return self
        self.old_hook, sys.unraisablehook = sys.unraisablehook, self.unraisable
        return self

    def uninstall(self):
        for sig, handler in self.old.items():
            signal.signal(sig, handler)
        if sys.unraisablehook == self.unraisable:
            sys.unraisablehook = self.old_hook
        self.old = {}

    def unraisable(self, info):
        """sys.unraisablehook: the KeyboardInterrupt raised here that struck where Python
        cannot raise (a weakref callback of the import system, a __del__) is not printed
        ("Exception ignored in ...") but delivered again, so that it stops the command."""
        if not (isinstance(info.exc_value, KeyboardInterrupt) and self.raised
                and self.received):
            return self.old_hook(info)
        import _thread
        self.in_hook = True                 # a signal meanwhile waits (__call__)
        try:
            signum = self.received.pop(0)   # counted again when it comes back
            self.raised, self.armed = False, True
            _thread.start_new_thread(self._resend, (signum,))   # no wait for the thread
        finally:
            self.in_hook = False

    @staticmethod
    def _resend(signum):
        import _thread
        import time
        time.sleep(0.001)                   # the hook has returned: raised where it can be
        # as if it came again to the main thread's Python handler (no signal is sent: once
        # the handlers are gone, at the interpreter's exit, this does nothing)
        _thread.interrupt_main(signum)

    def hold(self):
        self.holding = True

    @contextlib.contextmanager
    def deferred(self):
        """A signal during the block acts right after it, as if it had come then (the block
        is not interrupted); with hold() already on, it stays held."""
        if self.holding:
            yield
            return
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
            if self.pending and self.armed and not self.in_hook:
                self._raise(self.pending.pop(0))   # received keeps the order they came in

    def take_pending(self):
        taken, self.pending[:] = list(self.pending), []
        return taken

    def __call__(self, signum, frame):
        self.received.append(signum)
        if len(self.received) >= 3:
            for sig in self.old:
                signal.signal(sig, signal.SIG_DFL)
        if self.holding or not self.armed or self.in_hook:
            self.pending.append(signum)
            return
        self._raise(signum)

    def _raise(self, signum):
        """The one KeyboardInterrupt of the first signal that acts (named: 'SIGTERM')."""
        self.armed, self.raised = False, True
        raise KeyboardInterrupt(signal.Signals(signum).name)

    def interrupted(self):
        """Raise the KeyboardInterrupt of the signal again if one was raised: a library's
        C code may have turned it into another error (numpy's import: an ImportError)."""
        if self.raised:
            raise KeyboardInterrupt(self.first.name) from None

    @property
    def first(self):
        """The first signal received (a Signals), or None."""
        return signal.Signals(self.received[0]) if self.received else None

    def end_by_late_signal(self):
        """The last exit handler of the `rifi` process (registered first).  A signal held
        after the command returned (while its exit handlers ran) ends the process by that
        signal, with its status (128 + n to a shell), after one line; else the process ends
        here with the command's status, without the interpreter's own finalization (in
        which a signal would meet the default action, or be dropped): stdio flushed,
        os._exit.  Where the command returned no status (an exception, argparse's exit),
        the interpreter finishes as usual, the default actions back."""
        if self.received:
            _forget_unhandled_keyboard_interrupt()
        if self.status is None:
            for sig in self.old:
                signal.signal(sig, signal.SIG_DFL)
            return
        _flush_all()                # before the last look at the signals: then at once out
        late = self.take_pending()
        if late and self.status <= 128:
            self._exit_by(late[0])
        os._exit(self.status)

    def _exit_by(self, signum):
        _flush_all()
        say(f"rifi{' ' + self.command if self.command else ''}: "
            f"{signal.Signals(signum).name} came as it exited, its work done (exit status "
            f"{self.status} before it)")
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)


def _flush_all():
    """Python's stdout and stderr, then the C library's streams (what C code printed)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    try:
        import ctypes
        ctypes.CDLL(None).fflush(None)
    except (AttributeError, OSError):
        pass


def _forget_unhandled_keyboard_interrupt():
    """CPython ends a process by SIGINT (or, SIGINT blocked, with 130) when a KeyboardInterrupt
    went through one of its PyRun_* calls, even one rifi then handled: C code that runs
    Python that way (an extension's set-up) sets that flag when a signal's KeyboardInterrupt
    strikes inside it.  rifi has said which signal and set its status: the flag is cleared
    (a private variable of CPython: where it is not found, nothing is done)."""
    try:
        import ctypes
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (AttributeError, OSError, ValueError, ImportError):
        pass


def spawned_worker():
    """Whether this process is a worker a `rifi` command spawned (a --jobs pool's, a Dask
    LocalCluster's): multiprocessing's spawn imports the parent's main module (cosim.cli, or
    the console script that imports it) while it prepares the child, before any of the
    worker's own code."""
    mp = sys.modules.get("multiprocessing.process")
    return mp is not None and bool(getattr(mp.current_process(), "_inheriting", False))


def ignore_in_spawned_worker():
    """In a spawned worker (only): SIGINT and SIGHUP ignored, then unblocked.  A terminal's
    Ctrl-C or hang-up reaches the whole process group, and the parent decides what stops;
    the parent started the worker with them blocked (cosim.studies.executor), so that none
    reached it half-started.  A run in the worker defers them with its own handler."""
    if spawned_worker():
        for sig in (signal.SIGINT, signal.SIGHUP):
            signal.signal(sig, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGHUP})


def say(line):
    """One line on stderr, whatever stderr is (closed, a broken pipe)."""
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def set_parent_death_signal(sig):
    """prctl(PR_SET_PDEATHSIG, sig) for this process (Linux): the kernel sends ``sig`` when
    the parent (the thread that forked it) ends, even by SIGKILL.  False where unavailable."""
    import ctypes
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)     # the process's own symbols: libc's
        return libc.prctl(1, int(sig), 0, 0, 0) == 0     # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return False


def start_parent_watchdog(parent, on_death, period=0.5):
    """A daemon thread that calls on_death() once os.getppid() is no longer ``parent``."""
    import threading
    import time

    def watch():
        while os.getppid() == parent:
            time.sleep(period)
        on_death()
    threading.Thread(target=watch, name="rifi-parent-watchdog", daemon=True).start()


class ParentGone(Exception):
    """The parent died while a process watching it (:func:`watch_parent`) waited."""


def watch_parent(parent):
    """For a helper process that must outlive no ``parent`` but first finish its work (the log
    writer and the zygote that forks it): on Linux the kernel sends it SIGTERM when the parent
    dies (prctl PR_SET_PDEATHSIG; a watchdog thread polling the parent elsewhere).  SIGINT,
    SIGTERM and SIGHUP from anyone else are ignored: they are for the simulator, which ends the
    run and then tells its helpers.  Returns the state {"waiting", "gone"} the helper's loop
    reads: "gone" once the parent has died; while "waiting" is set, its death raises
    ParentGone."""
    state = {"waiting": False, "gone": False}

    def on_signal(signum, frame):
        if os.getppid() != parent:          # reparented: the parent has died
            state["gone"] = True
            if state["waiting"]:
                raise ParentGone
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    if not set_parent_death_signal(signal.SIGTERM):
        start_parent_watchdog(parent, lambda: os.kill(os.getpid(), signal.SIGTERM))
    if os.getppid() != parent:              # died before the death signal was set
        state["gone"] = True
    return state


def record_signals(into, sigs=(signal.SIGINT, signal.SIGTERM, signal.SIGHUP)) -> dict:
    """Install a handler that only appends each stop signal to the list ``into``; the third
    restores the default actions (so that a fourth ends a hung process).  A signal ignored by
    whoever started the process stays ignored (`nohup`, a script's `rifi ... &`), as Python
    itself leaves them.  Returns the handlers replaced, {signal: handler}."""
    def record(signum, frame):
        into.append(signum)
        if len(into) >= 3:
            for sig in old:
                signal.signal(sig, signal.SIG_DFL)
    old = {sig: signal.signal(sig, record) for sig in sigs
           if signal.getsignal(sig) != signal.SIG_IGN}
    return old


@contextlib.contextmanager
def signals_held(held):
    """SIGINT, SIGTERM and SIGHUP recorded (into the list held), not acted on, while a Dask
    LocalCluster starts: an exception inside Dask's start-up leaves nannies half-made, with
    tracebacks of their own.  The third restores the default actions (a hung start)."""
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    old = record_signals(held)
    try:
        yield held
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


#: what a child of multiprocessing's spawn starts with blocked (see spawn_with_signals_blocked)
BLOCKED_AT_SPAWN = {signal.SIGINT, signal.SIGHUP}
#: and a --jobs pool's worker (SIGTERM too: the executor's interrupt_workers must not end a
#: worker half-started)
POOL_BLOCKED = BLOCKED_AT_SPAWN | {signal.SIGTERM}
_SPAWNING = {}      # thread id -> the extra signals blocked for the children it spawns


@contextlib.contextmanager
def pool_spawns():
    """The workers this thread spawns meanwhile are a --jobs pool's: POOL_BLOCKED."""
    import threading
    me = threading.get_ident()
    _SPAWNING[me] = POOL_BLOCKED
    try:
        yield
    finally:
        _SPAWNING.pop(me, None)


def spawn_with_signals_blocked():
    """multiprocessing's spawn (util.spawnv_passfds: the fork and exec of every child it
    starts, a --jobs pool's workers, a LocalCluster's, the resource tracker) with SIGINT and
    SIGHUP blocked in the spawning thread, once for the process.  The child inherits the
    mask: a terminal's Ctrl-C or hang-up, sent to the whole process group, cannot reach one
    half-started (a KeyboardInterrupt traceback from its bootstrap) nor the resource tracker
    (killed by SIGHUP, it left KeyError tracebacks of its successor); a worker ignores them,
    then unblocks them (cosim.studies.executor's worker initializer; a LocalCluster's worker
    when it imports rifi's main module: ignore_in_spawned_worker).  The parent decides what
    stops, and gets its signal at once.  SIGTERM stays, but for a pool's workers
    (pool_spawns): Dask's nannies stop their workers with it."""
    from multiprocessing import util
    spawn = util.spawnv_passfds
    if getattr(spawn, "rifi_sigint_blocked", False):
        return

    def spawnv_passfds(path, args, passfds):
        import threading
        extra = _SPAWNING.get(threading.get_ident(), ())
        old = signal.pthread_sigmask(signal.SIG_BLOCK, BLOCKED_AT_SPAWN | set(extra))
        try:
            return spawn(path, args, passfds)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    spawnv_passfds.rifi_sigint_blocked = True
    util.spawnv_passfds = spawnv_passfds
