"""The log writers' zygote: a small, fresh process that forks each run's writer process.

Why not fork the writer from the simulator (cosim/log/writer.py's other way): a forked child
shares every page of the simulator's memory copy-on-write, and every page the simulator then
writes (Python writes a page whenever it touches an object's reference count, or allocates
into a pool) costs it a page fault and a copy while the writer lives.  On the benchmark's
host that was ~900 faults and ~9 ms of the simulating process's CPU in a 501-point loop of
dual_arm_motion (measured: a child forked at k = 0 that only sleeps costs the loop the same).
A writer forked from this zygote shares nothing with the simulator.

The zygote is started once per simulating process (:func:`start`; `rifi run` starts it
before it loads the scenario, so that its imports run beside the simulator's on the other
core), as ``main(FD, PARENT)`` of cosim/log/zygote_main.py (the zygote's side; this module is
the simulator's): FD one end of a Unix socket pair, PARENT the simulator's pid.  It imports
what a writer needs, then for each request (one byte and three descriptors: the data pipe's
read end, the result pipe's write end, the claimed ``.partial``) it forks a writer
(:func:`cosim.log.writer_process.writer_main`) and answers its pid.  SIGINT, SIGTERM and
SIGHUP from anyone but the kernel are ignored (a Ctrl-C to the process group is the
simulator's: it ends the run, then tells its writer to finish).  When the simulator dies (the
kernel's parent-death signal; elsewhere a watchdog) or closes the socket, the zygote forks a
writer for every request already sent, then ends; its writers see their parent die after it
and finish the log as ``lost``, as when the simulator itself was their parent.  A zygote that
ends without answering (it could not start) costs nothing: the simulator forks the writer
itself and sends it again what it had sent (cosim/log/writer.py).
"""

from __future__ import annotations

import os
import select
import socket
import struct
import subprocess
import sys
from pathlib import Path

__all__ = ["Zygote", "start", "get"]

#: how the zygote answers a request: the writer's pid
PID = struct.Struct("<i")
_ZYGOTE = None          # this process's zygote (Zygote), or None
_BROKEN = []            # why a zygote of this process ended without answering (then: fork)

#: the zygote's command: ``-c`` with the folder holding this cosim/ first on sys.path, in the
#: place of the working directory (whose own cosim/, if any, must not be imported instead)
_CODE = ("import sys; sys.path[0] = {root!r}; from cosim.log.zygote_main import main; "
         "sys.exit(main(sys.argv[1:]))")


class Zygote:
    """The simulator's end: ask for a writer (:meth:`fork`), read its pid when needed."""

    def __init__(self):
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        root = str(Path(__file__).resolve().parents[2])       # the folder holding cosim/
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _CODE.format(root=root), str(theirs.fileno()),
                 str(os.getpid())], pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, close_fds=True)
        finally:
            theirs.close()
        self.owner = os.getpid()
        self.sock = mine
        self._waiting = []              # requests whose pid is not read yet, oldest first

    def alive(self):
        return self.owner == os.getpid() and self.proc.poll() is None

    def fork(self, fds):
        """A writer for these three descriptors: a :class:`Request` (its ``pid`` read on
        demand, so that the simulator never waits for the zygote's imports).  Raises OSError
        when the zygote has gone."""
        socket.send_fds(self.sock, [b"w"], list(fds))
        req = Request(self)
        self._waiting.append(req)
        return req

    def _read_pid(self, block=True):
        """Read the next answer into the oldest request waiting (False: none yet, without
        block).  Raises OSError when the zygote has ended."""
        if not block and not select.select([self.sock], [], [], 0)[0]:
            return False
        data = b""
        while len(data) < PID.size:
            try:
                more = self.sock.recv(PID.size - len(data))
            except OSError:                 # ECONNRESET: it ended with a request unread
                more = b""
            if not more:
                for req in self._waiting:
                    req.failed = True
                _BROKEN.append("the log writers' zygote ended without answering")
                raise OSError(_BROKEN[-1])
            data += more
        self._waiting.pop(0).answer = PID.unpack(data)[0]
        return True


class Request:
    """One writer asked of the zygote: ``answer`` its pid once read, ``failed`` when the
    zygote ended without forking it."""

    def __init__(self, zygote):
        self._zygote = zygote
        self.answer = None
        self.failed = False

    @property
    def pid(self):
        """The writer's pid, waiting for the zygote's answer (None: it ended without one)."""
        try:
            while self.answer is None and not self.failed:
                self._zygote._read_pid()
        except OSError:
            pass
        return self.answer

    def answered(self):
        """Whether the zygote has answered (never waits)."""
        try:
            while self.answer is None and not self.failed and self._zygote._read_pid(False):
                pass
        except OSError:
            pass
        return self.answer is not None


def start():
    """This process's zygote, started now if it is not running; None when it cannot start
    or one has failed here before (the writer is then forked from the simulator)."""
    global _ZYGOTE
    if _ZYGOTE is not None and _ZYGOTE.alive():
        return _ZYGOTE
    if _BROKEN:
        return None
    try:
        _ZYGOTE = Zygote()
    except OSError as e:
        _BROKEN.append(f"the log writers' zygote cannot start: {e}")
        _ZYGOTE = None
    return _ZYGOTE


def get():
    """The zygote to fork this run's writer from, or None: RIFI_WRITER=fork asks for the
    writer forked from the simulator (the benchmark times both)."""
    if os.environ.get("RIFI_WRITER") == "fork":
        return None
    return start()
