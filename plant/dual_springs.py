"""The dual-arm scene's springs at the grasps (plant.dual_arm_object's module docstring: the
compliant grasp, the sensor springs alone or in series): their values and one sub-step of
their linearly implicit integration. A base class of DualArmObject, split from it to keep that
module readable; it reads the scene's model, data and buffers."""

import math

import numpy as np
import pinocchio as pin

from .dual_model import ROT_STIFFNESS_RADIUS, grasp_deflections
from .sensor_spring import SeriesSpring, end_force, implicit_spring_dv

__all__ = ["GraspSprings"]


class GraspSprings:
    """The grasp springs of DualArmObject (compliant grasp, sensor springs)."""

    def _set_springs(self, sensor):
        """Stiffness and damping of the grasp springs (DualArmObjectParams' defaults), or the
        sensor spring alone (rigid grasp), or the sensor in series with the grasp spring
        (SeriesSpring, its deflections a state); _k, _kr the effective stiffnesses."""
        p = self.params
        k = float(p.grasp_stiffness)
        kr = float(p.grasp_rot_stiffness) if p.grasp_rot_stiffness is not None else k * ROT_STIFFNESS_RADIUS ** 2
        c = float(p.grasp_damping) if p.grasp_damping is not None else 0.4 * math.sqrt(k * self.mass / 2.0)
        cr = c * ROT_STIFFNESS_RADIUS ** 2 if p.grasp_rot_stiffness is None else (c * kr / k)
        self._K12 = np.tile([k, k, k, kr, kr, kr], 2)
        self._C12 = np.tile([c, c, c, cr, cr, cr], 2)
        self._series = None
        self._sensor_alone = False
        if not sensor.rigid:
            ks, cs = np.tile(sensor.k, 2), np.tile(sensor.c, 2)
            if p.grasp_model == "rigid":  # the sensor spring alone
                self._K12, self._C12 = ks, cs
                self._sensor_alone = True
            else:  # the sensor in series with the grasp spring
                self._series = SeriesSpring(ks, cs, self._K12, self._C12)
                self._x = np.zeros(12)   # the sensors' deflections (world axes)
        keff = self._K12 if self._series is None else self._series.k_eq
        self._k, self._kr = float(keff[0]), float(keff[3])

    def _compliant_dv(self, q, v, tau, h):
        """Compliant grasp (or sensor springs): velocity increment of one linearly implicit
        Euler sub-step (sensor_spring.implicit_spring_dv) of the springs between each tool and
        its grasp frame (dual_model.grasp_deflections): spring wrench on tool i w_i = K e_i +
        C G_i v, generalised force -sum G_i^T w_i. The arms' friction and the rest of the
        dynamics are explicit, as in semi-implicit Euler."""
        model, data = self.model, self.data
        tau_full = self._tau_full
        tau_full[:12] = tau - self._lfric(v[:12]) if self._lfric is not None else tau
        pin.computeAllTerms(model, data, q, v)  # D (upper triangle), nle = C qd + g, joint Jacobians
        M = self._full(data.M)
        G, e = self._G, self._e
        grasp_deflections(self._ids, data, self._oMg_fixed, G, e)
        Gv = G @ v
        if self._series is None:
            K, Cd = self._K12, self._C12
            w = K * e + Cd * Gv  # spring-damper wrenches on the tools (world, tool points): f~_i = -w_i (eq. 1)
        else:  # sensor and grasp in series: F(t + h) = F0 x + K_eff e+ + C_eff e'+
            _, K, Cd = self._series.coefficients(h)
            w = self._series.force(self._x, e, Gv, h)  # the sensors' springs
        dv = implicit_spring_dv(M, tau_full - data.nle, G, w, Gv, K, Cd, h)
        if self._sensor_alone:  # the sensor reads the force of the sub-step (end_force)
            w = end_force(e, G, v + dv, K, Cd, h)
        self._spring = [w[:6].copy(), w[6:].copy()]
        return dv

    def _sensor_substep(self, v):
        """Series sensors: their deflections x at the end of the sub-step that _compliant_dv
        set up (e+ ~ e + h G v+, e'+ = G v+), v the sub-step's new velocity."""
        Gv = self._G @ v
        h = self._series.h
        self._x = self._series.node(self._x, self._e + h * Gv, Gv, h)
