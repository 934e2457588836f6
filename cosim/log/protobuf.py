"""The protobuf encoding of a run's log (``[log] encoding = "protobuf"``): schemas and messages.

* Foxglove's topics (``/tf``, ``/scene``, ``/events``) carry Foxglove's published protobuf
  schemas, the ``FileDescriptorSet`` that foxglove-sdk embeds in the MCAP files it writes
  (:func:`foxglove_schema`: ``foxglove.messages.FrameTransforms.get_schema()``).
* rifi's own topics carry a ``.proto`` descriptor of their own (:func:`topic_schema`): one
  proto3 file ``rifi/NAME.proto``, message ``rifi.NAME``, one field a JSON field, numbered in
  the topic's order (a vector: ``repeated double``, packed; a number: ``double``; a flag:
  ``bool``).  The field names are the JSON ones, so a Foxglove message path
  (``/arm1/wrench.internal_desired[2]``) reads either encoding.

The messages of a step have a fixed layout but for /tf's time stamps: every field is written,
zeros included (proto3 decoders read an explicit zero as the default), so a step's messages are
one byte template (a stamp length) in which the values' 8 bytes sit at known offsets.
:class:`StepEncoder` fills the templates of a batch of steps with a few numpy operations,
whatever the number of values (no number is formatted): float64 values are copied bit for bit,
NaN and infinities included.  For the logger the template holds each message's MCAP record
header too: a batch is the records of the writer's chunk, in one buffer.

Decoding (cosim.review.load, the tests) goes through google's protobuf runtime and the
descriptor the file embeds: :func:`decode` returns the JSON encoding's dict (a Timestamp or
Duration as ``{"sec", "nsec"}``, as Foxglove's JSON schemas have them).
"""

from __future__ import annotations

from functools import lru_cache
from itertools import groupby
from typing import NamedTuple

import numpy as np

from cosim.log.chunk_appender import HEADER, header_prefix

__all__ = ["ENCODINGS", "FOXGLOVE_NAMES", "foxglove_schema", "topic_schema", "message_class",
           "message_dict", "decode", "decoder", "to_dict", "from_dict", "encode_dict", "stamp",
           "stamp_runs", "Node", "Batch", "StepEncoder", "step_encoder", "field_node", "tf_node"]

#: the log's message encodings ([log] encoding) and their MCAP schema encodings
ENCODINGS = {"json": "jsonschema", "protobuf": "protobuf"}
FOXGLOVE_NAMES = ("FrameTransforms", "SceneUpdate", "Log")
_TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")


# -- schemas -----------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def foxglove_schema(name) -> bytes:
    """Foxglove's protobuf schema of 'FrameTransforms' | 'SceneUpdate' | 'Log' ('foxglove.'
    prefix accepted): the FileDescriptorSet foxglove-sdk writes (its dependencies first)."""
    name = name.removeprefix("foxglove.")
    if name not in FOXGLOVE_NAMES:
        raise KeyError(f"no Foxglove protobuf schema {name!r} in rifi's logs; have "
                       f"{', '.join(FOXGLOVE_NAMES)}")
    import foxglove.messages as fm
    return bytes(getattr(fm, name).get_schema().data)


def topic_schema(schema_name, fields) -> bytes:
    """The FileDescriptorSet (bytes) of one of rifi's topics: ``schema_name`` 'rifi.NAME',
    ``fields`` cosim.log.mcap.Field-like (name, kind 'vec' | 'num' | 'norm' | 'bool')."""
    from google.protobuf import descriptor_pb2 as d
    package, _, message = schema_name.rpartition(".")
    fdp = d.FileDescriptorProto(name=f"{package}/{message}.proto", package=package,
                                syntax="proto3")
    msg = fdp.message_type.add(name=message)
    for i, f in enumerate(fields, 1):
        vec = f.kind == "vec"
        msg.field.add(name=f.name, number=i, json_name=f.name,
                      type=d.FieldDescriptorProto.TYPE_BOOL if f.kind == "bool"
                      else d.FieldDescriptorProto.TYPE_DOUBLE,
                      label=d.FieldDescriptorProto.LABEL_REPEATED if vec
                      else d.FieldDescriptorProto.LABEL_OPTIONAL)
    return d.FileDescriptorSet(file=[fdp]).SerializeToString()


@lru_cache(maxsize=64)
def message_class(schema_name, data: bytes):
    """The message class of schema ``schema_name`` from its FileDescriptorSet ``data`` (a pool
    of its own: two schemas of one name, /object/pose's and /object/setpoint's, never meet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    pool = descriptor_pool.DescriptorPool()
    files = list(descriptor_pb2.FileDescriptorSet.FromString(data).file)
    added = set()
    while files:                        # dependencies first, whatever the set's order
        ready = [f for f in files if set(f.dependency) <= added]
        if not ready:
            raise ValueError(f"schema {schema_name}: unresolved imports "
                             f"{sorted(set().union(*(f.dependency for f in files)) - added)}")
        for f in ready:
            pool.Add(f)
            added.add(f.name)
            files.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def message_dict(schema, channel, message) -> dict:
    """A message of a rifi log as a dict, whatever its encoding: the (schema, channel,
    message) records of mcap's ``make_reader(f).iter_messages()``."""
    if channel.message_encoding == "json":
        import json
        return json.loads(message.data)
    if channel.message_encoding != "protobuf":
        raise ValueError(f"{channel.topic}: message encoding {channel.message_encoding!r} "
                         "is not one rifi writes")
    return decode(schema.name, schema.data, message.data)


def decode(schema_name, data: bytes, message: bytes) -> dict:
    """One message as the JSON encoding's dict (every field, defaults included)."""
    return decoder(schema_name, data)(message)


def decoder(schema_name, data: bytes):
    """bytes -> the JSON encoding's dict, for the messages of one schema.  A message that is
    not one of the schema (or a schema that does not load) raises ValueError."""
    from google.protobuf.message import DecodeError
    try:
        parse = message_class(schema_name, data).FromString
    except (KeyError, TypeError, DecodeError) as e:
        raise ValueError(f"schema {schema_name!r} does not load: {e}") from None

    def decode_one(message):
        try:
            return to_dict(parse(message))
        except DecodeError as e:
            raise ValueError(str(e)) from None
    return decode_one


def to_dict(msg) -> dict:
    """A message as the JSON encoding's dict (Timestamp, Duration: {"sec", "nsec"})."""
    return _converter(msg.DESCRIPTOR)(msg)


_CONVERTERS = {}


def _converter(desc):
    """message -> dict for one message descriptor, its fields' conversions planned once."""
    conv = _CONVERTERS.get(desc)
    if conv is not None:
        return conv
    if desc.full_name in _TIME_TYPES:
        def conv(m):
            return {"sec": m.seconds, "nsec": m.nanos}
        _CONVERTERS[desc] = conv
        return conv
    _CONVERTERS[desc] = lambda m, d=desc: _CONVERTERS[d](m)   # a message type that holds itself
    plan = []
    for fd in desc.fields:
        sub = None if fd.message_type is None else _converter(fd.message_type)
        plan.append((fd.name, _repeated(fd), sub))
    scalars = tuple(n for n, rep, sub in plan if sub is None and not rep)
    if len(scalars) == len(plan):
        from operator import attrgetter
        get = attrgetter(*scalars) if scalars else (lambda m: ())
        if len(scalars) == 1:
            def conv(m, get=get, names=scalars):
                return {names[0]: get(m)}
        else:
            def conv(m, get=get, names=scalars):
                return dict(zip(names, get(m)))
    else:
        def conv(m, plan=plan):
            out = {}
            for name, rep, sub in plan:
                v = getattr(m, name)
                if sub is None:
                    out[name] = list(v) if rep else v
                else:
                    out[name] = [sub(x) for x in v] if rep else sub(v)
            return out
    _CONVERTERS[desc] = conv
    return conv


def _repeated(fd):
    """Whether a field is repeated (FieldDescriptor.is_repeated from protobuf 6.31 on, where
    ``label`` is deprecated; ``label`` before, removed in 7)."""
    rep = getattr(fd, "is_repeated", None)
    return rep if rep is not None else fd.label == fd.LABEL_REPEATED


def from_dict(msg, d):
    """Fill message ``msg`` from the JSON encoding's dict ``d`` (times as {"sec", "nsec"})."""
    for key, v in d.items():
        fd = msg.DESCRIPTOR.fields_by_name[key]
        sub = fd.message_type
        if sub is None:
            if _repeated(fd):
                getattr(msg, key).extend(v)
            else:
                setattr(msg, key, v)
            continue
        fill = _fill_time if sub.full_name in _TIME_TYPES else from_dict
        if _repeated(fd):
            for x in v:
                fill(getattr(msg, key).add(), x)
        else:
            fill(getattr(msg, key), v)
    return msg


def _fill_time(m, d):
    m.seconds, m.nanos = int(d["sec"]), int(d["nsec"])
    return m


def encode_dict(schema_name, data: bytes, d: dict) -> bytes:
    """A message of schema ``schema_name`` (FileDescriptorSet ``data``) from the JSON
    encoding's dict: /scene once, /events."""
    return from_dict(message_class(schema_name, data)(), d).SerializeToString()


# -- the fixed layout of a step's messages ---------------------------------------------------------
def _varint(v) -> bytes:
    """Protobuf's base-128 varint of an integer (a negative one as its 64-bit two's complement)."""
    if 0 <= v < 0x80:
        return bytes((v,))
    if v < 0:
        v += 1 << 64
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


# a varint of a value below 2**(7 k) has k bytes (a negative int64, taken as 64 bits: 10)
_VARINT_LIMITS = np.array([1 << 7 * k for k in range(1, 10)], dtype=np.uint64)
_VARINT_SHIFTS = np.arange(0, 70, 7, dtype=np.uint64)      # its bytes' bits


def stamp_runs(times) -> list:
    """The google.protobuf.Timestamp bodies (seconds and nanos both written) of times (ns), a
    batch at once: [(start, stop, bodies (stop - start, length) uint8)], runs of steps whose
    varints have the same lengths (a batch has one or two: the nanos' length changes at
    2.1 ms, 268 ms, 1 s)."""
    if not len(times):
        return []
    v = np.stack(np.divmod(np.array(times, dtype=np.int64), 1_000_000_000), axis=-1)
    v = v.view(np.uint64)           # (steps, 2): seconds (< 0: 64-bit two's complement), nanos
    k = 1 + np.searchsorted(_VARINT_LIMITS, v, side="right")          # their varints' lengths
    # every byte of both (10 bytes each: 7 bits and the continuation bit; the last byte of a
    # varint has none, cleared below)
    b = (v[..., None] >> _VARINT_SHIFTS).astype(np.uint8) | 0x80
    cuts = [0, *(np.flatnonzero((k[1:] != k[:-1]).any(axis=1)) + 1).tolist(), len(v)]
    runs = []
    for start, stop in zip(cuts, cuts[1:]):
        ks, kn = k[start].tolist()
        S = np.empty((stop - start, 2 + ks + kn), np.uint8)
        S[:, 0], S[:, 1 + ks] = 0x08, 0x10                  # field 1 (seconds), field 2 (nanos)
        S[:, 1:1 + ks], S[:, 2 + ks:] = b[start:stop, 0, :ks], b[start:stop, 1, :kn]
        S[:, [ks, -1]] &= 0x7F                               # the varints' last bytes
        runs.append((start, stop, S))
    return runs


def stamp(t_ns) -> bytes:
    """The body of a google.protobuf.Timestamp of t_ns (seconds, nanos: both written)."""
    return stamp_runs([int(t_ns)])[0][2].tobytes()


class Node:
    """A piece of a message's layout: 'const' bytes, an 'f64' value (column ref), a 'bool'
    (column ref), the step's 'stamp', or a 'len' field (its number and children)."""

    __slots__ = ("kind", "value", "children", "_laid")

    def __init__(self, kind, value=None, children=()):
        self.kind, self.value, self.children = kind, value, list(children)
        self._laid = None

    def flat(self, ls, out) -> int:
        """Append (kind, value) pieces, the length prefixes resolved for stamp length ls;
        returns their size (bytes).  A 'len' field's children are laid out first (each node
        visited once), then its prefix; one without a stamp inside is laid out once, for any
        ls (an encoder lays out /tf again for every stamp length, not its vectors)."""
        if self.kind != "len":
            out.append((self.kind, self.value))
            return len(self.value) if self.kind == "const" else _WIDTHS.get(self.kind, ls)
        laid = self._laid
        if laid is None:
            body = []
            size = sum([c.flat(ls, body) for c in self.children])
            prefix = _varint(self.value << 3 | 2) + _varint(size)
            laid = [("const", prefix), *body], len(prefix) + size
            if all(kind != "stamp" for kind, _ in body):
                self._laid = laid
        out += laid[0]
        return laid[1]


_WIDTHS = {"f64": 8, "bool": 1}     # and a 'stamp': its length


def field_node(number, kind, refs):
    """The pieces of one field: 'vec' (packed doubles), 'num' / 'norm' (a double), 'bool'."""
    if kind == "vec":
        return Node("len", number, [Node("f64", r) for r in refs])
    if kind == "bool":
        return [Node("const", _varint(number << 3)), Node("bool", refs[0])]
    return [Node("const", _varint(number << 3 | 1)), Node("f64", refs[0])]


def tf_node(frames):
    """foxglove.FrameTransforms (field numbers of Foxglove's schema): frames [(child frame id,
    7 refs x y z qx qy qz qw)], each stamped with the step's time, parent 'world'."""
    def doubles(refs):
        return [n for i, r in enumerate(refs, 1) for n in (Node("const", bytes([i << 3 | 1])),
                                                           Node("f64", r))]
    items = []
    for child, refs in frames:
        items.append(Node("len", 1, [
            Node("len", 1, [Node("stamp")]),
            Node("const", b"\x12" + _varint(5) + b"world"),
            Node("const", b"\x1a" + _varint(len(child.encode())) + child.encode()),
            Node("len", 4, doubles(refs[:3])), Node("len", 5, doubles(refs[3:7]))]))
    return items


def step_encoder(topics, tf, slots, tokens, channels=None):
    """The StepEncoder of a log's step: one message per topic (cosim.log.mcap.layout's topics,
    in order), then /tf (its (frame, signal, offset) rows) if any.  ``tokens`` (the logger's
    cosim.log.mcap token table) gives each slot its column, in order of first use; a norm is a
    derived column, after the used slots.  channels: the messages' MCAP channel ids (see
    :class:`StepEncoder`)."""
    nodes = []
    for t in topics:
        msg = []
        for i, f in enumerate(t.fields, 1):
            s_ = slots[f.signal]
            if f.part:
                s_ = s_[f.part[0]:f.part[1]]
            refs = [tokens.derive("norm", s_)] if f.kind == "norm" else \
                [tokens.of(j) for j in (s_ if f.kind == "vec" else s_[:1])]
            node = field_node(i, "num" if f.kind == "norm" else f.kind, refs)
            msg += node if isinstance(node, list) else [node]
        nodes.append(msg)
    if tf:
        nodes.append(tf_node([(frame, [tokens.of(j) for j in slots[sig][off:off + 7]])
                              for frame, sig, off in tf]))
    u = len(tokens.used)
    for msg in nodes:                       # derived refs -> their columns after the used slots
        _resolve(msg, u)
    return StepEncoder(nodes, channels)


def _resolve(nodes, u):
    for n in nodes:
        if isinstance(n.value, tuple):
            n.value = u + n.value[1]
        _resolve(n.children, u)


class Batch(NamedTuple):
    """The messages of a batch of steps in one buffer, step after step, in the encoder's
    order (with its channels, as MCAP MESSAGE records: header, then data); starts (steps,
    messages): where each record starts in buffer (it ends where the next one starts)."""

    buffer: np.ndarray      # uint8
    starts: np.ndarray
    header: int             # bytes of a record before its data: HEADER with channels, else 0

    def messages(self) -> list:
        """The messages' data (bytes), step by step."""
        buf = self.buffer.tobytes()
        starts = self.starts.ravel().tolist()
        return [buf[a + self.header:b] for a, b in zip(starts, starts[1:] + [len(buf)])]


class _Layout(NamedTuple):
    """A step's template for one stamp length (StepEncoder._compile)."""

    template: np.ndarray    # uint8, the step's bytes but for its holes
    words: list             # 8-byte holes: [(phase p, words from p on, word indices, columns)]
    bdst: np.ndarray        # bool holes: byte offset, column
    bcol: np.ndarray
    sdst: np.ndarray        # stamp holes: byte offset, byte of the stamp
    ssrc: np.ndarray
    starts: np.ndarray      # (messages,) where each record starts in a step


class StepEncoder:
    """The messages of one step as one template; :meth:`encode_rows` fills it for a batch.

    messages: one list of top-level :class:`Node` s a message; a node's column ref is an int
    (a column of the batch's value matrix X).  channels: None, or each message's MCAP channel
    id: each message is then preceded by its MESSAGE record's header (chunk_appender's
    header_prefix, then the log and publish time: the step's time).  The 8-byte holes
    (doubles, times) are filled by their offset modulo 8, each phase one assignment of uint64
    words; the bools in one, the stamps' bytes in one."""

    def __init__(self, messages, channels=None):
        self.messages = messages
        self.channels = None if channels is None else list(channels)
        self._stamped = [any(self._has_stamp(n) for n in m) for m in messages]
        self.stamped = any(self._stamped)
        self._parts, self._compiled = {}, {}

    def _has_stamp(self, node):
        return node.kind == "stamp" or any(self._has_stamp(c) for c in node.children)

    def _part(self, j, ls):
        """Message j's part of a step's template (its record, with channels) for stamp length
        ls: (bytes; the offsets and columns of its 8-byte holes, doubles and times (column -1:
        the step's time, the last column of _fill's matrix); of its bools; where its stamps
        start)."""
        pieces = []
        size = sum([n.flat(ls, pieces) for n in self.messages[j]])
        tpl, wdst, wsrc, bdst, bcol, sdst = bytearray(), [], [], [], [], []
        if self.channels is not None:
            tpl += header_prefix(self.channels[j], size)
            wdst += (len(tpl), len(tpl) + 8)               # log time, publish time
            wsrc += (-1, -1)
            tpl += bytes(16)
        for kind, v in pieces:
            o = len(tpl)
            if kind == "const":
                tpl += v
            elif kind == "f64":
                wdst.append(o)
                wsrc.append(v)
                tpl += bytes(8)
            elif kind == "bool":
                bdst.append(o)
                bcol.append(v)
                tpl += b"\x00"
            else:
                sdst.append(o)
                tpl += bytes(ls)
        return (bytes(tpl), *(np.array(x, dtype=np.intp) for x in (wdst, wsrc, bdst, bcol, sdst)))

    def _compile(self, ls) -> _Layout:
        """The template of a step whose stamps have ls bytes: its messages' parts one after
        another (those without a stamp laid out once, whatever ls)."""
        keys = [(j, ls if stamped else 0) for j, stamped in enumerate(self._stamped)]
        parts = [self._parts.get(k) or self._parts.setdefault(k, self._part(*k)) for k in keys]
        tpls, wdst, wsrc, bdst, bcol, sdst = zip(*parts)
        at = np.cumsum([0] + [len(t) for t in tpls])        # where each part starts
        L = int(at[-1])

        def shifted(holes):             # the parts' offsets, from the step's start
            return np.concatenate(holes) + np.repeat(at[:-1], [len(h) for h in holes])
        wdst, wsrc, sdst = shifted(wdst), np.concatenate(wsrc), shifted(sdst)
        # a step's bytes from p on as (L - p) // 8 uint64 words: a hole at o = 8 q + p is word q
        phase = wdst % 8
        words = [(p, (L - p) // 8, wdst[phase == p] // 8, wsrc[phase == p])
                 for p in range(8) if (phase == p).any()]
        return _Layout(np.frombuffer(b"".join(tpls), dtype=np.uint8), words, shifted(bdst),
                       np.concatenate(bcol), (sdst[:, None] + np.arange(ls)).ravel(),
                       np.tile(np.arange(ls), len(sdst)), at[:-1])

    def encode(self, X, stamps=None) -> list:
        """The messages (bytes) of the steps of X (n, columns) float64, step by step in the
        order of ``messages``; stamps: each step's :func:`stamp` (when a message has one)."""
        n, c = np.shape(X)
        Xt = np.empty((n, c + 1))
        Xt[:, :c] = X
        runs, a = [], 0
        for ls, same in groupby(stamps if self.stamped else [], key=len):
            same = list(same)
            runs.append((a, a + len(same), np.frombuffer(b"".join(same), np.uint8).reshape(-1, ls)))
            a += len(same)
        return self._fill(Xt, None, runs if self.stamped else [(0, n, None)]).messages()

    def encode_rows(self, rows, derived, times) -> Batch:
        """The messages of a batch: rows (n, used slots) and the logger's derived fields
        [(kind 'norm', positions in the row)], times (ns) for the stamps and the records."""
        n, u = rows.shape
        X = np.empty((n, u + len(derived) + 1))
        X[:, :u] = rows
        for i, (_kind, ps) in enumerate(derived):
            X[:, u + i] = np.sqrt(np.square(rows[:, ps]).sum(axis=1))
        return self._fill(X, times, stamp_runs(times) if self.stamped else [(0, n, None)])

    def _get(self, ls):
        if (c := self._compiled.get(ls)) is None:
            c = self._compiled[ls] = self._compile(ls)
        return c

    def _fill(self, X, times, runs) -> Batch:
        """The batch of X (n, columns + 1) float64, its last column free: it takes the times
        (ns, as uint64; None: 0); runs: stamp_runs' (start, stop, stamps) or [(0, n, None)]."""
        U = X.view(np.uint64)               # the doubles' bits, copied as they are (NaN too)
        U[:, -1] = 0 if times is None else np.array(times, dtype=np.uint64)
        layouts = [self._get(0 if S is None else S.shape[1]) for _, _, S in runs]
        n, m = len(X), len(self.messages)
        buf = np.empty(sum((b - a) * len(lay.template) for (a, b, _), lay in zip(runs, layouts)),
                       dtype=np.uint8)
        starts = np.empty((n, m), dtype=np.intp)
        base = 0
        for (a, b, S), lay in zip(runs, layouts):
            L = len(lay.template)
            out = buf[base:base + (b - a) * L].reshape(b - a, L)
            out[:] = lay.template
            for p, nw, dst, src in lay.words:       # an unaligned uint64 view: fine for numpy
                out[:, p:p + 8 * nw].view(np.uint64)[:, dst] = U[a:b, src]
            if len(lay.bdst):
                out[:, lay.bdst] = X[a:b, lay.bcol] != 0
            if len(lay.sdst):
                out[:, lay.sdst] = S[:, lay.ssrc]
            starts[a:b] = (base + L * np.arange(b - a))[:, None] + lay.starts
            base += (b - a) * L
        return Batch(buf, starts, 0 if self.channels is None else HEADER)
