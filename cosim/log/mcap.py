"""MCAP logging of a co-simulation run (protobuf or JSON messages, Foxglove-ready).

The logger watches the master from outside: the master hands it the vector V of every value
it read or set at a communication point, and the logger writes one message per topic per
step with log time = simulation time (ns).  Topic names and fields are a contract
(DESIGN.md "Logs"): fields may be added, never renamed.

The logger keeps the values of BATCH steps and then writes them in one pass, the records
appended to the writer's open chunk in one write (cosim.log.chunk_appender, the one user of
the mcap writer's private internals; mcap 1.6.0's ``Writer.add_message`` costs ~11 us a
message in Python record plumbing).  The messages of a step are one template in either
encoding ([log] encoding, docs/logs.md):

* "protobuf" (the default): Foxglove's published protobuf schemas, rifi's topics with their
  .proto descriptors embedded (cosim/log/protobuf.py); the template's holes are filled with
  the values' 8 bytes, no number formatted.  The template holds each message's MCAP record
  header too: a batch is the chunk's records, one buffer made by numpy (the messages' own
  bytes are cut out of it only for the tap, or for Writer.add_message).  Foxglove and Rerun
  read it.
* "json": jsonschema schemas; a bytes %-template (faster than json.dumps) whose numbers are
  formatted at once, exactly (round trip of every float64: orjson when it is installed, else
  '%.17g').  Foxglove reads it; Rerun sees its channels but no content.

In the dual-arm benchmark (dual_arm_motion, in process) protobuf costs about a third of
JSON's CPU a step (23 us against 63 us on a host where the protobuf log cost 34 us before
its records template) and 1.8 kB a step (LZ4) against 3.4 kB (benchmarks/bench_cosim.py
--json: step_us_log_protobuf, step_us_log_json, bytes_per_step_*).

A ``tap`` (cosim.live.server.LiveTap: ``rifi run --live``) is handed every channel as it is
registered and every message as it is written, the same bytes, to serve them while the run
goes on.
"""

from __future__ import annotations

import json
import re
import time as _time
from operator import itemgetter

import numpy as np
from mcap.writer import CompressionType, Writer

from cosim.log import foxglove
from cosim.log.layout import Field, Topic, json_schema, layout, required_signals  # noqa: F401 - re-exported
# the fast path (None from .of() on other mcap internals); tests patch it by this name
from cosim.log.chunk_appender import ChunkAppender as _ChunkAppender
from cosim.log.records import seal
from cosim.topics import TOPIC_NAMES, topic_known  # noqa: F401 - re-exported

try:  # optional accelerator: 10x faster float formatting than '%.17g'
    import orjson as _orjson
    _ORJSON_NUMPY = _orjson.OPT_SERIALIZE_NUMPY
except ImportError:  # pragma: no cover - the template path below is exact as well
    _orjson = None
    _ORJSON_NUMPY = 0

__all__ = ["TOPIC_NAMES", "Field", "Topic", "layout", "required_signals", "McapLogger",
           "topic_known"]


_COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD,
                "none": CompressionType.NONE}

LOG_LEVEL = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


_NONFINITE = re.compile(r"-?(nan|inf)")


class McapLogger:
    """Writes one run to one MCAP file; always leaves a finished file (call finish())."""

    BATCH = 100   # steps formatted and written together (0.5 s of a 200 Hz run)
    CHUNK_SIZE = 1 << 20   # bytes of messages per MCAP chunk (mcap's default)

    def __init__(self, path, scenario, slots, compression="lz4", stream=None, encoding=None,
                 tap=None):
        """slots: dict 'instance.variable' -> list of indices into the master's V;
        stream: an open binary file to write to (a :class:`cosim.sim.output.Claim`'s), else
        the file ``path`` is created; encoding: "protobuf" | "json" (None: the scenario's
        log.encoding, protobuf by default); tap: what is also handed every channel and message (see the module
        docstring), or None.

        compression of the chunks (the scenario's log.compression): "lz4" by default,
        about 10-15 us a step cheaper than "zstd" for 1.6x the size (dual_arm_motion: 1.7 MB
        against 1.0 MB); "none" saves another ~10-15 us a step for 2.2x the size (3.7 MB), as
        ros2 bag records by default.  Foxglove and the mcap reader read all three.
        """
        self.path = str(path)
        self.scenario = scenario
        self._own = stream is None
        self._stream = open(self.path, "wb") if stream is None else stream
        # chunk CRCs and the summary CRC are the writer's default; the data section's CRC
        # (in DataEnd: every byte before it, metadata and attachments included) is asked for
        self.writer = Writer(self._stream, compression=_COMPRESSION[compression],
                             chunk_size=self.CHUNK_SIZE, enable_data_crcs=True)
        self.writer.start(profile="", library="rifi cosim")
        self.n_messages = 0
        self._finished = False
        self.encoding = encoding or getattr(scenario, "log_encoding", "protobuf")
        if self.encoding not in ("json", "protobuf"):
            raise ValueError(f"log encoding {self.encoding!r}: json or protobuf")
        self.tap = tap
        self._proto = None
        topics, tf = layout(scenario)
        tokens = _Tokens()
        if self.encoding == "protobuf":
            self._proto_init(topics, tf, slots, tokens)
            self._scene(scenario, bool(tf))
            self._events = self._channel("/events", "foxglove.Log")
            return
        # Every slot a topic uses is formatted once per step into a JSON number token; the
        # messages of a step are one bytes %-template of tokens: the used slots, then the
        # /tf time stamp, then the fields derived from the slots (norms, bools).
        messages = [self._topic_message(t, slots, tokens) for t in topics]  # (channel, template, tokens)
        if tf:
            messages.append(self._tf_message(tf, slots, tokens))
        self._scene(scenario, bool(tf))
        u = len(tokens.used)

        def where(x):   # a token's index in a step's list [used slots..., stamp, derived...]
            return x if isinstance(x, int) else u if x[0] == "stamp" else u + 1 + x[1]

        self._used = np.array(tokens.used, dtype=np.intp)
        self._derived = [(kind, np.array(ps, dtype=np.intp)) for kind, ps in tokens.derived]
        self._channels = [cid for cid, _, _ in messages]
        # newlines between the messages: JSON text here never holds one
        self._template = "\n".join(fmt for _, fmt, _ in messages).encode()
        self._args = _getter([where(x) for _, _, idx in messages for x in idx])
        self._batch_rows(u)
        self._append = _ChunkAppender.of(self.writer)
        self._events = self._channel("/events", "foxglove.Log")

    def _batch_rows(self, u):
        """The used slots of the steps not yet written (step(): row by row), and their times."""
        self._rows = np.empty((self.BATCH, u))
        self._row = list(self._rows)
        self._top = int(self._used.max()) if len(self._used) else -1
        self._times = []

    def _channel(self, topic, schema_name, schema_data=None):
        """Register a topic's schema and channel in the log's encoding (a foxglove.* schema:
        Foxglove's published one; else ``schema_data``); the tap is told.  Returns its id."""
        enc = self.encoding
        if schema_data is None:
            name = schema_name.removeprefix("foxglove.")
            schema_data = foxglove.schema_bytes(name) if enc == "json" else \
                _protobuf().foxglove_schema(name)
        sch_enc = "protobuf" if enc == "protobuf" else "jsonschema"
        sid = self.writer.register_schema(schema_name, sch_enc, schema_data)
        cid = self.writer.register_channel(topic, enc, sid)
        if self.tap is not None:
            self.tap.channel(cid, topic, enc, schema_name, sch_enc, schema_data)
        if enc == "protobuf":
            self._schemas[cid] = (schema_name, schema_data)
        return cid

    def _proto_init(self, topics, tf, slots, tokens):
        """The protobuf layout: each topic's channel, one StepEncoder for a step's messages
        (cosim.log.protobuf.step_encoder: columns the used slots, then the derived norms)."""
        pb = _protobuf()
        self._schemas = {}
        self._channels = [self._channel(t.name, t.schema_name,
                                        pb.topic_schema(t.schema_name, t.fields)) for t in topics]
        if tf:
            self._channels.append(self._channel("/tf", "foxglove.FrameTransforms"))
        self._proto = pb.step_encoder(topics, tf, slots, tokens, self._channels)
        self._used = np.array(tokens.used, dtype=np.intp)
        self._derived = [(kind, np.array(ps, dtype=np.intp)) for kind, ps in tokens.derived]
        self._batch_rows(len(tokens.used))
        self._append = _ChunkAppender.of(self.writer)

    def _topic_message(self, t, slots, tokens):
        """Register topic t's schema and channel; returns (channel, template, tokens) of its
        message: a %s a number, the tokens' positions from ``tokens``."""
        cid = self._channel(t.name, t.schema_name, json.dumps(json_schema(t)).encode())
        parts, idx = [], []
        for f in t.fields:
            s_ = slots[f.signal]
            if f.part:
                s_ = s_[f.part[0]:f.part[1]]
            if f.kind == "vec":
                parts.append(f'"{f.name}":[' + ",".join(["%s"] * len(s_)) + "]")
                idx += [tokens.of(j) for j in s_]
            else:
                parts.append(f'"{f.name}":%s')
                if f.kind == "num":
                    idx.append(tokens.of(s_[0]))
                else:   # 'bool' of one slot, 'norm' of a vector
                    idx.append(tokens.derive(f.kind, s_))
        return cid, "{" + ",".join(parts) + "}", idx

    def _tf_message(self, tf, slots, tokens):
        """Register /tf; returns (channel, template, tokens) of its message: one transform a
        frame, each stamped with the step's time."""
        cid = self._channel("/tf", "foxglove.FrameTransforms")
        one = ('{"timestamp":%s,"parent_frame_id":"world","child_frame_id":"FRAME",'
               '"translation":{"x":%s,"y":%s,"z":%s},'
               '"rotation":{"x":%s,"y":%s,"z":%s,"w":%s}}')
        items, idx = [], []
        for frame, sig, off in tf:
            items.append(one.replace("FRAME", frame))
            idx += [("stamp",)] + [tokens.of(j) for j in slots[sig][off:off + 7]]
        return cid, '{"transforms":[' + ",".join(items) + "]}", idx

    def _scene(self, scenario, has_tf):
        """The arms' geometry on /scene, once at the start (frame-locked to /tf, no expiry),
        and the Foxglove layout for the run's kind as an attachment."""
        t0 = int(round(scenario.start_time * 1e9))
        wanted = scenario.log_topics is None or "/scene" in scenario.log_topics
        if has_tf and wanted:
            cid = self._channel(foxglove.SCENE_TOPIC, foxglove.SCENE_SCHEMA_NAME)
            tf = layout(scenario)[1]
            data = foxglove.scene_message(scenario, tf) if self.encoding == "json" else \
                self._encode(cid, foxglove.scene_update(scenario, tf))
            self.writer.add_message(cid, t0, data, t0)
            self.n_messages += 1
            if self.tap is not None:
                self.tap.message(cid, t0, data, latch=True)
        kind = foxglove.scenario_kind(scenario)
        if kind:
            self.writer.add_attachment(_time.time_ns(), t0, f"foxglove_layout_{kind}.json",
                                       "application/json", foxglove.layout_bytes(kind, scenario))

    # -- records -------------------------------------------------------------------------
    def metadata(self, name, data):
        """A metadata record; values are converted to str (JSON for non-strings) and the
        record is sealed with its checksum (cosim.log.records.seal: MCAP has none for
        metadata; `rifi review` checks it)."""
        self.flush()
        self.writer.add_metadata(name, seal(name, {k: v if isinstance(v, str) else json.dumps(v)
                                                   for k, v in data.items()}))

    def attach(self, name, data, media_type="application/toml"):
        now = _time.time_ns()
        self.flush()
        self.writer.add_attachment(now, 0, name, media_type, data)

    def step(self, t_ns, V, finite=True):
        """One message per topic for the communication point at t_ns (V: the master's values).

        The used slots are copied; the messages of BATCH steps are then written in one pass
        (:meth:`flush`: the per-call costs are paid once a batch).  Every writer call and
        finish() writes the pending steps first.  ``finite`` is accepted for the master's
        call; non-finite values are written as null either way.
        """
        n = len(self._times)
        if n == 0 and len(V) <= self._top:      # take(mode="clip") would not say it
            raise IndexError(f"a step of {len(V)} values; the log reads slot {self._top}")
        V.take(self._used, out=self._row[n], mode="clip")   # 'raise' would buffer the copy
        self._times.append(t_ns)
        if n + 1 == self.BATCH:
            self.flush()

    def flush(self):
        """Write the messages of the pending steps.  The numbers of all of them are
        formatted in one pass (orjson if installed: shortest round-trip repr, NaN -> null,
        about 40 ns a number; else '%.17g', exact round trip, non-finite -> null); then the
        messages of each step are one template, filled and split in C."""
        times = self._times
        try:
            if times and self._channels:
                self._write(times)
        finally:
            times.clear()   # written or not (an error): never twice, and finish() still runs

    def _encode(self, cid, d):
        """A protobuf message of channel cid from the JSON encoding's dict."""
        name, data = self._schemas[cid]
        return _protobuf().encode_dict(name, data, d)

    def _write(self, times):
        n = len(times)
        batch = None if self._proto is None else \
            self._proto.encode_rows(self._rows[:n], self._derived, times)
        datas = None                    # the messages' own bytes, made only where needed
        if batch is not None and self._append is not None:
            # the batch is the chunk's MESSAGE records already (their headers are in the
            # step's template): one write
            self._append.add_records(batch.buffer, batch.starts, times, self._channels)
        else:
            datas = self._write_json(times) if batch is None else batch.messages()
            cids, tt = self._ids_times(times)
            if self._append is None:
                add_message = self.writer.add_message
                for cid, t, data in zip(cids, tt, datas):
                    add_message(cid, t, data, t)
            else:
                self._append.add_messages(datas, cids, tt, times, self._channels)
        self.n_messages += n * len(self._channels)
        if self.tap is not None:
            self.tap.messages(*self._ids_times(times), batch.messages() if datas is None else datas)

    def _ids_times(self, times):
        """The channel and the log time of each message of the steps at ``times``."""
        m = len(self._channels)
        return self._channels * len(times), [t for t in times for _ in range(m)]

    def _write_json(self, times):
        n = len(times)
        rows = self._rows[:n]
        u = rows.shape[1]
        tokens = _tokens(rows.ravel())
        extra = [[b'{"sec":%d,"nsec":%d}' % divmod(t, 1_000_000_000) for t in times]]
        for kind, ps in self._derived:
            if kind == "bool":
                extra.append([b"true" if v else b"false" for v in rows[:, ps[0]].tolist()])
            else:
                extra.append(_tokens(np.sqrt(np.square(rows[:, ps]).sum(axis=1))))
        template, args = self._template, self._args
        datas = []
        for i, ext in enumerate(zip(*extra)):
            tok = tokens[i * u:(i + 1) * u]
            tok += ext
            datas += (template % args(tok)).split(b"\n")
        return datas

    def event(self, t_ns, message, level="info", name="cosim"):
        """A foxglove.Log message on /events."""
        sec, nsec = divmod(max(int(t_ns), 0), 1_000_000_000)
        msg = {"timestamp": {"sec": sec, "nsec": nsec}, "level": LOG_LEVEL[level],
               "message": message, "name": name, "file": "", "line": 0}
        self.flush()
        data = json.dumps(msg).encode() if self._proto is None else self._encode(self._events, msg)
        self.writer.add_message(self._events, int(t_ns), data, int(t_ns))
        self.n_messages += 1
        if self.tap is not None:
            self.tap.message(self._events, int(t_ns), data)

    def finish(self):
        """Write the summary and close the file (idempotent)."""
        if self._finished:
            return
        self._finished = True
        try:
            self.flush()
            self.writer.finish()
        finally:
            if self._own:
                self._stream.close()
            else:
                self._stream.flush()
            if self.tap is not None:        # the live server ends with the log
                self.tap.close()


def _protobuf():
    """cosim.log.protobuf, imported when a protobuf log is first written (google.protobuf and
    foxglove-sdk are not imported by a JSON run)."""
    from cosim.log import protobuf
    return protobuf


class _Tokens:
    """The slots of the master's V that a step's messages use, in order of first use (each
    becomes one JSON number token a step), and the fields derived from them."""

    def __init__(self):
        self.used, self._pos = [], {}
        self.derived = []            # (kind 'bool' | 'norm', positions in used)

    def of(self, slot):
        """The position of slot's token among the used slots (added on first use)."""
        if slot not in self._pos:
            self._pos[slot] = len(self.used)
            self.used.append(slot)
        return self._pos[slot]

    def derive(self, kind, slots):
        """A derived field ('bool' of one slot, 'norm' of a vector): its token reference."""
        self.derived.append((kind, [self.of(j) for j in slots]))
        return ("derived", len(self.derived) - 1)


def _tokens(values):
    """JSON number tokens (bytes) of a float array: shortest round trip with orjson, else
    '%.17g'; NaN and inf -> null."""
    if not len(values):
        return []
    if _orjson is not None:
        return _orjson.dumps(values, option=_ORJSON_NUMPY)[1:-1].split(b",")
    out = (",".join(["%.17g"] * len(values)) % tuple(values.tolist())).encode().split(b",")
    return [b"null" if _NONFINITE.fullmatch(x.decode()) else x for x in out]


def _getter(idx):
    """A callable list -> tuple of list[idx...] (itemgetter returns a scalar for one index)."""
    if len(idx) < 2:
        return (lambda v: ()) if not idx else (lambda v, i=idx[0]: (v[i],))
    return itemgetter(*idx)
