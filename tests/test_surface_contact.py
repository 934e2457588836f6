"""Single arm against a rigid plane: weld, point, compliant (paper section V, Theorem 1)."""

import numpy as np
import pinocchio as pin
import pytest

from plant import layout
from plant.errors import PlantError
from plant.puma560 import PAPER_D_BAR
from plant.sensors import SensorParams
from plant.surface_contact import SurfaceContact, SurfaceContactParams

H = 0.005  # the paper's sample period
RNG = np.random.default_rng(2)


def make(**kw):
    return SurfaceContact(SurfaceContactParams(**kw))


def test_surface_q0_is_well_conditioned_and_points_down():
    s = make()
    J = s.arm.jacobian(layout.SURFACE_Q0)
    sv = np.linalg.svd(J, compute_uv=False)
    assert sv[-1] > 0.2 and sv[0] / sv[-1] < 10
    np.testing.assert_allclose(s.arm.fkine(layout.SURFACE_Q0)[:3, 2], [0, 0, -1], atol=1e-12)
    # diagonal-M bound of Theorem 1 along the ray (36, 1.3): max eig of J^-T Dbar J^-1 M^-1 ~ 2
    Dbar = np.diag(PAPER_D_BAR * [0.5, 1, 1, 1, 1, 1])
    Ji = np.linalg.inv(J)
    X = Ji.T @ Dbar @ Ji @ np.diag([1 / 36] * 3 + [1 / 1.3] * 3)
    assert 1.9 < np.linalg.eigvals(X).real.max() < 2.1


GENERIC = dict(base=pin.SE3(pin.rpy.rpyToMatrix(0.2, -0.1, 0.4), np.array([0.1, 0.2, 0.3])),
               q0=tuple(np.deg2rad([10, 60, -170, -60, -40, 30])), pedestal=True)


@pytest.mark.parametrize("kw", [dict(), GENERIC], ids=["layout", "generic-frames"])
def test_weld_gives_JT_f_equals_tau_minus_g_at_rest(kw):
    """The rigid limit (Theorem 1): q does not move, f = J^-T (tau - g(q)) to 1e-9 (eq. 1)."""
    s = make(contact_model="weld", **kw)
    q = np.array(s.params.q0)
    J, g = s.arm.jacobian(q), s.arm.gravity(q)
    for _ in range(5):
        tau = g + RNG.normal(size=6) * [20, 30, 10, 3, 3, 3]
        out = s.step(tau, H)
        assert np.abs(out.q - q).max() < 1e-12
        assert np.abs(out.qd).max() < 1e-12
        rel = np.linalg.norm(J.T @ out.wrench - (tau - g)) / np.linalg.norm(tau - g)
        assert rel < 1e-9
        assert out.in_contact
    # a 20 N push along -z (Fig. 5): the tool exerts fz = -20 on the surface
    out = s.step(g + J.T @ [0, 0, -20, 0, 0, 0], H)
    np.testing.assert_allclose(out.wrench, [0, 0, -20, 0, 0, 0], atol=1e-9)


def test_point_contact_holds_normal_only():
    s = make(contact_model="point")
    q = np.array(layout.SURFACE_Q0)
    J, g = s.arm.jacobian(q), s.arm.gravity(q)
    out = s.step(g + J.T @ [0, 0, -20, 0, 0, 0], H)  # pure normal push: static
    np.testing.assert_allclose(out.wrench, [0, 0, -20, 0, 0, 0], atol=1e-8)
    assert np.abs(out.q - q).max() < 1e-12
    z0 = out.tip_position[2]
    for _ in range(20):  # plus a sideways push: the tip slides on the plane, no tangential force
        out = s.step(g + J.T @ [5, 0, -20, 0, 0, 0], H)
        assert abs(out.tip_position[2] - z0) < 1e-6  # Baumgarte-corrected drift
        np.testing.assert_allclose(out.wrench[[0, 1, 3, 4, 5]], 0, atol=1e-12)
        assert out.wrench[2] < 0
    assert out.tip_position[0] - s.surface_point[0] > 1e-4


def test_compliant_contact_settles_where_the_spring_law_says():
    k, F = 1e6, 20.0
    s = make(contact_model="compliant", contact_stiffness=k, contact_damping=2000.0)
    q0 = np.array(layout.SURFACE_Q0)
    J = s.arm.jacobian(q0)
    for _ in range(200):  # 1 s
        q = s.outputs().q
        out = s.step(s.arm.gravity(q) + J.T @ [0, 0, -F, 0, 0, 0], H)
    np.testing.assert_allclose(out.wrench[2], -F, rtol=1e-3)
    penetration = s.surface_point[2] - out.tip_position[2]
    np.testing.assert_allclose(penetration, F / k, rtol=1e-2)  # k d = F
    assert out.in_contact and np.abs(out.qd).max() < 1e-4


def test_unilateral_contact_never_pulls_and_can_break():
    s = make(contact_model="compliant")
    q0 = np.array(layout.SURFACE_Q0)
    J = s.arm.jacobian(q0)
    seen_free = seen_contact = False
    for k in range(200):
        q = s.outputs().q
        fz = -40.0 if (k // 25) % 2 == 0 else 30.0  # push, then pull away, repeatedly
        out = s.step(s.arm.gravity(q) + s.arm.jacobian(q).T @ [0, 0, fz, 0, 0, 0], H)
        assert out.wrench[2] <= 0.0  # the tool only ever pushes on the surface
        if not out.in_contact:
            seen_free = True
            assert np.all(out.wrench == 0.0)
        else:
            seen_contact = True
    assert seen_free and seen_contact
    assert J.shape == (6, 6)


def test_default_substeps():
    assert make(contact_model="weld").substep == pytest.approx(2.5e-3)
    s = make(contact_model="compliant")
    omega = np.sqrt(1e6 / s.normal_mass)
    assert s.substep == pytest.approx(0.2 / omega)


def test_state_round_trip_is_exact():
    s = make(contact_model="compliant", sensors=SensorParams(ft_noise_std=0.5, ft_cutoff_hz=30, seed=4))
    q0 = np.array(layout.SURFACE_Q0)
    tau = s.arm.gravity(q0) + s.arm.jacobian(q0).T @ [0, 0, -20, 0, 0, 0]
    for _ in range(10):
        s.step(tau, H)
    st = s.get_state()
    a = [s.step(tau, H) for _ in range(10)]
    s.set_state(st)
    b = [s.step(tau, H) for _ in range(10)]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.wrench, y.wrench)
        np.testing.assert_array_equal(x.q, y.q)


def test_sensors_bias_noise_filter_and_encoder():
    q0 = np.array(layout.SURFACE_Q0)
    bias = (1.0, 0, 0, 0, 0, 0.1)
    s = make(sensors=SensorParams(ft_bias=bias))
    g, J = s.arm.gravity(q0), s.arm.jacobian(q0)
    out = s.step(g + J.T @ [0, 0, -20, 0, 0, 0], H)
    np.testing.assert_allclose(out.wrench, np.array([0, 0, -20, 0, 0, 0]) + bias, atol=1e-9)
    n1 = make(sensors=SensorParams(ft_noise_std=1.0, seed=7))
    n2 = make(sensors=SensorParams(ft_noise_std=1.0, seed=7))
    w1 = [n1.step(g, H).wrench for _ in range(200)]
    w2 = [n2.step(g, H).wrench for _ in range(200)]
    np.testing.assert_array_equal(w1, w2)
    assert 0.8 < np.std(w1) < 1.2
    fc = 10.0  # first-order low-pass: after one time constant, 1 - 1/e of a step
    f = make(sensors=SensorParams(ft_cutoff_hz=fc))
    tau = g + J.T @ [0, 0, -20, 0, 0, 0]
    n = int(round(1 / (2 * np.pi * fc) / 0.001))
    for _ in range(n):
        out = f.step(tau, 0.001)
    np.testing.assert_allclose(out.wrench[2], -20 * (1 - np.exp(-n * 0.001 * 2 * np.pi * fc)), rtol=1e-6)
    e = make(sensors=SensorParams(encoder_counts_per_rev=4096))
    qm = e.outputs().q
    res = 2 * np.pi / 4096
    np.testing.assert_allclose(qm / res, np.round(qm / res), atol=1e-9)
    assert np.abs(qm - q0).max() <= res / 2


@pytest.mark.parametrize("kw, word", [
    (dict(contact_stiffness=0.0), "contact_stiffness"),
    (dict(contact_stiffness=-1.0), "contact_stiffness"),
    (dict(substep=0.0), "substep"),
    (dict(substep=-1e-3), "substep"),
    (dict(contact_model="glue"), "contact_model"),
    (dict(contact_damping=float("nan")), "contact_damping"),
    (dict(q0=(0, 0, 0)), "q0"),
    (dict(surface_normal=(0, 0, 0)), "surface_normal"),
])
def test_bad_parameters(kw, word):
    with pytest.raises(PlantError, match=word):
        make(**kw)


def test_bad_torque_and_dt():
    s = make()
    with pytest.raises(PlantError, match="tau"):
        s.step([np.nan, 0, 0, 0, 0, 0], H)
    with pytest.raises(PlantError, match="tau"):
        s.step([np.inf, 0, 0, 0, 0, 0], H)
    with pytest.raises(PlantError, match="tau"):
        s.step([0, 0, 0], H)
    with pytest.raises(PlantError, match="dt"):
        s.step(np.zeros(6), 0.0)


def test_step_that_would_produce_nan_raises_and_keeps_state():
    s = make(contact_model="compliant")
    q_before = s.outputs().q
    with np.errstate(all="ignore"), pytest.raises(PlantError, match="non-finite"):
        s.step(np.full(6, 1e308), H)
    np.testing.assert_array_equal(s.outputs().q, q_before)


def test_link_poses_shape():
    P = make().link_poses()
    assert P.shape == (7, 7)
    np.testing.assert_allclose(np.linalg.norm(P[:, 3:], axis=1), 1.0)


def test_plant_integrator_conserves_energy_of_unactuated_frictionless_arm():
    """Semi-implicit Euler is symplectic: with the surface out of reach, tau = 0 and no friction,
    the energy error stays bounded, below 0.2 % of the peak kinetic energy over 1 s (h = 0.65 ms)."""
    s = make(contact_model="compliant", friction=False, surface_point=(0.0, 0.0, -10.0))
    arm = s.arm

    def energy(o):
        return 0.5 * o.qd @ arm.inertia(o.q) @ o.qd + pin.computePotentialEnergy(arm.model, arm.data, o.q)

    E0 = energy(s.outputs())
    err, kin = [], []
    for _ in range(200):
        o = s.step(np.zeros(6), H)
        err.append(abs(energy(o) - E0))
        kin.append(0.5 * o.qd @ arm.inertia(o.q) @ o.qd)
        assert not o.in_contact and np.all(o.wrench == 0)
    assert max(kin) > 10.0  # it fell and swung
    assert max(err) < 2e-3 * max(kin)
