"""The log writers' zygote process: :func:`main` ``(FD, PARENT)``, started by cosim/log/zygote.py
(the simulator's side, which says why and how)."""

from __future__ import annotations

import os
import signal
import socket

from cosim.log.zygote import PID
from cosim.signals import ParentGone, watch_parent

#: what a writer imports on its way (McapLogger's layout, schemas and scene; the scenario it
#: unpickles), imported once here so that no writer imports it again: without them a writer
#: forked from here spent ~0.13 s of set-up a run importing (measured, dual_arm_motion)
PRELOAD = ("cosim.log.mcap", "cosim.log.records", "cosim.log.protobuf", "cosim.log.foxglove",
           "cosim.log.writer_process", "cosim.scenario", "cosim.rig", "plant.robot",
           "plant.dual_arm_object", "google.protobuf.descriptor_pb2", "foxglove")


def _preload():
    """Import PRELOAD (what is missing is imported by the writer that needs it) and parse the
    default robot (plant.robot caches it); returns cosim.log.writer_process."""
    import importlib
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - a writer that needs it reports the failure
            pass
    try:
        from cosim.rig import DEFAULT_ROBOT
        from plant.robot import load_robot
        load_robot(DEFAULT_ROBOT)
    except Exception:  # noqa: BLE001 - likewise
        pass
    from cosim.log import writer_process
    return writer_process


def main(argv):
    fd, parent = int(argv[0]), int(argv[1])
    # the zygote does not die at once with the simulator: it first forks a writer for every
    # request already sent (a simulator that died in its first steps, before the zygote had
    # imported what writers need, still gets its log finished as lost), then ends
    state = watch_parent(parent)
    sock = socket.socket(fileno=fd)
    writer_process = _preload()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)          # the writers reap themselves
    me = os.getpid()
    while True:
        try:
            if state["gone"]:                 # only what is already sent, then end
                sock.setblocking(False)
            state["waiting"] = True
            try:
                msg, fds, _, _ = socket.recv_fds(sock, 1, 3)
            finally:
                state["waiting"] = False
        except ParentGone:                  # from now on only what is already sent
            continue
        except OSError:                     # nothing more to read (BlockingIOError)
            return 0
        if not msg:                                       # the simulator closed the socket
            return 0
        if len(fds) != 3:
            for f in fds:
                os.close(f)
            continue
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                sock.close()
                signal.signal(signal.SIGCHLD, signal.SIG_DFL)
                code = writer_process.writer_main(*fds, parent=me)
            except BaseException:  # noqa: BLE001 - never back into the zygote's loop
                pass
            finally:
                os._exit(code)
        for f in fds:
            os.close(f)
        try:
            sock.sendall(PID.pack(pid))
        except OSError:
            pass                              # the simulator has gone: drain, then end
