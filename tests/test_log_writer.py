"""The writer process (cosim/log/writer.py) writes the file the in-process logger writes."""

import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.sim.master import run  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402


pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


def _read(path):
    with open(path, "rb") as f:
        r = make_reader(f)
        msgs = [(c.topic, s.name, m.log_time, m.publish_time, m.data)
                for s, c, m in r.iter_messages(log_time_order=False)]
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        att = [(a.name, a.media_type, a.data) for a in r.iter_attachments()]
    return msgs, meta, att


@pytest.mark.parametrize("name, stop", [("dual_arm_motion.toml", 0.8),
                                        ("single_arm_step.toml", 0.6)])
def test_writer_process_file_equals_in_process_file(tmp_path, name, stop):
    sc = Scenario.load(ROOT / "scenarios" / name).with_values({"stop_time": stop})
    a, b = tmp_path / "in.mcap", tmp_path / "proc.mcap"
    ra = run(sc, a, history=False)
    rb = run(sc, b, history=False, log_process=True)
    assert ra.ok and rb.ok and rb.out == b and ra.n_messages == rb.n_messages
    (ma, meta_a, att_a), (mb, meta_b, att_b) = _read(a), _read(b)
    assert ma == mb and len(ma) == ra.n_messages             # message for message
    assert meta_a.keys() == meta_b.keys()
    for k in meta_a:
        if k != "run":                    # run: wall and loop time differ
            assert meta_a[k] == meta_b[k], k
    assert [x[:2] for x in att_a] == [x[:2] for x in att_b]
    assert not Path(str(b) + ".partial").exists()


def test_a_failed_run_is_finished_by_the_writer(tmp_path):
    sc = Scenario.load(ROOT / "scenarios" / "single_arm_step.toml").with_values(
        {"stop_time": 1.0, "arm1.kappa": 0.3})
    out = tmp_path / "d.mcap"
    r = run(sc, out, history=False, log_process=True)
    assert r.status == "diverged"
    _, meta, _ = _read(out)
    assert meta["run"]["status"] == "diverged" and meta["run"]["message"] == r.message
