"""Benchmark of the co-simulation master.

    python benchmarks/bench_cosim.py [--repeat 5] [--scenario scenarios/dual_arm_motion.toml] [--json] [--no-studies]

Two figures, each the median of >= 5 rounds, all paths timed side by side in each round:

* real-time factor of the scenario through the FMUs with MCAP logging on
  (simulated time / wall time of the stepping loop, and of the whole run with set-up),
  with the scenario's compression (LZ4 by default), uncompressed (log.compression), and
  with every topic but /tf (log.topics);
* FMI overhead ratio: the same run through the FMUs (no MCAP) divided by the same models
  (controllers/, plant/) stepped in-process without FMI, computing the same outputs
  (diagnostics, link poses) the master reads.  Also printed: the same ratio with the MCAP
  log's cost on both paths, (FMUs + MCAP) / (in-process + MCAP cost per step measured
  through the FMUs), the share of a logged run that FMI costs.

One clock, one span: every loop is timed from its first sample to its last sample's outputs,
with everything made before the clock starts (the models built in-process, the FMUs
instantiated and initialised, the adapter objects made), in this process's CPU time (CLOCK;
the real-time factors are wall clock by definition). tests/test_bench_span.py checks that no
path counts its set-up.

The figures end the output as one JSON line (``--json``: only that line; the study benchmarks'
figures join it, see :func:`study_throughput`, unless ``--no-studies``). Each figure is
computed in each round from that round's loops alone (a difference of two paths is taken
within a round) and reported as the median over the rounds with ``<figure>_iqr``, its
interquartile range over them. ``step_us_models`` is the in-process loop, ``step_us_fmi`` the
FMU loop (no log) minus it, split into ``step_us_fmi_adapters`` (the adapter objects called
from Python), ``step_us_pythonfmu`` (the same calls relayed through do-nothing pythonfmu FMUs)
and ``step_us_master_rest``; ``step_us_fmi_project`` is FMI minus pythonfmu. ``step_us_log``:
the simulating process's CPU time in the loop with the log writer process minus without a
log (CPU time, not wall time: the writer runs on the other core, and a wall-clock difference
of two loops measures the machine's load as much as the log; ``step_us_log_wall`` is that
difference); ``step_us_writer``: the writer process's own CPU time a step (its last word,
RunResult.writer_cpu_time), its set-up and finish excluded (minus a one-step run's).
``step_us_simulator``: the simulating process's CPU time a step of a logged run (`rifi run`);
``step_us_total``: that plus the writer's, both processes.  The writer is forked by the log
writers' zygote (cosim/log/zygote.py); ``step_us_log_forked``, ``step_us_writer_forked`` and
``step_us_total_forked`` are the same with the writer forked from the simulating process
(RIFI_WRITER=fork), side by side: the copy-on-write page faults that costs both processes.
``*_over_reference`` divide by the reference workload timed at the start and end
of the same round.

The in-process reference path (:func:`run_inprocess`, benchmarks/cosim_paths.py with the
other timed paths) is the one place outside fmus/ that steps the library classes like the
master steps the FMUs: it is also the reference of the test that the master reproduces the
in-process closed loop. benchmarks/cosim_costs.py measures the log's encodings, --live and
the whole process's start-up; benchmarks/cosim_measure.py holds the clock, the reference
workload and the medians. This file is the command line: the rounds of the per-step split,
their figures and report, the study throughput, the JSON line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path
from unittest.mock import patch

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# The timed paths first: they import the in-process models before any FMU is loaded (a
# pythonfmu FMU puts its bundled copies of controllers/, plant/ and fmus/ on sys.path, and
# whichever is imported first is the one sys.modules keeps).
from benchmarks.cosim_paths import (PythonfmuFloor, path_times, run_adapters_direct,  # noqa: E402
                                    run_inprocess)
from benchmarks.cosim_costs import (encoding_costs, live_costs, startup_split,  # noqa: E402
                                    whole_process)
from benchmarks.cosim_measure import machine_reference, medians, quartiles  # noqa: E402
from cosim.sim.master import Master  # noqa: E402
from cosim.log.mcap import layout  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402

# run_inprocess, run_adapters_direct, PythonfmuFloor (tests/test_master.py,
# tests/test_reference_trajectories.py) and machine_reference (bench_sweep.py,
# bench_branch.py, bench_memory.py) are imported from here
__all__ = ["run_inprocess", "run_adapters_direct", "PythonfmuFloor", "machine_reference", "main"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "dual_arm_motion.toml"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default="/tmp/rifi_bench.mcap")
    ap.add_argument("--profile", action="store_true", help="cProfile one MCAP run")
    ap.add_argument("--json", action="store_true",
                    help="print only the one JSON line of figures")
    ap.add_argument("--no-studies", dest="studies", action="store_false",
                    help="without the study throughput of bench_sweep.py and bench_branch.py "
                         "(points per second; about a minute of the run)")
    args = ap.parse_args(argv)
    if args.json:                      # the report goes nowhere, the JSON line to stdout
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
    # one step with the writer process: its set-up and finish, taken off its CPU per step
    master_short = Master(sc.with_values({"stop_time": sc.start_time + sc.step_size}))
    master.run(None)                           # warm-up: extraction, imports
    master_short.run(None)
    run_inprocess(sc)
    floor = PythonfmuFloor(master)
    try:
        rows = _rounds(args, sc, master, master_raw, master_no_tf, master_short, floor)
    finally:
        floor.close()
    figures = _report(args, sc, master, rows)
    figures.update(startup_split(args.scenario, max(args.repeat, 5)))
    figures.update(encoding_costs(sc, max(args.repeat, 5)))      # log.encoding: protobuf, json
    figures.update(live_costs(sc, max(args.repeat, 5)))          # rifi run --live
    if args.studies:
        figures.update(study_throughput())
    print(json.dumps(figures))
    return figures


def _rounds(args, sc, master, master_raw, master_no_tf, master_short, floor):
    """Every path of the benchmark, side by side in each round, the reference workload timed
    at the start and at the end of each round: {measurement: [one value a round]} (seconds;
    'floor' a step)."""
    rows = {k: [] for k in ("fmu_mcap_loop", "fmu_mcap_total", "cpu_loop_mcap", "fmu_raw_loop",
                            "fmu_no_tf_loop", "fmu_mcap_proc_loop", "cpu_loop_mcap_proc",
                            "writer_cpu", "writer_cpu_short", "cpu_loop_mcap_fork",
                            "writer_cpu_fork", "writer_cpu_fork_short", "whole_process",
                            "whole_process_cpu", "whole_process_forked",
                            "whole_process_cpu_forked",
                            "fmu_nolog_loop",
                            "cpu_loop_nolog", "inproc", "direct", "relayed", "floor",
                            "reference")}
    for _ in range(max(args.repeat, 5)):
        ref0 = machine_reference()
        r = master.run(args.out)                            # the log in this process
        assert r.ok, r.message
        rows["fmu_mcap_loop"].append(r.loop_time)
        rows["cpu_loop_mcap"].append(r.loop_cpu_time)
        rows["fmu_mcap_total"].append(r.wall_time)
        r = master.run(args.out, log_process=True)          # the writer process (rifi run)
        assert r.ok, r.message
        rows["writer_cpu"].append(r.writer_cpu_time)
        rows["fmu_mcap_proc_loop"].append(r.loop_time)
        rows["cpu_loop_mcap_proc"].append(r.loop_cpu_time)
        r = master_short.run(args.out, log_process=True)
        assert r.ok, r.message
        rows["writer_cpu_short"].append(r.writer_cpu_time)
        with patch.dict(os.environ, RIFI_WRITER="fork"):    # the writer forked from here
            r = master.run(args.out, log_process=True)
            assert r.ok, r.message
            rows["cpu_loop_mcap_fork"].append(r.loop_cpu_time)
            rows["writer_cpu_fork"].append(r.writer_cpu_time)
            r = master_short.run(args.out, log_process=True)
            assert r.ok, r.message
            rows["writer_cpu_fork_short"].append(r.writer_cpu_time)
        wall, cpu = whole_process(args.scenario, args.out)
        rows["whole_process"].append(wall)
        rows["whole_process_cpu"].append(cpu)
        wall, cpu = whole_process(args.scenario, args.out, dict(os.environ, RIFI_WRITER="fork"))
        rows["whole_process_forked"].append(wall)
        rows["whole_process_cpu_forked"].append(cpu)
        r = master_raw.run(args.out)
        assert r.ok, r.message
        rows["fmu_raw_loop"].append(r.loop_time)
        r = master_no_tf.run(args.out)
        assert r.ok, r.message
        rows["fmu_no_tf_loop"].append(r.loop_time)
        p = path_times(sc, master, floor)
        for key, row in (("fmu", "cpu_loop_nolog"), ("fmu_wall", "fmu_nolog_loop"),
                         ("inprocess", "inproc"), ("direct", "direct"), ("relayed", "relayed")):
            rows[row].append(p[key])
        rows["floor"].append(floor.time_per_step(sc.n_steps + 1))
        rows["reference"].append(0.5 * (ref0 + machine_reference()))
    return rows


def _report(args, sc, master, rows):
    """Print the per-step split of the rounds and return the figures (``--json``)."""
    per = _per_round(sc, rows)
    figures = {"rounds": len(per["reference_ms"]), **medians(per)}   # medians, _iqr
    _print_split(args, sc, rows, figures)
    if args.profile:
        import cProfile
        import pstats
        pr = cProfile.Profile()
        pr.enable()
        master.run(args.out)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(20)
    return figures


def _per_round(sc, rows):
    """Each figure of ``--json`` in each round, from that round's measurements alone (a
    difference of two paths is taken within a round, never across rounds): {figure: [...]}.
    The per-step figures in microseconds of this process's CPU time (CLOCK), the writer's in
    its own CPU time; ``*_over_reference`` each divided by the same round's reference."""
    n = sc.n_steps + 1
    n_short = 2                                   # the one-step run's points (t0 and t1)
    sim = sc.stop_time - sc.start_time
    per = {}
    for i in range(len(rows["reference"])):
        r = {k: v[i] for k, v in rows.items()}
        us = 1e6 / n
        M, F = r["inproc"] * us, (r["cpu_loop_nolog"] - r["inproc"]) * us
        F_ad, F_py = (r["direct"] - r["inproc"]) * us, (r["relayed"] - r["direct"]) * us
        writer = (r["writer_cpu"] - r["writer_cpu_short"]) / (n - n_short) * 1e6
        # forked from this process: a forked one-step run's set-up taken off
        writer_fork = (r["writer_cpu_fork"] - r["writer_cpu_fork_short"]) / (n - n_short) * 1e6
        simulator = r["cpu_loop_mcap_proc"] * us
        ref_us = r["reference"] * 1e6
        fig = {
            "reference_ms": r["reference"] * 1e3,
            "step_us_models": M, "step_us_fmi": F, "step_us_fmi_adapters": F_ad,
            "step_us_pythonfmu": F_py, "step_us_pythonfmu_floor": r["floor"] * 1e6,
            "step_us_fmi_project": F - F_py, "step_us_master_rest": F - F_ad - F_py,
            "step_us_log": (r["cpu_loop_mcap_proc"] - r["cpu_loop_nolog"]) * us,
            "step_us_log_wall": (r["fmu_mcap_proc_loop"] - r["fmu_nolog_loop"]) * us,
            "step_us_log_in_process": (r["cpu_loop_mcap"] - r["cpu_loop_nolog"]) * us,
            "step_us_writer": writer, "step_us_simulator": simulator,
            "step_us_total": simulator + writer,
            "step_us_log_forked": (r["cpu_loop_mcap_fork"] - r["cpu_loop_nolog"]) * us,
            "step_us_writer_forked": writer_fork,
            "step_us_total_forked": r["cpu_loop_mcap_fork"] * us + writer_fork,
            "models_over_reference": M / ref_us, "simulator_over_reference": simulator / ref_us,
            "total_over_reference": (simulator + writer) / ref_us,
            "rtf_fmu_mcap": sim / r["fmu_mcap_proc_loop"],
            "rtf_fmu_mcap_in_process": sim / r["fmu_mcap_loop"],
            "rtf_fmu_mcap_uncompressed": sim / r["fmu_raw_loop"],
            "rtf_fmu_mcap_no_tf": sim / r["fmu_no_tf_loop"],
            "rtf_fmu_nolog": sim / r["fmu_nolog_loop"],
            "rtf_fmu_mcap_whole_run": sim / r["fmu_mcap_total"],
            "fmi_overhead_ratio": r["cpu_loop_nolog"] / r["inproc"],
            "fmi_overhead_ratio_logged": r["cpu_loop_mcap"] / (
                r["inproc"] + r["cpu_loop_mcap"] - r["cpu_loop_nolog"]),
            "whole_process_s": r["whole_process"],
            "whole_process_cpu_s": r["whole_process_cpu"],
            "whole_process_s_forked": r["whole_process_forked"],
            "whole_process_cpu_s_forked": r["whole_process_cpu_forked"]}
        for k, v in fig.items():
            per.setdefault(k, []).append(v)
    return per


def _print_split(args, sc, rows, f):
    n, sim, h = sc.n_steps + 1, sc.stop_time - sc.start_time, sc.step_size

    def m(k, fmt=".1f"):                 # "median (IQR x)" of one figure
        return f"{f[k]:{fmt}} (IQR {f[k + '_iqr']:{fmt}})"

    print(f"scenario {Path(args.scenario).name}: {sim:g} s simulated, {n} points, h = {h} s; "
          f"{f['rounds']} rounds, each figure the median over them (IQR: the interquartile range)")
    print("  every loop timed from its first sample to its last, all set-up (models built, "
          "FMUs instantiated and initialised, adapters made) before the clock starts; the "
          "per-step split in this process's CPU time")
    print(f"  real-time factor (wall clock of the loop): FMUs + MCAP in a writer process (rifi "
          f"run) {m('rtf_fmu_mcap', '.2f')}; the log in this process "
          f"{m('rtf_fmu_mcap_in_process', '.2f')}; uncompressed chunks "
          f"{m('rtf_fmu_mcap_uncompressed', '.2f')}; every topic but /tf "
          f"{m('rtf_fmu_mcap_no_tf', '.2f')}; no log {m('rtf_fmu_nolog', '.2f')}; the whole "
          f"run with its set-up (log in this process) {m('rtf_fmu_mcap_whole_run', '.2f')}")
    print(f"  per step: models {m('step_us_models')} us (in-process); FMI {m('step_us_fmi')} us "
          f"(FMUs, no log, minus in-process); FMI overhead ratio {m('fmi_overhead_ratio', '.3f')}"
          f", with the log on both paths {m('fmi_overhead_ratio_logged', '.3f')}")
    print(f"  where the FMI cost goes, per step: the adapters' own code "
          f"{m('step_us_fmi_adapters')} us (adapter objects called from Python, minus "
          f"in-process); pythonfmu {m('step_us_pythonfmu')} us (the same calls relayed through "
          f"do-nothing pythonfmu FMUs, minus that), of which {m('step_us_pythonfmu_floor')} us "
          f"is its floor (the calls alone); the master's loop and the rest "
          f"{m('step_us_master_rest')} us; the project's share (FMI minus pythonfmu) "
          f"{m('step_us_fmi_project')} us")
    print(f"  the log per step: in this process {m('step_us_log_in_process')} us; with the "
          f"writer process, in the simulating process {m('step_us_log')} us (wall clock "
          f"{m('step_us_log_wall')} us) and in the writer's own CPU {m('step_us_writer')} us "
          f"(its set-up and finish excluded: minus a one-step run's)")
    print(f"  CPU per step of a logged run (rifi run): the simulating process "
          f"{m('step_us_simulator')} us, with the writer process {m('step_us_total')} us")
    print(f"  the writer forked from the simulator instead of the zygote (RIFI_WRITER=fork, "
          f"the copy-on-write faults it costs): the log in the simulating process "
          f"{m('step_us_log_forked')} us, the writer {m('step_us_writer_forked')} us, both "
          f"processes {m('step_us_total_forked')} us a step")
    print(f"  machine reference workload {m('reference_ms', '.2f')} ms (timed at the start and "
          f"end of every round: a slower reference means a loaded host); over it: models "
          f"{m('models_over_reference', '.4f')}, simulating process "
          f"{m('simulator_over_reference', '.4f')}, both processes "
          f"{m('total_over_reference', '.4f')}")
    # both targets, as bounds on the model time M, with pythonfmu's share as the least FMI
    # cost no project code can remove
    M, F, F_py, L = (f[k] * 1e-6 for k in ("step_us_models", "step_us_fmi", "step_us_pythonfmu",
                                             "step_us_log"))
    lo, lo_py, hi, hi_py = 4 * F, 4 * F_py, h / 20 - F - L, h / 20 - F_py - L
    print(f"  what the targets need of the models M (now {M * 1e6:.0f} us): a ratio <= 1.25 "
          f"needs M >= 4 F = {lo * 1e6:.0f} us, 20x needs M <= h/20 - F - L = {hi * 1e6:.0f} us; "
          f"with nothing but pythonfmu's share left of F: M >= {lo_py * 1e6:.0f} us and "
          f"M <= {hi_py * 1e6:.0f} us ({'possible' if lo_py <= hi_py else 'impossible'})")

    def verdict(key, bound, below=True):   # from the median; "spread" when the IQR straddles
        q1, _, q3 = quartiles(_per_round(sc, rows)[key])
        ok = (f[key] <= bound) if below else (f[key] >= bound)
        whole = (q3 <= bound) if below else (q1 >= bound)
        return (f"{'met' if ok else 'NOT met'}{'' if ok == whole else ' (the IQR straddles it)'}"
                f" ({f[key]:.4g})")
    print(f"  targets (medians): real-time factor with MCAP >= 20: "
          f"{verdict('rtf_fmu_mcap', 20, below=False)}; FMI overhead ratio <= 1.25: "
          f"{verdict('fmi_overhead_ratio', 1.25)}; models / reference <= 0.012: "
          f"{verdict('models_over_reference', 0.012)}; simulating process / reference <= "
          f"0.020: {verdict('simulator_over_reference', 0.020)}; both processes / reference "
          f"<= 0.020: {verdict('total_over_reference', 0.020)}")
    print(f"  whole process `rifi run {Path(args.scenario).name} -o X.mcap`: "
          f"{m('whole_process_s', '.2f')} s, CPU of all its processes (the zygote and the "
          f"writer included) {m('whole_process_cpu_s', '.2f')} s; with the writer forked "
          f"from the simulator {m('whole_process_s_forked', '.2f')} s, CPU "
          f"{m('whole_process_cpu_s_forked', '.2f')} s")


def study_throughput(sweep_repeat=3, branch_repeat=3):
    """The study benchmarks' figures (benchmarks/bench_sweep.py: points per second of the
    40-point example sweep on --jobs 1, --jobs 2, --dask local:2 and in-process, and per
    reference workload; bench_branch.py: variants per second branched and from t = 0), each
    run in a fresh process with ``--json``, ``repeat`` rounds each: one dict of their figures
    (``sweep_*``, ``branch_*``, medians with their ``_iqr``)."""
    import subprocess
    out = {}
    for script, repeat in (("bench_sweep.py", sweep_repeat), ("bench_branch.py", branch_repeat)):
        res = subprocess.run([sys.executable, str(Path(__file__).with_name(script)), "--json",
                              "--repeat", str(repeat)], cwd=ROOT, capture_output=True,
                             text=True, check=True)
        out.update(json.loads(res.stdout.strip().splitlines()[-1]))
    print("  study throughput (points per second, start-up excluded; median (IQR) of the "
          "rounds): sweep " + ", ".join(
              f"{k[len('sweep_points_per_s_'):]} {out[k]:.2f} ({out[k + '_iqr']:.2f})"
              for k in out if k.startswith("sweep_points_per_s_") and not k.endswith("_iqr"))
          + f"; branch variants per second: branched {out['branch_variants_per_s_branched']:.2f}"
          f", from t = 0 {out['branch_variants_per_s_from_t0']:.2f}")
    return out


if __name__ == "__main__":
    sys.exit(main())
