"""Two arms (PUMA 560 by default; any robot of plant.robot, the same for both) holding one rod (paper section V, Fig. 6, Theorem 2).

One Pinocchio model holds both arms and, when the object is free, the rod (plant.dual_model:
the model, its coordinates, the rod's inertia, the grasp constraints and spring geometry).
Its parameters and their checks (DualArmObjectParams, GRASP_MODELS, OBJECT_CONSTRAINTS) are in
plant.dual_arm_params; this module re-exports them.

Grasp models
------------
rigid
    Closed kinematic chains: a CONTACT_6D pin.RigidConstraintModel between each arm's tool frame
    (the grasp point, joint 6) and the object's grasp frame (object joint), LOCAL, solved by
    pin.constraintDynamics (exact KKT solve of the 12 constraints) with Baumgarte correction.
    `constraint_drift` reports the remaining violation. With object_constraint="clamped" the
    object is held by the world: each tool frame is welded to its (fixed) grasp frame in world,
    the fully constrained case of Theorem 2, and the two arms decouple.
compliant
    A six-axis spring-damper between each tool frame and the object's grasp frame (the force
    sensor's compliance): on the tool, f = k (p_g - p_t) + c (v_g - v_t),
    m = k_r R_t log3(R_t^T R_g) + c_r (w_g - w_t) (world axes, about the tool point); the object
    gets the opposite wrench at the same point (momentum is conserved).

Integration: semi-implicit Euler with sub-steps (see surface_contact). Rigid default sub-step:
RIGID_SUBSTEP_MAX (2.5 ms): the constraint dynamics are exact, nothing stiff is left. Compliant:
the grasp springs are integrated linearly implicitly (see _compliant_dv), so their stiffness
does not limit the step either; default 1 ms. `fastest_mode` (rad/s, dual_model.spring_omega)
is the fastest spring mode: substep = 0.2 / fastest_mode resolves the sensor vibration itself
(slow). Both defaults stay below the friction limit (_common.friction_substep).

Joint models
------------
joint_model "rigid" (default) or "flexible": plant.flexible_joints (the equations, the
integration and the sources of the values), for each joint of both arms with the same six
values; q1/q2 and qd1/qd2 are then the motor-side encoder readings (joint units).

Sensor stiffness
----------------
sensor_stiffness (None: the rigid sensor, today's model) makes each wrist force sensor a
spring-damper about its grasp point (plant.sensor_spring: physics, numbers, values). Rigid
grasp: the sensor spring alone is the compliance, i.e. the compliant grasp model with the
sensor's (k_s, k_r, c_s, c_r), at the rigid default sub-step (the springs are implicit); the
sensor reads the force of the sub-step (sensor_spring.end_force). Compliant grasp: the sensor in
series with the grasp spring, per axis, its deflection x (12, world axes) a state. wrench_i is
then the sensor spring's force, what the JR3 reads.

FMU use: ``advance`` is ``step`` without building the outputs; ``outputs_flat`` and
``link_poses_flat`` give the same numbers as flat lists of floats (the FMU's value list).

Native loop: with the rigid grasp (free or clamped rod, rigid or flexible joints, friction or
not), and with the compliant grasp or the sensor spring alone on rigid joints (free or clamped
rod), ``advance``, the drift and ``link_poses_flat`` run in plant.native's compiled loop when it
is built (``make build``), the same operations as the Python loop here (which stays the
reference, and runs the other cases: series sensors, flexible joints on springs): equal to
rounding (tests/test_native_dynamics.py, tests/test_native_contact.py). RIFI_NATIVE=0 forces
the Python loop.

Outputs: wrench_i is the wrench end effector i EXERTS on the object, world axes, about its
tool point, as acting during the last sub-step. Before the first step the held torques are
tau_i = g_i(q_i) + J_i^T w_i with w_i the equal share (0, 0, W/2, 0, 0, 0) of the weight at the
object frame, moved to tool point i (force W/2 and moment p_i x f): a static start for the
free rigid object with zero internal wrench in the sense of eqs. 14-15.
"""

import copy
import math
from collections import namedtuple

import numpy as np
import pinocchio as pin

from . import _common as C
from . import layout
from . import native
from .errors import PlantError
from .flexible_joints import JOINT_MODELS, FlexibleJoints
from .dual_arm_params import GRASP_MODELS, OBJECT_CONSTRAINTS, DualArmObjectParams
from .dual_model import (GRAVITY, ROD_RADIUS, ROT_STIFFNESS_RADIUS, build_model,
                         grasp_drift, rigid_constraints, rigid_grasp_wrenches, rod_inertia,
                         rod_twist_world, spring_omega)
from .robot import Arm, RobotFriction
from .poses import UpperToFull, as_se3, frame_pose_list, pose_to_se3, se3_to_pose
from .dual_springs import GraspSprings
from .sensor_spring import SensorStiffness
from .sensors import Encoder, ForceTorqueSensor

__all__ = ["DualArmObjectParams", "DualArmObject", "DualOutputs", "GRASP_MODELS", "OBJECT_CONSTRAINTS",
           "ROD_RADIUS", "GRAVITY", "JOINT_MODELS", "ROT_STIFFNESS_RADIUS", "rod_inertia"]

# [start, stop) of each array of DualOutputs in outputs_flat() (the drift is element 49)
_SPLIT = ((0, 6), (6, 12), (12, 18), (18, 24), (24, 30), (30, 36), (36, 43), (43, 49))
DualOutputs = namedtuple("DualOutputs", ["q1", "qd1", "wrench1", "q2", "qd2", "wrench2", "object_pose",
                                         "object_twist", "constraint_drift"])


class DualArmObject(GraspSprings):
    """The dual-arm scene. See the module docstring for the models and conventions."""

    def __init__(self, params=None):
        p = DualArmObjectParams() if params is None else params
        if not isinstance(p, DualArmObjectParams):
            raise PlantError(f"params must be DualArmObjectParams, got {type(p).__name__}")
        self.params = p
        sensor = SensorStiffness(p.sensor_stiffness, p.sensor_rot_stiffness, p.sensor_damping,
                                 p.sensor_rot_damping)
        # rigid grasp on a stiff sensor: the sensor spring is the grasp (module docstring)
        self.rigid = p.grasp_model == "rigid" and sensor.rigid
        self.free = p.object_constraint == "free"
        g1, g2 = layout.grasp_frames(p.object_length)
        self.grasps = (as_se3(p.grasp1, "grasp1") if p.grasp1 is not None else g1,
                       as_se3(p.grasp2, "grasp2") if p.grasp2 is not None else g2)
        self.arms = (Arm(p.robot, p.pedestal, p.tool1, p.base1, p.friction),
                     Arm(p.robot, p.pedestal, p.tool2, p.base2, p.friction))
        self.mass = p.object_mass
        self.inertia_principal = rod_inertia(self.mass, p.object_length)
        oMo0 = pose_to_se3(p.object_pose0, "object_pose0")
        qs = self._initial_joints(oMo0)
        flexible = p.joint_model == "flexible"
        q = self._build_model(qs, oMo0, flexible)
        self._tau = self._static_torques(qs, oMo0)
        self._set_springs(sensor)
        h_max = self._set_joint_model(q, qs, flexible)
        self._set_substep(qs, h_max)
        self._init_dynamics(q, flexible)

    def _initial_joints(self, oMo0):
        """[q1, q2]: each arm's tool at object_pose0 * grasp_i^-1 (inverse kinematics from the
        seeds); PlantError naming the arm that cannot reach its grasp."""
        p = self.params
        qs = []
        for i, (arm, seed) in enumerate(zip(self.arms, (p.q1_seed, p.q2_seed))):
            try:
                qs.append(arm.ikine(oMo0 * self.grasps[i].inverse(), np.asarray(seed, dtype=float)))
            except PlantError as e:
                raise PlantError(f"grasp{i + 1}: arm {i + 1} cannot reach its grasp of object_pose0="
                                 f"{list(np.round(p.object_pose0, 4))}: {e}") from None
        return qs

    def _build_model(self, qs, oMo0, flexible):
        """The combined model of both arms and (free object) the rod (dual_model.build_model),
        its data and the fixed poses of the clamped object; returns the initial configuration
        q (nq) with the free rod placed on arm 1's grasp."""
        ids = build_model(self.arms, self.grasps, self.mass, self.inertia_principal, self.free, flexible)
        self._ids, model = ids, ids.model
        self._pose_frames = ids.link_fids[0] + ids.link_fids[1]
        self.model = model
        self.data = model.createData()
        self.nq, self.nv = model.nq, model.nv
        q = np.zeros(model.nq)
        q[0:6], q[6:12] = qs
        if self.free:
            # object placed on arm 1's grasp exactly (ikine leaves < 1e-10 on arm 2)
            oMt1 = self.arms[0].fkine_se3(qs[0])
            q[12:19] = se3_to_pose(oMt1 * self.grasps[0])
        self._pose_fixed = se3_to_pose(oMo0)
        # fixed world grasp frames of the clamped object: the tool poses at q0 (exactly consistent)
        self._oMg_fixed = [self.arms[i].fkine_se3(qs[i]) for i in range(2)]
        return q

    def _static_torques(self, qs, oMo0):
        """The held torques before the first step (12): tau_i = g_i(q_i) + J_i^T w_i, each arm
        carrying an equal share of the weight at the object frame moved to its tool point, the
        static start with zero internal wrench (eqs. 14-15), so the controllers see no
        internal-force error at t0."""
        f_half = np.array([0.0, 0.0, 0.5 * self.params.object_weight])
        x_obj = oMo0.translation
        w = [np.concatenate((f_half, np.cross(x_obj - self.arms[i].fkine(qs[i])[:3, 3], f_half)))
             for i in range(2)]
        return np.concatenate([self.arms[i].gravity(qs[i]) + self.arms[i].jacobian(qs[i]).T @ w[i]
                               for i in range(2)])

    def _set_joint_model(self, q, qs, flexible):
        """Friction and the joint model: flexible joints (plant.flexible_joints, friction on
        the motors) or rigid ones; returns the largest sub-step they allow (accuracy of the
        fastest joint mode, or the friction limit _common.friction_substep)."""
        p = self.params
        self._flex = None
        robot = self.arms[0].robot
        self._friction = RobotFriction(robot, 2) if p.friction else None
        if flexible:  # friction on the motors; resolve the fastest joint mode (accuracy)
            Minv = pin.computeMinverse(self.model, self.data, q)
            Minv = np.triu(Minv) + np.triu(Minv, 1).T
            self._flex = FlexibleJoints(p.joint_stiffness, p.joint_damping, 2, q[:12], self._tau,
                                        np.diag(Minv)[:12], self._friction, robot)
            return self._flex.max_substep
        D_diag = np.concatenate([np.diag(self.arms[i].inertia(qs[i])) for i in range(2)])
        return C.friction_substep(D_diag, robot) if p.friction else np.inf

    def _set_substep(self, qs, h_max):
        """The integration sub-step (the module docstring's defaults, at most h_max), its
        division of a macro step, the Baumgarte gains, and fastest_mode (rad/s)."""
        p = self.params
        if p.grasp_model == "rigid":  # a sensor spring is implicit: the same sub-step
            h_default = min(C.RIGID_SUBSTEP_MAX, h_max)
        else:
            # the springs are integrated implicitly: they do not limit the step (see _compliant_dv);
            # fastest_mode tells what sub-step would resolve the sensor vibration explicitly.
            h_default = min(C.COMPLIANT_SUBSTEP_MAX, h_max)
        self.fastest_mode = spring_omega(self._k, self._kr, self.mass, self.inertia_principal,
                                         p.object_length, self.arms, qs, self.free)  # rad/s
        self.substep = float(p.substep) if p.substep is not None else h_default
        self._division = C.SubstepDivision(self.substep)
        self._kp, self._kd = C.baumgarte_gains(self.substep, p.baumgarte)

    def _init_dynamics(self, q, flexible):
        """The rigid grasp's constraint models, the work buffers, the sensors and the state at
        t = 0 (at rest in q) with the grasp wrenches of the static torques."""
        p = self.params
        if self.rigid:
            self._cmodels, self._cdatas = rigid_constraints(self._ids, self.data, self.grasps, self._oMg_fixed,
                                                            self._kp, self._kd)
            self._cd = (self._cdatas[0], self._cdatas[1])   # element proxies, looked up once
            self._prox = C.prox_settings()
        self._G = np.zeros((12, self.nv))
        self._e = np.zeros(12)
        self._full = UpperToFull(self.nv)
        self._lfric = None if flexible else self._friction  # rigid joints: friction on the links
        self._tau_full = np.zeros(self.nv)
        self._tau_arms = self._tau_full[:12]   # view: the arms' joints
        self._hv = (None, None)                # (h, h in every element of an nv array)
        self._ft = (ForceTorqueSensor(p.sensors1), ForceTorqueSensor(p.sensors2))
        self._ft_ideal = self._ft[0].ideal and self._ft[1].ideal   # readings = true wrenches
        self._wm_flat = None   # the readings as one list of 12 floats, when known (ideal sensors)
        self._enc = (Encoder(p.sensors1), Encoder(p.sensors2))
        self._q = q
        self._v = np.zeros(self.nv)
        self._qv_flat = None   # (q, v) as lists of floats after a step (outputs_flat reads them)
        self._steps = 0
        s0 = self._tau if self._flex is None else self._flex.spring(self._q[:12])
        if self.rigid:
            self._accel(self._q, self._v, s0)
        else:
            self._compliant_dv(self._q, self._v, s0, self.substep)
        self._set_wrenches(self._grasp_wrenches(), 0.0)
        self._native, self._drift_native = self._native_dynamics(), None

    def _native_dynamics(self):
        """plant.native's loop for this plant when it is built and covers it (the rigid grasp;
        the grasp springs without series sensors, on rigid joints), else None (the Python loop)."""
        springs, frames, ids = None, self.model.frames, self._ids
        if not self.rigid:
            if self._series is not None or self._flex is not None:
                return None
            springs = native.SpringSpec([frames[f] for f in ids.tool_fid],
                                        [frames[f] for f in ids.grasp_fid] if self.free else None,
                                        self._oMg_fixed, self._K12, self._C12, self._sensor_alone)
        if not native.available():
            return None
        try:
            return native.Dynamics(self.model, self._cmodels if self.rigid else (), self._kp, self._kd,
                                   [frames[f] for f in self._pose_frames], self._friction, self._flex,
                                   self.free, springs=springs)
        except native.NativeUnsupported:
            return None

    # --- dynamics of one sub-step ---------------------------------------------------------------
    def _accel(self, q, v, tau):
        """Rigid grasp: accelerations of one sub-step (hot loop), by constraint dynamics."""
        tau_full = self._tau_full
        if self._lfric is not None:
            self._lfric.subtract_from(tau, v[:12], self._tau_arms)   # tau - F(qd)
        else:
            tau_full[:12] = tau
        # eq. 1 for each arm, closed through the object (Newton-Euler of the free-flyer body)
        return pin.constraintDynamics(self.model, self.data, q, v, tau_full, self._cmodels, self._cdatas,
                                      self._prox)

    def _grasp_wrenches(self):
        """Wrench each end effector exerts on the object (world, about its tool point): one
        list of 12 floats [arm 1, arm 2]."""
        if self.rigid:
            return rigid_grasp_wrenches(self._cd, self.data.lambda_c.tolist())
        return [-x for x in self._spring[0].tolist() + self._spring[1].tolist()]

    def _set_wrenches(self, wrenches, dt):
        """Keep the true wrenches (list of 12) and read the sensors over a step dt."""
        W = np.array(wrenches)
        w1, w2 = W[:6], W[6:]
        self._wrench_true = [w1, w2]
        self._wrench_meas = [self._ft[0].measure(w1, dt), self._ft[1].measure(w2, dt)]
        # ideal sensors read the true wrenches: outputs_flat takes the list as it is
        self._wm_flat = wrenches if self._ft_ideal else None

    def _drift(self):
        if self._drift_native is not None:   # the native loop's, as below
            return self._drift_native
        if self.rigid:  # violation at the start of the last sub-step, from the constraint data
            # sums of squares on Python floats (fewer calls than two numpy dot products)
            a, b, c, d, e, f = self._cd[0].contact_placement_error.vector.tolist()
            g, h, i, j, k, m = self._cd[1].contact_placement_error.vector.tolist()
            return math.sqrt(max(a * a + b * b + c * c + d * d + e * e + f * f,
                                 g * g + h * h + i * i + j * j + k * k + m * m))
        return grasp_drift(self._ids, self.data, self._q, self._oMg_fixed)

    # --- public API -----------------------------------------------------------------------------
    def outputs(self):
        """DualOutputs at the current time (arrays, and the drift a float): outputs_flat()
        split. constraint_drift: max over the grasps of |log6(tool^-1 grasp)| (m and rad);
        for `compliant`, the sensor deflection."""
        f = self.outputs_flat()
        return DualOutputs(*(np.array(f[a:b]) for a, b in _SPLIT), f[49])

    def outputs_flat(self):
        """The outputs as one list of 50 floats in DualOutputs order (the FMU's output values).

        One list of Python floats from the lists of q and v that the step made (its finite
        test), the readings' list kept from the step (ideal sensors) and slices, the rod's twist on floats
        (dual_model.rod_twist_world): what the FMU writes, without the nine arrays and
        conversions (~6 us less per step).
        """
        qv, enc = self._qv_flat, self._enc
        ql, vl = qv if qv is not None else (self._q.tolist(), self._v.tolist())
        va = vl[12:18]   # the rod's twist (free)
        if self._flex is not None:   # motor-side encoders and velocities
            fx = self._flex
            q1, q2 = fx.encoder(enc[0], 0).tolist(), fx.encoder(enc[1], 1).tolist()
            vl = fx.w.tolist()
        else:   # an ideal encoder (resolution 0) reads q itself
            q1 = enc[0].measure(self._q[0:6]).tolist() if enc[0].resolution else ql[0:6]
            q2 = enc[1].measure(self._q[6:12]).tolist() if enc[1].resolution else ql[6:12]
        wm = self._wm_flat
        if wm is None:
            wm = self._wrench_meas[0].tolist() + self._wrench_meas[1].tolist()
        if self.free:
            pose = ql[12:19]
            twist = rod_twist_world(pose[3:], va)
        else:
            pose, twist = self._pose_fixed.tolist(), [0.0] * 6
        flat = q1 + vl[0:6] + wm[0:6] + q2 + vl[6:12] + wm[6:12] + pose + twist
        flat.append(self._drift())
        return flat

    def division(self, dt):
        """(dt, n, h): the macro step dt checked and divided into n sub-steps h <= substep, as
        step() and advance() integrate it."""
        return self._division(dt)

    def step(self, tau1, tau2, dt):
        """Integrate [t, t + dt) with tau1, tau2 held; return the outputs at t + dt."""
        self.advance(tau1, tau2, dt)
        return self.outputs()

    def advance(self, tau1, tau2, dt):
        """step() without building the outputs (the FMU reads outputs_flat() instead)."""
        tau = C.check_tau_pair(tau1, tau2)
        dt, n, h = self._division(dt)
        if self._native is not None:
            return self._advance_native(tau, dt, n, h)
        model = self.model
        after = self._sensor_substep if self._series is not None else None
        if self._flex is not None:  # plant.flexible_joints, the object integrated with the links
            q, v, th, w = self._flex.advance(
                tau, self._q.copy(), self._v.copy(), n, h, lambda q, v, s: self._link_accel(q, v, s, h),
                (lambda q, dq: pin.integrate(model, q, dq)) if self.free else (lambda q, dq: q + dq), after)
            motors = sum(th.tolist()) + sum(w.tolist())
        else:
            # v is updated in place; the free q is a new array from each pin.integrate.
            # hv: h in every element, so h * x is an array product (the same numbers as the
            # float times the array, without numpy's conversion of the scalar at each call)
            hv = self._hv[1] if self._hv[0] == h else self._h_vector(h)
            q, v = (self._q if self.free else self._q.copy()), self._v.copy()
            if self.rigid and self._lfric is not None and self.free:   # the hot loop, inlined
                fric, tau_arms, tau_full = self._lfric, self._tau_arms, self._tau_full
                data, cmodels, cdatas, prox = self.data, self._cmodels, self._cdatas, self._prox
                cdyn, integrate = pin.constraintDynamics, pin.integrate
                for _ in range(n):
                    fric.subtract_from(tau, v[:12], tau_arms)   # tau - F(qd) (_accel)
                    # semi-implicit Euler: v[n+1] = v[n] + h a(q[n], v[n]) (eq. 1 of each arm,
                    # closed through the object), q[n+1] = q[n] (+) h v[n+1] (SE(3) for the rod)
                    v += hv * cdyn(model, data, q, v, tau_full, cmodels, cdatas, prox)
                    q = integrate(model, q, hv * v)
            else:
                for _ in range(n):
                    if self.rigid:
                        v += hv * self._accel(q, v, tau)  # semi-implicit Euler: v[n+1] = v[n] + h a(q[n], v[n])
                    else:
                        v += self._compliant_dv(q, v, tau, h)  # linearly implicit in the grasp springs
                        if after is not None:
                            after(v)
                    if self.free:
                        q = pin.integrate(model, q, hv * v)  # q[n+1] = q[n] (+) h v[n+1] (on SE(3) for the rod)
                    else:
                        q += hv * v
            motors = 0.0
        wrenches = self._grasp_wrenches()
        ql, vl = q.tolist(), v.tolist()
        # any NaN or inf makes the sum non-finite
        if not math.isfinite(sum(ql) + sum(vl) + motors + sum(wrenches)):
            self._non_finite(tau, dt)
        if self._flex is not None:
            self._flex.commit(th, w)
        self._q, self._v, self._tau = q, v, tau
        self._qv_flat = (ql, vl)
        self._set_wrenches(wrenches, dt)
        self._steps += 1

    def _advance_native(self, tau, dt, n, h):
        """advance() in plant.native's loop: from the state buffer that holds the state (or a
        copy of it) into the other, so a non-finite step leaves the state as it was."""
        nat, fx = self._native, self._flex
        k = nat.slot(self._q, self._v, *((fx.theta, fx.w) if fx is not None else ()))
        nat.tau[:] = tau
        if nat.advance(k, n, h):
            self._non_finite(tau, dt)
        k = 1 - k
        if fx is not None:
            fx.commit(nat.theta[k], nat.w[k])
        self._q, self._v, self._tau = nat.q[k], nat.v[k], tau
        self._qv_flat = (self._q.tolist(), self._v.tolist())
        out = nat.out.tolist()
        self._drift_native = out[12]
        if not self.rigid:   # the springs' forces of the last sub-step (get_state keeps them)
            self._spring = [nat.out[13:19].copy(), nat.out[19:25].copy()]
        self._set_wrenches(out[:12], dt)
        self._steps += 1

    @staticmethod
    def _non_finite(tau, dt):
        raise PlantError(f"step produced a non-finite state with tau1={tau[:6].tolist()}, "
                         f"tau2={tau[6:].tolist()}, dt={dt}")

    def _h_vector(self, h):
        """An nv array of h (kept for the next step of the same h)."""
        self._hv = (h, np.full(self.nv, h))
        return self._hv[1]

    def _link_accel(self, q, v, s, h):
        """Accelerations (nv) of the links and the object with spring torques s on the arms."""
        if self.rigid:
            return self._accel(q, v, s).copy()
        return self._compliant_dv(q, v, s, h) / h

    def link_poses(self):
        """((7, 7), (7, 7)): poses in world of links 1..6 and the tool of each arm."""
        P = np.array(self._pose_list()).reshape(-1, 7)
        return P[:7], P[7:]

    def link_poses_flat(self):
        """link_poses() as two flat lists of 49 floats (the FMU's output values)."""
        P = self._pose_list()
        return P[:49], P[49:]

    def _pose_list(self):
        if self._native is not None:   # the same numbers (plant.native)
            return self._native.poses(self._q)
        return frame_pose_list(self.model, self.data, self._q, self._pose_frames)

    @property
    def steps(self):
        return self._steps

    @property
    def tau_held(self):
        """The torques [tau1, tau2] (12) held over the last step (initially the static ones)."""
        return self._tau.copy()

    @property
    def q(self):
        """Full configuration [q1, q2, (object pose)] (copy)."""
        return self._q.copy()

    def get_state(self):
        """Deep copy of all internal state (flexible joints: also theta, w of the motors;
        series sensors: sensor_x, their deflections)."""
        state = {
            "q": self._q, "v": self._v, "tau": self._tau, "steps": self._steps,
            "wrench_true": self._wrench_true, "wrench_meas": self._wrench_meas,
            "spring": None if self.rigid else self._spring,
            "ft": [s.get_state() for s in self._ft]}
        if self._flex is not None:
            state.update(self._flex.get_state())
        if self._series is not None:
            state["sensor_x"] = self._x
        return copy.deepcopy(state)

    def set_state(self, state):
        s = copy.deepcopy(state)
        if self._series is not None and "sensor_x" not in s:  # checked before any change
            raise PlantError("set_state: a plant with series sensor springs needs sensor_x (the "
                             "sensors' deflections); this state is from a plant without them")
        if self._flex is not None:
            self._flex.set_state(s)  # raises before any change if the motor state is missing
        self._q, self._v, self._tau = s["q"], s["v"], s["tau"]
        self._qv_flat = None
        self._steps = s["steps"]
        self._wrench_true, self._wrench_meas = s["wrench_true"], s["wrench_meas"]
        self._wm_flat = None
        if s["spring"] is not None:
            self._spring = s["spring"]
            self._drift_native = None   # the drift of the springs is grasp_drift's at the new q
        for sensor, st in zip(self._ft, s["ft"]):
            sensor.set_state(st)
        if self._series is not None:
            self._x = np.array(s["sensor_x"], dtype=float)
