"""scipy's LAPACK dgesv for the controller's small solves, without importing scipy.linalg."""

import importlib.machinery
import importlib.util
import sys

__all__ = ["dgesv"]


def _scipy_dgesv():
    """scipy's LAPACK dgesv (LU solve + pivots: ~1 us, vs ~5 us for np.linalg.solve), loaded
    from its extension module scipy/linalg/_flapack*.so without the scipy.linalg package.

    Why not ``from scipy.linalg.lapack import dgesv``: that import costs a process 0.25-0.8 s
    (scipy.linalg and scipy._lib; measured with -X importtime on the 2-core machines), the
    extension module alone costs start-up time. Why scipy's dgesv at all: it is the
    fastest small solve from Python, and the alternatives measured (numpy's own LAPACK
    through numpy.linalg._umath_linalg, Eigen's PartialPivLU) round differently by ~1e-16,
    which the closed loop of the rigid dual-arm scene grows to 2e-10 in 2.5 s: the outputs
    would no longer be the reference ones to 1e-12 (tests/test_reference_trajectories.py).
    The module is the very one scipy.linalg.lapack uses (registered in sys.modules under its
    name, so a later import of scipy.linalg reuses it); if it cannot be found this way
    (another scipy layout), the ordinary import is used.
    """
    loaded = sys.modules.get("scipy.linalg._flapack")   # scipy.linalg imported before us
    if loaded is not None:
        return loaded.dgesv
    spec = importlib.util.find_spec("scipy")            # locates the package, imports nothing
    if spec is not None and spec.submodule_search_locations:
        for where in spec.submodule_search_locations:
            for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                path = f"{where}/linalg/_flapack{suffix}"
                try:
                    loader = importlib.machinery.ExtensionFileLoader("scipy.linalg._flapack", path)
                    mspec = importlib.util.spec_from_file_location("scipy.linalg._flapack", path,
                                                                   loader=loader)
                    module = importlib.util.module_from_spec(mspec)
                    loader.exec_module(module)
                except (ImportError, OSError):
                    continue
                return module.dgesv
    from scipy.linalg.lapack import dgesv
    return dgesv


dgesv = _scipy_dgesv()
