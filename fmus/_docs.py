"""documentation/index.html of a built FMU, made from its modelDescription.xml (build_fmus.py).

The page says what the FMU is (the adapter's docstring), lists every variable with its unit,
causality, variability, start value and description (the descriptions carry the paper's
equation numbers), states the timing a host must respect, and how to load the FMU from a
host that is not Python.  Only the built XML and the adapter's source text are read: the
page cannot disagree with the FMU it ships in.
"""

from __future__ import annotations

import ast
import html
import re
import xml.etree.ElementTree as ET
from pathlib import Path

__all__ = ["index_html", "variable_rows"]

ROOT = Path(__file__).resolve().parent.parent

#: what every rifi FMU does at a communication point (the README's timing section)
TIMING = """\
At each communication point t_k = t_0 + k h the host sets this FMU's inputs, reads its
outputs, and calls fmi2DoStep(t_k, h).  An output that lists inputs among its
dependencies in ModelStructure is computed from the inputs set at t_k (direct
feedthrough); every other output depends on the state at t_k only.  A controller samples
its inputs at t_k and the torque it outputs then is held by the plant over [t_k, t_k+1):
that is the paper's one-sample delay (eqs. 27 and 31), and a host adds none of its own
only if it propagates along the connections in the order of these dependencies
(Gauss-Seidel by feedthrough).  A Jacobi host, which sets every input from the outputs of
the previous point, adds one more sample to every loop (the theory then predicts
kappa* = 1.0 instead of 0.5).  The step size must equal the controllers' sample_period
(default 5 ms)."""

LOADING = """\
binaries/linux64/{model}.so is rifi's loader: on the first fmi2Instantiate of a process it
uses the Python interpreter already running there (a Python host), or starts the one the
FMU was built for (resources/rifi_python.txt: executable = ...) in the host process.  To use
another environment set RIFI_PYTHON to its python executable before the host starts, e.g.

    env RIFI_PYTHON=/opt/venv/bin/python my_fmi_host {model}.fmu

That environment must be Python {version} and have {packages} (resources/requirements.txt).
Whatever is wrong (no such python, another version, a missing package) is reported through
the FMI logger and fmi2Instantiate returns NULL.  The host needs no LD_PRELOAD, PYTHONHOME or
PYTHONPATH; the loader ignores the latter two.  Python stays loaded until the process exits
(it is never finalised: numpy and pin do not survive that), so fmi2FreeInstance and unloading
the library are safe in any order.  Built FMUs of rifi never share code in one process: the
bundled packages live under a private name (resources/{package})."""


def _docstring(module: str) -> str:
    path = ROOT / (module.replace(".", "/") + ".py")
    return ast.get_docstring(ast.parse(path.read_text())) or ""


def variable_rows(md_xml: bytes) -> list[dict]:
    """One row per variable (a vector name[1..n] is one row) in value-reference order."""
    root = ET.fromstring(md_xml)
    rows, where = [], {}
    for sv in root.find("ModelVariables"):
        typ = sv[0]
        m = re.fullmatch(r"(.*)\[(\d+)\]", sv.get("name"))
        base = m.group(1) if m else sv.get("name")
        if base not in where:
            where[base] = len(rows)
            rows.append({"name": base, "type": typ.tag, "causality": sv.get("causality"),
                         "variability": sv.get("variability"), "description": sv.get("description", ""),
                         "units": [], "starts": [], "min": typ.get("min"), "max": typ.get("max"),
                         "size": 0, "vr": int(sv.get("valueReference"))})
        row = rows[where[base]]
        row["size"] += 1
        row["units"].append(typ.get("unit", ""))
        if typ.get("start") is not None:
            row["starts"].append(typ.get("start"))
    for row in rows:
        u = sorted(set(row["units"]), key=row["units"].index)
        row["unit"] = u[0] if len(u) == 1 else ", ".join(row["units"])
    return rows


def _start(row) -> str:
    s = row["starts"]
    if not s:
        return "(calculated)"
    if len(set(s)) == 1 and len(s) > 1:
        return f"{s[0]} (each)"
    return ", ".join(s)


def index_html(model: str, md_xml: bytes, module: str, python_version: str = "",
               packages: str = "", package: str = "") -> str:
    """The page for ``model``: the adapter ``module``'s docstring, the variables, timing, loading."""
    root = ET.fromstring(md_xml)
    e = html.escape
    rows = variable_rows(md_xml)
    head = ("<tr><th>vr</th><th>name</th><th>type</th><th>causality</th><th>variability</th>"
            "<th>unit</th><th>start</th><th>range</th><th>description</th></tr>")
    body = []
    for r in rows:
        name = r["name"] + (f"[1..{r['size']}]" if r["size"] > 1 else "")
        rng = "" if r["min"] is None and r["max"] is None else \
            f"[{r['min'] if r['min'] is not None else '-inf'}, {r['max'] if r['max'] is not None else 'inf'}]"
        body.append("<tr>" + "".join(f"<td>{e(str(x))}</td>" for x in (
            r["vr"], name, r["type"], r["causality"], r["variability"], r["unit"], _start(r), rng,
            r["description"])) + "</tr>")
    structure = []
    for u in root.find("ModelStructure/Outputs") or ():
        idx = int(u.get("index")) - 1
        deps = [int(d) - 1 for d in (u.get("dependencies") or "").split()]
        structure.append((idx, deps))
    svs = list(root.find("ModelVariables"))
    feed = sorted({re.sub(r"\[\d+\]$", "", svs[i].get("name")): None for i, d in structure if d})
    feed_txt = (", ".join(feed) + " depend on inputs at the same instant (direct feedthrough)"
                if feed else "no output depends on an input at the same instant")
    doc = _docstring(module)
    title, _, rest = doc.partition("\n")
    loading = LOADING.format(model=model, version=python_version or "3.x",
                             packages=packages or "the packages of resources/requirements.txt",
                             package=package or "rifi_<Model>_<build>")
    exp = root.find("DefaultExperiment")
    exp_txt = "" if exp is None else " ".join(f"{k} = {v}" for k, v in exp.attrib.items())
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(model)} (rifi)</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:2px 6px;font-size:90%;vertical-align:top}}pre{{background:#f4f4f4;padding:.5em}}</style>
</head><body>
<h1>{e(model)}</h1>
<p>{e(title)}</p>
<pre>{e(rest.strip())}</pre>
<p>FMI 2.0 co-simulation, GUID <code>{e(root.get('guid', ''))}</code>, generated by
{e(root.get('generationTool', ''))}; default experiment: {e(exp_txt or 'none')}.
Part of rifi: robust internal-force-based impedance control of coordinating manipulators
(equation numbers refer to the paper).</p>
<h2>Timing</h2>
<p>{e(feed_txt)}.</p>
<pre>{e(TIMING)}</pre>
<h2>Variables</h2>
<p>{len(svs)} scalar variables; a vector <code>name[1..n]</code> is the scalars
<code>name[1]</code> .. <code>name[n]</code> with consecutive value references from <code>vr</code>.</p>
<table>{head}
{chr(10).join(body)}
</table>
<h2>Loading it from a host that is not Python</h2>
<pre>{e(loading)}</pre>
</body></html>
"""
