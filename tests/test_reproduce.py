"""`rifi reproduce` on a shortened subset: the report's tables and sentences come from the runs.

Runs on the built FMUs: Fig. 7 (ball tip, kappa = 0.9), Fig. 19 (dual-arm motion), the Theorem 1
kappa bound and the point-contact diagonal bound (a widened bracket and a probe around it) with a
short horizon, then checks that
- the Fig. 19 run meets the paper's tracking claims (section V-C: < 1 mm, < 1 deg, +-20 %);
- every number of the report's rows equals the result records, and the records equal metrics
  recomputed from the MCAP the run wrote (read back with the mcap reader);
- every finding's sentence is in the report, and flipping its outcome makes the report say the
  opposite; changing a result changes the finding;
- each distinct shape of rerun command, run through the CLI, gives the record's number;
- `rifi reproduce` exits 1 and names the row when an experiment fails.
"""
import shlex
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.review.metrics import step_metrics

ROOT = Path(__file__).resolve().parent.parent
FMUS = ROOT / "fmus" / "dist"
pytestmark = pytest.mark.skipif(
    not all((FMUS / f"{m}.fmu").is_file() for m in ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant")),
    reason="built FMUs missing: run `rifi build` (make test builds them)")


@pytest.fixture(scope="module")
def subset(tmp_path_factory):
    from dataclasses import replace

    from cosim.reproduce import experiments as X
    from cosim.reproduce import runner as R
    out = tmp_path_factory.mktemp("reproduce")
    cases = [c for c in X.figure_cases(stop_time=0.6, motion_stop_time=2.2) if c.key in ("fig07", "fig19")]
    bounds = {b.key: b for b in X.bound_cases(horizon=0.8, rtol=0.01, compliant=False)}
    # the point-contact diagonal row from a bracket whose ends are both stable: widened once (--expand)
    pt = bounds["T1_diagonal_point"]
    pt = replace(pt, spec=replace(pt.spec, lo=0.5, hi=1.0, rtol=0.02, expand=2), verify=(0.8,))
    res = R.reproduce(out, jobs=1, cases=cases, bounds=[bounds["T1_kappa"], pt], followup=False)
    return out, res


def _table_rows(md, header_start):
    """Rows (lists of cells) of the markdown table whose header starts with header_start."""
    lines = md.splitlines()
    i = next(n for n, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_files_written(subset):
    out, res = subset
    for name in ("report.md", "results.json", "fig07.png", "fig19.png", "mcap/fig07.mcap", "mcap/fig19.mcap"):
        assert (out / name).is_file(), name
    assert list((out / "mcap" / "T1_kappa").glob("probe*.mcap"))  # every probe has its MCAP
    assert json.loads((out / "results.json").read_text())["runs"][0]["key"] == "fig07"


def test_fig19_tracking_claims(subset):
    """Section V-C: position error < 1 mm, orientation < 1 deg, internal force within +-20 %."""
    _, res = subset
    r = next(r for r in res["runs"] if r["key"] == "fig19")
    assert r["status"] == "completed"
    t = r["tracking"]
    assert t["max_position_error"] < 1e-3 and t["true_max_position_error"] < 1e-3
    assert t["max_orientation_error"] < math.radians(1.0)
    assert max(abs(t["force_band"][0]), abs(t["force_band"][1])) <= 0.20
    assert all(t["meets_claims"].values())


def test_rigid_bound_row(subset):
    from cosim.reproduce.report import bound_row, fmt
    out, res = subset
    b = next(b for b in res["bounds"] if b["key"] == "T1_kappa")
    assert abs(b["simulated"]["bound"] - 0.5) / 0.5 < 0.02  # Theorem 1, kappa* = 0.5
    md = (out / "report.md").read_text()
    rows = _table_rows(md, "| row | theory")
    row = next(r for r in rows if r[0] == b["label"])
    cells = bound_row(b)
    assert row[1] == cells["theory"] == fmt(b["theory"]["bound"])
    assert row[3] == cells["simulated"] == fmt(b["simulated"]["bound"])
    assert row[4] == fmt(100 * (b["simulated"]["bound"] - b["theory"]["bound"]) / b["theory"]["bound"], 3)
    assert row[5] == f"[{fmt(b['simulated']['bracket'][0])}, {fmt(b['simulated']['bracket'][1])}]"
    assert row[6] == str(len(b["simulated"]["runs"]))
    assert b["command"] in md  # the command that reruns the row


def test_oscillation_row_from_mcap(subset):
    """The Fig. 7 row equals the record, and the record equals the metrics of the MCAP read back."""
    from mcap.reader import make_reader

    from cosim.log.protobuf import message_dict
    from cosim.reproduce.report import fmt
    out, res = subset
    r = next(r for r in res["runs"] if r["key"] == "fig07")
    t, fz = [], []
    with open(out / r["mcap"], "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages(topics=["/surface/contact"]):
            t.append(msg.log_time * 1e-9)
            fz.append(message_dict(schema, ch, msg)["wrench"][2])     # protobuf or JSON
    m = step_metrics(np.array(t), -np.array(fz), 0.1)  # the step is -20 N along z
    assert m.overshoot == pytest.approx(r["step"]["overshoot"], rel=1e-9, abs=1e-12)
    assert m.decay_ratio == pytest.approx(r["step"]["decay_ratio"], rel=1e-9, abs=1e-12)
    assert m.settling_time == pytest.approx(r["step"]["settling_time"], rel=1e-9)
    assert r["overrides"]["plant.contact_model"] == "compliant"  # the ball tip, not the weld
    rows = _table_rows((out / "report.md").read_text(), "| figure | set-up")
    row = next(x for x in rows if x[0] == "7")
    assert row[1].startswith("ball tip")
    assert row[3] == fmt(100 * r["step"]["overshoot"], 3)
    assert row[4] == fmt(r["step"]["settling_time"], 3)
    assert row[5] == fmt(r["step"]["decay_ratio"], 3)
    assert row[6] == fmt(r["theory"]["stable"]) and row[7] == fmt(r["stability"]["stable"])


def test_tracking_row(subset):
    from cosim.reproduce.report import fmt
    out, res = subset
    r = next(r for r in res["runs"] if r["key"] == "fig19")
    rows = _table_rows((out / "report.md").read_text(), "| figure | link")
    row = next(x for x in rows if x[0] == "19")
    t = r["tracking"]
    assert row[3] == fmt(1e3 * t["max_position_error"], 3)
    assert row[4] == fmt(math.degrees(t["max_orientation_error"]), 3)
    assert row[7] == f"[{fmt(100 * t['force_band'][0], 3)}, {fmt(100 * t['force_band'][1], 3)}]"


def test_report_numbers_follow_the_records(subset):
    """Change a record, and the report changes with it: the tables are generated, not typed."""
    from cosim.reproduce.findings import findings
    from cosim.reproduce.report import render_report
    _, res = subset
    res2 = json.loads(json.dumps(res))
    b = next(b for b in res2["bounds"] if b["key"] == "T1_kappa")
    b["simulated"]["bound"] = 0.8
    r = next(r for r in res2["runs"] if r["key"] == "fig07")
    r["step"]["decay_ratio"] = 0.4321
    res2["findings"] = findings(res2)
    md = render_report(res2)
    row = next(x for x in _table_rows(md, "| row | theory") if x[0] == b["label"])
    assert row[3] == "0.8" and row[4] == "60"
    assert next(x for x in _table_rows(md, "| figure | set-up") if x[0] == "7")[5] == "0.432"
    # the conclusions follow: 60 % from the theory, on the paper's experiment
    by = {f["name"]: f for f in res2["findings"]}
    assert by["T1_kappa.sim_vs_theory"]["outcome"] is False
    assert by["T1_kappa.sim_vs_paper_experiment"]["outcome"] is True
    assert "0.5 (60 % apart): they **differ**" in md
    assert "paper theory (quoted)" in md and "paper experiment (quoted)" in md


def test_every_finding_flips(subset):
    """Each finding's sentence is in the report; with its outcome flipped the report says the opposite."""
    from cosim.reproduce.report import render_report, sentence
    out, res = subset
    md = (out / "report.md").read_text()
    names = {f["name"] for f in res["findings"]}
    assert {"T1_kappa.sim_vs_theory", "T1_diagonal_point.sim_vs_theory", "T1_diagonal.others_match_paper_theory",
            "free_space.with_friction", "free_space.without_friction", "fig07.stability_as_predicted",
            "fig19.tracking_claims", "pre_step_quiet", "default_contact.figures_above_bound"} <= names
    for i, f in enumerate(res["findings"]):
        assert sentence(f) in md, f["name"]
        if f["outcome"] is None:
            continue
        res2 = json.loads(json.dumps(res))
        res2["findings"][i]["outcome"] = not f["outcome"]
        md2 = render_report(res2)
        assert sentence(res2["findings"][i]) in md2 and sentence(f) not in md2, f["name"]
        assert sentence(res2["findings"][i]) != sentence(f)


def _cli(command, *extra):
    from cosim.cli import main
    argv = shlex.split(command)
    assert argv[0] == "rifi"
    return main(argv[1:] + list(extra))


def test_rerun_commands_rerun_their_rows(subset, tmp_path, monkeypatch, capsys):
    """One command of each shape, through the CLI, gives the number of its record."""
    from cosim.review import load as review
    out, res = subset
    monkeypatch.chdir(ROOT)
    by = {b["key"]: b for b in res["bounds"]}
    for key in ("T1_kappa", "T1_diagonal_point"):  # kappa; ray + widened bracket (--expand)
        b = by[key]
        assert ("--expand" in b["command"]) == (key == "T1_diagonal_point")
        capsys.readouterr()
        assert _cli(b["command"], "--json", "--quiet") == 0
        d = json.loads(capsys.readouterr().out)
        assert d["bound"] == pytest.approx(b["simulated"]["bound"], rel=1e-12)
        assert d["n_runs"] == b["simulated"]["n_runs"]
    probe = by["T1_diagonal_point"]["verify"][0]  # a probe around the bound: rifi run, verdict by review
    monkeypatch.chdir(tmp_path)
    cmd = probe["command"].replace("scenarios/", f"{ROOT}/scenarios/")
    assert _cli(cmd, "--quiet") in (0, 1)
    assert review.load(tmp_path / Path(cmd.split()[-1]).name).metrics()["stability"]["stable"] == probe["stable"]
    fig = next(r for r in res["runs"] if r["key"] == "fig07")  # a figure: rifi run, numbers by review
    cmd = fig["command"].replace("scenarios/", f"{ROOT}/scenarios/")
    assert _cli(cmd, "--quiet") == 0
    m = review.load(tmp_path / "fig07.mcap").metrics()
    assert m["step"]["overshoot"] == pytest.approx(fig["step"]["overshoot"], rel=1e-9)
    alt = res["setup"]["alternatives"][1]  # a set-up's theory: rifi theory
    monkeypatch.chdir(ROOT)
    capsys.readouterr()
    assert _cli(alt["command"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["diagonal_bound"]["m_trans"] == pytest.approx(alt["diagonal_bound"][0], rel=1e-12)


def test_setup_alternatives_are_computed(subset):
    """The theory's diagonal bound at other rod-down poses ((41.6, 1.50) and (50.7, 1.83))."""
    _, res = subset
    alts = {tuple(round(x) for x in a["q0_deg"]): a["diagonal_bound"] for a in res["setup"]["alternatives"]}
    assert alts[(0, 45, -180, 0, -45, 0)] == pytest.approx([41.6, 1.50], abs=0.06)
    assert alts[(0, 50, -170, 0, -60, 0)] == pytest.approx([50.7, 1.83], abs=0.06)
    fs = res["setup"]["free_space"]
    assert fs["with_friction"] < 1.0 < fs["without_friction"]


def test_exit_status_names_the_failed_row(tmp_path, monkeypatch, capsys):
    from dataclasses import replace

    from cosim.reproduce import experiments as X
    from cosim.cli import main
    b = next(b for b in X.bound_cases(horizon=0.6, compliant=False) if b.key == "T1_kappa")
    bad = replace(b, key="T1_kappa_bad", spec=replace(b.spec, lo=1.0, hi=1.2))  # both ends stable
    monkeypatch.setattr(X, "bound_cases", lambda **kw: [bad])
    monkeypatch.setattr(X, "figure_cases", lambda **kw: [])
    assert main(["reproduce", "--quick", "--quiet", "--jobs", "1", "-o", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert "T1_kappa_bad" in err and "does not bracket" in err
    assert "**T1_kappa_bad** could not be produced" in (tmp_path / "r" / "report.md").read_text()


def test_experimental_sets_are_verified_rows_and_findings():
    """scenarios/experimental_sets.toml becomes two FMU bisection rows per set-up, and the finding
    of each set-up is decided by those rows' bounds against the paper's experiment (10 %)."""
    import tomllib

    import cosim.reproduce.experiments as X
    from cosim.reproduce.findings import findings
    from cosim.reproduce.report import render_report, sentence
    sets = tomllib.loads(X.EXPERIMENTAL_SETS.read_text())
    cases = {c.key: c for c in X.experimental_set_cases()}
    assert set(cases) == {"E1_kappa_set", "E1_diagonal_set", "E2_kappa_set", "E2_diagonal_set"}
    for key, c in cases.items():
        setup = "single" if key.startswith("E1") else "dual"
        assert all(c.spec.overrides[k] == v for k, v in sets[setup]["set"].items())
    ray1, ray2 = [36.0, 1.3], [18.0, 0.6, 18.0, 0.6]

    def row(key, form, paper, bound, ray=None, th=1):
        return {"key": key, "form": form, "paper": paper, "theorem": th, "contact": "experimental_set",
                "label": key, "ray": ray, "command": "rifi bound ...", "simulated": {"bound": bound, "n_runs": 3}}
    res = {"runs": [], "experimental_sets": sets,
           "bounds": [row("E1_kappa_set", "kappa", "T1_kappa", 0.85), row("E1_diagonal_set", "diagonal",
                      "T1_diagonal", 21.0 / 36.0, ray1),
                      row("E2_kappa_set", "kappa", "T2_kappa", 0.45, th=2),
                      row("E2_diagonal_set", "diagonal", "T2_diagonal", 0.7, ray2, th=2)]}
    res["findings"] = findings(res)
    by = {f["name"]: f for f in res["findings"]}
    assert by["E1.reproduces_experiment"]["outcome"] is True
    assert by["E2.reproduces_experiment"]["outcome"] is False
    assert by["E2.reproduces_experiment"]["inputs"]["worse"] == "kappa"
    assert by["E.common_joint_stiffness"]["outcome"] is False      # the stored search: dual >= 0.49
    md = render_report(res)
    for name in ("E1.reproduces_experiment", "E2.reproduces_experiment", "E.common_joint_stiffness",
                 "E1.fit_ratio"):
        assert sentence(by[name]) in md
    # the single set is a fit: it "meets" the two bounds, and its ratio s/kappa* is the test
    assert "The set is **fitted**" in md and "The fit meets both within the threshold." in md
    ratio = by["E1.fit_ratio"]
    assert ratio["inputs"]["ratio"] == pytest.approx((21.0 / 36.0) / 0.85)
    assert ratio["inputs"]["paper"] == pytest.approx((23.0 / 36.0) / 0.8, rel=1e-3)
    assert ratio["outcome"] is False and "does **not** reproduce the experiment" in md


def test_a_stored_model_value_is_checked_in_the_run():
    """The dual set's stored row carries its model value's check (cosim.theory.loops.bracket_radii
    at the run); a check that holds is a finding and a sentence, one that does not fails the exit status."""
    import cosim.reproduce.experiments as X
    from cosim.reproduce.findings import failures, findings
    from cosim.reproduce.report import render_report
    from cosim.studies import explain_dual as D
    cases = {c.key: c for c in X.experimental_set_cases()}
    for key, param in (("E2_kappa_set", "kappa"), ("E2_diagonal_set", "scale")):
        chk = cases[key].stored["recheck"]
        assert chk["param"] == param and chk["rtol"] == D.RTOL and chk["delta"] == D.DELTA["dual"]
    assert cases["E1_kappa_set"].stored is None            # the single set is bisected on the FMUs
    # stored rows with a check run first: they are the longest jobs
    check = {"model": 0.8401, "rtol": 0.02, "param": "kappa", "lo": 0.8228, "hi": 0.8409, "seconds": 12.0}
    row = {"key": "E2_kappa_set", "form": "kappa", "paper": "T2_kappa", "theorem": 2, "label": "E2_kappa_set",
           "contact": "experimental_set", "command": "rifi bound ...",
           "simulated": {"bound": 0.8246, "n_runs": 0, "stored": "the search"},
           "theory": {"bound": 0.8401, "recheck": {**check, "radius_lo": 1.0067, "radius_hi": 0.9511, "holds": True}}}
    res = {"runs": [], "bounds": [row]}
    assert failures(res) == []
    f = {x["name"]: x for x in findings(res)}["E2_kappa_set.model_recomputed"]
    assert f["outcome"] is True
    md = render_report({**res, "findings": findings(res)})
    assert ("The stored model kappa* = 0.8401 was found again in this run: the exact linearisation's spectral "
            "radius is 1.0067 at 0.8228 and 0.9511 at 0.8409") in md
    row["theory"]["recheck"].update(radius_hi=1.002, holds=False)
    assert failures(res) == [("E2_kappa_set", "the stored model value was not found again: radius 1.007 at "
                              "0.8228, 1.002 at 0.8409 (expected >= 1, then < 1)")]
    assert "was **not** found again" in render_report({**res, "findings": findings(res)})


def _row(expect, bound=None, error=None, stable=(False, False)):
    runs = [{"value": v, "stable": s, "status": "completed" if s else "diverged", "t_end": 0.2 + v / 10}
            for v, s in zip((0.4, 1.6), stable)]
    return {"key": "row", "expect_bound": expect, "params": ["arm1.kappa"], "t_step": 0.1,
            "simulated": {"bound": bound, "error": error, "runs": runs, "n_runs": len(runs)}}


def test_a_row_comes_out_as_expected_or_fails_the_exit_status():
    """`make run` exits 0 only when every row came out as expected: a row that
    expects no bound passes only when its probes show none; every other failure counts."""
    from cosim.reproduce.findings import failures, no_bound
    none = _row(False, error="bracket [lo=0.4, hi=1.6] does not bracket the bound: both ends are unstable")
    assert no_bound(none) == ("every probe, arm1.kappa = 0.4 to 1.6 (2 runs), diverged at t = 0.24 to "
                              "0.36 s (step at 0.1 s)")
    assert failures({"bounds": [none]}) == []
    found = _row(False, bound=0.9, stable=(False, True))
    stable = _row(False, error="did not converge", stable=(True, False))
    unexpected = _row(True, error="both ends are unstable")
    for row, why in ((found, "expected no bound, found one: 0.9"),
                     (stable, "expected no bound, found a stable probe"),
                     (unexpected, "both ends are unstable")):
        assert no_bound(row) is None
        [(key, reason)] = failures({"bounds": [row]})
        assert key == "row" and reason.startswith(why), reason


def test_each_figure_says_what_the_paper_showed_beside_what_ran(tmp_path):
    """The paper's outcome (quoted) beside the simulated one, a divergence drawn
    up to its end and marked, and the finding that names the figures that differ."""
    from cosim.paper import FIGURE_OUTCOMES
    from cosim.reproduce.findings import findings
    from cosim.reproduce.runner import figure_outcomes
    from cosim.reproduce.sentences import sentence
    assert set(FIGURE_OUTCOMES) == set(range(7, 23))
    assert "Below (m1, m2) = (11, 0.4), the system is unstable" in FIGURE_OUTCOMES[16][1]
    div = {"figure": 16, "kind": "step", "status": "diverged", "t_end": 0.115, "key": "fig16", "label": "a", "group": "g16",
           "stability": {"stable": False}, "theory": {"stable": False}}
    ok = {"figure": 18, "kind": "step", "status": "completed", "t_end": 1.0, "key": "fig18", "label": "b", "group": "g18",
          "stability": {"stable": True}, "theory": {"stable": True}}
    for r in (div, ok):
        r["paper_outcome"], r["outcome"] = figure_outcomes(r)
    assert div["outcome"] == "diverged at t = 0.115 s (theory here: unstable)"
    assert ok["outcome"] == "stable (theory here: stable)" and ok["paper_outcome"] == "stable"
    [f] = [f for f in findings({"runs": [div, ok], "bounds": []}) if f["check"] == "figures_vs_paper"]
    assert f["outcome"] is False and [x["figure"] for x in f["inputs"]["differ"]] == [16]
    assert "Fig. 16 (paper: stable, at its experimental lower bound" in sentence(f)
    [g] = [f for f in findings({"runs": [ok], "bounds": []}) if f["check"] == "figures_vs_paper"]
    assert g["outcome"] is True

    import matplotlib.pyplot as plt
    from cosim.reproduce import figures
    seen = {}
    real_save = figures._save
    figures._save = lambda fig, path: seen.setdefault("fig", fig) and path
    try:
        t = np.arange(0, 0.12, 0.005)
        figures.plot_response(tmp_path / "d.png", t, np.ones((t.size, 6)), np.zeros((t.size, 3)), np.zeros(t.size),
                              "Fig. 16", t_step=0.1, diverged="diverged at t = 0.115 s",
                              flat_note="zero: the rod is clamped")
    finally:
        figures._save = real_save
    ax = seen["fig"].axes
    assert ax[0].get_xlim()[0] > 0.08 and ax[0].get_xlim()[1] >= t[-1]      # zoomed on the step
    assert ax[2].get_ylim() == (-1.0, 1.0) and any("clamped" in x.get_text() for x in ax[2].texts)
    plt.close(seen["fig"])


def test_the_point_contact_gap_is_tested_against_friction():
    from cosim.reproduce.findings import findings
    from cosim.reproduce.sentences import sentence

    def row(key, s):
        return {"key": key, "form": "diagonal", "theorem": 1, "contact": "point", "paper": None, "label": key,
                "ray": [36.0, 1.3], "command": f"rifi bound {key}", "simulated": {"bound": s},
                "theory": {"bound": 0.2474, "source": "linearised contact loop, rigid point limit"}}
    res = {"runs": [], "bounds": [row("T1_diagonal_point", 0.2929), row("T1_diagonal_point_nofriction", 0.2499)]}
    [f] = [f for f in findings(res) if f["check"] == "friction_gap"]
    assert f["outcome"] is True and "The gap is the friction's" in sentence(f)
    res["bounds"][1]["simulated"]["bound"] = 0.28
    [f] = [f for f in findings(res) if f["check"] == "friction_gap"]
    assert f["outcome"] is False and "does not account" in sentence(f)


def test_a_second_arm_is_compared_row_by_row():
    """The kappa form's bound equal on both arms, the diagonal form's moving
    with the arm as the theory's does; the report's section lists the pairs."""
    from cosim.reproduce.findings import findings
    from cosim.reproduce.report import render_report
    from cosim.reproduce.sentences import sentence

    def row(key, form, sim, th, ray=None):
        return {"key": key, "form": form, "theorem": 1, "contact": "rigid", "paper": None, "label": key,
                "ray": ray, "command": "rifi bound ...", "simulated": {"bound": sim, "n_runs": 11},
                "theory": {"bound": th, "source": "rigid theory (stability.py)"}}
    res = {"runs": [], "bounds": [row("T1_kappa", "kappa", 0.5013, 0.5), row("UR5_T1_kappa", "kappa", 0.5013, 0.5),
                                  row("T1_diagonal", "diagonal", 0.9995, 0.9974, [36.0, 1.3]),
                                  row("UR5_T1_diagonal", "diagonal", 0.6879, 0.6899, [36.0, 1.3])]}
    res["findings"] = findings(res)
    by = {f["name"]: f for f in res["findings"]}
    assert by["UR5.kappa_arm_independent"]["outcome"] is True
    moves = by["UR5.T1_diagonal.moves_with_the_arm"]
    assert moves["outcome"] is True and moves["inputs"]["sim_ratio"] == pytest.approx(0.6879 / 0.9995)
    md = render_report(res)
    assert "## A second arm: the UR5" in md and sentence(moves) in md
    res["bounds"][1]["simulated"]["bound"] = 0.53                   # 6 % off: not independent
    assert {f["name"]: f for f in findings(res)}["UR5.kappa_arm_independent"]["outcome"] is False
