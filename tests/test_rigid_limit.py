"""Rigid limit: the controller closed in-process with the rigid plants reproduces the force
maps of Theorems 1 and 2 step by step (eqs. 28, 34-40), and diverges below the bounds.

Timing (contracts.md): the sensor at t_k sees the torque tau_{k-1} held over [t_{k-1}, t_k);
the controller's tau_k is held over [t_k, t_k+1). With the arm welded at rest, J^T f_{k+1} =
tau_k - g, and the law (eq. 24 / 19) with H_hat_k = tau_{k-1} (qdd = 0, eq. 8) gives exactly
eq. 27 / 31. Start: both plants hold a documented torque before the first step (weld:
g(q0), zero wrench; clamped rod: g_i + J_i^T f_i(0)). Passing that torque as the
controller's ``tde_start = "static"`` (H_hat_0 = g(q0) + J^T f0) makes eq. 28 / 34 hold from
sample 0; with the bare start tau_initial = 0 it holds from sample 1 (tested once below).
"""
import numpy as np
import pytest

from controllers.impedance import ArmController, ControllerParams, PeerData
from controllers.internal_force import desired_internal_wrenches, object_jacobian_T
from controllers.rigid_theory import spectral_radius, theorem1_matrix, theorem2_matrices
from controllers.trajectory import quat_to_matrix
from plant.dual_arm_object import DualArmObject, DualArmObjectParams
from plant.layout import BALL_TIP_TOOL, BASE1, BASE2, GRASP1, GRASP2, GRASP_TOOL
from plant.puma560 import Puma560
from plant.surface_contact import SurfaceContact, SurfaceContactParams

H = 0.005
N = 50
NO_LIMIT = np.full(6, np.inf)     # the theorems are linear: no saturation
F_D = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])     # section V-A: 20 N step along -z
XI = np.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])       # section V-B, object axes


def impedance(kappa=None, m=None):
    if m is not None:
        return dict(impedance_form="diagonal", m_trans=m[0], m_rot=m[1])
    return dict(impedance_form="kappa", kappa=kappa)


def inertia(ctrl, J):
    """The M the controller uses at J (kappa form: recomputed from J, as it does)."""
    p = ctrl.params
    Dbar = np.diag(p.D_bar)
    if p.impedance_form == "kappa":
        Ji = np.linalg.inv(J)
        return p.kappa * Ji.T @ Dbar @ Ji
    return np.diag(np.r_[np.full(3, p.m_trans), np.full(3, p.m_rot)])


def rel_err(a, b):
    scale = np.maximum(np.abs(b).max(axis=-1), 1.0)
    return (np.abs(a - b).max(axis=-1) / scale).max()


# ---------------------------------------------------------------- Theorem 1, eq. 28

def run_single(imp, n=N, tau_initial="plant"):
    plant = SurfaceContact(SurfaceContactParams(contact_model="weld"))
    out = plant.outputs()
    start = "static" if tau_initial == "plant" else "tau_initial"   # g(q0) + J^T f0, or zeros
    ctrl = ArmController(ControllerParams(mode="single", tool=BALL_TIP_TOOL, tau_max=NO_LIMIT,
                                          tde_start=start, **imp))
    J = plant.arm.jacobian(out.q)
    f = [out.wrench]
    for _ in range(n):
        tau, _ = ctrl.step(out.q, out.wrench, None, None, F_D)
        out = plant.step(tau, H)
        f.append(out.wrench)
    return np.array(f), J, ctrl


@pytest.mark.parametrize("imp", [impedance(0.9), impedance(1.0), impedance(2.0), impedance(m=(50.0, 1.8))],
                         ids=["kappa0.9", "kappa1.0", "kappa2.0", "diag50,1.8"])
def test_single_arm_reproduces_eq28(imp):
    f, J, ctrl = run_single(imp)
    Phi = theorem1_matrix(J, ctrl.params.D_bar, inertia(ctrl, J))
    Gamma = np.eye(6) - Phi                                   # eq. 28: Gamma = J^-T D_bar J^-1 M^-1
    one_step = f[:-1] @ Phi.T + F_D @ Gamma.T                 # f_{k+1} = Phi f_k + Gamma f_d
    assert rel_err(f[1:], one_step) < 1e-6
    pred = [f[0]]
    for _ in range(N):
        pred.append(Phi @ pred[-1] + Gamma @ F_D)
    assert rel_err(f, np.array(pred)) < 1e-6                  # the whole 50-step sequence
    radius = spectral_radius(Phi)
    assert radius < 1.0
    e = np.linalg.norm(f - F_D, axis=1)
    assert e[-1] < 10 * radius ** N * e[0] + 1e-9            # stable: converges to f_d


def test_single_arm_default_start_holds_from_sample_one():
    """tau_initial = 0 (the paper's start): sample 0 differs by -J^-T g, then eq. 28 holds."""
    f, J, ctrl = run_single(impedance(2.0), n=20, tau_initial="zero")
    Phi = theorem1_matrix(J, ctrl.params.D_bar, inertia(ctrl, J))
    one_step = f[:-1] @ Phi.T + F_D @ (np.eye(6) - Phi).T
    assert rel_err(f[2:], one_step[1:]) < 1e-6
    assert rel_err(f[1:2], one_step[:1]) > 1e-3


@pytest.mark.parametrize("imp", [impedance(0.45), impedance(m=(0.9 * 36.0, 0.9 * 1.3))],
                         ids=["kappa0.45", "diag0.9x"])
def test_single_arm_below_bound_diverges_as_predicted(imp):
    f, J, ctrl = run_single(imp)
    Phi = theorem1_matrix(J, ctrl.params.D_bar, inertia(ctrl, J))
    radius = spectral_radius(Phi)
    assert radius > 1.0
    e = np.linalg.norm(f - F_D, axis=1)                       # force error
    growth = (e[-1] / e[-11]) ** 0.1                          # per sample, late (dominant mode)
    assert growth == pytest.approx(radius, rel=0.02)
    assert e[-1] > 10 * e[0]
    pred = [f[0]]
    for _ in range(N):
        pred.append(Phi @ pred[-1] + (np.eye(6) - Phi) @ F_D)
    assert rel_err(f, np.array(pred)) < 1e-6


# ---------------------------------------------------------------- Theorem 2, eqs. 34-40

def run_dual(imp, n=N):
    plant = DualArmObject(DualArmObjectParams(object_constraint="clamped"))
    out = plant.outputs()
    arms = [Puma560(base=BASE1, tool=GRASP_TOOL), Puma560(base=BASE2, tool=GRASP_TOOL)]
    qs, ws = (out.q1, out.q2), (out.wrench1, out.wrench2)
    ctrls = [ArmController(ControllerParams(
        mode="dual", arm_index=i + 1, base=(BASE1, BASE2)[i], tool=GRASP_TOOL,
        grasp=(GRASP1, GRASP2)[i], tau_max=NO_LIMIT,
        tde_start="static",   # H_hat_0 = g + J^T f0: the torque held at rest
        **imp)) for i in range(2)]
    Js = [arms[i].jacobian(qs[i]) for i in range(2)]
    ps = [out.object_pose[:3] - arms[i].fkine(qs[i])[:3, 3] for i in range(2)]   # ee -> object
    f, fI1 = [np.concatenate(ws)], []
    for _ in range(n):
        e1, e2 = ctrls[0].ee_pose(out.q1), ctrls[1].ee_pose(out.q2)
        tau1, d1 = ctrls[0].step(out.q1, out.wrench1, PeerData(out.wrench2, e2), None, XI)
        tau2, d2 = ctrls[1].step(out.q2, out.wrench2, PeerData(out.wrench1, e1), None, XI)
        fI1.append(d1["internal_wrench"])
        out = plant.step(tau1, tau2, H)
        f.append(np.concatenate((out.wrench1, out.wrench2)))
    th = theorem2_matrices(Js[0], Js[1], ctrls[0].params.D_bar, ctrls[1].params.D_bar,
                           inertia(ctrls[0], Js[0]), inertia(ctrls[1], Js[1]), ps[0], ps[1])
    fI1d = desired_internal_wrenches(XI, ps, quat_to_matrix(out.object_pose[3:]))[0]   # eq. 17
    return np.array(f), np.array(fI1), th, fI1d, ps


@pytest.mark.parametrize("imp", [impedance(0.9), impedance(1.0), impedance(2.0), impedance(m=(37.0, 1.3))],
                         ids=["kappa0.9", "kappa1.0", "kappa2.0", "diag37,1.3"])
def test_dual_arm_reproduces_eq34(imp):
    f, fI1, th, fI1d, ps = run_dual(imp)
    one_step = f[:-1] @ th.A.T + th.B @ fI1d                  # eq. 35
    assert rel_err(f[1:], one_step) < 1e-6
    pred = [f[0]]
    for _ in range(N):
        pred.append(th.A @ pred[-1] + th.B @ fI1d)
    assert rel_err(f, np.array(pred)) < 1e-6
    # eq. 39: T^-1 f = [J_o1^T f_I1; unreachable part]; the reachable part is the controller's
    # internal wrench moved to the object frame, and the unreachable part stays constant
    fhat = np.linalg.solve(th.T, f.T).T
    np.testing.assert_allclose(fhat[:-1, :6], fI1 @ object_jacobian_T(ps[0]).T, atol=1e-6 * 20)
    assert np.ptp(fhat[:, 6:], axis=0).max() < 1e-6 * np.abs(fhat[:, 6:]).max()
    # eq. 40 with A11, B_hat_1
    pred1 = fhat[:-1, :6] @ th.A11.T + th.B_hat[:6] @ fI1d
    assert rel_err(fhat[1:, :6], pred1) < 1e-6
    radius = spectral_radius(th.A11)
    assert radius < 1.0
    # converging: arm 1's internal wrench at the object tends to -xi (object axes = world here)
    e = np.linalg.norm(fhat[:, :6] + XI, axis=1)
    assert e[-1] < 10 * radius ** N * e[0] + 1e-9


@pytest.mark.parametrize("imp, n", [(impedance(0.45), N), (impedance(m=(11.0, 0.4)), 20),
                                    (impedance(m=(18.0, 0.6)), 20)],
                         ids=["kappa0.45", "diag11,0.4", "diag18,0.6"])
def test_dual_arm_below_bound_diverges_as_predicted(imp, n):
    """Below the bound the reachable part grows at the predicted rate.

    diag(18, 0.6) is the paper's theoretical bound; at this layout Theorem 2 puts the bound
    along that ray at 1.35 (18, 0.6) (plant/layout.py), so (18, 0.6) itself must diverge.
    """
    f, fI1, th, fI1d, ps = run_dual(imp, n)
    radius = spectral_radius(th.A11)
    assert radius > 1.0
    fhat = np.linalg.solve(th.T, f.T).T
    e = np.linalg.norm(fhat[:, :6] + XI, axis=1)              # reachable error, eq. 40
    growth = (e[-1] / e[-6]) ** 0.2
    assert growth == pytest.approx(radius, rel=0.02)
    assert e[-1] > 10 * e[0]
    # constant up to the rounding of T^-1 f (its terms grow with f while their sum stays put)
    scale = np.abs(np.linalg.inv(th.T)).sum(axis=1).max() * np.abs(f).max()
    assert np.ptp(fhat[:, 6:], axis=0).max() < 1e-6 * scale
    pred = [f[0]]
    for _ in range(n):
        pred.append(th.A @ pred[-1] + th.B @ fI1d)
    assert rel_err(f, np.array(pred)) < 1e-6
