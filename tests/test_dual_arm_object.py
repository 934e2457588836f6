"""Two arms and a rod: layout reachability, rigid (free, clamped) and compliant grasps (Theorem 2)."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation, Slerp

from plant import layout
from plant.dual_arm_object import (GRAVITY, ROT_STIFFNESS_RADIUS, DualArmObject, DualArmObjectParams,
                                   rod_inertia)
from plant.errors import PlantError
from plant.puma560 import Puma560, pose_to_se3, se3_to_pose
from plant.sensors import SensorParams

H = 0.005
RNG = np.random.default_rng(3)


def make(**kw):
    return DualArmObject(DualArmObjectParams(**kw))


def path_poses(n):
    """Object poses along the straight line / slerp from eq. 41 to eq. 42."""
    p41, p42 = layout.OBJECT_POSE_41, layout.OBJECT_POSE_42
    slerp = Slerp([0, 1], Rotation.from_quat([p41[3:], p42[3:]]))
    for s in np.linspace(0, 1, n):
        yield pin.SE3(slerp(s).as_matrix(), (1 - s) * p41[:3] + s * p42[:3])


def test_layout_reaches_the_whole_motion_41_to_42():
    arms = [Puma560(tool=layout.GRASP_TOOL, base=layout.BASE1), Puma560(tool=layout.GRASP_TOOL, base=layout.BASE2)]
    grasps = (layout.GRASP1, layout.GRASP2)
    qs = [np.array(layout.Q1_SEED), np.array(layout.Q2_SEED)]
    for oMo in path_poses(36):
        for i in range(2):
            qs[i] = arms[i].ikine(oMo * grasps[i].inverse(), qs[i])  # raises if unreachable/limits/singular
            sv = np.linalg.svd(arms[i].jacobian(qs[i]), compute_uv=False)
            assert sv[-1] > 0.13 and sv[0] / sv[-1] < 13.0
            assert arms[i].in_limits(qs[i], margin=np.deg2rad(10))
    # eq. 42 as printed, and the rod geometry
    np.testing.assert_allclose(pose_to_se3(layout.OBJECT_POSE_42).rotation,
                               [[0.958, 0, 0.287], [0, 1, 0], [-0.287, 0, 0.958]], atol=1e-3)
    d = (layout.GRASP1.inverse().translation - layout.GRASP2.inverse().translation)
    assert np.linalg.norm(d) == pytest.approx(layout.OBJECT_LENGTH)


def equal_shares(s, weight):
    """Each arm's equal share (0, 0, W/2, 0, 0, 0) of the weight at the object frame, moved to
    its tool point: force W/2 and moment p_i x f (the static start with zero internal wrench)."""
    out = s.outputs()
    f = np.array([0.0, 0.0, weight / 2])
    x_obj = np.asarray(out.object_pose[:3])
    return [np.concatenate((f, np.cross(x_obj - arm.fkine(q)[:3, 3], f)))
            for arm, q in zip(s.arms, (out.q1, out.q2))]


def test_initial_grasp_is_static_and_carries_half_the_weight():
    s = make()
    out0 = s.outputs()
    assert out0.constraint_drift < 1e-9
    tau = s.tau_held
    for _ in range(20):
        out = s.step(tau[:6], tau[6:], H)
    np.testing.assert_allclose(out.object_pose, out0.object_pose, atol=1e-10)
    shares = equal_shares(s, 8.0)
    for w, share in zip((out.wrench1, out.wrench2), shares):
        np.testing.assert_allclose(w, share, atol=1e-8)
    np.testing.assert_allclose(shares[0][4], -0.19 * 4.0, atol=1e-6)   # bending moment W/2 * L/2
    assert out.constraint_drift < 1e-9


def test_clamped_each_arm_wrench_follows_from_its_own_torques_alone():
    s = make(object_constraint="clamped")
    arms = s.arms
    q1, q2 = s.outputs().q1, s.outputs().q2
    J1, J2 = arms[0].jacobian(q1), arms[1].jacobian(q2)
    g1, g2 = arms[0].gravity(q1), arms[1].gravity(q2)
    tau1 = g1 + RNG.normal(size=6) * [20, 30, 10, 3, 3, 3]
    w1_ref = None
    for k in range(4):
        tau2 = g2 + RNG.normal(size=6) * [20, 30, 10, 3, 3, 3]  # arm 2 changes, arm 1 holds
        out = s.step(tau1, tau2, H)
        for J, g, tau, w in ((J1, g1, tau1, out.wrench1), (J2, g2, tau2, out.wrench2)):
            assert np.linalg.norm(J.T @ w - (tau - g)) / np.linalg.norm(tau - g) < 1e-9
        if w1_ref is None:
            w1_ref = out.wrench1
        np.testing.assert_allclose(out.wrench1, w1_ref, rtol=1e-12, atol=1e-12)
        assert np.abs(out.q1 - q1).max() < 1e-12 and np.abs(out.q2 - q2).max() < 1e-12
    assert np.all(out.object_twist == 0)


def test_free_object_obeys_newton_euler():
    """From rest, object acceleration = (sum of grasp wrenches + gravity) / (mass, inertia)."""
    h = 1e-5
    s = make(substep=h)
    q1, q2 = s.outputs().q1, s.outputs().q2
    tau1 = s.tau_held[:6] + RNG.normal(size=6) * [20, 30, 10, 2, 2, 2]
    tau2 = s.tau_held[6:] + RNG.normal(size=6) * [20, 30, 10, 2, 2, 2]
    pose0 = s.outputs().object_pose
    out = s.step(tau1, tau2, h)  # one sub-step: wrenches are those at the initial state
    acc = out.object_twist / h  # world linear acceleration of the centre, angular acceleration
    c = pose0[:3]
    R = pose_to_se3(pose0).rotation
    m = s.mass
    I_world = R @ np.diag(rod_inertia(m, layout.OBJECT_LENGTH)) @ R.T
    p1 = s.arms[0].fkine_se3(q1).translation
    p2 = s.arms[1].fkine_se3(q2).translation
    f = out.wrench1[:3] + out.wrench2[:3] + m * np.array([0, 0, -GRAVITY])
    mom = (out.wrench1[3:] + np.cross(p1 - c, out.wrench1[:3])
           + out.wrench2[3:] + np.cross(p2 - c, out.wrench2[:3]))
    assert np.linalg.norm(f) > 1.0  # the test is not trivially at equilibrium
    np.testing.assert_allclose(m * acc[:3], f, rtol=1e-6, atol=1e-6 * np.linalg.norm(f))
    np.testing.assert_allclose(I_world @ acc[3:], mom, rtol=1e-6, atol=1e-6 * np.linalg.norm(mom))


def test_rigid_grasp_drift_stays_small_while_moving():
    s = make()
    tau = s.tau_held
    for k in range(100):
        o = s.outputs()
        push = np.array([5.0, 0, 20.0 * np.sin(0.1 * k), 0, 0, 0])  # move the rod up, down, sideways
        out = s.step(tau[:6] + s.arms[0].jacobian(o.q1).T @ push, tau[6:] + s.arms[1].jacobian(o.q2).T @ push, H)
    assert np.linalg.norm(out.object_pose[:3] - layout.OBJECT_POSE_41[:3]) > 1e-3  # it moved
    assert out.constraint_drift < 1e-6


def test_compliant_grasp_settles_with_the_sensor_deflection_of_the_spring_law():
    k = 1e7
    s = make(grasp_model="compliant", grasp_stiffness=k)
    tau = s.tau_held
    shares = equal_shares(s, 8.0)
    for _ in range(100):
        out = s.step(tau[:6], tau[6:], H)
    for w, share in zip((out.wrench1, out.wrench2), shares):
        np.testing.assert_allclose(w, share, atol=2e-3)
    # k x = W / 2 and k_r theta = |p x f| (the sensor's deflection, |log6| of both parts)
    kr = k * ROT_STIFFNESS_RADIUS ** 2
    deflection = np.hypot(4.0 / k, np.linalg.norm(shares[0][3:]) / kr)
    np.testing.assert_allclose(out.constraint_drift, deflection, rtol=0.05)
    assert np.abs(out.object_twist).max() < 1e-5


def test_payload_weight_sets_mass():
    s = make(object_weight=30.0)
    assert s.mass == pytest.approx(30.0 / 9.81)
    np.testing.assert_allclose(s.outputs().wrench1, equal_shares(s, 30.0)[0], atol=1e-8)


def test_state_round_trip_is_exact():
    for kw in (dict(), dict(grasp_model="compliant"), dict(sensors1=SensorParams(ft_noise_std=0.1, seed=1))):
        s = make(**kw)
        tau = s.tau_held * 1.01
        for _ in range(3):
            s.step(tau[:6], tau[6:], H)
        st = s.get_state()
        a = [s.step(tau[:6], tau[6:], H) for _ in range(3)]
        s.set_state(st)
        b = [s.step(tau[:6], tau[6:], H) for _ in range(3)]
        for x, y in zip(a, b):
            for u, v in zip(x, y):
                np.testing.assert_array_equal(u, v)


def test_link_poses_and_outputs_shapes():
    s = make()
    P1, P2 = s.link_poses()
    assert P1.shape == (7, 7) and P2.shape == (7, 7)
    o = s.outputs()
    np.testing.assert_allclose(P1[6], se3_to_pose(s.arms[0].fkine_se3(o.q1)), atol=1e-12)
    assert o.object_pose.shape == (7,) and o.object_twist.shape == (6,)


@pytest.mark.parametrize("kw, word", [
    (dict(object_weight=0.0), "object_weight"),
    (dict(object_weight=-8.0), "object_weight"),
    (dict(grasp_stiffness=0.0), "grasp_stiffness"),
    (dict(grasp_stiffness=-1.0), "grasp_stiffness"),
    (dict(substep=0.0), "substep"),
    (dict(object_length=0.0), "object_length"),
    (dict(grasp_model="glue"), "grasp_model"),
    (dict(object_constraint="nailed"), "object_constraint"),
    (dict(object_pose0=(3.0, 0, 0, 0, 0, 0, 1)), "grasp1"),
    (dict(object_pose0=(0.65, 0.15, 0.45, 0, 0, 0, 0)), "object_pose0"),
])
def test_bad_parameters(kw, word):
    with pytest.raises(PlantError, match=word):
        make(**kw)


def test_bad_torques():
    s = make()
    with pytest.raises(PlantError, match="tau1"):
        s.step([np.nan] * 6, np.zeros(6), H)
    with pytest.raises(PlantError, match="tau2"):
        s.step(np.zeros(6), [0, 0, np.inf, 0, 0, 0], H)
    with np.errstate(all="ignore"), pytest.raises(PlantError, match="non-finite"):
        s.step(np.full(6, 1e308), np.zeros(6), H)


def test_clamped_compliant_grasp_settles_on_each_arms_own_torques():
    s = make(grasp_model="compliant", object_constraint="clamped")
    o = s.outputs()
    qs = (o.q1, o.q2)
    ws = (np.array([10.0, -5.0, 20.0, 0.5, -0.3, 0.2]), np.array([-10.0, 5.0, 0.0, 0.0, 0.4, -0.2]))
    taus = [s.arms[i].gravity(qs[i]) + s.arms[i].jacobian(qs[i]).T @ ws[i] for i in range(2)]
    for _ in range(200):
        o = s.step(taus[0], taus[1], H)
    for w_meas, w in ((o.wrench1, ws[0]), (o.wrench2, ws[1])):
        np.testing.assert_allclose(w_meas, w, atol=2e-3 * np.linalg.norm(w))
    assert np.abs(o.qd1).max() < 1e-4 and np.abs(o.qd2).max() < 1e-4
