"""The compiled sub-step loops of the plants (the C++ sources here say what they compute and why)
and their thin Python side: building them, loading them, one plant's handle.

What is compiled: the dual-arm plant's rigid grasp (free or clamped rod, rigid or flexible
joints) and its compliant grasp with rigid sensors or the sensor spring alone (rigid joints);
the single arm's weld and compliant surface (rigid joints, rigid sensor). rifi_dynamics.cpp
holds the model, the C API and the constraint loop, rifi_contact.cpp the compliant surface,
rifi_springs.cpp the grasp springs, rifi_plant.hpp what they share. Every other case runs the
plants' Python loops (which stay the reference).

Building (:func:`build`, plant/native/builder.py): g++ on the three sources in parallel, linked
into one library, header-only Pinocchio; cached in ``build/`` beside this file under a content
key, with ``rifi_dynamics.json`` naming the current one. ``make build`` (build_fmus.py) builds it,
and the FMUs that bundle ``plant`` carry it in their ``plant/native/build/``.

Loading (:func:`load`, :func:`available`) never compiles: a hot path only ever finds the library
built for these sources and for the Pinocchio it runs with, or falls back to the Python loop.
``RIFI_NATIVE=0`` in the environment forces the Python loop (comparisons, benchmarks).
"""

import ctypes
import os
from collections import namedtuple
from pathlib import Path

import numpy as np

from ..errors import PlantError
from .builder import NativeBuildError, NativeLibrary

__all__ = ["NativeBuildError", "NativeUnsupported", "LIBRARY", "SOURCE", "SOURCES", "HEADERS",
           "BUILD", "build", "record", "library_path", "load", "available", "enabled", "se3_array", "Dynamics",
           "ContactSpec", "SpringSpec"]

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "rifi_dynamics.cpp"
#: the translation units compiled into the one library, and the headers they share (all of them
#: in the content key; fmus/_bundle.py bundles both suffixes)
SOURCES = (SOURCE, HERE / "rifi_contact.cpp", HERE / "rifi_springs.cpp")
HEADERS = (HERE / "rifi_plant.hpp", HERE / "rifi_model.hpp")
BUILD = HERE / "build"
LIBRARY = NativeLibrary(SOURCES, HEADERS, BUILD, "rifi_dynamics")
N_OUT = 25         # the out buffer: see Dynamics
#: pin joint short names -> rifi_dynamics.cpp's type codes (plant/robot_model.py's joints + the rod)
JOINT_CODES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2,
               "JointModelRevoluteUnaligned": 3, "JointModelPX": 4, "JointModelPY": 5,
               "JointModelPZ": 6, "JointModelPrismaticUnaligned": 7, "JointModelFreeFlyer": 8}


class NativeUnsupported(PlantError):
    """A model the native loop does not cover (the Python loop runs it)."""


# --- building (plant/native/builder.py) ---------------------------------------------------------
def build(force=False, log=None):
    """Compile the sources into build/ unless the library of these sources, compiler, flags and
    headers is there; return its path. NativeBuildError if g++ or the headers are absent."""
    return LIBRARY.build(force, log)


def record():
    """The build record (rifi_dynamics.json) if it names a library of the current sources that
    exists, else None (no compiler or pinocchio needed: what the FMU bundler copies)."""
    return LIBRARY.record()


# --- loading ------------------------------------------------------------------------------------
_LIB = []   # [CDLL or None] once looked up


def enabled():
    """False when RIFI_NATIVE=0 asks for the Python loop."""
    return os.environ.get("RIFI_NATIVE", "1").strip() != "0"


def library_path():
    """The built library of these sources, or None (never compiles)."""
    return LIBRARY.library_path()


def load():
    """The loaded library (ctypes), or None if it is not built, cannot be loaded here (an FMU
    carried to a machine whose C++ runtime is older than the build machine's: the dynamic
    loader refuses it) or was built for another Pinocchio than the one this process runs (its
    numbers would not be the Python loop's). None: the Python loop runs."""
    if _LIB:
        return _LIB[0]
    lib = None
    path = library_path()
    if path is not None:
        import pinocchio as pin
        try:
            lib = ctypes.CDLL(str(path))
        except OSError:
            _LIB.append(None)
            return None
        lib.rd_version.restype = ctypes.c_char_p
        if lib.rd_version().decode() != pin.__version__:
            lib = None
        else:
            _declare(lib)
    _LIB.append(lib)
    return lib


def available():
    """Whether the native loop will be used: built, loadable, and not disabled by RIFI_NATIVE=0."""
    return enabled() and load() is not None


def _declare(lib):
    vp, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    p = ctypes.c_void_p   # addresses are passed as ints (pre-computed once)
    lib.rd_error.restype = ctypes.c_char_p
    lib.rd_create.restype = vp
    lib.rd_create.argtypes = [i, p, p, p, p, p, p, p, i, p, p, p, p, d, d, i, i]
    lib.rd_set_friction.argtypes = [vp, p, p, p, d]
    lib.rd_set_flexible.argtypes = [vp, p, p, p]
    lib.rd_add_frame.argtypes = [vp, i, p]
    lib.rd_set_contact.argtypes = [vp, i, p, p, d, d, d]
    lib.rd_set_springs.argtypes = [vp, p, p, p, p, p, p, p, i, i]
    lib.rd_bind.argtypes = [vp, p, p, p, p, p, p]
    lib.rd_advance.argtypes = [vp, i, i, d]
    lib.rd_poses.argtypes = [vp, i]
    lib.rd_destroy.argtypes = [vp]


def _addr(a):
    return a.ctypes.data


def se3_array(M):
    """A pin.SE3 as the 12 doubles the C++ side reads (rifi_model.hpp se3: R row-major, then p)."""
    return np.concatenate([M.rotation.reshape(-1), M.translation])


def model_arrays(model):
    """The arrays rd_create rebuilds a pin.Model from (NativeUnsupported for another joint)."""
    nj = model.njoints - 1
    parent = np.array([model.parents[i] for i in range(1, nj + 1)], dtype=np.intc)
    names = [model.joints[i].shortname() for i in range(1, nj + 1)]
    if any(n not in JOINT_CODES for n in names):
        raise NativeUnsupported(f"joint types {sorted(set(names) - set(JOINT_CODES))}")
    types = np.array([JOINT_CODES[n] for n in names], dtype=np.intc)
    axis = np.zeros(3 * nj)
    for k, n in enumerate(names):
        if n.endswith("Unaligned"):
            axis[3 * k:3 * k + 3] = model.joints[k + 1].extract().axis
    place = np.concatenate([se3_array(model.jointPlacements[i]) for i in range(1, nj + 1)])
    inert = np.concatenate([np.r_[Y.mass, Y.lever, Y.inertia.reshape(-1)]
                            for Y in (model.inertias[i] for i in range(1, nj + 1))])
    return nj, parent, types, axis, place, inert, np.array(model.armature, dtype=float), \
        np.array(model.gravity.linear, dtype=float)


#: the single arm's compliant surface (rifi_contact.cpp): the tool frame (a pin.Frame), the unit
#: normal (3), n . p_surface, the contact stiffness k and damping c
ContactSpec = namedtuple("ContactSpec", "frame normal offset k c")
#: the dual arm's grasp springs (rifi_springs.cpp): the tool frames and the rod's grasp frames
#: (pin.Frames; grasp None when the rod is clamped), the fixed grasp poses in world (two pin.SE3,
#: clamped), K and C (12 each), end_force (the sensor spring alone: its force is end_force's)
SpringSpec = namedtuple("SpringSpec", "tool grasp fixed K C end_force")


def _frames12(frames):
    return np.concatenate([se3_array(f.placement) for f in frames])


class Dynamics:
    """One plant's handle on the native loop, with its buffers bound once.

    model: the pin.Model; cmodels: CONTACT_6D constraint models (LOCAL; at most 2) with
    Baumgarte (kp, kd), integrated by constraint dynamics (the dual rigid grasp, the weld);
    frames: the pin.Frames whose world poses poses() returns; friction: a
    plant.robot_model.Friction (on the links, or on the motors with flexible) or None;
    flexible: a plant.flexible_joints.FlexibleJoints or None; free: the rod is a free flyer; na:
    the actuated joints (the first na of v; tau has na values); contact: a ContactSpec (the
    compliant surface, no constraints) or None; springs: a SpringSpec (the grasp springs, no
    constraints) or None.

    state[k] (k = 0, 1): [q, v, theta, w]; q[k], v[k], theta[k], w[k] are views of it. advance(k,
    n, h) integrates from state[k] into state[1 - k]; out (N_OUT) after it:

    * constraints: [wrench of constraint 0 (6), of constraint 1 (6), drift, lambda_c (6 each)];
    * contact: [wrench on the surface (6), 0 (6), in_contact (1.0 or 0.0), fn];
    * springs: [wrenches on the rod (12), drift at the new q, the springs' forces w (12)].
    """

    def __init__(self, model, cmodels, kp, kd, frames, friction=None, flexible=None, free=True, na=12,
                 contact=None, springs=None):
        self._args = (model, cmodels, kp, kd, frames, friction, flexible, free, na, contact, springs)
        lib = load()
        if lib is None:
            raise NativeUnsupported("the native library is not built (make build)")
        self._lib = lib
        nj, parent, types, axis, place, inert, arm, grav = arrays = model_arrays(model)
        c1 = np.array([c.joint1_id for c in cmodels], dtype=np.intc)
        c2 = np.array([c.joint2_id for c in cmodels], dtype=np.intc)
        p1 = np.concatenate([se3_array(c.joint1_placement) for c in cmodels] or [np.zeros(0)])
        p2 = np.concatenate([se3_array(c.joint2_placement) for c in cmodels] or [np.zeros(0)])
        self._keep = (arrays, c1, c2, p1, p2)
        h = lib.rd_create(nj, _addr(parent), _addr(types), _addr(axis), _addr(place), _addr(inert),
                          _addr(arm), _addr(grav), len(cmodels), _addr(c1), _addr(p1), _addr(c2),
                          _addr(p2), float(kp), float(kd), int(bool(free)), int(na))
        if not h:
            raise PlantError(f"native dynamics: {lib.rd_error().decode()}")
        self._h = h
        if friction is not None:
            fr = [np.ascontiguousarray(x, dtype=float) for x in (friction.visc, friction.mid, friction.half)]
            lib.rd_set_friction(h, *map(_addr, fr), float(friction.inv_v0))
        if flexible is not None:
            fx = [np.ascontiguousarray(x, dtype=float) for x in (flexible.K, flexible.D, flexible.Binv)]
            lib.rd_set_flexible(h, *map(_addr, fx))
        for f in frames:
            M = se3_array(f.placement)   # referenced until the call returns (rd_add_frame copies it)
            lib.rd_add_frame(h, int(f.parentJoint), _addr(M))
        if contact is not None:
            self._check(lib.rd_set_contact(h, int(contact.frame.parentJoint), _addr(se3_array(contact.frame.placement)),
                                           _addr(np.ascontiguousarray(contact.normal, dtype=float)),
                                           float(contact.offset), float(contact.k), float(contact.c)))
        if springs is not None:
            self._set_springs(springs)
        nq, nv = model.nq, model.nv
        self.nq, self.nv, self.na, self.n_frames = nq, nv, na, len(frames)
        self.state = (np.zeros(nq + nv + 2 * na), np.zeros(nq + nv + 2 * na))
        self.q = tuple(s[:nq] for s in self.state)
        self.v = tuple(s[nq:nq + nv] for s in self.state)
        self.theta = tuple(s[nq + nv:nq + nv + na] for s in self.state)
        self.w = tuple(s[nq + nv + na:] for s in self.state)
        self.tau = np.zeros(na)
        self.out = np.zeros(N_OUT)
        self.poses_out = np.zeros(7 * len(frames))
        self.qpose = np.zeros(nq)
        lib.rd_bind(h, _addr(self.state[0]), _addr(self.state[1]), _addr(self.tau), _addr(self.out),
                    _addr(self.poses_out), _addr(self.qpose))
        self._advance = lib.rd_advance
        self._poses = lib.rd_poses

    def _set_springs(self, sp):
        tool = np.array([f.parentJoint for f in sp.tool], dtype=np.intc)
        free = sp.grasp is not None
        grasp = np.array([f.parentJoint for f in sp.grasp] if free else [0, 0], dtype=np.intc)
        gplace = _frames12(sp.grasp) if free else np.zeros(24)
        fixed = np.concatenate([se3_array(M) for M in sp.fixed])
        K, C = (np.ascontiguousarray(x, dtype=float) for x in (sp.K, sp.C))
        self._check(self._lib.rd_set_springs(self._h, _addr(tool), _addr(_frames12(sp.tool)), _addr(grasp),
                                             _addr(gplace), _addr(fixed), _addr(K), _addr(C), int(free),
                                             int(bool(sp.end_force))))

    def _check(self, rc):
        if rc < 0:
            raise PlantError(f"native dynamics: {self._lib.rd_error().decode()}")
        return rc

    def slot(self, q, v, theta=None, w=None):
        """k such that (q, v, theta, w) are state[k]'s views; else they are copied into state[0]."""
        for k in (0, 1):
            if q is self.q[k] and v is self.v[k] and (theta is None or (theta is self.theta[k]
                                                                        and w is self.w[k])):
                return k
        self.q[0][:] = q
        self.v[0][:] = v
        if theta is not None:
            self.theta[0][:] = theta
            self.w[0][:] = w
        return 0

    def advance(self, k, n, h):
        """n sub-steps h from state[k] (tau held) into state[1 - k]: 0, or 1 if not finite."""
        rc = self._advance(self._h, k, n, h)
        if rc < 0:
            raise PlantError(f"native dynamics: {self._lib.rd_error().decode()}")
        return rc

    def poses(self, q):
        """The frames' poses at q as one list of 7 floats per frame (frame_pose_list's numbers)."""
        k = 0 if q is self.q[0] else 1 if q is self.q[1] else 2
        if k == 2:
            self.qpose[:] = q
        if self._poses(self._h, k) < 0:
            raise PlantError(f"native dynamics: {self._lib.rd_error().decode()}")
        return self.poses_out.tolist()

    def __deepcopy__(self, memo):
        """A handle of its own (two owners of one would free it twice)."""
        return Dynamics(*self._args)

    def __reduce__(self):
        return Dynamics, self._args

    def __del__(self):
        h, self._h = getattr(self, "_h", None), None
        if h:
            self._lib.rd_destroy(h)
