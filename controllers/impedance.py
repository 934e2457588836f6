"""Robust internal-force-based impedance control of one arm (eqs. 11, 18, 19, 24).

One ArmController per arm, sampled with period h. At sample k (time t_k = k h) it reads
the joint positions q_k and its own wrench sensor f_k (and, in dual mode, the peer's
wrench and end-effector pose) and returns tau_k, which the plant holds over
[t_k, t_k+1): the one-sample delay of eqs. 27 and 31.

    H_hat_k = tau_{k-1} - D_bar qdd_{k-1}                         (eq. 8, tde.py)
    nu      = xdd_d + M^-1 (B dxd + K dx - df)                    (eq. 18)
    u       = J^-1 (nu - Jdot qd)                                 (eq. 11)
    tau     = D_bar u + H_hat                                     (eq. 19; eq. 24 single arm)

with dx = x_d - x (position error, and the axis-angle vector of R_d R^T for orientation),
dxd = xd_d - J qd, and

* single mode (eq. 24): df = f - f_d, the total wrench error, f_d = ``xi`` in world axes;
* dual mode (eq. 19):   df = f_Ii - f_Iid, the internal wrench error of this arm. f_Ii is
  eq. 14 for n = 2 (eq. 33) from the own and the peer's sensor wrench; f_Iid = B_I xi
  (eq. 17) with xi rotated from object to world axes by the object rotation.

The inertia M (eq. 13) takes three forms: ``kappa`` M = kappa J^-T D_bar J^-1, recomputed
every sample (its inverse is (1/kappa) J D_bar^-1 J^T, so no inverse is formed);
``diagonal`` M = diag(m_trans I3, m_rot I3); ``full`` a given SPD 6x6. B and K are
b_ratio M and k_ratio M (section V: 62.9 and 631, the same bandwidth for every M), in
which case M^-1 B = b_ratio I and M^-1 K = k_ratio I; or given directly (B_full, K_full).

Trajectory: the set-point (object pose in dual mode, tool pose in single mode) is a goal.
All zeros means "no goal": the desired pose holds the pose measured at the first sample
(or, after a motion, its goal). A set-point different from the previous one starts a
quintic + slerp of ``motion_duration`` from the current desired pose (trajectory.py). In
dual mode each controller maps the object trajectory to its own end-effector trajectory
through its rigid grasp (section V-C) and computes p_i and p_peer (eq. 16) from its own
end-effector pose and grasp (the object origin) and the peer's end-effector position.

Torques are saturated to +-tau_max; the TDE is fed the saturated (applied) torque, and
the diagnostics report which joints saturated.

Start (``tde_start``): eq. 8 needs the torque of the sample before the first one, which
does not exist. The paper does not say how its controller started; a real arm is held by
its brakes or a position servo before the impedance law takes over. ``"static"`` (default)
takes H_hat_0 as the static load at rest, g(q_0) + J^T f_0, from the nominal gravity model
and the measured wrench (the only use of a dynamic model, once); from sample 1 on the
estimate is eq. 8 alone. ``"tau_initial"`` takes H_hat_0 = ``tau_initial`` (zeros: the bare
start, a transient of about 65 N on the surface while H_hat converges, eq. 23). `rifi reproduce`
lists the default among its set-up choices and deviations.

With the paper's D_bar the linearised free-space law (no contact, kappa = 2) is stable only
with the plant's joint friction: spectral radius 0.945 with it, 1.093 without
(cosim.theory.predict.free_space_radius; the report's finding ``free_space.*``).

Diagnostics in single mode: ``internal_wrench`` is the measured wrench f, ``internal_wrench_desired``
is f_d (= xi), ``xi_measured`` is f (world axes), ``force_error`` is f - f_d.
In dual mode ``xi_measured`` is J_o2^T f_I2 = -J_o1^T f_I1 in object axes (eq. 17 inverted),
``desired_pose`` the object's and ``desired_ee_pose`` this arm's desired tool pose.

FMU use: ``evaluate`` may be called any number of times per sample (lazy outputs); the
sample is advanced by ``commit`` (doStep). ``evaluate_flat`` is ``evaluate`` with the FMU's
lists in and out (tau and the output diagnostics in table order, no dict, no arrays per
output); both run the same law, so the numbers are the same to the bit.
``ee_pose(q)`` gives share_ee_pose without an evaluation; ``set_params`` changes the
tunable parameters (TUNABLE) between samples.

The compiled law (controllers/native, ``_law_fast``) takes the samples it covers: the kappa
form with the ratios and a diagonal D_bar (the default), from the second sample on; ``_law``
here takes every other sample and is the reference (tests/test_native_law.py: the same numbers
to rounding). The history of eq. 8 is kept by whichever ran last (impedance_setup's
_history_to_python / _history_to_native move it).

The parameters and their checks (ControllerParams, make_D_bar, PeerData, ControllerState,
SECTION_V_D_BAR, TUNABLE) are in controllers/impedance_params.py, the set-up and the buffers kept
between samples (the TDE's history, the trajectory, the pending sample, commit, set_params,
get_state / set_state) in controllers/impedance_setup.py; this module re-exports their names.

Cost per sample on the development machine: dual-arm evaluate_flat ~3.6 us with the compiled
law (of which the C++ call ~2 us), ~20-35 us with this module's during a motion (~60 us with
the inputs as arrays and eqs. 14-17 building arrays, ~85 us before the 6-vector algebra of
eqs. 9, 11, 18 moved to Python floats). Pinocchio kinematics ~3 us and one LAPACK LU ~1 us;
the rest is Python/numpy call overhead, about 0.5-1 us per numpy call on a 6-vector, which is
why the Python path keeps their number small.
"""

import dataclasses
import math
from operator import sub

import numpy as np
import pinocchio as pin

from controllers.errors import ControllerError
from controllers.impedance_params import (SECTION_V_D_BAR, TUNABLE, ControllerParams,  # noqa: F401
                                          ControllerState, PeerData, make_D_bar)
from controllers.impedance_setup import SINGULAR_TOL, ArmControllerSetup
from controllers.internal_force import arm_internal_floats
from controllers.lapack import dgesv
from controllers.trajectory import ObjectTrajectory, TrajectorySamples, rt_to_pose

__all__ = [
    "ControllerParams",
    "ArmController",
    "PeerData",
    "ControllerState",
    "make_D_bar",
    "SECTION_V_D_BAR",
    "SINGULAR_TOL",
    "TUNABLE",
]


def _clip_minmax(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


try:   # the clip ufunc np.clip calls (one ufunc call, the same selection as min(max()))
    from numpy._core.umath import clip as _clip
except ImportError:   # numpy 1.x
    try:
        from numpy.core.umath import clip as _clip
    except ImportError:
        _clip = _clip_minmax


def _vec(name, v, n):
    """v as a new (n,) float array (diagnostics never alias the caller's buffers), finite."""
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ControllerError(f"{name} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise ControllerError(f"{name} must have shape ({n},), got {np.shape(v)}")
    if not math.isfinite(sum(a.tolist())) and not np.isfinite(a).all():   # the sum: the cheap test
        raise ControllerError(f"{name} must be finite, got {a.tolist()}")
    return a


def _float_list(name, v, n):
    """The FMU's input list of n floats as it is, after one finite test (else as _vec)."""
    if type(v) is list and len(v) == n:
        try:
            if math.isfinite(sum(v)):   # NaN or inf anywhere makes the sum non-finite
                return v
        except TypeError:
            pass
    return _vec(name, v, n).tolist()


_SINGLE_INPUTS = (("q", 6), ("wrench", 6), ("setpoint", 7), ("xi", 6))
_DUAL_INPUTS = _SINGLE_INPUTS + (("peer.wrench", 6), ("peer.ee_pose", 7))


def _input_lists(specs, values):
    """:func:`_float_list` of each value ((name, n) in specs), with one finite test for all
    in the usual case (FMU lists of finite floats); otherwise one by one, so that an error
    names the input."""
    total = 0.0
    try:
        for v, (_, n) in zip(values, specs):
            if type(v) is not list or len(v) != n:
                break
            total += sum(v)   # NaN or inf anywhere makes the total non-finite
        else:
            if math.isfinite(total):
                return values
    except TypeError:
        pass
    return [_float_list(name, v, n) for v, (name, n) in zip(values, specs)]


def _pose(M):
    """7-vector [p, quat (qw >= 0)] of a pin.SE3 (the quaternion of trajectory.matrix_to_quat)."""
    pose = pin.SE3ToXYZQUAT(M)
    if pose[6] < 0.0:
        pose[3:] = -pose[3:]
    return pose


@dataclasses.dataclass(slots=True)
class LawOutput:
    """What the law computes at one sample (ArmController._law), for evaluate() and
    evaluate_flat(). The vectors are lists of floats unless noted, not always new ones
    (single mode: internal_wrench is the wrench input; a held pose is the trajectory's).

    A slotted dataclass, not frozen (a frozen one takes ~1 us to build): building it and
    reading the nine fields evaluate_flat() needs costs ~35 ns more than a tuple and its
    unpacking, a NamedTuple ~130 ns.
    """

    tau: np.ndarray                  # (6,) saturated joint torque (eq. 19 / 24), N m
    tau_demand: np.ndarray           # (6,) the torque before saturation
    internal_wrench: list            # f_I (eqs. 14/33; single mode: the measured wrench f)
    internal_wrench_desired: list    # f_Id (eq. 17; single mode: f_d = xi)
    xi_measured: list                # dual: J_o^T f_I in object axes; single: f
    desired_pose: list               # 7: the desired object pose (dual) or tool pose (single)
    desired_ee_position: list        # 3: the desired end-effector position
    desired_ee_rotation: np.ndarray  # (3, 3) R_d, the desired end-effector rotation
    position_error: list             # 3: desired minus measured position (object or tool)
    orientation_error: float         # |log3(R_d R^T)|, rad
    H_hat: np.ndarray                # (6,) the estimate of eq. 8 (this sample's cached array)
    force_error: list                # df = f_I - f_Id (eq. 13 / 24)
    tool_placement: pin.SE3          # oMf, the measured tool pose (nominal kinematics)
    time: float                      # t_k = k h


class ArmController(ArmControllerSetup):
    """The law of eq. 19 (dual) or eq. 24 (single) for one PUMA 560, sampled every h.

    Use ``step`` in-process, or ``evaluate`` (no side effect, may be called many times
    per sample) followed by ``commit`` (advance one sample with the last evaluation) as
    the FMU does: outputs are computed lazily from the current inputs, doStep commits.
    """

    # --- kinematics -----------------------------------------------------------------------
    def ee_pose(self, q):
        """Tool pose in world (7-vector) from q with the nominal kinematics (share_ee_pose)."""
        return np.array(self.ee_pose_list(q))

    def ee_pose_list(self, q):
        """:meth:`ee_pose` as a list of 7 floats (the FMU's share_ee_pose; the compiled law's
        kinematics when it runs, the same placement to the bit)."""
        q = _float_list("q", q, 6)
        if self._fast is not None:
            return self._fast.ee_pose(q)
        return _pose(self._kin(q)[3]).tolist()

    def _kin(self, q):
        """(q array, qd, H_hat, oMf, J, Jdot qd) at this sample for q (6 floats): eq. 8 and
        the kinematics, once per sample and q.  The FMU reads share_ee_pose from the same q
        just before the law: the second call is a look-up.

        One Pinocchio pass: forwardKinematics with (q, qd, 0) gives the placements and the
        classical acceleration Jdot qd of the tool point; the joint Jacobians and the frame's
        placement and Jacobian then come from those placements (no second pass over q)."""
        c = self._kin_cache
        if c is not None and c[0] == self._k and c[1] == q:
            return c[2]
        qa = np.array(q, dtype=float)
        self._history_to_python()
        qd, H_hat = self._tde.velocity_and_estimate(qa)    # eq. 8
        m, d, fid = self._model, self._data, self._fid
        pin.forwardKinematics(m, d, qa, qd, self._zero6)
        Jdqd = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED).vector
        pin.computeJointJacobians(m, d)
        oMf = pin.updateFramePlacement(m, d, fid)
        J = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        out = (qa, qd, H_hat, oMf, J, Jdqd)
        self._kin_cache = (self._k, q[:], out)
        return out

    def _solve(self, q, J, b):
        """J^-1 b by LU; raises ControllerError if J is singular (Hadamard ratio below SINGULAR_TOL)."""
        lu, _, x, info = dgesv(J, b)
        det = abs(math.prod(lu.diagonal().tolist())) if info == 0 else 0.0   # |det J| from the LU
        # prod |J_col| <= (|J|_F^2 / 6)^3 <= (F_max / 6)^3 (AM-GM; F_max bounds |J|_F^2 at every
        # q, controllers.impedance_setup's _jacobian_frobenius_bound): a det above tol times
        # either bound passes without the column norms, the first without |J|_F either (the
        # same decision, fewer calls)
        if det >= self._det_pass or det >= SINGULAR_TOL * (np.vdot(J, J) / 6.0) ** 3:
            return x
        ratio = det / math.sqrt(math.prod(np.add.reduce(J * J).tolist()))   # in [0, 1]
        if not ratio >= SINGULAR_TOL:
            raise ControllerError(f"Jacobian J(q) is singular at q={np.round(q, 6).tolist()} "
                                  f"(|det J|/prod|J_col| = {ratio:.3g} < {SINGULAR_TOL:g})")
        return x

    # --- trajectory -----------------------------------------------------------------------
    def _trajectory(self, t, measured_pose, setpoint):
        """The trajectory to use at t (setpoint: 7 floats); nothing is stored here."""
        traj = self._traj
        if traj is None:   # first sample: hold the measured pose
            traj = ObjectTrajectory(measured_pose, measured_pose, t, 0.0)
        if any(setpoint) and setpoint != self._last_sp:   # list comparison: ~0.1 us
            if not math.hypot(*setpoint[3:]) > 1e-9:
                raise ControllerError(f"setpoint quaternion must be non-zero, got {setpoint}")
            start = traj.evaluate(t).pose()
            traj = ObjectTrajectory(start, setpoint, t, self._params.motion_duration)
        return traj

    # --- the law --------------------------------------------------------------------------
    def evaluate(self, q, wrench, peer=None, setpoint=None, xi=None):
        """tau_k and diagnostics from the inputs at sample k; no side effect on histories.

        Parameters
        ----------
        q : (6,) joint positions (encoders), rad
        wrench : (6,) own sensor wrench, world axes, about the tool point
        peer : PeerData or None
            Dual mode: the peer's wrench (6) and end-effector pose (7); single mode: None.
        setpoint : (7,) pose goal (object in dual mode, tool in single), zeros = hold
        xi : (6,) dual: desired internal wrench, object axes (eq. 17);
             single: desired end-point wrench f_d, world axes (eq. 24)

        Returns
        -------
        tau : (6,) saturated joint torque, N m
        diagnostics : dict of numpy arrays (see the contract; plus ``tau_demand``,
            ``saturated``, ``desired_ee_pose``, ``sample``, ``time``)
        """
        q = _vec("q", q, 6).tolist()
        f = _vec("wrench", wrench, 6).tolist()
        setpoint = [0.0] * 7 if setpoint is None else _vec("setpoint", setpoint, 7).tolist()
        xi = [0.0] * 6 if xi is None else _vec("xi", xi, 6).tolist()
        f_peer = x_peer = None
        if self._dual:
            if peer is None:
                raise ControllerError("peer (PeerData) is required in mode='dual', got None")
            f_peer = _vec("peer.wrench", peer.wrench, 6).tolist()
            x_peer = _vec("peer.ee_pose", peer.ee_pose, 7).tolist()[:3]
        if self._fast_on:
            out = self._law_fast(q, f, f_peer, x_peer, setpoint, xi)
            if out is not None:
                return self._diagnostics_fast(*out)
        r = self._law(q, f, f_peer, x_peer, setpoint, xi)
        tau = r.tau
        desired_pose = np.array(r.desired_pose)
        diagnostics = {
            "ee_pose": _pose(r.tool_placement),
            "internal_wrench": np.array(r.internal_wrench),
            "internal_wrench_desired": np.array(r.internal_wrench_desired),
            "xi_measured": np.array(r.xi_measured),
            "desired_pose": desired_pose,
            "position_error": np.array(r.position_error),
            "orientation_error": np.float64(r.orientation_error),
            "H_hat": r.H_hat.copy(),   # the array is cached for this sample (_kin)
            "force_error": np.array(r.force_error),
            "tau_demand": r.tau_demand,
            "saturated": tau != r.tau_demand,
            "desired_ee_pose": (rt_to_pose(np.array(r.desired_ee_position), r.desired_ee_rotation)
                                if self._dual else desired_pose.copy()),
            "sample": np.int64(self._k),
            "time": np.float64(r.time),
        }
        return tau.copy(), diagnostics

    def evaluate_flat(self, q, wrench, peer_wrench, peer_ee_pose, setpoint, xi):
        """evaluate() for the FMU: inputs and outputs as flat lists of floats (hot path).

        The inputs are the FMU's value lists (q 6, wrench 6, peer_wrench 6, peer_ee_pose 7,
        setpoint 7, xi 6; the peer data are ignored in single mode), checked as evaluate()
        checks them. Returns (tau (6 floats), diagnostics (41 floats) in the FMU's output
        order: internal_wrench, internal_wrench_desired, xi_measured, desired_pose,
        position_error, orientation_error, H_hat, force_error). Same numbers as evaluate(),
        without the diagnostics the FMU does not output and without a dict. The set-point
        list is kept until commit() (not copied): pass fresh lists, as the FMU does.
        """
        f_peer = x_peer = None
        if self._dual:
            # the usual case (the FMU's lists of finite floats) in one test, else one by one
            ok = False
            if (type(q) is list and type(wrench) is list and type(setpoint) is list
                    and type(xi) is list and type(peer_wrench) is list
                    and type(peer_ee_pose) is list and len(q) == 6 and len(wrench) == 6
                    and len(setpoint) == 7 and len(xi) == 6 and len(peer_wrench) == 6
                    and len(peer_ee_pose) == 7):
                try:   # NaN or inf anywhere makes the total non-finite
                    ok = math.isfinite(sum(q) + sum(wrench) + sum(setpoint) + sum(xi)
                                       + sum(peer_wrench) + sum(peer_ee_pose))
                except TypeError:   # not numbers: _input_lists says which
                    pass
            if ok:
                f, f_peer, x_peer = wrench, peer_wrench, peer_ee_pose
            else:
                q, f, setpoint, xi, f_peer, x_peer = _input_lists(
                    _DUAL_INPUTS, (q, wrench, setpoint, xi, peer_wrench, peer_ee_pose))
        else:
            q, f, setpoint, xi = _input_lists(_SINGLE_INPUTS, (q, wrench, setpoint, xi))
        if self._fast_on:
            out = self._law_fast(q, f, f_peer, x_peer, setpoint, xi)
            if out is not None:
                return out[0], out[1]
        r = self._law(q, f, f_peer, x_peer, setpoint, xi)
        # one list of floats in table order (the FMU writes it with one slice assignment),
        # built in one expression (no intermediate lists)
        return r.tau.tolist(), [*r.internal_wrench, *r.internal_wrench_desired, *r.xi_measured,
                                *r.desired_pose, *r.position_error, r.orientation_error,
                                *r.H_hat.tolist(), *r.force_error]

    def _law_fast(self, q, f, f_peer, x_peer, setpoint, xi):
        """The law at sample k by the compiled law (controllers/native: the kappa form with the
        ratios, a diagonal D_bar), from checked inputs as for :meth:`_law`: (tau, diagnostics
        in evaluate_flat's order, the trajectory's sample), or None where it does not cover
        the sample: the first one (the trajectory starts at the measured pose; eq. 8 has no
        history yet) or a J near singular (the Python law then raises the error).

        Stores the pending sample for commit()."""
        if self._traj is None or not self._history_to_native():
            return None
        traj = self._trajectory(self._k * self._params.sample_period, None, setpoint)
        row = self._samples(traj)     # obj_pose, ee_pos, R_d, twist_d, accel_d
        out = self._fast.law(q, f, f_peer, x_peer, xi, *row)
        if out is None:
            return None
        self._pending = (q, out[0], traj, setpoint, True)
        return out[0], out[1], row

    def _diagnostics_fast(self, tau, d, row):
        """evaluate()'s (tau, diagnostics) from the compiled law's lists."""
        tau_demand, ee_pose = self._fast.extras()
        desired_pose = np.array(d[18:25])
        tau = np.array(tau)
        tau_demand = np.array(tau_demand)
        return tau, {
            "ee_pose": np.array(ee_pose),
            "internal_wrench": np.array(d[0:6]),
            "internal_wrench_desired": np.array(d[6:12]),
            "xi_measured": np.array(d[12:18]),
            "desired_pose": desired_pose,
            "position_error": np.array(d[25:28]),
            "orientation_error": np.float64(d[28]),
            "H_hat": np.array(d[29:35]),
            "force_error": np.array(d[35:41]),
            "tau_demand": tau_demand,
            "saturated": tau != tau_demand,
            "desired_ee_pose": (rt_to_pose(np.array(row[1]), row[2]) if self._dual
                                else desired_pose.copy()),
            "sample": np.int64(self._k),
            "time": np.float64(self._k * self._params.sample_period),
        }

    def _law(self, q, f, f_peer, x_peer, setpoint, xi):
        """The law at sample k from checked inputs, lists of floats (f_peer, x_peer None in
        single mode; of x_peer, the peer's end-effector pose or position, the first three
        numbers are read).

        Stores the pending sample for commit(); returns a :class:`LawOutput`.
        The 6-vector algebra runs on Python floats (a numpy call on 6 numbers costs ~0.5 us,
        a float operation ~30 ns), in the order of the vector expressions in the comments.
        Products use ndarray.dot: the same BLAS call as @, with ~0.3 us less dispatch.
        """
        p = self._params
        t = self._k * p.sample_period                      # time from the sample count

        q, qd, H_hat, oMf, J, Jdqd = self._kin(q)          # eq. 8 and the kinematics
        x, R = oMf.translation, oMf.rotation
        if self._k == 0 and p.tde_start == "static":       # H at rest: eq. 3 with qd = qdd = 0
            H_hat = self.arm.gravity(q) + J.T.dot(f)

        if self._dual:
            # the object frame through the grasp (RigidGrasp.object_pose: x + R p_g, R R_g),
            # the sum on floats (the same additions, without the array)
            g = self._grasp
            x0, x1, x2 = x.tolist()
            r0, r1, r2 = R.dot(g.p_g).tolist()
            o0, o1, o2 = x0 + r0, x1 + r1, x2 + r2
            R_obj = R.dot(g.R_g)
            p_own = (o0 - x0, o1 - x1, o2 - x2)            # eq. 16: p from the ee to the object
            p_peer = (o0 - x_peer[0], o1 - x_peer[1], o2 - x_peer[2])
            # eqs. 14/33 (f_I), 17 (f_Id from xi rotated to world), xi measured in object axes
            f_I, f_Id, xi_meas = arm_internal_floats(f, f_peer, p_own, p_peer, xi,
                                                     R_obj.tolist(), p.arm_index)
            measured = (None if self._traj is not None
                        else rt_to_pose(np.array((o0, o1, o2)), R_obj))
            traj = self._trajectory(t, measured, setpoint)
            # the object's desired motion and the end effector's through the grasp (section V-C)
            obj_pose, ee_pos, R_d, twist_d, accel_d = self._samples(traj)
            pos_err = [obj_pose[0] - o0, obj_pose[1] - o1, obj_pose[2] - o2]
        else:
            f_I, f_Id = f, xi                                         # eq. 24: total wrench
            xi_meas = list(f)
            measured = None if self._traj is not None else _pose(oMf)
            traj = self._trajectory(t, measured, setpoint)
            obj_pose, ee_pos, R_d, twist_d, accel_d = self._samples(traj)
            x0, x1, x2 = x.tolist()
            pos_err = [ee_pos[0] - x0, ee_pos[1] - x1, ee_pos[2] - x2]

        df = list(map(sub, f_I, f_Id))                               # eq. 13 / 24 force error
        xd0, xd1, xd2 = ee_pos
        rot_err = pin.log3(R_d.dot(R.T)).tolist()                     # axis-angle of R_d R^T
        dx = (xd0 - x0, xd1 - x1, xd2 - x2, *rot_err)               # dx = x_d - x

        if self._form == "kappa" and self._ratios:
            # eqs. 11, 13, 18 with M^-1 = (1/kappa) J D_bar^-1 J^T, M^-1 B = b I, M^-1 K = k I:
            # J^-1 (b J qd) = b qd and J^-1 M^-1 df = (1/kappa) D_bar^-1 J^T df, so
            # u = J^-1 (xdd_d + b xd_d + k dx - Jdot qd) - b qd - (1/kappa) D_bar^-1 J^T df
            # (no M^-1 formed; dxd = xd_d - J qd, eq. 9, is in the b terms)
            b, k = p.b_ratio, p.k_ratio
            w = self._solve(q, J, [a + b * v + k * e - j for a, v, e, j in
                                   zip(accel_d, twist_d, dx, Jdqd.tolist())])
            JTdf = np.dot(df, J)                                      # J^T df
            u = w - self._b_n * qd - (self._Dik * JTdf if self._D_diag else self._Dik.dot(JTdf))
        else:
            u = self._solve(q, J, self._rhs(J, qd, Jdqd, accel_d, twist_d, dx, df))  # eq. 11
        tau_demand = (p.D_bar * u if self._D_diag else p.D_bar.dot(u)) + H_hat      # eq. 19 / 24
        tau = _clip(tau_demand, self._neg_tau_max, p.tau_max)                      # saturation

        self._pending = (q, tau, traj, setpoint, False)
        r0, r1, r2 = rot_err
        return LawOutput(tau, tau_demand, f_I, f_Id, xi_meas, obj_pose, ee_pos, R_d, pos_err,
                         math.sqrt(r0 * r0 + r1 * r1 + r2 * r2), H_hat, df, oMf, t)

    def _rhs(self, J, qd, Jdqd, accel_d, twist_d, dx, df):
        """nu - Jdot qd (eqs. 18, 11) for the M of the diagonal and full forms, or given B, K."""
        p = self._params
        Jqd = J.dot(qd).tolist()                                      # dxd = xd_d - J qd (eq. 9)
        if self._form == "kappa":   # M^-1 = (1/kappa) J D_bar^-1 J^T
            Minv = (J * self._Dik if self._D_diag else J.dot(self._Dik)).dot(J.T)
        else:
            Minv = self._Minv
        if self._ratios:            # M^-1 B = b I, M^-1 K = k I
            b, k = p.b_ratio, p.k_ratio
            # nu = xdd_d + b dxd + k dx - M^-1 df (eq. 18); rhs = nu - Jdot qd (eq. 11)
            return [a + b * (v - w) + k * e - m - j for a, v, w, e, m, j in
                    zip(accel_d, twist_d, Jqd, dx, Minv.dot(df).tolist(), Jdqd.tolist())]
        else:
            B = self._B if self._B is not None else p.b_ratio * np.linalg.inv(Minv)
            K = self._K if self._K is not None else p.k_ratio * np.linalg.inv(Minv)
            dxd = np.array(twist_d) - Jqd
            nu = np.array(accel_d) + Minv @ (B @ dxd + K @ np.array(dx) - np.array(df))  # eq. 18
            return nu - Jdqd

    def _samples(self, traj):
        """The desired motion at this sample (TrajectorySamples.row), one block per trajectory."""
        s = self._traj_samples
        if s is None or s.trajectory is not traj:
            s = self._traj_samples = TrajectorySamples(traj, self._params.sample_period,
                                                       self._grasp if self._dual else None)
        return s.row(self._k)

    def step(self, q, wrench, peer=None, setpoint=None, xi=None):
        """evaluate() then commit(): one sample in-process. Returns (tau, diagnostics)."""
        out = self.evaluate(q, wrench, peer, setpoint, xi)
        self.commit()
        return out
