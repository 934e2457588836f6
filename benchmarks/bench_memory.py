"""Peak memory of a run against its length: flat when only logging.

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

    python benchmarks/bench_memory.py --reload [--loads 200] [--executions 40]

measures instead the resident set of one host process that loads the FMUs again and again
: fmpy loading each of the four FMUs from a fresh extraction --loads times
(instantiate, 5 doSteps, terminate, free, unload, delete the folder), and OSP libcosim
running the dual_arm_step SSP --executions times (80 steps each), then the same loop with
three CommsDelay FMUs only and with three do-nothing C FMUs (libcosim's own share; the C FMU
is compiled on the spot). Each figure is VmRSS after gc.collect(), at a warm-up load and at
the last; the slope is MB per load.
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


_RELOAD = r"""
import gc, json, shutil, sys, tempfile


def rss():
    gc.collect()
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) / 1024 for l in f if l.startswith("VmRSS:"))


mode, n, warm = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
marks = {}
if mode == "fmpy":
    import fmpy
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    mds = {p: read_model_description(p) for p in sys.argv[4:]}
    for i in range(1, n + 1):
        for p, md in mds.items():
            d = str(fmpy.extract(p, tempfile.mkdtemp()))
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, instanceName="x",
                            modelIdentifier=md.coSimulation.modelIdentifier)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            for k in range(5):
                fmu.doStep(k * 0.005, 0.005)
            fmu.terminate()
            fmu.freeInstance()
            shutil.rmtree(d)
        if i in (1, warm, n):
            marks[i] = rss()
else:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    for i in range(1, n + 1):
        ex = CosimExecution.from_ssp_file(sys.argv[4], step_size=5_000_000)
        assert ex.step(80)
        del ex
        if i in (1, warm, n):
            marks[i] = rss()
print(json.dumps(marks))
"""

_TRIVIAL_C = r"""
#include <stdlib.h>
#include "fmi2Functions.h"
#define OK(name, ...) fmi2Status name(__VA_ARGS__) { return fmi2OK; }
#define NO(name, ...) fmi2Status name(__VA_ARGS__) { return fmi2Error; }
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String r,
    const fmi2CallbackFunctions *f, fmi2Boolean v, fmi2Boolean l) { return calloc(1, 16); }
void fmi2FreeInstance(fmi2Component c) { free(c); }
OK(fmi2SetDebugLogging, fmi2Component c, fmi2Boolean l, size_t n, const fmi2String s[])
OK(fmi2SetupExperiment, fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t, fmi2Boolean d,
   fmi2Real e)
OK(fmi2EnterInitializationMode, fmi2Component c)
OK(fmi2ExitInitializationMode, fmi2Component c)
OK(fmi2Terminate, fmi2Component c)
OK(fmi2Reset, fmi2Component c)
OK(fmi2DoStep, fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean p)
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) v[i] = ((double *)c)[0];
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    for (size_t i = 0; i < n; i++) ((double *)c)[0] = v[i];
    return fmi2OK;
}
NO(fmi2GetInteger, fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2Integer v[])
NO(fmi2GetBoolean, fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2Boolean v[])
NO(fmi2GetString, fmi2Component c, const fmi2ValueReference r[], size_t n, fmi2String v[])
NO(fmi2SetInteger, fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Integer v[])
NO(fmi2SetBoolean, fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2Boolean v[])
NO(fmi2SetString, fmi2Component c, const fmi2ValueReference r[], size_t n, const fmi2String v[])
NO(fmi2GetFMUstate, fmi2Component c, fmi2FMUstate *s)
NO(fmi2SetFMUstate, fmi2Component c, fmi2FMUstate s)
NO(fmi2FreeFMUstate, fmi2Component c, fmi2FMUstate *s)
NO(fmi2SerializedFMUstateSize, fmi2Component c, fmi2FMUstate s, size_t *n)
NO(fmi2SerializeFMUstate, fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
NO(fmi2DeSerializeFMUstate, fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
NO(fmi2GetDirectionalDerivative, fmi2Component c, const fmi2ValueReference u[], size_t nu,
   const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[])
NO(fmi2SetRealInputDerivatives, fmi2Component c, const fmi2ValueReference r[], size_t n,
   const fmi2Integer o[], const fmi2Real v[])
NO(fmi2GetRealOutputDerivatives, fmi2Component c, const fmi2ValueReference r[], size_t n,
   const fmi2Integer o[], fmi2Real v[])
NO(fmi2CancelStep, fmi2Component c)
NO(fmi2GetStatus, fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
NO(fmi2GetRealStatus, fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
NO(fmi2GetIntegerStatus, fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
NO(fmi2GetBooleanStatus, fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
NO(fmi2GetStringStatus, fmi2Component c, const fmi2StatusKind k, fmi2String *v)
"""

_TRIVIAL_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Trivial" guid="{6a1d7f3e-0000-4000-8000-000000000001}">
  <CoSimulation modelIdentifier="Trivial"/>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous"
                    initial="exact"><Real start="0.0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def _trivial_fmu(where: Path) -> Path:
    """A do-nothing FMI 2.0 co-simulation FMU in C (no Python): libcosim's own share."""
    import shutil as sh
    import zipfile
    import fmpy
    src = where / "trivial.c"
    src.write_text(_TRIVIAL_C)
    so = where / "Trivial.so"
    cc = sh.which("cc") or sh.which("gcc")
    subprocess.run([cc, "-shared", "-fPIC", "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(src), "-o", str(so)], check=True)
    fmu = where / "Trivial.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", _TRIVIAL_XML)
        z.write(so, "binaries/linux64/Trivial.so")
    return fmu


def _ssp(out: Path, components) -> Path:
    """An SSP archive of unconnected components [(name, fmu path)]."""
    import zipfile
    elements = "".join(f'<ssd:Component name="{n}" type="application/x-fmu-sharedlibrary" '
                       f'source="resources/{Path(f).name}"/>' for n, f in components)
    ssd = ('<?xml version="1.0" encoding="utf-8"?><ssd:SystemStructureDescription '
           'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
           'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" '
           f'name="s"><ssd:System name="s"><ssd:Elements>{elements}</ssd:Elements></ssd:System>'
           '</ssd:SystemStructureDescription>')
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for f in {f for _, f in components}:
            z.write(f, f"resources/{Path(f).name}")
    return out


def _reload_rows(loads: int, executions: int) -> dict:
    """label -> (warm-up load, RSS there, last load, RSS there) of each reload loop."""
    import build_fmus
    paths = build_fmus.build_all(log=lambda *a: None)
    rows = {}

    def child(label, mode, n, warm, *args):
        out = subprocess.run([sys.executable, "-c", _RELOAD, mode, str(n), str(warm), *args],
                             capture_output=True, text=True, cwd=str(ROOT))
        if out.returncode != 0:
            print(f"  {label}: failed\n{out.stderr[-1500:]}", file=sys.stderr)
            return
        marks = json.loads(out.stdout.strip().splitlines()[-1])
        rows[label] = (warm, marks[str(warm)], n, marks[str(n)])

    child(f"fmpy, 4 FMUs x {loads} fresh extractions", "fmpy", loads, min(50, loads),
          *[str(paths[m]) for m in ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant",
                                     "CommsDelay")])
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        print("  libcosimpy is not installed: no libcosim rows", file=sys.stderr)
        return rows
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        ssp = d / "dual_arm_step.ssp"
        subprocess.run([sys.executable, "-m", "cosim.cli", "export-ssp",
                        str(ROOT / "scenarios" / "dual_arm_step.toml"), "-o", str(ssp)],
                       check=True, capture_output=True, cwd=str(ROOT))
        warm = min(10, executions)
        child(f"libcosim, dual_arm_step x {executions}", "libcosim", executions, warm, str(ssp))
        delay = str(paths["CommsDelay"])
        child(f"libcosim, 3 CommsDelay x {executions}", "libcosim", executions, warm,
              str(_ssp(d / "delays.ssp", [(f"d{i}", delay) for i in range(3)])))
        trivial = str(_trivial_fmu(d))
        child(f"libcosim, 3 C FMUs x {executions}", "libcosim", executions, warm,
              str(_ssp(d / "trivial.ssp", [(f"t{i}", trivial) for i in range(3)])))
    return rows


def reload_main(loads: int, executions: int) -> None:
    rows = _reload_rows(loads, executions)
    print("resident set of one process loading the FMUs again and again (after gc.collect())")
    for label, (w, a, n, b) in rows.items():
        print(f"  {label:40s} {a:7.1f} MB at {w:3d}, {b:7.1f} MB at {n:3d}: "
              f"{(b - a) / (n - w) * 1024 if n > w else 0.0:7.1f} kB a load")
    print(json.dumps({"bench": "memory-reload", **{k: (v[3] - v[1]) / max(1, v[2] - v[0])
                                                    for k, v in rows.items()}}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "dual_arm_motion.toml"))
    ap.add_argument("--short", type=float, default=2.5)
    ap.add_argument("--long", type=float, default=400.0)
    ap.add_argument("--reload", action="store_true",
                    help="memory of one process loading the FMUs many times (fmpy, libcosim)")
    ap.add_argument("--loads", type=int, default=200)
    ap.add_argument("--executions", type=int, default=40)
    args = ap.parse_args(argv)
    if args.reload:
        reload_main(args.loads, args.executions)
        return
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
