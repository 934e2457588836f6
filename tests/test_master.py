"""The co-simulation master (cosim/sim/master.py) with the built FMUs."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# the in-process reference path; imported before any FMU is loaded so that sys.modules
# holds the project's own controllers/, plant/, fmus/ (not an FMU's bundled copies)
_spec = importlib.util.spec_from_file_location("bench_cosim", ROOT / "benchmarks" / "bench_cosim.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

from cosim.errors import FMUError, ScenarioError  # noqa: E402
from cosim.sim.master import Master, run  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402

SCEN = ROOT / "scenarios"


pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


def single(**values):
    return Scenario.load(SCEN / "single_arm_step.toml").with_values(values)


def test_reproduces_in_process_closed_loop_single():
    sc = single(stop_time=0.3)
    r = run(sc)
    ref = bench.run_inprocess(sc)
    assert r.ok, r.message
    np.testing.assert_array_equal(r.time, ref["time"])
    np.testing.assert_allclose(r["arm1.tau"], ref["tau1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["plant.wrench"], ref["wrench1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["plant.q"], ref["q1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["arm1.internal_wrench"], ref["internal_wrench1"], rtol=0, atol=1e-12)


def test_reproduces_in_process_closed_loop_dual():
    sc = Scenario.load(SCEN / "dual_arm_step.toml").with_values({"stop_time": 0.2})
    r = run(sc, signals=["arm1.H_hat"])
    ref = bench.run_inprocess(sc)
    assert r.ok, r.message
    for name, key in (("arm1.tau", "tau1"), ("arm2.tau", "tau2"), ("plant.wrench1", "wrench1"),
                      ("plant.wrench2", "wrench2"), ("plant.q2", "q2"),
                      ("arm1.xi_measured", "xi_measured1"), ("arm1.H_hat", "H_hat1")):
        np.testing.assert_allclose(r[name], ref[key], rtol=0, atol=1e-12, err_msg=name)


def test_benchmark_paths_do_the_masters_work():
    """The benchmark splits the FMI cost by timing the master's calls made straight on the
    adapter objects, and relayed to them through do-nothing pythonfmu FMUs: both must
    compute the master's closed loop, value for value, or the split measures other work."""
    sc = Scenario.load(SCEN / "dual_arm_motion.toml").with_values({"stop_time": 0.05})
    master = Master(sc)
    r = master.run(None)
    assert r.ok, r.message
    _t, direct = bench.run_adapters_direct(master)
    floor = bench.PythonfmuFloor(master)
    try:
        _t, relayed = floor.run_relayed()
    finally:
        floor.close()
    for name, slots in master.groups.items():
        want = r[name] if r[name].ndim == 2 else r[name][:, None]
        np.testing.assert_array_equal(direct[:, slots], want, err_msg=name)
        np.testing.assert_array_equal(relayed[:, slots], want, err_msg=name)


def test_force_step_follows_eq_28_one_sample_late():
    """Weld contact, kappa form: f_k+1 = (1 - 1/kappa) f_k + (1/kappa) f_d (eq. 28)."""
    kappa = 2.0
    r = run(single(stop_time=0.25, **{"arm1.kappa": kappa}), signals=["arm1.xi"])
    fz = r["plant.wrench"][:, 2]
    k = 20                                      # the event at t = 0.1 s acts at k = 20
    assert r.time[k] == pytest.approx(0.1)
    assert r["arm1.xi"][k - 1, 2] == 0.0 and r["arm1.xi"][k, 2] == -20.0
    assert abs(fz[k]) < 1e-2                    # the plant still holds tau_k-1
    f = fz[k]
    for j in range(k + 1, k + 10):
        f = (1 - 1 / kappa) * f + (1 / kappa) * (-20.0)     # eq. 28
        assert fz[j] == pytest.approx(f, abs=1e-5)


def _settles(r, fd=-20.0, tol=0.5):
    return r.ok and abs(r["plant.wrench"][-1, 2] - fd) < tol


def _diverges(r):
    # torque saturation bounds the unstable loop (a limit cycle of about 400 N); the
    # scenario's stop condition (|f| > 300 N) calls it diverged
    return r.status == "diverged" and "plant.wrench" in r.message


@pytest.mark.parametrize("algorithm,kappa,stable", [
    ("feedthrough", 0.45, False), ("feedthrough", 0.55, True),
    ("jacobi", 0.9, False), ("jacobi", 1.1, True)])
def test_jacobi_moves_the_rigid_bound_from_half_to_one(algorithm, kappa, stable):
    """Rigid limit (weld): kappa* = 0.5 with feedthrough ordering, 1.0 with Jacobi (one extra
    sample: z (z - 1) + 1/kappa = 0), as controllers.stability.kappa_bound predicts."""
    from controllers.rigid_theory import kappa_bound
    e = 1 if algorithm == "jacobi" else 0
    assert (kappa > kappa_bound(e)) == stable
    r = run(single(stop_time=1.0, algorithm=algorithm, **{"arm1.kappa": kappa}))
    assert (_settles(r) if stable else _diverges(r)), (r.status, r.message, r["plant.wrench"][-1])


@pytest.mark.parametrize("kappa,stable", [(0.9, False), (1.1, True)])
def test_comms_delay_on_sensor_path_is_one_extra_sample(kappa, stable):
    sc = Scenario.load(SCEN / "single_arm_step_delay.toml").with_values(
        {"arm1.kappa": kappa, "stop_time": 1.0})
    r = run(sc, signals=["link.y", "link.u"])
    assert (_settles(r) if stable else _diverges(r)), (r.status, r.message)
    # the link delays by exactly one sample; at t_0 it holds y(t_0) (pre-filled)
    np.testing.assert_array_equal(r["link.y"][1:, :12], r["link.u"][:-1, :12])
    np.testing.assert_array_equal(r["link.y"][0, :12], r["link.u"][0, :12])


def test_comms_delay_zero_is_feedthrough():
    sc = Scenario.load(SCEN / "single_arm_step_delay.toml").with_values(
        {"link.delay_samples": 0, "stop_time": 0.2})
    r, r0 = run(sc), run(single(stop_time=0.2))
    np.testing.assert_allclose(r["plant.wrench"], r0["plant.wrench"], rtol=0, atol=1e-12)


def test_time_grid_from_step_count():
    sc = single(stop_time=0.6)
    r = run(sc)
    assert len(r.time) == 121
    np.testing.assert_array_equal(r.time, np.arange(121) * 0.005)


def test_repeated_runs_reuse_the_loaded_fmus_and_repeat_exactly():
    """A second run instantiates the FMUs again on the FMU2Slave objects of the first (no
    new library bindings) and gives the same numbers: nothing of a run leaks into the next."""
    import cosim.sim.slave as cm
    m = Master(single(stop_time=0.1))
    r1 = m.run(None)
    n_loaded = len(cm._LOADED)
    r2 = m.run(None)
    assert len(cm._LOADED) == n_loaded
    for name in r1.signals:
        np.testing.assert_array_equal(r1[name], r2[name])


def test_the_gil_is_held_only_in_calls_into_pythonfmu_fmus():
    """pythonfmu FMUs are called with the GIL held (they take it back at once); any other
    FMU with it released, so that one logging from a worker thread cannot deadlock."""
    import ctypes
    import ctypes.util
    import cosim.sim.slave as cm
    from cosim.fmu import fmi
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    released, held = fmi.raw_entry(libc.abs), fmi.raw_entry(libc.abs, hold_gil=True)
    assert not released._flags_ & ctypes._FUNCFLAG_PYTHONAPI
    assert held._flags_ & ctypes._FUNCFLAG_PYTHONAPI
    assert released(ctypes.c_int(-3)) == held(ctypes.c_int(-3)) == 3
    sc = single(stop_time=0.01)
    slaves = {n: cm.Slave(i, None, []) for n, i in sc.instances.items()}
    assert all(s.pythonfmu for s in slaves.values())
    # the loop's entry point, from the slave's table or from the FMU alone: the same pointer
    for s in slaves.values():
        raw = fmi.raw_call(s.fmu, "fmi2DoStep")
        assert raw._flags_ & ctypes._FUNCFLAG_PYTHONAPI
        assert ctypes.cast(raw, ctypes.c_void_p).value == \
            ctypes.cast(s.fn["fmi2DoStep"], ctypes.c_void_p).value
    for s in slaves.values():
        s.close()


def test_diverged_status_names_time_and_signal():
    r = run(single(stop_time=1.0, **{"arm1.kappa": 0.3}))
    assert r.status == "diverged"
    assert "plant.wrench[1:3]" in r.message and "t = " in r.message
    assert r.t_end == pytest.approx(r.time[-1]) and r.t_end < 1.0
    assert np.linalg.norm(r["plant.wrench"][-1, :3]) > 300.0


@pytest.mark.parametrize("kind", ["norm_max", "abs_max"])
def test_stop_condition_fires_at_the_first_step_over_its_limit(kind):
    """A limit between two logged values of a reference run: the run stops at exactly the
    first step whose |x|max or norm exceeds it (the loop's cheap pre-test misses none)."""
    ref = run(single(stop_time=0.3, **{"arm1.kappa": 0.3}))
    w = ref["plant.wrench"][:, :3]
    val = np.abs(w).max(axis=1) if kind == "abs_max" else np.linalg.norm(w, axis=1)
    k = int(np.argmax(val > 0.5 * val.max()))
    limit = float(val[k]) * (1.0 - 1e-12)          # just below the value at step k
    assert (val[:k] < limit * (1.0 - 1e-9)).all()
    raw = dict(ref.scenario.raw, stop=[{"signal": "plant.wrench[1:3]", kind: limit}])
    r = run(Scenario(raw, ref.scenario.path, ref.scenario.text))
    assert r.status == "diverged" and r.time[-1] == pytest.approx(ref.time[k], abs=1e-12)
    assert ("norm" if kind == "norm_max" else "|x|max") in r.message


def test_fmu_error_mid_run_fails_with_instance_name_and_frees_all():
    sc = single(stop_time=0.3)
    # valid at load (each value in its range), refused by the controller: M_full not SPD
    raw_events = [{"t": 0.05, "set": {"arm1.impedance_form": "full", "arm1.M_full": NOT_SPD},
                   "message": "bad M"}]
    sc = Scenario(dict(sc.raw, events=raw_events), sc.path, sc.text)
    m = Master(sc)
    r = m.run(None)
    assert r.status == "failed"
    assert "arm1" in r.message and "M_full" in r.message, r.message
    assert r.t_end == pytest.approx(0.05) and "t = 0.05 s" in r.message   # where it failed
    assert r.points == 10                                                # t = 0 .. 0.045
    # every FMU was terminated and freed: the same master runs again
    r2 = run(single(stop_time=0.05))
    assert r2.ok


NOT_SPD = [-1.0] + [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] * 5


def test_bad_parameter_fails_at_initialisation(tmp_path):
    """A value only the FMU can judge (M_full not SPD) is refused while it starts: a bad
    input naming file and key (FMUParameterError is a ScenarioError and an FMUError), and
    no file, not even the .partial."""
    sc = single(**{"arm1.impedance_form": "full", "arm1.M_full": NOT_SPD})
    out = tmp_path / "x.mcap"
    with pytest.raises(FMUError) as ei:
        run(sc, out=out)
    assert ei.value.instance == "arm1"
    assert isinstance(ei.value, ScenarioError)
    assert "instances.arm1.parameters.M_full" in str(ei.value)
    assert not list(tmp_path.iterdir())


def test_interrupted_run_reports_status():
    def stop(k, t):
        if k == 10:
            raise KeyboardInterrupt
    r = run(single(stop_time=0.3), callback=stop)
    assert r.status == "interrupted"
    assert len(r.time) == 11


def test_dual_motion_tracks_and_jacobi_runs():
    """Section V-C: the rod moves, the internal force stays near xi = 0, errors < 1 mm.

    Also guards the scenario's geometry: controllers and plant must agree on bases,
    tools and grasps, or the arms squeeze the rod (hundreds of N) as soon as it moves."""
    sc = Scenario.load(SCEN / "dual_arm_motion.toml").with_values({"stop_time": 1.0})
    r = run(sc)
    assert r.ok, r.message
    assert np.abs(r["arm1.position_error"]).max() < 1e-3
    assert np.abs(r["arm1.xi_measured"][20:, :3]).max() < 10.0   # from the motion start, t = 0.1 s
    rj = run(sc.with_values({"algorithm": "jacobi", "stop_time": 0.3}))
    assert rj.ok, rj.message


def test_event_sets_a_tunable_parameter():
    """kappa 2 -> 4 at t = 0.05 s, then the 20 N step: eq. 28 with the new kappa."""
    sc = single(stop_time=0.25)
    raw = dict(sc.raw)
    raw["events"] = [{"t": 0.05, "set": {"arm1.kappa": 4.0}}] + list(raw["events"])
    r = run(Scenario(raw, sc.path, sc.text))
    assert r.ok and [e["t"] for e in r.events] == pytest.approx([0.05, 0.1])
    fz = r["plant.wrench"][:, 2]
    f = fz[20]
    for j in range(21, 30):
        f = (1 - 1 / 4.0) * f + (1 / 4.0) * (-20.0)      # eq. 28, kappa = 4
        assert fz[j] == pytest.approx(f, abs=1e-5)


@pytest.mark.parametrize("kappa,stable", [(0.45, False), (0.55, True)])
def test_dual_clamped_rod_bound_is_half(kappa, stable):
    """Theorem 2, kappa form, rigid grasps, clamped rod: kappa* = 0.5 (eq. 37)."""
    sc = Scenario.load(SCEN / "dual_arm_step.toml").with_values(
        {"arm1.kappa": kappa, "arm2.kappa": kappa, "stop_time": 0.6})
    r = run(sc)
    if stable:
        assert r.ok and np.abs(r["arm1.xi_measured"][-1] - [20, 0, 0, 0, 0, 0]).max() < 0.5
    else:
        assert r.status == "diverged", r.message


# A KeyboardInterrupt (Ctrl-C) raised inside an FMU's model code: pythonfmu 0.7.0's C wrapper
# releases the slave's class, instance and log queue once more than it owns, and the heap was
# corrupted when the interpreter freed them at exit ("corrupted double-linked list", SIGABRT,
# or SIGSEGV: about 2 processes in 3 with 10 such interrupts).  The script (1) injects it
# deterministically with a trace function (it raises in the traced frame, as a signal handler
# does) at the n-th call of model code of one FMU while the master steps, in several runs;
# (2) sends itself Ctrl-C twice during a run (the master defers it: 'interrupted'), then
# exits normally.
_CTRL_C_IN_MODEL = r"""
import os, signal, sys, threading, time
sys.path.insert(0, sys.argv[1])
from cosim.sim.master import run
from cosim.scenario import Scenario
sc = Scenario.load(sys.argv[2]).with_values({"stop_time": 0.2})
targets = [("/controllers/", 3), ("/plant/", 5), ("/controllers/", 200),
           ("/plant/", 300), ("/controllers/", 400)]       # inside an FMU's resources/rifi_*/
statuses = []
for where, nth in targets:
    count = [0]
    def tracer(frame, event, arg):
        f = frame.f_code.co_filename
        if event == "call" and "/resources/rifi_" in f and where in f:
            count[0] += 1
            if count[0] == nth:
                sys.settrace(None)
                raise KeyboardInterrupt
        return None
    def start(k, t):
        if k == 2:
            sys.settrace(tracer)
    statuses.append(run(sc, callback=start).status)
    sys.settrace(None)
stepping = threading.Event()
def ctrl_c():                    # twice, while the master steps (mostly inside FMU code)
    stepping.wait()
    os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGINT)
th = threading.Thread(target=ctrl_c)
th.start()
statuses.append(run(sc.with_values({"stop_time": 30.0}),
                    callback=lambda k, t: k == 5 and stepping.set() or time.sleep(0.0005)).status)
th.join()
r = run(sc)                      # the process goes on normally after them
print(" ".join(statuses), r.status)
"""


def test_ctrl_c_inside_model_code_exits_cleanly():
    """Regression: exit status 0, never SIGABRT/SIGSEGV at interpreter exit (4 processes).

    Also guards the exit-time use-after-free of pythonfmu's static PyState (see
    cosim.fmu.fmi.drop_pythonfmu_state): without that fix about half of the processes,
    interrupted or not, aborted at exit ("corrupted double-linked list" in libgfortran's
    fini) when stdout/stderr are pipes, as here."""
    import os
    import subprocess
    env = dict(os.environ, PYTHONMALLOC="malloc_debug", PYTHONFAULTHANDLER="1")
    procs = [subprocess.Popen([sys.executable, "-c", _CTRL_C_IN_MODEL, str(ROOT),
                               str(SCEN / "dual_arm_motion.toml")], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(4)]
    for p in procs:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, f"exit status {p.returncode}: {err[-2000:]}"
        assert out.split() == ["failed"] * 5 + ["interrupted", "completed"], out
