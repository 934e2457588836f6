"""What rifi reads from an FMU file's modelDescription.xml (variables, ranges, vectors, direct
feedthrough, rifi's vendor annotations: exclusive minima, the accepted strings, the cap on a
plant's sub-steps) and which platforms its zip has a binary for, cached per file version in
the process and on disk (cosim.fmu.cache)."""

from __future__ import annotations

import difflib
import functools
import re
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

__all__ = ["VarInfo", "ModelInfo", "model_info", "file_key", "start_value", "closest",
           "INTEGER_MIN", "INTEGER_MAX", "FMUFileError"]

#: the range of an FMI 2.0 Integer (fmi2Integer is a C int, 32 bits on every FMI platform)
INTEGER_MIN, INTEGER_MAX = -2 ** 31, 2 ** 31 - 1


#: the largest modelDescription.xml read (bytes): rifi's are 0.1-0.4 MB; a zip whose entry
#: unpacks to more is refused before it is unpacked
MAX_DESCRIPTION_BYTES = 64 * 2 ** 20


class FMUFileError(ValueError):
    """An FMU file rifi cannot use (not a zip, no modelDescription.xml, not FMI 2.0
    co-simulation, unreadable): the message says what is wrong, without the path."""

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
    choices: tuple = ()          # String: the accepted values (rifi's <AllowedValues>); () any

    def range_error(self, value):
        """None if value is inside [min, max] (an Integer also in the FMI Integer's 32-bit
        range), else what was expected ("a number >= 0")."""
        if self.type in ("Integer", "Enumeration") and not INTEGER_MIN <= value <= INTEGER_MAX:
            return (f"an integer from {INTEGER_MIN} to {INTEGER_MAX} (the FMI Integer's "
                    "32-bit range)")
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
        names, tool, annotated = _inspect_zip(self.path)
        try:
            md = read_model_description(str(self.path), validate=False)
        except Exception as e:   # noqa: BLE001 - fmpy raises many kinds on a bad description
            raise FMUFileError(f"modelDescription.xml is not an FMI 2.0 model description "
                               f"({type(e).__name__}: {e})") from None
        if md.fmiVersion != "2.0":
            raise FMUFileError(f"FMI version {md.fmiVersion} (rifi runs FMI 2.0)")
        if md.coSimulation is None:
            raise FMUFileError("a model-exchange FMU (rifi runs co-simulation FMUs)")
        self.guid = md.guid
        self.version = md.version
        self.model_name = md.modelName
        self.model_identifier = md.coSimulation.modelIdentifier
        self.generation_tool = md.generationTool
        # binaries/<platform>/<modelIdentifier>.<ext>: the libraries a host loads
        ident = self.model_identifier
        self.binaries = tuple(sorted(
            n for n in names if n.startswith("binaries/") and n.count("/") == 2
            and n.rsplit("/", 1)[1].partition(".")[0] == ident
            and n.rsplit("/", 1)[1].partition(".")[2]))
        self.vars = {}
        exclusive = _annotation(tool, "ExclusiveMinimum")
        exclusive = set((exclusive or {}).get("variables", "").split())
        choices = {n: tuple(a.get("values", "").split()) for n, (tag, a) in annotated.items()
                   if tag == "AllowedValues"}
        for v in md.modelVariables:
            base = v.name.split("[")[0]
            self.vars[v.name] = VarInfo(v.name, v.valueReference, v.type, v.causality,
                                        v.variability, v.start, _float(v.min), _float(v.max),
                                        base in exclusive, choices.get(base, ()))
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
        ft = _annotation(tool, "DirectFeedthrough")
        self.feedthrough_when = ((ft["parameter"], ft["whenEqual"])
                                 if ft and ft.get("parameter") and "whenEqual" in ft else None)
        # <Substeps max="N" defaultAtMost="H"/> on a plant's parameter substep: a doStep(h)
        # takes ceil(h / substep) sub-steps (at least h / H with substep = 0), at most N
        self.substeps = None
        for n, (tag, a) in annotated.items():
            try:
                if tag == "Substeps" and n in self.vars:
                    self.substeps = (n, int(a["max"]), float(a["defaultAtMost"]))
            except (KeyError, ValueError):
                pass

    def binary_error(self):
        """None when the zip has this platform's binary (binaries/linux64/ID.so), else what
        is wrong: fmpy's 'Cannot find shared library' at instantiation, said beforehand."""
        from fmpy import platform, sharedLibraryExtension
        want = f"binaries/{platform}/{self.model_identifier}{sharedLibraryExtension}"
        if want in self.binaries:
            return None
        return (f"no {want} in the FMU (its binaries: "
                f"{', '.join(self.binaries) or 'none'})")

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


def _inspect_zip(path):
    """(the zip's member names, the <VendorAnnotations><Tool name="rifi"> element or None,
    {variable name: (tag, attributes)} of the rifi annotations of single ScalarVariables:
    <Annotations><Tool name="rifi"><TAG .../>); FMUFileError when the file is not a zip
    holding a readable modelDescription.xml."""
    import xml.etree.ElementTree as ET
    import zipfile
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if "modelDescription.xml" not in names:
                raise FMUFileError("a zip without modelDescription.xml (not an FMU)")
            size = z.getinfo("modelDescription.xml").file_size
            if size > MAX_DESCRIPTION_BYTES:
                raise FMUFileError(f"a modelDescription.xml of {size} bytes (more than "
                                   f"{MAX_DESCRIPTION_BYTES}: not one rifi reads)")
            text = z.read("modelDescription.xml")
    except zipfile.BadZipFile:
        raise FMUFileError("not a zip file (an FMU is a zip archive)") from None
    except OSError as e:
        raise FMUFileError(f"unreadable: {e.strerror or e}") from None
    except (RuntimeError, NotImplementedError, EOFError, zipfile.LargeZipFile) as e:
        raise FMUFileError(f"an unreadable zip: {e}") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise FMUFileError(f"modelDescription.xml is not XML ({e})") from None
    annotated = {}
    for sv in root.findall("ModelVariables/ScalarVariable"):
        for tool in sv.findall("Annotations/Tool"):
            if tool.get("name") == "rifi" and len(tool):
                annotated[sv.get("name")] = (tool[0].tag, dict(tool[0].attrib))
    for tool in root.findall("VendorAnnotations/Tool"):
        if tool.get("name") == "rifi":
            return names, tool, annotated
    return names, None, annotated


def _annotation(tool, tag):
    """The attributes of <TAG .../> under rifi's Tool element (a dict), or None."""
    el = tool.find(tag) if tool is not None else None
    return dict(el.attrib) if el is not None else None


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
