"""One arm (PUMA 560 by default; any robot of plant.robot) with a ball-tipped rod against a rigid plane (paper section V, Fig. 5, Theorem 1).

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

Sensor stiffness
----------------
sensor_stiffness (None: the rigid sensor, today's model) makes the wrist force sensor (JR3) a
spring-damper about the tool point between the arm and the tool, plant.sensor_spring (physics,
numbers, the values; the tool beyond it is massless, the rod lies along n):
compliant
    the sensor along n in series with the contact spring, unilateral: touching while the
    contact deflection d - x is > 0, pushing only; x (the sensor deflection along n) is a state
    when a damper is present. Undamped, or with proportional damping, this is exactly the
    compliant contact with k_eq = k k_s / (k + k_s) (and c_eq = k_eq c / k).
point
    the sensor spring alone along n, bilateral (the rigid contact holds the tool on the plane).
weld
    the sensor's six-axis spring alone between the tool point and its pose at q0.
For point and weld the spring is integrated linearly implicitly (sensor_spring.implicit_spring_dv),
so the rigid models' sub-step holds. The wrench output is then the sensor spring's force.

Joint models
------------
joint_model "rigid" (default): each joint is stiff, the rotor inertia G^2 Jm is the Pinocchio
armature of the link model (plant/puma560.py) and the encoders read the link angles.
"flexible": plant.flexible_joints (equations, integration, the values and their sources); the
q and qd outputs are then the motor-side encoder readings, the contact is the links'.

Integration: semi-implicit (symplectic) Euler, v <- v + h a(q, v); q <- q + h v, with sub-steps
h <= dt. For `compliant` the default sub-step is OMEGA_H / omega, omega = sqrt(k / m_n), m_n the
tool's effective mass along n at q0 (omega h = 0.2, well inside the stability limit 2). For the
rigid models there is no contact stiffness: the default is RIGID_SUBSTEP_MAX (2.5 ms), also kept
below the friction limit (see _common.friction_substep).

Native loop: the weld and the compliant surface with rigid joints and the rigid sensor run
their sub-steps, the tip position and the link poses in plant.native's compiled loop when it is
built (``make build``), the same operations as the Python loop here, which stays the reference
and runs the other cases (point, the sensor springs, flexible joints): equal to rounding
(tests/test_native_contact.py). RIFI_NATIVE=0 forces the Python loop.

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
from . import native
from .errors import PlantError
from .flexible_joints import JOINT_DAMPING, JOINT_MODELS, JOINT_STIFFNESS, FlexibleJoints, check_joint_params
from .poses import UpperToFull, se3_to_pose
from .robot import DEFAULT_ROBOT, Arm, RobotFriction, load_robot
from .sensor_spring import SensorStiffness, SeriesSpring, end_force, implicit_spring_dv
from .sensors import Encoder, ForceTorqueSensor, SensorParams

__all__ = ["SurfaceContactParams", "SurfaceContact", "SurfaceOutputs", "CONTACT_MODELS",
           "JOINT_MODELS", "JOINT_STIFFNESS", "JOINT_DAMPING"]

CONTACT_MODELS = ("weld", "point", "compliant")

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
    sensor_stiffness: float = None  # N/m; None: rigid sensor (plant.sensor_spring)
    sensor_rot_stiffness: float = None  # N m/rad (weld); None: k_s R^2 / 2
    sensor_damping: float = 0.0  # N s/m
    sensor_rot_damping: float = None  # N m s/rad (weld); None: c_s R^2 / 2
    robot: str = DEFAULT_ROBOT  # a bundled robot's name, or a .urdf path (plant.robot)

    def __post_init__(self):
        load_robot(self.robot)   # RobotError (a PlantError) naming the file and the element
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
        C.check_step(self.substep, self.baumgarte)
        check_joint_params(self.joint_model, self.joint_stiffness, self.joint_damping)
        SensorStiffness.check(self.sensor_stiffness, self.sensor_rot_stiffness, self.sensor_damping,
                              self.sensor_rot_damping)


class SurfaceContact:
    """The single-arm scene. See the module docstring for the models and conventions."""

    def __init__(self, params=None):
        p = SurfaceContactParams() if params is None else params
        if not isinstance(p, SurfaceContactParams):
            raise PlantError(f"params must be SurfaceContactParams, got {type(p).__name__}")
        self.params = p
        self.arm = Arm(p.robot, pedestal=p.pedestal, tool=p.tool, base=p.base, friction=p.friction)
        arm = self.arm
        self.model, self.data = arm.model, arm.data
        flexible = p.joint_model == "flexible"
        if flexible:  # the links without the rotors: the motors are their own bodies
            self.model = arm.model.copy()
            self.model.armature[:] = 0.0
            self.data = self.model.createData()
        self._fid = arm.tool_frame
        self._jid = arm.joint_ids[-1]
        sensor = SensorStiffness(p.sensor_stiffness, p.sensor_rot_stiffness, p.sensor_damping,
                                 p.sensor_rot_damping)
        # the dynamics: the contact model, or what a compliant sensor makes of it (docstring)
        self._model_kind = p.contact_model if sensor.rigid else {
            "weld": "sensor_weld", "point": "sensor_point", "compliant": "series"}[p.contact_model]
        q0 = C.vector("q0", p.q0, 6)
        if not arm.in_limits(q0):
            raise PlantError(f"q0={np.round(q0, 4).tolist()} is outside the joint limits")
        oMtool0 = arm.fkine_se3(q0)
        self._oMtool0 = oMtool0
        n = np.asarray(p.surface_normal, dtype=float)
        self.normal = n / np.linalg.norm(n)
        self.surface_point = (oMtool0.translation.copy() if p.surface_point is None
                              else np.asarray(p.surface_point, dtype=float))
        D0 = self._set_normal_mass(q0, flexible)
        h_max = self._set_joint_model(q0, D0, flexible)
        self._set_substep(h_max)
        self._set_contact_model(sensor, oMtool0)
        self._init_state(q0, flexible)
        self._native, self._poses = self._native_dynamics(), None

    def _native_dynamics(self):
        """plant.native's loop for this plant when it is built and covers it (the weld or the
        compliant surface, rigid joints, a rigid sensor), else None (the Python loop)."""
        kind = self._model_kind
        if kind not in ("weld", "compliant") or self._flex is not None or not native.available():
            return None
        model, arm = self.model, self.arm
        contact = None if kind == "weld" else native.ContactSpec(
            model.frames[self._fid], self.normal, self._plane_offset, self._k, self._c)
        try:
            return native.Dynamics(model, self._cmodels if kind == "weld" else (), self._kp, self._kd,
                                   [model.frames[f] for f in arm.link_frames + [arm.tool_frame]],
                                   self._link_friction, None, False, model.nv, contact)
        except native.NativeUnsupported:
            return None

    def _set_normal_mass(self, q0, flexible):
        """normal_mass m_n = 1/(J_n D^-1 J_n^T) at q0, the tool's effective mass along the
        normal (the links' inertia D(q0) alone with flexible joints); returns D(q0)."""
        arm = self.arm
        if flexible:
            D0 = pin.crba(self.model, self.data, q0)
            D0 = np.triu(D0) + np.triu(D0, 1).T
        else:
            D0 = arm.inertia(q0)
        Jv0 = arm.jacobian(q0)[:3]
        Jn0 = self.normal @ Jv0
        self.normal_mass = 1.0 / float(Jn0 @ np.linalg.solve(D0, Jn0))  # m_n = 1/(J_n D^-1 J_n^T)
        return D0

    def _set_joint_model(self, q0, D0, flexible):
        """Friction, the held torque before the first step (static at q0, zero contact force)
        and the joint model: flexible joints (plant.flexible_joints, springs pre-loaded by
        g(q0)) or rigid ones; returns the largest sub-step they allow."""
        p = self.params
        robot = self.arm.robot
        self._friction = RobotFriction(robot, 1) if p.friction else None
        self._tau = self.arm.gravity(q0)  # initial held torque: static at q0, zero contact force
        self._flex = None
        if flexible:  # friction on the motors; springs pre-loaded by g(q0): links at q0
            self._flex = FlexibleJoints(p.joint_stiffness, p.joint_damping, 1, q0, self._tau,
                                        np.diag(np.linalg.inv(D0)), self._friction, robot)
            return self._flex.max_substep
        return C.friction_substep(np.diag(D0), robot) if p.friction else np.inf

    def _set_substep(self, h_max):
        """The integration sub-step (the module docstring's defaults, at most h_max), its
        division of a macro step and the Baumgarte gains."""
        p = self.params
        if p.contact_model == "compliant":  # a series sensor only softens it
            omega = np.sqrt(p.contact_stiffness / self.normal_mass)
            h_default = min(C.OMEGA_H / omega, C.COMPLIANT_SUBSTEP_MAX, h_max)
        else:  # a sensor spring is implicit: the rigid models' sub-step holds
            h_default = min(C.RIGID_SUBSTEP_MAX, h_max)
        self.substep = float(p.substep) if p.substep is not None else h_default
        self._division = C.SubstepDivision(self.substep)   # (dt, n, h) of the last step, checked once
        self._h = self.substep
        self._kp, self._kd = C.baumgarte_gains(self.substep, p.baumgarte)

    def _set_contact_model(self, sensor, oMtool0):
        """The surface plane and the contact's dynamics: the weld's constraint model, the
        series springs (a compliant sensor on the compliant contact), or the sensor spring
        alone on a rigid contact (6 axes on the weld, the normal on the point)."""
        p = self.params
        self._plane_offset = float(self.normal @ self.surface_point)
        self._zero6 = np.zeros(6)
        self._k = float(p.contact_stiffness)
        self._c = float(p.contact_damping)
        if self._model_kind == "weld":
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
        elif self._model_kind == "series":  # along n: engaged with the contact, or free
            self._series = (SeriesSpring(sensor.k[0], sensor.c[0], self._k, self._c),
                            SeriesSpring(sensor.k[0], sensor.c[0], 0.0, 0.0))
            self._x = 0.0  # the sensor's deflection along n
        elif not sensor.rigid:  # the sensor spring alone: 6 axes (weld) or the normal (point)
            rows = 6 if self._model_kind == "sensor_weld" else 1
            self._Ks, self._Cs = sensor.k[:rows], sensor.c[:rows]
            self._full = UpperToFull(6)

    def _init_state(self, q0, flexible):
        """The work buffers, the sensors and the state at t = 0 (at rest in q0) with its
        contact wrench and first sensor reading."""
        p = self.params
        self._link_friction = None if flexible else self._friction  # rigid: on the joint
        self._tau_eff = np.empty(6)   # tau - F(qd) of the sub-step (work buffer)
        self._ft = ForceTorqueSensor(p.sensors)
        self._enc = Encoder(p.sensors)
        self._q = q0.copy()
        self._v = np.zeros(6)
        self._steps = 0
        self._accel(self._q, self._v, self._tau if self._flex is None else self._flex.spring(self._q))
        self._wrench_true, self._in_contact = self._contact_wrench()
        self._wrench_meas = self._ft.measure(self._wrench_true, 0.0)

    # --- dynamics of one sub-step -----------------------------------------------------------
    def _accel(self, q, v, tau):
        """qdd of one sub-step; keeps what :meth:`_contact_wrench` needs (hot loop)."""
        model, data = self.model, self.data
        fr = self._link_friction   # tau - F(qd) in a work buffer (the same operations)
        tau_eff = fr.subtract_from(tau, v, self._tau_eff) if fr is not None else tau
        kind = self._model_kind
        if kind == "weld":
            # eq. 1 with the weld: D qdd + C qd + g + F = tau + J^T lambda, J qdd + Jdot qd = Baumgarte
            return pin.constraintDynamics(model, data, q, v, tau_eff, self._cmodels, self._cdatas, self._prox)
        if kind in ("sensor_weld", "sensor_point"):
            return self._sensor_spring_dv(q, v, tau_eff) / self._h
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
        if kind == "series":
            d, d_dot = -gap, -gap_dot
            on = self._series[0]
            h = self._h
            x_new = float(on.node(self._x, d, d_dot, h))  # the sensor's deflection now
            touch = d - x_new > 0  # the contact spring is compressed
            f = float(on.force(self._x, d, d_dot, h)) if touch else 0.0
            engaged = touch and f >= 0.0  # pushing (or about to): the chain carries f
            self._x_new = x_new if engaged else float(self._series[1].node(self._x, d, d_dot, h))
            fn = max(f, 0.0)  # never pulls
            self._fn, self._touch = fn, touch
            return pin.aba(model, data, q, v, tau_eff + Jn * fn)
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

    def _sensor_spring_dv(self, q, v, tau_eff):
        """The rigid contact held through the sensor spring alone: velocity increment of one
        linearly implicit sub-step (sensor_spring.implicit_spring_dv). Deflection e, e' = G v:
        weld, the tool point's pose error to its pose at q0 (world: p_0 - p, R log3(R^T R_0));
        point, the penetration n . (p_surface - p) along n. Spring force on the tool w = K e + C e';
        the sensor reads the force of the sub-step (sensor_spring.end_force)."""
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)  # D (upper triangle), nle, joint Jacobians
        M = self._full(data.M)
        Mt = pin.updateFramePlacement(model, data, self._fid)
        Jt = pin.getFrameJacobian(model, data, self._fid, pin.LOCAL_WORLD_ALIGNED)
        if self._model_kind == "sensor_weld":
            Mg, Rt = self._oMtool0, Mt.rotation
            e = np.concatenate((Mg.translation - Mt.translation, Rt @ pin.log3(Rt.T @ Mg.rotation)))
            G = -Jt
        else:
            e = np.array([self._plane_offset - float(self.normal @ Mt.translation)])
            G = -(self.normal @ Jt[:3])[None, :]
        Gv = G @ v
        w = self._Ks * e + self._Cs * Gv
        dv = implicit_spring_dv(M, tau_eff - data.nle, G, w, Gv, self._Ks, self._Cs, self._h)
        self._spring = end_force(e, G, v + dv, self._Ks, self._Cs, self._h)  # what the sensor reads
        return dv

    def _sensor_substep(self, v):
        """Series sensor: keep the deflection x^ of the sub-step that _accel set up (v unused:
        the explicit contact force acts over the sub-step from the start's geometry)."""
        self._x = self._x_new

    def _contact_wrench(self):
        """(wrench exerted on the surface, world axes, about the tool point; in_contact) of the
        last :meth:`_accel` call (a compliant sensor: its spring's force)."""
        kind = self._model_kind
        if kind == "weld":
            lam = self.data.lambda_c.tolist()  # spatial force ON the robot, LOCAL (tool) axes
            # f~ of eq. 1 = -lambda, rotated to world axes
            return np.array(C.wrench_on_world(self._cdatas[0].oMc1.rotation, lam)), True
        if kind == "sensor_weld":
            return -self._spring, True
        if kind == "sensor_point":
            return np.concatenate([-self._spring[0] * self.normal, np.zeros(3)]), True
        return np.concatenate([-self._fn * self.normal, np.zeros(3)]), bool(self._touch)

    # --- public API -------------------------------------------------------------------------
    def outputs(self):
        """SurfaceOutputs at the current time (native: the tip from the link poses, kept for
        link_poses_flat)."""
        if self._native is not None:
            if self._poses is None:
                self._poses = self._native.poses(self._q)
            t = 7 * len(self.arm.link_frames)   # the tool frame's pose, after the links'
            tip = np.array(self._poses[t:t + 3])
        else:
            pin.forwardKinematics(self.model, self.data, self._q)
            tip = pin.updateFramePlacement(self.model, self.data, self._fid).translation.copy()
        if self._flex is not None:  # encoders and tachometers on the motors
            return SurfaceOutputs(self._flex.encoder(self._enc, 0), self._flex.w.copy(),
                                  self._wrench_meas.copy(), tip, bool(self._in_contact))
        return SurfaceOutputs(self._enc.measure(self._q), self._v.copy(), self._wrench_meas.copy(), tip,
                              bool(self._in_contact))

    def division(self, dt):
        """(dt, n, h): the macro step dt checked and divided into n sub-steps h <= substep, as
        step() integrates it."""
        return self._division(dt)

    def step(self, tau, dt):
        """Integrate [t, t + dt) with tau held; return the outputs at t + dt."""
        tau = C.check_tau("tau", tau)
        dt, n, h = self._division(dt)
        self._h = h
        if self._native is not None:
            return self._step_native(tau, dt, n, h)
        after = self._sensor_substep if self._model_kind == "series" else None
        if self._flex is not None:
            q, v, th, w = self._flex.advance(tau, self._q.copy(), self._v.copy(), n, h,
                                             lambda q, v, s: self._accel(q, v, s).copy(),
                                             lambda q, dq: q + dq, after)
            if not math.isfinite(float(th.sum() + w.sum())):
                raise PlantError(f"step produced a non-finite motor state with tau={tau.tolist()}, "
                                 f"dt={dt}: theta={th.tolist()}, thetad={w.tolist()}")
        else:
            q, v = self._q.copy(), self._v.copy()
            for _ in range(n):
                v += h * self._accel(q, v, tau)  # semi-implicit Euler: v[n+1] = v[n] + h a(q[n], v[n])
                if after is not None:
                    after(v)
                q += h * v  # q[n+1] = q[n] + h v[n+1]
        wrench, contact = self._contact_wrench()
        # any NaN/inf shows in the sum (of Python floats: fewer calls than three numpy sums)
        if not math.isfinite(sum(q.tolist()) + sum(v.tolist()) + sum(wrench.tolist())):
            raise PlantError(f"step produced a non-finite state with tau={tau.tolist()}, dt={dt}: "
                             f"q={q.tolist()}, qd={v.tolist()}")
        if self._flex is not None:
            self._flex.commit(th, w)
        self._q, self._v, self._tau = q, v, tau
        self._wrench_true, self._in_contact = wrench, contact
        self._wrench_meas = self._ft.measure(wrench, dt)
        self._steps += 1
        return self.outputs()

    def _step_native(self, tau, dt, n, h):
        """step() in plant.native's loop: from the state buffer that holds the state (or a copy
        of it) into the other, so a non-finite step leaves the state as it was."""
        nat = self._native
        k = nat.slot(self._q, self._v)
        nat.tau[:] = tau
        if nat.advance(k, n, h):
            raise PlantError(f"step produced a non-finite state with tau={tau.tolist()}, dt={dt}: "
                             f"q={nat.q[1 - k].tolist()}, qd={nat.v[1 - k].tolist()}")
        k = 1 - k
        out = nat.out.tolist()
        contact = True
        if self._model_kind == "compliant":   # what _contact_wrench reads, for the record
            self._fn, self._touch = out[13], out[12] != 0.0
            contact = self._touch
        self._q, self._v, self._tau, self._poses = nat.q[k], nat.v[k], tau, None
        self._wrench_true, self._in_contact = np.array(out[:6]), contact
        self._wrench_meas = self._ft.measure(self._wrench_true, dt)
        self._steps += 1
        return self.outputs()

    def link_poses(self):
        """(7, 7) poses in world of links 1..6 and the tool."""
        return np.array(self.link_poses_flat()).reshape(7, 7)

    def link_poses_flat(self):
        """link_poses() as one flat list of 49 floats, row-major (the FMU's output values)."""
        if self._native is None:
            return self.arm.link_pose_list(self._q)
        if self._poses is None:   # the same numbers (plant.native), kept until q changes
            self._poses = self._native.poses(self._q)
        return list(self._poses)

    @property
    def tau_held(self):
        """The torque held over the last step (initially g(q0))."""
        return self._tau.copy()

    @property
    def steps(self):
        return self._steps

    def get_state(self):
        """Deep copy of all internal state (q, v: the links; flexible: theta, w the motors;
        a series sensor: sensor_x, its deflection along n)."""
        state = {
            "q": self._q, "v": self._v, "tau": self._tau, "steps": self._steps,
            "wrench_true": self._wrench_true, "wrench_meas": self._wrench_meas,
            "in_contact": self._in_contact, "ft": self._ft.get_state()}
        if self._flex is not None:
            state.update(self._flex.get_state())
        if self._model_kind == "series":
            state["sensor_x"] = self._x
        return copy.deepcopy(state)

    def set_state(self, state):
        s = copy.deepcopy(state)
        if self._model_kind == "series" and "sensor_x" not in s:  # checked before any change
            raise PlantError("set_state: a plant with a series sensor spring needs sensor_x (the "
                             "sensor's deflection); this state is from a plant without one")
        if self._flex is not None:
            self._flex.set_state(s)  # raises before any change if the motor state is missing
        self._q, self._v, self._tau = s["q"], s["v"], s["tau"]
        self._poses = None
        self._steps = s["steps"]
        self._wrench_true, self._wrench_meas = s["wrench_true"], s["wrench_meas"]
        self._in_contact = s["in_contact"]
        self._ft.set_state(s["ft"])
        if self._model_kind == "series":
            self._x = float(s["sensor_x"])

    def tip_pose(self):
        """7-vector pose of the tool point in world."""
        return se3_to_pose(self.arm.fkine_se3(self._q))
