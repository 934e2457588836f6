"""Where many independent runs go: local processes or a Dask cluster, behind one API.

    --jobs N                 N local worker processes (default: the number of cores)
    --dask local:N           a dask.distributed LocalCluster of N single-threaded processes
    --dask tcp://HOST:PORT   an existing dask.distributed scheduler (and its workers)

Every caller (``rifi sweep``; later ``rifi bound`` and ``rifi reproduce``) uses the same code:
:meth:`Executor.imap_unordered` submits a bounded window of tasks and yields
``(index, result)`` as they finish; a caller that wants a deterministic table sorts by index.

Why ``--jobs`` is a ``concurrent.futures.ProcessPoolExecutor`` and not a LocalCluster
(measured on the project's shared 2-core machine, benchmarks/bench_sweep.py): a 2-process
pool is up and has run its first task in 1.1-3.4 s and costs ~0.6 ms a task; a 2-worker
LocalCluster takes 3.5-6.6 s to start (+ ~0.8-1.7 s to stop) and ~12 ms a task.  A point is 0.1-1 s, so for the
small local sweeps people run most, a LocalCluster would double the wall time.  Both sit
behind the same two calls (submit, wait for the first done), so the caller's loop is one.

FMUs are loaded once per worker: cosim.sim.master caches the extracted FMU folders and the
FMU2Slave objects per process, and both pools keep their processes for the whole map
(single-threaded Dask workers; the pool's processes are never recycled).

Tasks must be module-level functions of an importable package (Dask pickles them by name),
and on a remote cluster every worker needs rifi installed and the scenario and FMU files at
the same paths (a shared filesystem).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
from concurrent import futures as cf
from concurrent.futures.process import BrokenProcessPool

from cosim.signals import (BLOCKED_AT_SPAWN, POOL_BLOCKED, pool_spawns, signals_held,
                           spawn_with_signals_blocked)

__all__ = ["Executor", "ProcessExecutor", "DaskExecutor", "ExecutorError",
           "add_executor_options", "executor_from_args", "make_executor", "default_jobs"]


#: where the sockets of a local Dask cluster listen unless --dask-host says otherwise
LOCAL_HOST = "127.0.0.1"


class ExecutorError(ValueError):
    """A bad --jobs / --dask value, or a scheduler that cannot be reached (exit 2)."""


def default_jobs() -> int:
    """The cores this process may use (the affinity mask, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class Executor:
    """submit / wait-for-first / cancel / close, plus the one loop every caller uses."""

    kind = "?"
    #: seconds from the constructor to workers ready (the start-up overhead)
    startup_time = 0.0

    @property
    def n_workers(self) -> int:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def submit(self, fn, arg):
        raise NotImplementedError

    def _wait_first(self, pending, timeout):
        """(done, not_done) once at least one future of pending is done or timeout passed."""
        raise NotImplementedError

    def cancel(self, pending):
        for f in pending:
            f.cancel()

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def imap_unordered(self, fn, args, window=None):
        """Yield (i, outcome) for fn(args[i]) as each finishes; outcome is the result, or
        the exception the task raised (a task error never stops the others).

        At most ``window`` tasks are in flight (default 2 per worker): a sweep of 10^5 points
        does not queue 10^5 futures, a worker that dies takes only its own tasks with it, and
        on an interrupt few tasks are left to cancel.  On KeyboardInterrupt (or close of the
        generator) the tasks in flight are cancelled.
        """
        args = list(args)
        window = max(1, window or 2 * self.n_workers)
        nxt = 0
        pending = {}
        try:
            while nxt < len(args) or pending:
                while nxt < len(args) and len(pending) < window:
                    pending[self.submit(fn, args[nxt])] = nxt
                    nxt += 1
                # a timeout keeps the main thread returning to Python, so that a signal
                # handler (Ctrl-C, SIGTERM) runs promptly
                done, _ = self._wait_first(list(pending), timeout=0.5)
                for f in sorted(done, key=lambda f: pending[f]):
                    i = pending.pop(f)
                    try:
                        yield i, f.result()
                    except (KeyboardInterrupt, GeneratorExit):
                        raise
                    except BaseException as e:  # noqa: BLE001 - the task's own error is data
                        yield i, e
        finally:
            if pending:
                self.cancel(list(pending))


    def map(self, fn, args, window=None):
        """[fn(a) for a in args] on the workers, in the order of args; the first task error
        (in that order) is raised after all have finished."""
        args = list(args)
        out = [None] * len(args)
        for i, r in self.imap_unordered(fn, args, window):
            out[i] = r
        for r in out:
            if isinstance(r, BaseException):
                raise r
        return out


class ProcessExecutor(Executor):
    """``--jobs N``: a ProcessPoolExecutor of N spawned processes (never forked: the parent
    may hold loaded FMUs and threads)."""

    kind = "jobs"

    def __init__(self, jobs: int):
        import multiprocessing as mp
        if jobs < 1:
            raise ExecutorError(f"--jobs: expected a number of processes >= 1, got {jobs}")
        t = time.perf_counter()
        self._n = jobs
        self._ctx = mp.get_context("spawn")
        _quiet_tracker()
        spawn_with_signals_blocked()       # see _worker_init
        self._pool = None
        self._before = _child_pids()
        try:
            with pool_spawns():
                self._pool = self._new_pool()
                # start the processes now: start-up is measured here, not in the first task
                futs = [self._pool.submit(_ping) for _ in range(jobs)]
            for f in futs:
                f.result()
        except BaseException:               # a signal (or an error) while they start
            self._abandon()
            raise
        self.startup_time = time.perf_counter() - t

    def _abandon(self):
        """Kill the workers and drop the pool: nothing of theirs is worth waiting for.  Also
        one being spawned when the signal came, not yet the pool's: multiprocessing's exit
        handler would wait for it forever."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._kill_leftovers()

    def _kill_leftovers(self):
        """SIGKILL to every child this pool started that is still there (not the resource
        tracker, which outlives the pool and ends with this process)."""
        from multiprocessing import resource_tracker
        tracker = getattr(getattr(resource_tracker, "_resource_tracker", None), "_pid", None)
        for pid in _child_pids() - self._before - {tracker}:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)

    def _new_pool(self):
        import threading
        # the kernel's parent-death signal is tied to the thread that spawned the worker:
        # from another thread, which may end before this process, the watchdog instead
        by_kernel = threading.current_thread() is threading.main_thread()
        return cf.ProcessPoolExecutor(self._n, mp_context=self._ctx, initializer=_worker_init,
                                      initargs=(os.getpid(), by_kernel))

    @property
    def n_workers(self):
        return self._n

    def describe(self):
        return f"{self._n} local process{'es' if self._n != 1 else ''}"

    def submit(self, fn, arg):
        with pool_spawns():                # a submit may start a worker
            try:
                return self._pool.submit(fn, arg)
            except BrokenProcessPool:
                # a worker died (an FMU crashed the process): the tasks it had are reported
                # broken to the caller; the rest go to a new pool
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new_pool()
                return self._pool.submit(fn, arg)

    def _wait_first(self, pending, timeout):
        return cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)

    def interrupt_workers(self, sig=signal.SIGTERM):
        """Ask the running tasks to stop: the master, in each worker's main thread, finishes
        the current step and returns status 'interrupted' (its log finished)."""
        for pid in list(getattr(self._pool, "_processes", None) or {}):  # our own children
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)
        # a worker the pool lost track of (CPython 3.11's manager thread can die of an
        # InvalidStateError when a worker dies as futures are cancelled) would be waited for
        # forever by multiprocessing's exit handler
        self._kill_leftovers()


def _child_pids():
    """The pids of this process's children (Linux: /proc/self/task/*/children), else none."""
    pids = set()
    try:
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/children") as f:
                pids.update(int(p) for p in f.read().split())
    except OSError:
        pass
    return pids


def _quiet_tracker():
    """multiprocessing's resource tracker (a process a pool or a LocalCluster starts) takes
    this process's warning options: after a SIGKILL of this process it still removes the
    semaphores, without a "leaked semaphore objects" warning on the terminal."""
    if _QUIET_TRACKER not in sys.warnoptions:
        sys.warnoptions.append(_QUIET_TRACKER)


_QUIET_TRACKER = "ignore:resource_tracker:UserWarning"


def _worker_init(parent=None, by_kernel=True):
    # Ctrl-C reaches every process of the terminal's group: an idle worker ignores it (the
    # parent decides what stops); during a run the master installs its own handler, which
    # ends the run cleanly at the next step, and restores this one afterwards
    # (SIGHUP too; SIGTERM when idle is caught and dropped, not ignored: interrupt_workers'
    # SIGTERM is for a running task, whose master takes it, and takes no ignored signal)
    for sig in BLOCKED_AT_SPAWN:
        signal.signal(sig, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _idle_worker_signal)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, POOL_BLOCKED)   # spawn_with_signals_blocked
    if parent is not None:
        die_with_parent(parent, by_kernel)


def _idle_worker_signal(signum, frame):
    """An idle pool worker's SIGTERM: nothing to stop (the parent ends the pool)."""


def die_with_parent(parent, by_kernel=True):
    """End this worker process when ``parent`` does, even by SIGKILL: the kernel's
    parent-death signal (Linux prctl PR_SET_PDEATHSIG, SIGKILL: a pool's worker has nothing
    to finish; its point's MCAP, if kept, stays a recoverable .partial), else a watchdog
    thread polling os.getppid().  A parent already gone ends it at once."""
    from cosim.signals import set_parent_death_signal, start_parent_watchdog
    if not (by_kernel and set_parent_death_signal(signal.SIGKILL)):
        start_parent_watchdog(parent, lambda: os._exit(1))
    if os.getppid() != parent:
        os._exit(1)


def _ping():
    return os.getpid()


class DaskExecutor(Executor):
    """``--dask local:N`` (a LocalCluster it owns) or ``--dask tcp://HOST:PORT`` (a client of
    an existing scheduler; its workers are left running)."""

    kind = "dask"

    def __init__(self, address: str, connect_timeout: float = 10.0, host: str = LOCAL_HOST,
                 dashboard: bool = False):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as e:
            raise ExecutorError(f"--dask needs dask[distributed]: {e}") from None
        t = time.perf_counter()
        self.address = address
        self._cluster = None
        self.dashboard_link = None
        if address.startswith("local:"):
            n = _positive_int(address[6:], f"--dask {address}")
            # single-threaded worker processes: the FMUs (pythonfmu, one embedded Python)
            # are not meant to step in two threads of one process at once
            # the workers log nothing below CRITICAL: a task's error is its point's row, and
            # a worker's heartbeat that finds the scheduler closed first (a sweep stopped by
            # a signal while points run) is no error of the sweep
            # a terminal's Ctrl-C reaches the whole process group, and the parent decides
            # what stops (it closes the cluster); a worker would otherwise print the
            # KeyboardInterrupt traceback of its event loop: the workers start with SIGINT
            # blocked (spawn_with_signals_blocked), then ignore it.  A signal to this process
            # while the cluster starts is held and acted on once it is up (signals_held)
            # every socket on ``host`` (127.0.0.1 unless --dask-host says otherwise): the
            # scheduler, the nannies, the workers and the scheduler's HTTP routes (health,
            # metrics; the dashboard only with --dashboard), each on a free port, not 8786 /
            # 8787: another cluster on the machine must not matter
            http = f"{_bracketed(host)}:0"
            self.client = None
            _quiet_tracker()
            spawn_with_signals_blocked()
            held = []
            try:
                with signals_held(held):
                    self._cluster = LocalCluster(n_workers=n, threads_per_worker=1,
                                                 processes=True, host=host,
                                                 dashboard_address=None,
                                                 scheduler_kwargs={"dashboard_address": http,
                                                                   "dashboard": dashboard},
                                                 silence_logs=logging.CRITICAL)
                    self.client = Client(self._cluster)
                if held:                    # a signal while it started: acted on now, by
                    self.close()            # the handler in place (rifi's: one line)
                    signal.raise_signal(held[0])
            except BaseException as e:      # a signal while it starts, a host it cannot use
                self.close()
                if held and not isinstance(e, KeyboardInterrupt):   # Dask's error came
                    signal.raise_signal(held[0])   # from the signal (a worker it killed)
                if isinstance(e, OSError):
                    raise ExecutorError(f"--dask {address} on --dask-host {host}: cannot "
                                        f"start the cluster: {e}") from None
                raise
            if dashboard:
                self.dashboard_link = self.client.dashboard_link
        else:
            if "://" not in address:
                raise ExecutorError(f"--dask: expected local:N or a scheduler address such as "
                                    f"tcp://HOST:PORT, got {address!r}")
            try:
                self.client = Client(address, timeout=connect_timeout)
            except (OSError, TimeoutError) as e:
                raise ExecutorError(f"--dask {address}: cannot reach the scheduler: {e}") from None
            try:   # a scheduler with no workers would hang every task
                self.client.wait_for_workers(1, timeout=connect_timeout)
            except (OSError, TimeoutError):
                self.client.close()
                raise ExecutorError(f"--dask {address}: the scheduler has no workers "
                                    f"(waited {connect_timeout:g} s)") from None
        self.startup_time = time.perf_counter() - t

    @property
    def n_workers(self):
        return max(1, sum(self.client.nthreads().values()))

    def describe(self):
        where = "LocalCluster" if self._cluster is not None else self.address
        board = f", dashboard {self.dashboard_link}" if self.dashboard_link else ""
        return f"dask {where}, {self.n_workers} worker thread(s){board}"

    def submit(self, fn, arg):
        # pure=False: two equal tasks are two runs (Dask would otherwise share one result)
        return self.client.submit(fn, arg, pure=False)

    def _wait_first(self, pending, timeout):
        from dask.distributed import wait
        try:
            done, not_done = wait(pending, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set(), set(pending)
        return done, not_done

    def cancel(self, pending):
        self.client.cancel(pending)

    def close(self):
        if getattr(self, "_closed", False):
            return
        self._closed = True
        # the workers' heartbeats log errors when the scheduler goes first: the run is over
        for name in ("distributed", "distributed.worker", "distributed.nanny",
                     "distributed.core", "distributed.scheduler"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        try:
            if self.client is not None:
                self.client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()


def _positive_int(text, what):
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise ExecutorError(f"{what}: expected a number of workers >= 1, got {text!r}")
    return n


def _bracketed(host):
    """An IPv6 address in brackets for HOST:PORT ('::1' -> '[::1]')."""
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def make_executor(jobs=None, dask=None, host=LOCAL_HOST, dashboard=False) -> Executor:
    """An executor from the option values (dask wins; jobs None = the number of cores).
    host, dashboard: where a `--dask local:N` cluster listens, and whether with a dashboard."""
    if dask:
        return DaskExecutor(dask, host=host, dashboard=dashboard)
    return ProcessExecutor(default_jobs() if jobs is None else jobs)


def add_executor_options(parser):
    """--jobs N | --dask ADDRESS, mutually exclusive, and --dask-host, --dashboard for a
    local cluster (for any subcommand)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--jobs", type=int, default=None, metavar="N",
                   help=f"local worker processes (default: the number of cores, {default_jobs()})")
    g.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="a Dask cluster: tcp://HOST:PORT (an existing scheduler) or local:N "
                        "(a LocalCluster of N processes)")
    parser.add_argument("--dask-host", default=LOCAL_HOST, metavar="HOST",
                        help="the address every socket of a --dask local:N cluster listens on "
                             f"(scheduler, nannies, workers, dashboard; default {LOCAL_HOST}: "
                             "this machine only; 0.0.0.0 opens them to the network)")
    parser.add_argument("--dashboard", action="store_true",
                        help="start the Dask dashboard of a --dask local:N cluster (off by "
                             "default) and print its address")
    return parser


def executor_from_args(args) -> Executor:
    """The executor the parsed --jobs / --dask ask for; raises ExecutorError (exit 2).  With
    --dashboard the dashboard's address is printed on stderr."""
    import sys
    dask, host = getattr(args, "dask", None), getattr(args, "dask_host", LOCAL_HOST)
    dashboard = getattr(args, "dashboard", False)
    local = bool(dask) and dask.startswith("local:")
    if not local and (dashboard or host != LOCAL_HOST):
        raise ExecutorError("--dashboard and --dask-host are for --dask local:N (the cluster "
                            "rifi starts), not for --jobs or an existing scheduler")
    if not host or any(c.isspace() or c in "/" for c in host):
        raise ExecutorError(f"--dask-host: expected a host name or an address, got {host!r}")
    ex = make_executor(jobs=getattr(args, "jobs", None), dask=dask, host=host,
                       dashboard=dashboard)
    if getattr(ex, "dashboard_link", None):
        import importlib.util
        note = "" if importlib.util.find_spec("bokeh") else \
            " (bokeh is not installed: the page says how to add it)"
        print(f"rifi: the Dask dashboard is at {ex.dashboard_link}{note}", file=sys.stderr)
    return ex
