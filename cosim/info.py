"""``rifi info FMU|SCENARIO``: the variables of an FMU, or of every instance of a scenario.

Like ``fmpy info``, but with the parameters, rifi's ranges (exclusive minima, the accepted
strings) and, for a scenario, the value each variable starts from there (the scenario's, with
``--set``, else the FMU's start).  Vectors are shown as one row ``name[n]``; ``--json`` gives
every scalar.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["describe_fmu", "describe_scenario", "HELP", "configure", "main"]

HELP = "the variables of an FMU or of every instance of a scenario (causality, type, unit, start, range)"

_ORDER = {"parameter": 0, "calculatedParameter": 1, "input": 2, "output": 3, "local": 4,
          "independent": 5}


def _scalars(path, values=None):
    """[{name, causality, type, variability, unit, start, min, max, choices, description}] of
    every scalar of the FMU at path, start from values(name) where given."""
    from fmpy import read_model_description

    from cosim.fmu.info import model_info, start_value
    mi = model_info(path)
    md = read_model_description(str(path), validate=False)
    out = []
    for v in md.modelVariables:
        vi = mi.vars[v.name]
        if v.causality == "output":
            start = None             # calculated: no start value
        else:
            start = values(v.name) if values is not None else start_value(vi)
        out.append({"name": v.name, "causality": v.causality, "type": v.type,
                    "variability": v.variability, "unit": v.unit or "", "start": start,
                    "min": vi.min, "min_exclusive": vi.min_exclusive, "max": vi.max,
                    "choices": list(vi.choices), "description": v.description or ""})
    return sorted(out, key=lambda r: _ORDER.get(r["causality"], 9))


def describe_fmu(path) -> dict:
    """The FMU's identity and its variables (JSON-ready)."""
    from cosim.fmu.info import model_info
    mi = model_info(path)
    return {"fmu": str(path), "model": mi.model_name, "guid": mi.guid, "version": mi.version,
            "generation_tool": mi.generation_tool, "binaries": list(mi.binaries),
            "variables": _scalars(path)}


def describe_scenario(sc) -> dict:
    """Every instance of the scenario with its FMU's variables at the scenario's values."""
    out = {"scenario": str(sc.path), "step_size": sc.step_size, "start_time": sc.start_time,
           "stop_time": sc.stop_time, "algorithm": sc.algorithm, "instances": {}}
    for name, inst in sc.instances.items():
        def value(var, _n=name):
            return sc.value(f"{_n}.{var}")
        out["instances"][name] = {"fmu": str(inst.fmu), "model": inst.model.model_name,
                                  "variables": _scalars(inst.fmu, value)}
    return out


def _range(r):
    if r["choices"]:
        return " | ".join(r["choices"])
    lo, hi = r["min"], r["max"]
    if lo is None and hi is None:
        return ""
    left = "" if lo is None else f"{'>' if r['min_exclusive'] else '>='} {lo:g}"
    right = "" if hi is None else f"<= {hi:g}"
    return ", ".join(x for x in (left, right) if x)


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return repr(v) if isinstance(v, str) else str(v)


def _start_text(starts):
    if len(starts) > 1 and len(set(map(repr, starts))) == 1:
        return f"{_fmt(starts[0])} (all {len(starts)})"
    text = _fmt(starts[0] if len(starts) == 1 else starts)
    return text if len(text) <= 40 else text[:37] + "..."


def _rows(variables):
    """One row of text cells per scalar, or per vector name[1..n] of one causality."""
    rows, i = [], 0
    while i < len(variables):
        r = variables[i]
        base, _, idx = r["name"].partition("[")
        j = i + 1
        if idx == "1]":
            while (j < len(variables) and variables[j]["name"].partition("[")[0] == base
                   and variables[j]["causality"] == r["causality"]):
                j += 1
        group = variables[i:j]
        units = list(dict.fromkeys(g["unit"] for g in group))     # in element order
        name = f"{base}[{len(group)}]" if len(group) > 1 else r["name"]
        what = r["description"].split(" (")[0] if len(group) > 1 else r["description"]
        rows.append((name, r["causality"], r["type"], ", ".join(u or "-" for u in units),
                     "" if r["causality"] == "output" else _start_text([g["start"] for g in group]),
                     _range(r), what))
        i = j
    return rows


def _table(variables, w):
    """The variables as an aligned table, the description last."""
    head = ("name", "causality", "type", "unit", "start", "range", "description")
    rows = _rows(variables)
    width = [max(len(head[k]), *(len(r[k]) for r in rows)) for k in range(6)]
    for r in (head, *rows):
        w("  " + "  ".join(c.ljust(width[k]) for k, c in enumerate(r[:6])) + "  " + r[6])


def configure(p) -> None:
    from cosim.options import add_set
    p.add_argument("target", metavar="FMU|SCENARIO", help="an .fmu file, or a scenario TOML file")
    add_set(p)
    p.add_argument("--json", action="store_true", help="print JSON (every scalar)")


def main(args) -> int:
    from cosim.errors import ScenarioError
    target = Path(args.target)
    if target.suffix == ".fmu":
        if args.set:
            raise ScenarioError(target, "--set", "a scenario TOML to set values in (an FMU has "
                                "no scenario values)", " ".join(args.set))
        from cosim.fmu.info import FMUFileError
        if not target.is_file():
            raise ScenarioError(target, "FMU", "an existing .fmu file", str(target))
        try:
            data = describe_fmu(target)
        except FMUFileError as e:
            raise ScenarioError(target, "FMU", "an FMI 2.0 co-simulation FMU", str(e)) from None
        if args.json:
            print(json.dumps(data, indent=1, default=str))
            return 0
        print(f"{data['model']} ({target}), version {data['version']}, GUID {data['guid']}, "
              f"{data['generation_tool']}; binaries: {', '.join(data['binaries']) or 'none'}")
        _table(data["variables"], print)
        return 0
    from cosim.options import load_scenario
    sc = load_scenario(target, args.set)
    data = describe_scenario(sc)
    if args.json:
        print(json.dumps(data, indent=1, default=str))
        return 0
    print(f"{target}: {len(sc.instances)} instances, step {sc.step_size:g} s, "
          f"{sc.start_time:g}..{sc.stop_time:g} s, {sc.algorithm}")
    for name, inst in data["instances"].items():
        print(f"\n{name}: {inst['model']} ({Path(inst['fmu']).name})")
        _table(inst["variables"], print)
    sys.stdout.flush()
    return 0
