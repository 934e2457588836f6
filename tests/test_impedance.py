"""The robust impedance law (eqs. 11, 18, 19, 24): the formula, the FMU-style evaluate/commit
protocol, set-points and trajectories, dual-mode geometry, free-space tracking, bad input."""
import warnings

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from controllers.errors import ControllerError, ControllerWarning
from controllers.impedance import (SECTION_V_D_BAR, ArmController, ControllerParams, PeerData,
                                   make_D_bar)
from controllers.internal_force import (desired_internal_wrenches, internal_wrenches,
                                        object_jacobian_T, projector)
from controllers.trajectory import ObjectTrajectory, quat_to_matrix
from plant.dual_arm_object import DualArmObject, DualArmObjectParams
from plant.layout import (BALL_TIP_TOOL, BASE1, BASE2, GRASP1, GRASP2, GRASP_TOOL, OBJECT_POSE_41,
                          OBJECT_POSE_42, SURFACE_Q0)
from plant.puma560 import PAPER_D_BAR, Puma560
from plant.surface_contact import SurfaceContact, SurfaceContactParams

H = 0.005
rng = np.random.default_rng(5)
ARM = Puma560(tool=BALL_TIP_TOOL, friction=False)


def params(**kw):
    kw.setdefault("tool", BALL_TIP_TOOL)
    return ControllerParams(**kw)


def run_history(ctrl, qs, wrench=np.zeros(6), setpoint=None, xi=None):
    taus = []
    for q in qs:
        taus.append(ctrl.step(q, wrench, None, setpoint, xi)[0])
    return taus


def rotvec(R):
    return Rotation.from_matrix(R).as_rotvec()


# ----------------------------------------------------------------------------- the formula

@pytest.mark.parametrize("form", ["kappa", "diagonal", "full", "direct_BK", "full_D_bar"])
def test_law_is_eq19(form):
    """tau = D_bar {J^-1 [M^-1 (M xdd_d + B dxd + K dx - df) - Jdot qd]} + H_hat (eqs. 19, 24),
    written out with explicit inverses, scipy's axis-angle and the plant model's J, Jdot qd."""
    A = rng.normal(size=(6, 6))
    kw = {"kappa": dict(kappa=1.7), "diagonal": dict(impedance_form="diagonal", m_trans=20.0, m_rot=0.9),
          "full": dict(impedance_form="full", M_full=A @ A.T + 5 * np.eye(6)),
          "direct_BK": dict(kappa=1.3, B_full=np.diag(np.arange(1.0, 7.0)),
                            K_full=np.diag(np.arange(10.0, 70.0, 10))),
          "full_D_bar": dict(D_bar=ARM.inertia(SURFACE_Q0))}[form]
    p = params(sample_period=H, motion_duration=0.5, tau_max=np.full(6, 1e9), **kw)
    ctrl = ArmController(p)
    qs = [SURFACE_Q0 + 0.01 * k * rng.normal(size=6) for k in range(4)]
    goal = ctrl.ee_pose(qs[0]) + np.r_[0.03, -0.02, 0.01, 0, 0, 0, 0]
    taus = run_history(ctrl, qs[:3], setpoint=goal, xi=np.r_[1.0, 2, -3, 0.1, 0.2, 0.3])
    q, f, fd = qs[3], rng.normal(size=6) * 5, np.r_[1.0, 2, -3, 0.1, 0.2, 0.3]
    tau, diag = ctrl.evaluate(q, f, None, goal, fd)

    # by hand
    Dbar = p.D_bar if p.D_bar.ndim == 2 else np.diag(p.D_bar)
    qd = (q - qs[2]) / H
    qdd_prev = (q - 2 * qs[2] + qs[1]) / H**2
    H_hat = taus[2] - Dbar @ qdd_prev                                      # eq. 8
    J, Jdqd, T = ARM.jacobian(q), ARM.jacobian_dot_qd(q, qd), ARM.fkine(q)
    traj = ObjectTrajectory(ctrl.ee_pose(qs[0]), goal, 0.0, 0.5)           # started at sample 0
    des = traj.evaluate(3 * H)
    dx = np.r_[des.position - T[:3, 3], rotvec(des.rotation @ T[:3, :3].T)]
    dxd = des.twist - J @ qd
    Ji = np.linalg.inv(J)
    M = {"kappa": 1.7 * Ji.T @ Dbar @ Ji, "direct_BK": 1.3 * Ji.T @ Dbar @ Ji,
         "full_D_bar": 2.0 * Ji.T @ Dbar @ Ji,
         "diagonal": np.diag([20.0] * 3 + [0.9] * 3), "full": p.M_full}[form]
    B = p.B_full if p.B_full is not None else 62.9 * M
    K = p.K_full if p.K_full is not None else 631.0 * M
    df = f - fd                                                             # eq. 24
    nu = np.linalg.solve(M, M @ des.accel + B @ dxd + K @ dx - df)         # eq. 18
    expected = Dbar @ (Ji @ (nu - Jdqd)) + H_hat                            # eqs. 11, 19
    np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_allclose(diag["H_hat"], H_hat, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(diag["force_error"], df, atol=1e-15)
    np.testing.assert_allclose(diag["position_error"], dx[:3], atol=1e-15)
    assert diag["orientation_error"] == pytest.approx(np.linalg.norm(dx[3:]), abs=1e-14)
    np.testing.assert_allclose(diag["desired_pose"], des.pose(), atol=1e-15)


def test_kappa_form_loop_gain_is_identity_over_kappa():
    """With M = kappa J^-T D_bar J^-1 the force term of the torque is -(1/kappa) J^T df:
    at rest and on the desired pose, tau - H_hat = -(1/kappa) J^T (f - f_d)."""
    ctrl = ArmController(params(kappa=0.8, tau_max=np.full(6, 1e9)))
    f = rng.normal(size=6) * 10
    tau, d = ctrl.evaluate(SURFACE_Q0, f, None, None, np.zeros(6))
    J = ARM.jacobian(SURFACE_Q0)
    np.testing.assert_allclose(tau - d["H_hat"], -J.T @ f / 0.8, rtol=1e-10, atol=1e-10)


# ------------------------------------------------------------------------ protocol and state

def test_evaluate_is_side_effect_free_and_commit_advances():
    ctrl = ArmController(params())
    q0 = SURFACE_Q0
    t1, d1 = ctrl.evaluate(q0, np.ones(6))
    ctrl.evaluate(q0 + 0.1, -np.ones(6), None, OBJECT_POSE_42, np.ones(6))   # other inputs
    t2, d2 = ctrl.evaluate(q0, np.ones(6))
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(d1["desired_pose"], d2["desired_pose"])
    assert ctrl.sample == 0
    ctrl.commit()
    assert ctrl.sample == 1
    with pytest.raises(ControllerError, match="evaluate"):
        ctrl.commit()
    # the committed sample is the last evaluation: H_hat_1 = tau_0 at rest
    _, d = ctrl.evaluate(q0, np.ones(6))
    np.testing.assert_allclose(d["H_hat"], t2)
    # diagnostics are the caller's own arrays, also when the sample's kinematics are cached
    for v in d.values():
        if isinstance(v, np.ndarray) and v.ndim:
            v[:] = 12345.0
    _, d_again = ctrl.evaluate(q0, np.ones(6))
    np.testing.assert_allclose(d_again["H_hat"], t2)


def test_time_is_sample_count_times_h():
    ctrl = ArmController(params(sample_period=0.001))
    for k in range(1001):
        _, d = ctrl.step(SURFACE_Q0, np.zeros(6))
    assert d["time"] == 1000 * 0.001 and ctrl.time == 1001 * 0.001


def test_state_round_trip():
    ctrl = ArmController(params(motion_duration=0.1))
    goal = ctrl.ee_pose(SURFACE_Q0) + np.r_[0.02, 0, 0, 0, 0, 0, 0]
    qs = [SURFACE_Q0 + 1e-3 * rng.normal(size=6) for _ in range(30)]
    run_history(ctrl, qs[:10], setpoint=goal)
    s = ctrl.get_state()
    a = run_history(ctrl, qs[10:], setpoint=goal)
    ctrl.set_state(s)
    b = run_history(ctrl, qs[10:], setpoint=goal)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    # a state restored into a fresh controller with the same parameters
    other = ArmController(ctrl.params)
    other.set_state(s)
    c = run_history(other, qs[10:], setpoint=goal)
    np.testing.assert_array_equal(np.array(a), np.array(c))


def test_set_tde_state_is_set_state_with_only_the_history_changed():
    """What the exact linearisation does at every probe: the history of eq. 8 replaced, the
    pending sample dropped, the rest (trajectory, set-point, sample count) kept; the same run
    as set_state() with that state, during a motion."""
    import dataclasses
    qs = [SURFACE_Q0 + 1e-3 * rng.normal(size=6) for _ in range(30)]
    a, b = (ArmController(params(motion_duration=0.1)) for _ in range(2))
    goal = a.ee_pose(SURFACE_Q0) + np.r_[0.02, 0, 0, 0, 0, 0, 0]
    for c in (a, b):
        run_history(c, qs[:10], setpoint=goal)
        c.evaluate(qs[10], np.ones(6), None, goal)          # a pending sample, dropped below
    tde = a.tde_state()
    full = a.get_state().tde
    assert all(np.array_equal(getattr(tde, n), getattr(full, n)) for n in ("q_prev", "q_prev2", "tau_prev"))
    moved = dataclasses.replace(tde, q_prev=tde.q_prev + 1e-4, tau_prev=tde.tau_prev - 0.5)
    a.set_tde_state(moved)
    b.set_state(dataclasses.replace(b.get_state(), tde=moved, pending=None))
    assert not a.evaluated and not b.evaluated and a.sample == b.sample == 10
    np.testing.assert_array_equal(run_history(a, qs[10:], setpoint=goal),
                                  run_history(b, qs[10:], setpoint=goal))


def test_set_params_tunable_only():
    ctrl = ArmController(params())
    run_history(ctrl, [SURFACE_Q0] * 3)
    ctrl.set_params(ctrl.params.replace(kappa=0.9, impedance_form="diagonal", m_trans=30.0))
    assert ctrl.params.kappa == 0.9 and ctrl.sample == 3
    with pytest.raises(ControllerError, match="sample_period"):
        ctrl.set_params(ctrl.params.replace(sample_period=0.001))
    with pytest.raises(ControllerError, match="tool"):
        ctrl.set_params(ctrl.params.replace(tool=pin.SE3.Identity()))


def test_saturation_is_reported_and_fed_to_the_tde():
    tau_max = np.array([5.0, 5.0, 5.0, 1.0, 1.0, 1.0])
    ctrl = ArmController(params(tau_max=tau_max))
    f = np.array([0, 0, 500.0, 0, 0, 0])
    tau, d = ctrl.step(SURFACE_Q0, f)
    assert np.all(np.abs(tau) <= tau_max)
    np.testing.assert_array_equal(d["saturated"], np.abs(d["tau_demand"]) > tau_max)
    assert d["saturated"].any()
    _, d1 = ctrl.evaluate(SURFACE_Q0, f)
    np.testing.assert_array_equal(d1["H_hat"], tau)        # eq. 8 uses the applied torque


# ------------------------------------------------------------------ set-point and trajectory

def test_hold_then_motion_then_hold():
    """All-zero set-point holds the first measured pose; a new set-point starts a quintic from
    the current desired pose; repeating it does not restart; a zero set-point keeps the goal."""
    T, n_move = 0.1, 20
    ctrl = ArmController(params(motion_duration=T))
    q0 = SURFACE_Q0
    pose0 = ctrl.ee_pose(q0)
    _, d = ctrl.step(q0, np.zeros(6))
    np.testing.assert_allclose(d["desired_pose"], pose0, atol=1e-15)
    _, d = ctrl.step(q0 + 0.01, np.zeros(6))                 # the arm moved: still holds pose0
    np.testing.assert_allclose(d["desired_pose"], pose0, atol=1e-15)
    goal = np.r_[pose0[:3] + [0.02, 0.0, -0.01], Rotation.from_rotvec([0, 0, 0.1]).as_quat()]
    k0 = ctrl.sample
    ref = ObjectTrajectory(pose0, goal, k0 * H, T)
    for k in range(k0, k0 + n_move + 5):
        _, d = ctrl.step(q0, np.zeros(6), None, goal)
        pt = ref.evaluate(k * H)
        np.testing.assert_allclose(d["desired_pose"], pt.pose(), atol=1e-12)
        assert abs(np.linalg.norm(d["desired_pose"][3:]) - 1) < 1e-14
    np.testing.assert_allclose(d["desired_pose"], goal, atol=1e-12)
    _, d = ctrl.step(q0, np.zeros(6), None, np.zeros(7))
    np.testing.assert_allclose(d["desired_pose"], goal, atol=1e-12)


def test_setpoint_change_mid_motion_starts_from_current_desired():
    T = 0.1
    ctrl = ArmController(params(motion_duration=T))
    pose0 = ctrl.ee_pose(SURFACE_Q0)
    g1 = pose0 + np.r_[0.05, 0, 0, 0, 0, 0, 0]
    g2 = pose0 + np.r_[0.0, 0.05, 0, 0, 0, 0, 0]
    for _ in range(10):
        _, d = ctrl.step(SURFACE_Q0, np.zeros(6), None, g1)
    mid = ObjectTrajectory(pose0, g1, 0.0, T).evaluate(10 * H).pose()
    _, d = ctrl.step(SURFACE_Q0, np.zeros(6), None, g2)
    np.testing.assert_allclose(d["desired_pose"], mid, atol=1e-12)   # continuous in position
    for _ in range(30):
        _, d = ctrl.step(SURFACE_Q0, np.zeros(6), None, g2)
    np.testing.assert_allclose(d["desired_pose"], g2, atol=1e-12)


# ------------------------------------------------------------------------------- dual mode

@pytest.fixture(scope="module")
def dual_setup():
    plant = DualArmObject(DualArmObjectParams(object_constraint="clamped"))
    out = plant.outputs()
    ctrls = [ArmController(ControllerParams(mode="dual", arm_index=i + 1, base=(BASE1, BASE2)[i],
                                            tool=GRASP_TOOL, grasp=(GRASP1, GRASP2)[i]))
             for i in range(2)]
    return ctrls, out


def test_dual_geometry_and_internal_wrenches(dual_setup):
    """Both controllers see the same object pose, the same xi, and internal wrenches that
    equal eq. 14 with the full projector and sum to zero at the object."""
    ctrls, out = dual_setup
    qs = (out.q1, out.q2)
    ee = [c.ee_pose(q) for c, q in zip(ctrls, qs)]
    f = rng.normal(size=(2, 6)) * 10
    xi = np.array([20.0, 1.0, -2.0, 0.3, 0.2, 0.1])
    R_obj = quat_to_matrix(OBJECT_POSE_41[3:])
    d = [ctrls[i].evaluate(qs[i], f[i], PeerData(f[1 - i], ee[1 - i]), None, xi)[1] for i in range(2)]
    for i in range(2):
        np.testing.assert_allclose(d[i]["desired_pose"], OBJECT_POSE_41, atol=1e-9)  # hold = measured
        np.testing.assert_allclose(d[i]["position_error"], 0.0, atol=1e-15)
    ps = [OBJECT_POSE_41[:3] - e[:3] for e in ee]                    # ee -> object (eq. 16)
    fI = internal_wrenches(projector(ps), f)                         # eq. 14
    np.testing.assert_allclose(d[0]["internal_wrench"], fI[0], atol=1e-8)
    np.testing.assert_allclose(d[1]["internal_wrench"], fI[1], atol=1e-8)
    total = object_jacobian_T(ps[0]) @ fI[0] + object_jacobian_T(ps[1]) @ fI[1]
    np.testing.assert_allclose(total, 0.0, atol=1e-10)
    fId = desired_internal_wrenches(xi, ps, R_obj)                   # eq. 17, xi in object axes
    np.testing.assert_allclose(d[0]["internal_wrench_desired"], fId[0], atol=1e-8)
    np.testing.assert_allclose(d[1]["internal_wrench_desired"], fId[1], atol=1e-8)
    np.testing.assert_allclose(d[0]["xi_measured"], d[1]["xi_measured"], atol=1e-10)
    np.testing.assert_allclose(d[0]["force_error"], fI[0] - fId[0], atol=1e-8)
    # with f = f_Id the measured xi is the commanded xi
    dd = ctrls[0].evaluate(qs[0], fId[0], PeerData(fId[1], ee[1]), None, xi)[1]
    np.testing.assert_allclose(dd["xi_measured"], xi, atol=1e-9)


def test_dual_trajectory_through_the_grasp(dual_setup):
    ctrls, out = dual_setup
    c = [ArmController(ctl.params) for ctl in ctrls]                 # fresh histories
    qs = (out.q1, out.q2)
    ee = [ci.ee_pose(q) for ci, q in zip(c, qs)]
    ref = ObjectTrajectory(OBJECT_POSE_41, OBJECT_POSE_42, 0.0, 2.0)
    for k in range(420):                                            # arms held still: the
        d = [c[i].step(qs[i], np.zeros(6), PeerData(np.zeros(6), ee[1 - i]), OBJECT_POSE_42)[1]
             for i in range(2)]                                     # trajectory is open loop
        if k % 37:
            continue
        o = ref.evaluate(k * H)
        for i, grasp in enumerate((GRASP1, GRASP2)):
            np.testing.assert_allclose(d[i]["desired_pose"], o.pose(), atol=1e-9)
            oMee = pin.SE3(o.rotation, o.position) * grasp.inverse()
            np.testing.assert_allclose(d[i]["desired_ee_pose"][:3], oMee.translation, atol=1e-9)
            R = quat_to_matrix(d[i]["desired_ee_pose"][3:])
            np.testing.assert_allclose(R, oMee.rotation, atol=1e-9)


def test_evaluate_flat_is_evaluate(dual_setup):
    """The FMU's flat-list path gives the numbers of evaluate() to the bit, sample by sample,
    through a hold, a set-point change and the motion (two controllers per path)."""
    ctrls, out = dual_setup
    a = [ArmController(ctl.params) for ctl in ctrls]
    b = [ArmController(ctl.params) for ctl in ctrls]
    qs = [out.q1.copy(), out.q2.copy()]
    keys = ("internal_wrench", "internal_wrench_desired", "xi_measured", "desired_pose",
            "position_error", "orientation_error", "H_hat", "force_error")
    xi = [20.0, 0, 0, 0, 0, 0]
    for k in range(60):
        sp = [0.0] * 7 if k < 5 else list(OBJECT_POSE_42)
        f = (rng.normal(size=(2, 6)) * 5).tolist()
        qs = [q + 1e-4 * rng.normal(size=6) for q in qs]
        ee_a = [c.ee_pose(q.tolist()) for c, q in zip(a, qs)]
        ee_b = [c.ee_pose(q) for c, q in zip(b, qs)]
        np.testing.assert_array_equal(ee_a, ee_b)
        for i in range(2):
            tau, flat = a[i].evaluate_flat(qs[i].tolist(), f[i], f[1 - i], ee_a[1 - i].tolist(),
                                           list(sp), list(xi))
            tau_b, d = b[i].evaluate(qs[i], f[i], PeerData(f[1 - i], ee_b[1 - i]), sp, xi)
            assert tau == tau_b.tolist()
            assert flat == np.concatenate([np.ravel(d[n]) for n in keys]).tolist()
        for c in a + b:
            c.commit()


def test_evaluate_flat_names_a_bad_input(dual_setup):
    ctrl = ArmController(dual_setup[0][0].params)
    good = dict(q=dual_setup[1].q1.tolist(), wrench=[0.0] * 6, peer_wrench=[0.0] * 6,
                peer_ee_pose=[0.0] * 6 + [1.0], setpoint=[0.0] * 7, xi=[0.0] * 6)
    for name, bad, match in (("q", [0.0] * 5, "q must have shape"),
                             ("wrench", [np.nan] + [0.0] * 5, "wrench must be finite"),
                             ("peer_wrench", [np.inf] + [0.0] * 5, "peer.wrench must be finite"),
                             ("peer_ee_pose", ["x"] * 7, "peer.ee_pose must be 7 numbers"),
                             ("setpoint", [0.0] * 6, "setpoint must have shape"),
                             ("xi", [0.0] * 5 + [-np.inf], "xi must be finite")):
        with pytest.raises(ControllerError, match=match):
            ctrl.evaluate_flat(**dict(good, **{name: bad}))


def test_dual_free_object_internal_force_and_motion():
    """Both controllers on the free rigid rod (8 N, friction on, the paper's D_bar and kappa 2):
    a 20 N internal force step, then the motion from eq. 41 to eq. 42 in 2 s (section V-C).
    xi is held to a few percent during the motion (the paper: +-20 %) and the object follows
    the trajectory to about a millimetre; both settle to zero error."""
    plant = DualArmObject(DualArmObjectParams(object_constraint="free"))
    out = plant.outputs()
    ctrls = [ArmController(ControllerParams(
        mode="dual", arm_index=i + 1, base=(BASE1, BASE2)[i], tool=GRASP_TOOL, grasp=(GRASP1, GRASP2)[i],
        tde_start="static")) for i in range(2)]
    xi = np.array([20.0, 0, 0, 0, 0, 0])
    rows = []
    for k in range(int(round(2.9 / H))):
        t = k * H
        sp = OBJECT_POSE_42 if t >= 0.3 else np.zeros(7)
        e1, e2 = ctrls[0].ee_pose(out.q1), ctrls[1].ee_pose(out.q2)
        tau1, d1 = ctrls[0].step(out.q1, out.wrench1, PeerData(out.wrench2, e2), sp, xi)
        tau2, d2 = ctrls[1].step(out.q2, out.wrench2, PeerData(out.wrench1, e1), sp, xi)
        assert not (d1["saturated"].any() or d2["saturated"].any())
        # the same xi and object trajectory in both (up to the grasp constraint's drift)
        np.testing.assert_allclose(d1["xi_measured"], d2["xi_measured"], atol=1e-3 * 20.0)
        np.testing.assert_allclose(d1["desired_pose"], d2["desired_pose"], atol=1e-9)
        out = plant.step(tau1, tau2, H)
        R_d = quat_to_matrix(d1["desired_pose"][3:])
        R = quat_to_matrix(out.object_pose[3:])
        rows.append((t, np.abs(d1["xi_measured"] - xi).max(),
                     np.linalg.norm(d1["desired_pose"][:3] - out.object_pose[:3]),
                     np.linalg.norm(rotvec(R_d @ R.T))))
    t, xi_err, pos_err, ori_err = np.array(rows).T
    assert xi_err[(t > 0.2) & (t < 0.3)].max() < 0.2          # settled before the motion
    assert xi_err[t >= 0.3].max() < 0.2 * 20.0                 # the paper: within +-20 % (section V-C)
    assert pos_err.max() < 3e-3 and ori_err.max() < np.radians(0.5)
    assert pos_err[-1] < 1e-4 and xi_err[-1] < 0.1             # settled at the goal
    np.testing.assert_allclose(out.object_pose[:3], OBJECT_POSE_42[:3], atol=2e-4)


# --------------------------------------------------------------------- free-space tracking

def free_space_run(D_bar, h, T=1.0, t_end=1.3):
    """Frictionless arm, far from the surface (free space), tool motion of 0.11 m in T."""
    plant = SurfaceContact(SurfaceContactParams(contact_model="compliant", surface_point=(0, 0, -5.0),
                                                friction=False))
    q0 = plant.outputs().q
    ctrl = ArmController(params(sample_period=h, D_bar=D_bar, motion_duration=T,
                                tde_start="static"))   # H_hat_0 = g(q0): the plant's held torque
    goal = ctrl.ee_pose(q0) + np.r_[0.05, -0.05, 0.08, 0, 0, 0, 0]
    out = plant.outputs()
    err, H_hat, Js, acc = [], [], [], []
    for _ in range(int(round(t_end / h))):
        tau, d = ctrl.step(out.q, out.wrench, None, goal, np.zeros(6))
        err.append(np.r_[d["position_error"], d["orientation_error"]])
        H_hat.append(d["H_hat"])
        Js.append(plant.arm.jacobian(out.q))
        acc.append(np.linalg.norm(ObjectTrajectory(ctrl.ee_pose(q0), goal, 0, T).evaluate(d["time"]).accel))
        out = plant.step(tau, h)
    return np.array(err), np.array(H_hat), np.array(Js), max(acc), ctrl


def test_free_space_tracking_at_one_sample_error_level():
    """D_bar = D(q0), no friction, free space: the only errors left are one-sample effects.

    The error model (eq. 21) M dxdd + B dxd + K dx = -M J eps, with B = 62.9 M, K = 631 M
    (overdamped: the peak gain of (s^2 + b s + k)^-1 is its static gain 1/k), plus the lag
    of the backward-difference velocity, J qd_k = xd(t_k - h/2), which biases dxd by
    xdd h/2, bound the tracking error by (max |J eps| + b (h/2) max |xdd_d|) / k, where
    D_bar eps_k = H(t_{k-1}) - H(t_k) ~ H_hat_k - H_hat_{k+1} is the one-sample estimation
    error (eq. 20). Both terms are O(h): halving h halves the error.
    """
    D = Puma560(tool=BALL_TIP_TOOL).inertia(SURFACE_Q0)
    res = {}
    for h in (0.005, 0.0025):
        err, H_hat, Js, acc_max, ctrl = free_space_run(D, h)
        eps = np.linalg.solve(D, (H_hat[:-1] - H_hat[1:]).T).T       # eq. 20, one sample
        Jeps = np.einsum("kij,kj->ki", Js[1:], eps)
        bound_p = (np.abs(Jeps[:, :3]).max() + 62.9 * h / 2 * acc_max) / 631.0
        bound_o = (np.abs(Jeps[:, 3:]).max()) / 631.0
        pos = np.abs(err[:, :3]).max()
        assert pos < 1.5 * bound_p
        assert err[:, 3].max() < 3.0 * bound_o
        res[h] = pos
        assert pos < 2e-4                                         # 0.2 mm on a 0.11 m motion
    assert res[0.005] / res[0.0025] == pytest.approx(2.0, rel=0.2)   # O(h), h = lambda


# ------------------------------------------------------------------------------------ cost

def test_step_cost_is_small():
    """One sample costs tens of microseconds (measured ~20-60 us; see the report); the bound
    here is loose so that a loaded CI machine passes, and catches only gross regressions."""
    import timeit
    ctrl = ArmController(params())
    args = (SURFACE_Q0, np.zeros(6), None, None, np.zeros(6))
    cost = min(timeit.repeat(lambda: ctrl.step(*args), number=200, repeat=5)) / 200
    assert cost < 1e-3


# ---------------------------------------------------------------------------- D_bar design

def test_make_D_bar():
    np.testing.assert_array_equal(make_D_bar("puma"), PAPER_D_BAR)
    np.testing.assert_allclose(make_D_bar("paper"), [1.285, 6.79, 1.16, 0.2, 0.19, 0.18])
    np.testing.assert_array_equal(ControllerParams().D_bar, SECTION_V_D_BAR)
    Ds = np.stack([ARM.inertia(SURFACE_Q0), ARM.inertia(np.zeros(6))])
    rho = min(np.linalg.eigvalsh(D).min() for D in Ds)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(make_D_bar("alpha", alpha=1.9 * rho, D=Ds), 1.9 * rho)
    with pytest.warns(ControllerWarning, match="alpha"):
        make_D_bar("alpha", alpha=2.1 * rho, D=Ds)
    with pytest.raises(ControllerError, match="alpha"):
        make_D_bar("alpha", alpha=2.1 * rho, D=Ds, strict=True)
    with pytest.raises(ControllerError, match="alpha"):
        make_D_bar("alpha", alpha=-1.0, D=Ds)
    with pytest.raises(ControllerError, match="D"):
        make_D_bar("alpha", alpha=0.1)
    with pytest.raises(ControllerError, match="design"):
        make_D_bar("exact")


# ------------------------------------------------------------------------------- bad input

def test_singular_jacobian_raises():
    q = SURFACE_Q0.copy()
    q[4] = 0.0                                            # wrist singularity: joints 4 and 6 align
    ctrl = ArmController(params())
    with pytest.raises(ControllerError, match="singular"):
        ctrl.evaluate(q, np.zeros(6))


def test_singularity_test_is_the_hadamard_ratio_near_the_wrist_singularity():
    """The cheap bound (det >= tol (|J|_F^2/6)^3) never changes the verdict of the exact
    criterion |det J| / prod |J_col| >= SINGULAR_TOL, on either side of the threshold."""
    from controllers.impedance import SINGULAR_TOL
    ctrl = ArmController(params())
    verdicts = []
    for q5 in (1e-2, 1e-4, 3e-6, 1e-6, 3e-7, 1e-7, 1e-8, 0.0):
        q = SURFACE_Q0.copy()
        q[4] = q5
        J = ctrl.arm.jacobian(q)
        ratio = abs(np.linalg.det(J)) / np.prod(np.linalg.norm(J, axis=0))
        if ratio >= SINGULAR_TOL:
            ArmController(params()).evaluate(q, np.zeros(6))
        else:
            with pytest.raises(ControllerError, match="singular"):
                ArmController(params()).evaluate(q, np.zeros(6))
        verdicts.append(ratio >= SINGULAR_TOL)
    assert verdicts[0] and not verdicts[-1]   # both sides of the threshold were probed


@pytest.mark.parametrize("kw, match", [
    (dict(impedance_form="full", M_full=-np.eye(6)), "M_full"),
    (dict(impedance_form="full", M_full=np.ones((6, 6))), "M_full"),
    (dict(impedance_form="full", M_full=np.eye(6) + np.triu(np.ones((6, 6)), 1)), "symmetric"),
    (dict(impedance_form="full", M_full=np.eye(5)), "M_full"),
    (dict(impedance_form="full"), "M_full"),
    (dict(kappa=0.0), "kappa"),
    (dict(m_trans=-1.0), "m_trans"),
    (dict(D_bar=[1.0, 2, 3, 4, 5, -6]), "D_bar"),
    (dict(D_bar=np.ones(5)), "D_bar"),
    (dict(tau_max=np.zeros(6)), "tau_max"),
    (dict(mode="triple"), "mode"),
    (dict(arm_index=3), "arm_index"),
    (dict(impedance_form="cubic"), "impedance_form"),
    (dict(sample_period=0.0), "sample_period"),
    (dict(B_full=-np.eye(6)), "B_full"),
    (dict(grasp=np.zeros(3)), "grasp"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ControllerError, match=match):
        ControllerParams(**kw)


def test_bad_inputs():
    ctrl = ArmController(params())
    with pytest.raises(ControllerError, match="q"):
        ctrl.evaluate(np.zeros(5), np.zeros(6))
    with pytest.raises(ControllerError, match="wrench"):
        ctrl.evaluate(SURFACE_Q0, np.zeros(7))
    with pytest.raises(ControllerError, match="wrench"):
        ctrl.evaluate(SURFACE_Q0, np.full(6, np.nan))
    with pytest.raises(ControllerError, match="setpoint"):
        ctrl.evaluate(SURFACE_Q0, np.zeros(6), None, np.zeros(6))
    with pytest.raises(ControllerError, match="quaternion"):
        ctrl.evaluate(SURFACE_Q0, np.zeros(6), None, np.r_[1.0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ControllerError, match="xi"):
        ctrl.evaluate(SURFACE_Q0, np.zeros(6), None, None, np.zeros(3))
    dual = ArmController(ControllerParams(mode="dual"))
    with pytest.raises(ControllerError, match="peer"):
        dual.evaluate(SURFACE_Q0, np.zeros(6))
    with pytest.raises(ControllerError, match="peer.ee_pose"):
        dual.evaluate(SURFACE_Q0, np.zeros(6), PeerData(np.zeros(6), np.zeros(3)))
    with pytest.raises(ControllerError, match="params"):
        ArmController({"kappa": 2})


def test_public_names_stay_importable_from_controllers_impedance():
    """The parameters moved to controllers/impedance_params.py; controllers.impedance (and the
    package) still give every public name, the same objects."""
    import controllers
    import controllers.impedance as law
    import controllers.impedance_params as params
    for name in params.__all__:
        assert getattr(law, name) is getattr(params, name)
        assert name in law.__all__
    assert controllers.ControllerParams is params.ControllerParams
    assert controllers.make_D_bar is law.make_D_bar
