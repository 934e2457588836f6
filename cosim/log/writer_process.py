"""The writer process's side of the MCAP log in a writer process (cosim/log/writer.py is the
simulator's side, :class:`cosim.log.writer.ProcessLogger`, and says how the two talk): the
writer's loop (:func:`run_writer`), forked by the zygote (:func:`writer_main`, from
cosim/log/zygote_main.py) or by the simulator; how it watches for the simulator's death, and
how it finishes the log of a simulator that died."""

from __future__ import annotations

import errno
import os
from multiprocessing.connection import Connection

import numpy as np

from cosim.signals import ParentGone, watch_parent

__all__ = ["run_writer", "writer_main"]


def writer_main(r, rw, claim_fd, parent):
    """A writer forked by the zygote (cosim/log/zygote.py), on the descriptors the simulator
    passed: its job is the pipe's first message.  Its parent is the zygote, which ends only
    after the simulator has.  Returns its exit status."""
    from cosim.output import Claim
    state = watch_parent(parent)
    conn, result = Connection(r), Connection(rw)
    try:
        job = _recv(conn, state)
    except (EOFError, OSError, ParentGone):     # the simulator died before it said what
        return 1
    _, target, scenario, slots, compression, live = job
    return run_writer(conn, result, Claim(target, claim_fd), scenario, slots, compression,
                      parent, live, state)


def _cpu_seconds():
    """This process's CPU time (user + system), counted from its fork."""
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _recv(conn, state):
    """The simulator's next message (state: watch_parent's); ParentGone once it has died and
    everything it sent is read."""
    if state["gone"] and not conn.poll(0):
        raise ParentGone
    state["waiting"] = True
    try:
        return conn.recv()
    finally:
        state["waiting"] = False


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


def run_writer(conn, result, claim, scenario, slots, compression, parent, live=None,
               state=None):
    """The writer process's loop (state: watch_parent's, when the caller has set it up).
    Returns its exit status."""
    _keep_heap()
    state = state or watch_parent(parent)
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
                msg = _recv(conn, state)
            except (EOFError, OSError, ParentGone):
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
