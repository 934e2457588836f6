"""Scenario files (TOML): load, validate against the FMUs' modelDescription.xml, override.

A scenario names FMU instances, their parameter and input start values, the connections
between outputs and inputs, the step size, the stop time, timed events, stop conditions and
what to log.  Every validation error is a :class:`~cosim.errors.ScenarioError` naming the
file, the key path and what was expected.  See docs/scenarios.md
and :func:`Scenario.load`.
"""

from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import ScenarioError
from cosim.fmu.info import ModelInfo, VarInfo, file_key, model_info  # noqa: F401 - re-exported
from cosim.fmu.info import closest as _closest
from cosim.fmu.info import start_value as _start

__all__ = ["Scenario", "Instance", "ModelInfo", "Event", "Stop", "model_info",
           "parse_value", "default_fmu_dir", "ALGORITHMS"]

ALGORITHMS = ("feedthrough", "jacobi")
_TOP_KEYS = {"description", "step_size", "stop_time", "start_time", "algorithm", "fmu_dir",
             "instances", "connections", "events", "stop", "log"}
_INSTANCE_KEYS = {"fmu", "parameters", "inputs"}
_CONNECTION_KEYS = {"from", "to"}
_EVENT_KEYS = {"t", "set", "message"}
_STOP_KEYS = {"signal", "abs_max", "norm_max"}
_LOG_KEYS = {"mcap", "topics", "signals", "compression"}
LOG_COMPRESSIONS = ("lz4", "zstd", "none")


#: The divergence stop of a scenario with no ``[[stop]]`` key (``stop = []`` opts out): the
#: norm of the force of each plant's wrench sensor above DEFAULT_STOP_NORM newtons, the
#: limit the shipped scenarios use.  The paper's forces stay below 50 N; an unstable loop
#: held by torque saturation cycles at a few hundred.  Non-finite values always stop a run.
DEFAULT_STOP_NORM = 300.0
DEFAULT_STOPS = {"SurfaceContactPlant": ("wrench[1:3]",),
                 "DualArmObjectPlant": ("wrench1[1:3]", "wrench2[1:3]")}


#: the project's scenario files (scenarios/ beside cosim/)
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


def default_fmu_dir():
    """fmus/dist/ of the project (overridden by the RIFI_FMU_DIR environment variable)."""
    env = os.environ.get("RIFI_FMU_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "fmus" / "dist"


def parse_value(text):
    """A --set value: any TOML value ('0.9', '[20,0,0,0,0,0]', 'true', '"weld"'); else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


@dataclass
class Instance:
    """One FMU instance of a scenario with its scalar start values."""
    name: str
    fmu: Path
    model: ModelInfo
    parameters: dict = field(default_factory=dict)   # scalar name -> value
    inputs: dict = field(default_factory=dict)       # scalar name -> value


@dataclass(frozen=True)
class Event:
    """Set inputs or tunable parameters at communication point k (t = t0 + k h)."""
    t: float
    k: int
    sets: tuple          # ((instance, scalar name, value), ...)
    message: str
    key: str


@dataclass(frozen=True)
class Stop:
    """Divergence limit on an output: |x_i| > abs_max or ||x|| > norm_max -> diverged."""
    signal: str
    instance: str
    names: tuple
    kind: str            # abs_max | norm_max
    limit: float
    key: str


def _type_name(v):
    return type(v).__name__


class Scenario:
    """A validated scenario.  Build with :meth:`load`; derive variants with :meth:`with_values`."""

    def __init__(self, raw, path, text=None, overrides=None):
        self.path = Path(path)
        self.text = text if text is not None else ""
        self.raw = raw
        self.overrides = dict(overrides or {})   # key path -> 'INSTANCE.VARIABLE' overridden
        self._validate()

    # -- construction ------------------------------------------------------------------
    @classmethod
    def load(cls, path):
        """Read and validate a TOML scenario file."""
        path = Path(path)
        try:
            data = path.read_bytes()
        except OSError as e:
            raise ScenarioError(path, "<file>", "a readable TOML file", e.strerror or str(e)) \
                from None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            line = data[:e.start].count(b"\n") + 1
            raise ScenarioError(path, "<file>", "UTF-8 text (TOML)",
                                f"byte 0x{data[e.start]:02x} on line {line}") from None
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(path, "<file>", "valid TOML", str(e)) from None
        return cls(raw, path, text)

    def with_values(self, values):
        """A new Scenario with values overridden: {'arm1.kappa': 0.9, 'stop_time': 0.5, ...}.

        'INSTANCE.VARIABLE' goes to the instance's parameters or inputs according to the
        variable's causality; top-level keys (step_size, stop_time, start_time, algorithm)
        and the [log] keys ('log.compression', 'log.topics', ...) replace the scenario's own.
        """
        raw = copy.deepcopy(self.raw)
        overrides = dict(self.overrides)
        top = ("step_size", "stop_time", "start_time", "algorithm", "description")
        for key, value in values.items():
            if key in top:
                raw[key] = value
                overrides[key] = key
                continue
            if key.startswith("log."):
                if key[4:] not in _LOG_KEYS:
                    raise ScenarioError(self.path, f"--set {key}",
                                        f"one of the [log] keys {sorted(_LOG_KEYS)}", key[4:],
                                        _closest(key[4:], _LOG_KEYS))
                if not isinstance(raw.setdefault("log", {}), dict):
                    raise ScenarioError(self.path, "log", "a table", raw["log"])
                raw["log"][key[4:]] = value
                overrides[key] = key
                continue
            inst, _, var = key.partition(".")
            if not var:
                raise ScenarioError(self.path, f"--set {key}",
                                    f"INSTANCE.VARIABLE=VALUE or a top-level key {list(top)}",
                                    key, _closest(key, top))
            spec = raw.get("instances", {}).get(inst)
            if not isinstance(spec, dict):
                raise ScenarioError(self.path, f"--set {key}",
                                    f"an instance among {sorted(raw.get('instances', {}))}", inst,
                                    _closest(inst, raw.get("instances", {})))
            model = self._model_for(raw, inst, f"instances.{inst}.fmu")
            names = model.expand(var)
            if names is None:
                raise ScenarioError(self.path, f"--set {key}",
                                    f"a variable of {model.model_name}", var, model.closest(var))
            caus = model.vars[names[0]].causality
            table = "inputs" if caus == "input" else "parameters"
            spec.setdefault(table, {})[var] = value
            overrides[f"instances.{inst}.{table}.{var}"] = key
        return Scenario(raw, self.path, self.text, overrides)

    # -- validation --------------------------------------------------------------------
    def _err(self, key, expected, got=None, hint=None):
        ref = self.overrides.get(key)
        if ref is not None:
            key = f"{key} (override {ref})"
        return ScenarioError(self.path, key, expected, got, hint)

    def _check_keys(self, table, allowed, where):
        for k in table:
            if k not in allowed:
                raise self._err(f"{where}.{k}" if where else k,
                                f"one of the keys {sorted(allowed)}", "unknown key",
                                _closest(k, allowed))

    def _number(self, table, key, where, required=True, default=None, positive=False):
        if key not in table:
            if required:
                raise self._err(f"{where}{key}", "a number (required)", "missing")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self._err(f"{where}{key}", "a finite number", v)
        if positive and v <= 0:
            raise self._err(f"{where}{key}", "a number > 0", v)
        return float(v)

    def _fmu_dir(self, raw):
        d = raw.get("fmu_dir")
        if d is None:
            return default_fmu_dir()
        if not isinstance(d, str):
            raise self._err("fmu_dir", "a string (folder path)", d)
        return (self.path.parent / d).resolve()

    def _model_for(self, raw, inst, key):
        spec = raw["instances"][inst]
        ref = spec.get("fmu")
        if not isinstance(ref, str) or not ref:
            raise self._err(key, "a string: model name in fmu_dir or a path to an .fmu", ref)
        if ref.endswith(".fmu") or "/" in ref:
            p = (self.path.parent / ref).resolve()
        else:
            p = self._fmu_dir(raw) / f"{ref}.fmu"
        if not p.is_file():
            raise self._err(key, "an existing FMU file (run `rifi build`?)", str(p))
        try:
            return model_info(p)
        except Exception as e:  # unreadable zip or modelDescription
            raise self._err(key, "a readable FMI 2.0 co-simulation FMU", f"{p}: {e}") from None

    def _typed(self, var, value, key):
        """Check one scalar value against the FMI type of the variable."""
        t = var.type
        if t == "Real":
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            exp = "a number (Real)"
        elif t in ("Integer", "Enumeration"):
            ok = isinstance(value, int) and not isinstance(value, bool)
            exp = "an integer (Integer)"
        elif t == "Boolean":
            ok = isinstance(value, bool)
            exp = "true or false (Boolean)"
        else:
            ok = isinstance(value, str)
            exp = "a string (String)"
        if not ok:
            raise self._err(key, f"{exp} for {var.name}", value)
        if t == "Real" and not math.isfinite(value):
            raise self._err(key, f"a finite number for {var.name}", value)
        if t in ("Real", "Integer"):
            # the FMU's own min / max (modelDescription.xml), checked here so that a bad
            # value is named by file and key before any FMU starts
            bad = var.range_error(value)
            if bad:
                raise self._err(key, f"{bad} for {var.name} (the FMU's range)", value)
        return float(value) if t == "Real" else value

    def _scalars(self, model, ref, value, key):
        """Expand 'name' = value (array for a vector) into [(scalar name, value), ...]."""
        names = model.expand(ref)
        if names is None:
            raise self._err(key, f"a variable of {model.model_name}", ref, model.closest(ref))
        if len(names) == 1 and not isinstance(value, list):
            return [(names[0], self._typed(model.vars[names[0]], value, key))]
        if not isinstance(value, list) or len(value) != len(names):
            raise self._err(key, f"an array of {len(names)} values for {ref}", value)
        return [(n, self._typed(model.vars[n], v, f"{key}[{i + 1}]"))
                for i, (n, v) in enumerate(zip(names, value))]

    def _validate(self):
        raw = self.raw
        self._check_keys(raw, _TOP_KEYS, "")
        self.description = raw.get("description", "")
        if not isinstance(self.description, str):
            raise self._err("description", "a string", self.description)
        self.step_size = self._number(raw, "step_size", "", positive=True)
        self.start_time = self._number(raw, "start_time", "", required=False, default=0.0)
        if self.start_time < 0:    # MCAP log times are unsigned nanoseconds
            raise self._err("start_time", "a time >= 0 (MCAP log times are unsigned)",
                            self.start_time)
        self.stop_time = self._number(raw, "stop_time", "")
        if self.stop_time <= self.start_time:
            raise self._err("stop_time", f"a time > start_time = {self.start_time}", self.stop_time)
        n = (self.stop_time - self.start_time) / self.step_size
        self.n_steps = int(round(n))
        if abs(n - self.n_steps) > 1e-9 * max(1.0, n):
            raise self._err("stop_time", "start_time + an integer number of step_size",
                            self.stop_time)
        self.algorithm = raw.get("algorithm", "feedthrough")
        if self.algorithm not in ALGORITHMS:
            raise self._err("algorithm", f"one of {list(ALGORITHMS)}", self.algorithm)

        # instances
        insts = raw.get("instances")
        if not isinstance(insts, dict) or not insts:
            raise self._err("instances", "a table of one or more [instances.NAME]", insts)
        self.instances = {}
        for name, spec in insts.items():
            where = f"instances.{name}"
            if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name):
                raise self._err(where, "an instance name of letters, digits and _", name)
            if not isinstance(spec, dict):
                raise self._err(where, "a table", spec)
            self._check_keys(spec, _INSTANCE_KEYS, where)
            model = self._model_for(raw, name, f"{where}.fmu")
            inst = Instance(name, model.path, model)
            for table, caus in (("parameters", ("parameter",)), ("inputs", ("input",))):
                vals = spec.get(table, {})
                if not isinstance(vals, dict):
                    raise self._err(f"{where}.{table}", "a table of VARIABLE = VALUE", vals)
                for ref, value in vals.items():
                    key = f"{where}.{table}.{ref}"
                    for sname, v in self._scalars(model, ref, value, key):
                        var = model.vars[sname]
                        if var.causality not in caus:
                            raise self._err(key, f"a variable of causality {caus[0]} "
                                            f"({sname} is {var.causality})", ref)
                        getattr(inst, table)[sname] = v
            self.instances[name] = inst

        # connections
        conns = raw.get("connections", [])
        if not isinstance(conns, list):
            raise self._err("connections", "an array of tables [[connections]]", conns)
        self.connections = []
        sources = {}
        for i, c in enumerate(conns):
            where = f"connections[{i}]"
            if not isinstance(c, dict):
                raise self._err(where, "a table with from and to", c)
            self._check_keys(c, _CONNECTION_KEYS, where)
            src = self._endpoints(c, "from", where, "output")
            dst = self._endpoints(c, "to", where, "input")
            if len(src) != len(dst):
                raise self._err(f"{where}.to", f"{len(src)} scalars to match from", len(dst))
            for (si, sv), (di, dv) in zip(src, dst):
                st = self.instances[si].model.vars[sv].type
                dt = self.instances[di].model.vars[dv].type
                if st not in ("Real", "Integer", "Boolean"):
                    raise self._err(f"{where}.from", "a Real, Integer or Boolean output",
                                    f"{si}.{sv} of type {st}")
                if st != dt:
                    raise self._err(f"{where}.to", f"an input of type {st} for {si}.{sv}",
                                    f"{di}.{dv} of type {dt}")
                if (di, dv) in sources:
                    raise self._err(f"{where}.to", "an input with one source only",
                                    f"{di}.{dv} already fed by {sources[di, dv]}")
                if dv in self.instances[di].inputs:
                    raise self._err(f"{where}.to", "an input without a start value in "
                                    f"instances.{di}.inputs (it is connected)", dv)
                sources[di, dv] = f"{si}.{sv}"
                self.connections.append((si, sv, di, dv))
        self.sources = sources

        # the communication step is the controllers' sample period
        for name, inst in self.instances.items():
            var = inst.model.vars.get("sample_period")
            if var is None or var.causality != "parameter":
                continue
            sp = inst.parameters.get("sample_period", var.start)
            sp = float(sp) if sp is not None else None
            if sp is None or abs(sp - self.step_size) > 1e-12 * max(1.0, self.step_size):
                key = (f"instances.{name}.parameters.sample_period"
                       if "sample_period" in inst.parameters else "step_size")
                raise self._err(key, f"step_size ({self.step_size}) equal to "
                                f"{name}.sample_period ({sp})", sp)

        # events
        evs = raw.get("events", [])
        if not isinstance(evs, list):
            raise self._err("events", "an array of tables [[events]]", evs)
        self.events = []
        self.warnings = []     # what is valid but probably not meant; printed by the CLI
        for i, e in enumerate(evs):
            where = f"events[{i}]"
            if not isinstance(e, dict):
                raise self._err(where, "a table with t and set", e)
            self._check_keys(e, _EVENT_KEYS, where)
            t = self._number(e, "t", f"{where}.")
            if t < self.start_time:
                raise self._err(f"{where}.t", f"a time >= start_time = {self.start_time}", t)
            # the first communication point at or after t
            k = int(math.ceil((t - self.start_time) / self.step_size - 1e-9))
            sets = e.get("set")
            if not isinstance(sets, dict) or not sets:
                raise self._err(f"{where}.set", 'a table {"INSTANCE.VARIABLE" = VALUE, ...}', sets)
            out = []
            for ref, value in sets.items():
                key = f'{where}.set."{ref}"'
                iname, var = self._split(ref, key)
                model = self.instances[iname].model
                for sname, v in self._scalars(model, var, value, key):
                    vi = model.vars[sname]
                    settable = ((vi.causality == "input" and (iname, sname) not in sources)
                                or (vi.causality == "parameter" and vi.variability == "tunable"))
                    if not settable:
                        raise self._err(key, "an unconnected input or a tunable parameter",
                                        f"{iname}.{sname} ({vi.causality}, {vi.variability})")
                    out.append((iname, sname, v))
            msg = e.get("message", "")
            if not isinstance(msg, str):
                raise self._err(f"{where}.message", "a string", msg)
            if not msg:
                msg = "set " + ", ".join(f"{r} = {v}" for r, v in sets.items())
            if k > self.n_steps:       # valid, but the run ends first (--set stop_time=...)
                self.warnings.append(f"{where} at t = {t:g} s is after stop_time = "
                                     f"{self.stop_time:g} s: it does not fire ({msg})")
                continue
            self.events.append(Event(t, k, tuple(out), msg, where))
        self.events.sort(key=lambda ev: ev.k)

        # stop conditions; a scenario without the key gets DEFAULT_STOPS (opt out: stop = [])
        stops = raw["stop"] if "stop" in raw else [
            {"signal": f"{name}.{sig}", "norm_max": DEFAULT_STOP_NORM}
            for name, inst in self.instances.items()
            for sig in DEFAULT_STOPS.get(inst.model.model_name, ())]
        if not isinstance(stops, list):
            raise self._err("stop", "an array of tables [[stop]]", stops)
        self.stops = []
        for i, s in enumerate(stops):
            where = f"stop[{i}]" if "stop" in raw else f"the default stop on {s['signal']}"
            if not isinstance(s, dict):
                raise self._err(where, "a table with signal and abs_max or norm_max", s)
            self._check_keys(s, _STOP_KEYS, where)
            sig = s.get("signal")
            if not isinstance(sig, str):
                raise self._err(f"{where}.signal", "a string INSTANCE.OUTPUT", sig)
            iname, var = self._split(sig, f"{where}.signal")
            model = self.instances[iname].model
            names = model.expand(var)
            if names is None or any(model.vars[n].causality != "output"
                                    or model.vars[n].type != "Real" for n in names):
                raise self._err(f"{where}.signal", f"a Real output of {model.model_name}", var)
            kinds = [k for k in ("abs_max", "norm_max") if k in s]
            if len(kinds) != 1:
                raise self._err(where, "exactly one of abs_max, norm_max", sorted(s))
            lim = self._number(s, kinds[0], f"{where}.", positive=True)
            self.stops.append(Stop(sig, iname, tuple(names), kinds[0], lim, where))

        # log
        log = raw.get("log", {})
        if not isinstance(log, dict):
            raise self._err("log", "a table", log)
        self._check_keys(log, _LOG_KEYS, "log")
        self.log_mcap = log.get("mcap", True)
        if not isinstance(self.log_mcap, bool):
            raise self._err("log.mcap", "true or false", self.log_mcap)
        self.log_compression = log.get("compression", "lz4")
        if self.log_compression not in LOG_COMPRESSIONS:
            raise self._err("log.compression", f"one of {', '.join(LOG_COMPRESSIONS)}",
                            self.log_compression)
        self.log_topics = log.get("topics")
        if self.log_topics is not None:
            from cosim.topics import TOPIC_NAMES, topic_known
            if not isinstance(self.log_topics, list) or any(
                    not isinstance(t, str) or not topic_known(t)
                    for t in self.log_topics):
                raise self._err("log.topics", f"an array of topic names among {TOPIC_NAMES}",
                                self.log_topics)
        self.log_signals = []
        for i, sig in enumerate(log.get("signals", [])):
            key = f"log.signals[{i}]"
            if not isinstance(sig, str):
                raise self._err(key, "a string INSTANCE.VARIABLE", sig)
            iname, var = self._split(sig, key)
            model = self.instances[iname].model
            names = model.expand(var)
            if names is None:
                raise self._err(key, f"a variable of {model.model_name}", var)
            self.log_signals.append((iname, var))

    def _split(self, ref, key):
        iname, _, var = ref.partition(".")
        if not var:
            raise self._err(key, "INSTANCE.VARIABLE", ref)
        if iname not in self.instances:
            raise self._err(key, f"an instance among {sorted(self.instances)}", iname,
                            _closest(iname, self.instances))
        return iname, var

    def _endpoints(self, c, side, where, causality):
        refs = c.get(side)
        key = f"{where}.{side}"
        if isinstance(refs, str):
            refs = [refs]
        if not isinstance(refs, list) or not refs or not all(isinstance(r, str) for r in refs):
            raise self._err(key, "a string INSTANCE.VARIABLE or an array of them", c.get(side))
        out = []
        for ref in refs:
            iname, var = self._split(ref, key)
            model = self.instances[iname].model
            names = model.expand(var)
            if names is None:
                raise self._err(key, f"a variable of {model.model_name} "
                                "(name, name[i] or inclusive slice name[a:b])", ref,
                                model.closest(var))
            for n in names:
                vi = model.vars[n]
                if vi.causality != causality:
                    raise self._err(key, f"an {causality}", f"{iname}.{n} is {vi.causality}")
                out.append((iname, n))
        return out

    # -- views -------------------------------------------------------------------------
    def value(self, ref):
        """The start value of 'INSTANCE.VARIABLE' (scenario value, else the FMU's start)."""
        iname, var = self._split(ref, ref)
        inst = self.instances[iname]
        names = inst.model.expand(var)
        if names is None:
            raise self._err(ref, f"a variable of {inst.model.model_name}", var)
        vals = []
        for n in names:
            if n in inst.parameters:
                vals.append(inst.parameters[n])
            elif n in inst.inputs:
                vals.append(inst.inputs[n])
            else:
                vals.append(_start(inst.model.vars[n]))
        return vals[0] if len(names) == 1 and names[0] == var else vals

    def resolved(self):
        """The resolved scenario as plain data (for the MCAP `scenario` metadata)."""
        return {
            "file": str(self.path),
            "description": self.description,
            "step_size": self.step_size,
            "start_time": self.start_time,
            "stop_time": self.stop_time,
            "n_steps": self.n_steps,
            "algorithm": self.algorithm,
            "instances": {
                n: {"fmu": str(i.fmu), "model": i.model.model_name, "guid": i.model.guid,
                    "parameters": dict(i.parameters), "inputs": dict(i.inputs)}
                for n, i in self.instances.items()},
            "connections": [f"{a}.{b} -> {c}.{d}" for a, b, c, d in self.connections],
            "events": [{"t": e.t, "k": e.k, "message": e.message,
                        "set": {f"{i}.{n}": v for i, n, v in e.sets}} for e in self.events],
            "stop": [{"signal": s.signal, s.kind: s.limit} for s in self.stops],
            "log": {"mcap": self.log_mcap, "compression": self.log_compression,
                    "topics": self.log_topics,
                    "signals": [f"{i}.{v}" for i, v in self.log_signals]},
            "overrides": sorted(set(self.overrides.values())),
        }

    def __repr__(self):
        return (f"Scenario({str(self.path)!r}, instances={list(self.instances)}, "
                f"h={self.step_size}, stop_time={self.stop_time}, algorithm={self.algorithm!r})")
