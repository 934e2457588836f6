"""What a run's log says about itself: the `run` record (how the run ended), the versions
of what ran and of the engine that stepped it, JSON for the metadata records."""

from __future__ import annotations

import platform
import sys
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["RunRecord", "engine_version", "versions", "json_dumps"]


@dataclass(frozen=True)
class RunRecord:
    """The `run` metadata record of a log (docs/logs.md): how the run ended, what ran it.

    ``metadata()`` is the record as MCAP holds it (string values: floats as repr, dicts and
    lists as JSON); :meth:`from_metadata` reads it back, decoded values as ``rifi review``
    has them.  The optional fields are those of a finished run; a log finished for a lost
    simulator (cosim/log/writer.py) has only the first seven."""

    status: str                  # completed | diverged | failed | interrupted | lost
    message: str
    t_end: float                 # s, the last point (the failing one for a failure)
    points: int                  # communication points logged
    algorithm: str
    step_size: float
    guids: dict                  # instance -> modelDescription guid
    signal: str | None = None    # the signal that ended the run ("" for none)
    wall_time: float | None = None
    loop_time: float | None = None
    engine: str | None = None
    engine_version: str | None = None
    versions: dict | None = None
    events: list | None = None   # [{"t", "message"}] applied
    recovered_from: str | None = None   # the cut log `rifi review --recover` finished

    @classmethod
    def of(cls, sc, status, message, t_end, points, **extra):
        """The record of a run of scenario sc."""
        return cls(status, message, t_end, points, sc.algorithm, sc.step_size,
                   {n: i.model.guid for n, i in sc.instances.items()}, **extra)

    def metadata(self) -> dict:
        """The MCAP metadata: str -> str, the unset fields left out."""
        return {f.name: _text(f.name, getattr(self, f.name)) for f in fields(self)
                if getattr(self, f.name) is not None}

    @classmethod
    def from_metadata(cls, md: dict):
        """The record of a log's decoded `run` metadata (unknown keys ignored), or None."""
        if not isinstance(md, dict) or "status" not in md:
            return None
        names = {f.name for f in fields(cls)}
        vals = {k: v for k, v in md.items() if k in names}
        vals.setdefault("message", "")
        for k in ("t_end", "points", "algorithm", "step_size", "guids"):
            vals.setdefault(k, None)
        return cls(**vals)


def _text(name, v) -> str:
    """A run record's value as metadata text: times to the microsecond (wall and loop time),
    other floats exactly (repr round-trips), integers and strings as they are, the rest JSON."""
    if isinstance(v, str):
        return v
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(round(v, 6)) if name.endswith("_time") else repr(v)
    return json_dumps(v)


def engine_version(engine):
    """What stepped the FMUs: rifi's master (rifi's version) or libcosimpy's."""
    from importlib.metadata import PackageNotFoundError, version
    name = "libcosimpy" if engine == "libcosim" else "rifi"
    try:
        return f"{name} {version(name)}"
    except PackageNotFoundError:
        return f"{name} (version unknown)"


def versions():
    import fmpy
    import mcap
    v = {"python": sys.version.split()[0], "platform": platform.platform(),
         "fmpy": fmpy.__version__, "numpy": np.__version__,
         "mcap": getattr(mcap, "__version__", "?")}
    try:
        from importlib.metadata import version
        v["rifi"] = version("rifi")
        v["mcap"] = version("mcap")
    except Exception:  # noqa: BLE001 - a non-installed tree still runs
        pass
    return v


def json_dumps(obj):
    """JSON text of metadata: records (an ``as_dict()``, e.g. cosim.theory.record's) as their
    dicts, anything else JSON does not know as its str()."""
    import json
    return json.dumps(obj, default=lambda o: o.as_dict() if hasattr(o, "as_dict") else str(o),
                      allow_nan=True)
