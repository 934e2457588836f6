"""Theorem 2 when the peer's wrench arrives later than the arm's own (Jacobi masters, a link).

Theorem 2 (eqs. 34-37) has each controller combine its own wrench and its peer's, both of the
same sample, into the internal force (eqs. 14-16).  A Jacobi master (OSP libcosim, rifi's
``algorithm = "jacobi"``) or a CommsDelay on the link between the controllers makes the
peer's wrench p samples older than the own one.  Eq. 31 per arm, with the loop's e extra
samples on the own path and e + p on the peer's (X_ij = J_oi^-T J_oj^T, eq. 33):

    f_i(k+1) = f_i(k) - G_i (1/2 f_i(k-e) - 1/2 X_ij f_j(k-e-p) - f_Iid)          (eq. 31)

with G_i = J_i^-T D_bar_i J_i^-1 M_i^-1 (eq. 28).  Its constant solutions with zero internal
force (the object's total wrench, which the clamp holds: the unreachable part of eq. 37,
A22 = I) keep 6 eigenvalues at 1 for every delay; stability is that of the other
eigenvalues.  p = 0 is Theorem 2 with the loop delay of :func:`stability.delay_loop_radius`.

With the kappa form (G_i = I / kappa, g = 1/kappa) the map splits into the internal force
f_I1 = (f_1 - X_12 f_2) / 2 and the sum s = (f_1 + X_12 f_2) / 2, each a scalar recursion:

    internal:  z^(e+p+1) - z^(e+p) + g/2 (z^p + 1) = 0
    sum:       z^(e+p+1) - z^(e+p) + g/2 (z^p - 1) = 0      (a root at z = 1: the clamp's)

so kappa* depends on e and p only (e = p = 1, a Jacobi master: kappa* = 1.207).
"""

from __future__ import annotations

import numpy as np

from controllers.errors import ControllerError
from controllers.internal_force import object_jacobian_T
from controllers.rigid_theory import diagonal_impedance, theorem1_loop_gain
from controllers.stability import least_stable_scale

__all__ = ["theorem2_delayed_matrix", "theorem2_delayed_radius", "peer_delay_kappa_bound",
           "peer_delay_diagonal_bound"]


def _delays(extra_delay, peer_delay):
    for name, v in (("extra_delay", extra_delay), ("peer_delay", peer_delay)):
        if int(v) != v or v < 0:
            raise ControllerError(f"{name} must be an integer >= 0, got {v!r}")
    return int(extra_delay), int(peer_delay)


def theorem2_delayed_matrix(J1, J2, D_bar1, D_bar2, M1, M2, p1, p2, extra_delay=0, peer_delay=0):
    """The map of eq. 31 with the delays (module docstring) on the state
    [f(k), f(k-1), ..., f(k-e-p)], f = [f_1; f_2]: a square matrix of size 12 (e + p + 1)."""
    e, p = _delays(extra_delay, peer_delay)
    G1 = theorem1_loop_gain(J1, D_bar1, M1)
    G2 = theorem1_loop_gain(J2, D_bar2, M2)
    Jo1T = object_jacobian_T(p1)       # eq. 16; it checks p
    Jo2T = object_jacobian_T(p2)
    X12 = np.linalg.solve(Jo1T, Jo2T)                  # J_o1^-T J_o2^T (eq. 33)
    X21 = np.linalg.solve(Jo2T, Jo1T)
    Z = np.zeros((6, 6))
    own = 0.5 * np.block([[G1, Z], [Z, G2]])           # on f(k-e)
    peer = -0.5 * np.block([[Z, G1 @ X12], [G2 @ X21, Z]])   # on f(k-e-p)
    n = e + p + 1
    A = np.zeros((12 * n, 12 * n))
    A[:12, :12] = np.eye(12)
    A[:12, 12 * e:12 * (e + 1)] -= own
    A[:12, 12 * (e + p):12 * (e + p + 1)] -= peer
    A[12:, :-12] = np.eye(12 * (n - 1))                # the history shifts by one sample
    return A


def theorem2_delayed_radius(J1, J2, D_bar1, D_bar2, M1, M2, p1, p2, extra_delay=0, peer_delay=0):
    """Spectral radius of the reachable part: the eigenvalues of
    :func:`theorem2_delayed_matrix` less the six of the clamp's constant modes (at 1)."""
    ev = np.linalg.eigvals(theorem2_delayed_matrix(J1, J2, D_bar1, D_bar2, M1, M2, p1, p2,
                                                   extra_delay, peer_delay))
    rest = ev[np.argsort(np.abs(ev - 1.0))[6:]]
    return float(np.abs(rest).max()) if rest.size else 0.0


def _scalar_radius(g, e, p):
    """Largest root modulus of the internal and sum recursions (module docstring), without
    the sum's root at z = 1."""
    D = e + p
    internal = np.zeros(D + 2)
    internal[0], internal[1] = 1.0, -1.0
    internal[D + 1 - p] += g / 2
    internal[D + 1] += g / 2
    total = np.zeros(D + 2)
    total[0], total[1] = 1.0, -1.0
    total[D + 1 - p] += g / 2
    total[D + 1] -= g / 2
    rest = np.polydiv(total, [1.0, -1.0])[0]           # the clamp's root at 1 divided out
    r = [np.abs(np.roots(internal)).max()]
    if rest.size > 1:
        r.append(np.abs(np.roots(rest)).max())
    return float(max(r))


def peer_delay_kappa_bound(extra_delay=0, peer_delay=0):
    """Least kappa of M_i = kappa J_i^-T D_bar_i J_i^-1 (both arms) with the reachable part
    stable: 0.5 for e = p = 0 (Theorem 2), 1.207 for e = p = 1 (a Jacobi master)."""
    e, p = _delays(extra_delay, peer_delay)
    return least_stable_scale(lambda kappa: _scalar_radius(1.0 / kappa, e, p), 1.0, rtol=1e-9)


def peer_delay_diagonal_bound(J1, J2, D_bar1, D_bar2, m_ray, p1, p2, extra_delay=0, peer_delay=0):
    """Least scale s of M = s diag(m1 I3, m2 I3) on both arms with the reachable part stable
    (the counterpart of stability.diagonal_bound with the peer's delay)."""
    M0 = diagonal_impedance(m_ray)

    def radius(s):
        return theorem2_delayed_radius(J1, J2, D_bar1, D_bar2, s * M0, s * M0, p1, p2,
                                       extra_delay, peer_delay)
    return least_stable_scale(radius, 1.0)
