"""The FMUs' modelDescription.xml, completed from each adapter's variable table at build time
(pythonfmu writes the variables; this adds what FMI hosts and rifi read besides). Imported by
TableSlave.to_xml only, so an FMU's start in a host never pays for it."""

from __future__ import annotations

import json
import os
from xml.etree.ElementTree import Element, SubElement

from fmus._layout import UNITS, layout_of
from fmus.errors import FmuError


def _fmt(v) -> str:
    """An XML attribute value; a float as the shortest text that reads back to the same
    double.  pythonfmu writes Real starts with 16 significant digits: 97.59999999999999 for
    97.6, and for deg2rad(-190) a text one ulp off; the starts are rewritten with this."""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        r = repr(v)
        return r[:-2] if r.endswith(".0") else r
    return str(v)


def complete_model_description(root: Element, cls, resources: str | None = None) -> Element:
    """Complete pythonfmu's modelDescription.xml from the variable table of ``cls``.

    Adds UnitDefinitions, unit/min/max on Real variables, ModelStructure/Outputs with their
    direct-feedthrough ``dependencies`` and a complete InitialUnknowns; sets a GUID derived
    from the bundled sources when the build left ``rifi_build.json`` in the resources.
    """
    lay = layout_of(cls)
    _set_header(root, cls, resources)
    _add_unit_definitions(root, cls, lay)
    _add_vendor_annotations(root, cls)
    _complete_variables(root, cls, lay)
    _set_model_structure(root, lay)
    return root


def _set_header(root: Element, cls, resources: str | None) -> None:
    """The root's attributes: the GUID of ``rifi_build.json`` in the resources (when the
    build left one), the description (the first line of the class docstring), author and
    version."""
    if resources:
        stamp = os.path.join(resources, "rifi_build.json")
        if os.path.exists(stamp):
            with open(stamp) as f:
                root.set("guid", "{%s}" % json.load(f)["guid"])
    root.set("description", (cls.__doc__ or cls.__name__).strip().splitlines()[0])
    root.set("author", "rifi")
    root.set("version", "0.1.0")


def _add_unit_definitions(root: Element, cls, lay) -> None:
    """UnitDefinitions of the units the Real variables use, right after <CoSimulation> (FMI
    2.0 schema order); FmuError for a unit that UNITS does not define.

    A Real whose table unit is "" has no single unit (e.g. ft_noise_std: N for forces, N.m
    for torques): it gets no unit attribute, and its description says which units apply."""
    used = sorted({u for vr, u in enumerate(lay.units) if lay.rows[vr].type == "Real" and u})
    units = Element("UnitDefinitions")
    for name in used:
        if name not in UNITS:
            raise FmuError(f"{cls.__name__}: unit {name} has no definition in UNITS")
        u = SubElement(units, "Unit", {"name": name})
        SubElement(u, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    pos = list(root).index(root.find("CoSimulation")) + 1
    root.insert(pos, units)


def _add_vendor_annotations(root: Element, cls) -> None:
    """VendorAnnotations/Tool "rifi" before ModelVariables: the class's VENDOR_ANNOTATION and
    ExclusiveMinimum, the variables whose minimum is exclusive (read back by
    cosim/fmu/info.py, which checks ranges before FMUs start); nothing when both are empty.
    FMI 2.0's Tool element holds one element: FmuError for two."""
    annotation = dict(cls.VENDOR_ANNOTATION or {})
    exclusive = [r.name for r in cls.VARIABLES if r.min_exclusive]
    if exclusive:
        annotation["ExclusiveMinimum"] = {"variables": " ".join(exclusive)}
    if len(annotation) > 1:
        raise FmuError(f"{cls.__name__}: the rifi Tool annotation can hold one element (FMI "
                       f"2.0 schema), got {sorted(annotation)}")
    if annotation:
        va = Element("VendorAnnotations")
        tool = SubElement(va, "Tool", {"name": "rifi"})
        for tag, attrib in annotation.items():
            SubElement(tool, tag, attrib)
        root.insert(list(root).index(root.find("ModelVariables")), va)


def _variable_annotations(cls) -> dict:
    """{variable name: (tag, attributes)} of the rifi annotation of single variables, written
    as the ScalarVariable's <Annotations><Tool name="rifi"><TAG .../></Tool></Annotations>:
    AllowedValues (``values``: the accepted strings, space-separated) of a String row with
    ``choices``, and the class's VARIABLE_ANNOTATIONS (e.g. a plant's Substeps).  Read back
    by cosim/fmu/info.py, which checks them before FMUs start."""
    out = {}
    for r in cls.VARIABLES:
        if not r.choices:
            continue
        if r.type != "String" or r.size or any(not isinstance(c, str) or not c
                                               or c.split() != [c] for c in r.choices):
            raise FmuError(f"{cls.__name__}: choices of {r.name} must be strings without "
                           f"spaces of a scalar String variable, got {r.choices!r}")
        if r.start not in r.choices:
            raise FmuError(f"{cls.__name__}: the start {r.start!r} of {r.name} is not one of "
                           f"its choices {r.choices!r}")
        out[r.name] = ("AllowedValues", {"values": " ".join(r.choices)})
    for name, (tag, attrib) in (getattr(cls, "VARIABLE_ANNOTATIONS", None) or {}).items():
        if name in out or not any(r.name == name and not r.size for r in cls.VARIABLES):
            raise FmuError(f"{cls.__name__}: VARIABLE_ANNOTATIONS of {name}: not a scalar "
                           "variable of the table, or one annotated already")
        out[name] = (tag, dict(attrib))
    return out


def _complete_variables(root: Element, cls, lay) -> None:
    """Each ScalarVariable from its table row: unit, the shortest exact start of Real
    parameters and inputs, min/max, initial ("exact" for parameters, "calculated" for
    outputs, which lose their start); FmuError when ModelVariables is not in table order."""
    svs = root.find("ModelVariables").findall("ScalarVariable")
    annotated = _variable_annotations(cls)
    for vr, sv in enumerate(svs):
        row = lay.rows[vr]
        if sv.get("name") != lay.names[vr] or int(sv.get("valueReference")) != vr:
            raise FmuError(f"{cls.__name__}: ModelVariables out of table order at {sv.get('name')}")
        typ = sv[0]
        if row.type == "Real" and lay.units[vr]:
            typ.set("unit", lay.units[vr])
        if row.type == "Real" and row.causality in ("parameter", "input"):
            typ.set("start", _fmt(float(lay.starts[vr])))     # the shortest exact text
        if row.type in ("Real", "Integer"):
            if row.min is not None:
                typ.set("min", _fmt(row.min))
            if row.max is not None:
                typ.set("max", _fmt(row.max))
        if row.causality == "parameter":
            sv.set("initial", "exact")
            if "start" not in typ.attrib:
                typ.set("start", _fmt(lay.starts[vr]))
        elif row.causality == "output":
            sv.set("initial", "calculated")
            typ.attrib.pop("start", None)
        if lay.names[vr] in annotated:               # after the type element (FMI 2.0 order)
            tag, attrib = annotated[lay.names[vr]]
            tool = SubElement(SubElement(sv, "Annotations"), "Tool", {"name": "rifi"})
            SubElement(tool, tag, attrib)


def _output_dependencies(lay) -> dict:
    """{vr: sorted 1-based ModelVariables indices} of each output's direct-feedthrough
    inputs (the rows' ``depends``; an elementwise output element depends on the same element
    of each input)."""
    index_of = {}
    for vr, row in enumerate(lay.rows):
        index_of.setdefault(row.name, []).append(vr + 1)
    deps_of = {}
    for vr, row in enumerate(lay.rows):
        if row.causality != "output":
            continue
        deps = []
        for d in row.depends or ():
            if row.elementwise:
                k = vr - lay.where[row.name].start
                deps.append(index_of[d][k])
            else:
                deps.extend(index_of[d])
        deps_of[vr] = sorted(deps)
    return deps_of


def _set_model_structure(root: Element, lay) -> None:
    """ModelStructure rebuilt: Outputs with their dependencies and InitialUnknowns, the same
    outputs depending on those inputs plus the parameters (knowns with initial="exact").
    Indices are 1-based positions in ModelVariables (= vr + 1)."""
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    params = [vr + 1 for vr, r in enumerate(lay.rows) if r.causality == "parameter"]
    deps_of = _output_dependencies(lay)   # in vr order: the outputs' order
    if deps_of:
        node = SubElement(structure, "Outputs")
        for vr, deps in deps_of.items():
            SubElement(node, "Unknown", {"index": str(vr + 1),
                                         "dependencies": " ".join(map(str, deps))})
        node = SubElement(structure, "InitialUnknowns")
        for vr, deps in deps_of.items():
            SubElement(node, "Unknown", {"index": str(vr + 1),
                                         "dependencies": " ".join(map(str, sorted(deps + params)))})
