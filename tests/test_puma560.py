"""PUMA 560 model: published cross-checks (puma560.md), dynamics identities, kinematics, ikine."""

import numpy as np
import pinocchio as pin
import pytest

from plant.errors import PlantError
from plant.puma560 import (ARMATURE, GEAR_RATIO, MOTOR_B, MOTOR_TC_NEG, MOTOR_TC_POS, QN, QR, QS, QZ,
                           TORQUE_LIMITS, Puma560, friction_torque, pose_to_se3, se3_to_pose)

RNG = np.random.default_rng(1)


@pytest.fixture(scope="module")
def arm():
    return Puma560()


def random_q(arm, n):
    return [arm.lower + (arm.upper - arm.lower) * RNG.random(6) for _ in range(n)]


def test_inertia_and_gravity_match_published_values(arm):
    M = arm.inertia(QN)
    np.testing.assert_allclose(np.diag(M), [3.6594, 4.4137, 0.9378, 0.1925, 0.1713, 0.1941], atol=1e-4)
    np.testing.assert_allclose([M[0, 1], M[0, 2], M[1, 2]], [-0.4044, 0.1006, 0.3509], atol=1e-4)
    np.testing.assert_allclose(arm.gravity(QN), [0, 31.6399, 6.0351, 0, 0.0283, 0], atol=1e-4)
    np.testing.assert_allclose(arm.gravity(QZ), [0, 37.4837, 0.2489, 0, 0, 0], atol=1e-4)


def test_armature_is_rotor_inertia():
    np.testing.assert_allclose(ARMATURE, [0.7840, 2.3248, 0.5769, 0.1908, 0.1707, 0.1941], atol=1e-4)


def test_wrist_centre_with_pedestal():
    arm = Puma560(pedestal=True)
    pin.forwardKinematics(arm.model, arm.data, QZ)
    np.testing.assert_allclose(arm.data.oMi[arm.joint_ids[5]].translation, [0.4521, -0.1500, 1.1036], atol=1e-4)


def test_named_poses_and_torque_limits():
    np.testing.assert_allclose(QR, [0, np.pi / 2, -np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(QS, [0, 0, -np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(TORQUE_LIMITS, [97.6, 186.4, 89.4, 24.2, 20.1, 21.3])


def test_inertia_symmetric_positive_definite(arm):
    for q in random_q(arm, 50):
        M = arm.inertia(q)
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0.1  # at least the smallest rotor inertia-ish


def test_aba_and_rnea_consistent(arm):
    for q in random_q(arm, 20):
        qd = RNG.normal(size=6)
        tau = RNG.normal(size=6) * 10
        qdd = arm.forward_dynamics(q, qd, tau)
        np.testing.assert_allclose(arm.inverse_dynamics(q, qd, qdd), tau, atol=1e-9)
        # eq. 1 term by term: D qdd + C qd + g + F = tau
        lhs = arm.inertia(q) @ qdd + arm.coriolis(q, qd) + arm.gravity(q) + arm.friction(qd)
        np.testing.assert_allclose(lhs, tau, atol=1e-9)


def test_coriolis_is_zero_at_rest_and_quadratic(arm):
    q = random_q(arm, 1)[0]
    qd = RNG.normal(size=6)
    np.testing.assert_allclose(arm.coriolis(q, np.zeros(6)), 0, atol=1e-12)
    np.testing.assert_allclose(arm.coriolis(q, 2 * qd), 4 * arm.coriolis(q, qd), atol=1e-9)


def test_unactuated_frictionless_arm_conserves_energy():
    """RK4 with h = 0.2 ms over 1 s from qn with qd = 1 rad/s: |dE| < 1e-6 of the energy swing."""
    arm = Puma560(friction=False)
    model, data = arm.model, arm.data

    def energy(q, qd):
        return 0.5 * qd @ arm.inertia(q) @ qd + pin.computePotentialEnergy(model, data, q)

    def f(x):
        return np.concatenate([x[6:], arm.forward_dynamics(x[:6], x[6:], np.zeros(6))])

    x = np.concatenate([QN, np.ones(6)])
    E0 = energy(x[:6], x[6:])
    h, Es = 2e-4, []
    for _ in range(5000):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        Es.append(energy(x[:6], x[6:]))
    kinetic0 = 0.5 * np.ones(6) @ arm.inertia(QN) @ np.ones(6)
    assert np.abs(np.array(Es) - E0).max() < 1e-6 * kinetic0
    assert np.ptp(x[:6]) > 0  # it did move


def test_friction_smooth_zero_at_rest_and_dissipative(arm):
    np.testing.assert_allclose(arm.friction(np.zeros(6)), 0, atol=0)
    for _ in range(20):
        qd = RNG.normal(size=6)
        assert np.all(arm.friction(qd) * qd >= 0)
    # far above v0 the Coulomb level is the toolbox's: G Tc picked by the sign of G qd
    qd = np.full(6, 2.0)
    tc = np.where(GEAR_RATIO * qd > 0, MOTOR_TC_POS, MOTOR_TC_NEG)
    np.testing.assert_allclose(friction_torque(qd), GEAR_RATIO ** 2 * MOTOR_B * qd + GEAR_RATIO * tc, rtol=1e-5)
    # continuous through zero
    for eps in (1e-9, -1e-9):  # slope at zero is |G Tc| / v0 < 600 N m s/rad
        assert np.abs(friction_torque(np.full(6, eps))).max() < 600 * 1e-9
    assert np.all(Puma560(friction=False).friction(np.ones(6)) == 0)


def test_jacobian_and_jdot_by_finite_differences(arm):
    q = np.deg2rad([10, 60, -170, 20, -40, 30])
    qd = RNG.normal(size=6)
    eps = 1e-7
    T0 = arm.fkine_se3(q)
    T1 = arm.fkine_se3(q + eps * qd)
    v_fd = (T1.translation - T0.translation) / eps
    w_fd = pin.log3(T1.rotation @ T0.rotation.T) / eps  # world axes
    J = arm.jacobian(q)
    np.testing.assert_allclose(J @ qd, np.concatenate([v_fd, w_fd]), atol=1e-5)
    Jdqd_fd = (arm.jacobian(q + eps * qd) - arm.jacobian(q - eps * qd)) / (2 * eps) @ qd
    np.testing.assert_allclose(arm.jacobian_dot_qd(q, qd), Jdqd_fd, atol=1e-5)


def test_ikine_round_trip_and_seed_picks_branch(arm):
    q = np.deg2rad([10, 60, -170, -60, -40, 30])
    T = arm.fkine(q)
    np.testing.assert_allclose(arm.ikine(T, q + 0.05), q, atol=1e-8)
    # other wrist branch: q4 + pi, q5 -> -q5, q6 + pi
    q_flip = q + np.array([0, 0, 0, np.pi, 0, np.pi])
    q_flip[4] = -q[4]
    q2 = arm.ikine(T, q_flip + 0.05)
    np.testing.assert_allclose(arm.fkine(q2), T, atol=1e-8)
    assert abs(q2[4] + q[4]) < 1e-6


def test_ikine_errors(arm):
    far = pin.SE3(np.eye(3), np.array([3.0, 0, 0]))
    with pytest.raises(PlantError, match="unreachable"):
        arm.ikine(far, QN)
    q_out = np.deg2rad([0, -60, -100, 0, -40, 0])  # q2 = -60 deg < -45 deg, no 2 pi shift fits
    with pytest.raises(PlantError, match="joint limits"):
        arm.ikine(arm.fkine(q_out), q_out + 0.01)
    q_sing = np.deg2rad([0, 60, -170, 20, 0.0, 30])  # q5 = 0: wrist singularity
    with pytest.raises(PlantError, match="singular"):
        arm.ikine(arm.fkine(q_sing), q_sing + np.array([0, 0, 0, 0, 0.001, 0]))
    with pytest.raises(PlantError, match="q_seed"):
        arm.ikine(far, [np.nan] * 6)


def test_link_poses_and_pose_helpers(arm):
    q = np.deg2rad([10, 60, -170, 20, -40, 30])
    P = arm.link_poses(q)
    assert P.shape == (7, 7)
    np.testing.assert_allclose(pose_to_se3(P[6]).homogeneous, arm.fkine(q), atol=1e-12)
    M = pin.SE3.Random()
    np.testing.assert_allclose(pose_to_se3(se3_to_pose(M)).homogeneous, M.homogeneous, atol=1e-12)
    with pytest.raises(PlantError, match="quaternion"):
        pose_to_se3([0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(PlantError, match="pose"):
        pose_to_se3([0, 0, 0, 0, 0, 1])


def test_tool_and_base_transforms():
    tool = pin.SE3(np.eye(3), np.array([0, 0, 0.2]))
    base = pin.SE3(pin.utils.rotate("z", 0.3), np.array([1.0, 0.5, 0.0]))
    a, b = Puma560(), Puma560(tool=tool, base=base)
    np.testing.assert_allclose(b.fkine(QN), (base * a.fkine_se3(QN) * tool).homogeneous, atol=1e-12)
