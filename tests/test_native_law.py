"""controllers.native (the impedance law compiled: eq. 8, the kinematics, eqs. 14-17, 11, 18, 19
and 24 in one C++ call) against the Python law of controllers/impedance.py, which it replaces
from the second sample on for the kappa form with the ratios and a diagonal D_bar.

The two make the same operations in the same order but for three: Eigen's LU of J against
LAPACK's dgesv, Eigen's 3x3 and 6x6 products against OpenBLAS's (which may fuse a multiply-add),
and the sum J^T df. So they agree to rounding, not to the bit; the tolerances are
|x - x_ref| <= tol * max(1, |x_ref|_max) per output, measured (2026-12-24) on the sequences
below:

* torques and diagnostics of one sample from the same history: 1e-12 (measured <= 5.8e-15);
* a closed loop (dual_arm_motion in-process, 2.5 s): q 1e-12 rad (measured 3.7e-16), torques,
  wrenches and the estimate 1e-8 (measured <= 1.1e-10: the rigid grasp turns a rounding of the
  torque into a constraint force, as in tests/test_native_dynamics.py).
"""

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from controllers import native
from controllers.errors import ControllerError
from controllers.impedance import ArmController, ControllerParams, PeerData
from plant.dual_arm_object import DualArmObject, DualArmObjectParams
from plant.layout import (BALL_TIP_TOOL, BASE1, BASE2, GRASP1, GRASP2, GRASP_TOOL, OBJECT_POSE_42,
                          SURFACE_Q0)

pytestmark = pytest.mark.usefixtures("native_law_built")
ROOT = Path(__file__).resolve().parent.parent
rng = np.random.default_rng(29)


def both(monkeypatch, params):
    """(compiled, Python) controllers of the same parameters."""
    fast = ArmController(params)
    monkeypatch.setenv("RIFI_NATIVE", "0")
    ref = ArmController(params)
    monkeypatch.delenv("RIFI_NATIVE")
    assert fast._fast is not None and ref._fast is None
    return fast, ref


def close(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    err = np.abs(a - b).max() / max(1.0, np.abs(b).max())
    assert err <= tol, f"{what}: {err:.3g} > {tol:g}"
    return err


def dual_params():
    return [ControllerParams(mode="dual", arm_index=i + 1, base=(BASE1, BASE2)[i], tool=GRASP_TOOL,
                             grasp=(GRASP1, GRASP2)[i]) for i in range(2)]


def test_single_arm_sample_by_sample(monkeypatch):
    """Single mode (eq. 24) through a hold, a set-point change and the motion, with saturation:
    each sample from the same inputs; the compiled law runs from the second sample on."""
    fast, ref = both(monkeypatch, ControllerParams(tool=BALL_TIP_TOOL, motion_duration=0.1,
                                                   tau_max=np.full(6, 40.0)))
    goal = (ref.ee_pose(SURFACE_Q0) + np.r_[0.02, -0.01, 0.01, 0, 0, 0, 0]).tolist()
    q, used, saturated = SURFACE_Q0.copy(), 0, 0
    for k in range(40):
        q = q + 1e-3 * rng.normal(size=6)
        f = (rng.normal(size=6) * 5).tolist()
        sp = [0.0] * 7 if k < 5 else goal
        xi = [0.0, 0.0, -10.0, 0.0, 0.0, 0.0]
        ql = q.tolist()
        assert fast.ee_pose_list(ql) == ref.ee_pose_list(ql)        # the same placement
        tau, d = fast.evaluate_flat(ql, f, None, None, list(sp), list(xi))
        tau_r, d_r = ref.evaluate_flat(ql, f, None, None, list(sp), list(xi))
        used += fast._pending[4]
        saturated += any(abs(t) == 40.0 for t in tau_r)
        close(tau, tau_r, 1e-12, f"tau at sample {k}")
        close(d, d_r, 1e-12, f"diagnostics at sample {k}")
        fast.commit()
        ref.commit()
    assert used == 39 and saturated > 0


def test_dual_arms_sample_by_sample(monkeypatch):
    """Dual mode (eqs. 14-17, 19), both arms, evaluate() and evaluate_flat() alike."""
    plant = DualArmObject(DualArmObjectParams())
    out = plant.outputs()
    pairs = [both(monkeypatch, p) for p in dual_params()]
    qs = [out.q1.copy(), out.q2.copy()]
    for k in range(30):
        qs = [q + 1e-4 * rng.normal(size=6) for q in qs]
        f = (rng.normal(size=(2, 6)) * 5).tolist()
        sp = [0.0] * 7 if k < 3 else list(OBJECT_POSE_42)
        xi = [20.0, 1.0, 0.0, 0.0, 0.1, 0.0]
        ee = [pairs[i][1].ee_pose_list(qs[i].tolist()) for i in range(2)]
        for i, (fast, ref) in enumerate(pairs):
            args = (qs[i].tolist(), f[i], f[1 - i], ee[1 - i], list(sp), list(xi))
            tau, d = fast.evaluate_flat(*args)
            tau_r, d_r = ref.evaluate_flat(*args)
            close(tau, tau_r, 1e-12, f"arm {i + 1} tau at sample {k}")
            close(d, d_r, 1e-12, f"arm {i + 1} diagnostics at sample {k}")
            tau_e, diag = fast.evaluate(qs[i], f[i], PeerData(f[1 - i], ee[1 - i]), sp, xi)
            assert tau_e.tolist() == tau and diag["H_hat"].tolist() == d[29:35]
            assert fast._pending[4] == (k > 0)
            fast.commit()
            ref.commit()


def test_closed_loop_dual_arm_motion(monkeypatch):
    """The scenario the benchmark times, in-process, with the compiled law and with the Python
    law (the plant's compiled loop in both)."""
    from benchmarks.cosim_paths import run_inprocess
    from cosim.scenario import Scenario
    sc = Scenario.load(ROOT / "scenarios" / "dual_arm_motion.toml")
    fast = run_inprocess(sc)
    monkeypatch.setattr(native, "_MODULE", [None])               # the Python law
    ref = run_inprocess(sc)
    close(fast["q1"], ref["q1"], 1e-12, "q1")
    close(fast["q2"], ref["q2"], 1e-12, "q2")
    for key in ("tau1", "tau2", "wrench1", "wrench2", "internal_wrench1", "H_hat1"):
        close(fast[key], ref[key], 1e-8, key)


def test_state_and_a_change_of_form_move_the_history(monkeypatch):
    """get_state / set_state and set_params to a form the compiled law does not cover take the
    history of eq. 8 back to the Python estimator, and back again: the run is the Python law's."""
    p = ControllerParams(tool=BALL_TIP_TOOL)
    fast, ref = both(monkeypatch, p)
    qs = [SURFACE_Q0 + 1e-3 * rng.normal(size=6) for _ in range(30)]

    def run(c, part):
        return [c.step(q, np.ones(6))[0] for q in part]

    close(run(fast, qs[:8]), run(ref, qs[:8]), 1e-12, "before")
    assert fast._hist_native
    s = fast.get_state()                       # the history handed back, then used again
    assert not fast._hist_native
    np.testing.assert_allclose(s.tde.q_prev, ref.get_state().tde.q_prev, rtol=0, atol=0)
    diag = p.replace(impedance_form="diagonal", m_trans=30.0)
    for c in (fast, ref):
        c.set_params(diag)
    close(run(fast, qs[8:14]), run(ref, qs[8:14]), 1e-12, "diagonal form")
    assert not fast._hist_native and fast._fast_on is False
    for c in (fast, ref):
        c.set_params(p)
    close(run(fast, qs[14:22]), run(ref, qs[14:22]), 1e-12, "kappa again")
    assert fast._hist_native
    other = ArmController(p)
    other.set_state(s)                         # a saved state into a fresh controller
    fast.set_state(s)
    np.testing.assert_array_equal(run(other, qs[8:12]), run(fast, qs[8:12]))


def test_a_singular_jacobian_on_the_compiled_path_raises_the_python_error():
    """Near the wrist singularity the compiled law declines the sample and the Python law
    raises its error (with q), whatever sample it is."""
    ctrl = ArmController(ControllerParams(tool=BALL_TIP_TOOL))
    for _ in range(3):
        ctrl.step(SURFACE_Q0, np.zeros(6))
    assert ctrl._hist_native
    q = SURFACE_Q0.copy()
    q[4] = 0.0
    with pytest.raises(ControllerError, match="singular"):
        ctrl.evaluate_flat(q.tolist(), [0.0] * 6, None, None, [0.0] * 7, [0.0] * 6)


def test_a_missing_or_refused_library_is_the_python_law(monkeypatch, tmp_path):
    monkeypatch.setattr(native.LIBRARY, "RECORD", tmp_path / "_rifi_law.json")
    monkeypatch.setattr(native, "_MODULE", [])
    assert native.record() is None and not native.available()
    assert ArmController(ControllerParams())._fast is None
    assert not list(tmp_path.iterdir())                          # nothing was compiled
    bad = tmp_path / f"_rifi_law-bad{native.SUFFIX}"
    bad.write_bytes(b"not an ELF file")
    monkeypatch.setattr(native.LIBRARY, "library_path", lambda: bad)
    monkeypatch.setattr(native, "_MODULE", [])
    assert native.load() is None
    c = ArmController(ControllerParams())
    assert c._fast is None
    for _ in range(3):
        c.step(SURFACE_Q0, np.zeros(6))                          # the Python law runs


def test_forms_the_compiled_law_does_not_cover_run_the_python_law():
    assert ArmController(ControllerParams(D_bar=np.diag(np.arange(1.0, 7.0))))._fast is None
    c = ArmController(ControllerParams(impedance_form="diagonal"))
    assert c._fast is not None and not c._fast_on
    c = ArmController(ControllerParams(B_full=np.eye(6), K_full=np.eye(6)))
    assert not c._fast_on


def test_the_controller_fmu_bundles_and_uses_the_law(tmp_path):
    """The ArmController FMU carries the law in its bundled controllers/native/build/ (with the
    source and the header its record is checked against) and runs it there, in a fresh process
    (the FMU's own package, not this checkout's)."""
    import build_fmus
    path = build_fmus.build_all(models=["ArmController"], log=lambda *a: None)["ArmController"]
    rec = native.record()
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert any(n.endswith(f"/controllers/native/build/{rec['library']}") for n in names)
    for src in (*native.SOURCES, *native.HEADERS):
        assert any(n.endswith(f"/{src.parent.parent.name}/native/{src.name}") for n in names), src
    script = f"""
import sys
from fmpy import simulate_fmu
simulate_fmu({str(path)!r}, stop_time=0.05, step_size=0.005, output=['tau'])
mods = [m for n, m in sys.modules.items() if n.endswith("controllers.native") and n.startswith("rifi_")]
print(len(mods), all(m._MODULE and m._MODULE[0] is not None for m in mods), mods[0].__file__)
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr
    n, used, where = run.stdout.split()
    assert n == "1" and used == "True" and str(ROOT) not in where, run.stdout


def test_the_law_reads_arrays_of_any_layout():
    """The trajectory's rotation may be a strided view (a transpose): the law reads it in C
    order, as the Python law's numpy does."""
    ctrl = ArmController(ControllerParams(tool=BALL_TIP_TOOL))
    for _ in range(3):
        ctrl.step(SURFACE_Q0, np.zeros(6))
    row = list(ctrl._samples(ctrl._traj))
    q = SURFACE_Q0.tolist()
    args = (q, [1.0] * 6, None, None, [0.0] * 6)
    R = np.asarray(row[2])
    Rt = np.ascontiguousarray(R.T).T                     # R's numbers, Fortran order
    assert not Rt.flags.c_contiguous
    ctrl._history_to_native()
    a = ctrl._fast.law(*args, row[0], row[1], R, row[3], row[4])
    b = ctrl._fast.law(*args, row[0], row[1], Rt, row[3], row[4])
    c = ctrl._fast.law(*args, row[0], row[1], R.ravel().tolist(), row[3], row[4])
    assert a == b == c
    with pytest.raises(ValueError, match="R_d"):
        ctrl._fast.law(*args, row[0], row[1], [0.0] * 8, row[3], row[4])
