"""The one seam onto fmpy's binding of the FMI 2.0 C functions.

Everything rifi does below fmpy's public API goes through here: the table of an FMU's bound
entry points, the raw function pointers of the master's hot loop, the logging callbacks, and
the exit-time workaround for pythonfmu binaries.  No other module reads ``FMU2Slave``'s
private attributes, sets argtypes, or knows what ``finalizePythonInterpreter`` does.

API (``fmu`` is an ``fmpy.fmi2.FMU2Slave``, instantiated or not):

- :func:`functions` ``(fmu)``: ``{"fmi2DoStep": ctypes function, ...}``, fmpy's own table,
  each entry with argtypes and restype set (``check``ed calls, initialisation, set-up).
- :func:`raw_call` ``(fmu, "fmi2DoStep")``: the same entry point as a bare function pointer
  for the stepping loop: no argtypes, restype int, the GIL held for a pythonfmu FMU.  Resolve
  it once per run and call it with ctypes objects; it adds no Python-level indirection.
- :func:`raw_entry` ``(fn, hold_gil)``: the same from a table entry (the loop's form).
- :func:`is_pythonfmu` ``(fmu)``: whether the binary is pythonfmu's (exports
  ``finalizePythonInterpreter``): decides the GIL, and the workaround below.
- :func:`drop_pythonfmu_state` ``(fmu)``: the exit-time fix for pythonfmu 0.7.0 binaries.
- :func:`logger_callbacks` ``(logger)``: ``fmi2CallbackFunctions`` with libc's
  calloc/free and fmpy's C logger proxy, kept alive for the life of the process.
- :data:`FMPY_FLOOR`, :class:`FmpyVersionError`, :func:`check_fmpy`.

fmpy versions.  Checked with fmpy 0.3.26 (the floor) and 0.3.32 (the newest when written; the
same code in both).  From 0.3.26 on, fmpy's ``_FMU._loadFunctions`` builds every entry point
from the annotated ``fmi2*`` methods of ``FMU2Slave`` (``inspect.signature``: ``c:
fmi2Component, vr: POINTER(fmi2ValueReference), nvr: c_size_t | int, ...) -> int`` gives
argtypes ``[c_void_p, POINTER(c_uint), c_size_t, ...]`` and restype ``c_int``) and keeps them
in the instance dict ``FMU2Slave._functions`` (name -> the shared library's ctypes function;
fmpy's own ``_call`` goes through it).  Up to 0.3.25 fmpy had no such table: each
``fmi2*`` attribute was a Python wrapper made by ``_fmi2Function`` that logs and raises.  That
is why pyproject.toml says ``fmpy>=0.3.26`` (and fmpy 0.3.26 itself needs numpy >= 2.1.3);
``<0.4`` because the table is private and may change with a minor version.  The check is at
first use (:func:`functions`, once per FMU2Slave made): an fmpy without the table raises
:class:`FmpyVersionError` naming the version found and the one needed.
"""

from __future__ import annotations

import ctypes

import fmpy
from fmpy import calloc, free
from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

__all__ = ["FMPY_FLOOR", "FmpyVersionError", "check_fmpy", "functions", "raw_call", "raw_entry",
           "is_pythonfmu", "drop_pythonfmu_state", "logger_callbacks"]

#: The oldest fmpy with ``FMU2Slave._functions`` (pyproject.toml's floor).
FMPY_FLOOR = "0.3.26"

_CALLBACKS = []       # (fmi2CallbackFunctions, logger) kept alive (see logger_callbacks)


class FmpyVersionError(RuntimeError):
    """The installed fmpy does not bind the FMI functions the way this module reads them."""


def check_fmpy(fmu):
    """Raise FmpyVersionError unless ``fmu`` (an FMU2Slave) has fmpy's table of bound FMI
    functions; return the table."""
    table = getattr(fmu, "_functions", None)
    if not isinstance(table, dict):
        raise FmpyVersionError(
            f"rifi needs fmpy >= {FMPY_FLOOR} (<0.4): it calls the FMI functions through "
            f"FMU2Slave._functions, which fmpy {getattr(fmpy, '__version__', '?')} (installed "
            f"at {fmpy.__file__}) does not have; pip install 'fmpy>={FMPY_FLOOR},<0.4'")
    return table


def functions(fmu):
    """The FMU's bound entry points, fmpy's own: ``{"fmi2DoStep": ctypes function, ...}``
    with argtypes and restype set (plain Python numbers are converted; the status is
    returned, never raised)."""
    return check_fmpy(fmu)


def is_pythonfmu(fmu):
    """Whether the FMU's binary is pythonfmu's (it exports ``finalizePythonInterpreter``)."""
    return hasattr(fmu.dll, "finalizePythonInterpreter")


def raw_entry(fn, hold_gil=False):
    """An FMI entry point for the loop, without argtypes (the loop passes ctypes objects, so
    nothing needs converting; ~0.6 us less a call).  hold_gil: call it with the GIL held
    (PYFUNCTYPE; ~0.4 us less a call), for a pythonfmu FMU, which takes the GIL back at
    once.  Other FMUs are called with it released: one that logs from a worker thread
    while its doStep waits would otherwise deadlock."""
    addr = ctypes.cast(fn, ctypes.c_void_p).value
    if hold_gil:
        return ctypes.PYFUNCTYPE(ctypes.c_int)(addr)
    raw = type(fn)(addr)
    raw.restype = ctypes.c_int
    return raw


def raw_call(fmu, fname, hold_gil=None):
    """``fname`` (e.g. "fmi2DoStep") of ``fmu`` as a bare function pointer (:func:`raw_entry`);
    hold_gil None: held for a pythonfmu FMU (:func:`is_pythonfmu`), released otherwise."""
    return raw_entry(functions(fmu)[fname], is_pythonfmu(fmu) if hold_gil is None else hold_gil)


def drop_pythonfmu_state(fmu):
    """Release the global ``pyState`` of a pythonfmu 0.7.0 binary now, while the process runs.

    Each libpythonfmu-export copy (one per FMU) holds a static ``std::shared_ptr<PyState>``
    (made on the first fmi2Instantiate; each instance also holds a copy) and an ELF destructor
    ``onLibraryUnload`` that calls ``finalizePythonInterpreter()``, i.e. ``pyState = nullptr``.
    At process exit the C++ static destructor of that shared_ptr runs first (exit handlers,
    __cxa_atexit): it frees the 128-byte control block + PyState but leaves the pointers in
    place; then _dl_fini runs onLibraryUnload, which decrements the use count at offset 8 of
    the freed block.  That write lands in malloc's free-list links of the chunk (the ``bk``
    pointer when the chunk sits in a small/unsorted bin), and the next free that touches the
    list -- libgfortran's close_units at its own fini -- aborts: "corrupted double-linked
    list" (valgrind: invalid read in finalizePythonInterpreter of a block freed by
    __run_exit_handlers, allocated by pythonfmu::createInstance).  Calling the exported
    ``finalizePythonInterpreter()`` ourselves empties the shared_ptr while it is alive:
    live instances keep their own reference, the next fmi2Instantiate makes a new PyState,
    and at exit both the destructor and onLibraryUnload find it empty.  Idempotent; a no-op
    for libraries that do not export the function (not pythonfmu).  Call it before fmpy's
    ``freeInstance`` (which unloads the library) when fmpy frees the instance.
    """
    try:
        fn = fmu.dll.finalizePythonInterpreter
    except AttributeError:
        return
    fn.argtypes = []
    fn.restype = None
    fn()


def logger_callbacks(logger):
    """``fmi2CallbackFunctions`` whose logger is ``logger(env, instance_name, status,
    category, message)`` (bytes or None, as ``fmi2CallbackLoggerTYPE`` passes them; the
    message formatted in C by fmpy's logger proxy when it loads, else the raw format string).
    Kept for the life of the process: an FMU may still call its logger after
    fmi2FreeInstance (a pythonfmu instance can outlive it), and a freed ctypes callback would
    be a jump into freed memory."""
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    # libc's calloc / free themselves, not Python callbacks wrapping them: no interpreter
    # round trip (and no GIL) for each allocation an FMU makes
    cb.allocateMemory = ctypes.cast(calloc, fmi2CallbackAllocateMemoryTYPE)
    cb.freeMemory = ctypes.cast(free, fmi2CallbackFreeMemoryTYPE)
    try:
        from fmpy.logging import addLoggerProxy   # formats the variadic message in C
        addLoggerProxy(ctypes.byref(cb))
    except Exception:  # noqa: BLE001 - without the proxy the raw format string is kept
        pass
    _CALLBACKS.append((cb, logger))
    return cb
