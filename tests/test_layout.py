"""The dual-arm layout (plant.layout): reachability of the motion (41) -> (42) and a finite
Theorem 2 bound for the paper's diagonal impedance along the ray (18, 0.6) (section V-B)."""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation, Slerp

from controllers.internal_force import object_jacobian_T
from controllers.rigid_theory import (
    cartesian_inertia,
    diagonal_bound,
    diagonal_impedance,
    gain_bound,
    kappa_bound,
    theorem1_loop_gain,
    theorem2_loop_gain,
)
from plant import layout
from plant.puma560 import PAPER_D_BAR, Puma560, pose_to_se3

D_BAR = PAPER_D_BAR * np.array([0.5, 1, 1, 1, 1, 1])  # section V: first element reduced by 50 %
RAY = (18.0, 0.6)  # section V-B: the paper's theoretical bound (m1 kg, m2 kg m^2)
RAY_EXP = (36.0, 1.3)  # close to the stable experiment (37, 1.3) (Fig. 18)
B = layout.OBJECT_LENGTH / 2  # |p_i|, tool point to object centre


def path_poses(n):
    """Object poses along the straight line / slerp from eq. 41 to eq. 42."""
    p41, p42 = layout.OBJECT_POSE_41, layout.OBJECT_POSE_42
    slerp = Slerp([0, 1], Rotation.from_quat([p41[3:], p42[3:]]))
    return [pin.SE3(slerp(s).as_matrix(), (1 - s) * p41[:3] + s * p42[:3]) for s in np.linspace(0, 1, n)]


def arms(tool=layout.GRASP_TOOL, base2=layout.BASE2):
    return Puma560(tool=tool, base=layout.BASE1), Puma560(tool=tool, base=base2)


def track(n, tool=layout.GRASP_TOOL, base2=layout.BASE2, seeds=(layout.Q1_SEED, layout.Q2_SEED),
          grasps=(layout.GRASP1, layout.GRASP2)):
    """Both arms followed along the path by ikine from the layout seeds: per pose, (J_i, p_i, q_i)."""
    robots = arms(tool, base2)
    qs = [np.array(s) for s in seeds]
    out = []
    for oMo in path_poses(n):
        row = []
        for i in range(2):
            qs[i] = robots[i].ikine(oMo * grasps[i].inverse(), qs[i])  # raises if unreachable/limits/singular
            p = oMo.translation - robots[i].fkine(qs[i])[:3, 3]  # eq. 16: end effector -> object frame
            row.append((robots[i].jacobian(qs[i]), p, qs[i].copy()))
        out.append(row)
    return robots, out


@pytest.fixture(scope="module")
def path():
    return track(36)


def dual_bound(row, ray):
    (J1, p1, _), (J2, p2, _) = row
    return diagonal_bound(J1, D_BAR, ray, J2=J2, p1=p1, p2=p2)


def shear_lever(J, p):
    """L_zz and the lever l of the vertical/pitch coupling of L = J^-T D_bar J^-1 behind the tool."""
    L = cartesian_inertia(J, D_BAR)
    u = p / np.linalg.norm(p)
    return L[2, 2], -np.cross(u, [0.0, 0.0, 1.0]) @ L[3:, 2] / L[2, 2]


def test_both_arms_reach_the_whole_motion_well_conditioned(path):
    robots, rows = path
    for row in rows:
        for robot, (J, p, q) in zip(robots, row):
            sv = np.linalg.svd(J, compute_uv=False)
            assert sv[-1] > 0.13 and sv[0] / sv[-1] < 13.0
            assert robot.in_limits(q, margin=np.deg2rad(10))
            assert np.linalg.norm(p) == pytest.approx(B, abs=1e-9)  # the grasp is at the rod end
            assert q[2] < -math.pi / 2  # "elbow up, forearm forward" branch throughout
    # the arms face each other: arm 2's base is turned by pi about z, 0.3 m beyond the rod's +x end
    np.testing.assert_allclose(layout.BASE2.rotation, pin.utils.rotate("z", math.pi), atol=1e-15)
    assert layout.BASE2.translation[0] > layout.OBJECT_POSE_41[0] + B + 0.3
    assert 0.05 <= layout.GRASP_TOOL.translation[2] <= 0.15  # sensor + flange adapter


def test_dual_diagonal_bound_finite_at_pose_41(path):
    _, rows = path
    s = dual_bound(rows[0], RAY)
    assert math.isfinite(s)
    assert s == pytest.approx(1.349, abs=0.01)  # bound (24.3, 0.81) on the ray (18, 0.6)
    s_exp = dual_bound(rows[0], RAY_EXP)
    assert s_exp == pytest.approx(0.671, abs=0.01)  # (24.2, 0.87): (37, 1.3) is above it, stable
    # exactly stable above the bound, unstable below (eq. 37: all |eig A11| < 1)
    (J1, p1, _), (J2, p2, _) = rows[0]
    for scale, stable in ((1.001, True), (0.999, False)):
        M = s * scale * diagonal_impedance(RAY)
        A11 = np.eye(6) - theorem2_loop_gain(J1, J2, D_BAR, D_BAR, M, M, p1, p2)
        assert (np.abs(np.linalg.eigvals(A11)).max() < 1.0) == stable


def test_dual_diagonal_bound_finite_along_the_motion(path):
    _, rows = path
    s = np.array([dual_bound(row, RAY) for row in rows])
    assert np.all(np.isfinite(s))
    assert s.max() == pytest.approx(s[0], rel=1e-12)  # the start pose (41) is the worst
    assert s.min() > 1.0  # everywhere above the paper's (18, 0.6), below (24.3, 0.81)


def test_kappa_form_bound_is_one_half_along_the_motion(path):
    _, rows = path
    for row in rows[::7]:
        (J1, p1, _), (J2, p2, _) = row
        L1, L2 = cartesian_inertia(J1, D_BAR), cartesian_inertia(J2, D_BAR)
        G = theorem2_loop_gain(J1, J2, D_BAR, D_BAR, L1, L2, p1, p2)  # M_i = kappa J^-T D_bar J^-1, kappa = 1
        np.testing.assert_allclose(G, np.eye(6), atol=1e-9)
        assert gain_bound(G) == pytest.approx(kappa_bound(0), rel=1e-9) == pytest.approx(0.5)


def test_shear_entry_of_the_loop_gain_and_why_the_old_layout_failed(path):
    """(fz, fz) of the object-frame gain J_o^T L M^-1 J_o^-T is L_zz (1/m1 - b l / m2) exactly.
    Its mean over the arms must stay positive: the previous layout (tool 0.10 m, arm 2 at
    (1.45, 0.30)) had both levers l above (m2/m1)/b = 0.175 m and no stable scale."""
    M = diagonal_impedance(RAY)
    m1, m2 = RAY

    def shear(rows):
        Gzz = []
        for J, p, _ in rows[0]:
            Jo = object_jacobian_T(p)
            G = Jo @ theorem1_loop_gain(J, D_BAR, M) @ np.linalg.inv(Jo)
            Lzz, lever = shear_lever(J, p)
            assert G[2, 2] == pytest.approx(Lzz * (1 / m1 - B * lever / m2), rel=1e-9, abs=1e-12)
            Gzz.append((G[2, 2], lever))
        return Gzz

    new = shear(path[1])
    assert new[0][1] > (m2 / m1) / B > new[1][1]  # arm 2 compensates arm 1
    assert new[0][0] + new[1][0] > 0
    old_seeds = np.deg2rad([[45.0, 100.0, -184.0, -84.0, -46.0, 82.0], [33.0, 80.0, -164.0, 99.0, 33.0, -101.0]])
    old = track(1, tool=pin.SE3(np.eye(3), np.array([0, 0, 0.10])),
                base2=pin.SE3(pin.utils.rotate("z", math.pi), np.array([1.45, 0.30, 0.0])), seeds=old_seeds)[1]
    assert all(lever > (m2 / m1) / B for _, lever in shear(old))
    assert dual_bound(old[0], RAY) == math.inf and dual_bound(old[0], RAY_EXP) == math.inf
    # and for the new layout a smaller rotational inertia (m2/m1 = 0.025) loses stability again
    assert dual_bound(path[1][0], (18.0, 0.45)) == math.inf


def test_grasp_roll_about_the_rod_moves_only_joint_6():
    """The tool point lies on the joint-6 axis: rolling the grasp leaves L_i and the bound alone."""
    oMo = pose_to_se3(layout.OBJECT_POSE_41)
    robots = arms()
    roll = pin.SE3(pin.utils.rotate("z", math.pi / 2), np.zeros(3))  # tool x along object +y
    ref = [(J, p) for J, p, _ in track(1)[1][0]]
    for i, (grasp, seed) in enumerate(((layout.GRASP1, layout.Q1_SEED), (layout.GRASP2, layout.Q2_SEED))):
        q0 = robots[i].ikine(oMo * grasp.inverse(), seed)
        q = robots[i].ikine(oMo * grasp.inverse() * roll, q0 + [0, 0, 0, 0, 0, math.pi / 2])
        np.testing.assert_allclose(q[:5], q0[:5], atol=1e-8)
        L = cartesian_inertia(robots[i].jacobian(q), D_BAR)
        np.testing.assert_allclose(L, cartesian_inertia(ref[i][0], D_BAR), rtol=1e-8, atol=1e-8)


def test_single_arm_surface_bound_unchanged():
    """Theorem 1 at SURFACE_Q0 along (36, 1.3): the paper's (36, 1.3) (section V-A)."""
    J = Puma560(tool=layout.BALL_TIP_TOOL).jacobian(layout.SURFACE_Q0)
    assert diagonal_bound(J, D_BAR, RAY_EXP) == pytest.approx(0.9974, abs=1e-3)
