"""OSP libcosim as the engine of a run: `rifi run --engine libcosim`, `rifi bound --engine libcosim`.

libcosim (the Open Simulation Platform's C++ co-simulation engine; ``libcosimpy`` on PyPI,
with its own ``libcosimc.so``) loads the scenario as a user's SSP tool would, from the archive
`rifi export-ssp` writes, and steps every FMU in parallel: fmi2DoStep on every FMU, then read
every output, then set every input (Jacobi).  rifi drives it one macro step at a time: it
applies the scenario's timed events through libcosim's override manipulator, reads what it
logs from a last-value observer, checks the stop conditions between steps, and writes the
same MCAP topics as with its own master.

libcosim is Jacobi only, so a run is the scenario's ``algorithm = "jacobi"`` variant: every
connection one step old, one extra sample in every loop (``rifi theory --engine libcosim``
predicts it).  A scenario that asks for the feedthrough order explicitly is refused.

Which values a logged point holds.  Point t_k holds what rifi's own Jacobi master holds there,
so that the two runs compare value by value:

* outputs without direct feedthrough (plant states, a delay line's y): after libcosim's step
  to t_k;
* outputs with direct feedthrough (a controller's tau, its diagnostics, share_*): sample k,
  which a Jacobi engine computes in fmi2DoStep(t_k), read after the step to t_k+1 (so a run
  steps once beyond its last point);
* connected inputs: their source's value after the step to t_k, which libcosim sets before
  fmi2DoStep(t_k) (at t_0: the values propagated in initialization mode);
* unconnected inputs and parameters: the scenario's values and its events.

The events travel as a user's would: `rifi export-ssp` writes those at t_0 as start values
into the archive and the later ones as an OSP scenario file beside it, which libcosim's
scenario manager applies before the fmi2DoStep of their step, as rifi's master sets them
before it reads the controllers (an event sets only unconnected inputs and tunable
parameters: the scenario's validation refuses the rest).
"""

from __future__ import annotations

import math
import tempfile
import time as _time
from collections import defaultdict
from pathlib import Path

import numpy as np

from cosim.errors import FMUError, ScenarioError

__all__ = ["ENGINES", "available", "engine_scenario", "open_libcosim_session"]

#: the engines a run can be stepped by
ENGINES = ("rifi", "libcosim")


def available() -> str | None:
    """None when libcosimpy can be used here, else why not."""
    try:
        import libcosimpy.CosimExecution  # noqa: F401
    except Exception as e:  # noqa: BLE001 - an import of a C library can fail many ways
        return f"libcosimpy is not importable ({type(e).__name__}: {e}); pip install libcosimpy"
    return None


def engine_scenario(sc, engine):
    """The scenario as ``engine`` runs it; raises ScenarioError (a bad input) for what the
    engine cannot do.  Returns (scenario, note or None)."""
    if engine not in ENGINES:
        raise ScenarioError(sc.path, "--engine", f"one of {', '.join(ENGINES)}", engine)
    if engine == "rifi":
        return sc, None
    why = available()
    if why:
        raise ScenarioError(sc.path, "--engine", "an installed OSP libcosim", why)
    note = None
    if sc.algorithm != "jacobi":
        if "algorithm" in sc.overrides:
            raise ScenarioError(sc.path, "algorithm", "'jacobi' with --engine libcosim: libcosim "
                                "steps every FMU in parallel (Jacobi) and cannot keep the "
                                "feedthrough order", sc.algorithm)
        note = ("libcosim is Jacobi only: this is the scenario's algorithm = \"jacobi\" run, one "
                "sample more in every loop (rifi theory --engine libcosim predicts it)")
        sc = sc.with_values({"algorithm": "jacobi"})
    h_ns = sc.step_size * 1e9
    if abs(h_ns - round(h_ns)) > 1e-6 * max(1.0, h_ns):
        raise ScenarioError(sc.path, "step_size", "a whole number of nanoseconds (libcosim's "
                            "clock)", sc.step_size)
    return sc, note


class LibcosimSession:
    """A scenario loaded into one libcosim execution (see the module docstring); the
    counterpart of cosim.sim.session.Session for `run_master`."""

    def __init__(self, master, ex, obs, manip, index, V, tmp):
        self.master = master
        self.slaves = {}            # no fmpy instances: libcosim owns the FMUs
        self.V = V
        self.steps = None
        self._ex, self._obs, self._manip, self._index = ex, obs, manip, index
        self._tmp = tmp
        self._V_init = V.copy()
        self._ts = None
        self._plan_reads()

    # ---- reading ---------------------------------------------------------------------
    def _plan_reads(self):
        """Per (instance, type): refs and the slots they fill; which slots are feedthrough
        outputs (sample k comes after the step to t_k+1), which are connected inputs."""
        m, sc = self.master, self.master.scenario
        reads = defaultdict(lambda: ([], []))
        ft_slots, plain_out = [], []
        for (iname, n), s in m.slot.items():
            inst = sc.instances[iname]
            var = inst.model.vars[n]
            if var.causality != "output":
                continue
            refs, slots = reads[iname, var.type]
            refs.append(var.vr)
            slots.append(s)
            if inst.model.has_feedthrough(inst.parameters) and inst.model.feedthrough.get(n):
                ft_slots.append(s)
            else:
                plain_out.append((iname, var, s))
        self._reads = [(self._index[i], t, refs, np.array(slots, dtype=np.intp))
                       for (i, t), (refs, slots) in reads.items()]
        self._ft = np.array(sorted(ft_slots), dtype=np.intp)
        self._plain_out = plain_out
        src = [(m.slot[di, dv], m.slot[si, sv]) for si, sv, di, dv in sc.connections
               if (di, dv) in m.slot and (si, sv) in m.slot]
        self._in_dst = np.array([d for d, _ in src], dtype=np.intp)
        self._in_src = np.array([s for _, s in src], dtype=np.intp)

    def _observe(self):
        """Every output slot as libcosim's last-value observer holds it now."""
        O = np.full(self.master.n_slots, np.nan)
        get = {"Real": self._obs.last_real_values, "Integer": self._obs.last_integer_values,
               "Boolean": self._obs.last_boolean_values}
        for idx, t, refs, slots in self._reads:
            O[slots] = np.asarray(get[t](idx, refs), dtype=np.float64)
        return O

    # ---- the loop --------------------------------------------------------------------
    def loop(self, master, H, watch, k0=0, keep_states=False):
        """The points 0 .. N of this session's scenario, stepped by libcosim (the
        cosim.sim.loop.LoopEnd of cosim.sim.loop.run_loop)."""
        from cosim.sim.loop import LoopEnd, check_stops, stop_tests
        logger, callback, bar = watch.logger, watch.callback, watch.bar
        events_done, stop_flag = watch.events_done, watch.stop_flag
        m, sc = self.master, self.master.scenario
        if k0:
            raise ScenarioError(sc.path, "--engine", "rifi's own master to go on from a "
                                "branch point", "libcosim")
        h, t0, N = sc.step_size, sc.start_time, sc.n_steps
        V = self.V
        events = defaultdict(list)
        for ev in sc.events:
            events[ev.k].append(ev)
        stops = stop_tests(m, sc)
        loop0 = _time.perf_counter()
        logged = -1
        k = 0
        try:
            self._start_first_point()
            O_now = None
            for k in range(0, N + 1):
                if stop_flag:
                    raise KeyboardInterrupt
                t = t0 + k * h
                t_ns = int(round(t * 1e9))
                for ev in events.get(k, ()):     # libcosim's scenario manager sets them
                    for iname, n, v in ev.sets:
                        s = m.slot.get((iname, n))
                        if s is not None:
                            V[s] = float(v)
                    events_done.append({"t": t, "message": ev.message})
                    if logger is not None:
                        logger.event(t_ns, ev.message)
                if not self._ex.step():
                    raise FMUError("libcosim", f"step to t = {t + h:.6g} s", 3,
                                   [self._last_error()])
                O_next = self._observe()
                if k == 0:
                    O_now = self._first_point()
                # point k: plain outputs at t_k, feedthrough outputs' sample k, inputs
                # from their sources as libcosim set them before fmi2DoStep(t_k)
                outs = ~np.isnan(O_now)
                V[outs] = O_now[outs]
                V[self._ft] = O_next[self._ft]
                if k == 0:    # initialization propagated sample 0 along every connection
                    V[self._in_dst] = V[self._in_src]
                else:
                    V[self._in_dst] = O_now[self._in_src]
                if H is not None:
                    H[k] = V
                logged = k
                finite = bool(np.isfinite(V).all())
                if logger is not None:
                    logger.step(t_ns, V, finite)
                if callback is not None:
                    callback(k, t)
                if not finite:
                    bad = [f"{i}.{n}" for (i, n), s in m.slot.items() if not math.isfinite(V[s])]
                    return LoopEnd("diverged", k, _time.perf_counter() - loop0,
                                   f"diverged at t = {t:.6g} s: non-finite value in {', '.join(bad[:5])}", t)
                why = check_stops(stops, V, t)
                if why:
                    return LoopEnd("diverged", k, _time.perf_counter() - loop0, why, t)
                O_now = O_next
                if bar is not None and k < N:
                    bar.update(1)
        except FMUError as e:
            t = t0 + k * h
            return LoopEnd("failed", logged, _time.perf_counter() - loop0, f"failed at t = {t:.6g} s: {e}", t)
        except KeyboardInterrupt:
            t = t0 + logged * h if logged >= 0 else t0
            from cosim.sim.slave import signal_text
            return LoopEnd("interrupted", logged, _time.perf_counter() - loop0,
                           f"interrupted by {signal_text(stop_flag)} at t = {t:.6g} s", t)
        return LoopEnd("completed", N, _time.perf_counter() - loop0,
                       f"completed at t = {t0 + N * h:.6g} s", t0 + N * h)

    def _start_first_point(self):
        """libcosim initialises on its first step, and its last-value observer then holds
        t_1: a time-series observer keeps the Real and Integer outputs of step 0."""
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimObserver import CosimObserver
        kinds = {"Real": CosimVariableType.REAL, "Integer": CosimVariableType.INTEGER}
        self._ts = CosimObserver.create_time_series(buffer_size=4)
        self._ex.add_observer(self._ts)
        self._ts_plain = [(i, var, s) for i, var, s in self._plain_out if var.type in kinds]
        for iname, var, _s in self._ts_plain:
            self._ts.start_time_series(self._index[iname], var.vr, kinds[var.type])

    def _first_point(self):
        """The outputs at t_0 (after the first step): the time series' step 0; a Boolean
        output (libcosim keeps no time series of them) from rifi's own initialisation of the
        same FMUs (open_libcosim_session), the feedthrough ones come from the next step."""
        from libcosimpy.CosimEnums import CosimVariableType
        O = np.full(self.master.n_slots, np.nan)
        for iname, var, s in self._plain_out:
            if var.type == "Boolean":
                O[s] = self._V_init[s]
        for iname, var, s in self._ts_plain:
            fn = (self._ts.time_series_real_samples if var.type == "Real"
                  else self._ts.time_series_integer_samples)
            # libcosimpy 0.0.6 returns one sample fewer than asked: ask for a few
            _t, steps, values = fn(self._index[iname], var.vr, from_step=0, sample_count=4)
            if 0 not in steps:
                raise FMUError(iname, f"libcosim's time series of {var.name} at step 0", 3, [])
            O[s] = float(values[list(steps).index(0)])
        for iname, var, _s in self._ts_plain:     # no cost in the steps that follow
            self._ts.stop_time_series(self._index[iname], var.vr,
                                      CosimVariableType.REAL if var.type == "Real"
                                      else CosimVariableType.INTEGER)
        return O

    @staticmethod
    def _last_error():
        from libcosimpy._internal import get_last_error_message
        try:
            return get_last_error_message()
        except Exception:  # noqa: BLE001
            return "libcosim gave no message"

    def close(self):
        """Free the execution (libcosim frees its FMU instances) and the archive; nothing to
        report (the session's errors end the run while it steps)."""
        self._ex = self._ts = self._obs = self._manip = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return []


def open_libcosim_session(master, stop_flag=()):
    """The scenario of ``master`` (already made Jacobi by :func:`engine_scenario`) as one
    libcosim execution, loaded from the archive `rifi export-ssp` writes.

    libcosim ends the whole process (std::terminate) when an FMU fails while it
    initialises, so the FMUs are first started and initialised by rifi's own loader: a
    bad parameter is then refused as with `rifi run` (FMUParameterError: file, key, the
    FMU's message), and libcosim only ever starts FMUs that accept their values.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    from cosim.export.ssp import export_ssp, scenario_path
    from cosim.sim.session import open_session
    sc = master.scenario
    checked = open_session(master, stop_flag)      # raises FMUParameterError, frees on error
    V = checked.V.copy()
    checked.close()
    if stop_flag:
        raise KeyboardInterrupt
    tmp = tempfile.TemporaryDirectory(prefix="rifi-libcosim-")
    try:
        ssp = Path(tmp.name) / "system.ssp"
        export_ssp(sc, ssp)
        log_output_level(CosimLogLevel.ERROR)
        ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(sc.step_size * 1e9)))
        index = {i.name.decode(): i.index for i in ex.slave_infos()}
        missing = sorted(set(sc.instances) - set(index))
        if missing:
            raise FMUError(missing[0], "libcosim's SSP import", 3, ["not in the execution"])
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        manip = None
        events = scenario_path(ssp)        # the events after t_0 (those at t_0: the .ssv)
        if events.exists():
            manip = CosimManipulator.create_scenario_manager()
            ex.add_manipulator(manip)
            if not ex.load_scenario(manip, str(events)):
                raise FMUError("libcosim", f"load_scenario({events.name})", 3,
                               [LibcosimSession._last_error()])
        return LibcosimSession(master, ex, obs, manip, index, V, tmp)
    except BaseException:
        tmp.cleanup()
        raise
