"""The MCAP log in a writer process: encoding and writing leave the stepping loop.

:class:`ProcessLogger` has the interface of :class:`cosim.log.mcap.McapLogger` (metadata,
attach, step, flush, event, finish, n_messages).  The simulating process keeps only the
values: each step's V is copied into a batch, and a full batch (100 steps) goes down a pipe
as raw float64 bytes.  A process forked before the FMUs start builds the real McapLogger on
the run's claimed ``.partial`` (cosim/sim/output.py), encodes and writes; so the file is the one
McapLogger writes in process, message for message.

The writer also finishes the file when the simulator dies: on end-of-file of the pipe with
no ``finish`` (the parent was killed, even by SIGKILL) it writes the steps it has, an event
and a ``run`` record with status ``lost`` ("lost the simulator at t = ..."), the summary,
and renames the file into place.  It ignores SIGINT, SIGTERM and SIGHUP: those are for the
simulator, which ends the run and then tells the writer to finish.

os.fork, not multiprocessing: it starts in ~1 ms with the modules already imported, and it
works inside daemonic processes (a Dask worker, a multiprocessing pool), where
multiprocessing refuses to start children.  The child never returns into the parent's code:
it leaves by os._exit, so no atexit handler of the parent (FMUs, temporary folders) runs
in it.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from multiprocessing.connection import Connection

import numpy as np

__all__ = ["ProcessLogger"]

BATCH = 100   # steps a message; as McapLogger.BATCH, so both write the same chunks


class ProcessLogger:
    """An McapLogger in a forked writer process; see the module docstring."""

    commits = True      # the writer renames the finished file into place (Claim.commit)

    def __init__(self, claim, scenario, slots, n_slots, compression="lz4"):
        r, w = os.pipe()
        rr, rw = os.pipe()
        _widen(w)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:                                    # the writer
            os.close(w)
            os.close(rr)
            code = _writer(Connection(r), Connection(rw), claim, scenario, slots, compression)
            os._exit(code)
        os.close(r)
        os.close(rw)
        self.pid = pid
        self._conn = Connection(w, readable=False)
        self._result = Connection(rr, writable=False)
        self._rows = np.empty((BATCH, n_slots))
        self._times = []
        self.n_messages = 0
        self.error = None
        self._finished = False

    def _send(self, msg):
        self._conn.send(msg)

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
        if n + 1 == BATCH:
            self.flush()

    def flush(self):
        if self._times:
            n = len(self._times)
            self._send(("steps", self._times, self._rows[:n].tobytes()))
            self._times = []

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
            self.n_messages, self.error = self._result.recv()
        except (EOFError, OSError) as e:
            self.error = f"the log writer process ended early: {e}"
        finally:
            self._conn.close()
            self._result.close()
            os.waitpid(self.pid, 0)
        if self.error:
            raise OSError(self.error)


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


def _writer(conn, result, claim, scenario, slots, compression):
    """The writer process's loop.  Returns its exit status."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    from cosim.log.mcap import McapLogger
    logger = None
    last_t, points = None, 0
    try:
        logger = McapLogger(claim.target, scenario, slots, compression=compression,
                            stream=claim.stream)
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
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
            elif kind == "metadata":
                logger.metadata(msg[1], msg[2])
            elif kind == "attach":
                logger.attach(msg[1], msg[2], msg[3])
            elif kind == "event":
                logger.event(msg[1], msg[2], level=msg[3], name=msg[4])
            elif kind == "finish":
                logger.finish()
                claim.commit()
                result.send((logger.n_messages, None))
                return 0
    except Exception as e:  # noqa: BLE001 - reported to the simulator, the .partial kept
        try:
            result.send((logger.n_messages if logger else 0,
                         f"{type(e).__name__}: {e}"))
        except OSError:
            traceback.print_exc()
        return 1


def _lost(logger, scenario, last_t, points):
    """The simulator died: finish what is there, and say so."""
    from cosim.log.records import RunRecord
    t = (last_t if last_t is not None else int(round(scenario.start_time * 1e9))) / 1e9
    message = f"lost the simulator at t = {t:.6g} s (the simulating process ended " \
              "without finishing the run)"
    logger.event(int(round(t * 1e9)), f"run lost: {message}", level="error")
    logger.metadata("run", RunRecord.of(scenario, "lost", message, t, points).metadata())
    logger.finish()
