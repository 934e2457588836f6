"""Peak memory of a run against its length (issue 14): flat when only logging.

    python benchmarks/bench_memory.py [--scenario scenarios/dual_arm_motion.toml]
                                      [--short 2.5] [--long 400]

Each figure is the peak resident set (ru_maxrss) of one fresh `rifi run` process, measured by
a parent that starts nothing else, so the number is that process's alone:

* `rifi run` (no in-memory history, the MCAP log is the record) at the short and the long
  stop time: the two should be within a few MB;
* the same through the Python API with history=True (the RunResult keeps every point):
  grows with n_steps x values x 8 bytes, printed beside its prediction.

The reference workload of benchmarks/bench_cosim.py is timed in the same run and printed,
so wall times from different machines can be compared.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

_CHILD = """
import resource, subprocess, sys, time
t = time.perf_counter()
p = subprocess.run(sys.argv[1:], capture_output=True, text=True)
wall = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss   # KiB on Linux
print(p.returncode, peak, wall)
sys.stderr.write(p.stderr[-2000:])
"""

_API = """
import sys
sys.path.insert(0, {root!r})
from cosim.sim.master import Master
from cosim.scenario import Scenario
sc = Scenario.load({scenario!r}).with_values({{"stop_time": float(sys.argv[1])}})
m = Master(sc)
res = m.run(sys.argv[2], history=True)
print(m.n_slots, len(res.time), res.status, file=sys.stderr)
"""


def peak(cmd):
    """(exit status, peak RSS in MB, wall s) of one process running cmd."""
    out = subprocess.run([sys.executable, "-c", _CHILD, *cmd], capture_output=True, text=True,
                         check=True)
    rc, kib, wall = out.stdout.split()
    return int(rc), int(kib) / 1024, float(wall), out.stderr


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "dual_arm_motion.toml"))
    ap.add_argument("--short", type=float, default=2.5)
    ap.add_argument("--long", type=float, default=400.0)
    args = ap.parse_args(argv)
    from benchmarks.bench_cosim import machine_reference
    ref = sorted(machine_reference() for _ in range(5))[2]
    rifi = [sys.executable, "-m", "cosim.cli", "run", args.scenario, "--quiet"]
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        for label, t in (("short", args.short), ("long", args.long)):
            out = Path(d) / f"{label}.mcap"
            rows[f"rifi run, {t:g} s"] = peak(rifi + ["--set", f"stop_time={t}", "-o", str(out)])
            api = _API.format(root=str(ROOT), scenario=args.scenario)
            rows[f"API history=True, {t:g} s"] = peak([sys.executable, "-c", api, str(t),
                                                       str(Path(d) / f"api_{label}.mcap")])
    print(f"peak memory of one run, {Path(args.scenario).name} "
          f"(reference workload {ref * 1e3:.1f} ms)")
    for label, (rc, mb, wall, err) in rows.items():
        extra = ""
        if label.startswith("API") and err.split():
            slots, points, _ = err.split()[-3:]
            extra = (f"  (history {int(slots) * int(points) * 8 / 2 ** 20:.0f} MB, twice while "
                     "the RunResult copies its arrays out)")
        print(f"  {label:28s} {mb:8.1f} MB  {wall:7.1f} s  exit {rc}{extra}")
    s, l_ = rows[f"rifi run, {args.short:g} s"][1], rows[f"rifi run, {args.long:g} s"][1]
    print(f"  rifi run growth {args.short:g} s -> {args.long:g} s: {l_ - s:+.1f} MB")
    print(json.dumps({"bench": "memory", "reference_ms": ref * 1e3,
                      **{k: v[1] for k, v in rows.items()}}))


if __name__ == "__main__":
    main()
