"""Exact numerical linearisation of one macro step of the simulated loop (single arm here, two arms
in cosim.theory.linearise_dual); the numerical core (jacobian, operating_point, choose_step, linearise,
radius_bound) serves both loops.

The loop is the one the master runs, stepped in-process with the library classes the FMUs wrap
(plant.surface_contact.SurfaceContact or plant.dual_arm_object.DualArmObject,
controllers.impedance.ArmController): at t_k the plant's outputs (encoders, wrench sensor) go,
through the sensor-path delay line, into the controller (eq. 24, or eq. 19 with the peer's data,
with the estimator of eq. 8), whose tau_k goes, through the torque-path delay line, to the plant,
which integrates [t_k, t_{k+1}) with its own sub-steps. The delay lines stand for the CommsDelay
instances and algorithm = "jacobi" (cosim.rig.loop_delays: Jacobi makes the controller sample
the outputs of the previous point, one sample on the sensor path; a CommsDelay of N samples
outputs u_{k-N}, fmus/comms_delay.py).

State x_k (everything that carries over a macro step): the plant's q, qd, with flexible joints
(plant joint_model = "flexible") the motors' theta, thetad, and its sensor reading (the wrench of
the last sub-step: it is not a function of q_k, qd_k), the estimator's history q_{k-1}, q_{k-2},
tau_{k-1}, and the delay lines' contents. Constants of the run (the held pose of the trajectory,
the parameters) are not states. One macro step x_{k+1} = F(x_k) is linearised about its fixed
point x* = F(x*) (the run's operating point after the force step): A = dF/dx by central
differences, the step chosen by the agreement of two step sizes.

A loop is a :class:`LoopBase`: ``groups()`` names the state's parts (name, size, scale of the
finite-difference step), ``read()``/``write()`` get and set them, ``step()`` is one macro step.

This module, like cosim.theory.predict, is on the theory side of cosim/ and imports controllers/ and
plant/ (DESIGN.md: the documented exceptions).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopBase", "Loop", "History", "Linearisation", "jacobian", "jacobian_direct", "operating_point",
           "choose_step", "linearise", "relative_difference", "adapter_values", "DELTAS"]

#: Relative step sizes tried for the central differences (per state group scale, see LoopBase.scales).
DELTAS = (1e-7, 1e-8, 1e-9, 1e-10)
#: Settle run after the force step at a stabilising kappa, before Newton: s.
SETTLE_TIME = 0.4
SETTLE_KAPPA = 6.0
#: Finite-difference scales: rad, N (and N m), rad/s is 1 / h (a rad per sample). The force-like
#: states (wrench readings, torques) get a large scale because the plant's round-off in the wrench
#: is k times that of the position (~1e-8 N at 1e9 N/m): with 100 N (a 1e-6 N step) the stiff
#: contact's columns carried 1e-2 relative noise and the spectral radius moved 0.945 .. 1.05
#: between steps at 1e9 N/m (eigenvalue condition numbers ~2e8); with 1e6 (a 1e-2 N step at
#: delta 1e-8, still linear: the law is linear in the wrench, the plant's contact force moves by
#: ~1e-2 N) the radius agrees to 4 digits across steps 5e-9 .. 2e-8.
RAD, NEWTON = 1.0, 1e6


def adapter_values(sc, inst, table):
    """value(name) of an instance as its FMU adapter sees it: the scenario's value, else the
    start value of the adapter's table (the same values the FMU builds its library object from)."""
    starts = {row.name: row.start for row in table}
    inst_ = sc.instances[inst]

    def value(name):
        if name == "robot":   # the robot the FMU holds (a user's is only there): its URDF's path
            from cosim import rig
            return str(rig.robot_of(sc, inst).urdf)
        names = inst_.model.expand(name)
        if any(n in inst_.parameters or n in inst_.inputs for n in names):
            return sc.value(f"{inst}.{name}")
        v = starts[name]
        return list(v) if isinstance(v, (list, tuple)) else v
    return value


class History:
    """The last n values u_{k-1} .. u_{k-n} of a signal: a delay line of n samples, pre-filled with
    the initial value (as CommsDelay's buffer). ``advance(u_k)`` returns [u_k, u_{k-1}, .., u_{k-n}]
    and keeps the newest n."""

    def __init__(self, n, u0):
        self.items = [np.array(u0, dtype=float) for _ in range(n)]

    def advance(self, u):
        seq = [np.asarray(u, dtype=float)] + self.items
        self.items = seq[:len(self.items)]
        return seq


def controller(sc, arm):
    """The ArmController of one instance, built from its values as its FMU builds it."""
    from controllers.impedance import ArmController
    from fmus.arm_controller import VARIABLES, params_from_values
    return ArmController(params_from_values(adapter_values(sc, arm, VARIABLES)))


#: The plant's state entries that carry over a macro step (cosim.theory.linearise states), with their
#: kind: "pos" (rad, m: scale RAD) or "vel" (rad/s: scale RAD / h). The measured wrench is the
#: state "wrench" (the sensor's filter output, else the last sub-step's reading).
PLANT_STATES = {"q": "pos", "v": "vel", "theta": "pos", "w": "vel", "sensor_x": "pos"}
#: Entries that do not: the held torque (an input), counters, what the next step recomputes.
PLANT_NOT_STATES = ("tau", "steps", "wrench_true", "wrench_meas", "in_contact", "ft", "spring")


class LoopBase:
    """What every loop shares: the controllers (``self.ctrls``, one per arm of ``self.arms``), their
    inputs xi and set-point, the scenario's events, impedance changes, the state vector (the
    plant's get_state entries of PLANT_STATES and its wrench readings, each controller's estimator
    history, the delay lines of ``self.lines``) and the step map F. Subclasses build
    ``self.plant`` and ``self.lines`` ({name: (History, scale)}) and define ``step``."""

    def __init__(self, sc, arms):
        self.sc, self.arms, self.h, self.k = sc, list(arms), sc.step_size, 0
        self.ctrls = [controller(sc, a) for a in self.arms]
        self.xi = [np.asarray(sc.value(f"{a}.xi"), dtype=float) for a in self.arms]
        self.setpoint = [np.asarray(sc.value(f"{a}.setpoint"), dtype=float) for a in self.arms]
        self.lines = {}
        self._groups = None
        self._history = None   # history_columns(), once the groups are known
        self.y = None       # the plant's outputs at t_k (None: read them at the next sample)
        self.out = None     # [(tau, diagnostics)] per arm of the last sample (the FMUs' lists)

    # --- one macro step, as the master does it ---------------------------------------------------
    def step(self):
        """One macro step x_{k+1} = F(x_k) as the master makes it (feedthrough order):
        :meth:`sample` at t_k, then :meth:`advance` over [t_k, t_{k+1})."""
        self.sample()
        self.advance()

    def sample(self):
        """The propagation at t_k: the plant's outputs (``self.y``), through the sensor-path
        delay lines, into every controller, by the FMUs' own call (ArmController.evaluate_flat:
        eq. 19 or 24 with the estimate of eq. 8).  Returns ``self.out``, [(tau, diagnostics)]
        per arm as the ArmController FMU outputs them."""
        raise NotImplementedError

    def advance(self):
        """Commit every controller's sample and integrate the plant over [t_k, t_{k+1}) with
        the torques from the torque-path delay lines held (the FMUs' doStep)."""
        raise NotImplementedError

    # --- the scenario ---------------------------------------------------------------------------
    def apply_events(self):
        """The scenario's events at this sample (inputs xi and set-point of the arms only)."""
        for ev in self.sc.events:
            if ev.k != self.k:
                continue
            for inst, name, v in ev.sets:
                if inst in self.arms and (name.startswith("xi") or name.startswith("setpoint")):
                    i = self.arms.index(inst)
                    base, _, idx = name.partition("[")
                    vec = self.xi[i] if base == "xi" else self.setpoint[i]
                    if idx:
                        vec[int(idx.rstrip("]")) - 1] = float(v)
                    else:
                        vec[:] = v

    def set_impedance(self, **values):
        """Change tunable parameters (kappa, m_trans, m_rot, ...) of every controller between samples."""
        for c in self.ctrls:
            c.set_params(dataclasses.replace(c.params, **values))

    def impedance(self):
        return [c.params for c in self.ctrls]

    def restore_impedance(self, saved):
        for c, p in zip(self.ctrls, saved):
            c.set_params(p)

    @property
    def ray(self):
        """(m_trans, m_rot) of the first arm's scenario values: the diagonal ray."""
        a = self.arms[0]
        return float(self.sc.value(f"{a}.m_trans")), float(self.sc.value(f"{a}.m_rot"))

    # --- the configuration chart (a free object's quaternion: cosim.theory.linearise_dual) -------------
    def q_to_x(self, q):
        return np.asarray(q, dtype=float)

    def x_to_q(self, x):
        return x

    # --- the state vector -----------------------------------------------------------------------
    def groups(self):
        """[(name, size, scale)] of the state in pack order (scale: a number or an array)."""
        if self._groups is None:
            ps, g = self.plant.get_state(), []
            for key, val in ps.items():
                if key in PLANT_NOT_STATES:
                    continue
                if key not in PLANT_STATES:
                    raise ValueError(f"cosim.theory.linearise: the plant's state has {key!r}, unknown here: "
                                     "add it to PLANT_STATES (a state) or PLANT_NOT_STATES")
                size = self.q_to_x(val).size if key == "q" else np.size(val)
                g.append((key, size, RAD if PLANT_STATES[key] == "pos" else RAD / self.h))
            g.append(("wrench", 6 * len(_as_list(ps["wrench_meas"])), NEWTON))
            g += [(f"{a}.{n}", 6, s) for a in self.arms
                  for n, s in (("q_prev", RAD), ("q_prev2", RAD), ("tau_prev", NEWTON))]
            for name, (line, scale) in self.lines.items():
                g += [(f"{name}[{j}]", len(scale), scale) for j in range(len(line.items))]
            self._groups = g
        return self._groups

    def read(self):
        ps, d = self.plant.get_state(), {}
        for key, _, _ in self.groups():
            if key in PLANT_STATES:
                d[key] = self.q_to_x(ps[key]) if key == "q" else np.atleast_1d(ps[key])
        fts, wm = _as_list(ps["ft"]), _as_list(ps["wrench_meas"])
        d["wrench"] = np.concatenate([f["y"] if f["y"] is not None else w for f, w in zip(fts, wm)])
        for a, c in zip(self.arms, self.ctrls):
            t = c.tde_state()
            d[f"{a}.q_prev"], d[f"{a}.q_prev2"], d[f"{a}.tau_prev"] = t.q_prev, t.q_prev2, t.tau_prev
        for name, (line, _) in self.lines.items():
            for j, u in enumerate(line.items):
                d[f"{name}[{j}]"] = u
        return d

    def write(self, d):
        self.y = None                      # the plant's state changes: its outputs too
        ps = self.plant.get_state()
        for key in d:
            if key in PLANT_STATES:
                ps[key] = (self.x_to_q(d[key]) if key == "q" else
                           float(d[key][0]) if np.isscalar(ps[key]) else d[key])
        fts = _as_list(ps["ft"])
        wm = [d["wrench"][6 * i:6 * i + 6].copy() for i in range(len(fts))]
        for f, w in zip(fts, wm):
            if f["y"] is not None:
                f["y"] = w.copy()
        ps["wrench_meas"] = wm if isinstance(ps["wrench_meas"], list) else wm[0]
        self.plant.set_state(ps)
        for a, c in zip(self.arms, self.ctrls):
            c.set_tde_state(dataclasses.replace(c.tde_state(), q_prev=d[f"{a}.q_prev"].copy(),
                                                q_prev2=d[f"{a}.q_prev2"].copy(),
                                                tau_prev=d[f"{a}.tau_prev"].copy()))
        for name, (line, _) in self.lines.items():
            line.items = [d[f"{name}[{j}]"].copy() for j in range(len(line.items))]

    def pack(self):
        d = self.read()
        return np.concatenate([np.asarray(d[n], dtype=float).ravel() for n, _, _ in self.groups()])

    def unpack(self, x):
        x, d, i = np.asarray(x, dtype=float), {}, 0
        for n, size, _ in self.groups():
            d[n] = x[i:i + size].copy()
            i += size
        self.write(d)

    def parts(self, x):
        """{name: the part of x} (the operating point, by name)."""
        out, i = {}, 0
        for n, size, _ in self.groups():
            out[n] = x[i:i + size]
            i += size
        return out

    def scales(self):
        """Per-state scale of the finite-difference steps (the groups' scales)."""
        return np.concatenate([np.broadcast_to(np.asarray(s, dtype=float), (size,))
                               for _, size, s in self.groups()])

    def F(self, x):
        """x_{k+1} = F(x_k): one macro step from state x (the loop is left at x_{k+1})."""
        self.unpack(x)
        self.step()
        return self.pack()

    # --- the chain rule through the torques (jacobian) -------------------------------------------
    def history_columns(self):
        """[(q_{k-1}, q_{k-2}, tau_{k-1}) positions in x] of each arm's estimator history."""
        if self._history is None:
            at, i = {}, 0
            for n, size, _ in self.groups():
                at[n] = np.arange(i, i + size)
                i += size
            self._history = [(at[f"{a}.q_prev"], at[f"{a}.q_prev2"], at[f"{a}.tau_prev"])
                             for a in self.arms]
        return self._history

    def torques(self, x):
        """The controllers' torques at state x (6 an arm, in arm order): the sample alone."""
        self.unpack(x)
        return np.concatenate([np.asarray(tau, dtype=float) for tau, _ in self.sample()])

    def F_torques(self, x, tau):
        """F(x) with the controllers' torques set to tau (6 an arm) at their outputs: what the
        torque lines and the plant receive, and what each estimator keeps as tau_{k-1}."""
        self.unpack(x)
        out = self.sample()
        self.out = [(tau[6 * i:6 * i + 6].tolist(), d) for i, (_, d) in enumerate(out)]
        self.advance()
        y = self.pack()
        for i, (_, _, tau_prev) in enumerate(self.history_columns()):
            y[tau_prev] = tau[6 * i:6 * i + 6]
        return y


def _as_list(v):
    return v if isinstance(v, list) else [v]


def check_encoders(sensors):
    """Refuse quantised encoders (sensors: the plant's SensorParams): round() has no derivative."""
    for s in sensors:
        if s.encoder_counts_per_rev:
            raise ValueError("cosim.theory.linearise: quantised encoders have no linearisation "
                             "(set plant.encoder_counts_per_rev = 0)")


class Loop(LoopBase):
    """The closed single-arm loop in-process: plant, controller, delay lines (see module doc)."""

    def __init__(self, sc):
        from fmus.surface_contact_plant import VARIABLES as PLANT_VARS
        from fmus.surface_contact_plant import params_from_values as plant_params
        from plant.surface_contact import SurfaceContact

        from cosim import rig
        arms, plant = rig.arms(sc), rig.plant(sc)
        if len(arms) != 1 or sc.instances[plant].model.model_name != "SurfaceContactPlant":
            raise ValueError("cosim.theory.linearise: single-arm scenarios (one ArmController, a "
                             "SurfaceContactPlant) only")
        super().__init__(sc, arms)
        self.arm, self.ctrl = self.arms[0], self.ctrls[0]
        self.plant = SurfaceContact(plant_params(adapter_values(sc, plant, PLANT_VARS)))
        check_encoders([self.plant.params.sensors])
        d = rig.loop_delays(sc)[self.arm]
        jac = 1 if sc.algorithm == "jacobi" else 0
        self.e_sensor, self.e_torque = d["sensor"] + jac, d["torque"]
        y = self.plant.outputs()
        self.lines = {"sensor": (History(self.e_sensor, np.r_[y.q, y.wrench]), np.r_[np.full(6, RAD), np.full(6, NEWTON)]),
                      "torque": (History(self.e_torque, self.plant.tau_held), np.full(6, NEWTON))}
        self.xi0, self.setpoint0 = self.xi[0], self.setpoint[0]

    # --- one macro step, as the master does it ------------------------------------------------
    def sample(self):
        y = self.y = self.plant.outputs() if self.y is None else self.y
        if self.e_sensor:
            s = self.lines["sensor"][0].advance(np.r_[y.q, y.wrench])[self.e_sensor]   # y_{k - e_s}
            q, w = s[:6].tolist(), s[6:].tolist()
        else:        # no line: the FMU's own lists (the benchmark times this path as the models)
            q, w = y.q.tolist(), y.wrench.tolist()
        self.out = [self.ctrl.evaluate_flat(q, w, None, None, self.setpoint0.tolist(),
                                            self.xi0.tolist())]                          # eq. 24
        return self.out

    def advance(self):
        self.ctrl.commit()
        tau = self.out[0][0]
        if self.e_torque:
            tau = self.lines["torque"][0].advance(tau)[self.e_torque]                  # tau_{k - e_t}
        self.y = self.plant.step(tau, self.h)                                           # held
        self.k += 1


# --------------------------------------------------------------------------- the numerical core


def jacobian(loop, x, delta):
    """Central differences dF/dx at x, step delta * scale per state.

    The columns of the controllers' history of eq. 8 (q_{k-1}, q_{k-2}, tau_{k-1} of each arm)
    by the chain rule: the history reaches the rest of the step only through the torques tau(x)
    the controllers compute from it, and through the shift q_{k-2}' = q_{k-1}. So
    dF/dx_c = dF/dtau . dtau/dx_c + the shift, where dF/dtau (the step with the torques set at
    the controllers' outputs, LoopBase.F_torques) takes one central difference per torque and
    dtau/dx_c one of the controllers alone (no plant step). The plant steps of a Jacobian go
    from 2 n to 2 (n - 18 arms + 6 arms): with the dual arm's flexible joints 216 to 168.
    Both are central differences of the same map with the same steps: they agree to the
    differences' own accuracy (tests/test_linearise.py)."""
    h = delta * loop.scales()
    A = np.empty((x.size, x.size))
    hist = loop.history_columns()
    ctrl = np.concatenate([np.r_[a, b, c] for a, b, c in hist])
    for i in np.setdiff1d(np.arange(x.size), ctrl):
        A[:, i] = _central(loop.F, x, i, h[i])
    tau_at = np.concatenate([c for _, _, c in hist])       # tau_{k-1}: the torques' scale
    t0, ht = loop.torques(x), h[tau_at]
    dF_dtau = np.empty((x.size, t0.size))
    for j in range(t0.size):
        dF_dtau[:, j] = _central(lambda t: loop.F_torques(x, t), t0, j, ht[j])
    for i in ctrl:
        A[:, i] = dF_dtau @ _central(loop.torques, x, i, h[i])
    for q_prev, q_prev2, _ in hist:                        # q_{k-2}' = q_{k-1}
        A[q_prev2, q_prev] += 1.0
    return A


def _central(f, x, i, h):
    """(f(x + h e_i) - f(x - h e_i)) / 2 h."""
    xp, xm = x.copy(), x.copy()
    xp[i] += h
    xm[i] -= h
    return (f(xp) - f(xm)) / (2.0 * h)


def jacobian_direct(loop, x, delta):
    """Central differences dF/dx at x over every state, the controllers' history too (what
    :func:`jacobian` computes by the chain rule; the tests compare the two)."""
    h = delta * loop.scales()
    A = np.empty((x.size, x.size))
    for i in range(x.size):
        A[:, i] = _central(loop.F, x, i, h[i])
    return A


def operating_point(loop, x0, A=None, delta=1e-8, tol=1e-10, max_iter=12):
    """Fixed point x* = F(x*) by Newton with backtracking (A reused while the residual halves,
    else recomputed at the current point). Returns (x*, the last A)."""
    x = x0.copy()
    scale = loop.scales()
    norm = (lambda r: float(np.max(np.abs(r) / scale)))
    r = loop.F(x) - x
    fresh = A is None
    for _ in range(max_iter):
        if norm(r) < tol:
            break
        if A is None:
            A, fresh = jacobian(loop, x, delta), True
        dx = np.linalg.solve(A - np.eye(x.size), -r)
        for t in (1.0, 0.5, 0.25, 0.125):
            xn = x + t * dx
            rn = loop.F(xn) - xn
            if norm(rn) < 0.5 * norm(r):
                break
        else:
            if fresh:
                break          # no progress with a fresh Jacobian: round-off level reached
            A = None
            continue
        x, r = xn, rn
    return x, A


@dataclass(frozen=True)
class Linearisation:
    """A = dF/dx at the operating point x*, its spectral radius and eigenvalues, and the
    finite-difference check: the relative difference of A at the chosen step and at 2 times it;
    point: the operating point's plant parts by name (q, wrench, ...)."""

    A: np.ndarray
    x: np.ndarray
    radius: float
    eigenvalues: np.ndarray
    delta: float
    agreement: float
    point: dict = dataclasses.field(default_factory=dict)

    def record(self) -> dict:
        ev = sorted(self.eigenvalues, key=lambda z: -abs(z))[:6]
        return {"spectral_radius": self.radius, "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
                "fd_step": self.delta, "fd_agreement": self.agreement, "states": int(self.x.size),
                "operating_point": {k: np.asarray(v).tolist() for k, v in self.point.items()}}


def relative_difference(A, B):
    return float(np.abs(A - B).max() / max(np.abs(A).max(), 1e-300))


def choose_step(loop, x, deltas=DELTAS):
    """(delta, agreement): the step of ``deltas`` at which the central differences at delta and
    2 delta agree best (max entry difference over max entry), at the fixed point x. Too large a
    step leaves the linear range of the contact (a penetration of 20 N / k), too small a one
    drowns in round-off; x must be the fixed point because the smoothed Coulomb friction has a
    kink at qd = 0 (its even part |tanh(qd / v0)| cancels in a central difference only when it is
    centred there: the linearisation is then its mean slope, as cosim.theory.predict.joint_damping)."""
    best = (None, math.inf)
    for d in deltas:
        a = relative_difference(jacobian(loop, x, d), jacobian(loop, x, 2.0 * d))
        if a < best[1]:
            best = (d, a)
    return best


def _plant_point(loop, x):
    p = loop.parts(x)
    return {n: v for n, v in p.items() if "." not in n and "[" not in n}


def linearise(loop, x0=None, A0=None, delta=None, check=True):
    """Linearisation of one macro step about the fixed point nearest x0 (default: the loop's
    current state). delta None: chosen at the fixed point by :func:`choose_step`; check: the
    agreement of the steps delta and 2 delta is measured (else NaN)."""
    x0 = loop.pack() if x0 is None else x0
    x, A = operating_point(loop, x0, A0, 1e-8 if delta is None else delta)
    agreement = math.nan
    if delta is None:
        delta, agreement = choose_step(loop, x)
    A = jacobian(loop, x, delta)
    if check and not math.isfinite(agreement):
        agreement = relative_difference(A, jacobian(loop, x, 2.0 * delta))
    ev = np.linalg.eigvals(A)
    return Linearisation(A, x, float(np.abs(ev).max()), ev, delta, agreement, _plant_point(loop, x))


