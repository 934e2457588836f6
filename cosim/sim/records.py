"""What a run writes about itself and checks before it starts: the size budgets, the
records of the MCAP log (fmus, versions, run), the finish and rename of the log, and the
FMU refusals turned into bad-input errors naming file and key."""

from __future__ import annotations

import os


from cosim.errors import FMUParameterError, ScenarioError
from cosim.sim.output import Claim

#: The largest in-memory history a run may keep (bytes; RIFI_MEMORY_BUDGET overrides).  A
#: run with history=False keeps none: `rifi run` does so, the MCAP file is its record.
MEMORY_BUDGET = int(float(os.environ.get("RIFI_MEMORY_BUDGET", 4 * 2 ** 30)))


#: A lower bound of the log's size per value a step (bytes): the JSON number, compressed
#: (measured: 9 with lz4, 5.5 with zstd, 20 without).  A log surely larger than the free
#: disk space is refused before the run starts.
LOG_BYTES_PER_VALUE = 4


def check_sizes(master, out, history):
    """Refuse, before any FMU starts, a run whose history or log cannot fit."""
    sc = master.scenario
    if history:
        need = (sc.n_steps + 1) * master.n_slots * 8
        if need > MEMORY_BUDGET:
            raise ScenarioError(sc.path, "stop_time", f"a run whose history fits the memory "
                                f"budget of {MEMORY_BUDGET / 2 ** 30:.3g} GiB "
                                f"(RIFI_MEMORY_BUDGET): {sc.n_steps + 1} points x "
                                f"{master.n_slots} values need {need / 2 ** 30:.3g} GiB; "
                                "run it with history=False (as `rifi run` does)",
                                sc.stop_time)
    if out is not None:
        from cosim.sim.output import space_error
        target = out.target if isinstance(out, Claim) else out
        bad = space_error(target, (sc.n_steps + 1) * master.n_slots * LOG_BYTES_PER_VALUE)
        if bad:
            raise ScenarioError(sc.path, "stop_time", bad, sc.stop_time)


def fmu_record(inst):
    m = inst.model
    return {"model": m.model_name, "fmu": str(inst.fmu), "guid": m.guid,
            "version": m.version, "generation_tool": m.generation_tool}


def finish_log(logger, claim, out, record):
    """Close the run's log: the end event, the `run` record (cosim.log.records.RunRecord), the
    summary, then the rename onto the target.  Returns None, or (the .partial left, why) when
    that failed (a full disk): the previous target file is then untouched."""
    try:
        try:
            logger.event(int(round(record.t_end * 1e9)), f"run {record.status}: {record.message}",
                         level="info" if record.status == "completed" else "error")
            logger.metadata("run", record.metadata())
        finally:
            logger.finish()
        if getattr(logger, "commits", False):    # the writer process renamed the file
            claim.committed = True
            claim.release()
        elif claim is not out:          # a Claim handed in is committed by its owner
            claim.commit()
        return None
    except OSError as e:
        if claim is not out:
            claim.release()
        return claim.partial, f"{e.strerror or e} ({claim.partial} kept)"


def drop_claim(claim):
    """Remove an empty .partial of a run that wrote nothing, and unlock it."""
    try:
        claim.partial.unlink()
    except OSError:
        pass
    claim.release()


def parameter_error(sc, e):
    """An FMUError while starting an instance, as a bad input naming file and key."""
    inst = sc.instances.get(e.instance)
    key = f"instances.{e.instance}.parameters"
    if e.function in ("loading the FMU", "fmi2Instantiate"):   # the file, not a value
        key = f"instances.{e.instance}.fmu"
    elif inst is not None:
        text = " ".join(e.log)
        named = [n for n in list(inst.parameters) + list(inst.inputs)
                 if n.split("[")[0] in text]
        if named:
            n = named[0]
            key = (f"instances.{e.instance}."
                   f"{'inputs' if n in inst.inputs else 'parameters'}.{n.split('[')[0]}")
    ref = sc.overrides.get(key)
    if ref is not None:
        key = f"{key} (override {ref})"
    return FMUParameterError(sc.path, key, e)


