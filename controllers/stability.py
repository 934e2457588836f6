"""Stability theory of the robust internal-force impedance law (paper section III): what
builds on the rigid theorems.

Theorems 1 and 2 (eqs. 27-40: the closed-loop force maps, their loop gains, the bounds with
extra delays) are in controllers.rigid_theory; this module re-exports them, so that every
name of the theory is importable from here. It holds:

TDE error
    The estimation-error map I - D^-1 D_bar of eq. 23 and the bound on alpha of section II-B.

Compliant contact
    :func:`contact_loop_model` is the exact sampled linearisation of a single arm in contact with
    a spring-damper environment (eq. 1 linearised, law eq. 24 with the estimate of eq. 8),
    including the time-delay estimator with its finite differences and the zero-order-hold
    torque, or the plant's own semi-implicit Euler sub-steps; its spectral radius predicts how
    the rigid bound moves when the contact is not rigid (:func:`compliant_kappa_bound`,
    :func:`compliant_diagonal_bound`, by bisection: :func:`least_stable_scale`).

Conventions (contracts.md): wrench [f; m] the end effector exerts, world axes, tool point;
J rows [v; w]. D_bar may be given as a (6,) diagonal or a (6, 6) matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import ControllerError  # one error module per package (contracts.md)
from controllers.rigid_theory import (  # Theorems 1 and 2, re-exported (see __all__)
    Theorem2Matrices, cartesian_inertia, critical_gain, delay_loop_radius, diagonal_bound,
    diagonal_impedance, gain_bound, kappa_bound, spectral_radius, theorem1_input_matrix,
    theorem1_loop_gain, theorem1_matrix, theorem2_loop_gain, theorem2_matrices,
)
from controllers.rigid_theory import __all__ as RIGID_NAMES
from controllers.rigid_theory import (  # the theory's input checks
    check_delay, check_jacobian, check_matrix, check_positive, check_psd, check_spd, check_vector3,
)

__all__ = [
    *RIGID_NAMES,       # Theorems 1 and 2: defined in controllers.rigid_theory, re-exported here
    # defined here
    "tde_error_eigenvalues",
    "alpha_bound",
    "contact_stiffness_matrix",
    "ContactLoopModel",
    "contact_loop_model",
    "contact_loop_matrix",
    "compliant_kappa_bound",
    "compliant_diagonal_bound",
]


# --------------------------------------------------------------------------- TDE error


def tde_error_eigenvalues(D, D_bar):
    """Eigenvalues of I - D^-1 D_bar, the estimation-error map of eq. 23.

    The time-delay estimate converges iff all lie inside the unit circle.

    Parameters
    ----------
    D : (6, 6) array_like
        True joint-space inertia D(q).
    D_bar : (6,) or (6, 6) array_like

    Returns
    -------
    (6,) ndarray (complex)
    """
    D = check_spd("D", D)
    D_bar = check_spd("D_bar", D_bar)
    return np.linalg.eigvals(np.eye(6) - np.linalg.solve(D, D_bar)).astype(complex)  # eq. 23


def alpha_bound(D):
    """Upper bound 2 rho on alpha for D_bar = alpha I (section II-B): 0 < alpha < 2 rho.

    rho is the minimum eigenvalue of the true inertia D(q).

    Returns
    -------
    float
    """
    D = check_spd("D", D)
    return 2.0 * float(np.linalg.eigvalsh(D).min())


# --------------------------------------------------------------------------- compliant contact


def contact_stiffness_matrix(k_contact, normal=(0.0, 0.0, 1.0)):
    """6x6 environment matrix of a normal-only spring (or damper) k n n^T.

    The force the end effector exerts is f = K_c dx along the unit ``normal`` (pointing into the
    surface); tangential and rotational directions are free (frictionless point contact).

    Returns
    -------
    (6, 6) ndarray
    """
    k = float(k_contact)
    if not (k >= 0.0 and math.isfinite(k)):
        raise ControllerError(f"contact stiffness/damping must be finite and >= 0, got {k_contact!r}")
    n = check_vector3("normal", normal)
    nn = np.linalg.norm(n)
    if nn == 0.0:
        raise ControllerError(f"normal must be nonzero, got {normal!r}")
    n = n / nn
    K = np.zeros((6, 6))
    K[:3, :3] = k * np.outer(n, n)
    return K


def _environment(name, value, normal):
    if np.ndim(value) == 0:
        return contact_stiffness_matrix(value, normal)
    return check_psd(name, value)


@dataclass(frozen=True)
class ContactLoopModel:
    """Sampled linear model of the single-arm contact loop (:func:`contact_loop_model`).

    State z_k = [dq_k, dqd_k, q_{k-1}, q_{k-2}, tau_{k-1}, ..., tau_{k-L}] (L = max(1, e)):
    joint position and velocity deviations at t_k, the encoder history of the finite
    differences and the controller's past torque commands. z_{k+1} = Phi z_k + Gamma f_dk,
    f_k = C_force z_k.

    Attributes
    ----------
    Phi : (n, n) ndarray
    Gamma : (n, 6) ndarray
    C_force : (6, n) ndarray
    """

    Phi: np.ndarray
    Gamma: np.ndarray
    C_force: np.ndarray


def contact_loop_model(
    J, D, D_bar, M, B, K, k_contact, c_contact, h, normal=(0.0, 0.0, 1.0), extra_delay=0, joint_damping=None,
    substeps=None, static_stiffness=None,
):
    """Exact sampled linearisation of one arm in compliant contact under law eq. 24.

    Plant (eq. 1 linearised about a static contact equilibrium; gravity and the static force are
    a constant offset, Coriolis and Jdot qd terms are second order, friction is left out)::

        D dqdd = dtau - F_v dqd - J^T f,   f = K_c J dq + C_c J dqd    (spring-damper wrench)

    (F_v: optional linearised joint friction, ``joint_damping``)

    discretised exactly over one sample with the torque held (zero-order hold, expm of the
    augmented system). Controller at t_k (eq. 24, 6 and 8, with the finite differences of
    controllers/tde.py: backward-difference velocity, central acceleration at k-1)::

        qd_k     = (q_k - q_{k-1}) / h
        qdd_k-1  = (q_k - 2 q_{k-1} + q_{k-2}) / h^2
        H_hat_k  = tau_{k-1} - D_bar qdd_{k-1}                         (eq. 8)
        tau_k    = D_bar J^-1 M^-1 (-B J qd_k - K J q_k - (f_k - f_dk)) + H_hat_k   (eq. 24)

    f_k is the sensed wrench (spring plus damper at t_k). The plant holds tau_{k-e} over
    [t_k, t_{k+1}): e = 0 is the one-sample delay of eq. 27, each extra sample a delay on the
    torque path (the estimator still uses the controller's own tau_{k-1}).

    In the rigid limit (K_c -> inf in all six directions) the force obeys eq. 28. With a
    normal-only contact the other five directions move under the free-space law, so the limit
    equals Theorem 1 only for the kappa form (loop gain 1/kappa along the normal); for diagonal M
    it is the normal-direction gain, generally well below the 6-D bound.

    Parameters
    ----------
    J : (6, 6) array_like
        Jacobian at the contact point.
    D : (6, 6) array_like
        TRUE joint inertia D(q) (the plant's), not D_bar.
    D_bar : (6,) or (6, 6) array_like
    M, B, K : (6, 6) array_like
        Impedance of eq. 24 (M symmetric positive definite; B, K positive semi-definite).
    k_contact, c_contact : float or (6, 6) array_like
        Scalars: normal-only spring/damper along ``normal`` (N/m, N s/m); matrices: 6-D wrench
        stiffness/damping K_c, C_c.
    h : float
        Sample period, s.
    normal : (3,) array_like
    extra_delay : int
    joint_damping : (6,) or (6, 6) array_like, optional
        F_v, the slope of the joint friction at rest (N m s/rad); None: frictionless, the
        rigid-body assumption of the theorems.
    substeps : int, optional
        None: the plant is discretised exactly (zero-order hold) and the sensor reads the wrench at
        t_k. n: the plant as plant/surface_contact.py integrates it, n semi-implicit Euler sub-steps
        of h / n, and the sensor reads the wrench of the LAST sub-step (computed from the state at
        its start, a lag of h / n): the wrench is then a state of its own.
    static_stiffness : (6, 6) array_like, optional
        K_s = d/dq (g(q) - J^T f*) at the operating point (N m/rad): the gradient of gravity and of
        the static contact force through the moving Jacobian, which the linearisation about a
        static equilibrium leaves in (D dqdd = ... - K_s dq); None: left out.

    Returns
    -------
    ContactLoopModel
    """
    J, D, D_bar, M, B, K, Kc, Cc, h, e, Fv, Ks = _contact_loop_inputs(
        J, D, D_bar, M, B, K, k_contact, c_contact, h, normal, extra_delay, joint_damping,
        static_stiffness)
    Ac, Bc, Cf = _contact_plant(J, D, Kc, Cc, Fv, Ks)
    sampled = _sampled_plant(Ac, Bc, h, substeps)
    gains = _contact_law_gains(J, D_bar, M, B, K, Kc, Cc, h)
    Phi, Gam, C_force = _contact_loop_matrices(J, Kc, Cc, Cf, sampled, gains, e, substeps)
    return ContactLoopModel(Phi=Phi, Gamma=Gam, C_force=C_force)


def _contact_loop_inputs(J, D, D_bar, M, B, K, k_contact, c_contact, h, normal, extra_delay,
                         joint_damping, static_stiffness):
    """The arguments of :func:`contact_loop_model` checked and as arrays, in the order it
    checks them: (J, D, D_bar, M, B, K, K_c, C_c, h, e, F_v, K_s), with F_v and K_s zero
    matrices when not given."""
    J = check_jacobian("J", J)
    D = check_spd("D", D)
    D_bar = check_spd("D_bar", D_bar)
    M = check_spd("M", M)
    B = check_psd("B", B)
    K = check_psd("K", K)
    Kc = _environment("k_contact", k_contact, normal)
    Cc = _environment("c_contact", c_contact, normal)
    h = check_positive("h", h)
    e = check_delay(extra_delay)
    if joint_damping is None:
        Fv = np.zeros((6, 6))
    else:
        Fv = np.asarray(joint_damping, dtype=float)
        Fv = check_psd("joint_damping", np.diag(Fv) if Fv.shape == (6,) else Fv)
    Ks = np.zeros((6, 6)) if static_stiffness is None else check_matrix("static_stiffness", static_stiffness, (6, 6))
    return J, D, D_bar, M, B, K, Kc, Cc, h, e, Fv, Ks


def _contact_plant(J, D, Kc, Cc, Fv, Ks):
    """The continuous plant of :func:`contact_loop_model`: eq. 1 linearised about the contact
    equilibrium, D dqdd = dtau - F_v dqd - K_s dq - J^T f with f = K_c J dq + C_c J dqd.

    Returns (Ac, Bc, Cf): xdot = Ac x + Bc tau for x = [dq, dqd], and the sensed wrench
    f = Cf x."""
    Dinv = np.linalg.inv(D)
    Ac = np.zeros((12, 12))
    Ac[:6, 6:] = np.eye(6)
    Ac[6:, :6] = -Dinv @ (J.T @ Kc @ J + Ks)  # eq. 1 with f = K_c J dq + C_c J dqd
    Ac[6:, 6:] = -Dinv @ (J.T @ Cc @ J + Fv)
    Bc = np.vstack([np.zeros((6, 6)), Dinv])
    Cf = np.hstack([Kc @ J, Cc @ J])  # sensed wrench of a plant state
    return Ac, Bc, Cf


def _sampled_plant(Ac, Bc, h, substeps):
    """The plant over one sample with the torque held: (Ad, Bd, Af, Bf).

    substeps None: the exact zero-order hold (expm of the augmented system), Af = Bf = None.
    n: n semi-implicit Euler sub-steps (:func:`_euler_substeps`), (Af, Bf) up to the start of
    the last sub-step, where the sensor reads the wrench."""
    if substeps is None:
        aug = np.zeros((18, 18))
        aug[:12, :12] = Ac * h
        aug[:12, 12:] = Bc * h
        import scipy.linalg   # here, not at import: 0.3-0.5 s of `rifi run`'s start-up
        E = scipy.linalg.expm(aug)  # zero-order hold, exact
        return E[:12, :12], E[:12, 12:], None, None
    return _euler_substeps(Ac, Bc, h, substeps)


def _contact_law_gains(J, D_bar, M, B, K, Kc, Cc, h):
    """The law of eq. 24 with the estimate of eq. 8 and controllers/tde.py's finite
    differences, linearised in contact:
    tau_k = Fq q_k + Fv v_k + Fq1 q_{k-1} + Fq2 q_{k-2} + tau_{k-1} + Ffd f_dk.

    Returns (Kf, Fq, Fv, Fq1, Fq2, Ffd), Kf = D_bar J^-1 M^-1 the gain on the sensed wrench
    (Fq and Fv include the wrench K_c J q_k + C_c J v_k)."""
    Kf = D_bar @ np.linalg.solve(J, np.linalg.inv(M))  # D_bar J^-1 M^-1 (eq. 24)
    Fq = -Kf @ (B @ J / h + K @ J + Kc @ J) - D_bar / h**2  # eq. 24 and qdd_{k-1} of eq. 8
    Fq1 = Kf @ B @ J / h + 2.0 * D_bar / h**2
    Fq2 = -D_bar / h**2
    Fv = -Kf @ Cc @ J  # damper part of the sensed wrench
    Ffd = Kf
    return Kf, Fq, Fv, Fq1, Fq2, Ffd


def _contact_loop_matrices(J, Kc, Cc, Cf, sampled, gains, e, substeps):
    """Phi, Gamma and C_force of :class:`ContactLoopModel` from the sampled plant
    (:func:`_sampled_plant`) and the law's gains (:func:`_contact_law_gains`).

    State z_k = [dq_k, dqd_k, q_{k-1}, q_{k-2}, (f_k,) tau_{k-1}, ..., tau_{k-L}], L = max(1, e);
    f_k, the sensor reading, is a state only with sub-steps. The plant holds tau_k (e = 0, the
    one-sample delay of eq. 27) or tau_{k-e}."""
    Ad, Bd, Af, Bf = sampled
    Kf, Fq, Fv, Fq1, Fq2, Ffd = gains
    L = max(1, e)
    w = 0 if substeps is None else 6  # the sensor reading as a state
    n = 24 + w + 6 * L
    iq, iv, iq1, iq2 = slice(0, 6), slice(6, 12), slice(12, 18), slice(18, 24)
    iff = slice(24, 24 + w)
    it = [slice(24 + w + 6 * j, 30 + w + 6 * j) for j in range(L)]  # it[j] holds tau_{k-1-j}
    Ctau = np.zeros((6, n))  # tau_k as a function of z_k
    if substeps is None:
        Ctau[:, iq], Ctau[:, iv] = Fq, Fv
    else:  # the sensed wrench is the state f_k, not K_c J dq_k + C_c J dqd_k
        Ctau[:, iq], Ctau[:, iff] = Fq + Kf @ Kc @ J, -Kf
    Ctau[:, iq1], Ctau[:, iq2] = Fq1, Fq2
    Ctau[:, it[0]] += np.eye(6)  # H_hat_k = tau_{k-1} - ... (eq. 8)
    if e == 0:
        Capp, Dapp = Ctau, Ffd  # applied torque = tau_k
    else:
        Capp = np.zeros((6, n))
        Capp[:, it[e - 1]] = np.eye(6)  # applied torque = tau_{k-e}
        Dapp = np.zeros((6, 6))
    Phi = np.zeros((n, n))
    Gam = np.zeros((n, 6))
    X = np.zeros((12, n))
    X[:6, iq], X[6:, iv] = np.eye(6), np.eye(6)
    Phi[:12] = Ad @ X + Bd @ Capp  # plant over [t_k, t_{k+1})
    Gam[:12] = Bd @ Dapp
    if substeps is not None:  # f_{k+1}: the wrench of the state at the start of the last sub-step
        Phi[iff] = Cf @ (Af @ X + Bf @ Capp)
        Gam[iff] = Cf @ Bf @ Dapp
    Phi[iq1, iq] = np.eye(6)  # q_k -> q_{(k+1)-1}
    Phi[iq2, iq1] = np.eye(6)
    Phi[it[0]] = Ctau  # tau_k -> tau_{(k+1)-1}
    Gam[it[0]] = Ffd
    for j in range(1, L):
        Phi[it[j], it[j - 1]] = np.eye(6)
    C_force = np.zeros((6, n))
    if substeps is None:
        C_force[:, iq], C_force[:, iv] = Kc @ J, Cc @ J
    else:
        C_force[:, iff] = np.eye(6)
    return Phi, Gam, C_force


def _euler_substeps(Ac, Bc, h, n):
    """n semi-implicit Euler sub-steps of hs = h / n of x = [dq, dqd] with the input held, as the
    plant integrates (v <- v + hs a(q, v); q <- q + hs v): (Ad, Bd) over h and (Af, Bf) up to
    the start of the last sub-step."""
    n = int(n)
    if n < 1:
        raise ControllerError(f"substeps must be an integer >= 1, got {n!r}")
    hs = h / n
    A21, A22, Bv = Ac[6:, :6], Ac[6:, 6:], Bc[6:]
    I6 = np.eye(6)
    S = np.block([[I6 + hs * hs * A21, hs * I6 + hs * hs * A22], [hs * A21, I6 + hs * A22]])
    Bs = np.vstack([hs * hs * Bv, hs * Bv])
    Ak, Bk = np.eye(12), np.zeros((12, Bc.shape[1]))
    for _ in range(n - 1):
        Ak, Bk = S @ Ak, S @ Bk + Bs
    return S @ Ak, S @ Bk + Bs, Ak, Bk


def contact_loop_matrix(
    J, D, D_bar, M, B, K, k_contact, c_contact, h, normal=(0.0, 0.0, 1.0), extra_delay=0, joint_damping=None,
    substeps=None, static_stiffness=None,
):
    """State matrix Phi of :func:`contact_loop_model` (stable iff spectral radius < 1).

    Returns
    -------
    ndarray
    """
    return contact_loop_model(J, D, D_bar, M, B, K, k_contact, c_contact, h, normal, extra_delay, joint_damping,
                              substeps, static_stiffness).Phi


def least_stable_scale(radius, s0, rtol=1e-6):
    """Least s with radius(s) < 1, assuming stability for every larger s (bisection in log s).

    inf when no s up to s0 * 2^30 is stable (e.g. an unstable free-space or estimator mode).
    """
    hi = s0
    for _ in range(30):
        if radius(hi) < 1.0:
            break
        hi *= 2.0
    else:
        return math.inf
    lo = hi
    for _ in range(80):
        lo *= 0.5
        if radius(lo) >= 1.0:
            break
    else:
        return 0.0
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        if radius(mid) < 1.0:
            hi = mid
        else:
            lo = mid
    return hi


def compliant_kappa_bound(
    J, D, D_bar, k_contact, c_contact, h, b_ratio=62.9, k_ratio=631.0, normal=(0.0, 0.0, 1.0), extra_delay=0,
    joint_damping=None, substeps=None, static_stiffness=None,
):
    """Least kappa for M = kappa J^-T D_bar J^-1 with the compliant contact loop stable.

    B = b_ratio M and K = k_ratio M (section V). Bisection on the spectral radius of
    :func:`contact_loop_matrix`; it tends to :func:`kappa_bound` as the 6-D contact becomes rigid.
    Arguments as :func:`contact_loop_model`.

    Returns
    -------
    float
        kappa*; inf if no kappa stabilises the loop (the estimator or free directions are
        unstable by themselves, e.g. eig(D^-1 D_bar) too large for b_ratio h).
    """
    L = cartesian_inertia(J, check_spd("D_bar", D_bar))

    def radius(kappa):
        M = kappa * L
        return spectral_radius(
            contact_loop_matrix(J, D, D_bar, M, b_ratio * M, k_ratio * M, k_contact, c_contact, h, normal, extra_delay,
                                joint_damping, substeps, static_stiffness)
        )

    return least_stable_scale(radius, 2.0 * kappa_bound(extra_delay))


def compliant_diagonal_bound(
    J, D, D_bar, m_ray, k_contact, c_contact, h, b_ratio=62.9, k_ratio=631.0, normal=(0.0, 0.0, 1.0), extra_delay=0,
    joint_damping=None, substeps=None, static_stiffness=None,
):
    """Least s for M = s diag(m1 I3, m2 I3) with the compliant contact loop stable.

    B = b_ratio M and K = k_ratio M. The bound in inertia units is s * (m1, m2).
    Arguments as :func:`contact_loop_model`.

    Returns
    -------
    float
        s*; inf if no scale stabilises the loop.
    """
    M0 = diagonal_impedance(m_ray)

    def radius(s):
        M = s * M0
        return spectral_radius(
            contact_loop_matrix(J, D, D_bar, M, b_ratio * M, k_ratio * M, k_contact, c_contact, h, normal, extra_delay,
                                joint_damping, substeps, static_stiffness)
        )

    return least_stable_scale(radius, 2.0 * max(diagonal_bound(J, D_bar, m_ray, extra_delay), 1e-6))
