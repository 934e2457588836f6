"""The set-up of one arm's impedance controller and what it keeps between samples.

:class:`ArmControllerSetup` builds, from a ControllerParams (controllers/impedance_params.py),
the nominal kinematics (a plant.robot.Arm without friction), the estimator of eq. 8 and its
history (controllers/tde.py), the grasp, the inverse of D_bar and the impedance's buffers (M^-1
of the diagonal and full forms, D_bar^-1 / kappa of the kappa form); it holds the sample count,
the trajectory in use, the last set-point and the pending sample of the last evaluation, and
changes the tunable parameters (TUNABLE), commits a sample and saves and restores the state.
controllers.impedance.ArmController is this plus the law of eqs. 11, 18, 19 and 24.
"""

import copy
import dataclasses

import numpy as np

from controllers.errors import ControllerError
from controllers.impedance_params import TUNABLE, ControllerParams, ControllerState, field_equal
from controllers.native import make_law
from controllers.tde import TimeDelayEstimator
from controllers.trajectory import RigidGrasp
from plant.robot import Arm

__all__ = ["ArmControllerSetup", "SINGULAR_TOL"]


# J counts as singular when |det J| / prod(column norms) < SINGULAR_TOL (Hadamard ratio,
# 1 for orthogonal columns, 0 for singular J). For the PUMA 560 this is |q5| below ~1e-6 rad
# at the wrist singularity.
SINGULAR_TOL = 1e-8


def _jacobian_frobenius_bound(model, fid):
    """An upper bound of |J|_F^2 of frame fid's Jacobian (LOCAL_WORLD_ALIGNED) over every q, for a
    chain of revolute joints: column i is [w_i x r_i; w_i] with |w_i| = 1 and r_i from joint i
    to the frame, |r_i| <= the sum of the translations of the placements after joint i and of
    the frame's (the triangle inequality), so |J_i|^2 <= |r_i|^2 + 1. 1 % above, for rounding."""
    t = [float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(2, model.njoints)]
    t.append(float(np.linalg.norm(model.frames[fid].placement.translation)))
    return 1.01 * sum(sum(t[i:]) ** 2 + 1.0 for i in range(len(t)))


class ArmControllerSetup:
    """The parameters, the buffers and the state of one arm's controller (module docstring);
    controllers.impedance.ArmController adds the law."""

    def __init__(self, params=None):
        params = ControllerParams() if params is None else params
        if not isinstance(params, ControllerParams):
            raise ControllerError(f"params must be a ControllerParams, got {type(params).__name__}")
        self.arm = Arm(params.robot, pedestal=params.pedestal, tool=params.tool, base=params.base,
                       friction=False)   # nominal kinematics only
        self._model = self.arm.model
        self._data = self._model.createData()
        self._fid = self.arm.tool_frame
        self._zero6 = np.zeros(6)
        self._det_pass = SINGULAR_TOL * (_jacobian_frobenius_bound(self._model, self._fid) / 6.0) ** 3
        self._grasp = RigidGrasp(params.grasp)
        self._dual = params.mode == "dual"
        self._tde = TimeDelayEstimator(params.D_bar, params.sample_period, params.tau_initial)
        self._D_diag = params.D_bar.ndim == 1
        self._Dbar_inv = 1.0 / params.D_bar if self._D_diag else np.linalg.inv(params.D_bar)
        # the compiled law (controllers/native), where it covers this arm (a diagonal D_bar), else
        # None; _fast_on: it covers the current form of M too (set by _set_impedance)
        self._fast = (make_law(self._model, self._model.frames[self._fid], self._dual,
                               params.arm_index, params.sample_period, self._grasp, self._det_pass,
                               SINGULAR_TOL) if self._D_diag else None)
        self._hist_native = False   # the history of eq. 8 is the compiled law's (not self._tde's)
        self._set_impedance(params)
        self._k = 0
        self._traj = None
        self._traj_samples = None   # TrajectorySamples of the trajectory in use (a cache)
        self._kin_cache = None      # (sample, q, ArmController._kin(q))
        self._last_sp = None
        self._pending = None

    # --- parameters ------------------------------------------------------------------------
    @property
    def params(self):
        return self._params

    @property
    def sample(self):
        """Number of committed samples k; the next evaluation is at t_k = k h."""
        return self._k

    @property
    def time(self):
        """t_k = k h (from the sample count, never accumulated)."""
        return self._k * self._params.sample_period

    def _set_impedance(self, p):
        self._params = p
        self._form = p.impedance_form
        if p.impedance_form == "diagonal":
            self._Minv = np.diag(np.r_[np.full(3, 1.0 / p.m_trans), np.full(3, 1.0 / p.m_rot)])
        elif p.impedance_form == "full":
            self._Minv = np.linalg.inv(p.M_full)
        else:
            self._Minv = None   # kappa form: recomputed from J every sample
            self._Dik = self._Dbar_inv / p.kappa   # D_bar^-1 / kappa
        self._ratios = p.B_full is None and p.K_full is None
        self._neg_tau_max = -p.tau_max
        # b in every element: b * qd as an array product (the same numbers as the float times
        # the array, without numpy's conversion of the scalar at each call)
        self._b_n = np.full(6, float(p.b_ratio))
        self._B = p.B_full
        self._K = p.K_full
        self._fast_on = (self._fast is not None and self._form == "kappa" and self._ratios)
        if self._fast_on:
            self._fast.set_gains(float(p.b_ratio), float(p.k_ratio), self._tde._Dh2, self._Dik,
                                 p.D_bar, p.tau_max)

    def set_params(self, params):
        """Change tunable parameters (TUNABLE) between samples; histories are kept."""
        if not isinstance(params, ControllerParams):
            raise ControllerError(f"params must be a ControllerParams, got {type(params).__name__}")
        for f in dataclasses.fields(ControllerParams):
            if f.name not in TUNABLE and not field_equal(getattr(params, f.name),
                                                         getattr(self._params, f.name)):
                raise ControllerError(f"parameter {f.name} is fixed; it cannot change from "
                                      f"{getattr(self._params, f.name)!r} to "
                                      f"{getattr(params, f.name)!r} after construction")
        self._set_impedance(params)
        self._pending = None

    # --- the sample -----------------------------------------------------------------------
    @property
    def evaluated(self):
        """True when this sample has been evaluated and not yet committed."""
        return self._pending is not None

    def commit(self):
        """Advance one sample using the last evaluate(): q_k and tau_k become history."""
        pend = self._pending
        if pend is None:
            raise ControllerError("commit() needs a preceding evaluate() at this sample")
        q, tau, self._traj, self._last_sp, native = pend
        if native and self._hist_native:
            self._fast.commit()              # the compiled law keeps the history
        else:
            self._history_to_python()
            # own: both arrays are this sample's, nobody else's
            self._tde.update(np.array(q, dtype=float), np.array(tau, dtype=float), own=True)
        self._k += 1
        self._pending = None

    def _history_to_python(self):
        """The history of eq. 8 back in self._tde if the compiled law holds it."""
        if self._hist_native:
            self._tde.set_history(*self._fast.history())
            self._hist_native = False

    def _history_to_native(self):
        """The history of eq. 8 handed to the compiled law; False if there is none yet."""
        if not self._hist_native:
            hist = self._tde.history()
            if hist is None:
                return False
            self._fast.set_history(*hist)
            self._hist_native = True
        return True

    # --- state ----------------------------------------------------------------------------
    def get_state(self):
        """Deep copy of all state: parameters, TDE history, trajectory, set-point, counter."""
        self._history_to_python()
        return ControllerState(self._params, self._k, self._tde.get_state(),
                               copy.deepcopy(self._traj), None if self._last_sp is None
                               else np.array(self._last_sp), copy.deepcopy(self._pending))

    def tde_state(self):
        """A copy of the history of eq. 8 alone (controllers.tde.TDEState): get_state()'s
        ``tde`` without copying the rest (the exact linearisation reads it at every probe)."""
        self._history_to_python()
        return self._tde.get_state()

    def set_tde_state(self, tde):
        """Replace the history of eq. 8 (a TDEState) and drop the pending sample; the rest of
        the state (parameters, sample count, trajectory, set-point) stays as it is: set_state()
        with only ``tde`` and ``pending`` changed, without rebuilding the trajectory's samples."""
        self._tde.set_state(tde)
        self._hist_native = False
        self._kin_cache = None
        self._pending = None

    def set_state(self, state):
        """Restore a state from get_state() (of a controller with the same fixed parameters)."""
        if not isinstance(state, ControllerState):
            raise ControllerError(f"state must be a ControllerState, got {type(state).__name__}")
        self.set_params(state.params)
        self._k = int(state.sample)
        self._tde.set_state(state.tde)
        self._hist_native = False
        self._kin_cache = None
        self._traj = copy.deepcopy(state.trajectory)
        self._last_sp = None if state.last_setpoint is None else np.asarray(
            state.last_setpoint, dtype=float).tolist()
        self._pending = copy.deepcopy(state.pending)
