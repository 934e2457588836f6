"""rifi theory on a compliant single-arm scenario: the compliant loop, not the rigid Theorem 1,
and its bound agrees with a bisection on the built FMUs (issue 16, item 1)."""

import pytest

from cosim.bound import BoundSpec, find_bound
from cosim.experiments import SCENARIOS
from cosim.scenario import Scenario
from cosim.theory import compliant_prediction, format_text, predict

SINGLE = SCENARIOS / "single_arm_step.toml"
ROW = {"plant.contact_model": "compliant", "plant.contact_stiffness": 1e5, "plant.contact_damping": 650.0}


def _sc(values=ROW):
    return Scenario.load(SINGLE).with_values(values)


def test_compliant_scenario_gets_the_compliant_model():
    rec = predict(_sc())
    assert rec["model"] == "compliant-linearised"
    for key in ("spectral_radius", "stable", "kappa_bound", "available", "theorem"):
        assert key in rec
    assert abs(rec["kappa_bound"] / rec["kappa_bound_rigid"] - 1.0) > 0.3   # not Theorem 1's 0.5
    assert rec["bound"] == {"form": "kappa", "kappa": rec["kappa_bound"]}
    text = format_text(rec)
    assert "(rigid)" not in text and "compliant-linearised" in text
    weld = predict(Scenario.load(SINGLE))
    assert weld["model"] == "rigid" and weld["kappa_bound"] == pytest.approx(0.5)


def test_prediction_agrees_with_a_bisection_on_the_fmus():
    """k = 1e5 N/m, c = 650 N s/m: the improved prediction lies inside the FMUs' bracket (2 %
    bisection, widened by the 2 % the criterion allows); the zero-order-hold model does not."""
    rec = predict(_sc())
    spec = BoundSpec(str(SINGLE), ("arm1.kappa",), 0.22, 0.34, overrides={**ROW, "arm1.impedance_form": "kappa"},
                     rtol=0.02)
    res = find_bound(spec)
    assert res.converged
    assert 0.98 * res.lo <= rec["kappa_bound"] <= 1.02 * res.hi, (rec["kappa_bound"], res.lo, res.hi)
    old = compliant_prediction(_sc())["bound_zoh"]      # plant discretised exactly, sensor at t_k
    assert not (0.98 * res.lo <= old <= 1.02 * res.hi), (old, res.lo, res.hi)
