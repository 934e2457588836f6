"""Bisection, the stability criterion and the metrics; then bounds on the built FMUs.

The pure tests drive the criterion with the sampled force loop of Theorem 1 itself,
f_{k+1} = Phi f_k + Gamma f_d (eq. 28) with Phi = (1 - 1/kappa) I in the kappa form,
whose bound is kappa* = 0.5 and whose decay per sample is |1 - 1/kappa|.
"""
import math

import numpy as np
import pytest

from cosim.studies.bound import BoundError, bisect
from cosim.review.metrics import (StabilityCriterion, assess_stability, half_cycle_peaks, step_metrics,
                           tracking_metrics)

H = 0.005  # s, the paper's sample period


def eq28_step_response(kappa, f_d=-20.0, t_step=0.05, t_end=2.05):
    """Force error of the rigid single-arm loop, eq. 28 in the kappa form (scalar z axis)."""
    n = int(round(t_end / H)) + 1
    t = H * np.arange(n)
    f = np.zeros(n)
    fd = np.where(t >= t_step - 1e-12, f_d, 0.0)
    phi = 1.0 - 1.0 / kappa  # eq. 28: Phi = I - J^-T Dbar J^-1 M^-1 = (1 - 1/kappa) I
    for k in range(n - 1):
        f[k + 1] = phi * f[k] + (1.0 - phi) * fd[k]  # eq. 28, Gamma = I - Phi
        if abs(f[k + 1]) > 1e6:
            f[k + 1:] = np.nan
            return t, np.column_stack([np.zeros((n, 2)), f - fd, np.zeros((n, 3))]), "diverged"
    err = np.zeros((n, 6))
    err[:, 2] = f - fd
    return t, err, "completed"


def test_criterion_on_eq28():
    crit = StabilityCriterion()
    for kappa, expect in ((0.45, False), (0.49, False), (0.51, True), (0.9, True), (2.0, True)):
        t, e, status = eq28_step_response(kappa)
        v = assess_stability(t, e, 0.05, status, crit)
        assert v.stable is expect, (kappa, v)


def test_criterion_divergence_and_limit_cycle():
    t = H * np.arange(200)
    e = np.zeros((200, 6))
    e[:, 2] = np.where(t >= 0.1, 20 * np.sign(np.sin(2 * np.pi * 10 * t)), 0)  # bouncing
    assert not assess_stability(t, e, 0.1).stable
    assert not assess_stability(t, np.zeros((200, 6)), 0.1, status="diverged at 0.3 s").stable
    with pytest.raises(ValueError, match="too short"):
        assess_stability(t[:30], e[:30], 0.1)


def test_criterion_catches_weakly_excited_growth_and_lost_contact():
    # A mode seeded at 1e-6 of the step grows by 1.02 per sample (|lambda| > 1, Theorem 1
    # violated) while the excited mode decays: the end windows see it growing.
    t = H * np.arange(400)
    k = np.maximum(0, np.round((t - 0.1) / H))
    e = np.zeros((400, 6))
    e[:, 2] = np.where(t >= 0.1, -20 * 0.5 ** k, 0)
    e[:, 0] = np.where(t >= 0.1, 2e-5 * 1.02 ** k * (-1) ** k, 0)
    v = assess_stability(t, e, 0.1)
    assert not v.stable and v.reason == "grows at the end"
    # the tip left the surface: the error stays at -f_d, nothing oscillates
    e = np.zeros((400, 6))
    e[:, 2] = np.where(t >= 0.1, 20.0 - 20.0 * 0.5 ** k, 0)
    contact = t < 0.3
    assert assess_stability(t, e, 0.1).stable  # a steady offset alone is allowed (K dx)
    v = assess_stability(t, e, 0.1, in_contact=contact)
    assert not v.stable and v.reason.startswith("contact lost")


def test_criterion_ignores_constant_offset():
    # A compliant contact leaves e -> K dx != 0 (proof of Theorem 1); that is not "not decayed".
    t = H * np.arange(200)
    e = np.zeros((200, 6))
    e[:, 2] = np.where(t >= 0.1, 3.0 - 20.0 * np.exp(-(t - 0.1) / 0.05), 0)
    assert assess_stability(t, e, 0.1).stable


def test_bisection_finds_theorem1_bound():
    res = bisect(lambda k: assess_stability(*eq28_step_response(k)[:2], 0.05,
                                            eq28_step_response(k)[2]), 0.3, 1.2, rtol=0.005)
    assert res.converged and res.stable_side == "above"
    assert abs(res.bound - 0.5) / 0.5 < 0.02
    assert res.lo <= res.bound <= res.hi and res.hi - res.lo <= 0.005 * res.bound
    assert len(res.runs) <= 12


def test_bisection_semantics():
    res = bisect(lambda v: v < 3.0, 1.0, 10.0, rtol=1e-3)  # an upper bound
    assert res.stable_side == "below" and abs(res.bound - 3.0) < 5e-3
    g = bisect(lambda k: k > 2.0e7, 1e5, 1e9, rtol=0.01, geometric=True)
    assert abs(g.bound / 2.0e7 - 1) < 0.01
    with pytest.raises(BoundError, match="does not bracket"):
        bisect(lambda v: True, 0.1, 1.0)
    with pytest.raises(BoundError, match="lo < hi"):
        bisect(lambda v: True, 1.0, 0.1)
    capped = bisect(lambda v: v > 0.5, 0.0, 1.0, rtol=1e-9, max_runs=5)
    assert not capped.converged and len(capped.runs) == 5


def test_step_metrics_match_eq28():
    for kappa in (0.6, 0.9):
        t, e, _ = eq28_step_response(kappa)
        y = -(e[:, 2] + np.where(t >= 0.05 - 1e-12, -20.0, 0.0))  # force along -z
        m = step_metrics(t, y, 0.05)
        lam = abs(1 - 1 / kappa)  # eigenvalue of Phi, eq. 28
        assert m.overshoot == pytest.approx(lam, rel=1e-6)
        assert m.decay_ratio == pytest.approx(lam, rel=1e-6)
        n_settle = math.ceil(math.log(0.05) / math.log(lam))  # first k with lam^k <= 5 %
        assert m.settling_time == pytest.approx(n_settle * H, abs=1e-9)
    t, e, _ = eq28_step_response(2.0)  # Phi = +0.5: monotone, no oscillation
    y = -(e[:, 2] + np.where(t >= 0.05 - 1e-12, -20.0, 0.0))
    m = step_metrics(t, y, 0.05)
    assert m.overshoot == 0 and m.decay_ratio == 0
    assert half_cycle_peaks([1, 2, -1, -3, 0.001, 2], 0.01) == [2, 3, 2]


def test_tracking_metrics():
    t = np.linspace(0, 1, 11)
    pe = np.zeros((11, 3)); pe[4] = [3e-4, 4e-4, 0]
    oe = np.full(11, 0.001)
    xd = np.zeros((11, 6)); xd[:, 0] = 20
    xm = xd.copy(); xm[5, 0] = 23; xm[6, 1] = -2
    m = tracking_metrics(t, pe, oe, xm, xd)
    assert m.max_position_error == pytest.approx(5e-4)
    assert m.force_band == pytest.approx((-0.1, 0.15)) and m.reference_force == 20
    assert all(m.meets_claims.values())
    m0 = tracking_metrics(t, pe, oe, xm - xd, 0 * xd)  # xi = 0: reference 20 N
    assert m0.reference_force == 20


def test_bisection_expands_bracket():
    res = bisect(lambda v: v > 0.1, 0.3, 1.0, rtol=0.01, expand=3)
    assert abs(res.bound - 0.1) < 0.002 and res.runs[2].value == pytest.approx(0.15)
    res = bisect(lambda v: v > 3.0, 0.3, 1.0, rtol=0.01, expand=3)
    assert abs(res.bound - 3.0) < 0.03


# --------------------------------------------------------------------------- on the built FMUs

from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FMUS = ROOT / "fmus" / "dist"
needs_fmus = pytest.mark.skipif(
    not all((FMUS / f"{m}.fmu").is_file() for m in ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant")),
    reason="built FMUs missing: run `rifi build` (make test builds them)")


def _rigid_spec(theorem):
    from cosim.studies.bound import BoundSpec
    if theorem == 1:
        return BoundSpec(str(ROOT / "scenarios" / "single_arm_step.toml"), ("arm1.kappa",), 0.3, 1.2,
                         overrides={"plant.contact_model": "weld", "arm1.impedance_form": "kappa"},
                         horizon=1.0, rtol=0.01)
    return BoundSpec(str(ROOT / "scenarios" / "dual_arm_step.toml"), ("arm1.kappa", "arm2.kappa"), 0.3, 1.2,
                     overrides={"plant.grasp_model": "rigid", "plant.object_constraint": "clamped",
                                "arm1.impedance_form": "kappa", "arm2.impedance_form": "kappa"},
                     horizon=1.0, rtol=0.01)


@needs_fmus
@pytest.mark.parametrize("theorem", [1, 2])
def test_rigid_kappa_bound_matches_theorem(theorem):
    """Bisection on the FMUs (weld / rigid grasp of a clamped rod) finds kappa* of Theorems 1
    and 2 (stability.kappa_bound = 0.5, eqs. 28 and 37) within 2 %."""
    from controllers.rigid_theory import kappa_bound
    from cosim.studies.bound import find_bound
    res = find_bound(_rigid_spec(theorem))
    assert res.converged and res.stable_side == "above"
    assert abs(res.bound - kappa_bound(0)) / kappa_bound(0) < 0.02, res.as_dict()
    assert not res.runs[0].stable and res.runs[1].stable  # 0.3 unstable, 1.2 stable


@needs_fmus
def test_bound_cli_json_and_exit_codes(capsys):
    from cosim.cli import main
    args = ["bound", str(ROOT / "scenarios" / "single_arm_step.toml"), "--param", "arm1.kappa",
            "--lo", "0.3", "--hi", "1.2", "--rtol", "0.05", "--horizon", "0.6", "--json", "--quiet"]
    assert main(args) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["bracket"][0] <= d["bound"] <= d["bracket"][1]
    assert d["n_runs"] == len(d["runs"]) and abs(d["bound"] - 0.5) < 0.05
    assert d["command"].startswith("rifi bound")
    # bad input: unknown variable -> 2; lo >= hi -> 2; a bracket that does not bracket -> 1
    assert main(args[:3] + ["arm1.nosuch"] + args[4:]) == 2
    assert "arm1.nosuch" in capsys.readouterr().err
    assert main(args[:5] + ["1.5"] + args[6:]) == 2
    assert main(args[:5] + ["0.8"] + args[6:]) == 1
    assert "does not bracket" in capsys.readouterr().err


@needs_fmus
def test_bound_on_every_executor_gives_the_same_bound(capsys):
    """`rifi bound` takes the executor options of `rifi sweep` (cosim/studies/executor.py): the two
    bracket ends probed on local processes or a Dask LocalCluster, the same runs as in one
    process (the bisection is deterministic)."""
    import json
    from cosim.cli import main
    args = ["bound", str(ROOT / "scenarios" / "single_arm_step.toml"), "--param", "arm1.kappa",
            "--lo", "0.3", "--hi", "1.2", "--rtol", "0.1", "--horizon", "0.5", "--json",
            "--quiet"]
    got = {}
    for ex in (["--jobs", "1"], ["--jobs", "2"], ["--dask", "local:2"]):
        assert main(args + ex) == 0, ex
        d = json.loads(capsys.readouterr().out)
        got[ex[1]] = (d["bound"], [(r["value"], r["stable"]) for r in d["runs"]])
    assert got["1"] == got["2"] == got["local:2"]
    assert main(args + ["--dask", "tcp://127.0.0.1:1"]) == 2     # no scheduler there
    assert "127.0.0.1:1" in capsys.readouterr().err


def test_expand_is_a_bound_option():
    """A row that widened its bracket prints --expand, and `rifi bound` parses it back to the same spec."""
    import argparse
    import shlex

    from cosim.studies.bound import BoundSpec, add_arguments, spec_from_args
    spec = BoundSpec(str(ROOT / "scenarios" / "single_arm_step.toml"), ("arm1.m_trans", "arm1.m_rot"), 0.5, 1.0,
                     ray=(36.0, 1.3), overrides={"plant.contact_model": "point"}, rtol=0.02, expand=2)
    cmd = spec.command()
    assert "--expand 2" in cmd and "--rtol 0.02" in cmd
    back = spec_from_args(add_arguments(argparse.ArgumentParser()).parse_args(shlex.split(cmd)[2:]))
    from dataclasses import replace
    assert Path(back.scenario).resolve() == Path(spec.scenario).resolve()
    assert replace(back, scenario=spec.scenario) == spec
    with pytest.raises(BoundError, match="--expand"):
        BoundSpec(spec.scenario, spec.params, 0.5, 1.0, expand=-1)
