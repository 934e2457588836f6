"""One PUMA 560 with a ball-tipped rod against a rigid plane (paper section V, Fig. 5, Theorem 1).

Contact models
--------------
weld
    The tool frame is held in all six directions: a pin.RigidConstraintModel CONTACT_6D to the
    world, solved by pin.constraintDynamics (exact KKT solve) with Baumgarte drift correction.
    The fully constrained case of Theorem 1.
point
    Bilateral along the surface normal n only, no friction tangentially and no moment. A 1-D
    constraint on the tip: with J_n = n^T J_v (the normal row of the tool Jacobian),
    D qdd = tau - C qd - g - F + J_n^T lambda and J_n qdd + n^T (Jdot qd)_v = a_des, where
    a_des = -kp e - kd e_dot is the Baumgarte term on the normal gap e. Solved in closed form
    (a scalar Schur complement) with D^-1 from pin.computeMinverse.
compliant
    Unilateral spring-damper along n: penetration d = n . (p_surface - p_tip);
    normal force on the tool = max(0, k d + c d_dot) when d > 0, else 0. It never pulls, and
    contact can break, so the ball can bounce.

Joint models
------------
rigid (default)
    Each joint is stiff: the rotor inertia G^2 Jm is the Pinocchio armature of the link model
    (plant/puma560.py) and the encoders read the link angles.
flexible
    Each joint is a motor inertia B_j = G_j^2 Jm_j (puma560.md: ARMATURE, reflected to the joint
    side of the gear) coupled to its link by a linear spring and damper (joint_stiffness K_j,
    joint_damping D_j, joint side: the gear's torsional compliance)::

        M(q) qdd + C(q, qd) qd + g(q) = s + J^T(q) f~,   s = K (theta - q) + D (thetad - qd)
        B thetadd = tau - F(thetad) - s

    M without the armature, theta the motor angle divided by G (joint units). The torque tau
    and the friction F (motor and gear friction, puma560.FrictionModel) act on the motor; the
    encoders are on the motors, as on the real arm: the q output is theta, quantised per
    motor revolution (encoder_counts_per_rev counts motor revolutions, resolution
    2 pi / (counts |G_j|) in joint units), and the qd output is thetad. The tip position, the
    contact and the link poses are the links'. As K grows the model tends to the rigid one
    (B + M) qdd = tau - F - ..., with a static deflection theta - q = K^-1 s = O(1/K).
    At t = 0 the links are at q0 and the springs carry g(q0) (theta0 = q0 + K^-1 g(q0)), so
    the scene is at rest with tau = g(q0).
    The slow (rigid-body) motion converges so (tests/test_flexible_joints.py); the joint
    resonances sqrt(K / B) do not vanish but move up, and with D fixed their damping ratio
    falls as K^-1/2: each zero-order-hold torque step excites them with an amplitude that does
    not shrink with K. In closed loop the rigid limit therefore needs D ~ sqrt(K B). Measured
    (2026-12-18): single_arm_step.toml (kappa = 2) completes with the defaults below but
    diverges with joint_stiffness 1e5 or 1e6 on all joints at the default damping;
    dual_arm_step.toml diverges at kappa = 2 with the defaults and completes at kappa = 5.

    Integration: the joint springs and dampers are implicit (linearly implicit Euler on the
    6 spring torques, with the link's constrained mobility P = dqdd/ds frozen over the
    macro step: P = M^-1 for compliant, M^-1 minus the constraint's projection for point and
    weld), the rest semi-implicit as for the rigid joints; so the joint stiffness does not
    bound the stable step. The default sub-step still resolves the fastest joint mode,
    omega_j^2 = K_j (1 / B_j + (M^-1)_jj) at q0, at omega h = OMEGA_H (accuracy, not
    stability); for very stiff joints set `substep` explicitly.

    Values (N m/rad, N m s/rad, joint side). The PUMA 560's joint stiffness was measured
    (e.g. "Configuration dependent stiffness of the PUMA 560 manipulator: analytical and
    experimental results", Mechanism and Machine Theory, which reports that joints 1-3 agree
    between three arms), but those per-joint numbers are not in the reference material here:
    the defaults JOINT_STIFFNESS / JOINT_DAMPING are ESTIMATES, of the order of the
    gear-train joint stiffness of arms of this size (1e4-1e5 N m/rad at the base joints,
    ~5e3 at the wrist), with the dampers set to a damping ratio of ~0.05 of the motor-side
    mode (D_j ~ 0.1 sqrt(K_j B_j)). Replace them with measured values when available.

Integration: semi-implicit (symplectic) Euler, v <- v + h a(q, v); q <- q + h v, with sub-steps
h <= dt. For `compliant` the default sub-step is OMEGA_H / omega, omega = sqrt(k / m_n), m_n the
tool's effective mass along n at q0 (omega h = 0.2, well inside the stability limit 2). For the
rigid models there is no contact stiffness: the default is RIGID_SUBSTEP_MAX (2.5 ms), also kept
below the friction limit (see _common.friction_substep).

Outputs: the wrench is the one the tool EXERTS on the surface, world axes, about the tool
point, as acting during the last sub-step (for the rigid models, the constraint force at the
start of that sub-step with the held tau). At rest with tau held, weld gives exactly
J^T f = tau - g(q). Before the first step the outputs use tau = g(q0), the torque that holds the
arm at q0 with zero contact force. The plant applies tau as given (the controller saturates).
"""

import copy
import math
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import _common as C
from . import layout
from .errors import PlantError
from .puma560 import ARMATURE, GEAR_RATIO, FrictionModel, Puma560, se3_to_pose
from .sensors import Encoder, ForceTorqueSensor, SensorParams

__all__ = ["SurfaceContactParams", "SurfaceContact", "SurfaceOutputs", "CONTACT_MODELS",
           "JOINT_MODELS", "JOINT_STIFFNESS", "JOINT_DAMPING"]

CONTACT_MODELS = ("weld", "point", "compliant")
JOINT_MODELS = ("rigid", "flexible")
# Estimates (module docstring, "Joint models"): joint side, N m/rad and N m s/rad.
JOINT_STIFFNESS = (4.0e4, 4.0e4, 2.0e4, 5.0e3, 5.0e3, 5.0e3)
JOINT_DAMPING = (18.0, 30.0, 11.0, 3.0, 3.0, 3.0)

SurfaceOutputs = namedtuple("SurfaceOutputs", ["q", "qd", "wrench", "tip_position", "in_contact"])


@dataclass(frozen=True)
class SurfaceContactParams:
    """Parameters of :class:`SurfaceContact` (SI units).

    contact_damping default 650 N s/m: damping ratio ~0.1 with k = 1e6 N/m and the tool's
    effective normal mass at SURFACE_Q0 (10.6 kg).
    """

    contact_model: str = "weld"
    contact_stiffness: float = 1e6  # N/m (compliant)
    contact_damping: float = 650.0  # N s/m (compliant)
    q0: tuple = tuple(float(x) for x in layout.SURFACE_Q0)
    base: pin.SE3 = field(default_factory=pin.SE3.Identity)
    tool: pin.SE3 = field(default_factory=lambda: pin.SE3(layout.BALL_TIP_TOOL))
    pedestal: bool = False
    friction: bool = True
    surface_normal: tuple = (0.0, 0.0, 1.0)
    surface_point: tuple = None  # None: the plane passes through the tool point at q0
    substep: float = None  # s; None: safe default (module docstring)
    baumgarte: tuple = None  # (kp, kd) for weld/point; None: critically damped at 0.2 / h
    sensors: SensorParams = field(default_factory=SensorParams)
    joint_model: str = "rigid"
    joint_stiffness: tuple = JOINT_STIFFNESS  # N m/rad (flexible)
    joint_damping: tuple = JOINT_DAMPING  # N m s/rad (flexible)

    def __post_init__(self):
        if self.contact_model not in CONTACT_MODELS:
            raise PlantError(f"contact_model must be one of {CONTACT_MODELS}, got {self.contact_model!r}")
        C.positive("contact_stiffness", self.contact_stiffness)
        C.nonnegative("contact_damping", self.contact_damping)
        C.vector("q0", self.q0, 6)
        n = C.vector("surface_normal", self.surface_normal, 3)
        if np.linalg.norm(n) < 1e-9:
            raise PlantError(f"surface_normal must be non-zero, got {list(self.surface_normal)}")
        if self.surface_point is not None:
            C.vector("surface_point", self.surface_point, 3)
        if self.substep is not None:
            C.positive("substep", self.substep)
        if self.baumgarte is not None:
            C.baumgarte_gains(1.0, self.baumgarte)
        if self.joint_model not in JOINT_MODELS:
            raise PlantError(f"joint_model must be one of {JOINT_MODELS}, got {self.joint_model!r}")
        k = C.vector("joint_stiffness", self.joint_stiffness, 6)
        for i in range(6):
            C.positive(f"joint_stiffness[{i}]", k[i])
        d = C.vector("joint_damping", self.joint_damping, 6)
        for i in range(6):
            C.nonnegative(f"joint_damping[{i}]", d[i])


class SurfaceContact:
    """The single-arm scene. See the module docstring for the models and conventions."""

    def __init__(self, params=None):
        p = SurfaceContactParams() if params is None else params
        if not isinstance(p, SurfaceContactParams):
            raise PlantError(f"params must be SurfaceContactParams, got {type(p).__name__}")
        self.params = p
        self.arm = Puma560(pedestal=p.pedestal, tool=p.tool, base=p.base, friction=p.friction)
        arm = self.arm
        self.model, self.data = arm.model, arm.data
        self._flex = p.joint_model == "flexible"
        if self._flex:  # the links without the rotors: the motors are their own bodies
            self.model = arm.model.copy()
            self.model.armature[:] = 0.0
            self.data = self.model.createData()
        self._fid = arm.tool_frame
        self._jid = arm.joint_ids[-1]
        self._model_kind = p.contact_model
        q0 = C.vector("q0", p.q0, 6)
        if not arm.in_limits(q0):
            raise PlantError(f"q0={np.round(q0, 4).tolist()} is outside the joint limits")
        oMtool0 = arm.fkine_se3(q0)
        n = np.asarray(p.surface_normal, dtype=float)
        self.normal = n / np.linalg.norm(n)
        self.surface_point = (oMtool0.translation.copy() if p.surface_point is None
                              else np.asarray(p.surface_point, dtype=float))
        if self._flex:
            D0 = pin.crba(self.model, self.data, q0)
            D0 = np.triu(D0) + np.triu(D0, 1).T
        else:
            D0 = arm.inertia(q0)
        Jv0 = arm.jacobian(q0)[:3]
        Jn0 = self.normal @ Jv0
        self.normal_mass = 1.0 / float(Jn0 @ np.linalg.solve(D0, Jn0))  # m_n = 1/(J_n D^-1 J_n^T)
        if self._flex:  # friction acts on the motors; resolve the fastest joint mode (accuracy)
            h_max = C.friction_substep(ARMATURE) if p.friction else np.inf
            self._K = C.vector("joint_stiffness", p.joint_stiffness, 6)
            self._Dj = C.vector("joint_damping", p.joint_damping, 6)
            self._Binv = 1.0 / ARMATURE
            omega_j = np.sqrt(self._K * (self._Binv + np.diag(np.linalg.inv(D0))))
            h_max = min(h_max, C.OMEGA_H / float(omega_j.max()))
        else:
            h_max = C.friction_substep(np.diag(D0)) if p.friction else np.inf
        if p.contact_model == "compliant":
            omega = np.sqrt(p.contact_stiffness / self.normal_mass)
            h_default = min(C.OMEGA_H / omega, C.COMPLIANT_SUBSTEP_MAX, h_max)
        else:
            h_default = min(C.RIGID_SUBSTEP_MAX, h_max)
        self.substep = float(p.substep) if p.substep is not None else h_default
        self._division = C.SubstepDivision(self.substep)   # (dt, n, h) of the last step, checked once
        self._kp, self._kd = C.baumgarte_gains(self.substep, p.baumgarte)
        self._plane_offset = float(self.normal @ self.surface_point)
        self._zero6 = np.zeros(6)
        self._k = float(p.contact_stiffness)
        self._c = float(p.contact_damping)
        if p.contact_model == "weld":
            placement1 = self.model.frames[self._fid].placement  # tool point on joint 6
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, self.model, self._jid, placement1,
                                          0, oMtool0, pin.ReferenceFrame.LOCAL)
            C.set_baumgarte(cm, self._kp, self._kd)
            self._cmodels = pin.StdVec_RigidConstraintModel()
            self._cmodels.append(cm)
            self._cdatas = pin.StdVec_RigidConstraintData()
            self._cdatas.append(cm.createData())
            pin.initConstraintDynamics(self.model, self.data, self._cmodels, self._cdatas)
            self._prox = C.prox_settings()
        self._friction = FrictionModel(1) if p.friction else None
        self._link_friction = None if self._flex else self._friction  # rigid: on the joint
        self._ft = ForceTorqueSensor(p.sensors)
        self._enc = Encoder(p.sensors)
        self._q = q0.copy()
        self._v = np.zeros(6)
        self._tau = arm.gravity(q0)  # initial held torque: static at q0, zero contact force
        self._steps = 0
        if self._flex:  # springs pre-loaded by g(q0): links at q0, motors at q0 + K^-1 g(q0)
            self._theta = q0 + self._tau / self._K
            self._w = np.zeros(6)
            self._enc_scale = np.abs(GEAR_RATIO)  # encoders count motor revolutions
            self._accel(self._q, self._v, self._K * (self._theta - self._q))
        else:
            self._accel(self._q, self._v, self._tau)
        self._wrench_true, self._in_contact = self._contact_wrench()
        self._wrench_meas = self._ft.measure(self._wrench_true, 0.0)

    # --- dynamics of one sub-step -----------------------------------------------------------
    def _accel(self, q, v, tau):
        """qdd of one sub-step; keeps what :meth:`_contact_wrench` needs (hot loop)."""
        model, data = self.model, self.data
        tau_eff = tau - self._link_friction(v) if self._link_friction is not None else tau
        kind = self._model_kind
        if kind == "weld":
            # eq. 1 with the weld: D qdd + C qd + g + F = tau + J^T lambda, J qdd + Jdot qd = Baumgarte
            return pin.constraintDynamics(model, data, q, v, tau_eff, self._cmodels, self._cdatas, self._prox)
        J = pin.computeFrameJacobian(model, data, q, self._fid, pin.LOCAL_WORLD_ALIGNED)
        n = self.normal
        Jn = n @ J[:3]
        gap = float(n @ data.oMf[self._fid].translation) - self._plane_offset  # > 0: tip above
        gap_dot = float(Jn @ v)
        if kind == "compliant":
            d, d_dot = -gap, -gap_dot  # penetration and its rate
            fn = self._k * d + self._c * d_dot if d > 0 else 0.0
            fn = max(fn, 0.0)  # unilateral: never pulls
            self._fn, self._touch = fn, d > 0
            return pin.aba(model, data, q, v, tau_eff + Jn * fn)  # eq. 1, f~ = -fn n
        # point: 1-D bilateral constraint along n, closed-form KKT
        a_free = pin.aba(model, data, q, v, tau_eff).copy()
        Minv = pin.computeMinverse(model, data, q)
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        pin.forwardKinematics(model, data, q, v, self._zero6)
        acc0 = pin.getFrameClassicalAcceleration(model, data, self._fid, pin.LOCAL_WORLD_ALIGNED).linear
        a_des = -self._kp * gap - self._kd * gap_dot  # Baumgarte on the normal gap
        MJ = Minv @ Jn
        lam = (a_des - float(n @ acc0) - float(Jn @ a_free)) / float(Jn @ MJ)  # normal force on robot
        self._fn, self._touch = lam, True
        return a_free + MJ * lam

    def _mobility(self, q):
        """P = d qdd / d tau of the links at q under the contact (flexible joints): M^-1, minus
        the projection onto the constraint for point (1 row) and weld (6 rows)."""
        model, data = self.model, self.data
        Minv = pin.computeMinverse(model, data, q)
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        kind = self._model_kind
        if kind == "compliant":
            return Minv
        J = pin.computeFrameJacobian(model, data, q, self._fid, pin.LOCAL_WORLD_ALIGNED)
        Jc = J if kind == "weld" else (self.normal @ J[:3])[None, :]
        MJ = Minv @ Jc.T
        return Minv - MJ @ np.linalg.solve(Jc @ MJ, MJ.T)

    def _substeps_flexible(self, tau, n, h):
        """n sub-steps of the flexible-joint model (module docstring): the spring torques
        s[n+1] = K (theta - q)[n+1] + D (thetad - qd)[n+1] implicit, with the links'
        acceleration linear in s over the sub-step (a_l = a_l0 + P (s - s_exp))."""
        q, v, th, w = self._q.copy(), self._v.copy(), self._theta.copy(), self._w.copy()
        K, Dj, Binv = self._K, self._Dj, self._Binv
        E = K * h + Dj
        P = self._mobility(q)  # frozen over the macro step (q moves little in dt)
        S = np.linalg.inv(np.eye(6) + h * E[:, None] * (np.diag(Binv) + P))
        hE = h * E
        for i in range(n):
            dq, du = th - q, w - v
            s_exp = K * dq + Dj * du
            a_l0 = self._accel(q, v, s_exp).copy()
            tau_m = tau - self._friction(w) if self._friction is not None else tau
            a_m0 = Binv * tau_m
            s_new = S @ (K * dq + E * du + hE * (a_m0 - a_l0 + P @ s_exp))
            a_l = a_l0 + P @ (s_new - s_exp)
            if i == n - 1 and self._model_kind != "compliant":
                self._accel(q, v, s_new)  # the constraint force of the last sub-step
            v += h * a_l
            w += h * (a_m0 - Binv * s_new)
            q += h * v
            th += h * w
        return q, v, th, w

    def _contact_wrench(self):
        """(wrench exerted on the surface, world axes, about the tool point; in_contact) of the
        last :meth:`_accel` call."""
        if self._model_kind == "weld":
            lam = self.data.lambda_c  # spatial force ON the robot, LOCAL (tool) axes
            R = self._cdatas[0].oMc1.rotation  # f~ of eq. 1 = -lambda, rotated to world axes
            return np.concatenate([R @ -lam[:3], R @ -lam[3:]]), True
        return np.concatenate([-self._fn * self.normal, np.zeros(3)]), bool(self._touch)

    # --- public API -------------------------------------------------------------------------
    def outputs(self):
        """SurfaceOutputs at the current time."""
        pin.forwardKinematics(self.model, self.data, self._q)
        tip = pin.updateFramePlacement(self.model, self.data, self._fid).translation.copy()
        if self._flex:  # encoders and tachometers on the motors
            if self._enc.resolution:
                q_meas = self._enc.measure(self._theta * self._enc_scale) / self._enc_scale
            else:
                q_meas = self._theta.copy()
            return SurfaceOutputs(q_meas, self._w.copy(), self._wrench_meas.copy(), tip,
                                  bool(self._in_contact))
        return SurfaceOutputs(self._enc.measure(self._q), self._v.copy(), self._wrench_meas.copy(), tip,
                              bool(self._in_contact))

    def step(self, tau, dt):
        """Integrate [t, t + dt) with tau held; return the outputs at t + dt."""
        tau = C.check_tau("tau", tau)
        dt, n, h = self._division(dt)
        if self._flex:
            q, v, th, w = self._substeps_flexible(tau, n, h)
            if not math.isfinite(float(th.sum() + w.sum())):
                raise PlantError(f"step produced a non-finite motor state with tau={tau.tolist()}, "
                                 f"dt={dt}: theta={th.tolist()}, thetad={w.tolist()}")
        else:
            q, v = self._q.copy(), self._v.copy()
            for _ in range(n):
                v += h * self._accel(q, v, tau)  # semi-implicit Euler: v[n+1] = v[n] + h a(q[n], v[n])
                q += h * v  # q[n+1] = q[n] + h v[n+1]
        wrench, contact = self._contact_wrench()
        if not math.isfinite(float(q.sum() + v.sum() + wrench.sum())):  # any NaN/inf shows in the sum
            raise PlantError(f"step produced a non-finite state with tau={tau.tolist()}, dt={dt}: "
                             f"q={q.tolist()}, qd={v.tolist()}")
        if self._flex:
            self._theta, self._w = th, w
        self._q, self._v, self._tau = q, v, tau
        self._wrench_true, self._in_contact = wrench, contact
        self._wrench_meas = self._ft.measure(wrench, dt)
        self._steps += 1
        return self.outputs()

    def link_poses(self):
        """(7, 7) poses in world of links 1..6 and the tool."""
        return self.arm.link_poses(self._q)

    @property
    def tau_held(self):
        """The torque held over the last step (initially g(q0))."""
        return self._tau.copy()

    @property
    def steps(self):
        return self._steps

    def get_state(self):
        """Deep copy of all internal state (q, v: the links; flexible: theta, w the motors)."""
        state = {
            "q": self._q, "v": self._v, "tau": self._tau, "steps": self._steps,
            "wrench_true": self._wrench_true, "wrench_meas": self._wrench_meas,
            "in_contact": self._in_contact, "ft": self._ft.get_state()}
        if self._flex:
            state["theta"], state["w"] = self._theta, self._w
        return copy.deepcopy(state)

    def set_state(self, state):
        s = copy.deepcopy(state)
        if self._flex and ("theta" not in s or "w" not in s):  # checked before any change
            raise PlantError("set_state: a flexible-joint plant needs the motor state "
                             "(theta, w); this state is from a rigid-joint plant")
        self._q, self._v, self._tau = s["q"], s["v"], s["tau"]
        self._steps = s["steps"]
        self._wrench_true, self._wrench_meas = s["wrench_true"], s["wrench_meas"]
        self._in_contact = s["in_contact"]
        self._ft.set_state(s["ft"])
        if self._flex:
            self._theta, self._w = s["theta"], s["w"]

    def tip_pose(self):
        """7-vector pose of the tool point in world."""
        return se3_to_pose(self.arm.fkine_se3(self._q))
