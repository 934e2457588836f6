"""Signals, orphans, sockets and the sweep sizes: signals at any moment (start-up, mid-run,
twice, while the log finishes), a full disk named as one, `rifi review | head`, no process
left behind after a SIGKILL of its parent, no socket of a local Dask cluster beyond the
loopback, sizes checked before anything is built.

Every case runs the real `rifi` command in a subprocess and asserts what a user sees: the
exit status, one line on stderr and no traceback, a log that is finished or recoverable
(cosim.review.load.load reads it and its status says how it ended), the previous -o file
never lost.  The slow probes (every moment of a run, make faults) are marked slow."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SCEN = ROOT / "scenarios"
SINGLE = SCEN / "single_arm_step.toml"
DUAL = SCEN / "dual_arm_motion.toml"
from test_reliability import wait_stepping  # noqa: E402 - the one wait for a run's first data

RIFI = [sys.executable, "-m", "cosim.cli"]

pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


# --------------------------------------------------------------------------- helpers
def start(*args, **kw):
    return subprocess.Popen([*RIFI, *map(str, args)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def one_line(err):
    """stderr is one line (tqdm is off: --quiet) and holds no traceback."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def caught(pid):
    """The signals the process catches (SigCgt of /proc/PID/status), None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return int(line.split()[1], 16)
    except OSError:
        return None
    return 0


def wait_handler(proc, timeout=60):
    """Until rifi's own handler is installed: Python catches only SIGINT by itself, main()
    also SIGTERM.  Before that moment the interpreter is still starting (see docs/cli.md)."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        m = caught(proc.pid)
        if m is None or m & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.0005)
    if proc.poll() is None:
        raise AssertionError("rifi never installed its signal handlers")


def status_of(path):
    from cosim.review.load import load
    return load(path).status


def children(pid):
    """Every descendant of pid (from /proc: no psutil needed)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    stat = f.read()
            except OSError:
                continue
            parent[int(d)] = int(stat[stat.rindex(")") + 2:].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def kill_all(pids):
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass


def wait_gone(pids, timeout=10.0):
    deadline = time.time() + timeout
    while time.time() < deadline and any(alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if alive(p)]


@pytest.fixture()
def previous(tmp_path):
    """A finished log at the -o path: it must survive every run that writes nothing."""
    out = tmp_path / "x.mcap"
    p = subprocess.run([*RIFI, "run", SINGLE, "--set", "stop_time=0.05", "-o", out, "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return out, out.read_bytes()


# --------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sigs", [(signal.SIGINT,), (signal.SIGTERM,), (signal.SIGHUP,),
                                  (signal.SIGTERM, signal.SIGTERM)])
def test_a_signal_at_start_up_is_one_line_and_writes_nothing(previous, sigs):
    """As soon as the handler is installed. Two SIGTERMs 3 ms apart: the second is held while
    the first's KeyboardInterrupt unwinds, and the exit handler that ends the process with the
    first one's status must already be registered (else the default action ends it, -15)."""
    out, before = previous
    p = start("run", SINGLE, "-o", out, "--quiet")
    wait_handler(p)
    for sig in sigs:
        p.send_signal(sig)
        time.sleep(0.003)
    sig = sigs[0]
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, err
    line = one_line(err)
    assert f"interrupted by {sig.name}" in line and "nothing written" in line, line
    assert out.read_bytes() == before and not Path(f"{out}.partial").exists()


@pytest.mark.parametrize("first, second", [(signal.SIGINT, signal.SIGINT),
                                           (signal.SIGTERM, signal.SIGHUP)])
def test_two_signals_mid_run_finish_the_log_once(previous, first, second):
    """The issue's reproduction: the second signal comes while the log finishes.  It was two
    writer tracebacks and "before the first step, nothing written" beside a finished log."""
    out, _ = previous
    p = start("run", DUAL, "--set", "stop_time=100", "-o", out, "--quiet")
    wait_stepping(out, p)
    time.sleep(0.3)
    p.send_signal(first)
    time.sleep(0.004)
    p.send_signal(second)
    _, err = p.communicate(timeout=120)
    # two signals pending at once (the main thread in an FMU's C code) reach Python's
    # handlers in signal-number order, not in the order sent: either may count as the first
    sig = signal.Signals(p.returncode - 128)
    assert sig in (first, second), err
    line = one_line(err)
    assert f"interrupted by {sig.name} at t = " in line and "the log is finished" in line
    assert status_of(out) == "interrupted" and not Path(f"{out}.partial").exists()


def test_a_signal_after_the_result_is_made_reaches_the_callers_handler():
    """A signal between the run's result and the restored handlers was recorded by the
    master and lost (`rifi run` then exited 0).  It is given to the caller's handler (the
    rifi command's says "came as the run ended"); here it comes from RunResult itself."""
    code = (f"import sys, signal; sys.path.insert(0, {str(ROOT)!r})\n"
            "import cosim.sim.master as m\n"
            "class Late(m.RunResult):\n"
            "    def __init__(self, *a, **k):\n"
            "        super().__init__(*a, **k)\n"
            "        signal.raise_signal(signal.SIGTERM)\n"
            "m.RunResult = Late\n"
            "got = []\n"
            "signal.signal(signal.SIGTERM, lambda s, f: got.append(s))\n"
            f"r = m.run({str(SINGLE)!r}, history=False)\n"
            "print(r.status, r.signal, got)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.stdout.split() == ["completed", "None", f"[{int(signal.SIGTERM)}]"], \
        p.stdout + p.stderr


# --------------------------------------------------------------------------- a full disk
@pytest.fixture()
def small_disk(tmp_path):
    """A 1.2 MB file system (tmpfs, as root); where mounting is refused, a 1.2 MB file size
    limit (RLIMIT_FSIZE) on the run instead: then the writer's report is "File too large"."""
    d = tmp_path / "FULL"
    d.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1200k", "tmpfs", str(d)],
                             capture_output=True).returncode == 0
    yield d, mounted
    if mounted:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def test_a_full_disk_is_named_and_the_previous_file_kept(small_disk):
    d, mounted = small_disk
    out = d / "x.mcap"
    p = subprocess.run([*RIFI, "run", SINGLE, "--set", "stop_time=0.05", "-o", out, "--quiet"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    before = out.read_bytes()

    def limit():
        import resource
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_200_000, 1_200_000))
    # 4.4 s: rifi run's space check (4 bytes a value, cosim/sim/records.py) asks ~1.08 MB, less
    # than the 1.2 MB free, so the run starts; its log (protobuf, ~1.8 kB a step) needs ~1.6 MB
    p = subprocess.run([*RIFI, "run", DUAL, "--set", "stop_time=4.4", "-o", out, "--quiet"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120, preexec_fn=None if mounted else limit)
    assert p.returncode == 1, p.stderr
    line = one_line(p.stderr)
    assert ("the disk is full" if mounted else "File too large") in line, line
    assert "BrokenPipe" not in line and f"kept as {out}.partial" in line, line
    assert out.read_bytes() == before                      # the previous log, untouched
    assert status_of(Path(f"{out}.partial")) == "lost"     # what was written reads back


# --------------------------------------------------------------------------- review | head
def test_review_into_a_closed_pipe_exits_quietly(previous):
    out, _ = previous
    p = subprocess.Popen([*RIFI, "review", out], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()                                   # the reader is gone before any line
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert err == "" and p.returncode == 128 + signal.SIGPIPE, (p.returncode, err)
    sh = subprocess.run(["bash", "-c", f"{' '.join(map(str, RIFI))} review {out} | head -1"],
                        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert sh.stderr == "" and sh.stdout.startswith(str(out)), sh.stderr


# --------------------------------------------------------------------------- no orphans
def test_sigkill_of_a_sweep_leaves_no_worker_and_no_resource_tracker(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[set]\nstop_time = 200.0\n'
                     '[grid]\n"arm1.kappa" = [0.9, 1.1, 1.3, 2.0]\n')
    p = start("sweep", sweep, "-o", tmp_path / "out", "--jobs", "2", "--quiet")
    kids, deadline = [], time.time() + 60
    while time.time() < deadline:
        kids = children(p.pid)
        if sum("spawn_main" in cmdline(k) for k in kids) == 2 and \
                any("resource_tracker" in cmdline(k) for k in kids):
            break
        time.sleep(0.1)
    try:
        assert sum("spawn_main" in cmdline(k) for k in kids) == 2, [cmdline(k) for k in kids]
        time.sleep(1.0)                                    # the points are running
        os.kill(p.pid, signal.SIGKILL)
        p.communicate(timeout=30)
        left = wait_gone(kids)
        assert not left, [cmdline(k) for k in left]
    finally:
        kill_all(kids)


def test_sigkill_of_a_run_leaves_no_writer_and_a_lost_log(tmp_path):
    out = tmp_path / "x.mcap"
    p = start("run", DUAL, "--set", "stop_time=100", "-o", out, "--quiet")
    wait_stepping(out, p)
    kids = children(p.pid)
    try:
        # the log writers' zygote (cosim/log/zygote.py) and the writer it forked
        assert len(kids) == 2 and any("cosim.log.zygote_main" in cmdline(k) for k in kids), \
            [cmdline(k) for k in kids]
        os.kill(p.pid, signal.SIGKILL)
        p.communicate(timeout=30)
        assert not wait_gone(kids)
        assert status_of(out) == "lost"
    finally:
        kill_all(kids)


_HOLDER = r"""
import os, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from cosim.scenario import Scenario
from cosim.sim.master import Master
from cosim.sim.output import claim
from cosim.log.writer import ProcessLogger
sc = Scenario.load(sys.argv[2]).with_values({"stop_time": 100.0})
m = Master(sc)
log = ProcessLogger(claim(sys.argv[3]), sc, m.groups, m.n_slots)
V = np.zeros(m.n_slots)
for k in range(250):
    log.step(k * 5_000_000, V)
log.flush()
holder = os.fork()           # a process that keeps the writer's pipe open: no end-of-file
if holder == 0:
    time.sleep(60)
    os._exit(0)
print(log.pid, holder, flush=True)
time.sleep(60)
"""


def test_the_writer_ends_with_its_simulator_even_when_the_pipe_stays_open(tmp_path):
    """The parent-death signal, not only the pipe's end-of-file: here another process holds
    the pipe, and the writer still finishes the log (status lost, every step sent) and ends."""
    out = tmp_path / "h.mcap"
    p = subprocess.Popen([sys.executable, "-c", _HOLDER, str(ROOT), str(SINGLE), str(out)],
                         stdout=subprocess.PIPE, text=True)
    writer, holder = map(int, p.stdout.readline().split())
    try:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        assert not wait_gone([writer]) and alive(holder)
        from cosim.review.load import load
        run = load(out)
        assert run.status == "lost" and run.record.points == 250
    finally:
        kill_all([writer, holder])


# --------------------------------------------------------------------------- sockets
def listening(pids):
    """(address, port) of every listening TCP socket of the processes pids (their socket
    inodes from /proc/PID/fd, the sockets from /proc/net/tcp and tcp6)."""
    import ipaddress
    inodes = set()
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                try:
                    link = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if link.startswith("socket:["):
                    inodes.add(link[8:-1])
        except OSError:
            continue
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            next(f)
            for row in f:
                cols = row.split()
                if cols[3] != "0A" or cols[9] not in inodes:       # 0A: LISTEN
                    continue
                hexaddr, hexport = cols[1].split(":")
                raw = bytes.fromhex(hexaddr)
                # the kernel writes each 32-bit word in host (little-endian) order
                raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
                found.add((str(ipaddress.ip_address(raw)), int(hexport, 16)))
    return found


def sockets_of_sweep(tmp_path, *extra):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[set]\nstop_time = 0.3\n'
                     '[grid]\n"arm1.kappa" = [0.9, 2.0]\n')
    p = start("sweep", sweep, "-o", tmp_path / "out", "--dask", "local:2", "--quiet", *extra)
    seen = set()
    while p.poll() is None:
        seen |= listening([p.pid, *children(p.pid)])
        time.sleep(0.1)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    return seen, err


def test_a_local_dask_cluster_listens_on_the_loopback_only(tmp_path):
    seen, _ = sockets_of_sweep(tmp_path)
    assert seen, "no listening socket seen during the sweep"
    assert {ip for ip, _ in seen} <= {"127.0.0.1", "::1"}, seen


@pytest.mark.slow
def test_the_dashboard_only_on_request_on_the_loopback_its_address_printed(tmp_path):
    seen, err = sockets_of_sweep(tmp_path, "--dashboard")
    assert "the Dask dashboard is at http://127.0.0.1:" in err, err
    port = int(err.split("http://127.0.0.1:")[1].split("/")[0])
    assert ("127.0.0.1", port) in seen and {ip for ip, _ in seen} <= {"127.0.0.1", "::1"}


# --------------------------------------------------------------------------- sizes
def test_a_sweep_axis_too_large_is_refused_before_it_is_built(tmp_path, capsys):
    from cosim import cli
    sweep = tmp_path / "big.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[grid]\n'
                     '"arm1.kappa" = { linspace = [0.3, 1.7, 1e12] }\n')
    t = time.perf_counter()
    assert cli.main(["sweep", str(sweep)]) == 2
    assert time.perf_counter() - t < 5
    line = one_line(capsys.readouterr().err)
    assert str(sweep) in line and "grid.arm1.kappa.linspace" in line and "1000000" in line
    sweep.write_text(f'scenario = "{SINGLE}"\n[grid]\n'
                     '"arm1.kappa" = { linspace = [0.3, 1.7, 2000] }\n'
                     '"arm1.b_ratio" = { linspace = [50, 70, 2000] }\n')
    assert cli.main(["sweep", str(sweep)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "grid:" in line and "2000 x 2000" in line, line


def test_resume_of_a_truncated_table_is_one_line_naming_it(tmp_path, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq
    from cosim import cli
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[grid]\n"arm1.kappa" = [0.9, 2.0]\n')
    out = tmp_path / "out"
    out.mkdir()
    table = out / "sweep.parquet"
    pq.write_table(pa.table({"point": [0, 1], "status": ["completed", "completed"]}), table)
    table.write_bytes(table.read_bytes()[:-20])            # cut short
    assert cli.main(["sweep", str(sweep), "-o", str(out), "--resume", "--jobs", "1"]) == 2
    line = one_line(capsys.readouterr().err)
    assert str(table) in line and "--resume" in line and "ArrowInvalid" in line, line


# --------------------------------------------------------------------------- every moment
def _probe(args, out, before, delay, sigs, gap=0.003):
    p = start(*args)
    wait_handler(p)
    time.sleep(delay)
    was_alive = p.poll() is None
    for i, s in enumerate(sigs):
        if i:
            time.sleep(gap)
        try:
            p.send_signal(s)
        except ProcessLookupError:
            pass
    _, err = p.communicate(timeout=300)
    if not was_alive:
        return False
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) <= 1 and "Traceback" not in err, (delay, sigs, err)
    if lines:                                       # rifi's line: 128 + n, or it said the
        assert p.returncode in {128 + s for s in sigs} | {-s for s in sigs}, \
            (delay, sigs, p.returncode, err)        # signal came as it exited (then -n)
        said = ("nothing written", "the log is finished", "came as it exited")
        assert any(w in lines[0] for w in said), (delay, sigs, err)
    else:   # a signal in the instant of the exit (after rifi's last look, or the kernel
        assert p.returncode == 0 and status_of(out) == "completed", \
            (delay, sigs, p.returncode)     # ending the process): the run done, its log
    assert not Path(f"{out}.partial").exists(), (delay, sigs, err)
    if out.read_bytes() != before:                  # replaced: by a finished log
        assert status_of(out) in ("interrupted", "completed"), (delay, sigs, err)
    else:
        assert not lines or "the log is finished" not in lines[0], (delay, sigs, err)
    return True


@pytest.mark.slow
@pytest.mark.parametrize("sigs", [(signal.SIGINT,), (signal.SIGTERM,), (signal.SIGHUP,),
                                  (signal.SIGINT, signal.SIGINT),
                                  (signal.SIGTERM, signal.SIGINT),
                                  (signal.SIGHUP, signal.SIGHUP)])
def test_a_signal_at_every_moment_of_a_run(previous, sigs):
    """From the handler's installation (the interpreter's own start-up is Python's) to the
    process's end, every 10 ms: one line, the first signal's status, the log finished or the
    previous one kept."""
    out, before = previous
    delay = 0.0
    while _probe(["run", SINGLE, "-o", out, "--quiet"], out, before, delay, sigs):
        before = out.read_bytes()
        delay += 0.01
    assert delay > 0.1


@pytest.mark.slow
@pytest.mark.parametrize("sigs", [(signal.SIGINT,), (signal.SIGTERM, signal.SIGTERM)])
def test_a_signal_at_every_moment_of_a_sweep(tmp_path, sigs):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[set]\nstop_time = 8.0\n'
                     '[grid]\n"arm1.kappa" = [0.9, 1.0, 1.1, 1.2, 2.0, 2.1]\n')
    delay = 0.0
    while True:
        out = tmp_path / f"out{delay:.2f}"
        p = start("sweep", sweep, "-o", out, "--jobs", "2", "--quiet")
        wait_handler(p)
        time.sleep(delay)
        was_alive = p.poll() is None
        for s in sigs:
            p.send_signal(s)
            time.sleep(0.003)
        _, err = p.communicate(timeout=300)
        if not was_alive:
            break
        assert len([ln for ln in err.splitlines() if ln.strip()]) <= 1, (delay, err)
        assert "Traceback" not in err, (delay, err)
        if p.returncode == 0:      # the signal came as the process was leaving the kernel
            from cosim.studies.sweep import read_table     # (os._exit done): all was done
            assert not err and len(read_table(out / "sweep.parquet")) == 6, (delay, err)
            break
        assert p.returncode in {128 + s for s in sigs}, (delay, p.returncode, err)
        delay += 0.25
    assert delay > 1     # the probes covered the sweep's start-up, points and table (~2 s)


def test_a_keyboardinterrupt_python_cannot_raise_is_delivered_again():
    """A signal's KeyboardInterrupt that strikes where Python cannot raise it (a weakref
    callback of the import system: "Exception ignored in ...", and the command went on as if
    no signal had come) is not printed but delivered again, and stops the command."""
    from cosim.signals import StopSignals
    stop = StopSignals().install()
    try:
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
            try:
                signal.raise_signal(signal.SIGTERM)
            except KeyboardInterrupt as e:
                class Unraisable:
                    exc_type, exc_value, exc_traceback = KeyboardInterrupt, e, None
                    err_msg, object = None, None
                stop.unraisable(Unraisable())
            time.sleep(2)
    finally:
        stop.uninstall()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_to_the_whole_process_group_of_a_dask_sweep(tmp_path, sig):
    """A terminal's Ctrl-C or hang-up (or a service manager's SIGTERM) reaches every process
    of the group: the workers, the nannies' processes, the resource tracker.  No traceback
    from any of them, the signal's status, one line."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "{SINGLE}"\n[set]\nstop_time = 8.0\n'
                     '[grid]\n"arm1.kappa" = [0.9, 1.0, 1.1, 1.2, 2.0, 2.1]\n')
    for delay in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0):
        p = start("sweep", sweep, "-o", tmp_path / f"out{delay}", "--dask", "local:2",
                  "--quiet")
        time.sleep(delay)
        was_alive = p.poll() is None
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            pass
        _, err = p.communicate(timeout=120)
        if not was_alive:
            break
        assert "Traceback" not in err and len(err.strip().splitlines()) <= 1, (delay, err)
        assert p.returncode in (128 + sig, -sig), (delay, p.returncode, err)


def test_a_signal_in_a_deferred_block_acts_right_after_it():
    """StopSignals.deferred (rifi's import of _decimal, which a signal inside its init would
    leave to be initialised twice): the block runs to its end, then the signal raises."""
    from cosim.signals import StopSignals
    stop = StopSignals().install()
    done = []
    try:
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
            with stop.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)            # the handler has run by now: it only recorded
                done.append(True)
        assert done == [True] and stop.received == [signal.SIGTERM] and stop.raised
    finally:
        stop.uninstall()
    stop = StopSignals().install()       # two: the first raises, the order kept (its status)
    try:
        with pytest.raises(KeyboardInterrupt, match="SIGINT"):
            with stop.deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
        assert stop.received == [signal.SIGINT, signal.SIGTERM] and stop.first == signal.SIGINT
        assert stop.pending == [signal.SIGTERM]
    finally:
        stop.uninstall()
