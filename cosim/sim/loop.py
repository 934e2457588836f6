"""The master's stepping loop: at each communication point the events, the gets and sets in
schedule order (cosim/schedule.py) through the FMUs' raw entry points, the log, the
divergence tests, then every FMU's fmi2DoStep (DESIGN.md, timing semantics). Kept apart
from cosim/sim/master.py, which builds the slots and the schedule and owns a run's life."""

from __future__ import annotations

import ctypes
import math
import time as _time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from cosim.errors import FMUError
from cosim.fmu.fmi import raw_entry
from cosim.sim.slave import signal_text

__all__ = ["Watch", "LoopEnd", "run_loop", "apply_event", "stop_tests", "check_stops"]


@dataclass
class Watch:
    """What a stepping loop reports to and listens to: the log (None: no file), a callback
    ``callback(k, t)`` after each point, a progress bar, the events applied so far (appended
    as {"t", "message"}) and the stop flag the signal handlers set (cosim.sim.slave.defer_signals)."""

    logger: object = None
    callback: object = None
    bar: object = None
    events_done: list = field(default_factory=list)
    stop_flag: list = field(default_factory=list)


@dataclass(frozen=True)
class LoopEnd:
    """How a stepping loop ended: status ('completed' | 'diverged' | 'failed' | 'interrupted' |
    'paused'), the last point logged (-1: none), the loop's wall time (s), the message and the
    time the run ended at (the failing point for a failure)."""

    status: str
    last: int
    loop_time: float
    message: str
    t_end: float


def run_loop(master, session, H, watch, k0=0, k_stop=None, keep_states=False) -> LoopEnd:
    """The stepping loop of ``master``'s scenario over the points k0 .. N on the instances of
    ``session`` (cosim.sim.session.Session: its slaves, compiled steps and value vector V).
    k_stop: end "paused" on reaching that point, before its events (the state of a branch,
    cosim/sim/branch.py); k0: go on from such a point; keep_states: the FMUs' states may be set
    back to an earlier point (fmi2DoStep's noSetFMUStatePriorToCurrentPoint = fmi2False)."""
    sc = master.scenario
    slaves, steps, V = session.slaves, session.steps, session.V
    logger, callback, bar = watch.logger, watch.callback, watch.bar
    events_done, stop_flag = watch.events_done, watch.stop_flag
    h = sc.step_size
    t0 = sc.start_time
    N = sc.n_steps
    events = defaultdict(list)
    for ev in sc.events:
        events[ev.k].append(ev)
    slot = master.slot
    stops = stop_tests(master, sc)
    one = ctypes.c_int(0 if keep_states else 1)   # noSetFMUStatePriorToCurrentPoint
    do_steps = [(s, raw_entry(s.fn["fmi2DoStep"], s.pythonfmu), ctypes.c_void_p(s.c))
                for s in slaves.values()]
    # flatten the schedule into closures-free tuples for speed
    def flat(ops):
        # mode 0: direct (V's memory), 1: Real via a buffer, 2: Integer / Boolean
        return [(kind == "get", 0 if b.direct else 1 if b.view.dtype == np.float64 else 2, b.slave,
                 raw_entry(b.fn, b.slave.pythonfmu), b.fname, ctypes.c_void_p(b.slave.c), b.vrs,
                 ctypes.c_size_t(b.n), b.buf, b.view, b.idx, src)
                for kind, b, src in ops]
    gets_sets = flat(steps)
    # Jacobi: t_0 is propagated in feedthrough order, so that the values a connection
    # carries at t_1 (one step old) are consistent ones, not the outputs' start values
    first = flat(master.compile(slaves, V, "feedthrough")) if sc.algorithm == "jacobi" \
        else gets_sets
    isfinite = np.isfinite
    take = V.take            # the ndarray method: np.take adds a Python-level wrapper
    c_double = ctypes.c_double
    hh = c_double(h)
    loop0 = _time.perf_counter()
    k = k0
    logged = k0 - 1
    try:
        for k in range(k0, N + 1):
            if k == k_stop:
                return LoopEnd("paused", logged, _time.perf_counter() - loop0, "", t0 + k * h)
            if stop_flag:
                raise KeyboardInterrupt
            t = t0 + k * h                       # time from the step count, never t += h
            t_ns = int(round(t * 1e9))
            for ev in events.get(k, ()):
                apply_event(master, slaves, V, ev)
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
                return LoopEnd("diverged", k, _time.perf_counter() - loop0,
                               f"diverged at t = {t:.6g} s: non-finite value in {', '.join(bad[:5])}", t)
            why = check_stops(stops, V, t) if stops else None
            if why:
                return LoopEnd("diverged", k, _time.perf_counter() - loop0, why, t)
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
        return LoopEnd("failed", logged, _time.perf_counter() - loop0, f"failed at t = {t:.6g} s: {e}", t)
    except (ArithmeticError, ValueError, OSError) as e:
        t = t0 + k * h
        return LoopEnd("failed", logged, _time.perf_counter() - loop0,
                       f"failed at t = {t:.6g} s: {type(e).__name__}: {e}", t)
    except KeyboardInterrupt:
        t = t0 + logged * h if logged >= 0 else t0   # the last point logged
        return LoopEnd("interrupted", logged, _time.perf_counter() - loop0,
                       f"interrupted by {signal_text(stop_flag)} at t = {t:.6g} s", t)
    return LoopEnd("completed", N, _time.perf_counter() - loop0,
                   f"completed at t = {t0 + N * h:.6g} s", t0 + N * h)


def stop_tests(master, sc):
    """The scenario's stop conditions as (stop, where in V, abs_max, cheap threshold): a view
    of V where the slots are contiguous (the usual case), else index arrays; a cheap test
    first (norms squared, against a threshold a little below limit^2), then the exact one."""
    stops = []
    for s in sc.stops:
        idx = [master.slot[s.instance, n] for n in s.names]
        a = idx[0]
        where = slice(a, a + len(idx)) if idx == list(range(a, a + len(idx))) else np.array(idx)
        abs_max = s.kind == "abs_max"
        stops.append((s, where, abs_max, s.limit if abs_max else s.limit ** 2 * (1.0 - 1e-9)))
    return stops


def check_stops(stops, V, t):
    """The message of the first stop condition V meets at t, else None."""
    for s, where, abs_max, limit in stops:
        x = V[where]
        if not (max(map(abs, x.tolist())) if abs_max else x.dot(x)) > limit:
            continue
        val = float(np.abs(x).max()) if abs_max else math.sqrt(x.dot(x))
        if val > s.limit:
            what = "|x|max" if abs_max else "norm"
            return (f"diverged at t = {t:.6g} s: {what} of {s.signal} = {val:.6g} "
                    f"> {s.limit:g} ({s.key})")
    return None


def apply_event(master, slaves, V, ev):
    by_inst = defaultdict(list)
    for iname, n, v in ev.sets:
        by_inst[iname].append((n, v))
        s = master.slot.get((iname, n))
        if s is not None:
            V[s] = float(v)
    for iname, pairs in by_inst.items():
        slaves[iname].set_values(pairs)
