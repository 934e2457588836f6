"""What branching from a saved FMU state saves (cosim/sim/branch.py), and why not in reproduce.

    python benchmarks/bench_branch.py [--variants 6] [--repeat 3]

1. N variants of dual_arm_step that differ in an event at half the run (arm1.kappa set at
   t_b): wall time of run_branches against N runs from t = 0, medians side by side, and
   normalised by the reference workload timed in the same run.
2. `rifi reproduce`'s bisection probes differ in a start value (arm1.kappa from t = 0): the
   first point at which two probes' trajectories differ, i.e. the prefix they share.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.bench_cosim import machine_reference  # noqa: E402
from cosim.sim.branch import run_branches, variant  # noqa: E402
from cosim.sim.master import run  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    sc = Scenario.load(ROOT / "scenarios" / "dual_arm_step.toml").with_values({"stop_time": 2.0})
    at = 1.0
    variants = [{"arm1.kappa": float(k)} for k in np.linspace(0.8, 2.0, args.variants)]
    run(sc)                                               # warm-up: extraction, imports
    rows = {"branched": [], "from_t0": [], "reference": []}
    for _ in range(args.repeat):
        t = time.perf_counter()
        run_branches(sc, at, variants)
        rows["branched"].append(time.perf_counter() - t)
        t = time.perf_counter()
        for v in variants:
            run(variant(sc, at, v))
        rows["from_t0"].append(time.perf_counter() - t)
        rows["reference"].append(machine_reference())
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"{args.variants} variants of dual_arm_step (2 s), branch at t = {at} s, "
          f"median of {args.repeat} (reference workload {med['reference'] * 1e3:.1f} ms)")
    print(f"  from t = 0: {med['from_t0']:.2f} s ({med['from_t0'] / med['reference']:.0f} "
          f"references); branched: {med['branched']:.2f} s "
          f"({med['branched'] / med['reference']:.0f}); saved "
          f"{1 - med['branched'] / med['from_t0']:.0%} ("
          f"the prefix is half of the simulated time, and each variant but the first also "
          f"skips its FMUs' set-up)")
    single = Scenario.load(ROOT / "scenarios" / "single_arm_step.toml").with_values(
        {"stop_time": 0.3})
    a = run(single.with_values({"arm1.kappa": 0.9}))
    b = run(single.with_values({"arm1.kappa": 2.0}))
    w = np.abs(a["plant.wrench"] - b["plant.wrench"]).max(axis=1)
    first = int(np.argmax(w > 0))
    print(f"  reproduce's probes (kappa 0.9 vs 2.0 from t = 0): the trajectories differ from "
          f"point {first} (t = {a.time[first]:g} s, by {w[first]:.2g} N): no shared prefix, "
          f"branching saves nothing there")


if __name__ == "__main__":
    main()
