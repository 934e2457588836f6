"""The writer process (cosim/log/writer.py) writes the file the in-process logger writes,
forked from the zygote (cosim/log/zygote.py) or from the simulator (RIFI_WRITER=fork)."""

import os
import resource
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


@pytest.fixture(params=["zygote", "fork"])
def writer_from(request, monkeypatch):
    """Each test on both ways of starting the writer."""
    if request.param == "fork":
        monkeypatch.setenv("RIFI_WRITER", "fork")
    else:
        monkeypatch.delenv("RIFI_WRITER", raising=False)
    return request.param


@pytest.mark.parametrize("name, stop", [("dual_arm_motion.toml", 0.8),
                                        ("single_arm_step.toml", 0.6)])
def test_writer_process_file_equals_in_process_file(tmp_path, name, stop, writer_from):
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
    assert 0 < rb.writer_cpu_time < rb.wall_time + 5 and ra.writer_cpu_time is None


def test_a_failed_run_is_finished_by_the_writer(tmp_path, writer_from):
    sc = Scenario.load(ROOT / "scenarios" / "single_arm_step.toml").with_values(
        {"stop_time": 1.0, "arm1.kappa": 0.3})
    out = tmp_path / "d.mcap"
    r = run(sc, out, history=False, log_process=True)
    assert r.status == "diverged"
    _, meta, _ = _read(out)
    assert meta["run"]["status"] == "diverged" and meta["run"]["message"] == r.message


def _writer_parent_and_loop_faults(sc, out, log_process):
    """(the writer's parent pid, None without one; minor page faults of this process from
    the first point to the last)."""
    from cosim.log import writer
    seen, marks = {}, []
    made = writer.ProcessLogger.__init__

    def spy(self, *a, **k):
        made(self, *a, **k)
        seen["pid"] = self.pid

    def cb(k, t):
        if k in (0, sc.n_steps):
            marks.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt)
        if k == 0 and "pid" in seen:
            with open(f"/proc/{seen['pid']}/stat") as f:
                stat = f.read()
            seen["ppid"] = int(stat[stat.rindex(")") + 2:].split()[1])
    writer.ProcessLogger.__init__ = spy
    try:
        r = run(sc, out if log_process else None, history=False, log_process=log_process,
                callback=cb)
    finally:
        writer.ProcessLogger.__init__ = made
    assert r.ok
    return seen.get("ppid"), marks[1] - marks[0]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
def test_the_writer_shares_no_memory_with_the_simulator(tmp_path, monkeypatch):
    """The writer is the zygote's child, not the simulator's, and the simulating loop pays no
    copy-on-write page faults for it; a writer forked from the simulator costs the loop a
    fault for each page it writes (hundreds in this run)."""
    from cosim.log import zygote
    monkeypatch.delenv("RIFI_WRITER", raising=False)
    sc = Scenario.load(ROOT / "scenarios" / "dual_arm_motion.toml").with_values(
        {"stop_time": 1.0})
    run(sc, tmp_path / "warm.mcap", history=False, log_process=True)      # imports, zygote
    _, none = _writer_parent_and_loop_faults(sc, None, False)
    ppid, zyg = _writer_parent_and_loop_faults(sc, tmp_path / "z.mcap", True)
    assert ppid == zygote.start().proc.pid != os.getpid()
    monkeypatch.setenv("RIFI_WRITER", "fork")
    ppid_f, forked = _writer_parent_and_loop_faults(sc, tmp_path / "f.mcap", True)
    assert ppid_f == os.getpid()
    # measured (this 201-point run): -38 to 44 extra faults with the zygote's writer (noise),
    # 577-745 with a writer forked from this process
    assert zyg - none < 200 < forked - none, (none, zyg, forked)


def test_the_zygote_ends_with_its_simulator(tmp_path):
    """A process that starts a zygote and exits: the zygote does not outlive it."""
    import subprocess
    import time
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from cosim.log import zygote; "
            "z = zygote.start(); print(z.proc.pid, flush=True)")
    p = subprocess.run([sys.executable, "-c", code, str(ROOT)], capture_output=True,
                       text=True, timeout=60)
    pid = int(p.stdout.split()[0])
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"the zygote {pid} outlived its simulator")


@pytest.mark.parametrize("zygote_code", ["import sys; sys.exit(3)",
                                         "import sys, time; time.sleep(0.3); sys.exit(3)"])
def test_a_zygote_that_ends_without_a_writer_loses_nothing(tmp_path, monkeypatch, zygote_code):
    """A zygote that cannot fork the writer (here it exits at once, or after the run has sent
    its first messages): the writer is forked from the simulator, everything sent again, and
    the file is the one of a writer process that had no zygote."""
    from cosim.log import zygote
    monkeypatch.delenv("RIFI_WRITER", raising=False)
    monkeypatch.setattr(zygote, "_ZYGOTE", None)
    monkeypatch.setattr(zygote, "_BROKEN", [])
    monkeypatch.setattr(zygote, "_CODE", zygote_code + "  # {root}")
    sc = Scenario.load(ROOT / "scenarios" / "single_arm_step.toml").with_values(
        {"stop_time": 1.5})
    a, b = tmp_path / "in.mcap", tmp_path / "proc.mcap"
    ra = run(sc, a, history=False)
    rb = run(sc, b, history=False, log_process=True)
    assert rb.ok and rb.out == b and rb.n_messages == ra.n_messages, rb.message
    assert _read(a)[0] == _read(b)[0]
    assert zygote._BROKEN and zygote.get() is None            # the next run forks at once
