"""The SignalSource FMU (fmus/signal_source.py): each shape against its formula, in-process and
as a built FMU in fmpy; the shipped examples driven by it (a sinusoidal force on the single arm,
a table of set-points and a ramp of internal force on the dual arm): logged, tracked, predicted."""

import math
from pathlib import Path

import numpy as np
import pytest

from fmus.errors import FmuError
from fmus.signal_source import N_OUTPUTS, Signal, parse_table

pytestmark = pytest.mark.usefixtures("fmus_built")
ROOT = Path(__file__).resolve().parent.parent


def _vec(**kw):
    v = [0.0] * N_OUTPUTS
    for k, x in kw.items():
        v[int(k[1:]) - 1] = x
    return tuple(v)


T = np.arange(0, 401) * 0.005


@pytest.mark.parametrize("shape,formula", [
    ("constant", lambda t: -3.0),
    ("step", lambda t: -3.0 + 5.0 * (t >= 0.1)),
    ("ramp", lambda t: -3.0 + 5.0 * min(max((t - 0.1) / 0.5, 0.0), 1.0)),
    ("sine", lambda t: -3.0 + (5.0 * math.sin(2 * math.pi * 2.0 * (t - 0.1) + 0.3) if t >= 0.1 else 0.0)),
])
def test_each_shape_is_its_formula(shape, formula):
    s = Signal(shape=shape, offset=_vec(y3=-3.0), amplitude=_vec(y3=5.0), t_start=0.1, duration=0.5,
               frequency=2.0, phase=0.3)
    got = np.array([s.at(t) for t in T])
    assert np.array_equal(got[:, 2], [formula(t) for t in T])
    assert not got[:, [0, 1, 3, 4, 5, 6]].any()


def test_a_table_interpolates_holds_and_steps():
    s = Signal(shape="table", offset=_vec(y3=7.0),
               table="time, a, b\n0.1, 0, 1\n0.3, 2, 1\n0.3, 5, -1\n0.5, 5, 0\n")
    at = {t: s.at(t) for t in (0.0, 0.1, 0.2, 0.29999, 0.3, 0.4, 1.0)}
    assert at[0.0][:3] == [0.0, 1.0, 7.0]                 # before the first row: the first row
    assert at[0.2][:2] == pytest.approx([1.0, 1.0])       # linear between rows
    assert at[0.29999][0] == pytest.approx(2.0, abs=1e-3)
    assert at[0.3][:2] == [5.0, -1.0]                     # a repeated time is a step
    assert at[0.4][:2] == pytest.approx([5.0, -0.5])
    assert at[1.0][:2] == [5.0, 0.0]                      # after the last row: held


@pytest.mark.parametrize("text,why", [
    ("time,a\n0,1\n-1,2", "before the previous row"),
    ("0,1\n1,x", "not a row of numbers"),
    ("0," + ",".join(["1"] * 8), "1..7 values"),
    ("0,1\n1,1,2", "the first row has 1"),
    ("0,nan", "not finite"),
    ("time,a", "no rows"),
])
def test_a_bad_table_names_its_row(text, why):
    with pytest.raises(FmuError, match=why):
        parse_table(text)


def test_the_fmu_gives_the_formula_at_every_communication_point():
    from fmpy import simulate_fmu

    import build_fmus
    r = simulate_fmu(str(build_fmus.DIST / "SignalSource.fmu"), start_time=0.0, stop_time=2.0, output_interval=0.005,
                     start_values={"shape": "sine", "amplitude[3]": 5.0, "offset[3]": -20.0,
                                   "frequency": 2.0, "t_start": 0.1}, output=["y[3]", "y[1]"])
    # at t_k = k h from the step count (fmpy's own time column adds h up: it drifts by ~1e-14 s)
    want = [-20.0 + (5.0 * math.sin(2 * math.pi * 2.0 * (t - 0.1)) if t >= 0.1 else 0.0)
            for t in np.arange(len(r)) * 0.005]
    assert np.max(np.abs(r["y[3]"] - want)) < 1e-12 and not r["y[1]"].any()


def test_the_sine_example_is_logged_tracked_and_predicted(tmp_path):
    from cosim.review.load import load
    from cosim.scenario import Scenario
    from cosim.sim.master import run
    from cosim.theory.predict import predict
    sc = Scenario.load(ROOT / "scenarios" / "single_arm_sine.toml")
    res = run(sc, out=tmp_path / "s.mcap")
    assert res.ok, res.message
    log = load(tmp_path / "s.mcap")
    y = log["/signals/force"]["y"]
    t = log.time
    want = -20.0 + np.where(t >= 0.1, 5.0 * np.sin(2 * np.pi * 2.0 * (t - 0.1)), 0.0)
    assert np.max(np.abs(y[:, 2] - want)) < 1e-12
    # the controller's desired wrench is the source's output at the same sample (eq. 24)
    assert np.array_equal(log["/arm1/wrench"]["internal_desired"], y[:, :6])
    # and the measured normal force follows it: within 5 N of -20 N +- 5 N after 0.5 s
    f = log["/arm1/wrench"]["measured"][:, 2]
    late = t > 0.5
    assert np.max(np.abs(f[late] - y[late, 2])) < 5.0
    assert -27.0 < f[late].min() < -19.0 < -13.0 < f[late].max() < -10.0
    th = predict(sc)
    assert th.model == "compliant-linearised" and th.stable and "signal sources feed arm1.xi" in th.note


def test_the_dual_table_example_tracks_below_the_papers_claims(tmp_path):
    """Section V-C's claims (1 mm, 1 deg) hold for the table-driven motion (measured 0.15 mm,
    0.015 deg), and the internal force follows the ramp to 20 N."""
    from cosim.sim.master import run
    res = run(ROOT / "scenarios" / "dual_arm_table.toml", signals=("arm1.xi_measured",))
    assert res.ok, res.message
    assert res["arm1.position_error"].max() < 1e-3 * 0.5
    assert np.degrees(res["arm1.orientation_error"].max()) < 0.1
    xi, t = res["arm1.xi_measured"][:, 0], res.time
    # within the paper's 20 % band of 20 N while the rod moves (measured 18.8 .. 22.1 N), and
    # settled at rest between the motions and after them (measured within 0.006 N)
    assert 16.0 < xi[t >= 1.5].min() and xi[t >= 1.5].max() < 24.0
    rest = ((t >= 2.5) & (t <= 3.0)) | (t >= 5.3)
    assert np.max(np.abs(xi[rest] - 20.0)) < 0.05
    assert res["arm1.setpoint"][res.time >= 3.0][0][:3].tolist() == [0.65, 0.15, 0.45]


def test_a_csv_table_file_in_fmpys_layout_drives_the_run_and_travels_into_the_ssp(tmp_path):
    """`table_file` (fmpy's --input-file layout) is read into the source's `table` when the
    scenario loads: the run follows it, and the exported SSP carries the table inline."""
    import zipfile

    from cosim.cli import main
    from cosim.export.ssp import export_ssp
    from cosim.scenario import Scenario
    from cosim.sim.master import run
    text = (ROOT / "scenarios" / "single_arm_sine.toml").read_text()
    text = text.replace('shape = "sine"', 'shape = "table"\ntable_file = "force.csv"')
    (tmp_path / "s.toml").write_text(text)
    (tmp_path / "force.csv").write_text("time,fx,fy,fz\n0.0,0,0,0\n0.1,0,0,0\n0.6,0,0,-20\n")
    sc = Scenario.load(tmp_path / "s.toml")
    assert sc.value("force.table").startswith("time,fx,fy,fz")
    res = run(sc)
    assert res.ok and res["force.y"][res.time >= 0.6][:, 2].tolist() == [-20.0] * int(
        (res.time >= 0.6).sum())
    assert res["force.y"][60, 2] == pytest.approx(-20.0 * (0.3 - 0.1) / 0.5)   # t = 0.3 s: on the ramp
    ssp = export_ssp(sc, tmp_path / "s.ssp")
    with zipfile.ZipFile(ssp) as z:
        assert any("0.6,0,0,-20" in z.read(n).decode(errors="replace") for n in z.namelist()
                   if n.endswith((".ssd", ".ssv")))
    # a missing file or both keys: exit 2 naming the key
    (tmp_path / "bad.toml").write_text(text.replace("force.csv", "nothere.csv"))
    assert main(["run", str(tmp_path / "bad.toml"), "--no-log"]) == 2


def test_a_bad_table_is_refused_before_any_fmu_starts(tmp_path):
    from cosim.cli import main
    text = (ROOT / "scenarios" / "dual_arm_table.toml").read_text()
    (tmp_path / "t.toml").write_text(text.replace("3.0, 0.65", "2.9, 0.65"))   # time goes back
    assert main(["run", str(tmp_path / "t.toml"), "-o", str(tmp_path / "x.mcap")]) == 2
    assert not (tmp_path / "x.mcap").exists()


def test_signal_tracking_recovers_a_known_gain_and_lag():
    from cosim.review.metrics import signal_tracking
    t = np.arange(0, 2.0, 0.005)
    w = 2 * np.pi * 2.0 * t
    desired = np.zeros((t.size, 6))
    measured = np.zeros((t.size, 6))
    desired[:, 2] = -20 + 5 * np.sin(w)
    measured[:, 2] = -18 + 0.8 * 5 * np.sin(w - 0.3)
    m = signal_tracking(t, measured, desired, 0.0, 2.0)
    assert m["gain"] == pytest.approx(0.8, rel=1e-9) and m["phase_lag"] == pytest.approx(0.3, rel=1e-9)
    err = np.abs(measured[:, 2] - desired[:, 2])
    assert m["peak_error"] == pytest.approx(err.max()) and m["rms_error"] == pytest.approx(np.sqrt((err ** 2).mean()))


def test_review_of_the_sine_run_reports_tracking_not_step_metrics(tmp_path):
    from cosim.review.load import load
    from cosim.sim.master import run
    run(ROOT / "scenarios" / "single_arm_sine.toml", out=tmp_path / "s.mcap")
    m = load(tmp_path / "s.mcap").metrics()
    assert m["kind"] == "signal" and m.get("step") is None and "stability" not in m
    sg = m["signal"]
    # measured: gain 0.848, lag 0.279 rad (16 deg, 22 ms) at 2 Hz; RMS 3.1 N with the offset
    assert 0.75 < sg["gain"] < 0.95 and 0.15 < sg["phase_lag"] < 0.4
    assert 2.0 < sg["rms_error"] < sg["peak_error"] < 6.0
