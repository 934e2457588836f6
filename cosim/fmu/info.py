"""What rifi reads from an FMU file's modelDescription.xml (variables, ranges, vectors, direct
feedthrough, rifi's vendor annotations), cached per file version in the process and on disk
(cosim.fmu.cache)."""

from __future__ import annotations

import difflib
import functools
import re
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

__all__ = ["VarInfo", "ModelInfo", "model_info", "file_key", "start_value", "closest"]

_INDEXED = re.compile(r"^(?P<base>.+)\[(?P<i>\d+)\]$")
_REF = re.compile(r"^(?P<base>[^\[\]]+)(\[(?P<a>\d+)(:(?P<b>\d+))?\])?$")


@dataclass(frozen=True)
class VarInfo:
    """One FMI scalar variable as declared in modelDescription.xml."""
    name: str
    vr: int
    type: str            # Real | Integer | Boolean | String | Enumeration
    causality: str       # parameter | input | output | local | independent | calculatedParameter
    variability: str     # constant | fixed | tunable | discrete | continuous
    start: object
    min: float | None = None     # modelDescription min / max (inclusive) ...
    max: float | None = None
    min_exclusive: bool = False  # ... min exclusive: rifi's <ExclusiveMinimum> annotation

    def range_error(self, value):
        """None if value is inside [min, max], else what was expected ("a number >= 0")."""
        if self.min is not None and (value <= self.min if self.min_exclusive
                                     else value < self.min):
            return f"a number {'>' if self.min_exclusive else '>='} {self.min:g}"
        if self.max is not None and value > self.max:
            return f"a number <= {self.max:g}"
        return None


class ModelInfo:
    """What the master needs from one FMU's modelDescription.xml."""

    def __init__(self, path):
        self.path = Path(path)
        md = read_model_description(str(self.path), validate=False)
        if md.coSimulation is None:
            raise ValueError(f"{self.path}: not a co-simulation FMU")
        self.guid = md.guid
        self.version = md.version
        self.model_name = md.modelName
        self.model_identifier = md.coSimulation.modelIdentifier
        self.generation_tool = md.generationTool
        self.vars = {}
        exclusive = _annotation(self.path, "ExclusiveMinimum")
        exclusive = set((exclusive or {}).get("variables", "").split())
        for v in md.modelVariables:
            base = v.name.split("[")[0]
            self.vars[v.name] = VarInfo(v.name, v.valueReference, v.type, v.causality,
                                        v.variability, v.start, _float(v.min), _float(v.max),
                                        base in exclusive)
        # vectors: base name -> element names ordered by index name[1]..name[n]
        groups = {}
        for name in self.vars:
            m = _INDEXED.match(name)
            if m:
                groups.setdefault(m["base"], []).append((int(m["i"]), name))
        self.vectors = {b: [n for _, n in sorted(els)] for b, els in groups.items()}
        inputs = [n for n, v in self.vars.items() if v.causality == "input"]
        # direct feedthrough (ModelStructure/Outputs): a missing dependencies attribute
        # means "depends on all inputs" (FMI 2.0 section 2.2.8)
        self.feedthrough = {}
        for u in md.outputs:
            if u.dependencies is None:
                deps = list(inputs)
            else:
                deps = [d.name for d in u.dependencies if d.causality == "input"]
            self.feedthrough[u.variable.name] = deps
        for n, v in self.vars.items():
            if v.causality == "output" and n not in self.feedthrough:
                self.feedthrough[n] = list(inputs)
        ft = _annotation(self.path, "DirectFeedthrough")
        self.feedthrough_when = ((ft["parameter"], ft["whenEqual"])
                                 if ft and ft.get("parameter") and "whenEqual" in ft else None)

    def has_feedthrough(self, values):
        """False when the rifi vendor annotation says this instance has no direct feedthrough.

        ``<VendorAnnotations><Tool name="rifi"><DirectFeedthrough parameter="P"
        whenEqual="V"/></Tool></VendorAnnotations>``: the declared dependencies hold only
        while parameter P equals V (CommsDelay: delay_samples = 0); otherwise no output
        depends on an input.  values: the instance's scenario values (scalar name -> value).
        """
        if self.feedthrough_when is None:
            return True
        par, when = self.feedthrough_when
        var = self.vars.get(par)
        if var is None:
            return True
        v = values.get(par, start_value(var))
        return str(v).strip().lower() == when.strip().lower()

    def closest(self, ref):
        """The variable name nearest to an unknown ``ref`` (for 'did you mean'), or None."""
        m = _REF.match(ref)
        base = m["base"] if m else ref
        names = [n for n in self.vars if "[" not in n] + list(self.vectors)
        return closest(base, names)

    def expand(self, ref):
        """Scalar names for 'x', 'x[3]' or the inclusive 1-based slice 'x[2:4]'; None if unknown."""
        if ref in self.vars:
            return [ref]
        m = _REF.match(ref)
        if not m:
            return None
        base = m["base"]
        if base not in self.vectors:
            return None
        els = self.vectors[base]
        if m["a"] is None:
            return list(els)
        a = int(m["a"])
        b = int(m["b"]) if m["b"] is not None else a
        if not 1 <= a <= b <= len(els):
            return None
        return els[a - 1:b]


def closest(word, candidates):
    """The candidate nearest to a misspelt word (difflib's ratio >= 0.6), or None."""
    match = difflib.get_close_matches(str(word), [str(c) for c in candidates], n=1)
    return match[0] if match else None


def _annotation(path, tag):
    """The attributes of <VendorAnnotations><Tool name="rifi"><TAG .../> (a dict), or None."""
    import xml.etree.ElementTree as ET
    import zipfile
    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None
    for tool in root.findall("VendorAnnotations/Tool"):
        if tool.get("name") == "rifi":
            el = tool.find(tag)
            if el is not None:
                return dict(el.attrib)
    return None


def _float(text):
    return None if text is None else float(text)


_MODEL_CACHE = {}


def file_key(path):
    """(resolved path, mtime, size): identifies one version of an FMU file for the caches."""
    p = Path(path).resolve()
    st = p.stat()
    return (str(p), st.st_mtime_ns, st.st_size)


def model_info(path):
    """ModelInfo for an FMU file, cached per file version (file_key) in the process, and on
    disk (cosim.fmu.cache) by the file's content and this module's source, whose classes are
    pickled: parsing a modelDescription costs ~20 ms an FMU a process."""
    key = file_key(path)
    info = _MODEL_CACHE.get(key)
    if info is None:
        from cosim.fmu import cache as fmu_cache
        name = None
        if fmu_cache.root() is not None:
            name = fmu_cache.digest(key[0], key) + "-" + _source_digest()
            info = fmu_cache.load_pickle("model", name)
        if isinstance(info, ModelInfo):
            info.path = Path(key[0])
        else:
            info = ModelInfo(Path(key[0]))
            if name is not None:
                fmu_cache.store_pickle("model", name, info)
        _MODEL_CACHE[key] = info
    return info


@functools.cache
def _source_digest():
    import hashlib
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]


def start_value(var):
    """The start value of a variable as a Python value of its type (FMI defaults when absent)."""
    s = var.start
    if s is None:
        return {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}.get(var.type)
    if var.type == "Real":
        return float(s)
    if var.type in ("Integer", "Enumeration"):
        return int(s)
    if var.type == "Boolean":
        return s in (True, "true", "1", 1)
    return s
