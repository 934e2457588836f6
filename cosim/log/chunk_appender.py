"""The MCAP logger's fast path: MESSAGE records appended to the mcap writer's open chunk, a
batch of steps at a time, instead of one ``Writer.add_message`` call a message (~11 us a
message in mcap's Python record plumbing).

This is the one place in rifi that reads the mcap library's private writer internals:
``Writer.__chunk_builder`` (its ``record_writer._buffer``, ``message_indices``,
``num_messages``, message start and end times), ``Writer.__statistics`` and
``Writer.__maybe_finalize_chunk``.  Checked against mcap 1.1.0, 1.2.2, 1.3.1, 1.4.0, 1.5.0
and 1.6.0: the same messages, statistics and indexes as ``Writer.add_message`` writes
(tests/test_mcap_log.py compares the two); pyproject.toml pins mcap to >= 1.1, < 1.7.
Fallback: :meth:`ChunkAppender.of` returns None when one of those attributes is missing,
and the logger then writes every message with ``Writer.add_message``.
"""

from __future__ import annotations

import struct
from itertools import accumulate, chain, repeat
from operator import add

from mcap.opcode import Opcode
from mcap.records import MessageIndex

__all__ = ["ChunkAppender"]

_HEADER = struct.Struct("<BQHIQQ")   # opcode, record length, channel, sequence, log, publish
_OPCODE_MESSAGE = 0x05


class _MessageIndex(MessageIndex):
    """MessageIndex whose records are written with one struct.pack (same bytes)."""

    def write(self, stream):
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(n * 16)
        stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))
        stream.finish_record()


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
        self._chunk.message_indices.get
        self._stats.channel_message_counts.__getitem__

    @classmethod
    def of(cls, writer):
        """The appender of writer's chunks, or None (other mcap internals: use add_message)."""
        try:
            return cls(writer)
        except AttributeError:
            return None

    def offset(self):
        """Where the next record goes in the open chunk."""
        return self._chunk.record_writer._buffer.tell()   # a new BytesIO once a chunk closes

    def add_messages(self, datas, cids, log_times, times, channels):
        """The messages of len(times) steps, one per channel of ``channels`` a step in that
        order: datas, cids and log_times (ns) of each message, as Writer.add_message(cid,
        t, data, t) would write them."""
        # MESSAGE records as Writer.add_message writes them: opcode, record length,
        # channel, sequence 0, log and publish time, then the data
        lens = list(map(len, datas))
        records = [None] * (2 * len(datas))
        records[0::2] = map(_HEADER.pack, repeat(_OPCODE_MESSAGE),
                            map(add, lens, repeat(22)), cids, repeat(0), log_times, log_times)
        records[1::2] = datas
        offsets = list(accumulate(map(add, lens, repeat(31)), initial=self.offset()))
        self.write(b"".join(records), times, channels, offsets[:-1])

    def write(self, records, times, channels, offsets):
        """records: the MESSAGE records of len(times) steps, one per channel of ``channels``
        a step in that order, starting at offset(); offsets: where each record starts."""
        chunk, stats = self._chunk, self._stats
        chunk.record_writer._buffer.write(records)
        indices = chunk.message_indices
        counts = stats.channel_message_counts
        m, n = len(channels), len(times)
        for j, cid in enumerate(channels):
            index = indices.get(cid)
            if index is None:
                index = indices[cid] = _MessageIndex(channel_id=cid, records=[])
            index.records += zip(times, offsets[j::m])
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
