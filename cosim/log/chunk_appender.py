"""The MCAP logger's fast path: MESSAGE records appended to the mcap writer's open chunk, a
batch of steps at a time, instead of one ``Writer.add_message`` call a message (~11 us a
message in mcap's Python record plumbing).  A protobuf batch comes as its records already
(cosim.log.protobuf.StepEncoder: the headers are in the step's template, :func:`header_prefix`),
written with one write, their offsets and the message index entries computed in numpy.

This is the one place in rifi that reads the mcap library's private writer internals:
``Writer.__chunk_builder`` (its ``record_writer._buffer``, ``message_indices``,
``num_messages``, message start and end times), ``Writer.__statistics`` and
``Writer.__maybe_finalize_chunk``; the chunk's ``record_writer._buffer`` (a BytesIO) is
replaced by one that keeps its memory from chunk to chunk (:class:`_ChunkBuffer`).  Checked
against mcap 1.1.0, 1.2.2, 1.3.1, 1.4.0, 1.5.0 and 1.6.0: the same messages, statistics and
indexes as ``Writer.add_message`` writes, byte for byte (tests/test_mcap_log.py,
tests/test_log_encoding_fast.py compare the two); pyproject.toml pins mcap to >= 1.1, < 1.7.
Fallback: :meth:`ChunkAppender.of` returns None when one of those attributes is missing,
and the logger then writes every message with ``Writer.add_message``.
"""

from __future__ import annotations

import struct
from itertools import repeat
from operator import add

import numpy as np
from mcap.opcode import Opcode
from mcap.records import MessageIndex

__all__ = ["ChunkAppender", "HEADER", "header_prefix"]

_HEADER = struct.Struct("<BQHIQQ")   # opcode, record length, channel, sequence, log, publish
_PREFIX = struct.Struct("<BQHI")     # the header up to the times
_INDEX_HEADER = struct.Struct("<BQHI")   # MESSAGE_INDEX: opcode, record length, channel, length
_OPCODE_MESSAGE = 0x05
HEADER = _HEADER.size                # a MESSAGE record's bytes before its data (31)


def header_prefix(channel, size) -> bytes:
    """The first bytes of a MESSAGE record of ``size`` bytes of data, as Writer.add_message
    writes them: opcode, record length, channel, sequence 0.  The log and publish times follow
    (8 bytes each, little-endian), then the data (cosim.log.protobuf.StepEncoder's template)."""
    return _PREFIX.pack(_OPCODE_MESSAGE, size + HEADER - 9, channel, 0)


class _MessageIndex(MessageIndex):
    """MessageIndex of entries in blocks, written with one tobytes (the same bytes as
    MessageIndex.write): ``records`` holds (k, 2) uint64 arrays of (log time, offset), a
    batch's entries of the channel (ChunkAppender), or (log time, offset) tuples (Writer's
    ChunkBuilder.add_message, were the channel written by Writer.add_message too)."""

    def write(self, stream):
        entries = np.concatenate([np.asarray(r, dtype="<u8").reshape(-1, 2) for r in self.records]
                                 or [np.empty((0, 2), dtype="<u8")])
        # opcode, record length, channel, the entries' length, the entries
        stream.write(_INDEX_HEADER.pack(Opcode.MESSAGE_INDEX, 6 + entries.nbytes, self.channel_id,
                                        entries.nbytes) + entries.tobytes())


class _ChunkBuffer:
    """The open chunk's records: a stand-in for the BytesIO of the chunk builder's
    RecordBuilder (write, tell, seek, getvalue, close, as RecordBuilder uses them) whose memory
    is kept from one chunk to the next.

    Why: a chunk is about 1 MB, and a fresh BytesIO's pages are new memory, each page's first
    touch a page fault (about 3 us each on the benchmark's host: for dual_arm_motion's chunks,
    more CPU than encoding their steps); a freed chunk also lets the allocator hand memory
    back to the system, and LZ4's buffers then fault too.  RecordBuilder.end() (the chunk's close) takes getvalue() and puts a new BytesIO
    in its place: the appender puts this one back at its next batch (:meth:`adopt`, with what
    mcap wrote meanwhile).  getvalue() is a view of the bytes, read by the writer (compressed,
    checksummed) before the chunk's next write."""

    def __init__(self):
        self._data = bytearray()
        self._pos = self._size = 0

    def adopt(self, fresh):
        """Start the next chunk with what ``fresh`` (the builder's new BytesIO) holds."""
        self._pos = self._size = 0
        self.write(fresh.getvalue())

    def write(self, data):
        data = memoryview(data).cast("B")
        end = self._pos + len(data)
        try:
            self._data[self._pos:end] = data        # past the end: the bytearray grows
        except BufferError:                         # a view of an old chunk is still held
            self._data = bytearray(self._data)
            self._data[self._pos:end] = data
        self._pos = end
        self._size = max(self._size, end)
        return len(data)

    def tell(self):
        return self._pos

    def seek(self, pos, whence=0):               # RecordBuilder: back to a record's length
        self._pos = pos + (0, self._pos, self._size)[whence]
        return self._pos

    def getvalue(self):
        return memoryview(self._data)[:self._size]

    def close(self):
        pass


class ChunkAppender:
    """Appends MESSAGE records to the mcap writer's open chunk, a batch of steps at a time.

    The records are exactly those ``Writer.add_message`` writes; the message index entries
    and statistics are added in bulk, then the writer closes the chunk if it is full
    (checked once a batch: a chunk may exceed the writer's chunk size by one batch).
    :meth:`of` returns None when the writer's internals are not the ones this was written
    against: the caller then uses ``add_message``.
    """

    def __init__(self, writer):
        self._chunk = writer._Writer__chunk_builder
        self._stats = writer._Writer__statistics
        self._maybe_finalize = writer._Writer__maybe_finalize_chunk
        self._chunk.record_writer._buffer.tell()   # the attributes used below exist
        self._buffer = _ChunkBuffer()
        self._chunk.message_indices.get
        self._stats.channel_message_counts.__getitem__

    @classmethod
    def of(cls, writer):
        """The appender of writer's chunks, or None (other mcap internals: use add_message)."""
        try:
            return cls(writer)
        except AttributeError:
            return None

    def add_messages(self, datas, cids, log_times, times, channels):
        """The messages of len(times) steps, one per channel of ``channels`` a step in that
        order: datas, cids and log_times (ns) of each message, as Writer.add_message(cid,
        t, data, t) would write them."""
        # MESSAGE records as Writer.add_message writes them: opcode, record length,
        # channel, sequence 0, log and publish time, then the data
        lens = list(map(len, datas))
        records = [None] * (2 * len(datas))
        records[0::2] = map(_HEADER.pack, repeat(_OPCODE_MESSAGE),
                            map(add, lens, repeat(HEADER - 9)), cids, repeat(0), log_times,
                            log_times)
        records[1::2] = datas
        sizes = np.array(lens, dtype=np.intp) + HEADER
        starts = np.cumsum(sizes) - sizes
        self.add_records(b"".join(records), starts.reshape(len(times), len(channels)), times,
                         channels)

    def add_records(self, records, starts, times, channels):
        """records (a buffer): the MESSAGE records of len(times) steps, one per channel of
        ``channels`` a step in that order, as add_messages makes them; starts (steps,
        channels): where each record starts in records."""
        chunk, stats = self._chunk, self._stats
        out, buffer = chunk.record_writer, self._buffer
        if out._buffer is not buffer:                   # a new chunk: mcap's new BytesIO
            buffer.adopt(out._buffer)
            out._buffer = buffer
        m, n = len(channels), len(times)
        entries = np.empty((n, m, 2), dtype="<u8")     # (log time, offset in the chunk)
        entries[:, :, 0] = np.array(times, dtype=np.uint64)[:, None]
        entries[:, :, 1] = starts + buffer.tell()
        buffer.write(records)
        indices = chunk.message_indices
        counts = stats.channel_message_counts
        for j, cid in enumerate(channels):
            index = indices.get(cid)
            if not isinstance(index, _MessageIndex):    # the chunk's first (or add_message's)
                index = indices[cid] = _MessageIndex(
                    channel_id=cid, records=[] if index is None else list(index.records))
            index.records.append(entries[:, j])
            counts[cid] += n
        lo, hi = min(times), max(times)
        chunk.num_messages = _extend_span(chunk, chunk.num_messages, lo, hi, n * m)
        stats.message_count = _extend_span(stats, stats.message_count, lo, hi, n * m)
        self._maybe_finalize()


def _extend_span(record, count, lo, hi, n):
    """Widen record's message start/end times to [lo, hi] (as Writer.add_message does for
    the open chunk and the statistics); returns the new message count."""
    record.message_start_time = lo if count == 0 else min(record.message_start_time, lo)
    record.message_end_time = max(record.message_end_time, hi)
    return count + n
