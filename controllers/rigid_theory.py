"""Theorems 1 and 2 of the robust internal-force impedance law, the rigid theory (paper
section III, eqs. 27-40).

Theorem 1 (single arm on a rigid surface)
    The force map of eq. 28, f_{k+1} = Phi_cl f_k + Gamma f_dk with
    Phi_cl = I6 - J^-T D_bar J^-1 M^-1; the Cartesian inertia J^-T D_bar J^-1 below it.

Theorem 2 (two arms, clamped rigid object)
    The 12-state map A, B of eqs. 34-35, its reachable/unreachable decomposition T (eq. 36),
    A_hat (eq. 37) and B_hat (eq. 38); the internal wrench of eqs. 39-40 obeys the reachable
    block A11.

Loop gain and delay
    Both theorems have the form f_{k+1} = (I - G) f_k + ...: a pure integrator closed through
    the loop gain G (Theorem 1: G = J^-T D_bar J^-1 M^-1; Theorem 2: G = I6 - A11). With e extra
    samples of loop delay each eigenvalue g of G gives the characteristic polynomial
    z^e (z - 1) + g = 0. Its stability boundary (|z| = 1, z = exp(i w)) is the curve
    g(w) = -exp(i e w) (exp(i w) - 1) = 2 sin(w/2) exp(i ((e + 1/2) w - pi/2)), so along the ray
    arg g = theta the critical magnitude is min 2 sin(w/2) over the crossings of that curve
    (closed form, :func:`critical_gain`). For real g: g* = 2 sin(pi / (2 (2 e + 1))), i.e.
    kappa* = 1/g* = 0.5, 1.0, 1.618 for e = 0, 1, 2. The bounds along M = kappa J^-T D_bar J^-1
    (:func:`kappa_bound`) and M = s diag(m1 I3, m2 I3) (:func:`diagonal_bound`, section V).

The input checks (``check_*``) are those of the whole theory: controllers.stability (the
estimator's error map, the compliant contact loop) uses them too, and re-exports every name
of ``__all__`` here.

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
]

_COND_MAX = 1e10  # a Jacobian worse conditioned than this is treated as singular
_SYM_TOL = 1e-9  # relative asymmetry tolerated in matrices that must be symmetric


# --------------------------------------------------------------------------- input checks


def check_matrix(name, A, shape):
    A = np.asarray(A, dtype=float)
    if A.shape != shape:
        raise ControllerError(f"{name} must have shape {shape}, got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ControllerError(f"{name} must be finite, got {A!r}")
    return A


def check_jacobian(name, J):
    J = check_matrix(name, J, (6, 6))
    cond = np.linalg.cond(J)
    if not np.isfinite(cond) or cond > _COND_MAX:
        raise ControllerError(f"{name} is singular (condition number {cond:.3g} > {_COND_MAX:g})")
    return J


def check_spd(name, A, n=6):
    """A symmetric positive definite (n, n) matrix; a (n,) vector is read as its diagonal."""
    A = np.asarray(A, dtype=float)
    if A.shape == (n,):
        A = np.diag(A)
    A = check_matrix(name, A, (n, n))
    scale = max(np.abs(A).max(), 1e-300)
    if np.abs(A - A.T).max() > _SYM_TOL * scale:
        raise ControllerError(f"{name} must be symmetric, got {A!r}")
    w = np.linalg.eigvalsh(0.5 * (A + A.T))
    if w.min() <= 0.0:
        raise ControllerError(f"{name} must be positive definite, smallest eigenvalue {w.min():.6g}")
    return A


def check_psd(name, A, n=6):
    A = check_matrix(name, A, (n, n))
    scale = max(np.abs(A).max(), 1e-300)
    if np.abs(A - A.T).max() > _SYM_TOL * scale:
        raise ControllerError(f"{name} must be symmetric, got {A!r}")
    w = np.linalg.eigvalsh(0.5 * (A + A.T))
    if w.min() < -1e-12 * scale:
        raise ControllerError(f"{name} must be positive semi-definite, smallest eigenvalue {w.min():.6g}")
    return A


def check_vector3(name, p):
    p = np.asarray(p, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ControllerError(f"{name} must be a finite 3-vector, got {p!r}")
    return p


def check_delay(extra_delay):
    if isinstance(extra_delay, bool) or int(extra_delay) != extra_delay or extra_delay < 0:
        raise ControllerError(f"extra_delay must be an integer >= 0, got {extra_delay!r}")
    return int(extra_delay)


def check_positive(name, x):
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
    J = check_jacobian("J", J)
    D = check_spd("D", D)
    Jinv = np.linalg.inv(J)
    L = Jinv.T @ D @ Jinv
    return 0.5 * (L + L.T)


def theorem1_loop_gain(J, D_bar, M):
    """Loop gain G = J^-T D_bar J^-1 M^-1 of Theorem 1, so that Phi_cl = I6 - G (eq. 28).

    Returns
    -------
    (6, 6) ndarray
    """
    L = cartesian_inertia(J, check_spd("D_bar", D_bar))
    M = check_spd("M", M)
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
    G1 = theorem1_loop_gain(check_jacobian("J1", J1), check_spd("D_bar1", D_bar1), check_spd("M1", M1))
    G2 = theorem1_loop_gain(check_jacobian("J2", J2), check_spd("D_bar2", D_bar2), check_spd("M2", M2))
    Jo1T = object_jacobian_T(check_vector3("p1", p1))
    Jo2T = object_jacobian_T(check_vector3("p2", p2))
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
    G1 = theorem1_loop_gain(check_jacobian("J1", J1), check_spd("D_bar1", D_bar1), check_spd("M1", M1))
    G2 = theorem1_loop_gain(check_jacobian("J2", J2), check_spd("D_bar2", D_bar2), check_spd("M2", M2))
    Jo1T = object_jacobian_T(check_vector3("p1", p1))
    Jo2T = object_jacobian_T(check_vector3("p2", p2))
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
    e = check_delay(extra_delay)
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
    e = check_delay(extra_delay)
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
    e = check_delay(extra_delay)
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
