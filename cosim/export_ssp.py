"""`rifi export-ssp SCENARIO -o SYSTEM.ssp`: a scenario as an SSP 1.0 archive.

The archive holds the scenario's FMUs (``resources/<Model>.fmu``, one copy per model),
``SystemStructure.ssd`` with one Component per instance, one Connector per connected
scalar and one Connection per scalar connection (vector slices of the scenario expanded),
and one parameter set per instance (``resources/<instance>.ssv``) with the scenario's
parameter and input start values.  SSP 1.0 has no step size: it is, with the master
semantics (rifi's ``algorithm``) and what SSP 1.0 cannot express (timed events, stop
conditions, the log), an annotation ``org.rifi.cosim`` of the DefaultExperiment, and the
command prints them.

SSP says nothing of how a master orders the calls of one step.  rifi's runs are
Gauss-Seidel along the direct feedthrough (the paper's one-sample delay) by default; an SSP
tool that steps every FMU from the outputs of the previous point (Jacobi) adds one sample to
every loop, i.e. it runs the scenario's ``algorithm = "jacobi"`` variant.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

__all__ = ["export_ssp", "HELP", "configure", "main"]

HELP = "write the scenario as an SSP 1.0 archive (FMUs, SystemStructure.ssd, .ssv values)"

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _typed(parent, prefix, vtype, value=None):
    """<ssc:Real/> (connector) or <ssv:Real value=../> (parameter) for an FMI type."""
    tag = {"Enumeration": "Integer"}.get(vtype, vtype)
    el = ET.SubElement(parent, _q(prefix, tag))
    if value is not None:
        if vtype == "Boolean":
            el.set("value", "true" if value else "false")
        elif vtype == "Real":
            el.set("value", repr(float(value)))
        else:
            el.set("value", str(int(value)) if vtype in ("Integer", "Enumeration") else str(value))
    return el


def not_carried(sc) -> list[str]:
    """What of the scenario an SSP 1.0 archive cannot express (said by the command)."""
    out = []
    if sc.events:
        out.append(f"{len(sc.events)} timed event(s) (" + "; ".join(
            f"t = {e.t:g} s: {e.message}" for e in sc.events[:3]) + (" ..." if len(sc.events) > 3 else "") + ")")
    if sc.stops:
        out.append(f"{len(sc.stops)} stop condition(s) (" + ", ".join(s.key for s in sc.stops) + ")")
    out.append(f"the master's call order (algorithm = {sc.algorithm!r}; recorded as an annotation)")
    out.append("the MCAP log settings")
    return out


def _ssv(inst) -> bytes:
    root = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": inst.name})
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    for name, value in list(inst.parameters.items()) + list(inst.inputs.items()):
        var = inst.model.vars[name]
        if var.type == "Real" and not math.isfinite(float(value)):
            continue
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": name})
        _typed(p, "ssv", var.type, value)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def _ssd(sc, sources) -> bytes:
    name = sc.path.stem
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": name})
    if sc.description:
        system.set("description", sc.description)
    connected = {}
    for si, sv, di, dv in sc.connections:
        connected.setdefault(si, {})[sv] = "output"
        connected.setdefault(di, {})[dv] = "input"
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for iname, inst in sc.instances.items():
        comp = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": iname, "type": "application/x-fmu-sharedlibrary", "source": sources[iname]})
        cons = ET.SubElement(comp, _q("ssd", "Connectors"))
        for var_name, kind in sorted(connected.get(iname, {}).items(),
                                     key=lambda kv: inst.model.vars[kv[0]].vr):
            c = ET.SubElement(cons, _q("ssd", "Connector"), {"name": var_name, "kind": kind})
            _typed(c, "ssc", inst.model.vars[var_name].type)
        if inst.parameters or inst.inputs:
            binds = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            ET.SubElement(binds, _q("ssd", "ParameterBinding"),
                          {"source": f"resources/{iname}.ssv"})
    conns = ET.SubElement(system, _q("ssd", "Connections"))
    for si, sv, di, dv in sc.connections:
        ET.SubElement(conns, _q("ssd", "Connection"), {
            "startElement": si, "startConnector": sv, "endElement": di, "endConnector": dv})
    # SSP 1.0 has no step size of its own: it is the annotation of the default experiment
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"),
                        {"startTime": repr(sc.start_time), "stopTime": repr(sc.stop_time)})
    ann = ET.SubElement(ET.SubElement(exp, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        {"type": "org.rifi.cosim"})
    ET.SubElement(ann, "Master", {"algorithm": sc.algorithm, "stepSize": repr(sc.step_size),
                                  "notCarried": "; ".join(not_carried(sc))})
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def export_ssp(sc, out) -> Path:
    """Write ``sc`` as an SSP archive at ``out`` (atomically); return the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sources, fmus = {}, {}
    for iname, inst in sc.instances.items():
        arc = f"resources/{Path(inst.fmu).name}"
        if fmus.setdefault(arc, Path(inst.fmu)) != Path(inst.fmu):
            arc = f"resources/{iname}_{Path(inst.fmu).name}"      # same name, another file
            fmus[arc] = Path(inst.fmu)
        sources[iname] = arc
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", _ssd(sc, sources))
            for arc, path in fmus.items():
                z.write(path, arc, compress_type=zipfile.ZIP_STORED)   # already compressed
            for iname, inst in sc.instances.items():
                if inst.parameters or inst.inputs:
                    z.writestr(f"resources/{iname}.ssv", _ssv(inst))
        os.replace(tmp, out)
    except BaseException:
        os.unlink(tmp)
        raise
    return out


def configure(p) -> None:
    from .cli import _add_set
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("-o", "--output", required=True, metavar="SYSTEM.ssp", help="archive to write")
    _add_set(p)


def main(args) -> int:
    from .cli import load_scenario
    sc = load_scenario(args.scenario, args.set)
    from .master import schedule
    schedule(sc)                       # an algebraic loop is refused here too
    if Path(args.output).suffix.lower() != ".ssp":
        print(f"rifi export-ssp: -o {args.output}: expected a file name ending in .ssp",
              file=sys.stderr)
        return 2
    out = export_ssp(sc, args.output)
    n = len(sc.connections)
    print(f"{out}: {len(sc.instances)} components, {n} scalar connections, "
          f"step {sc.step_size:g} s, {sc.start_time:g}..{sc.stop_time:g} s")
    print("not carried by SSP 1.0 (a tool running the archive does without them):")
    for line in not_carried(sc):
        print(f"  - {line}")
    if sc.algorithm != "jacobi":
        print("  note: this scenario runs Gauss-Seidel by feedthrough in rifi; an SSP tool "
              "stepping the FMUs Jacobi-style adds one sample to every loop (rifi's "
              "--set algorithm=jacobi is that run)")
    return 0
