"""plant.native's single-arm surface loops (the weld, the compliant surface) and the dual arm's
grasp springs (the compliant grasp, the sensor spring alone) against the plants' Python loops.

Single arm (scenarios/single_arm_step.toml's plant, friction on, a torque sequence that pushes
the tool into the surface and lifts it off again): the native loop makes the Python loop's IEEE
operations, so against the Python loop with libm's tanh (the native loop's; np.tanh's SIMD
kernel is 1-3 ulp off libm's in a third of the arguments) it is equal to the bit, tested with
==, at 1e6 and 1e9 N/m with the default damping and a damping ratio of 0.5, for a tilted normal
too (its products are summed in the order numpy took here), and for the weld. Against the
Python loop as it is: within TOL (measured 2026-12-24, AMD EPYC: q 1.4e-17, qd 5.6e-17, the
wrench 1.6e-15 relative, the poses 5.6e-17; the contact flag the same at every step).

Dual arm (scenarios/dual_arm_step.toml's plant, grasp_model compliant, free and clamped rod):
here the matrix products (G v, G^T S G, G^T x, R log3) are Eigen's where numpy calls
OpenBLAS's kernels (other summation orders, fused multiply-adds), and the solve is Eigen's LU
with partial pivoting where numpy calls LAPACK's dgesv (the same pivoting, the eliminations in
another order), so the two agree to rounding and no further, with libm's tanh as well. The
springs turn a rounding difference of a deflection (an ulp of a position of ~1 m, 2.2e-16 m)
into K 2.2e-16 N of force, so the wrench tolerance scales with K. Measured over 150 steps of 2
torque sequences, |x - x_ref| / max(1, |x_ref|):

* q and v: <= 1.3e-12 (free rod, 1e8 N/m; 5e-15 clamped): tolerance 1e-11;
* the wrenches: <= 2.3e-11 at 1e5 N/m, <= 4.5e-8 at 1e8 (2 ulp of a deflection times K):
  tolerance max(1e-10, 1e-14 K), 45 ulp of a deflection;
* the drift and the link poses: <= 2.2e-15: tolerance 1e-13.

The sensor spring alone (a rigid grasp on a 1e7 N/m sensor) is the same code with end_force:
measured <= 2.9e-13 (state) and 4.5e-10 (wrenches, K = 1e7), which is also what the Python loop
does to itself with one torque one ulp off at every step (its round-off floor), the same bounds.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from plant import native
from plant.dual_model import grasp_drift
from plant.errors import PlantError

ROOT = Path(__file__).resolve().parent.parent
DT = 0.005
TOL = {"state": 1e-12, "wrench": 1e-10, "poses": 1e-12}
SPRING_TOL = {"state": 1e-11, "drift": 1e-13, "poses": 1e-13}


pytestmark = pytest.mark.usefixtures("native_built")


def _plant(monkeypatch, scenario, module, cls, values, use_native):
    import importlib
    from cosim.scenario import Scenario
    from cosim.theory.linearise import adapter_values
    adapter = importlib.import_module(f"fmus.{module}")
    monkeypatch.setenv("RIFI_NATIVE", "1" if use_native else "0")
    sc = Scenario.load(ROOT / "scenarios" / f"{scenario}.toml").with_values(values)
    plant = cls(adapter.params_from_values(adapter_values(sc, "plant", adapter.VARIABLES)))
    assert (plant._native is not None) == use_native
    return plant


def single(monkeypatch, values, use_native):
    from plant.surface_contact import SurfaceContact
    return _plant(monkeypatch, "single_arm_step", "surface_contact_plant", SurfaceContact, values, use_native)


def dual(monkeypatch, values, use_native):
    from plant.dual_arm_object import DualArmObject
    return _plant(monkeypatch, "dual_arm_step", "dual_arm_object_plant", DualArmObject, values, use_native)


def libm_tanh(fr):
    """A Friction whose subtract_from uses libm's tanh (math.tanh), the native loop's, with
    Friction's operations otherwise, in its order."""
    def subtract_from(tau, qd, out):
        w = np.array([math.tanh(x) for x in (qd * fr.inv_v0).tolist()])
        return np.subtract(tau, (fr.visc * qd + fr.mid * w) + fr.half * np.abs(w), out=out)
    fr.subtract_from = subtract_from
    return fr


def deviation(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.maximum(1.0, np.abs(np.asarray(b)))))


def worst(dev, a, b):
    return {g: max(dev.get(g, 0.0), deviation(a[g], b[g])) for g in a}


def surface_torques(plant, steps, seed=1):
    """g(q0) + J^T f with f along -z from 50 N (pushing) to -10 N (lifting the tool off), plus
    slow sines and noise on every joint."""
    rng = np.random.default_rng(seed)
    q0 = np.array(plant.params.q0)
    g, Jv = plant.arm.gravity(q0), plant.arm.jacobian(q0)[:3]
    return [g + Jv.T @ np.array([0.0, 0.0, -20.0 + 30.0 * math.sin(0.04 * k)])
            + 0.5 * np.sin(0.05 * k + np.arange(6)) + 0.2 * rng.normal(size=6) for k in range(steps)]


def surface_signals(out, plant):
    return {"state": np.r_[out.q, out.qd, out.tip_position], "wrench": out.wrench,
            "contact": np.array([float(out.in_contact)]), "poses": np.array(plant.link_poses_flat())}


def run_surface(monkeypatch, values, steps):
    """(worst deviation from the Python loop as it is, equal to the bit to the one with libm's
    tanh at every step, steps in contact, contact changes) over a torque sequence."""
    ref, same, nat = (single(monkeypatch, values, u) for u in (False, False, True))
    if same._link_friction is not None:
        libm_tanh(same._link_friction)
    dev, exact, touching, changes, last = {}, True, 0, 0, None
    for tau in surface_torques(ref, steps):
        r, s, n = (surface_signals(p.step(tau, DT), p) for p in (ref, same, nat))
        exact = exact and all(np.array_equal(n[g], s[g]) for g in n)
        assert n["contact"][0] == r["contact"][0]
        dev = worst(dev, n, r)
        touching += bool(r["contact"][0])
        changes += last is not None and last != r["contact"][0]
        last = r["contact"][0]
    return dev, exact, touching, changes


@pytest.mark.parametrize("damping", ["c650", "zeta0.5"])
@pytest.mark.parametrize("k", [1e6, 1e9])
def test_compliant_surface_equals_the_python_loop(monkeypatch, k, damping):
    """The contact made and broken (the flag the same at every step); 100 steps at 1e9 N/m
    (244 sub-steps each), 150 at 1e6."""
    values = {"plant.contact_model": "compliant", "plant.contact_stiffness": k}
    if damping != "c650":   # c = 2 zeta sqrt(k m_n), the reproduction's second damping law
        m_n = single(monkeypatch, values, False).normal_mass
        values["plant.contact_damping"] = float(f"{math.sqrt(k * m_n):.4g}")
    dev, exact, touching, changes = run_surface(monkeypatch, values, 100 if k > 1e8 else 150)
    assert exact
    assert touching >= 10 and changes >= 2
    assert all(dev[g] <= TOL.get(g, 0.0) for g in dev), dev


def test_tilted_surface_and_the_weld_equal_the_python_loop(monkeypatch):
    tilted = {"plant.contact_model": "compliant", "plant.surface_normal": [0.3, -0.2, 1.0]}
    for values in (tilted, {"plant.contact_model": "weld"}, {"plant.contact_model": "weld", "plant.friction": False}):
        dev, exact, touching, _ = run_surface(monkeypatch, values, 60)
        assert exact and touching > 10, values
        assert all(dev[g] <= TOL.get(g, 0.0) for g in dev), (values, dev)


def test_surface_state_round_trip_and_a_failed_step_leave_the_state(monkeypatch):
    plant = single(monkeypatch, {"plant.contact_model": "compliant", "plant.contact_stiffness": 1e7}, True)
    seq = surface_torques(plant, 40)
    for t in seq[:30]:
        plant.step(t, DT)
    state = plant.get_state()
    after = [surface_signals(plant.step(t, DT), plant) for t in seq[30:]]
    plant.set_state(state)
    again = [surface_signals(plant.step(t, DT), plant) for t in seq[30:]]
    assert all(np.array_equal(a[g], b[g]) for a, b in zip(after, again) for g in a)
    q, poses = plant.get_state()["q"], plant.link_poses_flat()
    with pytest.raises(PlantError, match="non-finite"):
        plant.step([1e300] * 6, DT)
    assert np.array_equal(plant.get_state()["q"], q) and plant.link_poses_flat() == poses
    assert plant.link_poses_flat() == plant.arm.link_pose_list(q)


def grasp_torques(plant, steps, seed):
    rng = np.random.default_rng(seed)
    tau0 = plant.tau_held
    return [tau0 + 2.0 * np.sin(0.05 * k + np.arange(12)) + 0.5 * rng.normal(size=12) for k in range(steps)]


def grasp_signals(plant):
    out, poses = plant.outputs_flat(), plant.link_poses_flat()
    return {"state": np.array(plant._q.tolist() + plant._v.tolist()),
            "wrench": np.array(out[12:18] + out[30:36]), "drift": np.array(out[49:]),
            "poses": np.array(poses[0] + poses[1])}


def run_grasp(monkeypatch, values, steps, seed):
    ref, nat = (dual(monkeypatch, values, u) for u in (False, True))
    start, dev = grasp_signals(ref), {}
    for tau in grasp_torques(ref, steps, seed):
        for p in (ref, nat):
            p.advance(tau[:6], tau[6:], DT)
        r, n = grasp_signals(ref), grasp_signals(nat)
        dev = worst(dev, n, r)
    assert deviation(r["wrench"], start["wrench"]) > 1.0    # the torques moved the scene
    for a, b in zip(ref.get_state()["spring"], nat.get_state()["spring"]):
        assert deviation(b, a) <= dev["wrench"]
    return dev


@pytest.mark.parametrize("constraint", ["free", "clamped"])
@pytest.mark.parametrize("k", [1e5, 1e8])
def test_compliant_grasp_within_rounding_of_the_python_loop(monkeypatch, k, constraint):
    """150 steps (5 sub-steps of 1 ms each) of a torque sequence: within the module docstring's
    tolerances."""
    values = {"plant.grasp_model": "compliant", "plant.grasp_stiffness": k,
              "plant.object_constraint": constraint}
    dev = run_grasp(monkeypatch, values, 150, 27)
    tol = {**SPRING_TOL, "wrench": max(1e-10, 1e-14 * k)}
    assert all(dev[g] <= tol[g] for g in tol), dev


def test_sensor_spring_alone_within_rounding_of_the_python_loop(monkeypatch):
    dev = run_grasp(monkeypatch, {"plant.sensor_stiffness": 1e7, "plant.object_constraint": "free"}, 100, 5)
    tol = {**SPRING_TOL, "wrench": 1e-14 * 1e7}
    assert all(dev[g] <= tol[g] for g in tol), dev


def test_grasp_drift_after_set_state_is_the_restored_q(monkeypatch):
    plant = dual(monkeypatch, {"plant.grasp_model": "compliant", "plant.grasp_stiffness": 1e5}, True)
    seq = grasp_torques(plant, 20, 3)
    state = plant.get_state()
    for t in seq:
        plant.advance(t[:6], t[6:], DT)
    moved = plant.outputs_flat()[49]
    plant.set_state(state)
    d0 = grasp_drift(plant._ids, plant.data, state["q"], plant._oMg_fixed)
    assert plant.outputs_flat()[49] == d0 != moved


def test_the_python_loop_runs_the_cases_native_does_not_cover(monkeypatch):
    from plant.dual_arm_object import DualArmObject, DualArmObjectParams
    from plant.surface_contact import SurfaceContact, SurfaceContactParams
    monkeypatch.setenv("RIFI_NATIVE", "1")
    for kw, covered in (({"contact_model": "weld"}, True), ({"contact_model": "compliant"}, True),
                        ({"contact_model": "point"}, False),
                        ({"contact_model": "compliant", "sensor_stiffness": 1e7}, False),
                        ({"contact_model": "weld", "sensor_stiffness": 1e7}, False),
                        ({"contact_model": "compliant", "joint_model": "flexible"}, False)):
        assert (SurfaceContact(SurfaceContactParams(**kw))._native is not None) == covered, kw
    for kw, covered in (({"grasp_model": "compliant"}, True), ({"sensor_stiffness": 1e6}, True),
                        ({"grasp_model": "compliant", "object_constraint": "clamped"}, True),
                        ({"grasp_model": "compliant", "sensor_stiffness": 1e6}, False),
                        ({"grasp_model": "compliant", "joint_model": "flexible"}, False)):
        assert (DualArmObject(DualArmObjectParams(**kw))._native is not None) == covered, kw
    monkeypatch.setenv("RIFI_NATIVE", "0")
    assert SurfaceContact(SurfaceContactParams(contact_model="compliant"))._native is None
