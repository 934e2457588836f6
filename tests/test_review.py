"""rifi review: the loader against the master's RunResult, metrics against rifi reproduce's
rows, comparison, cut-short (SIGKILL) logs and their recovery, bad files refused (exit 2)."""
from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cosim.review import load as review
from cosim.helpers import jsonable
from cosim.rig import contact_flag, force_error, step_time
from cosim.sim.master import run as master_run
from cosim.review.metrics import case_metrics, step_timing
from cosim.scenario import Scenario

ROOT = Path(__file__).resolve().parent.parent
SINGLE = ROOT / "scenarios" / "single_arm_step.toml"
RIFI = [sys.executable, "-m", "cosim.cli"]


def _theory(sc):
    from cosim.theory.predict import predict
    return predict(sc)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("review")
    base = Scenario.load(SINGLE)
    out = {}
    for k in (0.9, 2.0):
        sc = base.with_values({"stop_time": 0.5, "arm1.kappa": k})
        path = d / f"kappa{k:g}.mcap"
        out[k] = (master_run(sc, path, theory=_theory), path)
    sc = base.with_values({"stop_time": 0.5, "log.topics": ["/arm1/joints"]})
    out["joints_only"] = (master_run(sc, d / "joints.mcap"), d / "joints.mcap")
    out["dir"] = d
    return out


def _cli(*args, cwd=ROOT):
    p = subprocess.run(RIFI + ["review", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                       timeout=120)
    return p.returncode, p.stdout, p.stderr


def test_round_trip_equals_run_result(runs, tmp_path):
    res, path = runs[0.9]
    run = review.load(path)
    assert res.status == "completed" and run.status == res.status and run.message == res.message
    assert run.finished
    np.testing.assert_array_equal(run.time, res.time)      # snapped onto t0 + k h exactly
    w = run["/arm1/wrench"]
    assert w["measured"].shape == (len(res.time), 6)
    np.testing.assert_array_equal(w["measured"], res["plant.wrench"])
    np.testing.assert_array_equal(w["force_error"], res["arm1.force_error"])
    np.testing.assert_array_equal(run["/arm1/joints"]["q"], res["plant.q"])
    np.testing.assert_array_equal(run["/surface/contact"]["in_contact"], res["plant.in_contact"])
    assert run["/arm1/tracking"]["orientation_error"].shape == (len(res.time),)
    s = run.summary()
    assert s["steps"] == len(res.time) and s["simulated"]["end"] == res.t_end
    assert s["topics"]["/arm1/wrench"] == len(res.time) and s["topics"]["/events"] == 2
    assert s["scenario"] == "single_arm_step.toml" and s["rifi_version"]
    assert {f["guid"] for f in s["fmus"].values()} == set(res.guids.values())
    assert s["overrides"] == {"stop_time": 0.5, "arm1.kappa": 0.9}
    assert [e["message"] for e in run.events][0] == res.events[0]["message"]
    sc = run.scenario                                       # the attached TOML + the overrides
    assert isinstance(sc, Scenario) and sc.value("arm1.kappa") == 0.9 and sc.stop_time == 0.5
    # metrics: the report-row glue over the RunResult gives the same numbers
    timing = step_timing(res.scenario.resolved()["events"], res.scenario.value("arm1.xi"))
    want = case_metrics(res.time, {"wrench": res["plant.wrench"], "force_error": force_error(res),
                                   "in_contact": contact_flag(res)}, "step", res.status,
                        t_step=step_time(res.scenario), direction=timing["direction"])
    m = run.metrics()
    for k in ("pre_step_peak_force", "step", "stability"):
        assert jsonable(m[k]) == jsonable(want[k]), k
    assert m["stability"]["stable"] and m["step"]["decay_ratio"] == pytest.approx(1 / 9, rel=1e-6)
    seg, = m["segments"]                   # no theory_segments record: one segment, whole run
    assert seg["predicted"]["stable"] is True and seg["measured"]["stable"] is True and seg["agrees"]
    # CSV: time first, measured[1]..measured[6], values exact
    from cosim.review.report import write_csv
    files = write_csv(run, tmp_path / "csv")
    assert {f.name for f in files} >= {"arm1_wrench.csv", "arm1_joints.csv", "tf.csv", "events.csv"}
    with open(tmp_path / "csv" / "arm1_wrench.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][:8] == ["time"] + [f"measured[{i}]" for i in range(1, 7)] + ["internal[1]"]
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(table[:, 0], res.time)
    np.testing.assert_array_equal(table[:, 1:7], res["plant.wrench"])


def test_reproduce_row_equals_review(tmp_path):
    """The numbers of a `rifi reproduce` run equal what review computes from its MCAP."""
    from cosim.reproduce.runner import figure_cases, run_case
    cases = {c.key: c for c in figure_cases(stop_time=0.5, motion_stop_time=0.4)}
    for key, parts in (("fig07", ("pre_step_peak_force", "step", "stability")), ("fig19", ("tracking",))):
        rec = run_case(cases[key], str(tmp_path))
        m = review.load(tmp_path / rec["mcap"]).metrics()
        assert m["kind"] == cases[key].kind
        for p in parts:
            assert rec[p] is not None and jsonable(m[p]) == rec[p], (key, p)


def test_compare_two_runs_labels_and_plot(runs, tmp_path):
    png = tmp_path / "cmp.png"
    rc, out, err = _cli(runs[0.9][1], runs[2.0][1], "--json", "--plot", png)
    assert rc == 0, err
    rep = json.loads(out)
    assert rep["labels"] == ["arm1.kappa = 0.9", "arm1.kappa = 2"]
    d = [r["metrics"]["step"]["decay_ratio"] for r in rep["runs"]]
    assert d[0] == pytest.approx(1 / 9, rel=1e-6) and d[1] < d[0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    rc, out, _ = _cli(runs[0.9][1], runs[2.0][1])
    assert rc == 0 and "compared:" in out and "arm1.kappa = 2: completed; stable" in out


def test_plot_one_run_draws_noise_as_zero(runs, tmp_path):
    from cosim.review.plot import NOISE_FLOOR, _floor
    y, note = _floor(np.array([1e-15, -2e-15]), 1.0, "mx", "N m")
    assert not y.any() and note.startswith(" = 0 (|mx| < 1e-09 N m") and "2e-15" in note
    y, note = _floor(np.array([0.0, 3.0]), 1e3, "ex", "m")
    assert note == "" and y[1] == 3000.0
    assert NOISE_FLOOR == 1e-9
    from cosim.review.plot import plot
    out = plot([review.load(runs[0.9][1])], tmp_path / "one.png")
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_window_and_topics_restrict(runs, tmp_path):
    rc, out, err = _cli(runs[0.9][1], "--json", "--topics", "/arm1/wrench", "--from", "0.2",
                        "--to", "0.3", "--csv", tmp_path / "c")
    assert rc == 0, err
    s = json.loads(out)["runs"][0]["summary"]
    assert s["topics"] == {"/arm1/wrench": 21} and s["points_in_window"] == 21
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["arm1_wrench.csv"]
    t = np.loadtxt(tmp_path / "c" / "arm1_wrench.csv", delimiter=",", skiprows=1)[:, 0]
    assert t[0] == pytest.approx(0.2) and t[-1] == pytest.approx(0.3) and len(t) == 21
    run = review.load(runs[0.9][1], topics=["/arm1/joints"], t_from=0.1, t_to=0.2)
    assert list(run.topics) == ["/arm1/joints"] and len(run.time) == 21
    rc, _, err = _cli(runs[0.9][1], "--topics", "/nope")
    assert rc == 2 and "/nope" in err and str(runs[0.9][1]) in err


def test_missing_topic_for_metrics_is_refused(runs):
    res, path = runs["joints_only"]
    rc, out, err = _cli(path)
    assert rc == 2 and str(path) in err and "/arm1/wrench" in err and "Traceback" not in err
    m = review.load(path).metrics()
    assert m["not_computable"]["stability"] == ("topic /arm1/wrench is not in the log (the "
                                                "scenario's log.topics leaves it out)")


def test_bad_files_exit_2(runs, tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    rc, _, err = _cli(text)
    assert rc == 2 and str(text) in err and "not an MCAP" in err and "Traceback" not in err
    src = runs[0.9][1]
    with open(src, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    bad = tmp_path / "corrupt.mcap"
    data = bytearray(src.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[mid:mid + 16] = bytes(b ^ 0xFF for b in data[mid:mid + 16])
    bad.write_bytes(bytes(data))
    rc, _, err = _cli(bad)
    assert rc == 2 and str(bad) in err and "corrupt chunk 1" in err and "Traceback" not in err
    rc, _, err = _cli(tmp_path / "absent.mcap")
    assert rc == 2 and "absent.mcap" in err


def test_sigkilled_run_reviewed_and_recovered(tmp_path):
    out = tmp_path / "killed" / "run.mcap"
    out.parent.mkdir()
    p = subprocess.Popen(RIFI + ["run", str(SINGLE), "--set", "stop_time=120", "-o", str(out),
                                 "--quiet"], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    log = None
    try:
        deadline = time.time() + 60
        while time.time() < deadline and p.poll() is None:   # the master writes to a temporary
            files = [f for f in out.parent.iterdir() if f.stat().st_size > 1_200_000]
            if files:                                         # name, renamed when finished
                log = files[0]
                break
            time.sleep(0.02)
    finally:     # the simulator and its log writer process at once (a power cut)
        import os
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    assert log is not None, "the run wrote no log before the deadline"
    size = log.stat().st_size
    rc, text, err = _cli(log)
    assert rc == 0, err
    assert "status: lost" in text and "ends without a summary at t = " in text
    run = review.load(log)
    assert not run.finished and run.status == "lost" and 1.0 < run.last_time < 120
    assert f"at t = {run.last_time:.6g} s" in text
    assert len(run.time) == run.counts["/arm1/wrench"] > 200
    assert run.metrics()["stability"]["reason"] == "decays"   # judged on what the file holds
    rec = tmp_path / "recovered.mcap"
    rc, text, err = _cli(log, "--recover", rec)
    assert rc == 0, err
    with open(rec, "rb") as f:
        reader = make_reader(f)
        summ = reader.get_summary()
        assert summ is not None
        by_topic = {c.topic: summ.statistics.channel_message_counts[i] for i, c in summ.channels.items()}
        assert by_topic == run.counts
        md = {m.name: m.metadata for m in reader.iter_metadata()}
        assert md["run"]["status"] == "lost" and {"scenario", "theory"} <= set(md)
        names = [a.name for a in reader.iter_attachments()]
        assert names == [a[0] for a in run.attachments] and "single_arm_step.toml" in names
    again = review.load(rec)
    assert again.finished and again.status == "lost" and again.last_time == run.last_time
    np.testing.assert_array_equal(again["/arm1/wrench"]["measured"], run["/arm1/wrench"]["measured"])
    assert log.stat().st_size == size


def test_theory_segments_of_a_run_whose_event_lowers_kappa(tmp_path):
    """A real run: kappa = 2 (stable), then an event sets 0.3, below the bound 0.5.  The log
    records one prediction per segment (cosim.theory.predict.segments), and review sets each
    beside what was measured in it: stable then unstable, both agreeing."""
    from cosim.cli import _theory_fn
    text = SINGLE.read_text().replace("stop_time = 1.0", "stop_time = 2.0") + (
        '[[events]]\nt = 0.6\nset = { "arm1.kappa" = 0.3 }\nmessage = "kappa below the bound"\n')
    path = tmp_path / "seg.toml"
    path.write_text(f'fmu_dir = "{ROOT / "fmus" / "dist"}"\n' + text)
    sc = Scenario.load(path)
    out = tmp_path / "seg.mcap"
    res = master_run(sc, out, theory=_theory_fn(), history=False)
    assert res.status == "diverged"
    run = review.load(out)
    assert [s["t0"] for s in run.metadata["theory_segments"]["json"]] == [0.0, 0.6]
    a, b = run.metrics()["segments"]
    assert a["changed"] == [] and a["predicted"]["stable"] is True
    assert a["measured"]["stable"] is True and a["agrees"] is True
    assert b["changed"] == ["arm1.kappa"] and b["predicted"]["stable"] is False
    assert b["predicted"]["spectral_radius"] > 1
    assert b["measured"]["stable"] is False and b["agrees"] is True
