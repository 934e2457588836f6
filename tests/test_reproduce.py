"""`rifi reproduce` on a shortened subset: the report's tables come from the runs.

Runs on the built FMUs: Fig. 7 (single arm, kappa = 0.9), Fig. 19 (dual-arm motion) and the
Theorem 1 kappa bound with a short horizon, then checks that
- the Fig. 19 run meets the paper's tracking claims (section V-C: < 1 mm, < 1 deg, +-20 %);
- every number of the report's rows equals the result records, and the records equal metrics
  recomputed from the MCAP the run wrote (read back with the mcap reader);
- the report changes when a record changes (no number in a table is typed in).
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.metrics import step_metrics

ROOT = Path(__file__).resolve().parent.parent
FMUS = ROOT / "fmus" / "dist"
pytestmark = pytest.mark.skipif(
    not all((FMUS / f"{m}.fmu").is_file() for m in ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant")),
    reason="built FMUs missing: run `rifi build` (make test builds them)")


@pytest.fixture(scope="module")
def subset(tmp_path_factory):
    from cosim import reproduce as R
    out = tmp_path_factory.mktemp("reproduce")
    cases = [c for c in R.figure_cases(stop_time=0.6, motion_stop_time=2.2) if c.key in ("fig07", "fig19")]
    bounds = [b for b in R.bound_cases(horizon=0.8, rtol=0.01, compliant=False) if b.key == "T1_kappa"]
    res = R.reproduce(out, jobs=1, cases=cases, bounds=bounds, followup=False)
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
    from cosim.reproduce import bound_row, fmt
    out, res = subset
    b = next(b for b in res["bounds"] if b["key"] == "T1_kappa")
    assert abs(b["simulated"]["bound"] - 0.5) / 0.5 < 0.02  # Theorem 1, kappa* = 0.5
    md = (out / "report.md").read_text()
    rows = _table_rows(md, "| row | theory")
    row = next(r for r in rows if r[0] == b["label"])
    cells = bound_row(b)
    assert row[1] == cells["theory"] == fmt(b["theory"]["bound"])
    assert row[2] == cells["simulated"] == fmt(b["simulated"]["bound"])
    assert row[3] == fmt(100 * (b["simulated"]["bound"] - b["theory"]["bound"]) / b["theory"]["bound"], 3)
    assert row[5] == f"[{fmt(b['simulated']['bracket'][0])}, {fmt(b['simulated']['bracket'][1])}]"
    assert row[6] == str(len(b["simulated"]["runs"]))
    assert b["command"] in md  # the command that reruns the row


def test_oscillation_row_from_mcap(subset):
    """The Fig. 7 row equals the record, and the record equals the metrics of the MCAP read back."""
    from mcap.reader import make_reader

    from cosim.reproduce import fmt
    out, res = subset
    r = next(r for r in res["runs"] if r["key"] == "fig07")
    t, fz = [], []
    with open(out / r["mcap"], "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(topics=["/surface/contact"]):
            t.append(msg.log_time * 1e-9)
            fz.append(json.loads(msg.data)["wrench"][2])
    m = step_metrics(np.array(t), -np.array(fz), 0.1)  # the step is -20 N along z
    assert m.overshoot == pytest.approx(r["step"]["overshoot"], rel=1e-9, abs=1e-12)
    assert m.decay_ratio == pytest.approx(r["step"]["decay_ratio"], rel=1e-9, abs=1e-12)
    assert m.settling_time == pytest.approx(r["step"]["settling_time"], rel=1e-9)
    assert r["step"]["decay_ratio"] == pytest.approx(abs(1 - 1 / 0.9), rel=0.05)  # eq. 28: |1 - 1/kappa|
    rows = _table_rows((out / "report.md").read_text(), "| figure | set-up")
    row = next(x for x in rows if x[0] == "7")
    assert row[3] == fmt(100 * r["step"]["overshoot"], 3)
    assert row[4] == fmt(r["step"]["settling_time"], 3)
    assert row[5] == fmt(r["step"]["decay_ratio"], 3)
    assert row[6] == fmt(r["theory"]["spectral_radius"], 3)


def test_tracking_row(subset):
    from cosim.reproduce import fmt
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
    from cosim.reproduce import render_report
    _, res = subset
    res2 = json.loads(json.dumps(res))
    b = next(b for b in res2["bounds"] if b["key"] == "T1_kappa")
    b["simulated"]["bound"] = 0.61234
    r = next(r for r in res2["runs"] if r["key"] == "fig07")
    r["step"]["decay_ratio"] = 0.4321
    md = render_report(res2)
    row = next(x for x in _table_rows(md, "| row | theory") if x[0] == b["label"])
    assert row[2] == "0.6123" and row[4] == "no"  # 22 % from the theory: no longer agrees
    assert next(x for x in _table_rows(md, "| figure | set-up") if x[0] == "7")[5] == "0.432"
    # the only literal numbers are the paper's, in columns labelled as quoted
    assert "paper theory (quoted)" in md and "paper experiment (quoted)" in md
