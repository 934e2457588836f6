"""Branching from a saved FMU state (cosim/sim/branch.py): value for value a run from t = 0."""

import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.sim.branch import run_branches, variant  # noqa: E402
from cosim.sim.master import run  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402


pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


def _messages(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


@pytest.mark.parametrize("name, at, key, values", [
    ("single_arm_step.toml", 0.3, "arm1.kappa", [0.3, 0.9, 2.0]),      # after the force step
    ("dual_arm_step_delay.toml", 0.2, "arm1.kappa", [0.8, 1.5]),        # a CommsDelay's buffer
    ("dual_arm_motion.toml", 0.6, "arm1.xi", [[5.0, 0, 0, 0, 0, 0], [10.0, 0, 0, 0, 0, 0]]),
])
def test_branches_equal_runs_from_t0(tmp_path, name, at, key, values):
    sc = Scenario.load(ROOT / "scenarios" / name).with_values({"stop_time": 0.6 + at})
    variants = [{key: v} for v in values]
    outs = [tmp_path / f"b{i}.mcap" for i in range(len(values))]
    got = run_branches(sc, at, variants, outs)
    for i, (v, r) in enumerate(zip(variants, got)):
        ref = run(variant(sc, at, v), tmp_path / f"r{i}.mcap")
        assert r.status == ref.status and r.message == ref.message, (r.message, ref.message)
        assert r.t_end == ref.t_end and r.points == ref.points
        np.testing.assert_array_equal(r.time, ref.time)
        for g in ref.signals:                      # value for value, NaN where NaN
            np.testing.assert_array_equal(r.signals[g], ref.signals[g], err_msg=g)
        assert r.events == ref.events
        assert _messages(outs[i]) == _messages(tmp_path / f"r{i}.mcap")
    # the variants did differ after the branch
    g = "arm1.tau"
    assert not np.array_equal(got[0].signals[g], got[-1].signals[g])


def test_a_prefix_that_diverges_runs_each_variant_from_t0():
    sc = Scenario.load(ROOT / "scenarios" / "single_arm_step.toml").with_values(
        {"stop_time": 1.5, "arm1.kappa": 0.3})                   # diverges before t = 1.2
    got = run_branches(sc, 1.2, [{"arm1.kappa": 2.0}])
    ref = run(variant(sc, 1.2, {"arm1.kappa": 2.0}))
    assert got[0].status == ref.status == "diverged" and got[0].message == ref.message
