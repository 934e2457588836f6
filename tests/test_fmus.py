"""The built FMUs, loaded through fmpy's FMU2Slave, against the in-process classes.

pythonfmu 0.7.0 reports every Python exception as fmi2Fatal (its C wrapper has no other
path); the adapters log the cause as an fmi2Error message naming the variable first, so the
tests check that message and that the call fails without taking the process down.
"""

import gc
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from ctypes import byref

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

import build_fmus
from controllers.impedance import ArmController, ControllerParams, PeerData
from plant import layout
from plant.dual_arm_object import DualArmObject, DualArmObjectParams
from plant.puma560 import se3_to_pose
from plant.surface_contact import SurfaceContact, SurfaceContactParams

H = 0.005
TOL = dict(rtol=1e-12, atol=1e-12)
_LOADED = []          # FMU2Slave objects whose libraries are never unloaded
LOGGING_ON = True     # pythonfmu 0.7.0 forwards log messages only with loggingOn


@pytest.fixture(scope="session")
def dist():
    """Build (or reuse, when up to date) every FMU once per session; extract each once."""
    paths = build_fmus.build_all()
    return {m: (p, extract(str(p))) for m, p in paths.items()}


class Fmu:
    """One FMU2Slave instance addressed by variable names; its log messages are kept."""

    def __init__(self, dist, model, instance, **params):
        path, unzipped = dist[model]
        self.model = model
        md = read_model_description(str(path))
        self.vars = {v.name: v for v in md.modelVariables}
        self.log = []

        def logger(env, name, status, category, message):
            self.log.append((status, message.decode()))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._cb, self._logger = cb, logger          # keep the callbacks alive
        self.s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                           modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance)
        self.s.instantiate(callbacks=cb, loggingOn=LOGGING_ON)
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self._vr = {}
        self.set(**params)

    def vrs(self, name):
        if name not in self._vr:
            names = [name] if name in self.vars else [f"{name}[{i}]" for i in range(1, 200)
                                                      if f"{name}[{i}]" in self.vars]
            self._vr[name] = ([self.vars[n].valueReference for n in names], self.vars[names[0]].type,
                              name in self.vars)
        return self._vr[name]

    def set(self, **values):
        for name, value in values.items():
            vr, typ, scalar = self.vrs(name)
            value = [value] if scalar else list(np.ravel(value))
            getattr(self.s, f"set{typ}")(vr, value)

    def get(self, name):
        vr, typ, scalar = self.vrs(name)
        out = getattr(self.s, f"get{typ}")(vr)
        return out[0] if scalar else np.array(out)

    def errors(self):
        return [m for status, m in self.log if status >= 3]

    def free(self):
        # fmi2FreeInstance only: the shared library stays loaded (as in cosim.sim.master), since
        # unloading pythonfmu's binary while Python still holds its objects is unsafe
        self.s.fmi2FreeInstance(self.s.component)
        _LOADED.append(self.s)


def _pose(M):
    return se3_to_pose(M)


ARM = {1: dict(base=layout.BASE1, grasp=layout.GRASP1), 2: dict(base=layout.BASE2, grasp=layout.GRASP2)}


def _dual_scene(dist, link_delay=None):
    arms = {i: Fmu(dist, "ArmController", f"arm{i}", mode="dual", arm_index=i,
                   base=_pose(ARM[i]["base"]), tool=_pose(layout.GRASP_TOOL),
                   grasp=_pose(ARM[i]["grasp"])) for i in (1, 2)}
    plant = Fmu(dist, "DualArmObjectPlant", "plant")
    fmus = [arms[1], arms[2], plant]
    link = None
    if link_delay is not None:
        link = Fmu(dist, "CommsDelay", "link", delay_samples=link_delay)
        fmus.append(link)
    for f in fmus:
        f.s.exitInitializationMode()
    return arms, plant, link


def _xi(k):
    return np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0]) if k >= 3 else np.zeros(6)


def _setpoint(k):
    return layout.OBJECT_POSE_42 if k >= 5 else np.zeros(7)


def _dual_fmu_step(k, arms, plant, link):
    """One macro step of a tiny master: plant -> controllers (via the link) -> doStep."""
    out = {i: dict(q=plant.get(f"q{i}"), wrench=plant.get(f"wrench{i}")) for i in (1, 2)}
    for i in (1, 2):
        arms[i].set(q=out[i]["q"], wrench=out[i]["wrench"])
    share = {i: np.r_[arms[i].get("share_wrench"), arms[i].get("share_ee_pose")] for i in (1, 2)}
    if link is not None:
        link.set(u=np.r_[share[1], share[2]])
        y = link.get("y")
        share = {1: y[:13], 2: y[13:]}
    rec = {}
    for i, j in ((1, 2), (2, 1)):
        arms[i].set(peer_wrench=share[j][:6], peer_ee_pose=share[j][6:], xi=_xi(k), setpoint=_setpoint(k))
        rec[f"tau{i}"] = arms[i].get("tau")
        rec[f"internal_wrench{i}"] = arms[i].get("internal_wrench")
        rec[f"H_hat{i}"] = arms[i].get("H_hat")
        rec[f"orientation_error{i}"] = arms[i].get("orientation_error")
    plant.set(tau1=rec["tau1"], tau2=rec["tau2"])
    for f in (arms[1], arms[2], plant) + ((link,) if link else ()):
        f.s.doStep(k * H, H)
    rec["q1"], rec["object_pose"] = plant.get("q1"), plant.get("object_pose")
    return rec


def test_dual_arm_fmus_equal_the_in_process_classes(dist):
    arms, plant, _ = _dual_scene(dist)
    ref_plant = DualArmObject(DualArmObjectParams())
    ref = {i: ArmController(ControllerParams(mode="dual", arm_index=i, base=ARM[i]["base"],
                                             tool=layout.GRASP_TOOL, grasp=ARM[i]["grasp"]))
           for i in (1, 2)}
    out = ref_plant.outputs()
    for k in range(25):
        got = _dual_fmu_step(k, arms, plant, None)
        meas = {1: (out.q1, out.wrench1), 2: (out.q2, out.wrench2)}
        pose = {i: ref[i].ee_pose(meas[i][0]) for i in (1, 2)}
        taus = {}
        for i, j in ((1, 2), (2, 1)):
            tau, diag = ref[i].step(meas[i][0], meas[i][1], PeerData(meas[j][1], pose[j]),
                                    _setpoint(k), _xi(k))
            taus[i] = tau
            np.testing.assert_allclose(got[f"tau{i}"], tau, **TOL)
            np.testing.assert_allclose(got[f"internal_wrench{i}"], diag["internal_wrench"], **TOL)
            np.testing.assert_allclose(got[f"H_hat{i}"], diag["H_hat"], **TOL)
            np.testing.assert_allclose(got[f"orientation_error{i}"], diag["orientation_error"], **TOL)
        out = ref_plant.step(taus[1], taus[2], H)
        np.testing.assert_allclose(got["q1"], out.q1, **TOL)
        np.testing.assert_allclose(got["object_pose"], out.object_pose, **TOL)
    assert np.abs(got["tau1"]).max() > 1.0           # the loop did something
    for f in (*arms.values(), plant):
        assert f.errors() == []
        f.free()


def test_single_arm_fmus_equal_the_in_process_classes(dist):
    tool = _pose(layout.BALL_TIP_TOOL)
    arm = Fmu(dist, "ArmController", "arm1", mode="single", tool=tool, impedance_form="diagonal")
    plant = Fmu(dist, "SurfaceContactPlant", "plant", contact_model="point")
    for f in (arm, plant):
        f.s.exitInitializationMode()
    ref_arm = ArmController(ControllerParams(mode="single", tool=layout.BALL_TIP_TOOL,
                                             impedance_form="diagonal"))
    ref_plant = SurfaceContact(SurfaceContactParams(contact_model="point"))
    out = ref_plant.outputs()
    f_d = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    for k in range(20):
        arm.set(q=plant.get("q"), wrench=plant.get("wrench"), xi=f_d)
        tau = arm.get("tau")
        plant.set(tau=tau)
        arm.s.doStep(k * H, H)
        plant.s.doStep(k * H, H)
        ref_tau, _ = ref_arm.step(out.q, out.wrench, None, None, f_d)
        out = ref_plant.step(ref_tau, H)
        np.testing.assert_allclose(tau, ref_tau, **TOL)
        np.testing.assert_allclose(plant.get("wrench"), out.wrench, **TOL)
        np.testing.assert_allclose(plant.get("tip_position"), out.tip_position, **TOL)
        assert plant.get("in_contact") == out.in_contact
    np.testing.assert_allclose(plant.get("link_poses").reshape(7, 7), ref_plant.link_poses(), **TOL)
    assert abs(out.wrench[2]) > 1.0
    arm.free()
    plant.free()


def test_state_get_step_set_step_reproduces_outputs(dist):
    arms, plant, link = _dual_scene(dist, link_delay=2)
    for k in range(6):
        _dual_fmu_step(k, arms, plant, link)
    fmus = (arms[1], arms[2], plant, link)
    states = [f.s.getFMUstate() for f in fmus]
    first = [_dual_fmu_step(k, arms, plant, link) for k in range(6, 14)]
    for f, st in zip(fmus, states):
        f.s.setFMUstate(st)
    second = [_dual_fmu_step(k, arms, plant, link) for k in range(6, 14)]
    for a, b in zip(first, second):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert not np.array_equal(first[0]["tau1"], first[-1]["tau1"])   # the state did evolve
    for f, st in zip(fmus, states):
        f.s.freeFMUstate(st)
        assert f.errors() == []
        f.free()


def test_comms_delay_semantics(dist):
    for n in (0, 1, 3):
        link = Fmu(dist, "CommsDelay", "link", delay_samples=n, u=np.full(26, -1.0))
        link.s.exitInitializationMode()
        ys = []
        for k in range(6):
            link.set(u=np.full(26, float(k)))
            ys.append(link.get("y")[[0, 25]])
            link.s.doStep(k * H, H)
        # y(t_k) = u(t_{k-N}); before N samples exist, the u of initialization mode (-1)
        assert [y[0] for y in ys] == [float(k - n) if k >= n else -1.0 for k in range(6)]
        assert all(y[0] == y[1] for y in ys)
        link.free()


def _fails_naming(f, call, word):
    with pytest.raises(FMICallException) as err:
        call()
    assert err.value.status >= 3            # fmi2Fatal from pythonfmu 0.7.0, see module doc
    msgs = f.errors()
    assert any(word in m for m in msgs), msgs
    return msgs


def test_bad_parameters_fail_with_a_message_naming_them(dist):
    arm = Fmu(dist, "ArmController", "arm1", m_trans=-36.0, impedance_form="diagonal")
    msgs = _fails_naming(arm, arm.s.exitInitializationMode, "m_trans")
    assert any("arm1" in m and "-36" in m for m in msgs)
    arm.free()

    arm = Fmu(dist, "ArmController", "arm1", kappa=0.0)             # the library's check (> 0)
    _fails_naming(arm, arm.s.exitInitializationMode, "kappa")
    arm.free()

    plant = Fmu(dist, "SurfaceContactPlant", "plant", contact_model="glue")
    _fails_naming(plant, plant.s.exitInitializationMode, "contact_model")
    plant.free()

    arm = Fmu(dist, "ArmController", "arm1", sample_period=0.005)
    arm.s.exitInitializationMode()
    _fails_naming(arm, lambda: arm.s.doStep(0.0, 0.01), "sample_period")
    arm.free()

    link = Fmu(dist, "CommsDelay", "link", delay_samples=-1)
    _fails_naming(link, link.s.exitInitializationMode, "delay_samples")
    link.free()

    gc.collect()                            # no dangling references left by the failures
    arm = Fmu(dist, "ArmController", "arm1")
    arm.s.exitInitializationMode()
    arm.set(q=np.deg2rad([0, 40, -190, 0, -30, 0]))
    assert np.all(np.isfinite(arm.get("tau")))
    arm.s.doStep(0.0, H)
    arm.free()


def test_fixed_parameter_cannot_change_after_initialization_but_tunable_can(dist):
    q = np.deg2rad([0, 40, -190, 0, -30, 0])
    arm = Fmu(dist, "ArmController", "arm1", xi=np.zeros(6))
    arm.s.exitInitializationMode()
    arm.set(q=q, wrench=[0, 0, -5.0, 0, 0, 0])
    tau_kappa = arm.get("tau")
    arm.set(impedance_form="diagonal")                       # tunable: applied lazily
    assert not np.array_equal(arm.get("tau"), tau_kappa)
    arm.set(impedance_form="kappa")
    np.testing.assert_array_equal(arm.get("tau"), tau_kappa)
    _fails_naming(arm, lambda: arm.set(sample_period=0.01), "sample_period")
    arm.free()


def test_fmus_copied_far_away_run_without_the_source_tree(dist, tmp_path):
    far = tmp_path / "somewhere" / "else"
    far.mkdir(parents=True)
    for path, _ in dist.values():
        shutil.copy2(path, far)
    script = textwrap.dedent(f"""
        import json, sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        def load(model, name, **ints):
            path = {str(far)!r} + "/" + model + ".fmu"
            md = read_model_description(path)
            vr = {{v.name: v.valueReference for v in md.modelVariables}}
            s = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=model,
                          instanceName=name)
            s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode()
            for k, v in ints.items():
                s.setInteger([vr[k]], [v])
            s.exitInitializationMode()
            return s, vr
        V = lambda vr, n, k: [vr[f"{{n}}[{{i}}]"] for i in range(1, k + 1)]
        arm, avr = load("ArmController", "arm1")
        plant, pvr = load("SurfaceContactPlant", "plant")
        dual, dvr = load("DualArmObjectPlant", "dual")
        link, lvr = load("CommsDelay", "link", delay_samples=1)
        for k in range(5):
            arm.setReal(V(avr, "q", 6), plant.getReal(V(pvr, "q", 6)))
            plant.setReal(V(pvr, "tau", 6), arm.getReal(V(avr, "tau", 6)))
            link.setReal(V(lvr, "u", 26), [float(k)] * 26)
            for s in (arm, plant, dual, link):
                s.doStep(k * 0.005, 0.005)
        print(json.dumps({{
            "tip": plant.getReal(V(pvr, "tip_position", 3)),
            "drift": dual.getReal([dvr["constraint_drift"]])[0],
            "y": link.getReal([lvr["y[1]"]])[0],
            "files": {{m: sys.modules[m].__file__ for m in sys.modules
                       if m.startswith("rifi_") and m.split(".")[-1] in ("controllers", "plant", "fmus")}},
            "bare": [m for m in ("controllers", "plant", "fmus") if m in sys.modules],
            "source_tree_on_path": any(p.rstrip("/") == {str(build_fmus.ROOT)!r} for p in sys.path),
        }}))
    """)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    run = subprocess.run([sys.executable, "-I", "-c", script], cwd=far, env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    res = json.loads(run.stdout.strip().splitlines()[-1])
    assert not res["source_tree_on_path"] and not res["bare"]
    assert len(res["files"]) == 4 + 3 + 1     # fmus of each FMU, plant of three, controllers
    for module, file in res["files"].items():            # imported from an extracted FMU
        assert not file.startswith(str(build_fmus.ROOT)), (module, file)
        assert "/resources/" in file, (module, file)
    assert np.all(np.isfinite(res["tip"])) and res["drift"] < 1e-6 and res["y"] == 4.0


def test_per_call_cost_is_small(dist):
    """One setReal(6) + doStep + getReal(6) on CommsDelay: the bare FMI path (about 10 us)."""
    link = Fmu(dist, "CommsDelay", "link", delay_samples=1)
    link.s.exitInitializationMode()
    u, y = link.vrs("u")[0][:6], link.vrs("y")[0][:6]
    vals = [1.0] * 6
    n = 400
    t0 = time.perf_counter()
    for k in range(n):
        link.s.setReal(u, vals)
        link.s.doStep(k * H, H)
        link.s.getReal(y)
    per_cycle = (time.perf_counter() - t0) / n
    link.free()
    assert per_cycle < 200e-6, per_cycle


def test_reads_of_different_lists_with_the_same_ends(dist):
    """Value-reference lists of the same length, first and last reference (one cache key of
    the variable table's plans) are told apart, in any order of first use."""
    arms, plant, _ = _dual_scene(dist)
    q1, w1 = plant.vrs("q1")[0], plant.vrs("wrench1")[0]
    a, b = [q1[0], q1[1], q1[5]], [q1[0], w1[0], q1[5]]
    want_a = plant.get("q1")[[0, 1, 5]].tolist()
    want_b = [plant.get("q1")[0], plant.get("wrench1")[0], plant.get("q1")[5]]
    assert want_a != want_b                          # else a mix-up would go unseen
    for _ in range(2):
        assert plant.s.getReal(a) == want_a
        assert plant.s.getReal(b) == want_b
    for f in (*arms.values(), plant):
        f.free()
