"""The wrist force sensor's own stiffness (the JR3 between the flange and the tool or object).

The sensor is a stiff six-axis spring-damper. Here it acts about the tool point (the ball
centre, the grasp point), diagonal and isotropic: translational stiffness k_s and damping c_s
on x, y, z, rotational k_r, c_r on the three rotations (world axes; isotropic, so the axes do
not matter). That is the sensor's compliance referred to the tool point without the lever-arm
coupling terms; for the single arm the rod lies along the surface normal, so a normal force
bends nothing and the normal compliance at the tip is exactly 1 / k_s.

Why the tool beyond the sensor is massless here. The tool (ball-tipped rod, or the sensor's
tool plate and the grasp) weighs a few hundred grams: m_t = 0.3 kg on k_s = 1e7 N/m rings at
sqrt(k_s / m_t) = 5.8e3 rad/s (920 Hz), 9x the controllers' Nyquist frequency (100 Hz at 5 ms)
and far above every mode they act on; resolving it would need sub-steps of OMEGA_H / 5.8e3 =
35 us, 30-70x more than today's 1-2.5 ms. With a massless tool the node between the sensor and
the contact (grasp) is in quasi-static balance, the sensor is a spring in SERIES with the
contact or grasp, and the sub-step count is unchanged. What remains is the arm (or rod) on the
sensor spring: e.g. the tool's effective normal mass 10.6 kg on 1e7 N/m, 970 rad/s (155 Hz),
which the scenes integrate linearly implicitly (stable at any sub-step).

Series of two Kelvin-Voigt elements (SeriesSpring), per axis: sensor (k_s, c_s), contact or
grasp (k_o, c_o), total deflection e, sensor deflection x, massless node between::

    k_s x + c_s x' = k_o (e - x) + c_o (e' - x')        (the force F through both)

* undamped (c_s = c_o = 0): x = k_o e / (k_s + k_o), F = k_eq e with
  k_eq = k_s k_o / (k_s + k_o): exactly a softer spring, no state;
* proportional damping (c_s / k_s = c_o / k_o = tau): F = k_eq (e + tau e'), exactly a
  Kelvin-Voigt element (k_eq, tau k_eq), whatever x is;
* otherwise the series is NOT a Kelvin-Voigt element: its impedance
  (k_s + c_s s)(k_o + c_o s) / ((k_s + k_o) + (c_s + c_o) s) is not first order, and x is a
  state (first order, time constant (c_s + c_o) / (k_s + k_o), 5.9e-5 s for k_o = 1e6,
  c_o = 650, k_s = 1e7, c_s = 0), kept in the scenes' get_state.

Over a sub-step h, x is integrated by backward Euler: the node goes from x to
x^ = (a x + k_o e + c_o e') / D, a = (c_s + c_o) / h, D = a + k_s + k_o, and the force is the
sensor spring's, F = k_s x^ + c_s (x^ - x) / h = F0 x + K_eff e + C_eff e' (SeriesSpring:
affine in the deflection and its rate, the form the scenes' linearly implicit springs take,
and exact in the two special cases above). That F is what the JR3 reads. As k_s grows, x -> 0
and F -> k_o e + c_o e': the contact or grasp alone, the error O(1 / k_s).

Values. No stiffness figure of the JR3 67M25 / 100M40 (or of an ATI sensor) was found in the
material searched (2026-12-22: JR3 and ATI product pages, ROS drivers; none lists one). A value
of the order of 1e7 N/m translational and ~5e3 N m/rad rotational is an ASSUMPTION, the order
of strain-gauge six-axis wrist sensors of this size; the default is the rigid sensor (infinite
stiffness, today's model). The rotational default k_r = k_s R^2 / 2 (and c_r = c_s R^2 / 2)
takes R = SENSOR_RADIUS, half the 67 mm diameter of the JR3 67M25: the bending stiffness of a
ring of axial springs of total stiffness k_s at radius R (an assumption too).
"""

import math

import numpy as np

from . import _common as C

__all__ = ["SENSOR_RADIUS", "SensorStiffness", "SeriesSpring", "implicit_spring_dv", "end_force"]

SENSOR_RADIUS = 0.0335  # m: half the 67 mm diameter of a JR3 67M25 (k_r = k_s R^2 / 2)


class SensorStiffness:
    """The sensor's per-axis stiffness and damping (6,) from the scenes' four parameters.

    sensor_stiffness None or inf: the rigid sensor (`rigid` is True, nothing else is used).
    sensor_rot_stiffness / sensor_rot_damping None: k_s R^2 / 2 and c_s R^2 / 2.
    """

    def __init__(self, stiffness=None, rot_stiffness=None, damping=0.0, rot_damping=None):
        self.rigid = stiffness is None or stiffness == math.inf
        if self.rigid:
            return
        k = C.positive("sensor_stiffness", stiffness)
        c = C.nonnegative("sensor_damping", damping)
        r2 = 0.5 * SENSOR_RADIUS ** 2
        kr = r2 * k if rot_stiffness is None else C.positive("sensor_rot_stiffness", rot_stiffness)
        cr = r2 * c if rot_damping is None else C.nonnegative("sensor_rot_damping", rot_damping)
        self.k = np.array([k, k, k, kr, kr, kr])
        self.c = np.array([c, c, c, cr, cr, cr])

    @staticmethod
    def check(stiffness, rot_stiffness, damping, rot_damping):
        """Validate the four parameters (raises PlantError naming the bad one)."""
        SensorStiffness(stiffness, rot_stiffness, damping, rot_damping)


class SeriesSpring:
    """Sensor (k_s, c_s) in series with a contact or grasp (k_o, c_o), per axis (module
    docstring). Arrays of one shape; k_o = c_o = 0 is the sensor with nothing beyond it."""

    def __init__(self, k_s, c_s, k_o, c_o):
        self.k_s, self.c_s = np.asarray(k_s, dtype=float), np.asarray(c_s, dtype=float)
        self.k_o, self.c_o = np.asarray(k_o, dtype=float), np.asarray(c_o, dtype=float)
        self.k_eq = self.k_s * self.k_o / (self.k_s + self.k_o)  # the undamped series stiffness
        self._h = None

    @property
    def h(self):
        """The sub-step of the last coefficients(), force() or node() (None before any)."""
        return self._h

    def coefficients(self, h):
        """(F0, K_eff, C_eff) of F = F0 x + K_eff e + C_eff e' over a sub-step h (module
        docstring): F = beta x^ - (c_s / h) x with beta = k_s + c_s / h."""
        if h != self._h:
            a = (self.c_s + self.c_o) / h
            D = a + self.k_s + self.k_o
            beta = self.k_s + self.c_s / h
            self._coef = (beta * a / D - self.c_s / h, beta * self.k_o / D, beta * self.c_o / D)
            self._a, self._D, self._h = a, D, h
        return self._coef

    def force(self, x, e, e_dot, h):
        """The sensor spring's force with the node moved from x by a sub-step h to deflection e."""
        F0, K, Cd = self.coefficients(h)
        return F0 * x + K * e + Cd * e_dot

    def node(self, x, e, e_dot, h):
        """The sensor deflection x^ after a sub-step h from x to deflection e (backward Euler)."""
        self.coefficients(h)
        return (self._a * x + self.k_o * e + self.c_o * e_dot) / self._D


def implicit_spring_dv(M, f, G, w, Gv, K, Cd, h):
    """Velocity increment of one linearly implicit Euler sub-step with springs between bodies.

    e the springs' deflections (e' = G v), w = K e + Cd G v (+ any offset) their forces at the
    start, f = tau - F - nle the other generalised forces. Taking the springs at the end of the
    sub-step, w(t + h) ~ w + (h K + Cd) G dv + h K G v, gives

        (M + h G^T Cd G + h^2 G^T K G) dv = h (f - G^T (w + h K G v))

    unconditionally stable for the stiff spring modes (damped numerically instead of resolved;
    the controllers at 200 Hz cannot see them). Everything in f is explicit.
    """
    A = M + G.T @ ((h * Cd + (h * h) * K)[:, None] * G)
    rhs = h * (f - G.T @ (w + h * K * Gv))
    return np.linalg.solve(A, rhs)


def end_force(e, G, v_new, K, Cd, h):
    """The springs' forces K (e + h G v+) + Cd G v+ of implicit_spring_dv's sub-step, v+ its new
    velocity: the force that acted over the sub-step. For a sensor spring alone (rigid contact
    or grasp) this is what the sensor reports: as K grows it tends to the rigid model's
    constraint force, while K e at the start of the sub-step carries K times the O(h^2) error of
    the linearised deflection (e.g. 5 N at 1e10 N/m on the sliding point contact)."""
    Gv = G @ v_new
    return K * (e + h * Gv) + Cd * Gv
