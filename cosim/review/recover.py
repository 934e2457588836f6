"""`rifi review --recover`: a cut-short log rewritten as a finished, indexed MCAP."""
from __future__ import annotations

from pathlib import Path

from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema

from cosim.log.records import RunRecord
from cosim.review.load import ReviewError, Run, iter_records, load

__all__ = ["recover"]


def recover(src, dst) -> Run:
    """Rewrite a (cut-short) log as a finished, indexed MCAP: the same schemas, channels,
    messages, metadata and attachments that survived, plus a `run` metadata record (status
    'lost', the last time and the number of points) when the source has none.
    Written by cosim.output's rule: dst checked first (an MCAP or a new file, never src), a
    temporary file next to it renamed into place. Returns the source Run."""
    from mcap.writer import CompressionType, Writer

    from cosim.output import MCAP, atomic, check_file
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ReviewError(f"{dst}: --recover must write another file than {src}")
    check_file(dst, MCAP, protect=[src])
    run = load(src, topics=())        # validates the whole file, collects metadata
    comp = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}.get(run.compression or "",
                                                                          CompressionType.NONE)
    with atomic(dst, MCAP, protect=[src]) as tmp:
        with open(tmp, "wb") as out, open(src, "rb") as f:
            w = Writer(out, compression=comp)
            sid, cid = {}, {}
            started, points, t_last = False, set(), None
            for rec in iter_records(src, f):
                if isinstance(rec, Header):
                    w.start(profile=rec.profile, library=rec.library or "rifi cosim")
                    started = True
                    continue
                if not started:
                    w.start(profile="", library="rifi review --recover")
                    started = True
                if isinstance(rec, Schema):
                    if rec.id not in sid:
                        sid[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    if rec.id not in cid:
                        cid[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                         sid.get(rec.schema_id, 0), dict(rec.metadata))
                elif isinstance(rec, Message):
                    w.add_message(cid[rec.channel_id], rec.log_time, rec.data, rec.publish_time,
                                  rec.sequence)
                    t_last = rec.log_time if t_last is None else max(t_last, rec.log_time)
                    points.add(rec.log_time)
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Attachment):
                    w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                elif isinstance(rec, (DataEnd, Footer)):
                    break
            if "run" not in run.metadata:
                t_end = (t_last or 0) * 1e-9
                n = len(run.time) if len(run.time) else len(points)
                res = run.resolved
                w.add_metadata("run", RunRecord(
                    "lost", (f"the log ends without a summary at t = {t_end:.6g} s (the run was "
                             f"killed or crashed); recovered by rifi review from {src.name}: "
                             f"{n} points"), t_end, n, res.get("algorithm"), res.get("step_size"),
                    {i: v.get("guid") for i, v in res.get("instances", {}).items()},
                    recovered_from=str(src)).metadata())
            w.finish()
    return run
