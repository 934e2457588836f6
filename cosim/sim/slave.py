"""One FMU instance for the master: fmpy's FMU2Slave, extracted once per process, with
checked status, the pythonfmu exit-time fix, logging callbacks, raw entry points for the
loop, and the signals that end a run at a step boundary.  What fmpy binds below its public
API (the entry points, the pythonfmu fix, the callbacks) is cosim.fmu.fmi's."""

from __future__ import annotations

import atexit
import ctypes
import os
import shutil
import signal
import threading
from collections import defaultdict

from fmpy import extract
from fmpy.fmi2 import FMU2Slave

from cosim.fmu import cache as fmu_cache
from cosim.errors import FMUError
from cosim.fmu import fmi
from cosim.fmu.info import INTEGER_MAX, INTEGER_MIN, file_key

_EXTRACTED = {}       # file_key -> (extracted folder, owned: removed at exit)


_LOADED = []          # every FMU2Slave made: their libraries stay loaded (see Slave.close)


_FREE = defaultdict(list)   # (unzip dir, model identifier, guid, instance) -> idle FMU2Slave


def _unzip(path):
    """The FMU's extracted folder: once per process, from the per-user cache when it is on
    (cosim.fmu.cache: a later process skips the unzip)."""
    key = file_key(path)
    if key not in _EXTRACTED:
        _EXTRACTED[key] = fmu_cache.extracted(key[0], key, extract)
    return _EXTRACTED[key][0]


def load_counts():
    """(FMU folders extracted, FMU2Slave objects made) by this process so far: constant
    after a process's first run when it loads each FMU once."""
    return len(_EXTRACTED), len(_LOADED)


@atexit.register
def _cleanup_extracted():
    for d, owned in _EXTRACTED.values():
        if owned:
            shutil.rmtree(d, ignore_errors=True)
    _EXTRACTED.clear()


class Slave:
    """One FMU instance: fmpy's FMU2Slave plus its entry points (fn: cosim.fmu.fmi.functions,
    argtypes set) with checked status."""

    def __init__(self, inst, callbacks, log):
        m = inst.model
        self.name = inst.name
        self.model = m
        self.log = log
        # an idle FMU2Slave of an earlier run is reused: fmpy binds ~40 entry points with
        # inspect.signature when it builds one (~2.5 ms an FMU, a fifth of a run's set-up)
        cwd = os.getcwd()
        try:
            self._key = (_unzip(m.path), m.model_identifier, m.guid, inst.name)
            free = _FREE[self._key]
            if free:
                self.fmu = free.pop()
            else:
                self.fmu = FMU2Slave(guid=m.guid, unzipDirectory=self._key[0],
                                     modelIdentifier=m.model_identifier, instanceName=inst.name)
                _LOADED.append(self.fmu)
        except Exception as e:  # noqa: BLE001 - a zip that does not unpack, a binary that does not load
            os.chdir(cwd)       # fmpy 0.3 leaves the process in the binary's folder when it fails
            raise FMUError(inst.name, "loading the FMU", 3,
                           [f"{m.path}: {type(e).__name__}: {e}"]) from None
        self.fn = fmi.functions(self.fmu)
        self.pythonfmu = fmi.is_pythonfmu(self.fmu)   # see cosim.fmu.fmi.raw_entry
        self.callbacks = callbacks
        self.instantiated = False
        self.initialized = False
        self.broken = False             # after fmi2Error/fmi2Fatal only fmi2FreeInstance

    def check(self, fname, status):
        if status > 1:                      # fmi2Discard, fmi2Error, fmi2Fatal
            self.broken = status >= 3
            raise FMUError(self.name, fname, status, self.log)

    def instantiate(self):
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception:
            raise FMUError(self.name, "fmi2Instantiate", 3, self.log) from None
        self.instantiated = True
        self.c = self.fmu.component

    def call(self, fname, *args):
        self.check(fname, self.fn[fname](self.c, *args))

    def set_values(self, pairs):
        """Typed fmi2Set* of [(scalar name, value), ...] (start values, events)."""
        by_type = defaultdict(list)
        for n, v in pairs:
            var = self.model.vars[n]
            by_type[var.type].append((var.vr, v))
        for t, items in by_type.items():
            vrs = (ctypes.c_uint * len(items))(*[vr for vr, _ in items])
            if t == "Real":
                vals = (ctypes.c_double * len(items))(*[float(v) for _, v in items])
                self.call("fmi2SetReal", vrs, len(items), vals)
            elif t in ("Integer", "Enumeration"):
                ints = [int(v) for _, v in items]
                if not all(INTEGER_MIN <= v <= INTEGER_MAX for v in ints):  # c_int would wrap
                    raise ValueError(f"{self.name}: fmi2SetInteger of {ints}: outside the FMI "
                                     f"Integer's range {INTEGER_MIN} .. {INTEGER_MAX}")
                vals = (ctypes.c_int * len(items))(*ints)
                self.call("fmi2SetInteger", vrs, len(items), vals)
            elif t == "Boolean":
                vals = (ctypes.c_int * len(items))(*[1 if v else 0 for _, v in items])
                self.call("fmi2SetBoolean", vrs, len(items), vals)
            else:
                vals = (ctypes.c_char_p * len(items))(*[str(v).encode() for _, v in items])
                self.call("fmi2SetString", vrs, len(items), vals)

    def close(self):
        """Terminate (if initialised) and free; never raises, collects what went wrong."""
        errors = []
        if self.instantiated:
            if self.initialized and not self.broken:
                try:
                    st = self.fn["fmi2Terminate"](self.c)
                    if st > 1:
                        errors.append(f"{self.name}: fmi2Terminate returned {st}")
                except Exception as e:  # noqa: BLE001 - cleanup must go on for every FMU
                    errors.append(f"{self.name}: fmi2Terminate: {e}")
            try:
                self.fn["fmi2FreeInstance"](self.c)
            except Exception as e:  # noqa: BLE001
                errors.append(f"{self.name}: fmi2FreeInstance: {e}")
            self.instantiated = False
        fmi.drop_pythonfmu_state(self.fmu)
        # The shared library stays loaded (no freeLibrary): glibc would not unload it anyway
        # (pythonfmu's binary defines STB_GNU_UNIQUE symbols, which make it NODELETE), so its
        # static destructors run at process exit whatever we do; see
        # cosim.fmu.fmi.drop_pythonfmu_state.
        # A reloaded FMU reuses the handle.
        if self.fmu not in _FREE[self._key]:
            _FREE[self._key].append(self.fmu)
        return errors


@atexit.register
def _drop_all_pythonfmu_states():
    # a net for slaves never closed: Python's atexit runs before the C exit handlers
    for fmu in _LOADED:
        fmi.drop_pythonfmu_state(fmu)


def make_callbacks(logs):
    """fmi2CallbackFunctions whose logger keeps each instance's messages (for FMUError)."""
    def logger(env, instance_name, status, category, message):
        name = instance_name.decode(errors="replace") if instance_name else "?"
        text = message.decode(errors="replace") if message else ""
        logs.setdefault(name, []).append(text)
        del logs[name][:-50]

    # kept for the life of the process (cosim.fmu.fmi.logger_callbacks)
    return fmi.logger_callbacks(logger), logger


#: Signals that end a run at the next step boundary with a finished log (exit 128 + n).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def defer_signals():
    """SIGINT (Ctrl-C), SIGTERM and SIGHUP while FMUs are loaded only record the signal in
    a list (returned), checked by the master between FMU calls: once per communication
    step, and after each instance's set-up.  The run then ends as 'interrupted', its file
    finished.

    None is raised as KeyboardInterrupt in the main thread: it would be raised inside
    whatever Python code runs, most of the time an FMU's model code called through
    pythonfmu's C wrapper.  pythonfmu 0.7.0 turns any Python exception into fmi2Fatal and
    releases the slave's class, instance and log queue one time too many (the adapters
    compensate, fmus/_table.py _KEEPALIVE, but a signal can strike before their try block
    is entered): the heap is then corrupted when the interpreter frees them at exit
    ("corrupted double-linked list", SIGABRT / SIGSEGV).  The third signal restores the
    default actions, so that a fourth ends the process at once (by the signal, no Python
    code runs) if an FMU hangs.

    A handler replaced here that held signals without acting on them (the `rifi` command's,
    cosim.signals.StopSignals, from just before the run) hands them over (its take_pending()):
    they are this run's, recorded as if they came now.
    """
    stop_flag = []
    if threading.current_thread() is not threading.main_thread():
        return stop_flag, None

    from cosim.signals import record_signals
    old = record_signals(stop_flag, STOP_SIGNALS)
    record = signal.getsignal(next(iter(old))) if old else None    # the recording handler
    for handler in {id(h): h for h in old.values()}.values():
        take = getattr(handler, "take_pending", None)
        if callable(take):
            for signum in take():
                record(signum, None)
    return stop_flag, old


def restore_signals(old_handlers):
    for sig, handler in (old_handlers or {}).items():
        signal.signal(sig, handler)


def signal_text(stop_flag):
    """'SIGTERM' for the first signal recorded, else 'the user (Ctrl-C)'."""
    if stop_flag and stop_flag[0] != signal.SIGINT:
        return signal.Signals(stop_flag[0]).name
    return "the user (Ctrl-C)"
