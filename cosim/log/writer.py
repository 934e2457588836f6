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
page fault for each page it writes while the writer lives.  What is sent before the zygote
says it has forked the writer is kept, and sent again to a writer forked from here if the
zygote ends without one.  The writer's side is cosim/log/writer_process.py.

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
import os
import signal
import sys
import time
from multiprocessing.connection import Connection

import numpy as np

from cosim.log.writer_process import run_writer

__all__ = ["ProcessLogger"]

BATCH = 100   # steps a message; as McapLogger.BATCH, so both write the same chunks


class ProcessLogger:
    """An McapLogger in a forked writer process; see the module docstring."""

    commits = True      # the writer renames the finished file into place (Claim.commit)

    def __init__(self, claim, scenario, slots, n_slots, compression="lz4", live=None):
        self._start = (claim, scenario, slots, compression, live)
        self._request = self._pid = None
        # what was sent to a zygote's writer before the zygote answered: sent again to a
        # writer forked from here if the zygote ends without forking one (nothing is lost)
        self._replay = None
        if not self._ask_zygote():
            self._fork_here()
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

    def _ask_zygote(self):
        """A writer from the zygote (cosim/log/zygote.py): False when there is none."""
        from cosim.log import zygote
        zyg = zygote.get()
        if zyg is None:
            return False
        claim, scenario, slots, compression, live = self._start
        r, w, rr, rw = _pipes()
        try:
            self._request = zyg.fork([r, rw, claim.fd])
        except OSError:                     # the zygote has gone: fork it from here
            os.close(w)
            os.close(rr)
            return False
        finally:                            # the zygote's (or nobody's) ends
            os.close(r)
            os.close(rw)
        self._conn = Connection(w, readable=False)
        self._result = Connection(rr, writable=False)
        self._replay = []
        # the writer's first message: what it writes (it shares no memory with this process);
        # the live options without their callback, which is the simulator's
        job = ("job", os.path.abspath(claim.target), scenario, slots, compression,
               None if live is None else dataclasses.replace(live, on_listen=None))
        try:
            self._conn.send(job)
            gone = False
        except OSError:                     # no reader: the zygote has gone
            gone = True
        # a live run waits for the writer's first word anyway: its pid first
        if (gone or live is not None) and not self._confirmed(wait=True):
            self._fork_here()
        return True

    def _fork_here(self):
        """The writer forked from this process (no zygote, or it ended without forking one):
        what the zygote's writer should have had is sent again."""
        claim, scenario, slots, compression, live = self._start
        if self._request is not None:
            self._conn.close()
            self._result.close()
        r, w, rr, rw = _pipes()
        self._request = None
        self._pid = _fork_writer(r, w, rr, rw, claim, scenario, slots, compression, live)
        self._conn = Connection(w, readable=False)
        self._result = Connection(rr, writable=False)
        replay, self._replay = self._replay or [], None
        for msg in replay:
            self._conn.send(msg)

    def _confirmed(self, wait=False):
        """Whether the zygote has forked this run's writer (wait: until it says); once it
        has, nothing more is kept for a replay.  False also when it ended without one."""
        if self._request is None:
            return True
        ok = self._request.pid is not None if wait else self._request.answered()
        if ok:
            self._replay = None
        return ok

    def _send(self, msg):
        if self.error is not None:          # the writer has stopped: every later call says why
            raise self._failure()
        try:
            self._conn.send(msg)
        except OSError as e:                # the writer has ended (a full disk): its report first
            if self._replay is not None and not self._confirmed(wait=True):
                self._replay.append(msg)      # the zygote ended without forking the writer
                self._fork_here()
                return
            self._read_report(f"the log writer process ended early ({e.strerror or e})")
            raise self._failure() from None
        if self._replay is not None:
            self._replay.append(msg)
            self._confirmed()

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
            if not self._confirmed(wait=True):  # the zygote ended without forking the writer
                self._fork_here()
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


def _pipes():
    """(r, w, rr, rw): the data pipe (widened) and the result pipe."""
    r, w = os.pipe()
    rr, rw = os.pipe()
    _widen(w)
    return r, w, rr, rw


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
            code = run_writer(Connection(r), Connection(rw), claim, scenario, slots,
                              compression, parent, live)
        except BaseException:  # noqa: BLE001 - never back into the parent's code
            pass
        finally:
            os._exit(code)
    os.close(r)
    os.close(rw)
    return pid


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
        select.select([fd], [], [], timeout)     # readable once it has ended (PEP 475 retries)
    finally:
        os.close(fd)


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
