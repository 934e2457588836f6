"""`rifi export-ssp SCENARIO -o SYSTEM.ssp`: a scenario as an SSP 1.0 archive.

The archive holds the scenario's FMUs (``resources/<Model>.fmu``, one copy per model),
``SystemStructure.ssd`` with one Component per instance, one Connector per connected
scalar and one Connection per scalar connection (vector slices of the scenario expanded),
and one parameter set per instance (``resources/<instance>.ssv``) with the scenario's
parameter and input start values.  SSP 1.0 has no step size: it is, with the master
semantics (rifi's ``algorithm``) and what SSP 1.0 cannot express (timed events, stop
conditions, the log), an annotation ``org.rifi.cosim`` of the DefaultExperiment, and the
command prints them.

Timed events travel beside the archive, as an OSP scenario file (``SYSTEM.scenario.json``,
OSP libcosim's format: ``{"events": [{"time", "model", "variable", "action": "override",
"value"}], "end"}``, times relative to the start), which libcosim's scenario manager loads
(``CosimExecution.load_scenario``).  An event at t_0 is a start value: it is written into
the instance's ``.ssv``.  Every event is carried: events set only unconnected inputs and
tunable parameters, and an override holds its value for the rest of the run as rifi's
event does.

SSP says nothing of how a master orders the calls of one step.  rifi's runs are
Gauss-Seidel along the direct feedthrough (the paper's one-sample delay) by default; an SSP
tool that steps every FMU from the outputs of the previous point (Jacobi) adds one sample to
every loop, i.e. it runs the scenario's ``algorithm = "jacobi"`` variant.
"""

from __future__ import annotations

import contextlib
import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

__all__ = ["export_ssp", "check_outputs", "osp_scenario", "scenario_path", "HELP", "configure", "main"]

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


def scenario_path(out) -> Path:
    """The OSP scenario file written beside the archive ``out`` (SYSTEM.scenario.json)."""
    return Path(out).with_suffix(".scenario.json")


def osp_scenario(sc) -> dict:
    """The scenario's timed events after t_0 as an OSP libcosim scenario (a dict for JSON).
    Every event is expressible: a scenario's events set only unconnected inputs and tunable
    parameters (its validation refuses the rest), which an override sets and holds."""
    events = []
    for ev in sc.events:
        if ev.k == 0:
            continue                         # a start value, in the .ssv
        for iname, n, v in ev.sets:
            var = sc.instances[iname].model.vars[n]
            value = (float(v) if var.type == "Real" else bool(v) if var.type == "Boolean"
                     else int(v) if var.type in ("Integer", "Enumeration") else str(v))
            events.append({"time": ev.k * sc.step_size, "model": iname, "variable": n,
                           "action": "override", "value": value})
    doc = {"description": f"rifi: the timed events of {sc.path.name} (times from the start, "
                          f"t_0 = {sc.start_time:g} s)",
           # libcosim's scenario manager resets every override once its scenario ends (at
           # "end", or without one at the step after the last event): one step past the stop
           # time, the values hold to the last point (and through a step taken there)
           "events": events, "end": sc.stop_time - sc.start_time + sc.step_size}
    return doc


def _start_events(sc, inst):
    """Values that events at t_0 give the instance: start values of the archive."""
    return {n: v for ev in sc.events if ev.k == 0 for i, n, v in ev.sets if i == inst.name}


def not_carried(sc) -> list[str]:
    """What of the scenario an SSP 1.0 archive with its OSP scenario file cannot express
    (said by the command)."""
    out = []
    if sc.stops:
        out.append(f"{len(sc.stops)} stop condition(s) (" + ", ".join(s.key for s in sc.stops) + ")")
    out.append(f"the master's call order (algorithm = {sc.algorithm!r}; recorded as an annotation)")
    out.append("the MCAP log settings")
    return out


def _ssv(inst, at_start=None) -> bytes:
    root = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": inst.name})
    params = ET.SubElement(root, _q("ssv", "Parameters"))
    values = {**inst.parameters, **inst.inputs, **(at_start or {})}
    for name, value in values.items():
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
        if inst.parameters or inst.inputs or _start_events(sc, inst):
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


def check_outputs(sc, out) -> Path:
    """The archive's path and its events file checked by cosim.output's rule (an SSP archive
    or a new file, never the scenario; an OSP scenario file of rifi or a new file), or
    OutputError; nothing is written."""
    from cosim.output import OSP_SCENARIO, SSP, check_file
    out = check_file(out, SSP, protect=[sc.path, *(i.fmu for i in sc.instances.values())])
    check_file(scenario_path(out), OSP_SCENARIO, protect=[sc.path])
    return out


def export_ssp(sc, out) -> Path:
    """Write ``sc`` as an SSP archive at ``out`` (atomically), and its timed events as the
    OSP scenario file :func:`scenario_path` beside it (when it has any after t_0); both are
    checked first (:func:`check_outputs`) and renamed into place only once both are written.
    Return the archive's path."""
    import json

    from cosim.output import OSP_SCENARIO, SSP, atomic
    out = check_outputs(sc, out)
    sources, fmus = {}, {}
    for iname, inst in sc.instances.items():
        arc = f"resources/{Path(inst.fmu).name}"
        if fmus.setdefault(arc, Path(inst.fmu)) != Path(inst.fmu):
            arc = f"resources/{iname}_{Path(inst.fmu).name}"      # same name, another file
            fmus[arc] = Path(inst.fmu)
        sources[iname] = arc
    doc = osp_scenario(sc)
    events = scenario_path(out)
    with contextlib.ExitStack() as both:     # the events file renamed first, then the archive
        tmp = both.enter_context(atomic(out, SSP, protect=[sc.path]))
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("SystemStructure.ssd", _ssd(sc, sources))
            for arc, path in fmus.items():
                z.write(path, arc, compress_type=zipfile.ZIP_STORED)   # already compressed
            for iname, inst in sc.instances.items():
                at_start = _start_events(sc, inst)
                if inst.parameters or inst.inputs or at_start:
                    z.writestr(f"resources/{iname}.ssv", _ssv(inst, at_start))
        if doc["events"]:
            tmp_events = both.enter_context(atomic(events, OSP_SCENARIO, protect=[sc.path]))
            tmp_events.write_text(json.dumps(doc, indent=1) + "\n")
    if not doc["events"] and events.exists():
        events.unlink()           # a stale file of an earlier export (ours: checked) would be wrong
    return out


def configure(p) -> None:
    from cosim.options import add_set
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("-o", "--output", required=True, metavar="SYSTEM.ssp", help="archive to write")
    add_set(p)


def main(args) -> int:
    from cosim.options import load_scenario
    sc = load_scenario(args.scenario, args.set)
    from cosim.schedule import schedule
    schedule(sc)                       # an algebraic loop is refused here too
    check_outputs(sc, args.output)      # OutputError (exit 2) before anything is written
    out = export_ssp(sc, args.output)
    n = len(sc.connections)
    print(f"{out}: {len(sc.instances)} components, {n} scalar connections, "
          f"step {sc.step_size:g} s, {sc.start_time:g}..{sc.stop_time:g} s")
    doc = osp_scenario(sc)
    if doc["events"]:
        print(f"{scenario_path(out)}: {len(doc['events'])} timed override(s) in OSP libcosim's "
              "scenario format (CosimExecution.load_scenario)")
    print("not carried (a tool running the archive does without them):")
    for line in not_carried(sc):
        print(f"  - {line}")
    if sc.algorithm != "jacobi":
        print("  note: this scenario runs Gauss-Seidel by feedthrough in rifi; an SSP tool "
              "stepping the FMUs Jacobi-style adds one sample to every loop (rifi's "
              "--set algorithm=jacobi is that run)")
    return 0
