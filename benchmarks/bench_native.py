"""The plants' steps with plant.native's compiled loops, and the controller's sample with
controllers.native's compiled law, against their Python code (RIFI_NATIVE=0), in this
process's CPU time, medians of 9 rounds:

* scenarios/dual_arm_motion.toml's two controllers during the motion: us per sample of both
  arms' ee_pose_list (the peer's share_ee_pose), evaluate_flat and commit, what the FMUs' reads
  and doSteps cost (the inputs of one sample of the closed loop, replayed);

* scenarios/dual_arm_motion.toml's plant (rigid joints, 2 sub-steps of 2.5 ms): us per macro
  step of advance + outputs_flat + link_poses_flat, what the FMU's doStep and its reads cost;
* scenarios/experimental_sets.toml [dual.set] (flexible joints, sub-step 5e-6 s, on its
  scenario dual_arm_step.toml): us per sub-step of advance + outputs_flat;
* scenarios/single_arm_step.toml's plant on the compliant surface at 1e9 and 1e6 N/m (its default
  sub-step, 244 and 8 a step), pushing 20 N into it: us per macro step of step +
  link_poses_flat, and per sub-step (costs: the step's cost beyond its sub-steps drops out);
* scenarios/dual_arm_step.toml's plant with the compliant grasp at 1e6 N/m, free rod (1 ms
  sub-steps, 5 a step): us per macro step of advance + outputs_flat + link_poses_flat, and per
  sub-step.

``--bisection`` also times `rifi reproduce`'s bisection of T1_kappa_k1e+09_c650
(cosim.reproduce.runner.run_bound, through the FMUs: build them first) in a fresh process, wall
time, native and then RIFI_NATIVE=0, one after the other.

    .venv/bin/python benchmarks/bench_native.py [--bisection]    (after make build)
"""

import os
import statistics
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.cosim_measure import CLOCK, machine_reference  # noqa: E402

SET = tomllib.loads((ROOT / "scenarios" / "experimental_sets.toml").read_text())["dual"]["set"]
SURFACE = {"plant.contact_model": "compliant"}
GRASP = {"plant.grasp_model": "compliant", "plant.grasp_stiffness": 1e6, "plant.object_constraint": "free"}
BISECTION = "T1_kappa_k1e+09_c650"


def plant(scenario, values, use_native):
    from cosim.scenario import Scenario
    from cosim.theory.linearise import adapter_values
    single = scenario.startswith("single")
    if single:
        from fmus.surface_contact_plant import VARIABLES, params_from_values
        from plant.surface_contact import SurfaceContact as Plant
    else:
        from fmus.dual_arm_object_plant import VARIABLES, params_from_values
        from plant.dual_arm_object import DualArmObject as Plant
    os.environ["RIFI_NATIVE"] = "1" if use_native else "0"
    sc = Scenario.load(ROOT / "scenarios" / f"{scenario}.toml").with_values(values)
    p = Plant(params_from_values(adapter_values(sc, "plant", VARIABLES)))
    if use_native and p._native is None:
        sys.exit("plant.native is not built: make build")
    return p


def controllers(use_native):
    """dual_arm_motion's two ArmControllers 100 samples into the motion, and the inputs the
    closed loop gave them there (cosim.theory.linearise_dual.DualLoop)."""
    from cosim.scenario import Scenario
    from cosim.theory.linearise_dual import _Q1, _Q2, _W1, _W2, DualLoop
    os.environ["RIFI_NATIVE"] = "1" if use_native else "0"
    loop = DualLoop(Scenario.load(ROOT / "scenarios" / "dual_arm_motion.toml"))
    if use_native and loop.ctrls[0]._fast is None:
        sys.exit("controllers.native is not built: make build")
    for _ in range(100):
        loop.apply_events()
        loop.sample()
        loop.advance()
    y = loop.plant.outputs_flat()
    own = [y[_Q1] + y[_W1], y[_Q2] + y[_W2]]
    inputs = [(own[i][:6], own[i][6:], own[1 - i][6:], own[1 - i][:6], loop.setpoint[i].tolist(),
               loop.xi[i].tolist()) for i in range(2)]
    return loop.ctrls, inputs


def per_sample(ctrls, inputs, samples):
    """CPU us of one sample of both controllers, each state put back after."""
    states = [c.get_state() for c in ctrls]
    t = CLOCK()
    for _ in range(samples):
        for i, c in enumerate(ctrls):
            q, w, pw, pq, sp, xi = inputs[i]
            pose = ctrls[1 - i].ee_pose_list(pq)
            c.evaluate_flat(q, w, pw, pose, list(sp), xi)
        for c in ctrls:
            c.commit()
    us = (CLOCK() - t) / samples * 1e6
    for c, s in zip(ctrls, states):
        c.set_state(s)
    return us


def per_step(p, steps, poses=True, dt=0.005):
    """CPU us of one macro step of the dual plant (the static torques held), the state put back
    after."""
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


def per_surface_step(p, tau, steps, dt=0.005):
    """CPU us of one macro step of the single-arm plant (step + link_poses_flat, tau held),
    the state put back after."""
    state = p.get_state()
    t = CLOCK()
    for _ in range(steps):
        p.step(tau, dt)
        p.link_poses_flat()
    us = (CLOCK() - t) / steps * 1e6
    p.set_state(state)
    return us


def push_torque(p, force=20.0):
    """g(q0) + J_v^T f, f = force N along -n: the tool held pressing into the surface."""
    import numpy as np
    q0 = np.array(p.params.q0)
    return p.arm.gravity(q0) + p.arm.jacobian(q0)[:3].T @ (-force * p.normal)


def bisection(key=BISECTION):
    """Wall seconds of run_bound(key) into a temp dir in a fresh process: native, then Python."""
    script = ("import tempfile\nfrom cosim.reproduce import experiments, runner\n"
              f"case = next(c for c in experiments.bound_cases() if c.key == {key!r})\n"
              "with tempfile.TemporaryDirectory() as d:\n"
              "    rec = runner.run_bound(case, d)\n"
              "print(rec['simulated']['bound'], rec['simulated']['n_runs'])\n")
    for use_native in (True, False):
        env = {**os.environ, "RIFI_NATIVE": "1" if use_native else "0"}
        t = time.perf_counter()
        run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if run.returncode != 0:
            sys.exit(run.stderr[-2000:])
        bound, n_runs = run.stdout.split()[-2:]
        print(f"bisection {key}, {'native' if use_native else 'Python'}: {wall:.1f} s wall "
              f"(bound {bound}, {n_runs} runs)")


def main(rounds=9):
    ref = statistics.median(machine_reference() for _ in range(rounds))
    print(f"reference workload (benchmarks/cosim_measure.py): {ref * 1e3:.3f} ms; each figure is "
          "printed native beside Python, measured in this run")
    for use_native in (True, False):
        ctrls, inputs = controllers(use_native)
        per_sample(ctrls, inputs, 200)
        us = statistics.median(per_sample(ctrls, inputs, 3000) for _ in range(rounds))
        print(f"dual_arm_motion controllers, {'native' if use_native else 'Python'}: {us:.1f} us a "
              "sample of both (ee_pose_list + evaluate_flat + commit)")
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
    for k, steps in ((1e9, 20), (1e6, 500)):
        for use_native in (True, False):
            p = plant("single_arm_step", {**SURFACE, "plant.contact_stiffness": k}, use_native)
            tau = push_torque(p)
            for _ in range(100):    # into contact, at rest on the surface: the state measured from
                p.step(tau, 0.005)
            us, sub, n = costs(p, lambda dt, m: per_surface_step(p, tau, m, dt), steps, rounds)
            print(f"single arm, compliant {k:.0e} N/m, {'native' if use_native else 'Python'}: "
                  f"{us:.1f} us a macro step (step + link_poses_flat, {n} sub-steps of "
                  f"{p.substep * 1e6:.1f} us), {sub:.2f} us a sub-step (in contact: "
                  f"{p.outputs().in_contact})")
    for use_native in (True, False):
        p = plant("dual_arm_step", GRASP, use_native)
        per_step(p, 200)
        us, sub, n = costs(p, lambda dt, m: per_step(p, m, dt=dt), 1000, rounds)
        print(f"dual arm, compliant grasp 1e+06 N/m, {'native' if use_native else 'Python'}: "
              f"{us:.1f} us a macro step (advance + outputs_flat + link_poses_flat, {n} sub-steps "
              f"of 1 ms), {sub:.2f} us a sub-step")


def costs(p, step, steps, rounds, dt=0.005):
    """(us a macro step of dt, us a sub-step, sub-steps a step): the sub-step's cost is the
    difference to a step 10 times as long over the sub-steps it adds (what a step costs
    beyond its sub-steps, the outputs and the call, drops out)."""
    n, n10 = p.division(dt)[1], p.division(10 * dt)[1]
    us = statistics.median(step(dt, steps) for _ in range(rounds))
    us10 = statistics.median(step(10 * dt, max(1, steps // 10)) for _ in range(rounds))
    return us, (us10 - us) / (n10 - n), n

if __name__ == "__main__":
    main()
    if "--bisection" in sys.argv:
        bisection()
