"""MCAP logging of a co-simulation run (JSON messages, jsonschema schemas, Foxglove-ready).

The logger watches the master from outside: the master hands it the vector V of every value
it read or set at a communication point, and the logger writes one message per topic per
step with log time = simulation time (ns).  Topic names and fields are a contract
(DESIGN.md "Logs"): fields may be added, never renamed.

Messages are built from prebuilt bytes %-templates (faster than json.dumps).  The logger
keeps the values of BATCH steps and then writes them in one pass: their numbers formatted
at once, exactly (round trip of every float64: orjson when it is installed, else '%.17g'),
the messages of each step filled in one template, and the records appended to the writer's
open chunk in one write (cosim.log.chunk_appender, the one user of the mcap writer's private
internals; mcap 1.6.0's ``Writer.add_message`` costs ~11 us a message in Python record
plumbing).  In the dual-arm benchmark this costs about 50 us a step timed alone and
60-80 us inside the co-simulation loop.
"""

from __future__ import annotations

import json
import re
import time as _time
from dataclasses import dataclass
from operator import itemgetter

import numpy as np
from mcap.writer import CompressionType, Writer

from cosim.log import foxglove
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

__all__ = ["TOPIC_NAMES", "Topic", "layout", "McapLogger", "topic_known"]


_COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD,
                "none": CompressionType.NONE}

LOG_LEVEL = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def _vec(n, desc):
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
            "description": desc}


def _num(desc):
    return {"type": "number", "description": desc}


@dataclass
class Field:
    """One JSON field: name, kind ('vec' | 'num' | 'bool' | 'norm'), signal, element count."""
    name: str
    kind: str
    signal: str          # "instance.variable" (base name of a vector) ; for 'norm': the vector
    n: int
    desc: str
    part: tuple = None   # (a, b): elements a..b-1 of the signal (0-based) when only part is used


@dataclass
class Topic:
    name: str
    schema_name: str
    fields: list


def _model_instances(scenario, model_name):
    return [n for n, i in scenario.instances.items() if i.model.model_name == model_name]


def _arm_index(scenario, name):
    inst = scenario.instances[name]
    if "arm_index" in inst.model.vars:
        v = scenario.value(f"{name}.arm_index")
        if isinstance(v, int) and v > 0:
            return v
    m = re.search(r"(\d+)$", name)
    return int(m.group(1)) if m else 1


def layout(scenario):
    """The topics of DESIGN.md's table that this scenario can fill, from instance models.

    Returns (topics, tf) where tf is a list of (child_frame_id, signal, offset) with offset
    the 0-based first element of a 7-number pose inside the signal.
    """
    arms = sorted(_model_instances(scenario, "ArmController"),
                  key=lambda n: _arm_index(scenario, n))
    duals = _model_instances(scenario, "DualArmObjectPlant")
    singles = _model_instances(scenario, "SurfaceContactPlant")
    plant = duals[0] if duals else (singles[0] if singles else None)
    dual = bool(duals)
    topics, tf = [], []

    def has(sig):
        iname, _, var = sig.partition(".")
        return iname in scenario.instances and scenario.instances[iname].model.expand(var)

    def add(name, schema, fields):
        if all(has(f.signal) for f in fields):
            topics.append(Topic(name, schema, fields))

    for arm in arms:
        i = _arm_index(scenario, arm)
        sfx = str(i) if dual else ""
        q = f"{plant}.q{sfx}" if plant else f"{arm}.q"
        add(f"/arm{i}/joints", "rifi.ArmJoints", [
            Field("q", "vec", q, 6, "joint angles (rad)"),
            Field("qd", "vec", f"{plant}.qd{sfx}", 6, "joint rates (rad/s)") if plant else
            Field("qd", "vec", q, 6, "joint rates unavailable: q repeated"),
            Field("tau", "vec", f"{arm}.tau", 6, "commanded joint torques (N m), held over the step")])
        add(f"/arm{i}/wrench", "rifi.ArmWrench", [
            Field("measured", "vec", f"{plant}.wrench{sfx}" if plant else f"{arm}.wrench", 6,
                  "sensor wrench the end effector exerts, world axes (N, N m)"),
            Field("internal", "vec", f"{arm}.internal_wrench", 6, "internal wrench, world axes (eq. 14)"),
            Field("internal_desired", "vec", f"{arm}.internal_wrench_desired", 6,
                  "desired internal wrench, world axes (eq. 17)"),
            Field("force_error", "vec", f"{arm}.force_error", 6, "force error used by the law")])
        if not dual:
            add(f"/arm{i}/tracking", "rifi.Tracking", [
                Field("position_error", "vec", f"{arm}.position_error", 3, "tool position error (m)"),
                Field("position_error_norm", "norm", f"{arm}.position_error", 3, "its norm (m)"),
                Field("orientation_error", "num", f"{arm}.orientation_error", 1,
                      "axis-angle magnitude of R_d R^T (rad)")])
        lp = f"{plant}.arm{i}_link_poses" if dual else f"{plant}.link_poses"
        if plant and has(lp):
            names = ["link1", "link2", "link3", "link4", "link5", "link6", "tool"]
            tf += [(f"arm{i}/{n}", lp, 7 * j) for j, n in enumerate(names)]

    if dual:
        a1 = arms[0] if arms else None
        add("/object/pose", "rifi.ObjectPose", [
            Field("position", "vec", f"{plant}.object_pose", 3, "object position, world (m)", (0, 3)),
            Field("quaternion", "vec", f"{plant}.object_pose", 4, "[x y z w], world", (3, 7)),
            Field("twist", "vec", f"{plant}.object_twist", 6, "[v w], world (m/s, rad/s)")])
        tf.append(("object", f"{plant}.object_pose", 0))
        if a1:
            add("/object/setpoint", "rifi.ObjectPose", [
                Field("position", "vec", f"{a1}.desired_pose", 3, "desired object position (m)", (0, 3)),
                Field("quaternion", "vec", f"{a1}.desired_pose", 4, "desired [x y z w]", (3, 7))])
            add("/object/internal_wrench", "rifi.InternalWrench", [
                Field("measured", "vec", f"{a1}.xi_measured", 6, "internal wrench, object axes"),
                Field("desired", "vec", f"{a1}.xi", 6, "xi, object axes")])
            add("/object/tracking", "rifi.Tracking", [
                Field("position_error", "vec", f"{a1}.position_error", 3, "object position error (m)"),
                Field("position_error_norm", "norm", f"{a1}.position_error", 3, "its norm (m)"),
                Field("orientation_error", "num", f"{a1}.orientation_error", 1,
                      "axis-angle magnitude of R_d R^T (rad)")])
    elif plant:
        add("/surface/contact", "rifi.SurfaceContact", [
            Field("wrench", "vec", f"{plant}.wrench", 6, "wrench the tip exerts on the surface, world"),
            Field("tip_position", "vec", f"{plant}.tip_position", 3, "tip position, world (m)"),
            Field("in_contact", "bool", f"{plant}.in_contact", 1, "tip touches the surface")])
    for src in sorted(_model_instances(scenario, "SignalSource")):
        add(f"/signals/{src}", "rifi.Signal", [
            Field("y", "vec", f"{src}.y", 7, "the source's output y[1..7], in the unit of what it feeds")])
    if scenario.log_topics is not None:
        wanted = set(scenario.log_topics)
        topics = [t for t in topics if t.name in wanted]
        if "/tf" not in wanted:
            tf = []
    return topics, tf


def _schema(topic):
    props = {}
    for f in topic.fields:
        if f.kind == "vec":
            props[f.name] = _vec(f.n, f.desc)
        elif f.kind == "bool":
            props[f.name] = {"type": "boolean", "description": f.desc}
        else:
            props[f.name] = _num(f.desc)
    return {"title": topic.schema_name, "type": "object", "properties": props,
            "required": [f.name for f in topic.fields]}


_NONFINITE = re.compile(r"-?(nan|inf)")


def required_signals(scenario):
    """(instance, variable) pairs the logger reads, in topic order."""
    topics, tf = layout(scenario)
    out = []
    for t in topics:
        for f in t.fields:
            i, _, v = f.signal.partition(".")
            out.append((i, v))
    for _, sig, _ in tf:
        i, _, v = sig.partition(".")
        out.append((i, v))
    seen, uniq = set(), []
    for s in out:
        if s not in seen:
            seen.add(s)
            uniq.append(s)
    return uniq


class McapLogger:
    """Writes one run to one MCAP file; always leaves a finished file (call finish())."""

    BATCH = 100   # steps formatted and written together (0.5 s of a 200 Hz run)
    CHUNK_SIZE = 1 << 20   # bytes of messages per MCAP chunk (mcap's default)

    def __init__(self, path, scenario, slots, compression="lz4", stream=None):
        """slots: dict 'instance.variable' -> list of indices into the master's V;
        stream: an open binary file to write to (a :class:`cosim.sim.output.Claim`'s), else
        the file ``path`` is created.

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
        topics, tf = layout(scenario)
        # Every slot a topic uses is formatted once per step into a JSON number token; the
        # messages of a step are one bytes %-template of tokens: the used slots, then the
        # /tf time stamp, then the fields derived from the slots (norms, bools).
        tokens = _Tokens()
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
        # the used slots of the steps not yet written (see step()) and their log times
        self._rows = np.empty((self.BATCH, u))
        self._times = []
        self._append = _ChunkAppender.of(self.writer)
        sid = self.writer.register_schema("foxglove.Log", "jsonschema",
                                          foxglove.schema_bytes("Log"))
        self._events = self.writer.register_channel("/events", "json", sid)

    def _topic_message(self, t, slots, tokens):
        """Register topic t's schema and channel; returns (channel, template, tokens) of its
        message: a %s a number, the tokens' positions from ``tokens``."""
        sid = self.writer.register_schema(t.schema_name, "jsonschema",
                                          json.dumps(_schema(t)).encode())
        cid = self.writer.register_channel(t.name, "json", sid)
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
        sid = self.writer.register_schema("foxglove.FrameTransforms", "jsonschema",
                                          foxglove.schema_bytes("FrameTransforms"))
        cid = self.writer.register_channel("/tf", "json", sid)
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
            sid = self.writer.register_schema(foxglove.SCENE_SCHEMA_NAME, "jsonschema",
                                              foxglove.schema_bytes("SceneUpdate"))
            cid = self.writer.register_channel(foxglove.SCENE_TOPIC, "json", sid)
            self.writer.add_message(cid, t0, foxglove.scene_message(scenario, layout(scenario)[1]), t0)
            self.n_messages += 1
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
        V.take(self._used, out=self._rows[n])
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

    def _write(self, times):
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
        m = len(self._channels)
        cids = self._channels * n
        tt = [t for t in times for _ in range(m)]
        if self._append is None:
            add_message = self.writer.add_message
            for cid, t, data in zip(cids, tt, datas):
                add_message(cid, t, data, t)
        else:
            self._append.add_messages(datas, cids, tt, times, self._channels)
        self.n_messages += n * m

    def event(self, t_ns, message, level="info", name="cosim"):
        """A foxglove.Log message on /events."""
        sec, nsec = divmod(max(int(t_ns), 0), 1_000_000_000)
        msg = {"timestamp": {"sec": sec, "nsec": nsec}, "level": LOG_LEVEL[level],
               "message": message, "name": name, "file": "", "line": 0}
        self.flush()
        self.writer.add_message(self._events, int(t_ns), json.dumps(msg).encode(), int(t_ns))
        self.n_messages += 1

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
