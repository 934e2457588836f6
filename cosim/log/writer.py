"""The MCAP log in a writer process: encoding and writing leave the stepping loop.

:class:`ProcessLogger` has the interface of :class:`cosim.log.mcap.McapLogger` (metadata,
attach, step, flush, event, finish, n_messages).  The simulating process keeps only the
values: each step's V is copied into a batch, and a full batch (100 steps) goes down a pipe
as raw float64 bytes.  A writer process, started before the FMUs start, builds the real
McapLogger on the run's claimed ``.partial`` (cosim/sim/output.py), encodes and writes; so the
file is the one McapLogger writes in process, message for message.

The writer is forked by this process's zygote (cosim/log/zygote.py: a small fresh process
started once), so that it shares no memory with the simulator, and its job (the file, the
scenario, the slots) is the pipe's first message; where the zygote cannot run (or with
RIFI_WRITER=fork) it is forked from the simulator itself, which then pays a copy-on-write
page fault for each page it writes while the writer lives.

The writer also finishes the file when the simulator dies: on end-of-file of the pipe with
no ``finish`` (the parent was killed, even by SIGKILL) it writes the steps it has, an event
and a ``run`` record with status ``lost`` ("lost the simulator at t = ..."), the summary,
and renames the file into place.  It ignores SIGINT, SIGTERM and SIGHUP: those are for the
simulator, which ends the run and then tells the writer to finish.  It never outlives the
simulator either: the kernel tells it when the simulator dies (Linux's parent-death signal;
elsewhere a watchdog thread polls the parent), and it finishes the file as on end-of-file,
even if another process still holds the pipe open.  A writer that fails (a full disk) sends
its reason, read by the simulator before anything else: "the disk is full: X.partial".

With ``live`` (cosim.live.server.LiveOptions: ``rifi run --live``) the writer also serves what
it writes over the Foxglove WebSocket protocol (cosim.live.server.LiveTap, the logger's tap):
once the logger has registered the log's channels it starts the server and tells the
simulator where it listens, or why it cannot (a port in use: cosim.live.server.LiveError,
raised here before any step; the .partial is then dropped); the simulator then sends
its batches at least every LIVE_FLUSH_S of wall time, and the writer writes (and serves) each
batch as it comes.  The server ends with the writer: when the file is finished, however the
run ended.

os.fork, not multiprocessing: from the zygote it starts in ~1 ms with the modules already
imported, and the zygote and the fork work inside daemonic processes (a Dask worker, a
multiprocessing pool), where multiprocessing refuses to start children.  A forked child never
returns into its parent's code: it leaves by os._exit, so no atexit handler of the parent
(FMUs, temporary folders) runs in it.  The writer's last word carries its CPU time
(RunResult.writer_cpu_time).
"""

from __future__ import annotations

import dataclasses
import errno
import os
import signal
import sys
import time
from multiprocessing.connection import Connection

import numpy as np

__all__ = ["ProcessLogger"]

BATCH = 100   # steps a message; as McapLogger.BATCH, so both write the same chunks


class ProcessLogger:
    """An McapLogger in a forked writer process; see the module docstring."""

    commits = True      # the writer renames the finished file into place (Claim.commit)

    def __init__(self, claim, scenario, slots, n_slots, compression="lz4", live=None):
        r, w = os.pipe()
        rr, rw = os.pipe()
        _widen(w)
        from cosim.log import zygote
        zyg = zygote.get()
        self._request = self._pid = None
        if zyg is not None:
            try:
                self._request = zyg.fork([r, rw, claim.fd])
            except OSError:                     # the zygote has gone: fork it from here
                self._request = None
        if self._request is not None:
            os.close(r)
            os.close(rw)
            self._conn = Connection(w, readable=False)
            # the writer's first message: what it writes (it shares no memory with this process)
            # (the live options without their callback, which is the simulator's)
            self._conn.send(("job", os.path.abspath(claim.target), scenario, slots, compression,
                             None if live is None else dataclasses.replace(live, on_listen=None)))
        else:
            self._pid = _fork_writer(r, w, rr, rw, claim, scenario, slots, compression, live)
            self._conn = Connection(w, readable=False)
        self._result = Connection(rr, writable=False)
        self._rows = np.empty((BATCH, n_slots))
        self._times = []
        self.n_messages = 0
        self.error = None
        self.errno = None
        self.cpu_time = None                # the writer's CPU seconds, from its last word
        self._finished = False
        self.live_port = None               # where the live server listens (with live)
        self._every = 0.0                   # with live: flush at least this often (s)
        self._next = 0.0
        if live is not None:
            self._start_live(live)

    @property
    def pid(self):
        """The writer process's pid (None: the zygote ended before it answered)."""
        return self._pid if self._request is None else self._request.pid

    def _wait(self):
        """Until the writer has ended: reaped when it is this process's child, else watched
        (the zygote reaps it)."""
        if self._request is None:
            _reap(self._pid)
        elif self.pid is not None:
            _wait_gone(self.pid)

    def _start_live(self, live):
        """The writer's first word: the live server's port, or why it could not listen
        (then the writer has ended: LiveError, nothing written)."""
        from cosim.live.server import LIVE_FLUSH_S, LiveError
        word = None
        try:
            if self._result.poll(120.0):
                word = self._result.recv()
        except (EOFError, OSError):
            pass
        if not (isinstance(word, tuple) and word[:1] == ("live",)) or word[1] is None:
            if word is None:                  # silent (hung, or ended): it must not go on
                try:
                    os.kill(self.pid, signal.SIGKILL)
                except OSError:
                    pass
            self._conn.close()
            self._result.close()
            self._wait()
            self._finished = True
            if isinstance(word, tuple) and word[:1] != ("live",) and len(word) > 1:
                self.error = word[1]              # the writer failed first (a full disk)
                self.errno = word[2] if len(word) > 2 else None
                raise self._failure()
            why = word[2] if isinstance(word, tuple) and len(word) > 2 else \
                "the log writer process ended before its server listened"
            raise LiveError(live.host, live.port, why)
        self.live_port = word[1]
        self._every = LIVE_FLUSH_S
        self._next = time.perf_counter() + self._every

    def _send(self, msg):
        if self.error is not None:          # the writer has stopped: every later call says why
            raise self._failure()
        try:
            self._conn.send(msg)
        except OSError as e:                # the writer has ended (a full disk): its report first
            self._read_report(f"the log writer process ended early ({e.strerror or e})")
            raise self._failure() from None

    def _read_report(self, otherwise, timeout=5.0):
        """The writer's last word (messages written, error, errno) into n_messages, error and
        errno; ``otherwise`` when it sent none (it was killed)."""
        try:
            if self._result.poll(timeout):
                report = self._result.recv()
                self.n_messages, self.error = report[0], report[1]
                self.errno = report[2] if len(report) > 2 else None
                self.cpu_time = report[3] if len(report) > 3 else None
                return
        except (EOFError, OSError):
            pass
        self.error = self.error or otherwise

    def _failure(self):
        """The writer's failure as an OSError (errno ENOSPC for a full disk)."""
        return OSError(self.errno, self.error) if self.errno else OSError(self.error)

    def metadata(self, name, data):
        self.flush()
        self._send(("metadata", name, data))

    def attach(self, name, data, media_type="application/toml"):
        self.flush()
        self._send(("attach", name, data, media_type))

    def step(self, t_ns, V, finite=True):
        n = len(self._times)
        self._rows[n] = V
        self._times.append(t_ns)
        if n + 1 == BATCH or (self._every and time.perf_counter() >= self._next):
            self.flush()

    def flush(self):
        if self._times:
            n = len(self._times)
            self._send(("steps", self._times, self._rows[:n].tobytes()))
            self._times = []
            if self._every:
                self._next = time.perf_counter() + self._every

    def event(self, t_ns, message, level="info", name="cosim"):
        self.flush()
        self._send(("event", t_ns, message, level, name))

    def finish(self):
        """Tell the writer to finish and rename the file; wait for it.  Raises OSError with
        the writer's reason when it could not (a full disk): the .partial is then kept."""
        if self._finished:
            return
        self._finished = True
        try:
            self.flush()
            self._send(("finish",))
            self._read_report("the log writer process ended without finishing the log",
                              timeout=None)
        except OSError:
            pass                            # the writer's report is in self.error
        finally:
            self._conn.close()
            self._result.close()
            self._wait()
        if self.error:
            raise self._failure()


def _fork_writer(r, w, rr, rw, claim, scenario, slots, compression, live):
    """The writer forked from this process (when there is no zygote): its pid."""
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:                                    # the writer
        code = 1
        try:
            os.close(w)
            os.close(rr)
            code = _writer(Connection(r), Connection(rw), claim, scenario, slots,
                           compression, parent, live)
        except BaseException:  # noqa: BLE001 - never back into the parent's code
            pass
        finally:
            os._exit(code)
    os.close(r)
    os.close(rw)
    return pid


def writer_main(r, rw, claim_fd, parent):
    """A writer forked by the zygote (cosim/log/zygote.py), on the descriptors the simulator
    passed: its job is the pipe's first message.  Its parent is the zygote, which ends only
    after the simulator has.  Returns its exit status."""
    from cosim.output import Claim
    state = _watch_parent(parent)
    conn, result = Connection(r), Connection(rw)
    try:
        if state["gone"] and not conn.poll(0):
            raise _ParentGone
        state["waiting"] = True
        try:
            job = conn.recv()
        finally:
            state["waiting"] = False
    except (EOFError, OSError, _ParentGone):    # the simulator died before it said what
        return 1
    _, target, scenario, slots, compression, live = job
    return _writer(conn, result, Claim(target, claim_fd), scenario, slots, compression,
                   parent, live, state)


def _wait_gone(pid, timeout=30.0):
    """Wait until the process pid (not a child of this one) has ended."""
    import select
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return
    except (OSError, AttributeError):           # no pidfd here: poll
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return
            except PermissionError:
                pass
            time.sleep(0.005)
        return
    try:
        while True:
            try:
                select.select([fd], [], [], timeout)
                return
            except InterruptedError:
                continue
    finally:
        os.close(fd)


def _cpu_seconds():
    """This process's CPU time (user + system), counted from its fork."""
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


#: bytes of pipe buffer asked for: the writer spends its first ~60 ms importing mcap and opening
#: the file, and with Linux's default 64 KB the simulator's first batches (~300 KB each for
#: dual_arm_motion) blocked on it, ~37 ms of a 2.5 s run's loop (measured); 1 MB is Linux's
#: default /proc/sys/fs/pipe-max-size
PIPE_BYTES = 1 << 20


def _widen(fd):
    """Ask for a PIPE_BYTES pipe buffer (Linux's F_SETPIPE_SZ); where refused, the default."""
    import fcntl
    if hasattr(fcntl, "F_SETPIPE_SZ"):
        try:
            fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass


def _reap(pid):
    """Wait for the writer; a signal meanwhile (deferred by the master) does not stop the wait."""
    while True:
        try:
            os.waitpid(pid, 0)
            return
        except ChildProcessError:
            return
        except InterruptedError:
            continue


class _ParentGone(Exception):
    """The simulator died while the writer waited for its next message."""


def _watch_parent(parent):
    """The writer outlives no simulator: on Linux the kernel sends it SIGTERM when the
    simulator dies (prctl PR_SET_PDEATHSIG; a watchdog thread polling the parent elsewhere).
    SIGINT, SIGTERM and SIGHUP from anyone else are ignored: they are for the simulator, which
    ends the run and then tells the writer to finish.  Returns the state the loop reads."""
    state = {"waiting": False, "gone": False}

    def on_signal(signum, frame):
        if os.getppid() != parent:          # reparented: the simulator has died
            state["gone"] = True
            if state["waiting"]:
                raise _ParentGone
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    from cosim.signals import set_parent_death_signal, start_parent_watchdog
    if not set_parent_death_signal(signal.SIGTERM):
        start_parent_watchdog(parent, lambda: os.kill(os.getpid(), signal.SIGTERM))
    if os.getppid() != parent:              # died before the death signal was set
        state["gone"] = True
    return state


def _listen(tap, result):
    """The live server listening (the logger's channels registered) and the simulator told
    where; or told why not (False)."""
    from cosim.live.server import LiveError
    try:
        port = tap.listen()
    except LiveError as e:
        result.send(("live", None, e.expected))
        return False
    except Exception as e:  # noqa: BLE001 - told to the simulator: exit 2, nothing written
        result.send(("live", None, f"{type(e).__name__}: {e}"))
        return False
    result.send(("live", port, None))
    return True


#: glibc's mallopt parameters M_TRIM_THRESHOLD and M_MMAP_THRESHOLD, and what the writer sets them
#: to: the chunk being written (~1 MB) and LZ4's buffers are allocated and freed at every chunk;
#: with glibc's defaults (128 kB) each is a fresh mmap, or the freed top of the heap is handed
#: back, and every page of the next one is a page fault again (~3 us each on the benchmark's
#: host: a few us a step). 64 MB keeps them in the heap.
MALLOPT = {-1: 64 << 20, -3: 64 << 20}


def _keep_heap():
    """The writer's allocations kept in its heap (MALLOPT); nothing where glibc is absent."""
    try:
        import ctypes
        libc = ctypes.CDLL(None)
        for param, value in MALLOPT.items():
            libc.mallopt(param, value)
    except (OSError, AttributeError):   # not glibc: its own allocator's defaults
        pass


def _writer(conn, result, claim, scenario, slots, compression, parent, live=None, state=None):
    """The writer process's loop (state: _watch_parent's, when the caller has set it up).
    Returns its exit status."""
    _keep_heap()
    state = state or _watch_parent(parent)
    tap = None
    if live is not None:
        try:
            from cosim.live.server import LiveTap, quiet_sdk_logs
            quiet_sdk_logs("rifi run --live")
            tap = LiveTap(live)
        except Exception as e:  # noqa: BLE001 - foxglove-sdk missing or broken: exit 2
            result.send(("live", None, f"{type(e).__name__}: {e}"))
            return 1
    from cosim.log.mcap import McapLogger
    logger = None
    last_t, points = None, 0
    try:
        logger = McapLogger(claim.target, scenario, slots, compression=compression,
                            stream=claim.stream, tap=tap)
        if tap is not None and not _listen(tap, result):
            return 1                        # the simulator drops the .partial
        while True:
            try:
                if state["gone"] and not conn.poll(0):     # what the simulator sent is read
                    raise _ParentGone
                state["waiting"] = True
                try:
                    msg = conn.recv()
                finally:
                    state["waiting"] = False
            except (EOFError, OSError, _ParentGone):
                _lost(logger, scenario, last_t, points)
                claim.commit()
                return 0
            kind = msg[0]
            if kind == "steps":
                rows = np.frombuffer(msg[2]).reshape(len(msg[1]), -1)
                for t_ns, row in zip(msg[1], rows):
                    logger.step(t_ns, row)
                last_t = msg[1][-1]
                points += len(msg[1])
                if tap is not None:          # served as it comes, not 100 steps later
                    logger.flush()
            elif kind == "metadata":
                logger.metadata(msg[1], msg[2])
            elif kind == "attach":
                logger.attach(msg[1], msg[2], msg[3])
            elif kind == "event":
                logger.event(msg[1], msg[2], level=msg[3], name=msg[4])
            elif kind == "finish":
                logger.finish()
                claim.commit()
                result.send((logger.n_messages, None, None, _cpu_seconds()))
                return 0
    except Exception as e:  # noqa: BLE001 - reported to the simulator, the .partial kept
        code = getattr(e, "errno", None)
        if code in (errno.ENOSPC, errno.EDQUOT):
            text = f"the disk is full: cannot write {claim.partial} ({e.strerror})"
        elif isinstance(e, OSError):
            text = f"cannot write {claim.partial}: {e.strerror or e}"
        else:
            text = f"{type(e).__name__}: {e}"
        try:
            result.send((logger.n_messages if logger else 0, text, code))
        except OSError:                     # no simulator to tell: one line, no traceback
            try:
                os.write(2, f"rifi: the log writer: {text}\n".encode())
            except OSError:
                pass
        return 1
    finally:
        if tap is not None:                 # the server ends with the writer
            tap.close()


def _lost(logger, scenario, last_t, points):
    """The simulator died: finish what is there, and say so."""
    from cosim.log.records import RunRecord
    t = (last_t if last_t is not None else int(round(scenario.start_time * 1e9))) / 1e9
    message = f"lost the simulator at t = {t:.6g} s (the simulating process ended " \
              "without finishing the run)"
    logger.event(int(round(t * 1e9)), f"run lost: {message}", level="error")
    logger.metadata("run", RunRecord.of(scenario, "lost", message, t, points).metadata())
    logger.finish()
