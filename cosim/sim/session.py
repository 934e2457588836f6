"""FMU instances made, set up and initialised for a master's scenario (a session), the values
propagated in initialization mode, and their release; rifi's own engine (the libcosim one:
cosim.sim.libcosim)."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from cosim.errors import FMUError
from cosim.sim.loop import run_loop
from cosim.sim.records import parameter_error
from cosim.sim.slave import Slave, make_callbacks

__all__ = ["Session", "open_session", "start_vector", "close_all"]



def _init_slaves(master, slaves, logs, callbacks, stop_flag=()):
    """Instantiate, set start values, enter initialisation mode (every FMU)."""
    sc = master.scenario
    for name, inst in sc.instances.items():
        if stop_flag:
            raise KeyboardInterrupt
        logs.setdefault(name, [])
        s = Slave(inst, callbacks, logs[name])
        slaves[name] = s
        s.instantiate()
        # fixed and tunable parameters and input start values before initialisation
        s.set_values(list(inst.parameters.items()) + list(inst.inputs.items()))
        s.call("fmi2SetupExperiment", 0, ctypes.c_double(0.0), ctypes.c_double(sc.start_time),
               1, ctypes.c_double(sc.stop_time))
        s.call("fmi2EnterInitializationMode")


def _exit_init(master, slaves, V):
    """Propagate every connection once in initialisation mode, in feedthrough order, then exit.

    Each FMU then starts from the connected values at t_0, not from start values: an FMU
    that latches its inputs at initialisation (CommsDelay pre-fills its delay line with u)
    holds the peers' real initial data, as in any engine that propagates initial values
    (OSP libcosim does).  A controller's tau is evaluated here from its inputs at t_0; the
    first communication point sets the same inputs again (same values, same sample).
    """
    for kind, b, src in master.compile(slaves, V, "feedthrough", master.init_calls):
        if kind == "set":
            b.view[:] = V[src]
            if not b.direct:
                V[b.idx] = b.view
        st = b.fn(b.slave.c, b.vrs, b.n, b.buf)
        if st > 1:
            b.slave.check(b.fname + " (initialization mode)", st)
        if kind == "get" and not b.direct:
            V[b.idx] = b.view
    for s in slaves.values():
        s.call("fmi2ExitInitializationMode")
        s.initialized = True


@dataclass
class Session:
    """FMU instances made, set up and initialised for a master's scenario: V (every value
    the master reads or sets) and the compiled step; see :func:`open_session`."""
    master: object         # the cosim.sim.master.Master whose scenario this is
    slaves: dict
    V: np.ndarray
    steps: list
    logs: dict
    callbacks: object

    def close(self):
        return close_all(self.slaves)

    def loop(self, master, H, watch, k0=0, keep_states=False):
        """The stepping loop of ``master``'s scenario (this session's, or a branch's variant of
        it: same schedule, other events) over the points k0 .. N (cosim/sim/loop.py)."""
        return run_loop(master, self, H, watch, k0, keep_states=keep_states)


def open_session(master, stop_flag=()):
    """Instantiate, set up and initialise every FMU of master's scenario.  Raises
    FMUParameterError (a bad input naming file and key) when an FMU refuses its values,
    KeyboardInterrupt when a stop signal came meanwhile; frees what it made either way.
    """
    logs, slaves = {}, {}
    callbacks, _keep = make_callbacks(logs)
    try:
        _init_slaves(master, slaves, logs, callbacks, stop_flag)
        V = start_vector(master)
        _exit_init(master, slaves, V)
        if stop_flag:
            raise KeyboardInterrupt
    except FMUError as e:
        close_all(slaves)
        raise parameter_error(master.scenario, e) from None
    except BaseException:
        close_all(slaves)
        raise
    return Session(master, slaves, V, master.compile(slaves, V), logs, callbacks)


def start_vector(master):
    """V at start: scenario start values (else the FMUs' start) of every slot."""
    sc = master.scenario
    V = np.zeros(master.n_slots)
    for (iname, n), s in master.slot.items():
        inst = sc.instances[iname]
        var = inst.model.vars[n]
        v = inst.inputs.get(n, inst.parameters.get(n, var.start))
        if var.type == "Boolean":
            V[s] = 1.0 if v in (True, "true", 1, "1") else 0.0
            continue
        try:
            V[s] = float(v) if v is not None else 0.0
        except (TypeError, ValueError):
            V[s] = 0.0
    return V


def close_all(slaves):
    errors = []
    for s in slaves.values():
        errors += s.close()
    slaves.clear()
    return errors
