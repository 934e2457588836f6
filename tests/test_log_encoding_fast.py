"""The logger's fast path (cosim/log/chunk_appender.py, the protobuf records template of
cosim/log/protobuf.py) writes the bytes mcap's own ``Writer.add_message`` writes: the same
file byte for byte when the run fits one chunk, the same messages, statistics and valid
message indexes when it spans many; the batch's time stamps are the scalar varints."""

import io
import struct
import sys
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import cosim.log.mcap as ml  # noqa: E402
from cosim.log import chunk_appender as ca  # noqa: E402
from cosim.log import protobuf as pb  # noqa: E402
from cosim.scenario import Scenario  # noqa: E402

SCEN = ROOT / "scenarios"
pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


@pytest.fixture(scope="module")
def setup():
    """(scenario, slots, the steps' (t_ns, V)): the dual-arm layout, values with NaN,
    infinities, -0.0 and subnormals, times whose stamps change length (t = 0, 2.1 ms, 268 ms,
    whole seconds, seconds past 127)."""
    from cosim.sim.master import Master
    sc = Scenario.load(SCEN / "dual_arm_step.toml")
    m = Master(sc)
    rng = np.random.default_rng(7)
    times = sorted({0, 1_000, 2_097_151, 2_097_152, 268_435_455, 268_435_456, 999_999_999,
                    10**9, 127 * 10**9 + 999_000_000, 128 * 10**9, 300 * 10**9 + 5}
                   | set(rng.integers(0, 3 * 10**9, 150).tolist()))
    steps = []
    for t in times:
        V = rng.standard_normal(m.n_slots) * 10.0 ** rng.integers(-150, 150, m.n_slots)
        k = rng.integers(0, m.n_slots, 8)
        V[k] = rng.choice([np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324], 8)
        steps.append((t, V))
    return sc, m.groups, steps


class Tap:
    """What the live tap is handed (cosim.live.server.LiveTap's interface)."""

    def __init__(self):
        self.seen = []

    def channel(self, *a):
        self.seen.append(("channel", a))

    def message(self, cid, t, data, latch=False):
        self.seen.append((cid, t, bytes(data), latch))

    def messages(self, cids, tt, datas):
        self.seen += [(c, t, bytes(d), False) for c, t, d in zip(cids, tt, datas)]

    def close(self):
        self.seen.append("close")


def write(setup, monkeypatch, fast, encoding="protobuf", chunk_size=None, batch=None):
    """The log of the setup's steps (an event after the 40th: a batch cut short), and what
    its tap saw; ``fast``: the chunk appender, else Writer.add_message."""
    sc, slots, steps = setup
    with monkeypatch.context() as mp:
        mp.setattr(ml._time, "time_ns", lambda: 1_700_000_000_000_000_000)   # attachments
        if not fast:
            mp.setattr(ml._ChunkAppender, "of", classmethod(lambda cls, writer: None))
        if chunk_size:
            mp.setattr(ml.McapLogger, "CHUNK_SIZE", chunk_size)
        if batch:
            mp.setattr(ml.McapLogger, "BATCH", batch)
        out, tap = io.BytesIO(), Tap()
        lg = ml.McapLogger("unused.mcap", sc, slots, stream=out, encoding=encoding, tap=tap)
        assert (lg._append is not None) == fast
        for i, (t, V) in enumerate(steps):
            lg.step(t, V)
            if i == 40:
                lg.event(t, "a batch cut short", level="warning")
        lg.metadata("run", {"status": "completed"})
        lg.finish()
    return out.getvalue(), tap.seen


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_one_chunk_the_same_file_byte_for_byte(setup, monkeypatch, encoding):
    """In one chunk (add_message closes a full chunk at the message, the fast path at the end
    of the batch) the two files are equal, and so is what the live tap is handed."""
    fast, tap_fast = write(setup, monkeypatch, True, encoding, chunk_size=1 << 30)
    slow, tap_slow = write(setup, monkeypatch, False, encoding, chunk_size=1 << 30)
    assert sum(isinstance(r, Chunk) for r in records(fast)) == 1
    assert fast == slow
    assert tap_fast == tap_slow


def records(data):
    return list(StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records)


def test_many_chunks_the_same_messages_and_valid_indexes(setup, monkeypatch):
    """Chunks of 16 kB, batches of 7: the chunks close elsewhere than add_message's (once a
    batch), but the messages, statistics and every message index entry are right, and the
    chunk and data section CRCs check."""
    fast, _ = write(setup, monkeypatch, True, chunk_size=16 << 10, batch=7)
    slow, _ = write(setup, monkeypatch, False, chunk_size=16 << 10, batch=7)

    def content(data):
        r = make_reader(io.BytesIO(data))
        msgs = [(c.topic, m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
                for _, c, m in r.iter_messages(log_time_order=False)]
        st = r.get_summary().statistics
        return msgs, (st.message_count, dict(st.channel_message_counts),
                      st.message_start_time, st.message_end_time, st.channel_count)
    assert content(fast) == content(slow)

    chunk, n_chunks, n_entries = None, 0, 0
    for rec in records(fast):           # each chunk is followed by its message indexes
        if isinstance(rec, Chunk):
            assert rec.compression == "lz4"
            chunk, n_chunks = lz4.frame.decompress(rec.data), n_chunks + 1
        elif isinstance(rec, MessageIndex):
            for t, off in rec.records:
                opcode, _, cid, _, log_time, publish_time = struct.unpack_from(
                    "<BQHIQQ", chunk, off)
                assert (opcode, cid, log_time, publish_time) == (5, rec.channel_id, t, t)
                n_entries += 1
    assert n_chunks > 5 and n_entries == content(fast)[1][0]


def test_the_batch_stamps_are_the_scalar_varints():
    """stamp_runs (a batch at once) against protobuf's varint of seconds and nanos, one by
    one: every varint length, negative seconds (64-bit two's complement) included."""
    def ref(t):
        sec, nsec = divmod(t, 10**9)
        return b"\x08" + pb._varint(sec) + b"\x10" + pb._varint(nsec)
    rng = np.random.default_rng(3)
    edges = [0, 1, 127, 128, 16_383, 16_384, 2**21, 2**28 - 1, 2**28, 10**9 - 1, 10**9,
             127 * 10**9, 128 * 10**9, 2**62, 2**63 - 1, -1, -10**9, -(2**63)]
    times = edges + sorted(rng.integers(0, 10**12, 300).tolist()) \
        + rng.integers(-2**63, 2**63 - 1, 300).tolist()
    runs = pb.stamp_runs(times)
    assert [r[0] for r in runs[1:]] == [r[1] for r in runs[:-1]] and runs[-1][1] == len(times)
    assert [bytes(S[i]) for _, _, S in runs for i in range(len(S))] == [ref(t) for t in times]
    assert pb.stamp(times[5]) == ref(times[5]) and pb.stamp_runs([]) == []


def test_the_records_template_holds_mcaps_headers(setup):
    """A protobuf batch's buffer is the MESSAGE records Writer.add_message writes (header,
    then the data), one after another, and its messages are their data."""
    sc, slots, steps = setup
    lg = ml.McapLogger("unused.mcap", sc, slots, stream=io.BytesIO())
    rows = np.array([V[lg._used] for _, V in steps[:9]])
    times = [t for t, _ in steps[:9]]
    batch = lg._proto.encode_rows(rows, lg._derived, times)
    buf = batch.buffer.tobytes()
    datas = batch.messages()
    cids, tt = lg._ids_times(times)
    expect = b"".join(struct.pack("<BQHIQQ", 5, 22 + len(d), c, 0, t, t) + d
                      for c, t, d in zip(cids, tt, datas))
    assert buf == expect
    assert batch.starts.shape == (9, len(lg._channels))
    lg.finish()


def test_the_chunk_buffer_is_a_bytesio():
    """_ChunkBuffer: what RecordBuilder does with a BytesIO (writes, a seek back to patch a
    length, tell, getvalue) gives the same bytes, chunk after chunk in the same memory."""
    buf, rng = ca._ChunkBuffer(), np.random.default_rng(5)
    for size in (5000, 200, 70_000, 0, 3000):
        ref, fresh = io.BytesIO(), io.BytesIO(b"carried over")
        ref.write(fresh.getvalue())
        buf.adopt(fresh)
        for _ in range(40):
            data = rng.integers(0, 256, int(rng.integers(0, size + 1)), dtype=np.uint8)
            for f in (ref, buf):
                f.write(data if f is buf else data.tobytes())
            if len(data) >= 8 and rng.random() < 0.3:     # a record's length, patched
                for f in (ref, buf):
                    end = f.tell()
                    f.seek(end - len(data) + 1)
                    f.write(b"\x01\x02\x03")
                    f.seek(end)
            assert buf.tell() == ref.tell()
        assert bytes(buf.getvalue()) == ref.getvalue()


def test_add_message_and_the_appender_on_one_channel():
    """Writer.add_message's entries (tuples) and the appender's (blocks) in one message index,
    in order: the file add_message alone writes."""
    from mcap.writer import Writer

    def log(appender):
        out = io.BytesIO()
        w = Writer(out)
        w.start("", "test")
        cid = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(cid, 5, b"a", 5)
        if appender:
            ca.ChunkAppender(w).add_messages([b"b", b"cc"], [cid, cid], [6, 7], [6, 7], [cid])
        else:
            w.add_message(cid, 6, b"b", 6)
            w.add_message(cid, 7, b"cc", 7)
        w.add_message(cid, 8, b"d", 8)
        w.finish()
        return out.getvalue()
    assert log(True) == log(False)
