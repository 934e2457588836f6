"""The dual-arm plant's step with plant.native's compiled loop against its Python loop
(RIFI_NATIVE=0), in this process's CPU time, medians of 9 rounds:

* scenarios/dual_arm_motion.toml's plant (rigid joints, 2 sub-steps of 2.5 ms): us per macro
  step of advance + outputs_flat + link_poses_flat, what the FMU's doStep and its reads cost;
* scenarios/experimental_sets.toml [dual.set] (flexible joints, sub-step 5e-6 s, on its
  scenario dual_arm_step.toml): us per sub-step of advance + outputs_flat.

    .venv/bin/python benchmarks/bench_native.py    (after make build)
"""

import os
import statistics
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.cosim_measure import CLOCK  # noqa: E402

SET = tomllib.loads((ROOT / "scenarios" / "experimental_sets.toml").read_text())["dual"]["set"]


def plant(scenario, values, use_native):
    from cosim.scenario import Scenario
    from cosim.theory.linearise import adapter_values
    from fmus.dual_arm_object_plant import VARIABLES, params_from_values
    from plant.dual_arm_object import DualArmObject
    os.environ["RIFI_NATIVE"] = "1" if use_native else "0"
    sc = Scenario.load(ROOT / "scenarios" / f"{scenario}.toml").with_values(values)
    p = DualArmObject(params_from_values(adapter_values(sc, "plant", VARIABLES)))
    if use_native and p._native is None:
        sys.exit("plant.native is not built: make build")
    return p


def per_step(p, steps, poses=True, dt=0.005):
    """CPU us of one macro step (the static torques held), the state put back after."""
    tau = p.tau_held
    t1, t2 = tau[:6].tolist(), tau[6:].tolist()
    state = p.get_state()
    t = CLOCK()
    for _ in range(steps):
        p.advance(t1, t2, dt)
        p.outputs_flat()
        if poses:
            p.link_poses_flat()
    us = (CLOCK() - t) / steps * 1e6
    p.set_state(state)
    return us


def main(rounds=9):
    for use_native in (True, False):
        p = plant("dual_arm_motion", {}, use_native)
        per_step(p, 200)
        us = statistics.median(per_step(p, 3000) for _ in range(rounds))
        print(f"dual_arm_motion, {'native' if use_native else 'Python'}: {us:.1f} us a macro step "
              "(advance + outputs_flat + link_poses_flat, 2 sub-steps)")
    for use_native in (True, False):
        p = plant("dual_arm_step", SET, use_native)
        n = p.division(0.005)[1]
        per_step(p, 1, poses=False)
        us = statistics.median(per_step(p, 5, poses=False) / n for _ in range(rounds))
        print(f"[dual.set], {'native' if use_native else 'Python'}: {us:.2f} us a sub-step "
              f"({n} sub-steps of 5e-6 s a step)")


if __name__ == "__main__":
    main()
