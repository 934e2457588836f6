"""The impedance law compiled (rifi_law.cpp says what it computes and why), and its thin Python
side: building it, loading it, one controller's handle.

rifi_law.cpp is a CPython extension module, built like the plants' library (plant/native/builder.py:
g++, header-only Pinocchio, cached in ``build/`` under a content key that includes this Python's
headers) by ``make build`` (build_fmus.py), and carried by the FMUs that bundle ``controllers``.

Loading (:func:`load`, :func:`available`) never compiles. The library is used only when it is built
for these sources, for this Python (its extension suffix) and for the Pinocchio this process runs;
otherwise, or with ``RIFI_NATIVE=0`` in the environment, controllers/impedance.py runs the Python
law, which stays the reference (tests/test_native_law.py binds the two).
"""

import importlib.machinery
import importlib.util
import sysconfig
from pathlib import Path

import numpy as np

from plant.native import enabled, model_arrays, se3_array
from plant.native.builder import NativeBuildError, NativeLibrary

__all__ = ["LIBRARY", "NativeBuildError", "build", "record", "load", "available", "enabled",
           "make_law"]

HERE = Path(__file__).resolve().parent
SOURCES = (HERE / "rifi_law.cpp",)
HEADERS = (HERE.parent.parent / "plant" / "native" / "rifi_model.hpp",)
BUILD = HERE / "build"
#: the extension module's file suffix for this Python (.cpython-311-x86_64-linux-gnu.so)
SUFFIX = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
LIBRARY = NativeLibrary(SOURCES, HEADERS, BUILD, "_rifi_law", suffix=SUFFIX,
                        flags=(f"-I{sysconfig.get_paths()['include']}",),
                        what="controllers/native", fallback="the controller runs its Python law")


def build(force=False, log=None):
    """Compile rifi_law.cpp into build/ unless it is there (~40 s the first time); its path."""
    return LIBRARY.build(force, log)


def record():
    """The build record (_rifi_law.json) of the current source, or None."""
    return LIBRARY.record()


_MODULE = []   # [the extension module or None] once looked up


def load():
    """The extension module, or None: not built, built for another Python or Pinocchio, or
    refused by the dynamic loader (an FMU carried to an older C++ runtime)."""
    if _MODULE:
        return _MODULE[0]
    mod = None
    path = LIBRARY.library_path()
    if path is not None and path.name.endswith(SUFFIX):
        import pinocchio as pin
        name = f"{__name__}._rifi_law"
        try:
            loader = importlib.machinery.ExtensionFileLoader(name, str(path))
            spec = importlib.util.spec_from_file_location(name, path, loader=loader)
            mod = importlib.util.module_from_spec(spec)
            loader.exec_module(mod)
        except (ImportError, OSError):
            mod = None
        if mod is not None and mod.pinocchio_version() != pin.__version__:
            mod = None
    _MODULE.append(mod)
    return mod


def available():
    """Whether the compiled law will be used: built, loadable, not disabled by RIFI_NATIVE=0."""
    return enabled() and load() is not None


def make_law(model, frame, dual, arm_index, sample_period, grasp, det_pass, tol):
    """A compiled law (rifi_law.cpp's Law) for the arm's pin.Model and tool frame (a pin.Frame),
    or None when it is not available or does not cover the model (plant.native.model_arrays)."""
    if not available():
        return None
    from plant.native import NativeUnsupported
    try:
        nj, parent, types, axis, place, inert, _, _ = model_arrays(model)
    except NativeUnsupported:
        return None
    if model.nq != 6 or model.nv != 6:
        return None
    return load().Law(nj, parent, types, axis, place, inert, int(frame.parentJoint),
                      se3_array(frame.placement), bool(dual), int(arm_index), float(sample_period),
                      np.ascontiguousarray(grasp.p_g, dtype=float),
                      np.ascontiguousarray(grasp.R_g, dtype=float), float(det_pass), float(tol))
