"""The costs benchmarks/bench_cosim.py measures beside its rounds: the log in each encoding
(:func:`encoding_costs`), `rifi run --live` with and without a client (:func:`live_costs`),
one whole `rifi run` process (:func:`whole_process`) and where its start-up goes
(:func:`startup_split`). Each a median over its rounds with ``<figure>_iqr``.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from benchmarks.cosim_measure import medians, paired
from cosim.sim.master import Master

ROOT = Path(__file__).resolve().parent.parent


def encoding_costs(sc, repeat=5, out="/tmp/rifi_bench_encoding.mcap"):
    """The log's cost a step in each encoding ([log] encoding: docs/logs.md, Encodings):
    ``step_us_log_protobuf`` / ``step_us_log_json``, the log in this process (the loop's CPU
    time with the log minus without, in the same round); ``step_us_writer_protobuf`` /
    ``_json``, the writer process's CPU a step (rifi run; its set-up and finish included);
    ``bytes_per_step_protobuf`` / ``_json``, the file's size over the points (the scenario's
    compression).  Medians over the rounds, with ``_iqr``."""
    import os
    masters = {e: Master(sc.with_values({"log.encoding": e})) for e in ("protobuf", "json")}
    n = sc.n_steps + 1
    rows = {k: [] for k in ("none", "protobuf", "json", "w_protobuf", "w_json", "b_protobuf",
                            "b_json", "zero")}
    for m in masters.values():
        m.run(out, history=False)                      # warm-up: imports, descriptors
    for _ in range(repeat):
        rows["none"].append(masters["json"].run(None, history=False).loop_cpu_time)
        rows["zero"].append(0.0)
        for e, m in masters.items():
            r = m.run(out, history=False)
            assert r.ok, r.message
            rows[e].append(r.loop_cpu_time)
            rows[f"b_{e}"].append(os.path.getsize(out) * 1e-6)    # "us" of _paired: bytes
            r = m.run(out, history=False, log_process=True)
            assert r.ok, r.message
            rows[f"w_{e}"].append(r.writer_cpu_time)
    fig = {}
    for e in masters:
        for name, key, base in ((f"step_us_log_{e}", e, "none"),
                                (f"step_us_writer_{e}", f"w_{e}", "zero"),
                                (f"bytes_per_step_{e}", f"b_{e}", "zero")):
            fig[name], fig[f"{name}_iqr"] = paired(rows, key, base, n)
    print(f"  log encodings, per step (median (IQR) of {repeat} rounds): protobuf "
          f"{fig['step_us_log_protobuf']:.1f} ({fig['step_us_log_protobuf_iqr']:.1f}) us in "
          f"process, writer {fig['step_us_writer_protobuf']:.1f} us, "
          f"{fig['bytes_per_step_protobuf']:.0f} bytes; json {fig['step_us_log_json']:.1f} "
          f"({fig['step_us_log_json_iqr']:.1f}) us in process, writer "
          f"{fig['step_us_writer_json']:.1f} us, {fig['bytes_per_step_json']:.0f} bytes")
    return fig


_CLIENT = """
import base64, json, sys
from websockets.sync.client import connect
from websockets.exceptions import ConnectionClosed
ws = connect(sys.argv[1], subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
             max_size=None).__enter__()
chans, n = {}, 0
while len(chans) < int(sys.argv[2]):
    d = json.loads(ws.recv())
    chans.update({c["id"]: c for c in d.get("channels", [])})
ws.send(json.dumps({"op": "subscribe", "subscriptions": [
    {"id": i, "channelId": c} for i, c in enumerate(chans)]}))
print("subscribed", flush=True)
try:
    while True:
        n += isinstance(ws.recv(), bytes)
except ConnectionClosed:
    print(n, flush=True)
"""


def live_costs(sc, repeat=5, out="/tmp/rifi_bench_live.mcap"):
    """The cost a step of `rifi run --live` (the writer process serving the log, in the
    scenario's encoding): ``step_us_live`` without a client and ``step_us_live_client`` with
    one (a client process subscribed to every channel, reading all), each the simulating
    process's loop CPU time minus the same run's without --live, in the same round
    (``_wall``: the loop's wall clock); ``step_us_writer_live`` / ``_client``: the writer
    process's extra CPU a step.  Skipped (no figures) without the websockets package."""
    import subprocess
    from cosim.live.server import LiveOptions
    try:
        import websockets  # noqa: F401
    except ImportError:
        print("  live: no websockets package, not measured")
        return {}
    from cosim.log.layout import layout as topics_of
    master = Master(sc)
    n = sc.n_steps + 1
    n_channels = len(topics_of(sc)[0]) + 3                # + /tf, /scene, /events
    rows = {k: [] for k in ("cpu", "wall", "w", "cpu_live", "wall_live", "w_live", "cpu_client",
                            "wall_client", "w_client")}
    clients = []

    def with_client(port):                                 # connected before the first step
        c = subprocess.Popen([sys.executable, "-c", _CLIENT, f"ws://127.0.0.1:{port}",
                              str(n_channels)], stdout=subprocess.PIPE, text=True)
        assert c.stdout.readline().strip() == "subscribed"
        clients.append(c)

    master.run(out, history=False, log_process=True, live=LiveOptions(port=0))    # warm-up
    received = []
    for _ in range(repeat):
        for key, live in (("", None), ("_live", LiveOptions(port=0)),
                          ("_client", LiveOptions(port=0, on_listen=with_client))):
            r = master.run(out, history=False, log_process=True, live=live)
            assert r.ok, r.message
            rows["w" + key].append(r.writer_cpu_time)
            rows["cpu" + key].append(r.loop_cpu_time)
            rows["wall" + key].append(r.loop_time)
        c = clients.pop()
        received.append(int(c.communicate(timeout=60)[0].split()[-1]))
    fig = {}
    for name, key, base in (("step_us_live", "cpu_live", "cpu"),
                            ("step_us_live_client", "cpu_client", "cpu"),
                            ("step_us_live_wall", "wall_live", "wall"),
                            ("step_us_live_client_wall", "wall_client", "wall"),
                            ("step_us_writer_live", "w_live", "w"),
                            ("step_us_writer_live_client", "w_client", "w")):
        fig[name], fig[f"{name}_iqr"] = paired(rows, key, base, n)
    fig["live_client_messages"] = statistics.median(received)
    print(f"  rifi run --live ({sc.log_encoding}), per step (median (IQR) of {repeat} rounds, "
          f"minus the same run without --live): no client {fig['step_us_live']:.1f} "
          f"({fig['step_us_live_iqr']:.1f}) us in the loop, writer "
          f"{fig['step_us_writer_live']:.1f} us; one client (all channels, "
          f"{fig['live_client_messages']:.0f} messages received) "
          f"{fig['step_us_live_client']:.1f} ({fig['step_us_live_client_iqr']:.1f}) us in the "
          f"loop, writer {fig['step_us_writer_live_client']:.1f} us")
    return fig


#: one `rifi run` in a process that adopts its orphans (Linux's child subreaper): the log
#: writers' zygote and its writer outlive the `rifi` process by a moment and are no child of
#: whoever started it, so only an adopter can count their CPU time
_WHOLE = """
import ctypes, os, resource, subprocess, sys, time
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)        # PR_SET_CHILD_SUBREAPER
t = time.perf_counter()
subprocess.run(sys.argv[1:], check=True)
wall = time.perf_counter() - t
while True:
    try:
        os.wait()
    except ChildProcessError:
        break
r = resource.getrusage(resource.RUSAGE_CHILDREN)
print(wall, r.ru_utime + r.ru_stime)
"""


def whole_process(scenario, out, env=None):
    """(seconds of one `rifi run SCENARIO -o OUT --quiet` process as a user waits for it, CPU
    seconds of every process it started: the zygote and the writer included)."""
    import subprocess
    res = subprocess.run([sys.executable, "-c", _WHOLE, sys.executable, "-m", "cosim.cli",
                          "run", scenario, "-o", out, "--quiet"], cwd=ROOT, check=True,
                         capture_output=True, text=True, env=env)
    wall, cpu = map(float, res.stdout.split())
    return wall, cpu


_SPLIT = """
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import cosim.cli as cli
from cosim.log import zygote
zygote.start()                   # where `rifi run` starts it: before the scenario is loaded
from cosim.options import load_scenario
from cosim.sim.master import Master
t1 = time.perf_counter()
sc = load_scenario({scenario!r})
t2 = time.perf_counter()
theory = cli._theory_fn()(sc)
t3 = time.perf_counter()
m = Master(sc)
r = m.run({out!r}, theory=theory, history=False, log_process=True)
t4 = time.perf_counter()
print(json.dumps({{"startup_import_s": t1 - t0, "startup_scenario_s": t2 - t1,
                   "startup_theory_s": t3 - t2,
                   "startup_fmus_and_finish_s": t4 - t3 - r.loop_time,
                   "loop_s": r.loop_time}}))
"""


def startup_split(scenario, repeat=5):
    """Where a whole `rifi run` process's time goes, measured in ``repeat`` fresh processes
    (wall clock): each part's median over them, with its ``_iqr``."""
    import subprocess
    code = _SPLIT.format(root=str(ROOT), scenario=scenario, out="/tmp/rifi_bench_split.mcap")
    per = {}
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        python_s = time.perf_counter() - t
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout
        split = json.loads(out.strip().splitlines()[-1])
        split["startup_python_s"] = python_s
        for k, v in split.items():
            per.setdefault(k, []).append(v)
    fig = medians(per)
    print(f"  start-up of one process (median (IQR) of {repeat}, s): " + ", ".join(
        f"{k} {fig[k]:.3f} ({fig[k + '_iqr']:.3f})" for k in per))
    return fig

