"""Theory of section III: Theorems 1 and 2, delay bounds, and the compliant contact loop.

Configurations are the paper's scenes (plant.layout) on the PUMA 560 model (plant.puma560).
"""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from controllers.errors import ControllerError
from controllers.internal_force import object_jacobian_T, projector
from controllers.stability import (
    alpha_bound,
    cartesian_inertia,
    compliant_kappa_bound,
    contact_loop_model,
    critical_gain,
    delay_loop_radius,
    diagonal_bound,
    diagonal_impedance,
    gain_bound,
    kappa_bound,
    spectral_radius,
    tde_error_eigenvalues,
    theorem1_input_matrix,
    theorem1_loop_gain,
    theorem1_matrix,
    theorem2_loop_gain,
    theorem2_matrices,
)
from plant import layout
from plant.puma560 import PAPER_D_BAR, Puma560, pose_to_se3

H = 0.005  # s, section V
D_BAR = PAPER_D_BAR * np.array([0.5, 1, 1, 1, 1, 1])  # section V: first element reduced by 50 %


@pytest.fixture(scope="module")
def surface():
    """Single arm at the surface configuration: J, true D (Fig. 5)."""
    arm = Puma560(tool=layout.BALL_TIP_TOOL)
    q = layout.SURFACE_Q0
    return arm.jacobian(q), arm.inertia(q)


@pytest.fixture(scope="module")
def dual():
    """Both arms holding the rod at pose (41): J1, J2, p1, p2 (Fig. 6)."""
    oMo = pose_to_se3(layout.OBJECT_POSE_41)
    out = []
    for base, grasp, seed in ((layout.BASE1, layout.GRASP1, layout.Q1_SEED), (layout.BASE2, layout.GRASP2, layout.Q2_SEED)):
        arm = Puma560(tool=layout.GRASP_TOOL, base=base)
        q = arm.ikine((oMo * grasp.inverse()).homogeneous, seed)
        out.append((arm.jacobian(q), layout.OBJECT_POSE_41[:3] - arm.fkine(q)[:3, 3]))
    (J1, p1), (J2, p2) = out
    return J1, J2, p1, p2


# ----------------------------------------------------------------------------- delay bounds


def test_kappa_star_values():
    assert kappa_bound(0) == pytest.approx(0.5, rel=1e-12)
    assert kappa_bound(1) == pytest.approx(1.0, rel=1e-12)
    assert kappa_bound(2) == pytest.approx((1 + math.sqrt(5)) / 2, rel=1e-12)  # 1.618


@pytest.mark.parametrize("e", [0, 1, 2, 3])
@pytest.mark.parametrize("angle", [0.0, 0.4, -0.9, 1.3])
def test_critical_gain_is_where_a_root_crosses_the_unit_circle(e, angle):
    g = critical_gain(angle, e) * np.exp(1j * angle)
    assert delay_loop_radius(g * (1 - 1e-7), e) < 1.0
    assert delay_loop_radius(g * (1 + 1e-7), e) > 1.0
    # and nothing smaller along the ray is unstable
    for r in np.linspace(0.01, 0.999, 50):
        assert delay_loop_radius(r * g, e) < 1.0


def test_critical_gain_closed_form_for_real_gain():
    for e in range(5):
        assert critical_gain(0.0, e) == pytest.approx(2 * math.sin(math.pi / (2 * (2 * e + 1))), rel=1e-12)
    assert critical_gain(math.pi / 2, 0) == 0.0  # Re g = 0: never stable


def test_theorem1_kappa_form_spectrum(surface):
    J, _ = surface
    L = cartesian_inertia(J, D_BAR)
    for kappa in (0.45, 0.9, 1.0, 2.0):
        Phi = theorem1_matrix(J, D_BAR, kappa * L)  # eq. 28
        np.testing.assert_allclose(Phi, (1 - 1 / kappa) * np.eye(6), atol=1e-12)
        np.testing.assert_allclose(theorem1_input_matrix(J, D_BAR, kappa * L), np.eye(6) / kappa, atol=1e-12)
        assert (spectral_radius(Phi) < 1) == (kappa > 0.5)


def test_theorem1_force_sequence_eq28(surface):
    """eq. 27 iterated with J^T f = tau - h reproduces eq. 28."""
    J, _ = surface
    M = diagonal_impedance((30.0, 1.1))
    Kf = np.diag(D_BAR) @ np.linalg.solve(J, np.linalg.inv(M))  # D_bar J^-1 M^-1
    f_d = np.array([0, 0, -20.0, 0, 0, 0])
    Phi, Gam = theorem1_matrix(J, D_BAR, M), theorem1_input_matrix(J, D_BAR, M)
    f_a = f_b = np.zeros(6)
    for _ in range(30):
        f_a = np.linalg.solve(J.T, -Kf @ (f_a - f_d) + J.T @ f_a)  # eq. 27
        f_b = Phi @ f_b + Gam @ f_d  # eq. 28
        np.testing.assert_allclose(f_a, f_b, atol=1e-9)


def test_diagonal_bound_single_arm_matches_spectrum(surface):
    J, _ = surface
    s = diagonal_bound(J, D_BAR, (36.0, 1.3))
    g = np.linalg.eigvals(theorem1_loop_gain(J, D_BAR, diagonal_impedance((36.0, 1.3))))
    assert s == pytest.approx(np.abs(g).max() / 2, rel=1e-12)  # real positive g: |1 - g/s| < 1
    M0 = diagonal_impedance((36.0, 1.3))
    assert spectral_radius(theorem1_matrix(J, D_BAR, s * 1.001 * M0)) < 1
    assert spectral_radius(theorem1_matrix(J, D_BAR, s * 0.999 * M0)) > 1
    for e in (1, 2):  # e extra samples: bound scales with 1/g*(0)
        assert diagonal_bound(J, D_BAR, (36.0, 1.3), extra_delay=e) == pytest.approx(
            s * 2 / critical_gain(0.0, e), rel=1e-12)


# ----------------------------------------------------------------------------- Theorem 2


@pytest.fixture(scope="module")
def t2(dual):
    J1, J2, p1, p2 = dual
    M1 = diagonal_impedance((40.0, 1.5))
    M2 = np.diag([25.0, 30.0, 35.0, 1.0, 1.2, 1.4])
    return theorem2_matrices(J1, J2, D_BAR, D_BAR, M1, M2, p1, p2), (J1, J2, M1, M2, p1, p2)


def test_theorem2_decomposition_block_structure(t2):
    m, (J1, J2, M1, M2, p1, p2) = t2
    Ah = m.A_hat
    scale = np.abs(m.A).max()
    assert np.abs(Ah[:6, 6:]).max() < 1e-10 * scale  # eq. 37: A12 = 0
    assert np.abs(Ah[6:, :6]).max() < 1e-10 * scale  # eq. 37: A21 = 0
    np.testing.assert_allclose(Ah[6:, 6:], np.eye(6), atol=1e-10)  # unreachable block = I6
    np.testing.assert_allclose(Ah[:6, :6], m.A11, atol=1e-10)  # eq. 37 closed form
    np.testing.assert_array_equal(m.A22, np.eye(6))
    assert np.abs(m.B_hat[6:]).max() < 1e-10 * np.abs(m.B).max()  # eq. 38
    Jo1T, Jo2T = object_jacobian_T(p1), object_jacobian_T(p2)
    B1, B2 = m.B[:6], m.B[6:]
    np.testing.assert_allclose(m.B_hat[:6], 0.5 * Jo1T @ B1 - 0.5 * Jo2T @ B2, atol=1e-10)  # eq. 38


def test_theorem2_A_is_eq31_closed_through_the_projector(t2):
    """eq. 34 = eq. 31 for both arms with the internal wrenches of eqs. 14-15:
    f_{k+1} = f_k - diag(G1, G2) P_I f_k."""
    m, (J1, J2, M1, M2, p1, p2) = t2
    G1, G2 = theorem1_loop_gain(J1, D_BAR, M1), theorem1_loop_gain(J2, D_BAR, M2)
    Gd = np.block([[G1, np.zeros((6, 6))], [np.zeros((6, 6)), G2]])
    np.testing.assert_allclose(m.A, np.eye(12) - Gd @ projector([p1, p2]), atol=1e-12)


def test_theorem2_state_transform_eq39(t2):
    m, (J1, J2, M1, M2, p1, p2) = t2
    rng = np.random.default_rng(3)
    f = rng.standard_normal(12)
    Jo1T, Jo2T = object_jacobian_T(p1), object_jacobian_T(p2)
    f_I1 = 0.5 * (f[:6] - np.linalg.solve(Jo1T, Jo2T @ f[6:]))  # eq. 33: J_o1^-T J_o2^T f2
    fh = np.linalg.solve(m.T, f)
    np.testing.assert_allclose(fh[:6], Jo1T @ f_I1, atol=1e-10)  # eq. 39
    B1, B2 = m.B[:6], m.B[6:]
    np.testing.assert_allclose(fh[6:], np.linalg.solve(B1, f[:6]) - np.linalg.solve(B2, f[6:]), atol=1e-9)


def test_theorem2_A11_eigenvalues_and_simulation(t2):
    """Eigenvalues of A are those of A11 plus six at 1; simulating eq. 34 keeps the unreachable
    part constant and the reachable part follows eq. 40."""
    m, (J1, J2, M1, M2, p1, p2) = t2
    ev_A = np.sort_complex(np.linalg.eigvals(m.A))
    ev = np.sort_complex(np.concatenate([np.linalg.eigvals(m.A11), np.ones(6)]))
    np.testing.assert_allclose(ev_A, ev, atol=1e-8)
    G = theorem2_loop_gain(J1, J2, D_BAR, D_BAR, M1, M2, p1, p2)
    np.testing.assert_allclose(np.eye(6) - G, m.A11, atol=1e-12)  # Theorem 2, condition 2
    rng = np.random.default_rng(4)
    f = rng.standard_normal(12)
    f_I1d = rng.standard_normal(6)
    fh1 = np.linalg.solve(m.T, f)[:6]
    fh2_0 = np.linalg.solve(m.T, f)[6:]
    for _ in range(20):
        f = m.A @ f + m.B @ f_I1d  # eq. 35
        fh1 = m.A11 @ fh1 + m.B_hat[:6] @ f_I1d  # eq. 40
        fh = np.linalg.solve(m.T, f)
        np.testing.assert_allclose(fh[:6], fh1, atol=1e-8)
        np.testing.assert_allclose(fh[6:], fh2_0, atol=1e-8)


def test_theorem2_kappa_bound_equals_theorem1(dual):
    J1, J2, p1, p2 = dual
    L1, L2 = cartesian_inertia(J1, D_BAR), cartesian_inertia(J2, D_BAR)
    for kappa in (0.7, 2.0):
        m = theorem2_matrices(J1, J2, D_BAR, D_BAR, kappa * L1, kappa * L2, p1, p2)
        np.testing.assert_allclose(m.A11, (1 - 1 / kappa) * np.eye(6), atol=1e-12)  # g = 1/kappa
    G = theorem2_loop_gain(J1, J2, D_BAR, D_BAR, L1, L2, p1, p2)  # kappa = 1
    for e in (0, 1, 2):
        assert gain_bound(G, e) == pytest.approx(kappa_bound(e), rel=1e-10)


def test_dual_diagonal_bound_relations(surface, dual):
    """Dual loop gain = mean of the arms' object-frame gains (eq. 37). Exactly half the single
    arm bound when the peer adds no gain (passive peer, M2 -> inf: arm 1 sees half its own
    force change, eq. 33); equal to it when both arms contribute the same gain."""
    J1, J2, p1, p2 = dual
    ray = (36.0, 1.3)
    M0 = diagonal_impedance(ray)
    # identity: the dual bound is the bound of the averaged gain
    G = theorem2_loop_gain(J1, J2, D_BAR, D_BAR, M0, M0, p1, p2)
    assert diagonal_bound(J1, D_BAR, ray, J2=J2, p1=p1, p2=p2) == gain_bound(G)
    # passive peer: exactly half
    single = diagonal_bound(J1, D_BAR, ray)
    G_passive = theorem2_loop_gain(J1, J2, D_BAR, D_BAR, M0, 1e14 * M0, p1, p2)
    assert gain_bound(G_passive) == pytest.approx(0.5 * single, rel=1e-9)
    # identical contributions (both arms' gains coincide at the object frame): equal
    J, _ = surface
    p = np.array([0.19, 0.0, 0.0])
    assert diagonal_bound(J, D_BAR, ray, J2=J, p1=p, p2=p) == pytest.approx(diagonal_bound(J, D_BAR, ray), rel=1e-9)


# ----------------------------------------------------------------------------- TDE error (eq. 23)


def test_tde_error_eigenvalues_and_alpha_bound(surface):
    _, D = surface
    np.testing.assert_allclose(tde_error_eigenvalues(D, D), 0.0, atol=1e-12)
    a = alpha_bound(D)
    assert a == pytest.approx(2 * np.linalg.eigvalsh(D).min())
    assert np.abs(tde_error_eigenvalues(D, 0.99 * a * np.eye(6))).max() < 1
    assert np.abs(tde_error_eigenvalues(D, 1.01 * a * np.eye(6))).max() > 1


# ----------------------------------------------------------------------------- compliant contact


def _simulate(J, D, D_bar, M, B, K, Kc, Cc, Fv, h, e, z0, n):
    """The same linear plant integrated by solve_ivp, with the sampled law of eq. 24 and eq. 8
    written out step by step (independent of the matrix assembly)."""
    Dinv = np.linalg.inv(D)
    q, v = z0[:6].copy(), z0[6:12].copy()
    q1, q2 = z0[12:18].copy(), z0[18:24].copy()
    taus = [z0[24 + 6 * j:30 + 6 * j].copy() for j in range(max(1, e))]  # tau_{k-1}, tau_{k-2}, ...
    out = []
    for _ in range(n):
        f = Kc @ J @ q + Cc @ J @ v  # sensed wrench
        qd = (q - q1) / h
        qdd_prev = (q - 2 * q1 + q2) / h**2
        H_hat = taus[0] - D_bar @ qdd_prev  # eq. 8
        tau = D_bar @ np.linalg.solve(J, np.linalg.solve(M, -B @ J @ qd - K @ J @ q - f)) + H_hat  # eq. 24
        tau_applied = tau if e == 0 else taus[e - 1]

        def rhs(t, y):
            return np.concatenate([y[6:], Dinv @ (tau_applied - Fv @ y[6:] - J.T @ (Kc @ J @ y[:6] + Cc @ J @ y[6:]))])

        sol = solve_ivp(rhs, (0.0, h), np.concatenate([q, v]), method="DOP853", rtol=1e-12, atol=1e-15)
        q2, q1 = q1, q
        q, v = sol.y[:6, -1], sol.y[6:, -1]
        taus = [tau] + taus[:-1]
        out.append(np.concatenate([q, v, q1, q2] + taus))
    return np.array(out)


@pytest.mark.parametrize("e", [0, 1])
def test_contact_loop_matches_direct_simulation(surface, e):
    J, D = surface
    Db = np.diag(D_BAR)
    M = 1.5 * cartesian_inertia(J, Db)
    k, c = 1e5, 300.0
    Kc = np.zeros((6, 6))
    Kc[2, 2] = k
    Cc = np.zeros((6, 6))
    Cc[2, 2] = c
    Fv = np.diag([5.8, 9.5, 4.0, 0.4, 0.4, 0.2])
    model = contact_loop_model(J, D, Db, M, 62.9 * M, 631 * M, k, c, H, extra_delay=e, joint_damping=Fv)
    rng = np.random.default_rng(7)
    z = 1e-3 * rng.standard_normal(model.Phi.shape[0])
    ref = _simulate(J, D, Db, M, 62.9 * M, 631 * M, Kc, Cc, Fv, H, e, z, 15)
    zs = []
    for _ in range(15):
        z = model.Phi @ z
        zs.append(z)
    zs = np.array(zs)
    err = np.abs(zs - ref).max(axis=0) / np.abs(ref).max(axis=0)
    assert err.max() < 1e-8
    np.testing.assert_allclose(model.C_force[:, :12] @ zs[-1][:12], Kc @ J @ zs[-1][:6] + Cc @ J @ zs[-1][6:12])


def test_contact_loop_force_input_is_eq24():
    """f_d enters tau through D_bar J^-1 M^-1 (eq. 24); in the rigid limit eq. 28's Gamma."""
    J, D = np.eye(6), np.eye(6)
    M = 2 * np.eye(6)
    m = contact_loop_model(J, D, D, M, 0 * M, 0 * M, 1e3, 10.0, H)
    np.testing.assert_allclose(m.Gamma[24:30], np.eye(6) / 2)


@pytest.mark.parametrize("e,kappa_star", [(0, 0.5), (1, 1.0)])
def test_compliant_bound_tends_to_rigid(surface, e, kappa_star):
    J, D = surface
    S = np.diag([1, 1, 1, 0.01, 0.01, 0.01])  # 6-D contact: N/m and (N m/rad) = k (0.1 m)^2
    for k in (1e9, 1e10):
        # damping C_c = 1 ms * K_c: the contact settles within a sample, the quasi-static limit
        kb = compliant_kappa_bound(J, D, D_BAR, k * S, 1e-3 * k * S, H, extra_delay=e)
        assert kb == pytest.approx(kappa_star, rel=0.03 if k == 1e9 else 0.005)


# ----------------------------------------------------------------------------- bad input


def test_bad_input_names_the_quantity(surface):
    J, D = surface
    M = diagonal_impedance((36.0, 1.3))
    Js = J.copy()
    Js[:, 5] = Js[:, 4]
    with pytest.raises(ControllerError, match="J is singular"):
        theorem1_matrix(Js, D_BAR, M)
    with pytest.raises(ControllerError, match="J2 is singular"):
        theorem2_matrices(J, Js, D_BAR, D_BAR, M, M, np.zeros(3), np.zeros(3))
    with pytest.raises(ControllerError, match="M must be positive definite"):
        theorem1_matrix(J, D_BAR, -M)
    with pytest.raises(ControllerError, match="M must be symmetric"):
        theorem1_matrix(J, D_BAR, M + np.triu(np.ones((6, 6)), 1))
    with pytest.raises(ControllerError, match=r"D_bar must have shape \(6, 6\)"):
        theorem1_matrix(J, D_BAR[:5], M)
    with pytest.raises(ControllerError, match=r"M must have shape \(6, 6\)"):
        theorem1_matrix(J, D_BAR, np.eye(5))
    with pytest.raises(ControllerError, match="p2 must be a finite 3-vector"):
        theorem2_matrices(J, J, D_BAR, D_BAR, M, M, np.zeros(3), np.zeros(2))
    with pytest.raises(ControllerError, match="extra_delay"):
        kappa_bound(-1)
    with pytest.raises(ControllerError, match="m_ray"):
        diagonal_bound(J, D_BAR, (36.0, -1.0))
    with pytest.raises(ControllerError, match="p1 and p2"):
        diagonal_bound(J, D_BAR, (36.0, 1.3), J2=J)
    with pytest.raises(ControllerError, match="h must be"):
        contact_loop_model(J, D, D_BAR, M, M, M, 1e6, 10.0, 0.0)
    with pytest.raises(ControllerError, match="k_contact"):
        contact_loop_model(J, D, D_BAR, M, M, M, -np.eye(6), 10.0, H)
    assert issubclass(ControllerError, ValueError)


# ----------------------------------------------------------------------------- free space


def test_free_space_estimator_damping_limit():
    """Away from contact the sampled law is stable only for eig(D^-1 D_bar) below about 1.44
    with B = 62.9 M at h = 5 ms (unit arm); eq. 23's limit 2 is the B h -> 0 limit."""
    I = np.eye(6)

    def rho(a, b, k):
        return spectral_radius(contact_loop_model(I, I, a * I, I, b * I, k * I, 0.0, 0.0, H).Phi)

    assert rho(1.40, 62.9, 631.0) < 1 < rho(1.48, 62.9, 631.0)
    assert rho(1.90, 1.0, 10.0) < 1 < rho(2.10, 1.0, 10.0)


def test_linear_model_predicts_nonlinear_free_space_divergence():
    """The frictionless PUMA at the surface pose, paper D_bar, kappa = 2, no contact: the linear
    model's unstable mode (spectral radius > 1) is what the nonlinear arm does."""
    Db = np.diag(D_BAR)
    arm = Puma560(tool=layout.BALL_TIP_TOOL, friction=False)
    q0 = layout.SURFACE_Q0.copy()
    J = arm.jacobian(q0)
    M = 2.0 * cartesian_inertia(J, Db)
    B, K = 62.9 * M, 631.0 * M
    Phi = contact_loop_model(J, arm.inertia(q0), Db, M, B, K, 0.0, 0.0, H).Phi
    assert spectral_radius(Phi) > 1.05
    oMd = arm.fkine_se3(q0)
    dq = np.zeros(6)
    dq[1] = 1e-6
    q, v, q1, q2, tau1 = q0 + dq, np.zeros(6), q0 + dq, q0 + dq, arm.gravity(q0)
    z = np.concatenate([dq, np.zeros(6), dq, dq, np.zeros(6)])
    for _ in range(100):
        Jk, oMx = arm.jacobian(q), arm.fkine_se3(q)
        dx = np.concatenate([oMd.translation - oMx.translation, pin.log3(oMd.rotation @ oMx.rotation.T)])
        tau = Db @ np.linalg.solve(Jk, np.linalg.solve(M, -B @ Jk @ (q - q1) / H + K @ dx)) + tau1 - Db @ (
            q - 2 * q1 + q2) / H**2  # eq. 24 with eq. 8
        sol = solve_ivp(lambda t, y: np.concatenate([y[6:], arm.forward_dynamics(y[:6], y[6:], tau)]), (0.0, H),
                        np.concatenate([q, v]), method="DOP853", rtol=1e-10, atol=1e-13)
        q2, q1, tau1 = q1, q, tau
        q, v = sol.y[:6, -1], sol.y[6:, -1]
        z = Phi @ z
    assert np.linalg.norm(q - q0) > 10 * 1e-6  # diverges
    assert np.linalg.norm(q - q0) == pytest.approx(np.linalg.norm(z[:6]), rel=0.05)
