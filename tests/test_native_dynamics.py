"""plant.native (the rigid grasp's sub-step loop compiled against Pinocchio's templates) against
the Python loop of plant.dual_arm_object it replaces (the single arm's loops and the grasp
springs: tests/test_native_contact.py).

Where the two loops make the same IEEE operations they agree to the bit, and that is tested
with ==: the rigid joints without friction (constraintDynamics, integrate and the products
compiled from the same templates, no fused multiply-add on either side), the rigid joints with
friction against the Python loop with libm's tanh (the native loop's), and the link poses at
any q. The one function that rounds differently is np.tanh (numpy's SIMD kernel on this CPU:
1-3 ulp from libm's in a third of the arguments); in the flexible-joint scheme also OpenBLAS's
matrix-vector products and LAPACK's inverse against Eigen's.

Tolerances against the Python loop as it is, |x - x_ref| / max(1, |x_ref|) (absolute for
values up to 1, relative above), measured on 5 torque sequences (2026-12-24, AMD EPYC with
AVX-512):

* q, v, the motors, the link poses, the drift: 1e-12 (measured <= 8e-14);
* the wrenches: 1e-10 (measured <= 1.9e-11 with the rigid joints, 1.1e-12 with the dual set): a
  rounding-level change dv of a velocity is a change of the constraint force of about
  m Kd dv, Kd = 2 omega_b = 0.4 / h = 160 1/s (the Baumgarte corrector), and of 1e-12 N over a
  second of motion;
* flexible joints at their default sub-step, driven open loop: the plant amplifies rounding
  itself to ~1e-7 in a second (the stiff joint springs turn 5e-12 rad into 2e-7 N m), so the
  bound is the project's round-off floor (tests/test_reference_trajectories.py): 10 times the
  deviation of the Python loop against itself with one torque moved by one ulp at every step
  (measured: 0.1-1.2 times that floor).
"""

import math
import os
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from plant import native
from plant.dual_arm_object import DualArmObject, DualArmObjectParams
from plant.errors import PlantError
from plant.poses import frame_pose_list

ROOT = Path(__file__).resolve().parent.parent
SET = tomllib.loads((ROOT / "scenarios" / "experimental_sets.toml").read_text())["dual"]["set"]
DT = 0.005
TOL = {"state": 1e-12, "poses": 1e-12, "drift": 1e-12, "wrench": 1e-10}
FLOOR_FACTOR = 10.0


pytestmark = pytest.mark.usefixtures("native_built")


def make(monkeypatch, scenario, values, use_native):
    from cosim.scenario import Scenario
    from cosim.theory.linearise import adapter_values
    from fmus.dual_arm_object_plant import VARIABLES, params_from_values
    monkeypatch.setenv("RIFI_NATIVE", "1" if use_native else "0")
    sc = Scenario.load(ROOT / "scenarios" / f"{scenario}.toml").with_values(values)
    plant = DualArmObject(params_from_values(adapter_values(sc, "plant", VARIABLES)))
    assert (plant._native is not None) == use_native
    return plant


def libm_tanh(plant):
    """The Python loop's link friction with libm's tanh (math.tanh), the native loop's: the
    operations of Friction.subtract_from otherwise, in its order."""
    fr = plant._lfric

    def subtract_from(tau, qd, out):
        w = np.array([math.tanh(x) for x in (qd * fr._inv_v0).tolist()])
        return np.subtract(tau, (fr.visc * qd + fr.mid * w) + fr.half * np.abs(w), out=out)
    fr.subtract_from = subtract_from
    return plant


def torques(plant, steps, seed=27):
    """A torque sequence about the static torques: slow sines on every joint plus noise."""
    rng = np.random.default_rng(seed)
    tau0 = plant.tau_held
    return [tau0 + 5.0 * np.sin(0.05 * k + np.arange(12)) + 0.5 * rng.normal(size=12)
            for k in range(steps)]


def signals(plant):
    """What is compared, by group: q, v and the motors (flexible), the wrenches, the drift, the
    98 link-pose values (the rest of outputs_flat is q, v, the rod's pose and twist)."""
    fx = plant._flex
    motors = [] if fx is None else fx.theta.tolist() + fx.w.tolist()
    out, poses = plant.outputs_flat(), plant.link_poses_flat()
    return {"state": np.array(plant._q.tolist() + plant._v.tolist() + motors + out[:12] + out[18:30]
                              + out[36:49]),
            "wrench": np.array(out[12:18] + out[30:36]), "drift": np.array(out[49:]),
            "poses": np.array(poses[0] + poses[1])}


def deviation(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def run(plants, seq):
    """Step every plant through seq; each step, the signals of every plant."""
    for tau in seq:
        for p in plants:
            p.advance(tau[:6], tau[6:], DT)
        yield [signals(p) for p in plants]


def equal(a, b):
    return all(np.array_equal(a[g], b[g]) for g in a)


def worst(dev, a, b):
    """dev with each group's deviation of a from b taken in (a new dict)."""
    return {g: max(dev.get(g, 0.0), deviation(a[g], b[g])) for g in a}


def within(dev, floor=None):
    return all(dev[g] <= max(TOL[g], FLOOR_FACTOR * (floor or {}).get(g, 0.0)) for g in TOL)


@pytest.mark.parametrize("constraint", ["free", "clamped"])
@pytest.mark.parametrize("friction", [True, False])
def test_rigid_joints_motion_scene_equals_the_python_loop(monkeypatch, constraint, friction):
    """scenarios/dual_arm_motion.toml's plant (2 sub-steps of 2.5 ms a step), 200 steps: equal to
    the bit to the Python loop (with libm's tanh when there is friction), within TOL of it as
    it is."""
    values = {"plant.object_constraint": constraint, "plant.friction": friction}
    ref, same, nat = (make(monkeypatch, "dual_arm_motion", values, u) for u in (False, False, True))
    if friction:
        libm_tanh(same)
    start = signals(ref)
    dev, exact, exact_same = {}, True, True
    for r, s, n in run([ref, same, nat], torques(ref, 200)):
        exact, exact_same = exact and equal(n, r), exact_same and equal(n, s)
        dev = worst(dev, n, r)
    assert deviation(r["wrench"], start["wrench"]) > 1.0    # the torques moved the scene
    assert exact_same
    assert exact or friction
    assert within(dev), dev


@pytest.mark.parametrize("constraint", ["free", "clamped"])
@pytest.mark.parametrize("friction", [True, False])
def test_flexible_joints_dual_set_equals_the_python_loop(monkeypatch, constraint, friction):
    """experimental_sets.toml [dual.set] (flexible joints 100 x, sub-step 5e-6 s: 1000 sub-steps a
    step) on its scenario, 3 steps."""
    values = {**SET, "plant.object_constraint": constraint, "plant.friction": friction}
    ref, nat = (make(monkeypatch, "dual_arm_step", values, u) for u in (False, True))
    start, dev = signals(ref), {}
    for r, n in run([ref, nat], torques(ref, 3)):
        dev = worst(dev, n, r)
    assert deviation(r["state"], start["state"]) > 1e-6
    assert within(dev), dev


def test_flexible_joints_default_substep_within_the_round_off_floor(monkeypatch):
    """Flexible joints at their default sub-step on the motion scene, 60 steps (module docstring:
    the open loop amplifies rounding itself): within 10 times the Python loop's deviation from
    itself with one torque one ulp off at every step."""
    values = {"plant.joint_model": "flexible"}
    ref, nat = (make(monkeypatch, "dual_arm_motion", values, u) for u in (False, True))
    ref2, ulp = (make(monkeypatch, "dual_arm_motion", values, False) for _ in range(2))
    seq = torques(ref, 60)
    moved = [t.copy() for t in seq]
    for k, t in enumerate(moved):
        t[k % 12] = np.nextafter(t[k % 12], np.inf)
    dev, floor = {}, {}
    for (r, n), tau, t in zip(run([ref, nat], seq), seq, moved):
        dev = worst(dev, n, r)
        ref2.advance(tau[:6], tau[6:], DT)
        ulp.advance(t[:6], t[6:], DT)
        floor = worst(floor, signals(ulp), signals(ref2))
    assert within(dev, floor), (dev, floor)


def test_link_poses_are_frame_pose_list_to_the_bit(monkeypatch):
    """At any q (random ones, a quaternion sign flipped or not) the native poses are the Python
    ones exactly: forwardKinematics, oMi * placement and Eigen's quaternion on both sides."""
    import pinocchio as pin
    plant = make(monkeypatch, "dual_arm_motion", {}, True)
    for _ in range(20):
        q = pin.randomConfiguration(plant.model, -np.pi * np.ones(plant.nq), np.pi * np.ones(plant.nq))
        plant.set_state({**plant.get_state(), "q": q})
        got = plant.link_poses_flat()
        assert got[0] + got[1] == frame_pose_list(plant.model, plant.data, q, plant._pose_frames)


def test_state_round_trip_and_a_failed_step_leave_the_state(monkeypatch):
    plant = make(monkeypatch, "dual_arm_motion", {"plant.joint_model": "flexible"}, True)
    seq = torques(plant, 6)
    for t in seq[:3]:
        plant.advance(t[:6], t[6:], DT)
    state = plant.get_state()
    for t in seq[3:]:
        plant.advance(t[:6], t[6:], DT)
    after = (signals(plant), plant.get_state())
    plant.set_state(state)
    for t in seq[3:]:
        plant.advance(t[:6], t[6:], DT)
    assert equal(signals(plant), after[0])
    q, theta = plant.q, plant._flex.theta.copy()
    with pytest.raises(PlantError, match="non-finite"):
        plant.advance([1e300] * 6, [1e300] * 6, DT)
    assert np.array_equal(plant.q, q) and np.array_equal(plant._flex.theta, theta)
    t = seq[0]
    plant.advance(t[:6], t[6:], DT)           # steps on from the state it kept
    assert math.isfinite(sum(plant.outputs_flat()))


def test_the_python_loop_runs_where_native_does_not_cover(monkeypatch):
    monkeypatch.setenv("RIFI_NATIVE", "1")
    assert DualArmObject(DualArmObjectParams())._native is not None
    assert DualArmObject(DualArmObjectParams(grasp_model="compliant", sensor_stiffness=1e6))._native is None
    assert DualArmObject(DualArmObjectParams(grasp_model="compliant", joint_model="flexible"))._native is None
    monkeypatch.setenv("RIFI_NATIVE", "0")
    assert not native.available()
    assert DualArmObject(DualArmObjectParams())._native is None


def test_a_missing_library_is_the_python_loop_and_never_a_build(monkeypatch, tmp_path):
    monkeypatch.setattr(native.LIBRARY, "RECORD", tmp_path / "rifi_dynamics.json")
    monkeypatch.setattr(native, "_LIB", [])
    assert native.record() is None and native.library_path() is None and not native.available()
    assert DualArmObject(DualArmObjectParams())._native is None
    assert not list(tmp_path.iterdir())      # nothing was compiled


def test_a_library_the_loader_refuses_is_the_python_loop(monkeypatch, tmp_path):
    """An FMU carried to a machine whose C++ runtime the library does not load on runs the
    Python loop (here: a file that is no shared object)."""
    bad = tmp_path / "rifi_dynamics-bad.so"
    bad.write_bytes(b"not an ELF file")
    monkeypatch.setattr(native, "library_path", lambda: bad)
    monkeypatch.setattr(native, "_LIB", [])
    assert native.load() is None and not native.available()
    p = DualArmObject(DualArmObjectParams())
    assert p._native is None
    p.advance(p.tau_held[:6], p.tau_held[6:], DT)       # the Python loop steps it
    assert np.isfinite(p.q).all()


def test_a_missing_compiler_says_what_to_install(monkeypatch):
    monkeypatch.setenv("CXX", "no-such-g++")
    with pytest.raises(native.NativeBuildError, match=r"no C\+\+ compiler \('no-such-g\+\+', \$CXX\).*g\+\+"):
        native.build()
    monkeypatch.delenv("CXX")
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(native.NativeBuildError, match=r"no C\+\+ compiler: .*apt-get install g\+\+"):
        native.build()


def test_missing_headers_are_named(monkeypatch, tmp_path):
    inc = tmp_path / "site" / "cmeel.prefix" / "include"
    for f in ("pinocchio/multibody.hpp", "boost/variant.hpp"):
        (inc / f).parent.mkdir(parents=True, exist_ok=True)
        (inc / f).touch()
    monkeypatch.setattr(sys, "path", [str(tmp_path / "site")])
    with pytest.raises(native.NativeBuildError) as e:
        native.build()
    assert "Eigen's headers (pip install cmeel-eigen)" in str(e.value)
    assert "pinocchio" not in str(e.value).split("missing")[1].split("(searched")[0]
    monkeypatch.setattr(sys, "path", [str(tmp_path / "nothing")])
    with pytest.raises(native.NativeBuildError, match="pinocchio's C.. headers.*Boost.*Eigen"):
        native.build()


@pytest.mark.parametrize("model, output", [("DualArmObjectPlant", "q1"), ("SurfaceContactPlant", "q")])
def test_the_plant_fmus_bundle_and_use_the_library(tmp_path, model, output):
    """The plant FMUs carry the library in their bundled plant/native/build/ (with the sources
    and the header its record is checked against) and their plant runs it there (in a fresh
    process, from the FMU's own package)."""
    import subprocess
    import build_fmus
    path = build_fmus.build_all(models=[model], log=lambda *a: None)[model]
    rec = native.record()
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert any(n.endswith(f"/plant/native/build/{rec['library']}") for n in names)
    assert sum("/plant/native/build/" in n for n in names) == 2      # the library and its record
    for src in (*native.SOURCES, *native.HEADERS):
        assert any(n.endswith(f"/plant/native/{src.name}") for n in names), src.name
    script = f"""
import sys
from fmpy import simulate_fmu
simulate_fmu({str(path)!r}, stop_time=0.02, step_size=0.005, output=[{output!r}])
mods = [m for n, m in sys.modules.items() if n.endswith(".plant.native") and n.startswith("rifi_")]
print(len(mods), all(m._LIB and m._LIB[0] is not None for m in mods), mods[0].__file__)
"""
    env = {**os.environ, "RIFI_NATIVE": "1"}
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=tmp_path, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    n, used, where = run.stdout.split()
    assert n == "1" and used == "True" and str(ROOT) not in where, run.stdout


def test_every_joint_type_rebuilds_the_same_model():
    """A model of every joint plant/robot_model.py can make (the rod's free flyer is in the
    scenes above), random bodies and placements, two chains of 6 each welded to the world off
    their start (so that they move): the native loop equals the Python loop (constraintDynamics,
    q + h v) and frame_pose_list to the bit."""
    import pinocchio as pin
    from plant._common import prox_settings
    rng = np.random.default_rng(8)
    model = pin.Model()
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    kinds = [pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRevoluteUnaligned(axis),
             pin.JointModelPX(), pin.JointModelPrismaticUnaligned(axis), pin.JointModelPZ(),
             pin.JointModelRZ(), pin.JointModelPY(), pin.JointModelRevoluteUnaligned(-axis),
             pin.JointModelRY(), pin.JointModelPrismaticUnaligned(axis[::-1].copy()), pin.JointModelRX()]
    ends, frames = [], []
    for chain in range(2):
        parent = 0
        for kind in kinds[6 * chain:6 * chain + 6]:
            M = pin.SE3.Random()
            parent = model.addJoint(parent, kind, M, f"j{model.njoints}")
            model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
            frames.append(model.addFrame(pin.Frame(f"f{parent}", parent, pin.SE3.Random(),
                                                   pin.FrameType.OP_FRAME)))
        ends.append(parent)
    model.armature = rng.uniform(0.1, 1.0, model.nv)
    data = model.createData()
    q0 = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    pin.forwardKinematics(model, data, q0)
    cmodels = pin.StdVec_RigidConstraintModel()
    for j in ends:
        off = pin.exp6(pin.Motion(0.05 * rng.normal(size=6)))    # violated: Baumgarte moves it
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, j, pin.SE3.Identity(), 0,
                                      data.oMi[j] * off, pin.ReferenceFrame.LOCAL)
        bp = cm.m_baumgarte_parameters
        bp.Kp, bp.Kd = 100.0, 20.0
        cm.setBaumgarteCorrectorParameters(bp)
        cmodels.append(cm)
    cdatas = pin.StdVec_RigidConstraintData()
    for cm in cmodels:
        cdatas.append(cm.createData())
    pin.initConstraintDynamics(model, data, cmodels, cdatas)
    dyn = native.Dynamics(model, cmodels, 100.0, 20.0, [model.frames[f] for f in frames], free=False)
    k = dyn.slot(q0, np.zeros(model.nv))
    dyn.tau[:] = rng.normal(size=12)
    assert dyn.advance(k, 50, 1e-3) == 0
    q, v, tau, prox = q0.copy(), np.zeros(model.nv), dyn.tau.copy(), prox_settings()
    for _ in range(50):
        v += np.full(model.nv, 1e-3) * pin.constraintDynamics(model, data, q, v, tau, cmodels, cdatas, prox)
        q += np.full(model.nv, 1e-3) * v
    assert np.abs(v).max() > 1e-2
    assert np.array_equal(dyn.q[1 - k], q) and np.array_equal(dyn.v[1 - k], v)
    assert np.array_equal(dyn.out[13:], data.lambda_c)
    assert dyn.poses(q) == frame_pose_list(model, data, q, frames)
