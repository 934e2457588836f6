"""Benchmark of the co-simulation master.

    python benchmarks/bench_cosim.py [--repeat 5] [--scenario scenarios/dual_arm_motion.toml]

Two figures, each the median of >= 5 runs, both paths timed side by side in one process:

* real-time factor of the scenario through the FMUs with MCAP logging on
  (simulated time / wall time of the stepping loop, and of the whole run with set-up),
  with the scenario's compression (LZ4 by default), uncompressed (log.compression), and
  with every topic but /tf (log.topics);
* FMI overhead ratio: the same run through the FMUs (no MCAP) divided by the same models
  (controllers/, plant/) stepped in-process without FMI, computing the same outputs
  (diagnostics, link poses) the master reads.  Also printed: the same ratio with the MCAP
  log's cost on both paths, (FMUs + MCAP) / (in-process + MCAP cost per step measured
  through the FMUs), the share of a logged run that FMI costs.

The figures end the output as one JSON line (``--json``: only that line). Each step
figure is a difference of medians of loops timed in the same rounds: ``step_us_models`` the
in-process loop, ``step_us_pythonfmu`` and ``step_us_fmi_project`` the FMU loop's extra split
by relaying the same calls through do-nothing pythonfmu FMUs, ``step_us_log`` the simulating
process's CPU time in the loop with the log writer process minus without a log (CPU time, not
wall time: the writer runs on the other core, and a wall-clock difference of two loops
measures the machine's load as much as the log; ``step_us_log_wall`` is that difference).
``*_over_reference`` divide by the reference workload timed in the same rounds. The
``min_*`` figures are the same split from each path's fastest round (steadier on a shared host).

The in-process reference path (:func:`run_inprocess`) is the one place outside fmus/ that
steps the library classes like the master steps the FMUs: it is also the reference of the
test that the master reproduces the in-process closed loop.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# The in-process models are imported before any FMU is loaded: a pythonfmu FMU puts its
# bundled copies of controllers/, plant/ and fmus/ on sys.path, and whichever is imported
# first is the one sys.modules keeps.
import controllers.impedance  # noqa: E402,F401
import fmus.arm_controller  # noqa: E402,F401
import fmus.dual_arm_object_plant  # noqa: E402,F401
import fmus.surface_contact_plant  # noqa: E402,F401
import plant.dual_arm_object  # noqa: E402,F401
import plant.surface_contact  # noqa: E402,F401
import cosim.theory.linearise  # noqa: E402,F401
import cosim.theory.linearise_dual  # noqa: E402,F401
from cosim.sim.master import Master  # noqa: E402
from cosim.log.mcap import layout  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402

__all__ = ["run_inprocess", "main"]


#: The clock of the per-step split (models, FMI, log, reference): this process's CPU time, so
#: that the figures and their ratios to the reference hold on a shared machine (the
#: same on a fast or a slow machine); the real-time factors are wall-clock by definition.
CLOCK = time.process_time


# slices of the flat lists the adapters exchange (DualArmObject.outputs_flat and
# ArmController.evaluate_flat orders)
_Q1, _W1, _Q2, _W2 = slice(0, 6), slice(12, 18), slice(18, 24), slice(30, 36)
_D_IW, _D_XI, _D_H = slice(0, 6), slice(12, 18), slice(29, 35)


def run_inprocess(sc, link_poses=True):
    """Step the library classes exactly as the adapters and the master do (feedthrough order).

    The scenario's closed loop in-process (cosim.theory.loops.Loop / DualLoop, the loop the
    exact linearisation steps): each sample the plant's flat outputs, the controllers'
    ``evaluate_flat`` and ``ee_pose`` (the peer's share_ee_pose) with fresh input lists, then
    ``commit`` and the plant's step: the calls the FMUs make, so that what is left between this
    and the FMU run is the FMI layer. Feedthrough scenarios without CommsDelay: single_arm_step
    (arm1 + SurfaceContactPlant) and dual_arm_* (arm1, arm2 + DualArmObjectPlant). Returns
    {'time', 'tau1', 'wrench1', 'q1', ... } numpy arrays over the n_steps + 1 points.
    """
    if sc.algorithm != "feedthrough":
        raise ValueError("in-process path: feedthrough ordering only")
    if any(i.model.model_name == "CommsDelay" for i in sc.instances.values()):
        raise ValueError("in-process path: no CommsDelay")
    loop = _Loop(sc)
    rec = {k: [] for k in ("tau1", "tau2", "wrench1", "wrench2", "q1", "q2", "xi_measured1",
                           "internal_wrench1", "H_hat1")}
    N = sc.n_steps
    for k in range(N + 1):
        loop.apply_events()
        out = loop.sample()
        if link_poses:
            loop.plant.link_poses_flat()
        (tau1, d1), y = out[0], loop.y
        if len(out) == 2:
            for key, v in (("tau2", out[1][0]), ("wrench2", y[_W2]), ("q2", y[_Q2])):
                rec[key].append(v)
            q1, w1 = y[_Q1], y[_W1]
        else:
            q1, w1 = y.q, y.wrench
        for key, v in (("tau1", tau1), ("wrench1", w1), ("q1", q1), ("xi_measured1", d1[_D_XI]),
                       ("internal_wrench1", d1[_D_IW]), ("H_hat1", d1[_D_H])):
            rec[key].append(v)
        if k == N:
            break
        loop.advance()           # tau_k held over [t_k, t_k+1)
    out = {k: np.array(v, dtype=float) for k, v in rec.items() if v}
    out["time"] = sc.start_time + np.arange(N + 1) * sc.step_size
    return out


def _Loop(sc):
    """The scenario's closed loop in-process, at t_0 (no settling: cosim.theory.loops.build_loop
    settles it for the linearisation)."""
    from cosim import rig
    if sc.instances[rig.plant(sc)].model.model_name == "DualArmObjectPlant":
        from cosim.theory.linearise_dual import DualLoop
        return DualLoop(sc)
    from cosim.theory.linearise import Loop
    return Loop(sc)


def machine_reference():
    """Seconds for a fixed mix of small numpy and pinocchio calls and Python float work,
    the kind of work one co-simulation step does: timed in every round, it shows how fast
    the (shared) machine ran while the figures were taken."""
    import pinocchio as pin
    model = pin.buildSampleModelManipulator()
    data = model.createData()
    q, v = pin.neutral(model), np.full(model.nv, 0.1)
    a = np.arange(6.0)
    t = CLOCK()
    for _ in range(2000):
        pin.forwardKinematics(model, data, q, v)
        b = (a * 0.5 + a).dot(a)
        sum([x * b for x in a.tolist()])
    return CLOCK() - t


#: FMI type -> the adapters' method suffix (get_real, set_boolean, ...)
_KIND = {"Real": "real", "Integer": "integer", "Boolean": "boolean"}


def _adapters(master):
    """The scenario's adapter objects (fmus/), given its start values and initialised, and
    the master's per-step calls on them: [(is_get, name, FMI type, vrs, slots, source slots)]."""
    import importlib

    from fmus import MODELS

    sc = master.scenario
    adapters = {}
    for name, inst in sc.instances.items():
        model = inst.model.model_name          # each adapter's class is named as its model
        cls = getattr(importlib.import_module(MODELS[model][0]), model)
        a = adapters[name] = cls(instance_name=name)
        a.setup_experiment(sc.start_time)
        a.enter_initialization_mode()
        for n, v in list(inst.parameters.items()) + list(inst.inputs.items()):
            var = inst.model.vars[n]
            setter, cast = {"Real": (a.set_real, float), "Integer": (a.set_integer, int),
                            "Boolean": (a.set_boolean, bool),
                            "String": (a.set_string, str)}[var.type]
            setter([var.vr], [cast(v)])
        a.exit_initialization_mode()
    src_of = {(di, dv): master.slot[si, sv] for si, sv, di, dv in sc.connections}
    calls = []
    for kind, name, _type, names in master.calls:
        vrs = [sc.instances[name].model.vars[n].vr for n in names]
        slots = np.array([master.slot[name, n] for n in names])
        src = None if kind == "get" else np.array([src_of[name, n] for n in names])
        calls.append((kind == "get", name, _type, vrs, slots, src))
    return adapters, calls


def run_adapters_direct(master):
    """The master's per-step calls made straight on the adapter objects, from Python.

    The same TableSlave subclasses the FMUs run, stepped with the master's gets, sets and
    doSteps in its order, with fresh lists as pythonfmu hands them over, but no pythonfmu
    C++ and no ctypes.  This path minus :func:`run_inprocess` is the adapters' own share of
    the FMI cost.  Returns (loop time in seconds, the values of every slot at every step:
    the master's RunResult columns)."""
    from cosim.sim.session import start_vector

    adapters, calls = _adapters(master)
    def fn(a, is_get, typ):      # the typed getter or setter (in_contact is a Boolean)
        return getattr(a, f"{'get' if is_get else 'set'}_{_KIND[typ]}")
    ops = [(is_get, fn(adapters[name], is_get, typ), vrs, idx, src)
           for is_get, name, typ, vrs, idx, src in calls]
    steps = [a.do_step for a in adapters.values()]
    sc = master.scenario
    h, N = sc.step_size, sc.n_steps
    V = start_vector(master)
    H = np.full((N + 1, master.n_slots), np.nan)
    t0 = CLOCK()
    for k in range(N + 1):
        for is_get, fn, vrs, idx, src in ops:
            if is_get:
                V[idx] = fn(list(vrs))
            else:                    # the inputs' slots hold what was set, as in the master
                V[idx] = u = V.take(src)
                fn(list(vrs), u.tolist())
        H[k] = V
        if k == N:
            break
        for step in steps:
            step(sc.start_time + k * h, h)
    return CLOCK() - t0, H


class _TypedRelay:
    """An adapter seen through the floor FMUs' Real-only calls: a Boolean or Integer batch of
    the master (in_contact) goes to the adapter's own typed getter or setter."""

    def __init__(self, adapter, types):
        self._a, self._types = adapter, types

    def _kind(self, vrs):
        return _KIND[self._types.get(vrs[0], "Real")] if vrs else "real"

    def get_real(self, vrs):
        kind = self._kind(vrs)
        if kind == "real":
            return self._a.get_real(vrs)
        return [float(v) for v in getattr(self._a, f"get_{kind}")(vrs)]

    def set_real(self, vrs, values):
        kind = self._kind(vrs)
        cast = {"real": float, "integer": int, "boolean": bool}[kind]
        getattr(self._a, f"set_{kind}")(vrs, [cast(v) for v in values])

    def do_step(self, current_time, step_size):
        return self._a.do_step(current_time, step_size)


class PythonfmuFloor:
    """Do-nothing pythonfmu FMUs (floor_fmu.py), one per scenario instance, stepped with the
    master's per-step calls through the loop's raw entry points (cosim.fmu.fmi.raw_call).

    :meth:`time_per_step`: the calls alone, pythonfmu's floor.  :meth:`run_relayed`: the
    calls relayed to fresh adapter objects, the direct path with pythonfmu in between.
    Built once into a temporary directory (pythonfmu, ~1 s)."""

    def __init__(self, master):
        import ctypes
        import gc
        import tempfile

        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from pythonfmu import FmuBuilder

        from benchmarks.floor_fmu import N_VALUES
        from cosim.fmu import fmi

        self._master = master
        self._tmp = tempfile.TemporaryDirectory(prefix="rifi_floor_")
        fmu = FmuBuilder.build_FMU(Path(__file__).with_name("floor_fmu.py"), dest=self._tmp.name)
        md = read_model_description(fmu)
        where = extract(fmu, unzipdir=Path(self._tmp.name) / "x")
        self._fmus = {}
        for name in master.scenario.instances:
            f = FMU2Slave(guid=md.guid, unzipDirectory=where, instanceName=name,
                          modelIdentifier=md.coSimulation.modelIdentifier)
            f.instantiate()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.exitInitializationMode()
            self._fmus[name] = f
        # the Python objects behind the FMUs (same interpreter): where a relay is set
        self._slaves = {o.instance_name: o for o in gc.get_objects()
                        if type(o).__name__ == "FloorFMU" and o.instance_name in self._fmus}
        self._calls = []
        for kind, name, _type, names in master.calls:
            is_get, n = kind == "get", len(names)
            first = 0 if is_get else N_VALUES        # outputs first, then inputs
            f = self._fmus[name]
            fn = fmi.raw_call(f, "fmi2GetReal" if is_get else "fmi2SetReal", hold_gil=True)
            self._calls.append((is_get, name, fn, ctypes.c_void_p(f.component),
                                (ctypes.c_uint * n)(*range(first, first + n)),
                                ctypes.c_size_t(n), (ctypes.c_double * n)()))
        self._steps = [(fmi.raw_call(f, "fmi2DoStep", hold_gil=True), ctypes.c_void_p(f.component))
                       for f in self._fmus.values()]

    def time_per_step(self, n_steps):
        """Seconds per step of the master's FMI calls on do-nothing FMUs."""
        import ctypes
        h = self._master.scenario.step_size
        one, hh = ctypes.c_int(1), ctypes.c_double(h)
        ops = [(fn, c, vrs, n, buf) for _g, _name, fn, c, vrs, n, buf in self._calls]
        t0 = CLOCK()
        for k in range(n_steps):
            for fn, c, vrs, n, buf in ops:
                fn(c, vrs, n, buf)
            tk = ctypes.c_double(k * h)
            for fn, c in self._steps:
                fn(c, tk, hh, one)
        return (CLOCK() - t0) / n_steps

    def run_relayed(self):
        """The loop of :func:`run_adapters_direct`, each call made through these FMUs to a
        fresh adapter object.  Returns what it returns."""
        import ctypes

        from cosim.sim.session import start_vector

        adapters, calls = _adapters(self._master)
        types = {}
        for _g, name, typ, vrs, _i, _s in calls:
            types.setdefault(name, {}).update(dict.fromkeys(vrs, typ))
        for name, a in adapters.items():
            self._slaves[name].relay = _TypedRelay(a, types.get(name, {}))
        ops = []
        for (is_get, name, fn, c, _vrs, n, buf), (_g, _n, _t, vrs, idx, src) in zip(self._calls,
                                                                                 calls):
            ops.append((is_get, fn, c, (ctypes.c_uint * len(vrs))(*vrs), n, buf,
                        np.frombuffer(buf, dtype=np.float64), idx, src))
        sc = self._master.scenario
        h, N = sc.step_size, sc.n_steps
        one, hh = ctypes.c_int(1), ctypes.c_double(h)
        V = start_vector(self._master)
        H = np.full((N + 1, self._master.n_slots), np.nan)
        try:
            t0 = CLOCK()
            for k in range(N + 1):
                for is_get, fn, c, vrs, n, buf, view, idx, src in ops:
                    if is_get:
                        fn(c, vrs, n, buf)
                        V[idx] = view
                    else:
                        V.take(src, out=view)
                        V[idx] = view
                        fn(c, vrs, n, buf)
                H[k] = V
                if k == N:
                    break
                tk = ctypes.c_double(sc.start_time + k * h)
                for fn, c in self._steps:
                    fn(c, tk, hh, one)
            return CLOCK() - t0, H
        finally:
            for s in self._slaves.values():
                s.relay = None

    def close(self):
        from cosim.fmu import fmi
        for f in self._fmus.values():
            # before freeInstance, which closes the library: else pythonfmu 0.7.0 corrupts
            # the heap at exit (the instance keeps its own reference to the state until freed)
            fmi.drop_pythonfmu_state(f)
            f.terminate()
            f.freeInstance()
        self._fmus.clear()
        self._tmp.cleanup()


def _timed(fn):
    t = CLOCK()
    res = fn()
    return CLOCK() - t, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "dual_arm_motion.toml"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default="/tmp/rifi_bench.mcap")
    ap.add_argument("--profile", action="store_true", help="cProfile one MCAP run")
    ap.add_argument("--json", action="store_true",
                    help="print only the one JSON line of figures")
    args = ap.parse_args(argv)
    if args.json:                      # the report goes nowhere, the JSON line to stdout
        import contextlib
        import io
        with contextlib.redirect_stdout(io.StringIO()):
            figures = _main(args)
        print(json.dumps(figures))
        return 0
    _main(args)
    return 0


def _main(args):
    sc = Scenario.load(args.scenario)
    master = Master(sc)
    master_raw = Master(sc.with_values({"log.compression": "none"}))
    no_tf = [t.name for t in layout(sc)[0]] + ["/events"]     # every topic of the scenario but /tf
    master_no_tf = Master(sc.with_values({"log.topics": no_tf}))
    master.run(None)                           # warm-up: extraction, imports
    run_inprocess(sc)
    floor = PythonfmuFloor(master)
    try:
        rows = _rounds(args, sc, master, master_raw, master_no_tf, floor)
    finally:
        floor.close()
    figures = _report(args, sc, master, rows)
    figures.update(startup_split(args.scenario))
    print(json.dumps(figures))
    return figures


def _rounds(args, sc, master, master_raw, master_no_tf, floor):
    """Every path of the benchmark, side by side in each round: {figure: [seconds, ...]}."""
    rows = {k: [] for k in ("fmu_mcap_loop", "fmu_mcap_total", "fmu_raw_loop", "fmu_no_tf_loop",
                            "fmu_nolog_loop", "inproc", "cpu_fmu_mcap", "cpu_fmu_nolog",
                            "cpu_inproc", "reference", "floor", "direct", "relayed",
                            "fmu_mcap_proc_loop", "whole_process", "cpu_loop_mcap_proc",
                            "cpu_loop_nolog", "cpu_loop_mcap")}
    cpu = time.process_time
    for _ in range(max(args.repeat, 5)):
        # both paths side by side in each round; wall time and this process's CPU time
        # (the CPU time is what one core gives when the machine is shared)
        c0 = cpu()
        r = master.run(args.out)
        rows["cpu_fmu_mcap"].append(cpu() - c0)
        assert r.ok, r.message
        rows["fmu_mcap_loop"].append(r.loop_time)
        rows["cpu_loop_mcap"].append(r.loop_cpu_time)
        rows["fmu_mcap_total"].append(r.wall_time)
        r = master.run(args.out, log_process=True)          # the writer process (rifi run)
        assert r.ok, r.message
        rows["fmu_mcap_proc_loop"].append(r.loop_time)
        rows["cpu_loop_mcap_proc"].append(r.loop_cpu_time)
        rows["whole_process"].append(whole_process(args.scenario, args.out))
        r = master_raw.run(args.out)
        assert r.ok, r.message
        rows["fmu_raw_loop"].append(r.loop_time)
        r = master_no_tf.run(args.out)
        assert r.ok, r.message
        rows["fmu_no_tf_loop"].append(r.loop_time)
        c0 = cpu()
        r = master.run(None)
        rows["cpu_fmu_nolog"].append(cpu() - c0)
        rows["fmu_nolog_loop"].append(r.loop_time)
        rows["cpu_loop_nolog"].append(r.loop_cpu_time)
        c0 = cpu()
        dt, _ = _timed(lambda: run_inprocess(sc))
        rows["cpu_inproc"].append(cpu() - c0)
        rows["inproc"].append(dt)
        rows["reference"].append(machine_reference())
        rows["floor"].append(floor.time_per_step(sc.n_steps + 1))
        rows["direct"].append(run_adapters_direct(master)[0])
        rows["relayed"].append(floor.run_relayed()[0])
    return rows


def _report(args, sc, master, rows):
    """Print the per-step split of the rounds and return the figures (``--json``)."""
    d = _split(sc, rows)
    _print_split(args, sc, rows, d)
    figures = _figures(sc, rows, d)
    if args.profile:
        import cProfile
        import pstats
        pr = cProfile.Profile()
        pr.enable()
        master.run(args.out)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(20)
    return figures


def _split(sc, rows):
    """The medians of the rounds and the per-step split derived from them (s a step, this
    process's CPU time: the loops' CPU times from RunResult.loop_cpu_time, the in-process paths
    timed with CLOCK): F the FMI cost, L the log's, M the models', F_ad the adapters' own,
    F_py pythonfmu's, F0 its floor."""
    med = {k: statistics.median(v) for k, v in rows.items()}
    n = sc.n_steps + 1
    log_cost = med["cpu_loop_mcap"] - med["cpu_loop_nolog"]
    return {"med": med, "n": n, "sim": sc.stop_time - sc.start_time, "log_cost": log_cost,
            "F": (med["cpu_loop_nolog"] - med["inproc"]) / n, "L": log_cost / n, "M": med["inproc"] / n,
            "F0": med["floor"], "F_ad": (med["direct"] - med["inproc"]) / n,
            "F_py": (med["relayed"] - med["direct"]) / n,
            "ratio": med["cpu_loop_nolog"] / med["inproc"], "rtf_med": (sc.stop_time - sc.start_time)
            / med["fmu_mcap_loop"],
            "L_proc": (med["fmu_mcap_proc_loop"] - med["fmu_nolog_loop"]) / n,
            # the same in the simulating process's CPU time: what logging costs the loop itself,
            # whatever the other core (the writer, other work) does to the wall clock
            "L_cpu": (med["cpu_loop_mcap_proc"] - med["cpu_loop_nolog"]) / n,
            "L_cpu_in": (med["cpu_loop_mcap"] - med["cpu_loop_nolog"]) / n}


def _print_split(args, sc, rows, d):
    med, n, sim = d["med"], d["n"], d["sim"]
    F, L, M, F0, F_ad, F_py = d["F"], d["L"], d["M"], d["F0"], d["F_ad"], d["F_py"]
    print(f"scenario {Path(args.scenario).name}: {sim:g} s simulated, {n} points, "
          f"h = {sc.step_size} s, median of {len(rows['inproc'])} runs")
    print(f"  FMUs + MCAP   loop {med['fmu_mcap_loop']:.3f} s  -> real-time factor "
          f"{sim / med['fmu_mcap_loop']:.2f} (whole run incl. set-up {med['fmu_mcap_total']:.3f} s"
          f" -> {sim / med['fmu_mcap_total']:.2f})")
    rtf = sorted(sim / x for x in rows["fmu_mcap_loop"])
    print(f"                real-time factor over the rounds: {rtf[0]:.2f} to {rtf[-1]:.2f}")
    print(f"  FMUs + MCAP, uncompressed chunks: loop {med['fmu_raw_loop']:.3f} s -> "
          f"real-time factor {sim / med['fmu_raw_loop']:.2f}")
    print(f"  FMUs + MCAP, every topic but /tf: loop {med['fmu_no_tf_loop']:.3f} s -> "
          f"real-time factor {sim / med['fmu_no_tf_loop']:.2f}")
    print(f"  FMUs, no MCAP loop {med['fmu_nolog_loop']:.3f} s  -> {sim / med['fmu_nolog_loop']:.2f}x")
    print(f"  in-process         {med['inproc']:.3f} s CPU -> {sim / med['inproc']:.2f}x")
    print(f"  FMI overhead ratio (FMUs no MCAP / in-process, CPU time): {d['ratio']:.3f}")
    print(f"  the same ratio with the MCAP log on both paths, (FMUs + MCAP) / (in-process + "
          f"MCAP cost): {med['cpu_loop_mcap'] / (med['inproc'] + d['log_cost']):.3f}")
    print(f"  per step (CPU time): MCAP log in process {L * 1e6:.0f} us; FMI {F * 1e6:.0f} us; "
          f"models {M * 1e6:.0f} us")
    print(f"  where the FMI cost goes, per step: the adapters' own code {F_ad * 1e6:.0f} us "
          f"(adapter objects called from Python, minus in-process); pythonfmu "
          f"{F_py * 1e6:.0f} us (the same calls relayed through do-nothing pythonfmu FMUs, "
          f"minus that), of which {F0 * 1e6:.0f} us is its floor (the calls alone) and the "
          f"rest the same Python work running slower when pythonfmu's C++ calls it; the "
          f"master's loop and the rest {(F - F_ad - F_py) * 1e6:.0f} us")
    # both targets, as bounds on the model time M, with pythonfmu's share as the least FMI
    # cost no project code can remove
    h = sc.step_size
    lo, lo_py, hi, hi_py = 4 * F, 4 * F_py, h / 20 - F - L, h / 20 - F_py - L
    print(f"  what the targets need of the models M (now {M * 1e6:.0f} us): a ratio <= 1.25 "
          f"needs M >= 4 F = {lo * 1e6:.0f} us, 20x needs M <= h/20 - F - L = {hi * 1e6:.0f} us; "
          f"with nothing but pythonfmu's share left of F: M >= {lo_py * 1e6:.0f} us and "
          f"M <= {hi_py * 1e6:.0f} us ({'possible' if lo_py <= hi_py else 'impossible'})")
    print(f"  CPU time (whole runs): FMUs + MCAP {med['cpu_fmu_mcap']:.3f} s -> "
          f"{sim / med['cpu_fmu_mcap']:.2f}x real time; FMUs {med['cpu_fmu_nolog']:.3f} s; "
          f"in-process {med['cpu_inproc']:.3f} s; ratio {med['cpu_fmu_nolog'] / med['cpu_inproc']:.3f}")
    ref = sorted(rows["reference"])
    print(f"  machine reference workload: median {med['reference'] * 1e3:.1f} ms "
          f"(rounds {ref[0] * 1e3:.1f} to {ref[-1] * 1e3:.1f} ms; the same work on a quiet "
          f"machine sets the scale: a slower reference means a loaded host)")
    verdict = {True: "met", False: "NOT met"}
    print(f"  targets: real-time factor with MCAP >= 20: {verdict[d['rtf_med'] >= 20]} "
          f"({d['rtf_med']:.2f}); FMI overhead ratio <= 1.25: {verdict[d['ratio'] <= 1.25]} "
          f"({d['ratio']:.3f})")
    print(f"  the MCAP log in a writer process (rifi run): loop {med['fmu_mcap_proc_loop']:.3f} s "
          f"-> {sim / med['fmu_mcap_proc_loop']:.2f}x; its cost in the loop {d['L_proc'] * 1e6:.0f} us "
          f"a step (in process: {L * 1e6:.0f} us); in the loop's CPU time {d['L_cpu'] * 1e6:.1f} us "
          f"a step (in process: {d['L_cpu_in'] * 1e6:.1f} us)")
    print(f"  whole process `rifi run {Path(args.scenario).name} -o X.mcap`: "
          f"{med['whole_process']:.2f} s")


def _figures(sc, rows, d):
    """The figures of ``--json``: the medians' split, then the same from each path's fastest
    round (additive noise, other work on the host or a VM's stolen time, only ever slows a
    round, so the minimum is the steadier estimate on a shared machine)."""
    med, n, M, F, F_py = d["med"], d["n"], d["M"], d["F"], d["F_py"]
    ref_s = med["reference"]
    total = med["cpu_loop_mcap_proc"] / n
    figures = {
        "reference_ms": ref_s * 1e3, "step_us_total": total * 1e6, "step_us_models": M * 1e6,
        "step_us_fmi_project": (F - F_py) * 1e6, "step_us_pythonfmu": F_py * 1e6,
        "step_us_log": d["L_cpu"] * 1e6, "step_us_log_wall": d["L_proc"] * 1e6,
        "step_us_log_in_process": d["L"] * 1e6, "step_us_log_in_process_cpu": d["L_cpu_in"] * 1e6,
        "total_over_reference": total / ref_s, "models_over_reference": M / ref_s,
        "rtf_fmu_mcap": d["sim"] / med["fmu_mcap_proc_loop"],
        "rtf_fmu_mcap_in_process": d["rtf_med"], "whole_process_s": med["whole_process"],
        "fmi_overhead_ratio": d["ratio"]}
    lo = {k: min(v) for k, v in rows.items()}
    m_lo, f_lo = lo["inproc"] / n, (lo["cpu_loop_nolog"] - lo["inproc"]) / n
    f_py_lo = (lo["relayed"] - lo["direct"]) / n
    figures.update({
        "min_reference_ms": lo["reference"] * 1e3, "min_step_us_models": m_lo * 1e6,
        "min_step_us_fmi_project": (f_lo - f_py_lo) * 1e6, "min_step_us_pythonfmu": f_py_lo * 1e6,
        "min_step_us_log": (lo["cpu_loop_mcap_proc"] - lo["cpu_loop_nolog"]) / n * 1e6,
        "min_total_over_reference": lo["cpu_loop_mcap_proc"] / n / lo["reference"],
        "min_models_over_reference": m_lo / lo["reference"], "min_whole_process_s": lo["whole_process"]})
    return figures


def whole_process(scenario, out):
    """Seconds of one `rifi run SCENARIO -o OUT --quiet` process, as a user waits for it."""
    import subprocess
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "cosim.cli", "run", scenario, "-o", out, "--quiet"],
                   cwd=ROOT, check=True)
    return time.perf_counter() - t


_SPLIT = """
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import cosim.cli as cli
from cosim.sim.master import Master
t1 = time.perf_counter()
sc = cli.load_scenario({scenario!r})
t2 = time.perf_counter()
theory = cli._theory_fn()(sc)
t3 = time.perf_counter()
m = Master(sc)
r = m.run({out!r}, theory=theory, history=False, log_process=True)
t4 = time.perf_counter()
print(json.dumps({{"startup_import_s": t1 - t0, "startup_scenario_s": t2 - t1,
                   "startup_theory_s": t3 - t2,
                   "startup_fmus_and_finish_s": t4 - t3 - r.loop_time,
                   "loop_s": r.loop_time}}))
"""


def startup_split(scenario):
    """Where a whole `rifi run` process's time goes, measured in a fresh process."""
    import subprocess
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    python_s = time.perf_counter() - t
    code = _SPLIT.format(root=str(ROOT), scenario=scenario, out="/tmp/rifi_bench_split.mcap")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    split = json.loads(out.strip().splitlines()[-1])
    split["startup_python_s"] = python_s
    print("  start-up of one process: " + ", ".join(f"{k} {v:.3f}" for k, v in split.items()))
    return split


if __name__ == "__main__":
    sys.exit(main())
