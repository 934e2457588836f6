"""Small helpers shared by the studies of many runs (bound, reproduce, review).

What a run's force error is, when its step happens, which arm and plant a scenario has, and
how values are written to JSON and back to ``--set``: one implementation each.
"""
from __future__ import annotations

import math

import numpy as np

from cosim.errors import BoundError

__all__ = ["jsonable", "toml_value", "force_error", "step_time", "contact_flag", "is_dual", "main_arm"]


def jsonable(obj):
    """Plain JSON data: numpy scalars and arrays to Python, inf and nan to None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def toml_value(v) -> str:
    """A --set value as TOML text that `rifi run --set` parses back to the same value.

    Floats are short (``%g``) when that is exact, else the shortest round-trip form, so
    that a printed command reruns the very probe it names.
    """
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        short = f"{v:g}"
        return short if float(short) == v else repr(v)
    return str(v)


def step_time(scenario) -> float:
    """Time of the set-point step: the first event that sets an ``xi`` input.

    The force set-point (single arm: f_d; dual arm: the internal wrench xi) is the
    ``xi`` input of the ArmController (contracts.md).
    """
    for ev in scenario.events:
        if any(name.split("[")[0] == "xi" for _, name, _ in ev.sets):
            return float(ev.t)
    raise BoundError(f"{scenario.path}: events: expected an event that sets an arm's xi "
                     "(the force step the criterion is measured from), found none")


def is_dual(scenario) -> bool:
    """True if the scenario's plant is the DualArmObjectPlant."""
    return any(i.model.model_name == "DualArmObjectPlant" for i in scenario.instances.values())


def main_arm(scenario) -> str:
    """The arm whose signals a study reads: arm1 if present, else the first ArmController."""
    arms = [n for n, i in scenario.instances.items() if i.model.model_name == "ArmController"]
    if not arms:
        raise BoundError(f"{scenario.path}: instances: expected an ArmController instance, found none")
    return "arm1" if "arm1" in arms else sorted(arms)[0]


def force_error(result) -> np.ndarray:
    """(N, 6) force error of a run: what Theorems 1 and 2 are about.

    Single arm: the controller's df = f - f_d (eq. 24), world axes. Dual arm: the internal
    wrench in object axes minus xi (what the paper plots; the reachable part, eq. 40).
    """
    sc = result.scenario
    arm = main_arm(sc)
    if is_dual(sc):
        return np.asarray(result[f"{arm}.xi_measured"]) - np.asarray(result[f"{arm}.xi"])
    return np.asarray(result[f"{arm}.force_error"])


def contact_flag(result):
    """The unilateral surface's in_contact flag of a single-arm run, else None (test c)."""
    for name, inst in result.scenario.instances.items():
        if inst.model.model_name == "SurfaceContactPlant" and f"{name}.in_contact" in result:
            return np.asarray(result[f"{name}.in_contact"])
    return None
