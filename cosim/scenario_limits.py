"""The limits of a scenario's values beyond their types and declared ranges: the time grid
(every count derived from it stays exact and computable) and the work of one step (the
plants' sub-steps).  The checks raise the :class:`~cosim.errors.ScenarioError` of a
:class:`cosim.scenario_check.ScenarioCheck` (its ``err``), naming the file and the key."""

from __future__ import annotations

import math

from cosim.errors import ScenarioError

__all__ = ["MAX_TIME", "MAX_STEPS", "MIN_STEP_SIZE", "finite", "check_substeps",
           "check_default_substeps"]

# Limits of the time grid t = start_time + k step_size, k = 0 .. n_steps, so that every count
# derived from it (the steps, an event's point k, the log's times and sizes) is an exact
# integer, computed without overflow:
#: the latest time (s) of a scenario (start, stop, an event): 31.7 years.  The log's times are
#: unsigned 64-bit nanoseconds (they end at 1.8e10 s), and a double still resolves 0.1 us there
MAX_TIME = 1e9
#: the most steps of one run: years of computing at the master's 20-100 us a step, and far
#: below 2^53, where a step count stops being exact in a double (rifi run keeps nothing per
#: step in memory, and a log's size is checked against the free disk before it starts)
MAX_STEPS = 10 ** 12
#: the smallest step size (s): the log's time resolution, 1 ns (two points closer than that
#: would share a log time)
MIN_STEP_SIZE = 1e-9


def finite(v):
    """math.isfinite, False for an int too large for a float (TOML integers are unbounded)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def check_substeps(check, step_size):
    """Refuse a step that a plant of check.instances would divide into more sub-steps than it
    takes, as its modelDescription says (the rifi annotation <Substeps max defaultAtMost> on
    its parameter substep; the cap is plant._common.MAX_SUBSTEPS): exactly
    ceil(step_size / substep) for a substep given, at least step_size / defaultAtMost with
    the default substep = 0 (the exact default: check_default_substeps)."""
    for name, inst in check.instances.items():
        if inst.model.substeps is None:
            continue
        par, most, default_max = inst.model.substeps
        given = inst.parameters.get(par)
        h = float(given if given is not None else (inst.model.vars[par].start or 0.0))
        if h > 0 and step_size / h - 1e-9 > most:
            key = f"instances.{name}.parameters.{par}" if given is not None else "step_size"
            raise check.err(key, f"a {par} >= step_size / {most} = {step_size / most:.6g} s "
                            f"({name} takes at most {most} sub-steps in one step; step_size "
                            f"= {step_size:g} s needs {step_size / h:.4g} of {par} = {h:g} s)",
                            given if given is not None else step_size)
        if h <= 0 and step_size / default_max - 1e-9 > most:
            raise check.err("step_size", f"a step_size <= {most} x {default_max:g} s = "
                            f"{most * default_max:g} s ({name} takes at most {most} sub-steps "
                            f"in one step, of at most {default_max:g} s with the default "
                            f"{par} = 0; or set {name}.{par})", step_size)


#: rifi's plants by model name: (adapter module, library module, library class)
_PLANTS = {"SurfaceContactPlant": ("fmus.surface_contact_plant", "plant.surface_contact",
                                   "SurfaceContact"),
           "DualArmObjectPlant": ("fmus.dual_arm_object_plant", "plant.dual_arm_object",
                                  "DualArmObject")}


def check_default_substeps(sc):
    """The sub-steps of one step of each of rifi's plants with its default substep (0), as
    the plant divides the step: its library object built in-process from the scenario's
    values (the default depends on stiffnesses and inertias at q0; a few ms).  A
    ScenarioError naming step_size when there are more than the plant takes.  A plant that
    cannot be built here is left to its FMU, which says why when it starts.  The commands
    call it (cosim.options.load_scenario); Scenario's own checks are check_substeps."""
    import importlib
    for name, inst in sc.instances.items():
        spec = _PLANTS.get(inst.model.model_name)
        if spec is None or inst.model.substeps is None or inst.parameters.get("substep"):
            continue
        try:
            adapter = importlib.import_module(spec[0])
            cls = getattr(importlib.import_module(spec[1]), spec[2])
            plant = cls(adapter.params_from_values(lambda n, i=name: sc.value(f"{i}.{n}")))
        except Exception:  # noqa: BLE001 - a bad value: the FMU names it when it starts
            continue
        from plant.errors import PlantError
        try:
            plant.division(sc.step_size)
        except PlantError:
            most = inst.model.substeps[1]
            key = "step_size" + (" (override step_size)" if "step_size" in sc.overrides else "")
            raise ScenarioError(sc.path, key, f"a step of at most {most} sub-steps of {name}'s "
                                f"default substep {plant.substep:.6g} s (set {name}.substep, "
                                f"or a step_size <= {most * plant.substep:.6g} s)",
                                sc.step_size) from None
