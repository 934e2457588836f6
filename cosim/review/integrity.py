"""The integrity of a rifi log as cosim.review.load reads it: every record in order with the
checks MCAP allows and rifi adds (docs/logs.md, "Integrity").

- chunks: their CRC of the uncompressed records (mcap's breakup_chunk);
- attachments: their CRC (mcap's reader skips it: checked here on the record's bytes);
- metadata records: the ``crc32`` key rifi seals them with (cosim.log.records.seal);
- the data section: ``DataEnd.data_section_crc`` over every byte before it;
- the summary and footer: ``Footer.summary_crc``;
- framing: a record the stream reader skipped (an opcode rifi never writes) or a record of a
  kind rifi never writes in the data section is damage.

:func:`assess` turns the checks into what is verified, not verified (no checksum: a log of an
older rifi), damaged (a record the review reads: refused) and warned of (damage only in
what the review does not read).
"""
from __future__ import annotations

import os
import zlib
from typing import NamedTuple

from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, MessageIndex, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.stream_reader import StreamReader, breakup_chunk

from cosim.errors import ReviewError
from cosim.log.records import check_seal

__all__ = ["Check", "iter_records", "assess"]


class Check(NamedTuple):
    """One integrity check that :func:`iter_records` made: what was checked ('the run
    record', 'the attachment x.toml', 'the data section', 'the summary', 'a record'), its
    state ('ok' | 'mismatch' | 'none': no checksum | 'unreadable' | 'unknown': an opcode rifi
    never writes), the bytes [start, end) of the file it covers, and a detail."""
    what: str
    state: str
    start: int
    end: int
    detail: str = ""


def iter_records(path, f):
    """MCAP records of an open file in order, chunks opened and CRC-checked, and a
    :class:`Check` before each record whose integrity was checked (metadata, attachments,
    the data section at DataEnd, the summary at the footer) or that was skipped.

    Yields records, ("chunk", Chunk) before a chunk's records, and Checks; returns True when
    the file ends cleanly (footer), False when it is cut short.  Raises ReviewError for a
    non-MCAP or a corrupt record of the data section."""
    size = os.fstat(f.fileno()).st_size
    if size < 8:
        raise ReviewError(f"{path}: not an MCAP file ({size} bytes, shorter than the MCAP magic)")
    # CRCs are checked here (the stream reader checks no attachment and no summary CRC)
    reader = StreamReader(f, emit_chunks=True, validate_crcs=False, record_size_limit=size)
    fd = f.fileno()
    n_chunk = 0
    data_end = None                      # where the data section ended (its DataEnd read)
    it = reader.records
    while True:
        pos = f.tell()
        try:
            rec = next(it)
        except StopIteration:
            return True
        except Exception as e:  # noqa: BLE001 - sorted below: not an MCAP, cut short, corrupt
            if data_end is not None:         # the data section is whole: only the summary
                footed = _footed(fd, size)
                yield Check("the summary", "unreadable", data_end, size, f"{type(e).__name__}: {e}"
                            if footed else "the file ends without its footer")
                return footed
            return _cut_short(path, f, pos, size, e)
        end = f.tell()
        start = 8 if pos == 0 else pos       # the first record follows the magic
        bad = _framing(rec, fd, start, end, data_end)
        if bad is not None:
            yield bad
            if bad.state == "unreadable" and bad.end == end:
                continue                     # a record the summary does not hold: not used
        if isinstance(rec, Chunk):
            n_chunk += 1
            try:
                inner = breakup_chunk(rec, validate_crc=True)
            except Exception as e:  # noqa: BLE001 - CRC mismatch, a bad LZ4/zstd frame
                raise ReviewError(
                    f"{path}: corrupt chunk {n_chunk} (bytes {pos}..{end}, messages "
                    f"{rec.message_start_time / 1e9:.6g}..{rec.message_end_time / 1e9:.6g} s): "
                    f"{type(e).__name__}: {e}") from None
            yield ("chunk", rec)
            yield from inner
            continue
        if isinstance(rec, DataEnd):
            data_end = end
        check = _check(rec, fd, start, end)
        if check is not None:
            yield check
        yield rec


def _cut_short(path, f, pos, size, e):
    """After the stream reader's error e at byte pos of the data section: False when the file
    was cut short there (the last record runs past its end, and no footer ends the file);
    otherwise raises ReviewError (not an MCAP, a corrupt record)."""
    f.seek(0)
    if f.read(8) != _MAGIC:
        raise ReviewError(f"{path}: not an MCAP file (no MCAP magic at its start)") from None
    if isinstance(e, InvalidMagic):
        raise ReviewError(f"{path}: corrupt: bad MCAP magic after the footer") from None
    footed = _footed(f.fileno(), size)
    if (_incomplete(f, pos, size) or isinstance(e, EndOfFile)) and not footed:
        return False                         # the last record was being written: cut short
    raise ReviewError(f"{path}: corrupt record at byte {pos}: {type(e).__name__}: {e}"
                      + (" (the file ends with its footer: it was not cut short)"
                         if footed else "")) from None


def _framing(rec, fd, start, end, data_end):
    """A Check when the record read [start, end) is not where and what a rifi log has: the
    stream reader skipped a record of an unknown opcode, or a record of a kind rifi never
    writes in the data section (damage) or in the summary (unreadable summary); else None."""
    op, length = _head(fd, start)
    if start + 9 + length != end:
        # the stream reader skips records of an opcode it does not know: rifi writes none
        return Check("a record" if data_end is None else "the summary",
                     "unknown" if data_end is None else "unreadable", start,
                     start + 9 + length, f"a record of opcode 0x{op:02x}")
    if data_end is None and not isinstance(rec, _DATA_RECORDS):
        # rifi's writers put schemas, channels and messages in chunks, indexes in the summary
        return Check("a record", "unknown", start, end, f"a {type(rec).__name__} record")
    if data_end is not None and not isinstance(rec, _SUMMARY_RECORDS):
        return Check("the summary", "unreadable", start, end, f"a {type(rec).__name__} record")
    return None


def _check(rec, fd, start, end):
    """The integrity Check of a record [start, end) that carries one, else None."""
    if isinstance(rec, Metadata):
        return Check(f"the {rec.name} record", {"ok": "ok", "none": "none"}.get(
            check_seal(rec.name, rec.metadata), "mismatch"), start, end)
    if isinstance(rec, Attachment):
        raw = os.pread(fd, end - start, start)
        stored = int.from_bytes(raw[-4:], "little")
        return Check(f"the attachment {rec.name}", "none" if stored == 0 else
                     "ok" if zlib.crc32(raw[9:-4]) == stored else "mismatch", start, end)
    if isinstance(rec, DataEnd):
        if not rec.data_section_crc:
            return Check("the data section", "none", 0, start)
        ok = _crc(fd, 0, start) == rec.data_section_crc
        return Check("the data section", "ok" if ok else "mismatch", 0, start)
    if isinstance(rec, Footer) and rec.summary_crc:
        lo = rec.summary_start or start
        ok = _crc(fd, lo, start + 25) == rec.summary_crc      # up to the footer's CRC field
        return Check("the summary", "ok" if ok else "mismatch", lo, start + 25)
    return None


def _footed(fd, size):
    """True when the file ends as a finished MCAP does: a footer record, then the magic."""
    tail = os.pread(fd, 37, size - 37) if size >= 45 else b""
    return len(tail) == 37 and tail[29:] == _MAGIC and tail[0] == 0x02 and \
        int.from_bytes(tail[1:9], "little") == 20


def _head(fd, pos):
    """(opcode, content length) of the record at byte pos."""
    b = os.pread(fd, 9, pos)
    return (b[0], int.from_bytes(b[1:9], "little")) if len(b) == 9 else (0, 0)


def _crc(fd, lo, hi, block=1 << 22):
    """CRC-32 of the file's bytes [lo, hi)."""
    crc = 0
    while lo < hi:
        b = os.pread(fd, min(block, hi - lo), lo)
        if not b:
            break
        crc = zlib.crc32(b, crc)
        lo += len(b)
    return crc


_MAGIC = b"\x89MCAP0\r\n"
#: the records of a rifi log's data section (mcap's Writer with chunks: cosim/log/mcap.py)
_DATA_RECORDS = (Header, Chunk, MessageIndex, Metadata, Attachment, DataEnd)
#: and of its summary (repeated schemas and channels, indexes, statistics) and footer
_SUMMARY_RECORDS = (Schema, Channel, ChunkIndex, AttachmentIndex, MetadataIndex, Statistics,
                    SummaryOffset, Footer)


def _incomplete(f, pos, size):
    """True when the record starting at pos runs past the end of the file (a cut-short tail)."""
    if pos == 0:
        pos = 8                              # the magic
    if size - pos < 9:
        return True
    f.seek(pos + 1)
    length = int.from_bytes(f.read(8), "little")
    return pos + 9 + length > size


def assess(checks, n_chunks, metadata) -> dict:
    """What the checks of :func:`iter_records` found (metadata: the log's decoded records): {"verified": [...], "unverified": [...],
    "damaged": [...] (a record the review reads: refused), "warnings": [...] (damage only in
    what the review does not read)}, each a list of sentences."""
    out = {"verified": [], "unverified": [], "damaged": [], "warnings": []}
    if n_chunks:
        out["verified"].append(f"chunk CRCs ({n_chunks} chunk{'s' * (n_chunks != 1)})")
    by = {}
    for c in checks:
        by.setdefault(c.state, []).append(c)
    records = [c for c in checks if c.what.endswith(" record")]
    sealed = [c.what[4:-7] for c in records if c.state == "ok"]
    unsealed = [c.what[4:-7] for c in records if c.state == "none"]
    if sealed:
        out["verified"].append("record checksums (" + ", ".join(sealed) + ")")
    if unsealed:
        out["unverified"].append(
            f"the record{'s' * (len(unsealed) != 1)} {', '.join(unsealed)} carr"
            f"{'y' if len(unsealed) != 1 else 'ies'} no checksum (a log of an older rifi): not verified")
    atts = [c for c in checks if c.what.startswith("the attachment ")]
    if any(c.state == "ok" for c in atts):
        out["verified"].append(f"attachment CRCs ({sum(c.state == 'ok' for c in atts)})")
    for c in checks:
        where = f"bytes {c.start}..{c.end}"
        if c.state == "mismatch" and c in records:
            out["damaged"].append(f"{c.what} is damaged (checksum mismatch, {where}){_reads(metadata, c)}")
        elif c.state == "mismatch" and c in atts:
            out["damaged"].append(f"{c.what} is damaged (CRC mismatch, {where})")
        elif c.state == "unknown":
            out["damaged"].append(f"a damaged record at byte {c.start} ({c.detail}: not one rifi "
                                  "writes in the data section)")
    section = [c for c in checks if c.what == "the data section"]
    if section and section[0].state == "ok":
        out["verified"].append("the data section's CRC")
    elif section and section[0].state == "mismatch":
        if unsealed:
            out["damaged"].append(
                f"the data section is damaged (CRC mismatch, bytes 0..{section[0].end}) and the "
                f"records {', '.join(unsealed)} carry no checksum of their own: the damage may be in them")
        elif not out["damaged"]:
            out["warnings"].append(
                f"the data section's CRC does not match (bytes 0..{section[0].end}), but every record "
                "the review reads is intact (chunks, metadata and attachments checked): the damage is "
                "in an index or the header; `rifi review RUN --recover OUT.mcap` writes a clean copy")
    for c in checks:
        if c.what == "the summary" and c.state == "ok":
            out["verified"].append("the summary's CRC")
        elif c.what == "the summary":
            why = "CRC mismatch" if c.state == "mismatch" else f"unreadable: {c.detail}"
            out["warnings"].append(
                f"the summary (the file's index, bytes {c.start}..{c.end}) is damaged ({why}): the "
                "review reads the data section, which is intact; indexed readers (Foxglove) may "
                "not: `rifi review RUN --recover OUT.mcap` rebuilds it")
    return out


def _reads(metadata, check):
    """What a damaged `run` record now reads (its status), for the message."""
    if check.what != "the run record":
        return ""
    st = metadata.get("run", {}).get("status")
    return f": it reads status {st!r}, which cannot be trusted" if st is not None else ""
