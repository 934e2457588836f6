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

import ctypes
import signal
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cosim.errors import AlgebraicLoopError, ScenarioError
from cosim.log.records import RunRecord, engine_version, json_dumps, versions
from cosim.scenario import Scenario
from cosim.schedule import call_order, schedule
from cosim.sim.output import Claim
from cosim.sim.output import claim as claim_output
from cosim.sim.records import check_sizes, drop_claim, finish_log, fmu_record
from cosim.sim.loop import LoopEnd, Watch
from cosim.sim.session import open_session
from cosim.sim.slave import defer_signals, restore_signals, signal_text

__all__ = ["Master", "Batch", "RunResult", "run", "schedule", "call_order"]

_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
_GET = {"Real": "fmi2GetReal", "Integer": "fmi2GetInteger", "Boolean": "fmi2GetBoolean"}
_SET = {"Real": "fmi2SetReal", "Integer": "fmi2SetInteger", "Boolean": "fmi2SetBoolean"}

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
    loop_cpu_time: float = 0.0    # this process's CPU time in the loop (a log writer process's is not)
    writer_cpu_time: float | None = None   # the log writer process's CPU time (log_process)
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
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(_missing_signal(name, self)) from None

    def __contains__(self, name):
        return name in self.signals

    @property
    def names(self) -> list:
        """The recorded signals' names ('instance.variable'), sorted."""
        return sorted(self.signals)

    def __repr__(self):
        shown = ", ".join(self.names[:6]) + (", ..." if len(self.signals) > 6 else "")
        return (f"RunResult({self.scenario.path.name!r}, status={self.status!r}, "
                f"{self.points} points, signals=[{shown}])")

    @property
    def realtime_factor(self):
        """Simulated time / wall time of the stepping loop (logging included); None before
        the first step."""
        sim = (self.points - 1) * self.scenario.step_size
        return sim / self.loop_time if sim > 0 and self.loop_time > 0 else None


@dataclass(frozen=True)
class Batch:
    """One get or set of a step: the FMU (cosim.sim.slave.Slave), its FMI function and name, the
    value references and their count, the ctypes value array and a numpy view of it, the
    slots of V the values belong to, and whether the array is V's own memory (direct)."""
    slave: object
    fn: object
    fname: str
    vrs: object
    n: int
    buf: object
    view: np.ndarray
    idx: np.ndarray
    direct: bool


def _missing_signal(name, res) -> str:
    """The KeyError text of a signal the run did not record: why, and the nearest names."""
    import difflib
    if not res.signals:
        return (f"{name!r}: this run kept no history (history=False): read its MCAP "
                "with cosim.review.load.load")
    inst, _, var = name.partition(".")
    sc = res.scenario
    if inst in sc.instances and sc.instances[inst].model.expand(var) is not None:
        return (f"{name!r} is a variable of {sc.instances[inst].model.model_name} that this run "
                f"did not record: run(..., signals=[{name!r}]) records it")
    near = difflib.get_close_matches(name, res.signals, n=3, cutoff=0.75)
    hint = (f"; did you mean {', '.join(map(repr, near))}?" if near else
            f"; instances: {', '.join(sorted({n.partition('.')[0] for n in res.signals}))}")
    return f"{name!r} is not a signal of this run (RunResult.names lists the {len(res.signals)}){hint}"


# -- the master ---------------------------------------------------------------------------
class Master:
    """Builds the schedule of a scenario and runs it.  Use :func:`run` for one call."""

    def __init__(self, scenario, signals=()):
        self.scenario = scenario
        from cosim.log.mcap import required_signals
        extra = list(required_signals(scenario))
        for ref in signals:
            iname, var = scenario.split_ref(ref, f"signals: {ref}")
            if scenario.instances[iname].model.expand(var) is None:
                raise ScenarioError(scenario.path, f"signals: {ref}", "a variable of "
                                    f"{scenario.instances[iname].model.model_name}", var)
            extra.append((iname, var))
        extra += list(scenario.log_signals)
        extra += [(s.instance, n) for s in scenario.stops for n in s.names]
        self.extra = extra
        self.layers = schedule(scenario, extra)
        self.calls = call_order(scenario, extra)
        # initialization mode's order: the declared dependencies (a CommsDelay's y follows u
        # there for any N); where a delay of N >= 1 breaks a loop, the stepping order
        try:
            self.init_calls = call_order(scenario, extra, initial=True)
        except AlgebraicLoopError:
            self.init_calls = self.calls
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
        return Batch(slave, slave.fn[fname], fname, vrs, len(names), buf, view, idx, direct)

    def compile(self, slaves, V, algorithm=None, calls=None):
        """The per-step list of operations: ('get'|'set', :class:`Batch`, source slots) in order.
        calls: another feedthrough order than the run's (initialization mode's)."""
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
            for kind, iname, t, ns in calls or self.calls:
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
            history=True, log_process=False, engine="rifi", live=None, pace=None):
        """Run the scenario; see :func:`run`."""
        return run_master(self, out, progress=progress, theory=theory, log=log, callback=callback,
                    history=history, log_process=log_process, engine=engine, live=live,
                    pace=pace)


def run(scenario, out=None, *, progress=None, theory=None, log=True, callback=None,
        signals=(), history=True, log_process=False, engine="rifi", live=None, pace=None):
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
    log_process : encode and write the MCAP in a forked writer process (cosim/log/writer.py):
        the loop only copies values, and the file is finished even if this process is killed;
        `rifi run` uses it, pools of runs (which already use every core) do not
    history : keep every point in memory for the RunResult (n_steps x values x 8 bytes,
        refused above MEMORY_BUDGET); False: memory stays flat, the MCAP is the record
    engine : "rifi" (this master) or "libcosim" (OSP libcosim steps the FMUs from the
        scenario's SSP archive, Jacobi only: cosim/sim/libcosim.py); the scenario is first made
        what the engine runs (libcosim: its algorithm = "jacobi" variant)
    live : cosim.live.server.LiveOptions: the log's messages also served over the Foxglove
        WebSocket protocol while the run goes on (`rifi run --live`; the server runs in the
        writer process with log_process, else in this one); needs a log (out)
    pace : a factor: the loop paced to the wall clock, pace simulated seconds a second
        (`rifi run --real-time`: cosim.live.pace.Pacer)

    Returns
    -------
    RunResult.  Raises ScenarioError / AlgebraicLoopError before anything is written, and
    FMUError when an FMU fails to instantiate or initialise (bad parameter): then no file is
    written either.  Errors during stepping end the run with status 'failed'.
    """
    if not isinstance(scenario, Scenario):
        scenario = Scenario.load(scenario)
    if engine != "rifi":
        from cosim.sim.libcosim import engine_scenario
        scenario, _note = engine_scenario(scenario, engine)
    return Master(scenario, signals=signals).run(out, progress=progress, theory=theory,
                                                 log=log, callback=callback, history=history,
                                                 log_process=log_process, engine=engine,
                                                 live=live, pace=pace)


def _open(master, stop_flag, engine):
    """A session of ``engine``: rifi's own FMU instances or one OSP libcosim execution."""
    if engine == "libcosim":
        from cosim.sim.libcosim import open_libcosim_session
        return open_libcosim_session(master, stop_flag)
    return open_session(master, stop_flag)


def run_master(master, out, *, progress, theory, log, callback, history=True, log_process=False,
               session=None, start=None, engine="rifi", live=None, pace=None):
    """One run (see :func:`run`).  session: FMU instances already made and initialised by
    :func:`open_session` (kept open: the caller closes them); start: a :class:`Branch`
    to go on from, its states restored into the session's instances."""
    # the signals are deferred first: from here to the end of the log's finish, a signal
    # only ends the run at its next step (restored at the very end, also on errors)
    stop_flag, old_handlers = defer_signals()
    try:
        res = _run_deferred(master, out, stop_flag, progress=progress, theory=theory, log=log,
                            callback=callback, history=history, log_process=log_process,
                            session=session, start=start, engine=engine, live=live, pace=pace)
    finally:
        restore_signals(old_handlers)
    if res.signal is None and stop_flag:    # it came after the result was made: the caller's
        signal.raise_signal(stop_flag[0])   # handler gets it, as if it came now
    return res


def _run_deferred(master, out, stop_flag, *, progress, theory, log, callback, history,
                  log_process, session, start, engine, live=None, pace=None):
    """run_master's body, with the stop signals deferred into stop_flag."""
    sc = master.scenario
    wall0 = _time.perf_counter()
    out = out if (log and out is not None) else None
    check_sizes(master, out, history)
    if live is not None and out is None:
        raise ScenarioError(sc.path, "live", "a log to serve (an output file, log.mcap = true)",
                            "no log")
    if pace is not None:                 # the loop's callback waits for the wall clock
        if not pace > 0:
            raise ScenarioError(sc.path, "real-time", "a factor > 0 (simulated s a second)", pace)
        from cosim.live.pace import Pacer
        callback = Pacer(pace, stop_flag, then=callback)
    H = np.full((sc.n_steps + 1, master.n_slots), np.nan) if history else None
    watch = Watch(callback=callback, stop_flag=stop_flag)
    end = LoopEnd("failed", -1, 0.0, "not started", sc.start_time)
    loop_cpu, claim, own = 0.0, None, session is None
    try:
        # the output is claimed (checked, locked) before any FMU starts: a bad path is a
        # bad input, and a second run on the same file is refused here
        if out is not None:
            claim = out if isinstance(out, Claim) else claim_output(out, protect=[sc.path])
        session = session or _open(master, stop_flag, engine)
        k0 = start.restore(session, H, watch.events_done) if start is not None else 0
        watch.logger = _open_log(master, claim, theory, start, log_process, live)
        if progress is not None:
            watch.bar = progress(total=sc.n_steps)
        cpu0 = _time.process_time()
        end = session.loop(master, H, watch, k0, keep_states=not own)
        if watch.logger is not None:     # the steps' messages still batched belong to the loop's time
            t_flush = _time.perf_counter()
            watch.logger.flush()
            end = replace(end, loop_time=end.loop_time + _time.perf_counter() - t_flush)
        loop_cpu = _time.process_time() - cpu0
    except BaseException as e:
        if watch.logger is None:              # nothing written: no FMU ran a step
            if own and session is not None:
                session.close()
            if claim is not None and claim is not out:
                drop_claim(claim)
            if isinstance(e, KeyboardInterrupt) or stop_flag:
                raise KeyboardInterrupt(signal.Signals(stop_flag[0]).name if stop_flag
                                        else "") from None
            raise
        if isinstance(e, KeyboardInterrupt):
            end = replace(end, status="interrupted", message=f"interrupted by {signal_text(stop_flag)}")
        elif isinstance(e, Exception):
            end = replace(end, status="failed", message=f"{type(e).__name__}: {e}")
        else:
            raise
    finally:
        if watch.bar is not None:
            watch.bar.close()
    close_errors = session.close() if own else []     # no FMU code runs after this point
    if close_errors and end.status == "completed":
        end = replace(end, status="failed", message="; ".join(close_errors))
    partial = None
    if watch.logger is not None:
        record = RunRecord.of(
            sc, end.status, end.message, end.t_end, end.last + 1,
            signal=signal.Signals(stop_flag[0]).name if stop_flag else "",
            wall_time=_time.perf_counter() - wall0, loop_time=end.loop_time, engine=engine,
            engine_version=engine_version(engine), versions=versions(), events=watch.events_done)
        partial = finish_log(watch.logger, claim, out, record)
    if partial is not None and end.status == "completed":
        end = replace(end, status="failed", message=f"the log could not be finished: {partial[1]}")
    time_, signals = _history(master, H, end.last + 1)
    return RunResult(status=end.status, message=end.message, t_end=end.t_end, time=time_,
                     signals=signals, scenario=sc,
                     out=claim.target if claim is not None and claim.committed else None,
                     wall_time=_time.perf_counter() - wall0, loop_time=end.loop_time,
                     loop_cpu_time=loop_cpu,
                     writer_cpu_time=getattr(watch.logger, "cpu_time", None),
                     guids={n: i.model.guid for n, i in sc.instances.items()},
                     events=watch.events_done,
                     n_messages=watch.logger.n_messages if watch.logger is not None else 0,
                     points=end.last + 1, signal=stop_flag[0] if stop_flag else None,
                     partial=partial[0] if partial is not None else None)


def _open_log(master, claim, theory, start, log_process, live=None):
    """The run's log on its claimed output (None: no file), with the records known at the start:
    the scenario, the theory (one record, or one per segment: cosim.theory.predict.segments), the
    FMUs and versions (a log cut short by SIGKILL still says what ran), the scenario file, and a
    branch's points before its start."""
    if claim is None:
        return None
    sc = master.scenario
    theory_data = theory(sc) if callable(theory) else theory
    segments = None
    if isinstance(theory_data, list):
        segments, theory_data = theory_data, theory_data[0].prediction
    if log_process:
        from cosim.log.writer import ProcessLogger
        logger = ProcessLogger(claim, sc, master.groups, master.n_slots,
                               compression=sc.log_compression, live=live)
    else:
        from cosim.log.mcap import McapLogger
        tap = None
        if live is not None:            # the server in this process (the Python API)
            from cosim.live.server import LiveTap
            tap = LiveTap(live)
        logger = McapLogger(claim.target, sc, master.groups, compression=sc.log_compression,
                            stream=claim.stream, tap=tap)
        if tap is not None:             # listening once the channels are registered
            tap.listen()
    if live is not None and live.on_listen is not None:     # e.g. the CLI says where
        live.on_listen(getattr(logger, "live_port", None) or logger.tap.port)
    logger.metadata("scenario", {"json": json_dumps(sc.resolved()), "file": str(sc.path)})
    logger.metadata("theory", {"json": json_dumps(theory_data or {"available": False})})
    if segments is not None:
        logger.metadata("theory_segments", {"json": json_dumps(segments)})
    logger.metadata("fmus", {n: json_dumps(fmu_record(i)) for n, i in sc.instances.items()})
    logger.metadata("versions", {"json": json_dumps(versions())})
    if sc.text:
        logger.attach(sc.path.name, sc.text.encode())
    if start is not None:
        start.replay(logger)
    return logger


def _history(master, H, n):
    """(time, signals) of the first n points of the history H (empty without one)."""
    if H is None:
        return np.empty(0), {}
    sc = master.scenario
    signals = {g: (H[:n, slots] if g in master.vector_groups else H[:n, slots][:, 0])
               for g, slots in master.groups.items()}
    return sc.start_time + np.arange(n) * sc.step_size, signals
