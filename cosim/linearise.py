"""Exact numerical linearisation of one macro step of the simulated single-arm loop.

The loop is the one the master runs, stepped in-process with the library classes the FMUs wrap
(plant.surface_contact.SurfaceContact, controllers.impedance.ArmController): at t_k the plant's
outputs (encoders, wrench sensor) go, through the sensor-path delay line, into the controller
(eq. 24 with the estimator of eq. 8), whose tau_k goes, through the torque-path delay line, to
the plant, which integrates [t_k, t_{k+1}) with its own sub-steps. The delay lines stand for
the CommsDelay instances and algorithm = "jacobi" (cosim.theory.loop_delays: Jacobi makes the
controller sample the outputs of the previous point, one sample on the sensor path).

State x_k (everything that carries over a macro step): the plant's q, qd and its sensor reading
(the wrench of the last sub-step: it is not a function of q_k, qd_k), the estimator's history
q_{k-1}, q_{k-2}, tau_{k-1}, and the delay lines' contents. Constants of the run (the held
pose of the trajectory, the parameters) are not states. One macro step x_{k+1} = F(x_k) is
linearised about its fixed point x* = F(x*) (the run's operating point after the force step):
A = dF/dx by central differences, the step chosen by the agreement of two step sizes.

This module, like cosim.theory, is on the theory side of cosim/ and imports controllers/ and
plant/ (DESIGN.md: the documented exceptions).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Loop", "Linearisation", "build_loop", "linearise", "radius_bound", "DELTAS"]

#: Relative step sizes tried for the central differences (per state group scale, see _scales).
DELTAS = (1e-7, 1e-8, 1e-9, 1e-10)
#: Settle run after the force step at a stabilising kappa, before Newton: s.
SETTLE_TIME = 0.4
SETTLE_KAPPA = 6.0


def adapter_values(sc, inst, table):
    """value(name) of an instance as its FMU adapter sees it: the scenario's value, else the
    start value of the adapter's table (the same values the FMU builds its library object from)."""
    starts = {row.name: row.start for row in table}
    inst_ = sc.instances[inst]

    def value(name):
        names = inst_.model.expand(name)
        if any(n in inst_.parameters or n in inst_.inputs for n in names):
            return sc.value(f"{inst}.{name}")
        v = starts[name]
        return list(v) if isinstance(v, (list, tuple)) else v
    return value


class Loop:
    """The closed single-arm loop in-process: plant, controller, delay lines (see module doc)."""

    def __init__(self, sc):
        from controllers.impedance import ArmController
        from fmus.arm_controller import VARIABLES as ARM_VARS
        from fmus.arm_controller import params_from_values as arm_params
        from fmus.surface_contact_plant import VARIABLES as PLANT_VARS
        from fmus.surface_contact_plant import params_from_values as plant_params
        from plant.surface_contact import SurfaceContact

        from .theory import _arms, _plant, loop_delays
        arms, plant = _arms(sc), _plant(sc)
        if len(arms) != 1 or sc.instances[plant].model.model_name != "SurfaceContactPlant":
            raise ValueError("cosim.linearise: single-arm scenarios (one ArmController, a "
                             "SurfaceContactPlant) only")
        self.sc, self.arm, self.h = sc, arms[0], sc.step_size
        self.plant = SurfaceContact(plant_params(adapter_values(sc, plant, PLANT_VARS)))
        self.ctrl = ArmController(arm_params(adapter_values(sc, self.arm, ARM_VARS)))
        if self.plant.params.sensors.encoder_counts_per_rev:
            raise ValueError("cosim.linearise: quantised encoders have no linearisation "
                             "(set plant.encoder_counts_per_rev = 0)")
        d = loop_delays(sc)[self.arm]
        jac = 1 if sc.algorithm == "jacobi" else 0
        self.e_sensor, self.e_torque = d["sensor"] + jac, d["torque"]
        y = self.plant.outputs()
        self.sensor_line = [np.r_[y.q, y.wrench] for _ in range(self.e_sensor)]  # pre-filled
        self.torque_line = [self.plant.tau_held for _ in range(self.e_torque)]
        self.xi = np.asarray(sc.value(f"{self.arm}.xi"), dtype=float)
        self.setpoint = np.asarray(sc.value(f"{self.arm}.setpoint"), dtype=float)
        self.k = 0

    # --- one macro step, as the master does it ------------------------------------------------
    def step(self):
        y = self.plant.outputs()
        self.sensor_line.append(np.r_[y.q, y.wrench])
        s = self.sensor_line.pop(0)                                    # y_{k - e_s}
        tau, _ = self.ctrl.step(s[:6], s[6:], xi=self.xi, setpoint=self.setpoint)  # eq. 24
        self.torque_line.append(tau)
        self.plant.step(self.torque_line.pop(0), self.h)               # tau_{k - e_t} held
        self.k += 1

    def apply_events(self):
        """The scenario's events at this sample (inputs xi and set-point of the arm only)."""
        for ev in self.sc.events:
            if ev.k != self.k:
                continue
            for inst, name, v in ev.sets:
                if inst == self.arm and (name.startswith("xi") or name.startswith("setpoint")):
                    base, _, idx = name.partition("[")
                    vec = self.xi if base == "xi" else self.setpoint
                    if idx:
                        vec[int(idx.rstrip("]")) - 1] = float(v)
                    else:
                        vec[:] = v

    def set_impedance(self, **values):
        """Change tunable controller parameters (kappa, m_trans, m_rot, ...) between samples."""
        self.ctrl.set_params(dataclasses.replace(self.ctrl.params, **values))

    # --- the state vector ---------------------------------------------------------------------
    def pack(self):
        ps, cs = self.plant.get_state(), self.ctrl.get_state()
        w = ps["ft"]["y"] if ps["ft"]["y"] is not None else ps["wrench_meas"]
        parts = [ps["q"], ps["v"], w, cs.tde.q_prev, cs.tde.q_prev2, cs.tde.tau_prev,
                 *self.sensor_line, *self.torque_line]
        return np.concatenate(parts)

    def unpack(self, x):
        ps, cs = self.plant.get_state(), self.ctrl.get_state()
        x = np.asarray(x, dtype=float)
        ps["q"], ps["v"] = x[0:6].copy(), x[6:12].copy()
        ps["wrench_meas"] = x[12:18].copy()
        if ps["ft"]["y"] is not None:
            ps["ft"]["y"] = x[12:18].copy()
        tde = dataclasses.replace(cs.tde, q_prev=x[18:24].copy(), q_prev2=x[24:30].copy(),
                                  tau_prev=x[30:36].copy())
        self.plant.set_state(ps)
        self.ctrl.set_state(dataclasses.replace(cs, tde=tde, pending=None))
        i = 36
        for j in range(self.e_sensor):
            self.sensor_line[j] = x[i:i + 12].copy()
            i += 12
        for j in range(self.e_torque):
            self.torque_line[j] = x[i:i + 6].copy()
            i += 6

    def scales(self):
        """Per-state scale of the finite-difference steps: rad, rad/s (rad per sample), N, N m."""
        s = [1.0] * 6 + [1.0 / self.h] * 6 + [100.0] * 6 + [1.0] * 12 + [100.0] * 6
        s += ([1.0] * 6 + [100.0] * 6) * self.e_sensor + [100.0] * 6 * self.e_torque
        return np.array(s)

    def F(self, x):
        """x_{k+1} = F(x_k): one macro step from state x (the loop is left at x_{k+1})."""
        self.unpack(x)
        self.step()
        return self.pack()


def build_loop(sc, settle_kappa=SETTLE_KAPPA, settle_time=SETTLE_TIME):
    """The loop at the run's operating point region: the scenario run in-process up to its last
    event, then settle_time more with M raised to settle_kappa times the kappa form (stable for
    every row of the sweep), so that Newton (:func:`operating_point`) starts close."""
    loop = Loop(sc)
    last = max((ev.k for ev in sc.events), default=0)
    for _ in range(last + 1):
        loop.apply_events()
        loop.step()
    saved = loop.ctrl.params
    loop.set_impedance(impedance_form="kappa", kappa=settle_kappa)
    for _ in range(int(round(settle_time / sc.step_size))):
        loop.step()
    loop.ctrl.set_params(saved)
    return loop


def jacobian(loop, x, delta):
    """Central differences dF/dx at x, step delta * scale per state."""
    h = delta * loop.scales()
    A = np.empty((x.size, x.size))
    for i in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[i] += h[i]
        xm[i] -= h[i]
        A[:, i] = (loop.F(xp) - loop.F(xm)) / (2.0 * h[i])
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
    finite-difference check: the relative difference of A at the chosen step and at 1/4 of it."""

    A: np.ndarray
    x: np.ndarray
    radius: float
    eigenvalues: np.ndarray
    delta: float
    agreement: float

    def record(self) -> dict:
        ev = sorted(self.eigenvalues, key=lambda z: -abs(z))[:6]
        return {"spectral_radius": self.radius, "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
                "fd_step": self.delta, "fd_agreement": self.agreement,
                "operating_point_q": self.x[:6].tolist(), "wrench": self.x[12:18].tolist()}


def _rel(A, B):
    return float(np.abs(A - B).max() / max(np.abs(A).max(), 1e-300))


def choose_step(loop, x, deltas=DELTAS):
    """(delta, agreement): the step of ``deltas`` at which the central differences at delta and
    2 delta agree best (max entry difference over max entry), at the fixed point x. Too large a
    step leaves the linear range of the contact (a penetration of 20 N / k), too small a one
    drowns in round-off; x must be the fixed point because the smoothed Coulomb friction has a
    kink at qd = 0 (its even part |tanh(qd / v0)| cancels in a central difference only when it is
    centred there: the linearisation is then its mean slope, as cosim.theory.joint_damping)."""
    best = (None, math.inf)
    for d in deltas:
        a = _rel(jacobian(loop, x, d), jacobian(loop, x, 2.0 * d))
        if a < best[1]:
            best = (d, a)
    return best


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
        agreement = _rel(A, jacobian(loop, x, 2.0 * delta))
    ev = np.linalg.eigvals(A)
    return Linearisation(A, x, float(np.abs(ev).max()), ev, delta, agreement)


def radius_bound(sc, lo, hi, rtol=1e-3, param="kappa"):
    """Least kappa (param "kappa") or scale s of M = s diag(m1 I3, m2 I3) (param "scale", along the
    scenario's (m_trans, m_rot)) with the exact linearisation's spectral radius < 1, by bisection
    on [lo, hi] (radius >= 1 at lo, < 1 at hi, else the bracket is widened twice by 2).
    Returns {"bound", "bracket", "radius_lo", "radius_hi", "fd_step", "fd_agreement", "probes"}."""
    loop = build_loop(sc)
    base = loop.pack()
    arm = loop.arm
    ray = (float(sc.value(f"{arm}.m_trans")), float(sc.value(f"{arm}.m_rot")))
    probes, cache, step = [], {}, [None]

    def lin(v):
        if v not in cache:
            if param == "kappa":
                loop.set_impedance(impedance_form="kappa", kappa=v)
            else:
                loop.set_impedance(impedance_form="diagonal", m_trans=v * ray[0], m_rot=v * ray[1])
            near = min(cache, key=lambda u: abs(math.log(u / v)), default=None)
            x0, A0 = (base, None) if near is None else (cache[near].x, cache[near].A)
            cache[v] = linearise(loop, x0, A0, step[0], check=False)
            step[0] = cache[v].delta
            probes.append({"value": v, "radius": cache[v].radius, "fd_agreement": cache[v].agreement})
        return cache[v]

    for _ in range(3):
        if lin(lo).radius >= 1.0:
            break
        lo /= 2.0
    for _ in range(3):
        if lin(hi).radius < 1.0:
            break
        hi *= 2.0
    ok = lin(lo).radius >= 1.0 > lin(hi).radius
    while ok and hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        if lin(mid).radius < 1.0:
            hi = mid
        else:
            lo = mid
    final, delta = lin(hi), step[0]
    agreement = _rel(final.A, jacobian(loop, final.x, 2.0 * delta))   # the check at the bound
    return {"bound": hi if ok else None, "bracket": [lo, hi], "radius_lo": lin(lo).radius,
            "radius_hi": final.radius, "fd_step": delta, "fd_agreement": agreement,
            "fd_agreement_first": probes[0]["fd_agreement"], "probes": probes,
            "linearisation": final.record()}
