"""Fixed-step co-simulation master on fmpy's FMU2Slave.

One macro step at communication point t_k = t0 + k h (from the step count, never t += h):

1. timed events due at k set inputs or tunable parameters;
2. values propagate along the connections in the order of direct feedthrough read from each
   modelDescription.xml (ModelStructure/Outputs dependencies), at variable level: a graph of
   (instance, output) and (instance, input) nodes, sorted in layers; per layer one
   fmi2GetReal per FMU for its outputs, then one fmi2SetReal per FMU for its inputs.
   A cycle is an algebraic loop: refused with AlgebraicLoopError naming it.
   With algorithm = "jacobi" each FMU sees the others' outputs as they stood at the start
   of the step: outputs without direct feedthrough are read (y(t_k)), every input is set
   from them and from the feedthrough outputs read at t_k-1, then the feedthrough outputs
   are read with the new inputs (used at t_k+1).  Each connection is one step old, and a
   sampled controller's tau_k-1 (what it committed) reaches the plant at t_k: one extra
   sample in every loop, as the theory assumes for Jacobi masters (t_0 itself is
   propagated in feedthrough order, so that the first one-step-old values are consistent);
3. the point is logged and checked against the stop conditions;
4. fmi2DoStep(t_k, h) on every FMU.

So a controller samples y(t_k) and the plant holds its tau_k over [t_k, t_k+1): the one-sample
delay of eqs. (27) and (31).  Any further delay is an explicit CommsDelay instance.

The run logs n_steps + 1 points t_0 .. t_N (the last one propagated but not stepped).
"""

from __future__ import annotations

import atexit
import ctypes
import math
import os
import platform
import shutil
import signal
import sys
import threading
import time as _time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from .errors import AlgebraicLoopError, FMUError, FMUParameterError, ScenarioError
from .output import Claim
from .output import claim as claim_output
from .scenario import Scenario, file_key

__all__ = ["Master", "RunResult", "run", "schedule", "call_order"]

_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
_GET = {"Real": "fmi2GetReal", "Integer": "fmi2GetInteger", "Boolean": "fmi2GetBoolean"}
_SET = {"Real": "fmi2SetReal", "Integer": "fmi2SetInteger", "Boolean": "fmi2SetBoolean"}

# -- FMU files are extracted once per process ---------------------------------------------
_EXTRACTED = {}
_LOADED = []          # every FMU2Slave made: their libraries stay loaded (see _Slave.close)
_FREE = defaultdict(list)   # (unzip dir, model identifier, guid, instance) -> idle FMU2Slave
_CALLBACKS = []       # fmi2CallbackFunctions kept alive (see _make_callbacks)


def _unzip(path):
    key = file_key(path)
    d = _EXTRACTED.get(key)
    if d is None:
        d = _EXTRACTED[key] = extract(key[0])
    return d


@atexit.register
def _cleanup_extracted():
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)
    _EXTRACTED.clear()


# -- the dependency graph -----------------------------------------------------------------
def _needed_outputs(scenario, extra):
    """Outputs the master must read: connection sources plus extra (logged, stop) signals."""
    need = {(si, sv) for si, sv, _, _ in scenario.connections}
    for iname, ref in extra:
        model = scenario.instances[iname].model
        for n in model.expand(ref):
            if model.vars[n].causality == "output":
                need.add((iname, n))
    return need


def _graph(scenario, extra):
    """Variable nodes ('o'|'i', instance, name) and direct-feedthrough edges."""
    outs = _needed_outputs(scenario, extra)
    ins = {(di, dv) for _, _, di, dv in scenario.connections}
    nodes = [("o",) + o for o in sorted(outs)] + [("i",) + i for i in sorted(ins)]
    succ = defaultdict(list)
    indeg = {n: 0 for n in nodes}

    def edge(a, b):
        succ[a].append(b)
        indeg[b] += 1

    for si, sv, di, dv in scenario.connections:
        edge(("o", si, sv), ("i", di, dv))
    for iname, y in outs:
        inst = scenario.instances[iname]
        if not inst.model.has_feedthrough(inst.parameters):
            continue                          # e.g. CommsDelay with delay_samples >= 1
        ft = inst.model.feedthrough.get(y, [])
        for u in ft:
            if (iname, u) in ins:            # an unconnected input is a constant here
                edge(("i", iname, u), ("o", iname, y))
    return nodes, succ, indeg


def schedule(scenario, extra=()):
    """Layers of variable nodes in direct-feedthrough order.

    Returns a list of layers; a layer is (gets, sets) with gets: list of (instance, output)
    and sets: list of (instance, input).  Raises AlgebraicLoopError on a cycle.
    """
    nodes, succ, indeg = _graph(scenario, extra)
    indeg = dict(indeg)
    layers = []
    ready = [n for n in nodes if indeg[n] == 0]
    done = 0
    while ready:
        layers.append(([(n[1], n[2]) for n in ready if n[0] == "o"],
                       [(n[1], n[2]) for n in ready if n[0] == "i"]))
        done += len(ready)
        nxt = []
        for n in ready:
            for m in succ[n]:
                indeg[m] -= 1
                if indeg[m] == 0:
                    nxt.append(m)
        ready = nxt
    if done < len(nodes):
        left = {n for n in nodes if indeg[n] > 0}
        raise AlgebraicLoopError(scenario.path, _find_cycle(left, succ))
    return layers


def call_order(scenario, extra=(), max_states=20000):
    """The feedthrough schedule as the fewest fmi2Get/fmi2Set calls: a list of
    ('get'|'set', instance, FMI type, [names]) in an order that respects every
    direct-feedthrough dependency.

    A call takes every ready variable of one (instance, direction, type); which one to
    issue next is chosen by an A* search over the set of variables done (cost: one per
    call; bound: the number of (instance, direction, type) still to serve), so that, e.g.,
    a controller whose peer input comes from the other arm gets all its inputs in one
    fmi2SetReal and all its outputs in one fmi2GetReal when an order allows it.  The order
    changes no value: every input is still set from its source after the source's own
    inputs.  Beyond ``max_states`` explored, the layer order of :func:`schedule` is used.
    Raises AlgebraicLoopError on a cycle.
    """
    import heapq
    layers = schedule(scenario, extra)          # refuses algebraic loops
    nodes, succ, _ = _graph(scenario, extra)
    index = {n: i for i, n in enumerate(nodes)}
    preds = [0] * len(nodes)                    # bit masks of predecessors
    for a, bs in succ.items():
        for b in bs:
            preds[index[b]] |= 1 << index[a]
    kinds = {}
    for i, n in enumerate(nodes):
        t = scenario.instances[n[1]].model.vars[n[2]].type
        kinds.setdefault((n[0], n[1], t), []).append(i)
    groups = list(kinds.items())
    full = (1 << len(nodes)) - 1

    def bound(done):
        return sum(1 for _, idx in groups if any(not (done >> i) & 1 for i in idx))

    def moves(done):
        for g, (key, idx) in enumerate(groups):
            take = 0
            for i in idx:
                if not (done >> i) & 1 and preds[i] & done == preds[i]:
                    take |= 1 << i
            if take:
                yield g, take

    best = None
    heap = [(bound(0), 0, 0, ())]
    seen = {0: 0}
    explored = 0
    while heap and explored < max_states:
        f, cost, done, path = heapq.heappop(heap)
        if done == full:
            best = path
            break
        if seen.get(done, cost) < cost:
            continue
        explored += 1
        for g, take in moves(done):
            nd = done | take
            c = cost + 1
            if c < seen.get(nd, 1 << 30):
                seen[nd] = c
                heapq.heappush(heap, (c + bound(nd), c, nd, path + ((g, take),)))
    calls = []
    if best is None:                            # too large to search: layer by layer
        for gets, sets in layers:
            for kind, items in (("get", gets), ("set", sets)):
                by = {}
                for iname, n in items:
                    t = scenario.instances[iname].model.vars[n].type
                    by.setdefault((iname, t), []).append(n)
                calls += [(kind, i, t, ns) for (i, t), ns in by.items()]
    else:
        for g, take in best:
            (d, iname, t), idx = groups[g]
            calls.append(("get" if d == "o" else "set", iname, t,
                          [nodes[i][2] for i in idx if (take >> i) & 1]))
    # value-reference order inside a call: contiguous references are one slice in the FMU
    for _k, iname, _t, ns in calls:
        v = scenario.instances[iname].model.vars
        ns.sort(key=lambda n: v[n].vr)
    return calls


def _find_cycle(left, succ):
    """One cycle among the nodes Kahn's algorithm could not order, as 'inst.var' names.

    Every node left has a predecessor that is left too (else its in-degree would have
    reached zero), so walking predecessors from any of them must close a cycle; walking
    successors need not (a node downstream of a loop may lead nowhere).
    """
    preds = defaultdict(list)
    for a, bs in succ.items():
        for b in bs:
            if a in left and b in left:
                preds[b].append(a)
    n = min(left)
    path, seen = [n], {n: 0}
    while True:
        n = min(preds[n])
        if n in seen:
            cyc = path[seen[n]:][::-1]          # walked backwards: reverse into flow order
            i = cyc.index(min(cyc))             # start at the smallest node: a stable name
            cyc = cyc[i:] + cyc[:i] + [cyc[i]]
            return [f"{c[1]}.{c[2]}" for c in cyc]
        seen[n] = len(path)
        path.append(n)


# -- results ------------------------------------------------------------------------------
@dataclass
class RunResult:
    """The outcome of one run.

    status: 'completed' | 'diverged' | 'failed' | 'interrupted'; message says why (with t).
    time: (n,) communication points logged; signals: 'instance.variable' -> (n,) or (n, m)
    arrays of every value the master read or set (vectors by base name, FMI order); both
    empty for a run without history (the MCAP file is then the record).  t_end: the time
    at which the run ended (the failing point for a failure).
    """
    status: str
    message: str
    t_end: float
    time: np.ndarray
    signals: dict
    scenario: Scenario
    out: Path | None = None
    wall_time: float = 0.0
    loop_time: float = 0.0
    guids: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    n_messages: int = 0
    points: int = 0            # communication points done (also without a history)
    signal: int | None = None  # the signal that interrupted the run (SIGINT, SIGTERM, SIGHUP)
    partial: Path | None = None   # the unfinished log left when the file could not be finished

    @property
    def ok(self):
        return self.status == "completed"

    def __getitem__(self, name):
        return self.signals[name]

    def __contains__(self, name):
        return name in self.signals

    @property
    def realtime_factor(self):
        """Simulated time / wall time of the stepping loop (logging included); None before
        the first step."""
        sim = (self.points - 1) * self.scenario.step_size
        return sim / self.loop_time if sim > 0 and self.loop_time > 0 else None


# -- the master ---------------------------------------------------------------------------
class _Slave:
    """One FMU instance: fmpy's FMU2Slave plus raw ctypes entry points with checked status."""

    def __init__(self, inst, callbacks, log):
        m = inst.model
        self.name = inst.name
        self.model = m
        self.log = log
        # an idle FMU2Slave of an earlier run is reused: fmpy binds ~40 entry points with
        # inspect.signature when it builds one (~2.5 ms an FMU, a fifth of a run's set-up)
        self._key = (_unzip(m.path), m.model_identifier, m.guid, inst.name)
        free = _FREE[self._key]
        if free:
            self.fmu = free.pop()
        else:
            self.fmu = FMU2Slave(guid=m.guid, unzipDirectory=self._key[0],
                                 modelIdentifier=m.model_identifier, instanceName=inst.name)
            _LOADED.append(self.fmu)
        self.fn = self.fmu._functions
        self.pythonfmu = hasattr(self.fmu.dll, "finalizePythonInterpreter")   # see _raw
        self.callbacks = callbacks
        self.instantiated = False
        self.initialized = False
        self.broken = False             # after fmi2Error/fmi2Fatal only fmi2FreeInstance

    def check(self, fname, status):
        if status > 1:                      # fmi2Discard, fmi2Error, fmi2Fatal
            self.broken = status >= 3
            raise FMUError(self.name, fname, status, self.log)

    def instantiate(self):
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception:
            raise FMUError(self.name, "fmi2Instantiate", 3, self.log) from None
        self.instantiated = True
        self.c = self.fmu.component

    def call(self, fname, *args):
        self.check(fname, self.fn[fname](self.c, *args))

    def set_values(self, pairs):
        """Typed fmi2Set* of [(scalar name, value), ...] (start values, events)."""
        by_type = defaultdict(list)
        for n, v in pairs:
            var = self.model.vars[n]
            by_type[var.type].append((var.vr, v))
        for t, items in by_type.items():
            vrs = (ctypes.c_uint * len(items))(*[vr for vr, _ in items])
            if t == "Real":
                vals = (ctypes.c_double * len(items))(*[float(v) for _, v in items])
                self.call("fmi2SetReal", vrs, len(items), vals)
            elif t in ("Integer", "Enumeration"):
                vals = (ctypes.c_int * len(items))(*[int(v) for _, v in items])
                self.call("fmi2SetInteger", vrs, len(items), vals)
            elif t == "Boolean":
                vals = (ctypes.c_int * len(items))(*[1 if v else 0 for _, v in items])
                self.call("fmi2SetBoolean", vrs, len(items), vals)
            else:
                vals = (ctypes.c_char_p * len(items))(*[str(v).encode() for _, v in items])
                self.call("fmi2SetString", vrs, len(items), vals)

    def close(self):
        """Terminate (if initialised) and free; never raises, collects what went wrong."""
        errors = []
        if self.instantiated:
            if self.initialized and not self.broken:
                try:
                    st = self.fn["fmi2Terminate"](self.c)
                    if st > 1:
                        errors.append(f"{self.name}: fmi2Terminate returned {st}")
                except Exception as e:  # noqa: BLE001 - cleanup must go on for every FMU
                    errors.append(f"{self.name}: fmi2Terminate: {e}")
            try:
                self.fn["fmi2FreeInstance"](self.c)
            except Exception as e:  # noqa: BLE001
                errors.append(f"{self.name}: fmi2FreeInstance: {e}")
            self.instantiated = False
        _drop_pythonfmu_state(self.fmu)
        # The shared library stays loaded (no freeLibrary): glibc would not unload it anyway
        # (pythonfmu's binary defines STB_GNU_UNIQUE symbols, which make it NODELETE), so its
        # static destructors run at process exit whatever we do; see _drop_pythonfmu_state.
        # A reloaded FMU reuses the handle.
        if self.fmu not in _FREE[self._key]:
            _FREE[self._key].append(self.fmu)
        return errors


def _drop_pythonfmu_state(fmu):
    """Release the global ``pyState`` of a pythonfmu 0.7.0 binary now, while the process runs.

    Each libpythonfmu-export copy (one per FMU) holds a static ``std::shared_ptr<PyState>``
    (made on the first fmi2Instantiate; each instance also holds a copy) and an ELF destructor
    ``onLibraryUnload`` that calls ``finalizePythonInterpreter()``, i.e. ``pyState = nullptr``.
    At process exit the C++ static destructor of that shared_ptr runs first (exit handlers,
    __cxa_atexit): it frees the 128-byte control block + PyState but leaves the pointers in
    place; then _dl_fini runs onLibraryUnload, which decrements the use count at offset 8 of
    the freed block.  That write lands in malloc's free-list links of the chunk (the ``bk``
    pointer when the chunk sits in a small/unsorted bin), and the next free that touches the
    list -- libgfortran's close_units at its own fini -- aborts: "corrupted double-linked
    list" (valgrind: invalid read in finalizePythonInterpreter of a block freed by
    __run_exit_handlers, allocated by pythonfmu::createInstance).  Calling the exported
    ``finalizePythonInterpreter()`` ourselves empties the shared_ptr while it is alive:
    live instances keep their own reference, the next fmi2Instantiate makes a new PyState,
    and at exit both the destructor and onLibraryUnload find it empty.  Idempotent; a no-op
    for libraries that do not export the function (not pythonfmu).
    """
    try:
        fn = fmu.dll.finalizePythonInterpreter
    except AttributeError:
        return
    fn.argtypes = []
    fn.restype = None
    fn()


@atexit.register
def _drop_all_pythonfmu_states():
    # a net for slaves never closed: Python's atexit runs before the C exit handlers
    for fmu in _LOADED:
        _drop_pythonfmu_state(fmu)


class Master:
    """Builds the schedule of a scenario and runs it.  Use :func:`run` for one call."""

    def __init__(self, scenario, signals=()):
        self.scenario = scenario
        from .mcap_log import required_signals
        extra = list(required_signals(scenario))
        for ref in signals:
            iname, var = scenario._split(ref, f"signals: {ref}")
            if scenario.instances[iname].model.expand(var) is None:
                raise ScenarioError(scenario.path, f"signals: {ref}", "a variable of "
                                    f"{scenario.instances[iname].model.model_name}", var)
            extra.append((iname, var))
        extra += list(scenario.log_signals)
        extra += [(s.instance, n) for s in scenario.stops for n in s.names]
        self.extra = extra
        self.layers = schedule(scenario, extra)
        self.calls = call_order(scenario, extra)
        self._build_slots(extra)

    # -- V: every scalar value the master reads or sets, one float64 slot each ----------
    def _build_slots(self, extra):
        sc = self.scenario
        self.slot = {}
        order = []
        # batch order of the feedthrough schedule, so that every batch is a contiguous
        # slice of V (its ctypes buffer is then V's own memory: no copy)
        for _kind, iname, _t, ns in self.calls:
            order += [(iname, n) for n in ns]
        for iname, ref in extra:
            model = sc.instances[iname].model
            for n in model.expand(ref):
                if model.vars[n].type in _CTYPE:
                    order.append((iname, n))
        for key in order:
            if key not in self.slot:
                self.slot[key] = len(self.slot)
        self.n_slots = len(self.slot)
        # groups by base name: 'inst.base' -> slot list in FMI element order
        groups = {}
        for (iname, n), s in self.slot.items():
            model = sc.instances[iname].model
            base = n.split("[")[0] if n not in model.vectors else n
            groups.setdefault(f"{iname}.{base}", []).append((n, s))
        self.groups = {}
        for g, items in groups.items():
            iname, _, base = g.partition(".")
            model = sc.instances[iname].model
            if base in model.vectors:
                order_ = {n: i for i, n in enumerate(model.vectors[base])}
                items.sort(key=lambda it: order_.get(it[0], 0))
                # a group from a partial vector keeps the elements present
            self.groups[g] = [s for _, s in items]
        for key in list(self.groups):
            iname, _, base = key.partition(".")
            model = sc.instances[iname].model
            if base in model.vectors and len(self.groups[key]) != len(model.vectors[base]):
                # partial: name the elements individually instead
                for n in model.vectors[base]:
                    if (iname, n) in self.slot:
                        self.groups[f"{iname}.{n}"] = [self.slot[iname, n]]
                del self.groups[key]
        self.vector_groups = {g for g in self.groups
                              if g.partition(".")[2] in sc.instances[g.partition(".")[0]].model.vectors}

    def _grouped(self, items):
        """[(instance, name), ...] -> [(instance, type, [names])], one per FMU and FMI type."""
        groups = {}
        for iname, n in items:
            t = self.scenario.instances[iname].model.vars[n].type
            groups.setdefault((iname, t), []).append(n)
        return [(i, t, ns) for (i, t), ns in groups.items()]

    def _batch(self, slave, names, t, kind, V):
        """A prebuilt get/set batch of one FMI type: ctypes vr and value arrays.

        A Real batch whose slots are contiguous in V uses V's own memory as its value
        array (direct: fmi2GetReal writes into V, fmi2SetReal reads from it); otherwise a
        separate buffer is copied to / from the slots idx.
        """
        vrs = (ctypes.c_uint * len(names))(*[slave.model.vars[n].vr for n in names])
        idx = np.array([self.slot[slave.name, n] for n in names], dtype=np.intp)
        a = int(idx[0])
        direct = t == "Real" and np.array_equal(idx, np.arange(a, a + len(idx)))
        if direct:
            buf = (ctypes.c_double * len(names)).from_buffer(V, a * 8)
            view = V[a:a + len(names)]
        else:
            buf = (_CTYPE[t] * len(names))()
            view = np.frombuffer(buf, dtype=np.float64 if t == "Real" else np.int32)
        fname = _GET[t] if kind == "get" else _SET[t]
        return (slave, slave.fn[fname], fname, vrs, len(names), buf, view, idx, direct)

    def _compile(self, slaves, V, algorithm=None):
        """The per-step list of operations: ('get'|'set', batch, source slots) in order."""
        sc = self.scenario
        algorithm = algorithm or sc.algorithm
        src_of = {(di, dv): self.slot[si, sv] for si, sv, di, dv in sc.connections}
        steps = []
        layers = self.layers
        if algorithm == "jacobi":
            # outputs that no connected input feeds are current at t_k (layer 0); the
            # others (direct feedthrough) still hold the values read at t_k-1 when the
            # inputs are set, and are read after them: every connection is one step old
            gets0 = list(layers[0][0])
            later = [g for lay in layers[1:] for g in lay[0]]
            sets = [s for lay in layers for s in lay[1]]
            layers = [(gets0, sets), (later, [])]
        if algorithm != "jacobi":
            for kind, iname, t, ns in self.calls:
                if kind == "get":
                    steps.append(("get", self._batch(slaves[iname], ns, t, "get", V), None))
                else:
                    src = np.array([src_of[iname, n] for n in ns], dtype=np.intp)
                    steps.append(("set", self._batch(slaves[iname], ns, t, "set", V), src))
            return steps
        for gets, sets in layers:
            for iname, t, ns in self._grouped(gets):
                steps.append(("get", self._batch(slaves[iname], ns, t, "get", V), None))
            for iname, t, ns in self._grouped(sets):
                src = np.array([src_of[iname, n] for n in ns], dtype=np.intp)
                steps.append(("set", self._batch(slaves[iname], ns, t, "set", V), src))
        return steps

    def run(self, out=None, *, progress=None, theory=None, log=True, callback=None,
            history=True, log_process=False):
        """Run the scenario; see :func:`run`."""
        return _run(self, out, progress=progress, theory=theory, log=log, callback=callback,
                    history=history, log_process=log_process)


def _versions():
    import fmpy
    import mcap
    v = {"python": sys.version.split()[0], "platform": platform.platform(),
         "fmpy": fmpy.__version__, "numpy": np.__version__,
         "mcap": getattr(mcap, "__version__", "?")}
    try:
        from importlib.metadata import version
        v["rifi"] = version("rifi")
        v["mcap"] = version("mcap")
    except Exception:  # noqa: BLE001 - a non-installed tree still runs
        pass
    return v


def _make_callbacks(logs):
    """fmi2CallbackFunctions whose logger keeps each instance's messages (for FMUError)."""
    def logger(env, instance_name, status, category, message):
        name = instance_name.decode(errors="replace") if instance_name else "?"
        text = message.decode(errors="replace") if message else ""
        logs.setdefault(name, []).append(text)
        del logs[name][:-50]

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    # libc's calloc / free themselves, not Python callbacks wrapping them: no interpreter
    # round trip (and no GIL) for each allocation an FMU makes
    cb.allocateMemory = ctypes.cast(calloc, fmi2CallbackAllocateMemoryTYPE)
    cb.freeMemory = ctypes.cast(free, fmi2CallbackFreeMemoryTYPE)
    try:
        from fmpy.logging import addLoggerProxy   # formats the variadic message in C
        addLoggerProxy(ctypes.byref(cb))
    except Exception:  # noqa: BLE001 - without the proxy the raw format string is kept
        pass
    # kept for the life of the process: an FMU may still call its logger after
    # fmi2FreeInstance (a pythonfmu instance can outlive it), and a freed ctypes callback
    # would be a jump into freed memory
    _CALLBACKS.append((cb, logger))
    return cb, logger


#: Signals that end a run at the next step boundary with a finished log (exit 128 + n).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _defer_signals():
    """SIGINT (Ctrl-C), SIGTERM and SIGHUP while FMUs are loaded only record the signal in
    a list (returned), checked by the master between FMU calls: once per communication
    step, and after each instance's set-up.  The run then ends as 'interrupted', its file
    finished.

    None is raised as KeyboardInterrupt in the main thread: it would be raised inside
    whatever Python code runs, most of the time an FMU's model code called through
    pythonfmu's C wrapper.  pythonfmu 0.7.0 turns any Python exception into fmi2Fatal and
    releases the slave's class, instance and log queue one time too many (the adapters
    compensate, fmus/_table.py _KEEPALIVE, but a signal can strike before their try block
    is entered): the heap is then corrupted when the interpreter frees them at exit
    ("corrupted double-linked list", SIGABRT / SIGSEGV).  The third signal restores the
    default actions, so that a fourth ends the process at once (by the signal, no Python
    code runs) if an FMU hangs.
    """
    stop_flag = []
    if threading.current_thread() is not threading.main_thread():
        return stop_flag, None

    def on_signal(signum, frame):
        stop_flag.append(signum)
        if len(stop_flag) >= 3:
            for sig in STOP_SIGNALS:
                signal.signal(sig, signal.SIG_DFL)
    return stop_flag, {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}


def _restore_signals(old_handlers):
    for sig, handler in (old_handlers or {}).items():
        signal.signal(sig, handler)


def _signal_text(stop_flag):
    """'SIGTERM' for the first signal recorded, else 'the user (Ctrl-C)'."""
    if stop_flag and stop_flag[0] != signal.SIGINT:
        return signal.Signals(stop_flag[0]).name
    return "the user (Ctrl-C)"


def _init_slaves(master, slaves, logs, callbacks, stop_flag=()):
    """Instantiate, set start values, enter initialisation mode (every FMU)."""
    sc = master.scenario
    for name, inst in sc.instances.items():
        if stop_flag:
            raise KeyboardInterrupt
        logs.setdefault(name, [])
        s = _Slave(inst, callbacks, logs[name])
        slaves[name] = s
        s.instantiate()
        # fixed and tunable parameters and input start values before initialisation
        s.set_values(list(inst.parameters.items()) + list(inst.inputs.items()))
        s.check("fmi2SetupExperiment", s.fn["fmi2SetupExperiment"](
            s.c, 0, ctypes.c_double(0.0), ctypes.c_double(sc.start_time), 1,
            ctypes.c_double(sc.stop_time)))
        s.call("fmi2EnterInitializationMode")


def _exit_init(master, slaves, V):
    """Propagate the outputs valid in initialisation mode, then exit it.

    Outputs that no connected input feeds (plant states, a CommsDelay with N >= 1) are
    read, and the inputs they feed are set, before fmi2ExitInitializationMode: an FMU that
    latches its inputs at initialisation (CommsDelay pre-fills its buffer with u) then starts
    from the connected values y(t_0), not from start values.  Feedthrough outputs (a
    controller's tau) are not evaluated before the first communication point.
    """
    first = set(master.layers[0][0]) if master.layers else set()
    src_slot = {}
    for si, sv, di, dv in master.scenario.connections:
        if (si, sv) in first:
            src_slot[di, dv] = master.slot[si, sv]
    ops = [("get", master._batch(slaves[iname], ns, t, "get", V), None)
           for iname, t, ns in master._grouped(sorted(first))]
    for iname, t, ns in master._grouped(sorted(src_slot)):
        ops.append(("set", master._batch(slaves[iname], ns, t, "set", V),
                    np.array([src_slot[iname, n] for n in ns], dtype=np.intp)))
    for kind, (slave, fn, fname, vrs, nv, buf, view, idx, direct), src in ops:
        if kind == "set":
            view[:] = V[src]
            if not direct:
                V[idx] = view
        st = fn(slave.c, vrs, nv, buf)
        if st > 1:
            slave.check(fname + " (initialization mode)", st)
        if kind == "get" and not direct:
            V[idx] = view
    for s in slaves.values():
        s.call("fmi2ExitInitializationMode")
        s.initialized = True


def run(scenario, out=None, *, progress=None, theory=None, log=True, callback=None,
        signals=(), history=True, log_process=False):
    """Run a scenario through its FMUs.

    Parameters
    ----------
    scenario : Scenario or path
    out : path of the MCAP file to write (None: no file)
    progress : None, or a tqdm-like factory ``progress(total=n)`` for a progress bar
    theory : dict (or callable scenario -> dict) stored as the MCAP `theory` metadata
    log : False skips the MCAP file even if out is given
    callback : called as callback(k, t) after each logged point (may raise KeyboardInterrupt)
    signals : extra 'INSTANCE.VARIABLE' to record in the RunResult (e.g. 'arm1.H_hat')
    log_process : encode and write the MCAP in a forked writer process (cosim/log_writer.py):
        the loop only copies values, and the file is finished even if this process is killed;
        `rifi run` uses it, pools of runs (which already use every core) do not
    history : keep every point in memory for the RunResult (n_steps x values x 8 bytes,
        refused above MEMORY_BUDGET); False: memory stays flat, the MCAP is the record

    Returns
    -------
    RunResult.  Raises ScenarioError / AlgebraicLoopError before anything is written, and
    FMUError when an FMU fails to instantiate or initialise (bad parameter): then no file is
    written either.  Errors during stepping end the run with status 'failed'.
    """
    if not isinstance(scenario, Scenario):
        scenario = Scenario.load(scenario)
    return Master(scenario, signals=signals).run(out, progress=progress, theory=theory,
                                                 log=log, callback=callback, history=history,
                                                 log_process=log_process)


#: The largest in-memory history a run may keep (bytes; RIFI_MEMORY_BUDGET overrides).  A
#: run with history=False keeps none: `rifi run` does so, the MCAP file is its record.
MEMORY_BUDGET = int(float(os.environ.get("RIFI_MEMORY_BUDGET", 4 * 2 ** 30)))
#: A lower bound of the log's size per value a step (bytes): the JSON number, compressed
#: (measured: 9 with lz4, 5.5 with zstd, 20 without).  A log surely larger than the free
#: disk space is refused before the run starts.
LOG_BYTES_PER_VALUE = 4


def _check_sizes(master, out, history):
    """Refuse, before any FMU starts, a run whose history or log cannot fit."""
    sc = master.scenario
    if history:
        need = (sc.n_steps + 1) * master.n_slots * 8
        if need > MEMORY_BUDGET:
            raise ScenarioError(sc.path, "stop_time", f"a run whose history fits the memory "
                                f"budget of {MEMORY_BUDGET / 2 ** 30:.3g} GiB "
                                f"(RIFI_MEMORY_BUDGET): {sc.n_steps + 1} points x "
                                f"{master.n_slots} values need {need / 2 ** 30:.3g} GiB; "
                                "run it with history=False (as `rifi run` does)",
                                sc.stop_time)
    if out is not None:
        from .output import space_error
        target = out.target if isinstance(out, Claim) else out
        bad = space_error(target, (sc.n_steps + 1) * master.n_slots * LOG_BYTES_PER_VALUE)
        if bad:
            raise ScenarioError(sc.path, "stop_time", bad, sc.stop_time)


def _run(master, out, *, progress, theory, log, callback, history=True, log_process=False):
    sc = master.scenario
    wall0 = _time.perf_counter()
    out = out if (log and out is not None) else None
    _check_sizes(master, out, history)
    slaves, logs = {}, {}
    callbacks, _keep = _make_callbacks(logs)
    logger = None
    status, message, k_last, loop_time, t_end = "failed", "not started", -1, 0.0, sc.start_time
    H = np.full((sc.n_steps + 1, master.n_slots), np.nan) if history else None
    events_done = []
    bar = None
    stop_flag, old_handlers = _defer_signals()
    claim = None
    try:
        # the output is claimed (checked, locked) before any FMU starts: a bad path is a
        # bad input, and a second run on the same file is refused here
        if out is not None:
            claim = out if isinstance(out, Claim) else claim_output(out, protect=[sc.path])
        try:
            _init_slaves(master, slaves, logs, callbacks, stop_flag)
            V = _start_vector(master)
            _exit_init(master, slaves, V)
            if stop_flag:
                raise KeyboardInterrupt
        except FMUError as e:
            raise _parameter_error(sc, e) from None
        steps = master._compile(slaves, V)
        theory_data = theory(sc) if callable(theory) else theory
        segments = None
        if isinstance(theory_data, list):   # cosim.theory.segments: one record per stretch
            segments, theory_data = theory_data, theory_data[0]["prediction"]
        if claim is not None and log_process:
            from .log_writer import ProcessLogger
            logger = ProcessLogger(claim, sc, master.groups, master.n_slots,
                                   compression=sc.log_compression)
        elif claim is not None:
            from .mcap_log import McapLogger
            logger = McapLogger(claim.target, sc, master.groups, compression=sc.log_compression,
                                stream=claim.stream)
        if logger is not None:
            logger.metadata("scenario", {"json": json_dumps(sc.resolved()), "file": str(sc.path)})
            logger.metadata("theory", {"json": json_dumps(theory_data or {"available": False})})
            if segments is not None:
                logger.metadata("theory_segments", {"json": json_dumps(segments)})
            # what ran, at the start: a log cut short by SIGKILL still says it
            logger.metadata("fmus", {n: json_dumps(_fmu_record(i)) for n, i in sc.instances.items()})
            logger.metadata("versions", {"json": json_dumps(_versions())})
            if sc.text:
                logger.attach(sc.path.name, sc.text.encode())
        if progress is not None:
            bar = progress(total=sc.n_steps)
        status, k_last, loop_time, message, t_end = _loop(
            master, sc, slaves, steps, V, H, logger, callback, bar, events_done, stop_flag)
        if logger is not None:     # the steps' messages still batched belong to the loop's time
            t_flush = _time.perf_counter()
            logger.flush()
            loop_time += _time.perf_counter() - t_flush
    except BaseException as e:
        if logger is None:              # nothing written: no FMU ran a step
            _close_all(slaves)
            _restore_signals(old_handlers)
            if claim is not None and claim is not out:
                _drop_claim(claim)
            if isinstance(e, KeyboardInterrupt) or stop_flag:
                raise KeyboardInterrupt(signal.Signals(stop_flag[0]).name if stop_flag
                                        else "") from None
            raise
        if isinstance(e, KeyboardInterrupt):
            status, message = "interrupted", f"interrupted by {_signal_text(stop_flag)}"
        elif isinstance(e, Exception):
            status, message = "failed", f"{type(e).__name__}: {e}"
        else:
            raise
    finally:
        if bar is not None:
            bar.close()
    close_errors = _close_all(slaves)
    _restore_signals(old_handlers)          # no FMU code runs after this point
    if close_errors and status == "completed":
        status, message = "failed", "; ".join(close_errors)
    partial = None
    if logger is not None:
        partial = _finish_log(logger, claim, out, sc, status, message, t_end, k_last,
                              events_done, stop_flag, wall0, loop_time)
    n = k_last + 1
    signals = {}
    time_ = np.empty(0)
    if H is not None:
        time_ = sc.start_time + np.arange(n) * sc.step_size
        for g, slots in master.groups.items():
            a = H[:n, slots]
            signals[g] = a if g in master.vector_groups else a[:, 0]
    if partial is not None and status == "completed":
        status, message = "failed", f"the log could not be finished: {partial[1]}"
    return RunResult(status=status, message=message, t_end=t_end, time=time_, signals=signals,
                     scenario=sc, out=claim.target if claim is not None and claim.committed
                     else None,
                     wall_time=_time.perf_counter() - wall0, loop_time=loop_time,
                     guids={n: i.model.guid for n, i in sc.instances.items()},
                     events=events_done,
                     n_messages=logger.n_messages if logger is not None else 0,
                     points=n, signal=stop_flag[0] if stop_flag else None,
                     partial=partial[0] if partial is not None else None)


def _fmu_record(inst):
    m = inst.model
    return {"model": m.model_name, "fmu": str(inst.fmu), "guid": m.guid,
            "version": m.md.version, "generation_tool": m.generation_tool}


def _finish_log(logger, claim, out, sc, status, message, t_end, k_last, events_done,
                stop_flag, wall0, loop_time):
    """Close the run's log: the end event, the `run` record, the summary, then the rename
    onto the target.  Returns None, or (the .partial left, why) when that failed (a full
    disk): the previous target file is then untouched."""
    try:
        try:
            logger.event(int(round(t_end * 1e9)), f"run {status}: {message}",
                         level="info" if status == "completed" else "error")
            logger.metadata("run", {
                "status": status, "message": message, "t_end": repr(t_end),
                "points": str(k_last + 1), "algorithm": sc.algorithm,
                "step_size": repr(sc.step_size),
                "signal": signal.Signals(stop_flag[0]).name if stop_flag else "",
                "wall_time": repr(round(_time.perf_counter() - wall0, 6)),
                "loop_time": repr(round(loop_time, 6)),
                "versions": json_dumps(_versions()),
                "guids": json_dumps({n: i.model.guid for n, i in sc.instances.items()}),
                "events": json_dumps(events_done)})
        finally:
            logger.finish()
        if getattr(logger, "commits", False):    # the writer process renamed the file
            claim.committed = True
            claim.release()
        elif claim is not out:          # a Claim handed in is committed by its owner
            claim.commit()
        return None
    except OSError as e:
        if claim is not out:
            claim.release()
        return claim.partial, f"{e.strerror or e} ({claim.partial} kept)"


def _drop_claim(claim):
    """Remove an empty .partial of a run that wrote nothing, and unlock it."""
    try:
        claim.partial.unlink()
    except OSError:
        pass
    claim.release()


def _parameter_error(sc, e):
    """An FMUError while starting an instance, as a bad input naming file and key."""
    inst = sc.instances.get(e.instance)
    key = f"instances.{e.instance}.parameters"
    if inst is not None:
        text = " ".join(e.log)
        named = [n for n in list(inst.parameters) + list(inst.inputs)
                 if n.split("[")[0] in text]
        if named:
            n = named[0]
            key = (f"instances.{e.instance}."
                   f"{'inputs' if n in inst.inputs else 'parameters'}.{n.split('[')[0]}")
    ref = sc.overrides.get(key)
    if ref is not None:
        key = f"{key} (override {ref})"
    return FMUParameterError(sc.path, key, e)


def _start_vector(master):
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


def json_dumps(obj):
    import json
    return json.dumps(obj, default=str, allow_nan=True)


def _close_all(slaves):
    errors = []
    for s in slaves.values():
        errors += s.close()
    slaves.clear()
    return errors


def _loop(master, sc, slaves, steps, V, H, logger, callback, bar, events_done, stop_flag):
    """The stepping loop.  Returns (status, last logged k, loop time, message, t_end)."""
    h = sc.step_size
    t0 = sc.start_time
    N = sc.n_steps
    events = defaultdict(list)
    for ev in sc.events:
        events[ev.k].append(ev)
    slot = master.slot
    # stop conditions: a view of V where the slots are contiguous (the usual case), else
    # index arrays; a cheap test first (norms squared, against a threshold a little below
    # limit^2), then the exact one
    stops = []
    for s in sc.stops:
        idx = [slot[s.instance, n] for n in s.names]
        a = idx[0]
        where = slice(a, a + len(idx)) if idx == list(range(a, a + len(idx))) else np.array(idx)
        abs_max = s.kind == "abs_max"
        stops.append((s, where, abs_max, s.limit if abs_max else s.limit ** 2 * (1.0 - 1e-9)))
    one = ctypes.c_int(1)   # noSetFMUStatePriorToCurrentPoint = fmi2True
    do_steps = [(s, _raw(s.fn["fmi2DoStep"], s.pythonfmu), ctypes.c_void_p(s.c))
                for s in slaves.values()]
    # flatten the schedule into closures-free tuples for speed
    def flat(ops):
        # mode 0: direct (V's memory), 1: Real via a buffer, 2: Integer / Boolean
        return [(kind == "get", 0 if direct else 1 if view.dtype == np.float64 else 2, slave,
                 _raw(fn, slave.pythonfmu), fname, ctypes.c_void_p(slave.c), vrs,
                 ctypes.c_size_t(nv), buf, view,
                 idx, src)
                for kind, (slave, fn, fname, vrs, nv, buf, view, idx, direct), src in ops]
    gets_sets = flat(steps)
    # Jacobi: t_0 is propagated in feedthrough order, so that the values a connection
    # carries at t_1 (one step old) are consistent ones, not the outputs' start values
    first = flat(master._compile(slaves, V, "feedthrough")) if sc.algorithm == "jacobi" \
        else gets_sets
    isfinite = np.isfinite
    take = V.take            # the ndarray method: np.take adds a Python-level wrapper
    c_double = ctypes.c_double
    hh = c_double(h)
    loop0 = _time.perf_counter()
    k = 0
    logged = -1
    try:
        for k in range(N + 1):
            if stop_flag:
                raise KeyboardInterrupt
            t = t0 + k * h                       # time from the step count, never t += h
            t_ns = int(round(t * 1e9))
            for ev in events.get(k, ()):
                _apply_event(master, slaves, V, ev)
                events_done.append({"t": t, "message": ev.message})
                if logger is not None:
                    logger.event(t_ns, ev.message)
            for is_get, mode, slave, fn, fname, c, vrs, nv, buf, view, idx, src in (
                    gets_sets if k else first):
                if is_get:
                    st = fn(c, vrs, nv, buf)
                    if st > 1:
                        slave.check(fname, st)
                    if mode:
                        V[idx] = view
                else:
                    if mode == 0:
                        take(src, out=view)   # straight into the FMU's value array
                    else:
                        view[:] = V[src]
                        V[idx] = view
                    st = fn(c, vrs, nv, buf)
                    if st > 1:
                        slave.check(fname, st)
            if H is not None:
                H[k] = V
            logged = k
            # V.V is finite iff every value is (or it overflows: then the exact test decides)
            finite = math.isfinite(V.dot(V)) or bool(isfinite(V).all())
            if logger is not None:
                logger.step(t_ns, V, finite)
            if callback is not None:
                callback(k, t)
            if not finite:
                bad = [f"{i}.{n}" for (i, n), s in slot.items() if not math.isfinite(V[s])]
                return ("diverged", k, _time.perf_counter() - loop0,
                        f"diverged at t = {t:.6g} s: non-finite value in {', '.join(bad[:5])}", t)
            for s, where, abs_max, limit in stops:
                x = V[where]
                if not (max(map(abs, x.tolist())) if abs_max else x.dot(x)) > limit:
                    continue
                val = float(np.abs(x).max()) if abs_max else math.sqrt(x.dot(x))
                if val > s.limit:
                    what = "|x|max" if abs_max else "norm"
                    return ("diverged", k, _time.perf_counter() - loop0,
                            f"diverged at t = {t:.6g} s: {what} of {s.signal} = {val:.6g} "
                            f"> {s.limit:g} ({s.key})", t)
            if k == N:
                break
            tk = c_double(t)
            for slave, fn, c in do_steps:
                st = fn(c, tk, hh, one)
                if st > 1:
                    slave.check("fmi2DoStep", st)
            if bar is not None:
                bar.update(1)
    except FMUError as e:
        t = t0 + k * h
        return ("failed", logged, _time.perf_counter() - loop0, f"failed at t = {t:.6g} s: {e}", t)
    except (ArithmeticError, ValueError, OSError) as e:
        t = t0 + k * h
        return ("failed", logged, _time.perf_counter() - loop0,
                f"failed at t = {t:.6g} s: {type(e).__name__}: {e}", t)
    except KeyboardInterrupt:
        t = t0 + logged * h if logged >= 0 else t0   # the last point logged
        return ("interrupted", logged, _time.perf_counter() - loop0,
                f"interrupted by {_signal_text(stop_flag)} at t = {t:.6g} s", t)
    return ("completed", N, _time.perf_counter() - loop0,
            f"completed at t = {t0 + N * h:.6g} s", t0 + N * h)


def _raw(fn, hold_gil=False):
    """An FMI entry point for the loop, without argtypes (the loop passes ctypes objects, so
    nothing needs converting; ~0.6 us less a call).  hold_gil: call it with the GIL held
    (PYFUNCTYPE; ~0.4 us less a call), for a pythonfmu FMU, which takes the GIL back at
    once.  Other FMUs are called with it released: one that logs from a worker thread
    while its doStep waits would otherwise deadlock."""
    addr = ctypes.cast(fn, ctypes.c_void_p).value
    if hold_gil:
        return ctypes.PYFUNCTYPE(ctypes.c_int)(addr)
    raw = type(fn)(addr)
    raw.restype = ctypes.c_int
    return raw


def _apply_event(master, slaves, V, ev):
    by_inst = defaultdict(list)
    for iname, n, v in ev.sets:
        by_inst[iname].append((n, v))
        s = master.slot.get((iname, n))
        if s is not None:
            V[s] = float(v)
    for iname, pairs in by_inst.items():
        slaves[iname].set_values(pairs)
