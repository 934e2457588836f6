"""The exact linearisation of one macro step of the simulated single-arm loop (cosim.theory.linearise)."""

import numpy as np
import pytest

from cosim.theory import linearise as L
from cosim.theory.loops import bracket_radii, build_loop, radius_bound  # noqa: F401
from cosim.reproduce.experiments import SCENARIOS
from cosim.scenario import Scenario
from cosim.theory.predict import predict

ROW = {"plant.contact_model": "compliant", "plant.contact_stiffness": 1e6, "plant.contact_damping": 650.0}


@pytest.fixture(scope="module")
def loop():
    return build_loop(Scenario.load(SCENARIOS / "single_arm_step.toml").with_values(ROW))


def test_operating_point_is_a_fixed_point_and_steps_agree(loop):
    loop.set_impedance(kappa=3.0)
    lin = L.linearise(loop)
    r = loop.F(lin.x) - lin.x
    assert np.max(np.abs(r) / loop.scales()) < 1e-8
    assert abs(lin.x[14] + 20.0) < 1.0                       # pushing ~20 N on the surface
    assert lin.agreement < 1e-4                              # two step sizes agree
    assert lin.radius < 1.0


def test_radius_crosses_one_at_the_simulated_bound(loop):
    """Simulated bound at this row: bracket [2.65, 2.70] (bisection on the FMUs, rtol 2 %, make
    run). The exact linearisation crosses at 2.761, 2.2 % above the bracket: this is the steepest
    stretch of the bound against stiffness (d kappa*/d ln k = 4.2 at 1e6 N/m, c = 650 N s/m,
    cosim.reproduce.curves), where 1.3 % in the contact's effective stiffness moves kappa* by 2 %.
    So: stable 3 % above the bracket, unstable 1 % below it (bracket_radii, the check `rifi
    reproduce` makes of a stored bound); a bracket wholly on the stable side does not hold."""
    sc = Scenario.load(SCENARIOS / "single_arm_step.toml").with_values(ROW)
    r = bracket_radii(sc, 2.65 * 0.99, 2.70 * 1.03, loop=loop)
    assert r["holds"] and r["radius_lo"] >= 1.0 > r["radius_hi"], r
    above = bracket_radii(sc, 2.70 * 1.03, 3.0, loop=loop, delta=r["fd_step"])
    assert not above["holds"] and above["radius_lo"] < 1.0, above


def test_exact_and_improved_analytic_radius_agree(loop):
    sc = Scenario.load(SCENARIOS / "single_arm_step.toml").with_values({**ROW, "arm1.kappa": 2.0})
    loop.set_impedance(kappa=2.0)
    exact = L.linearise(loop).radius
    assert predict(sc).spectral_radius == pytest.approx(exact, rel=2e-3)


# --- flexible joints (plant.joint_model = "flexible"): motor theta, w are states -------------------
FLEX_SUBSTEP = 5e-4   # explicit: the default resolves the joint modes (~1e-5 s), too slow for a test


def test_flexible_joints_tend_to_the_rigid_radius():
    """Joints of 1e7 N m/rad with dampers at damping ratio 0.1 (D ~ sqrt(K B), the rigid limit of
    plant.flexible_joints): the spectral radius is the rigid plant's within 0.2 % (measured
    0.08 %; 4.6 % at 1e5 N m/rad), at the same sub-step."""
    from plant.puma560 import ARMATURE
    row = {**ROW, "arm1.kappa": 3.0, "plant.substep": FLEX_SUBSTEP}
    sc = Scenario.load(SCENARIOS / "single_arm_step.toml").with_values(row)
    rigid = L.linearise(build_loop(sc), delta=1e-8).radius
    K = 1e7
    flex = sc.with_values({"plant.joint_model": "flexible", "plant.joint_stiffness": [K] * 6,
                           "plant.joint_damping": [0.2 * np.sqrt(K * b) for b in ARMATURE]})
    loop = build_loop(flex)
    names = [g[0] for g in loop.groups()]
    assert "theta" in names and "w" in names
    assert L.linearise(loop, delta=1e-8).radius == pytest.approx(rigid, rel=2e-3)


@pytest.mark.parametrize("scenario, values", [
    ("single_arm_step.toml", ROW),
    ("single_arm_step_delay.toml", {}),
    ("dual_arm_step.toml", {"plant.grasp_model": "compliant", "plant.grasp_stiffness": 1e6}),
    ("dual_arm_step_delay.toml", {})])
def test_the_chain_rule_jacobian_is_the_direct_one(scenario, values):
    """jacobian() takes the controllers' history columns by the chain rule through the torques;
    jacobian_direct() steps the whole loop for every column. At the fixed point the two differ
    by no more than the direct differences at delta and 2 delta differ from each other (their
    own accuracy: measured 4e-13 to 3e-5 against 6e-9 to 2e-5; the dual set's flexible joints
    1.5e-5 against 1.8e-5), and the spectral radii agree to 1e-5."""
    loop = build_loop(Scenario.load(SCENARIOS / scenario).with_values(values))
    x, _ = L.operating_point(loop, loop.pack(), None, 1e-8)
    A, B, C = L.jacobian(loop, x, 1e-8), L.jacobian_direct(loop, x, 1e-8), L.jacobian_direct(loop, x, 2e-8)
    assert L.relative_difference(A, B) <= 2.0 * L.relative_difference(B, C) + 1e-11
    r = [np.abs(np.linalg.eigvals(M)).max() for M in (A, B)]
    assert abs(r[0] - r[1]) <= 1e-5 * r[1]
    assert np.isfinite(A).all() and A.shape == (x.size, x.size)
