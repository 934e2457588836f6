"""What a run's log says about itself: the `run` record (how the run ended), the versions
of what ran and of the engine that stepped it, JSON for the metadata records."""

from __future__ import annotations

import platform
import sys

import numpy as np

__all__ = ["run_record", "engine_version", "versions", "json_dumps"]



def run_record(sc, status, message, t_end, points, **extra):
    """The `run` metadata record of a log (docs/logs.md): how the run ended."""
    return {"status": status, "message": message, "t_end": repr(t_end), "points": str(points),
            "algorithm": sc.algorithm, "step_size": repr(sc.step_size),
            "guids": json_dumps({n: i.model.guid for n, i in sc.instances.items()}), **extra}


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
    import json
    return json.dumps(obj, default=str, allow_nan=True)
