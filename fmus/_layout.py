"""The variable table of an FMU adapter and its index tables: what both the slave
(fmus/_table.py) and the modelDescription.xml completion (fmus/_model_description.py) read."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fmus.errors import FmuError

__all__ = ["UNITS", "TYPES", "Var", "Layout", "layout_of"]

#: the FMI 2.0 variable types a table row may have
TYPES = ("Real", "Integer", "Boolean", "String")



# ---------------------------------------------------------------------------------------
# Units: name -> SI base-unit exponents (FMI 2.0 BaseUnit attributes)
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "kg": {"kg": 1},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}


@dataclass(frozen=True)
class Var:
    """One row of an adapter's variable table (a scalar, or a vector ``name[1..size]``)."""

    name: str
    type: str                  # "Real" | "Integer" | "Boolean" | "String"
    causality: str             # "parameter" | "input" | "output"
    variability: str           # "fixed" | "tunable" | "discrete" | "continuous"
    unit: str | tuple          # Real: a unit of UNITS, or one per element; others: "" (FMI 2: no unit)
    description: str
    start: Any = 0.0           # parameters and inputs: scalar, or one value per element
    size: int = 0              # 0: scalar, n: vector name[1..n]
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False  # the value must be > min (FMI's min is inclusive): written as
                                 # <ExclusiveMinimum variables="..."> of the rifi annotation
    labels: tuple = ()         # per-element description suffix
    depends: tuple | None = None   # outputs: names of the inputs it depends on (direct feedthrough)
    elementwise: bool = False  # outputs: element i depends on element i of each input in depends
    group: str = ""            # outputs: lazy group refreshed by TableSlave._refresh(group)
    choices: tuple = ()        # String parameters: the only values the library accepts, written
                               # as the variable's rifi annotation <AllowedValues values="...">
                               # (rifi refuses any other before an FMU starts)

    def scalars(self):
        """(scalar name, element index or None, start, unit, label) of each scalar."""
        if self.size == 0:
            yield self.name, None, self.start, self.unit, ""
            return
        starts = self.start if isinstance(self.start, (list, tuple)) else (self.start,) * self.size
        units = self.unit if isinstance(self.unit, tuple) else (self.unit,) * self.size
        if len(starts) != self.size or len(units) != self.size:
            raise FmuError(f"table row {self.name}: {len(starts)} starts / {len(units)} units "
                           f"for size {self.size}")
        for i in range(self.size):
            label = self.labels[i] if self.labels else f"element {i + 1}"
            yield f"{self.name}[{i + 1}]", i, starts[i], units[i], label


@dataclass
class Layout:
    """Per-class index tables derived once from VARIABLES (value reference = list index)."""

    names: list = field(default_factory=list)        # scalar name by vr
    rows: list = field(default_factory=list)         # Var by vr
    starts: list = field(default_factory=list)
    units: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    where: dict = field(default_factory=dict)        # var name -> slice (vector) or int (scalar)
    readable: dict = field(default_factory=dict)     # type -> frozenset of vrs
    settable: dict = field(default_factory=dict)     # type -> frozenset of parameter/input vrs
    fixed: frozenset = frozenset()
    tunable: frozenset = frozenset()
    group_vrs: dict = field(default_factory=dict)    # group -> frozenset of its output vrs
    group_triggers: dict = field(default_factory=dict)  # group -> frozenset of input vrs


_LAYOUTS: dict = {}


def layout_of(cls) -> Layout:
    """The index tables of a TableSlave subclass (built on first use, then cached)."""
    key = (cls.__module__, cls.__qualname__, id(cls.VARIABLES))
    lay = _LAYOUTS.get(key)
    if lay is not None:
        return lay
    lay = Layout()
    seen = set()
    for row in cls.VARIABLES:
        if row.name in seen:
            raise FmuError(f"{cls.__name__}: variable {row.name} declared twice")
        seen.add(row.name)
        vr0 = len(lay.names)
        for name, _i, start, unit, label in row.scalars():
            lay.names.append(name)
            lay.rows.append(row)
            lay.starts.append(start)
            lay.units.append(unit)
            lay.labels.append(label)
        lay.where[row.name] = slice(vr0, len(lay.names)) if row.size else vr0
    vrs_of = {n: (range(w.start, w.stop) if isinstance(w, slice) else range(w, w + 1))
              for n, w in lay.where.items()}
    for t in TYPES:
        lay.readable[t] = frozenset(vr for vr, r in enumerate(lay.rows) if r.type == t)
        lay.settable[t] = frozenset(vr for vr, r in enumerate(lay.rows)
                                    if r.type == t and r.causality in ("parameter", "input"))
    lay.fixed = frozenset(vr for vr, r in enumerate(lay.rows)
                          if r.causality == "parameter" and r.variability == "fixed")
    lay.tunable = frozenset(vr for vr, r in enumerate(lay.rows)
                            if r.causality == "parameter" and r.variability == "tunable")
    inputs = {r.name for r in cls.VARIABLES if r.causality == "input"}
    groups: dict = {}
    triggers: dict = {}
    for row in cls.VARIABLES:
        if row.causality != "output" or not row.group:
            continue
        groups.setdefault(row.group, set()).update(vrs_of[row.name])
        deps = triggers.setdefault(row.group, set())
        for d in row.depends or ():
            if d not in inputs:
                raise FmuError(f"{cls.__name__}: output {row.name} depends on {d}, not an input")
            deps.update(vrs_of[d])
    lay.group_vrs = {g: frozenset(v) for g, v in groups.items()}
    lay.group_triggers = {g: frozenset(v) for g, v in triggers.items()}
    _LAYOUTS[key] = lay
    return lay
