"""Stability theory of the robust internal-force impedance law (paper section III).

Rigid theory
    Theorem 1 (single arm on a rigid surface): the force map of eq. 28,
    f_{k+1} = Phi_cl f_k + Gamma f_dk with Phi_cl = I6 - J^-T D_bar J^-1 M^-1.
    Theorem 2 (two arms, clamped rigid object): the 12-state map A, B of eqs. 34-35, its
    reachable/unreachable decomposition T (eq. 36), A_hat (eq. 37) and B_hat (eq. 38).

Loop gain and delay
    Both theorems have the form f_{k+1} = (I - G) f_k + ...: a pure integrator closed through
    the loop gain G (Theorem 1: G = J^-T D_bar J^-1 M^-1; Theorem 2: G = I6 - A11). With e extra
    samples of loop delay each eigenvalue g of G gives the characteristic polynomial
    z^e (z - 1) + g = 0. Its stability boundary (|z| = 1, z = exp(i w)) is the curve
    g(w) = -exp(i e w) (exp(i w) - 1) = 2 sin(w/2) exp(i ((e + 1/2) w - pi/2)), so along the ray
    arg g = theta the critical magnitude is min 2 sin(w/2) over the crossings of that curve
    (closed form, :func:`critical_gain`). For real g: g* = 2 sin(pi / (2 (2 e + 1))), i.e.
    kappa* = 1/g* = 0.5, 1.0, 1.618 for e = 0, 1, 2.

Compliant contact
    :func:`contact_loop_model` is the exact sampled linearisation of a single arm in contact with
    a spring-damper environment, including the time-delay estimator with its finite differences
    and the zero-order-hold torque; its spectral radius predicts how the rigid bound moves when
    the contact is not rigid.

Conventions (contracts.md): wrench [f; m] the end effector exerts, world axes, tool point;
J rows [v; w]. D_bar may be given as a (6,) diagonal or a (6, 6) matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import ControllerError  # one error module per package (contracts.md)
from controllers.internal_force import object_jacobian_T  # eq. 16

__all__ = [
    "cartesian_inertia",
    "theorem1_matrix",
    "theorem1_input_matrix",
    "theorem1_loop_gain",
    "Theorem2Matrices",
    "theorem2_matrices",
    "theorem2_loop_gain",
    "spectral_radius",
    "delay_loop_radius",
    "critical_gain",
    "gain_bound",
    "kappa_bound",
    "diagonal_impedance",
    "diagonal_bound",
    "tde_error_eigenvalues",
    "alpha_bound",
    "contact_stiffness_matrix",
    "ContactLoopModel",
    "contact_loop_model",
    "contact_loop_matrix",
    "compliant_kappa_bound",
    "compliant_diagonal_bound",
]

_COND_MAX = 1e10  # a Jacobian worse conditioned than this is treated as singular
_SYM_TOL = 1e-9  # relative asymmetry tolerated in matrices that must be symmetric


# --------------------------------------------------------------------------- input checks


def _matrix(name, A, shape):
    A = np.asarray(A, dtype=float)
    if A.shape != shape:
        raise ControllerError(f"{name} must have shape {shape}, got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ControllerError(f"{name} must be finite, got {A!r}")
    return A


def _jacobian(name, J):
    J = _matrix(name, J, (6, 6))
    cond = np.linalg.cond(J)
    if not np.isfinite(cond) or cond > _COND_MAX:
        raise ControllerError(f"{name} is singular (condition number {cond:.3g} > {_COND_MAX:g})")
    return J


def _spd(name, A, n=6):
    """A symmetric positive definite (n, n) matrix; a (n,) vector is read as its diagonal."""
    A = np.asarray(A, dtype=float)
    if A.shape == (n,):
        A = np.diag(A)
    A = _matrix(name, A, (n, n))
    scale = max(np.abs(A).max(), 1e-300)
    if np.abs(A - A.T).max() > _SYM_TOL * scale:
        raise ControllerError(f"{name} must be symmetric, got {A!r}")
    w = np.linalg.eigvalsh(0.5 * (A + A.T))
    if w.min() <= 0.0:
        raise ControllerError(f"{name} must be positive definite, smallest eigenvalue {w.min():.6g}")
    return A


def _psd(name, A, n=6):
    A = _matrix(name, A, (n, n))
    scale = max(np.abs(A).max(), 1e-300)
    if np.abs(A - A.T).max() > _SYM_TOL * scale:
        raise ControllerError(f"{name} must be symmetric, got {A!r}")
    w = np.linalg.eigvalsh(0.5 * (A + A.T))
    if w.min() < -1e-12 * scale:
        raise ControllerError(f"{name} must be positive semi-definite, smallest eigenvalue {w.min():.6g}")
    return A


def _vector3(name, p):
    p = np.asarray(p, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ControllerError(f"{name} must be a finite 3-vector, got {p!r}")
    return p


def _delay(extra_delay):
    if isinstance(extra_delay, bool) or int(extra_delay) != extra_delay or extra_delay < 0:
        raise ControllerError(f"extra_delay must be an integer >= 0, got {extra_delay!r}")
    return int(extra_delay)


def _positive(name, x):
    x = float(x)
    if not (x > 0.0 and math.isfinite(x)):
        raise ControllerError(f"{name} must be finite and > 0, got {x!r}")
    return x


# --------------------------------------------------------------------------- Theorem 1


def cartesian_inertia(J, D):
    """Cartesian end-point inertia J^-T D J^-1 (section III-A, below eq. 28).

    With ``D = D_bar`` this is the estimated approximate Cartesian inertia of Theorem 1; with the
    true D(q) it is the arm's actual Cartesian inertia Lambda = (J D^-1 J^T)^-1.

    Parameters
    ----------
    J : (6, 6) array_like
        Jacobian at the tool point, rows [v; w].
    D : (6,) or (6, 6) array_like
        Joint-space inertia (diagonal given as a vector).

    Returns
    -------
    (6, 6) ndarray
    """
    J = _jacobian("J", J)
    D = _spd("D", D)
    Jinv = np.linalg.inv(J)
    L = Jinv.T @ D @ Jinv
    return 0.5 * (L + L.T)


def theorem1_loop_gain(J, D_bar, M):
    """Loop gain G = J^-T D_bar J^-1 M^-1 of Theorem 1, so that Phi_cl = I6 - G (eq. 28).

    Returns
    -------
    (6, 6) ndarray
    """
    L = cartesian_inertia(J, _spd("D_bar", D_bar))
    M = _spd("M", M)
    return L @ np.linalg.inv(M)


def theorem1_matrix(J, D_bar, M):
    """Closed-loop force matrix of a constrained single arm, Phi_cl (eq. 28).

    f_{k+1} = Phi_cl f_k + Gamma f_dk with Phi_cl = I6 - J^-T D_bar J^-1 M^-1; the loop is
    exponentially stable iff all |eig(Phi_cl)| < 1 (Theorem 1).

    Parameters
    ----------
    J : (6, 6) array_like
        Nonsingular Jacobian (Theorem 1, condition 1).
    D_bar : (6,) or (6, 6) array_like
        Constant inertia estimate of eq. 2.
    M : (6, 6) array_like
        Desired inertia, symmetric positive definite.

    Returns
    -------
    (6, 6) ndarray
        Phi_cl.
    """
    return np.eye(6) - theorem1_loop_gain(J, D_bar, M)  # eq. 28


def theorem1_input_matrix(J, D_bar, M):
    """Input matrix Gamma = J^-T D_bar J^-1 M^-1 of the desired force in eq. 28.

    Returns
    -------
    (6, 6) ndarray
    """
    return theorem1_loop_gain(J, D_bar, M)  # eq. 28


# --------------------------------------------------------------------------- Theorem 2


@dataclass(frozen=True)
class Theorem2Matrices:
    """The dual-arm force map and its reachable/unreachable decomposition (eqs. 34-38).

    Attributes
    ----------
    A : (12, 12) ndarray
        State matrix of eq. 34/35, state [f1; f2].
    B : (12, 6) ndarray
        Input matrix of eq. 34/35, input f_I1d (f_I2d = -J_o2^-T J_o1^T f_I1d, eq. 17).
    T : (12, 12) ndarray
        Decomposing transformation of eq. 36.
    A_hat : (12, 12) ndarray
        T^-1 A T, computed numerically (eq. 37 states its blocks).
    A11 : (6, 6) ndarray
        Reachable block of eq. 37 (closed form); the internal wrench of arm 1 at the object
        frame, f_hat_1 = J_o1^T f_I1 (eq. 39), obeys eq. 40 with it.
    A22 : (6, 6) ndarray
        Unreachable block of eq. 37 (= I6): the weighted net force is constant.
    B_hat : (12, 6) ndarray
        T^-1 B, computed numerically (eq. 38 states it: lower block zero).
    """

    A: np.ndarray
    B: np.ndarray
    T: np.ndarray
    A_hat: np.ndarray
    A11: np.ndarray
    A22: np.ndarray
    B_hat: np.ndarray


def theorem2_matrices(J1, J2, D_bar1, D_bar2, M1, M2, p1, p2):
    """Dual-arm constrained force map of Theorem 2 (eqs. 34-38).

    Derived from eq. 31 and eq. 33 (eq. 32 of the paper misprints the input term as
    J^-T D_bar J^-1 J^-1 f_Iid; from eq. 31 it is J^-T D_bar J^-1 M^-1 f_Iid):
    f_i(k+1) = f_ik - G_i (f_Iik - f_Iidk), G_i = J_i^-T D_bar_i J_i^-1 M_i^-1.

    Parameters
    ----------
    J1, J2 : (6, 6) array_like
        Nonsingular Jacobians of the two arms (world axes, at the grasp points).
    D_bar1, D_bar2 : (6,) or (6, 6) array_like
    M1, M2 : (6, 6) array_like
        Desired inertias, symmetric positive definite.
    p1, p2 : (3,) array_like
        Vectors from end effector i to the object frame (eq. 16), world axes.

    Returns
    -------
    Theorem2Matrices
    """
    G1 = theorem1_loop_gain(_jacobian("J1", J1), _spd("D_bar1", D_bar1), _spd("M1", M1))
    G2 = theorem1_loop_gain(_jacobian("J2", J2), _spd("D_bar2", D_bar2), _spd("M2", M2))
    Jo1T = object_jacobian_T(_vector3("p1", p1))
    Jo2T = object_jacobian_T(_vector3("p2", p2))
    Jo1iT = np.linalg.inv(Jo1T)  # J_o1^-T
    Jo2iT = np.linalg.inv(Jo2T)
    I6 = np.eye(6)
    X12 = Jo1iT @ Jo2T  # J_o1^-T J_o2^T: arm 2's wrench seen as arm 1's (eq. 33)
    X21 = Jo2iT @ Jo1T
    A = np.block([[I6 - 0.5 * G1, 0.5 * G1 @ X12], [0.5 * G2 @ X21, I6 - 0.5 * G2]])  # eq. 34
    B1 = G1  # eq. 34
    B2 = -G2 @ X21  # eq. 34 with f_I2d = -J_o2^-T J_o1^T f_I1d (eq. 17)
    B = np.vstack([B1, B2])  # eq. 35
    B1inv = np.linalg.inv(B1)
    Delta = B1inv @ X12 - np.linalg.inv(B2)  # eq. 36
    Dinv = np.linalg.inv(Delta)
    T = np.block(
        [[2.0 * (I6 - X12 @ Dinv @ B1inv) @ Jo1iT, X12 @ Dinv], [-2.0 * Dinv @ B1inv @ Jo1iT, Dinv]]
    )  # eq. 36
    A_hat = np.linalg.solve(T, A @ T)  # eq. 37
    B_hat = np.linalg.solve(T, B)  # eq. 38
    A11 = I6 - 0.5 * Jo1T @ B1 @ Jo1iT + 0.5 * Jo2T @ B2 @ Jo1iT  # eq. 37
    return Theorem2Matrices(A=A, B=B, T=T, A_hat=A_hat, A11=A11, A22=I6.copy(), B_hat=B_hat)


def theorem2_loop_gain(J1, J2, D_bar1, D_bar2, M1, M2, p1, p2):
    """Loop gain of the reachable part, G = I6 - A11 (eq. 37, Theorem 2 condition 2).

    G = 1/2 J_o1^T G_1 J_o1^-T + 1/2 J_o2^T G_2 J_o2^-T: the mean of the two arms' Theorem 1
    gains, each moved to the object frame by a similarity transform.

    Returns
    -------
    (6, 6) ndarray
    """
    G1 = theorem1_loop_gain(_jacobian("J1", J1), _spd("D_bar1", D_bar1), _spd("M1", M1))
    G2 = theorem1_loop_gain(_jacobian("J2", J2), _spd("D_bar2", D_bar2), _spd("M2", M2))
    Jo1T = object_jacobian_T(_vector3("p1", p1))
    Jo2T = object_jacobian_T(_vector3("p2", p2))
    return 0.5 * Jo1T @ G1 @ np.linalg.inv(Jo1T) + 0.5 * Jo2T @ G2 @ np.linalg.inv(Jo2T)  # Th. 2


# --------------------------------------------------------------------------- delay bounds


def spectral_radius(A):
    """Largest eigenvalue magnitude of a square matrix.

    Returns
    -------
    float
    """
    A = np.asarray(A, dtype=float if not np.iscomplexobj(A) else complex)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ControllerError(f"A must be a square matrix, got shape {A.shape}")
    if A.size == 0:
        return 0.0
    return float(np.abs(np.linalg.eigvals(A)).max())


def delay_loop_radius(g, extra_delay=0):
    """Largest root modulus of z^e (z - 1) + g = 0 (one eigenvalue g of the loop gain).

    Parameters
    ----------
    g : complex
        Loop-gain eigenvalue (e = 0 gives the eigenvalue 1 - g of eq. 28).
    extra_delay : int
        e, samples of delay beyond the one of eq. 27.

    Returns
    -------
    float
    """
    e = _delay(extra_delay)
    coeffs = np.zeros(e + 2, dtype=complex)
    coeffs[0] = 1.0
    coeffs[1] = -1.0
    coeffs[-1] += g  # z^(e+1) - z^e + g
    return float(np.abs(np.roots(coeffs)).max())


def critical_gain(angle=0.0, extra_delay=0):
    """Critical loop-gain magnitude along the ray arg g = angle.

    The roots of z^e (z - 1) + g = 0 cross |z| = 1 where g = -exp(i e w)(exp(i w) - 1)
    = 2 sin(w/2) exp(i((e + 1/2) w - pi/2)), w in (0, pi], or its conjugate. Small gains with
    Re g > 0 are stable; the first crossing met moving out along the ray is the bound.

    Parameters
    ----------
    angle : float
        arg g in radians.
    extra_delay : int
        e >= 0.

    Returns
    -------
    float
        |g*|; 0.0 if no gain along the ray is stable (|angle| >= pi/2).
        For angle = 0: 2 sin(pi / (2 (2e + 1))), i.e. 2, 1, 0.618 for e = 0, 1, 2.
    """
    e = _delay(extra_delay)
    theta = math.atan2(math.sin(angle), math.cos(angle))
    if abs(theta) >= 0.5 * math.pi - 1e-15:
        return 0.0
    best = math.inf
    for th in (theta, -theta):  # the curve for w in (0, pi] and its mirror image
        # (e + 1/2) w - pi/2 = th + 2 pi n with w in (0, pi] needs -1 <= n <= e/2
        for n in range(-1, e // 2 + 2):
            w = (th + 0.5 * math.pi + 2 * math.pi * n) / (e + 0.5)
            if 0.0 < w <= math.pi + 1e-12:
                best = min(best, 2.0 * math.sin(0.5 * min(w, math.pi)))
    return best


def gain_bound(G, extra_delay=0):
    """Least scale s such that the loop gain G / s is stable with e extra delays.

    Scaling M by s scales the loop gain by 1/s; s* = max_j |g_j| / g*(arg g_j) over the
    eigenvalues g_j of G (:func:`critical_gain`).

    Parameters
    ----------
    G : (n, n) array_like
        Loop gain at scale 1 (G = I - Phi, eq. 28 or eq. 37).
    extra_delay : int

    Returns
    -------
    float
        s*; inf if some eigenvalue has Re g <= 0 (no scale stabilises it).
    """
    G = np.asarray(G)
    if G.ndim != 2 or G.shape[0] != G.shape[1]:
        raise ControllerError(f"G must be a square matrix, got shape {G.shape}")
    e = _delay(extra_delay)
    s = 0.0
    for g in np.linalg.eigvals(G):
        if abs(g) == 0.0:
            continue
        gstar = critical_gain(math.atan2(g.imag, g.real), e)
        if gstar == 0.0:
            return math.inf
        s = max(s, abs(g) / gstar)
    return s


def kappa_bound(extra_delay=0):
    """Least kappa for M = kappa J^-T D_bar J^-1 (Theorems 1 and 2, e extra delays).

    With the kappa form the loop gain is I/kappa both in eq. 28 and in A11 of eq. 37, so
    kappa* = 1 / g*(0) = 1 / (2 sin(pi / (2 (2e + 1)))): 0.5, 1.0, 1.618 for e = 0, 1, 2.

    Returns
    -------
    float
    """
    return 1.0 / critical_gain(0.0, extra_delay)


def diagonal_impedance(m_ray):
    """M = diag(m1 I3, m2 I3) from m_ray = (m1, m2) (section V).

    Returns
    -------
    (6, 6) ndarray
    """
    m = np.asarray(m_ray, dtype=float)
    if m.shape != (2,) or not np.all(np.isfinite(m)) or np.any(m <= 0.0):
        raise ControllerError(f"m_ray must be two positive numbers (m1, m2), got {m_ray!r}")
    return np.diag([m[0]] * 3 + [m[1]] * 3)


def diagonal_bound(J, D_bar, m_ray, extra_delay=0, J2=None, D_bar2=None, p1=None, p2=None):
    """Least scale s such that M = s diag(m1 I3, m2 I3) keeps the loop stable.

    Single arm (Theorem 1) when ``J2`` is None; otherwise dual arm (Theorem 2) with the same
    M on both arms (section V: identical impedances), ``D_bar2`` defaulting to ``D_bar``.
    The bound in inertia units is s * (m1, m2).

    The dual-arm loop gain is the mean of the two arms' gains moved to the object frame
    (:func:`theorem2_loop_gain`). Hence with identical arms whose gains coincide at the object
    frame the dual bound EQUALS the single-arm one; exactly one half arises when the peer adds
    no gain (a passive peer, M2 -> inf), because arm 1 then sees only half of its own force
    change in its internal force (eq. 33). Any other ratio comes from the configurations.
    The mean of two object-frame gains need not have eigenvalues with positive real part (each
    is similar to a product of SPD matrices, their sum is not): then no scale is stable and the
    result is inf (e.g. the rod's internal shear mode when the arms' vertical-pitch lever is long:
    plant/layout.py explains the choice of layout that avoids it along the paper's ray).

    Parameters
    ----------
    J : (6, 6) array_like
        Jacobian of the (first) arm.
    D_bar : (6,) or (6, 6) array_like
    m_ray : (2,) array_like
        (m1, m2) direction of the ray, kg and kg m^2.
    extra_delay : int
    J2, D_bar2 : array_like, optional
        Second arm (dual case).
    p1, p2 : (3,) array_like, optional
        End effector to object frame vectors (eq. 16), required with ``J2``.

    Returns
    -------
    float
        s*.
    """
    M0 = diagonal_impedance(m_ray)
    if J2 is None:
        if D_bar2 is not None or p1 is not None or p2 is not None:
            raise ControllerError("D_bar2, p1 and p2 are for the dual-arm case: give J2 as well")
        G = theorem1_loop_gain(J, D_bar, M0)  # eq. 28
    else:
        if p1 is None or p2 is None:
            raise ControllerError("the dual-arm bound needs p1 and p2 (eq. 16), got None")
        D_bar2 = D_bar if D_bar2 is None else D_bar2
        G = theorem2_loop_gain(J, J2, D_bar, D_bar2, M0, M0, p1, p2)  # I - A11, eq. 37
    return gain_bound(G, extra_delay)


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
    D = _spd("D", D)
    D_bar = _spd("D_bar", D_bar)
    return np.linalg.eigvals(np.eye(6) - np.linalg.solve(D, D_bar)).astype(complex)  # eq. 23


def alpha_bound(D):
    """Upper bound 2 rho on alpha for D_bar = alpha I (section II-B): 0 < alpha < 2 rho.

    rho is the minimum eigenvalue of the true inertia D(q).

    Returns
    -------
    float
    """
    D = _spd("D", D)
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
    n = _vector3("normal", normal)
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
    return _psd(name, value)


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
    J = _jacobian("J", J)
    D = _spd("D", D)
    D_bar = _spd("D_bar", D_bar)
    M = _spd("M", M)
    B = _psd("B", B)
    K = _psd("K", K)
    Kc = _environment("k_contact", k_contact, normal)
    Cc = _environment("c_contact", c_contact, normal)
    h = _positive("h", h)
    e = _delay(extra_delay)
    if joint_damping is None:
        Fv = np.zeros((6, 6))
    else:
        Fv = np.asarray(joint_damping, dtype=float)
        Fv = _psd("joint_damping", np.diag(Fv) if Fv.shape == (6,) else Fv)
    Ks = np.zeros((6, 6)) if static_stiffness is None else _matrix("static_stiffness", static_stiffness, (6, 6))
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
    L = cartesian_inertia(J, _spd("D_bar", D_bar))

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
