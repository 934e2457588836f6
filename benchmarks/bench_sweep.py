"""Benchmark of ``rifi sweep``'s executors.

    python benchmarks/bench_sweep.py [--sweep scenarios/sweep_kappa_stiffness.toml] [--repeat 1]

The same sweep (default: the 40-point example) on --jobs 1, --jobs 2 and --dask local:2, side
by side in one process, and the same points run one after the other in this process through
cosim.studies.sweep.run_point with warm FMUs (no executor: the floor).  Printed per executor:

* start-up: constructor to workers ready (pool spawned / cluster up), s;
* points/s of the sweep (start-up excluded) and with start-up, and that figure normalised by
  the machine reference of benchmarks/bench_cosim.py (points per reference workload, timed
  before and after each executor: it shows how fast the shared machine ran meanwhile);
* scaling efficiency: points/s / (workers x points/s of --jobs 1);
* overhead per point against the warm in-process floor (1/rate - 1/floor, per worker);
* FMU loading: FMU folders extracted and FMU2Slave objects made per worker process after all
  its points (2 and 2 for the single-arm scenario: loaded once, reused), and the first point's
  time on each worker against its later ones (what a per-point reload would cost each time).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "benchmarks"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from bench_cosim import machine_reference  # noqa: E402  (the project's reference workload)

from cosim.studies.executor import DaskExecutor, ProcessExecutor  # noqa: E402
from cosim.studies.sweep import run_point, run_sweep  # noqa: E402
from cosim.studies.sweep_spec import load_sweep  # noqa: E402

EXECUTORS = (("--jobs 1", lambda: ProcessExecutor(1)), ("--jobs 2", lambda: ProcessExecutor(2)),
             ("--dask local:2", lambda: DaskExecutor("local:2")))


def _reference():
    return statistics.median(machine_reference() for _ in range(3))


def bench_executor(spec, make, workdir):
    ref0 = _reference()
    t = time.perf_counter()
    ex = make()
    startup = time.perf_counter() - t
    try:
        res = run_sweep(spec, workdir, ex, progress=False)
    finally:
        t1 = time.perf_counter()
        ex.close()
        shutdown = time.perf_counter() - t1
    ref = statistics.median([ref0, _reference()])
    wall = res.meta["wall_time"]
    n = len(res.rows)
    per_worker = {}
    for r in res.rows:
        per_worker.setdefault(r["worker"], []).append(r["wall_time"])
    first = [v[0] for v in per_worker.values()]
    later = [x for v in per_worker.values() for x in v[1:]]
    return {"n": n, "workers": ex.n_workers if ex.kind == "jobs" else len(per_worker),
            "startup": startup, "shutdown": shutdown, "wall": wall, "rate": n / wall,
            "rate_all": n / (wall + startup + shutdown), "ref": ref,
            "fmu": res.meta["workers"], "first": statistics.median(first),
            "later": statistics.median(later) if later else float("nan"),
            "failed": res.n_failed}


def bench_inprocess(spec):
    """The floor: run_point in this process, warm (the first point is the warm-up)."""
    tasks = [{"scenario": str(spec.scenario), "fixed": spec.fixed, "values": p,
              "metrics": list(spec.metrics) if spec.metrics else None, "bound": spec.bound,
              "mcap": None} for p in spec.points()]
    ref0 = _reference()
    run_point(tasks[0])
    t = time.perf_counter()
    for task in tasks:
        run_point(task)
    wall = time.perf_counter() - t
    return {"n": len(tasks), "wall": wall, "rate": len(tasks) / wall,
            "ref": statistics.median([ref0, _reference()])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default=str(ROOT / "scenarios" / "sweep_kappa_stiffness.toml"))
    args = ap.parse_args(argv)
    spec = load_sweep(args.sweep)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, make) in enumerate(EXECUTORS):
            rows[name] = bench_executor(spec, make, Path(tmp) / f"e{i}")
    floor = bench_inprocess(spec)
    n = floor["n"]
    print(f"sweep {Path(args.sweep).name}: {n} points of {spec.scenario.name}; machine reference "
          f"(bench_cosim.machine_reference) {floor['ref'] * 1e3:.0f} ms in-process")
    print(f"{'executor':<16}{'start-up s':>11}{'stop s':>8}{'sweep s':>9}{'points/s':>10}"
          f"{'incl. start':>12}{'pts/ref':>9}{'efficiency':>11}{'overhead/pt':>13}")
    base = rows["--jobs 1"]["rate"]
    for name, r in rows.items():
        eff = r["rate"] / (r["workers"] * base)
        over = r["workers"] / r["rate"] - 1.0 / floor["rate"]
        print(f"{name:<16}{r['startup']:>11.2f}{r['shutdown']:>8.2f}{r['wall']:>9.2f}"
              f"{r['rate']:>10.2f}{r['rate_all']:>12.2f}{r['rate'] * r['ref']:>9.3f}"
              f"{eff:>11.2f}{over * 1e3:>10.0f} ms")
    print(f"{'in-process warm':<16}{'':>11}{'':>8}{floor['wall']:>9.2f}{floor['rate']:>10.2f}"
          f"{'':>12}{floor['rate'] * floor['ref']:>9.3f}{'':>11}{0:>10.0f} ms")
    print("FMU loading per worker process (after all its points):")
    for name, r in rows.items():
        w = ", ".join(f"{v['points']} points / {v.get('fmu_extractions')} extracted / "
                      f"{v.get('fmu_slaves')} FMU2Slave" for v in r["fmu"].values())
        print(f"  {name:<16}{w}; first point on a worker {r['first']:.2f} s, later points "
              f"{r['later']:.2f} s (median)")
    bad = {k: r["failed"] for k, r in rows.items() if r["failed"]}
    if bad:
        print(f"failed points: {bad}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
