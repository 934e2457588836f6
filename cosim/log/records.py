"""What a run's log says about itself: the `run` record (how the run ended), the versions
of what ran and of the engine that stepped it, JSON for the metadata records, and the
checksum that seals each metadata record rifi writes (MCAP has none for metadata)."""

from __future__ import annotations

import json
import platform
import sys
import zlib
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["RunRecord", "engine_version", "versions", "json_dumps", "SEAL_KEY", "seal",
           "check_seal"]

#: the key of a metadata record that holds its checksum (docs/logs.md, "Integrity")
SEAL_KEY = "crc32"


def _canonical(name, data) -> bytes:
    """The bytes a record's checksum covers: the JSON of [name, {key: value}] (its other
    keys sorted, no spaces, UTF-8), so that the name and every key and value count."""
    body = {k: v for k, v in data.items() if k != SEAL_KEY}
    return json.dumps([name, body], ensure_ascii=False, sort_keys=True,
                      separators=(",", ":")).encode("utf-8", "surrogatepass")


def seal(name, data) -> dict:
    """A metadata record's map (str -> str) with its checksum: ``crc32`` = the CRC-32 of
    :func:`_canonical` as 8 hex digits.  Idempotent: a sealed map is sealed again the same."""
    out = {k: v for k, v in data.items() if k != SEAL_KEY}
    out[SEAL_KEY] = f"{zlib.crc32(_canonical(name, out)):08x}"
    return out


def check_seal(name, data) -> str:
    """'ok', 'none' (no checksum key: a log of an older rifi) or 'mismatch' (the record's
    name, keys or values are not those it was sealed with)."""
    got = data.get(SEAL_KEY)
    if got is None:
        return "none"
    return "ok" if got == f"{zlib.crc32(_canonical(name, data)):08x}" else "mismatch"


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
        """The MCAP metadata: str -> str, the unset fields left out, sealed (:func:`seal`)."""
        return seal("run", {f.name: _text(f.name, getattr(self, f.name)) for f in fields(self)
                            if getattr(self, f.name) is not None})

    @classmethod
    def from_metadata(cls, md: dict):
        """The record of a log's decoded `run` metadata (unknown keys ignored), or None."""
        if not isinstance(md, dict) or "status" not in md:
            return None
        names = {f.name for f in fields(cls)}        # the checksum key is not a field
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
    return json.dumps(obj, default=lambda o: o.as_dict() if hasattr(o, "as_dict") else str(o),
                      allow_nan=True)
