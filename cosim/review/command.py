"""`rifi review RUN.mcap [...]`: the command (summary, metrics, plots, CSV, comparison,
--recover of a cut-short log); the reading itself is cosim.review.load."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cosim.review.load import ReviewError, load
from cosim.review.recover import recover

__all__ = ["HELP", "configure", "main"]



#: one line for `rifi --help`
HELP = "summary, metrics, plots, CSV and comparison of logged runs (MCAP); --recover a cut-short log"


# --------------------------------------------------------------------------- CLI
def configure(p) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN.mcap", help="MCAP logs of `rifi run`")
    p.add_argument("--json", action="store_true", help="print everything as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="the paper's figure layout (several runs overlaid)")
    p.add_argument("--csv", metavar="DIR", help="one CSV per topic: time (s), then field[1]..field[n]")
    p.add_argument("--topics", metavar="T1,T2", help="comma-separated topics to summarise and export "
                   "(metrics and the plot read the topics they need)")
    p.add_argument("--from", dest="t_from", type=float, metavar="T0", help="from time T0 (s)")
    p.add_argument("--to", dest="t_to", type=float, metavar="T1", help="to time T1 (s)")
    p.add_argument("--foxglove-layout", metavar="OUT.json",
                   help="write a Foxglove layout for the (first) run's kind (single or dual arm)")
    p.add_argument("--recover", metavar="OUT.mcap",
                   help="rewrite the (cut-short) log as a finished, indexed MCAP (one RUN only)")


def main(args) -> int:
    from cosim.review import report as rr
    topics = [t.strip() for t in args.topics.split(",") if t.strip()] if args.topics else None
    if args.t_from is not None and args.t_to is not None and args.t_to < args.t_from:
        print(f"rifi review: --from {args.t_from:g} is after --to {args.t_to:g}", file=sys.stderr)
        return 2
    try:
        if args.recover:
            if len(args.runs) != 1:
                print("rifi review: --recover takes one RUN.mcap", file=sys.stderr)
                return 2
            run = recover(args.runs[0], args.recover)
            print(f"{args.recover}: recovered {sum(run.counts.values())} messages of {args.runs[0]} "
                  f"({'finished' if run.finished else 'cut short'}, last message at "
                  f"t = {run.last_time if run.last_time is not None else float('nan'):.6g} s)")
            return 0
        # decode what the metrics, the plot and the export need; the others are only counted
        need = (set(topics or ()) | rr.METRIC_TOPICS) if topics is not None or not args.csv else None
        runs = [load(p, topics=need, t_from=args.t_from, t_to=args.t_to) for p in args.runs]
        for run in runs:
            unknown = [t for t in (topics or ()) if t not in run.counts]
            if unknown:
                raise ReviewError(f"{run.path}: --topics {', '.join(unknown)}: not in the log "
                                  f"(logged: {', '.join(run.counts)})")
            rr.check_metrics(run)
        report = rr.report(runs, topics)
        if args.csv:
            for run in runs:
                out = Path(args.csv) if len(runs) == 1 else Path(args.csv) / run.path.stem
                files = rr.write_csv(run, out, topics)
                report["runs"][runs.index(run)]["csv"] = [str(x) for x in files]
        if args.plot:
            from cosim.review.plot import plot
            report["plot"] = str(plot(runs, args.plot))
        if getattr(args, "foxglove_layout", None):
            report["foxglove_layout"] = str(_write_layout(runs[0], args.foxglove_layout))
    except ReviewError as e:
        print(f"rifi review: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rr.jsonable(report), indent=2))
    else:
        print(rr.format_text(report))
    return 0


def _write_layout(run, out):
    """cosim.log.foxglove's layout for the run's kind, with its scenario when that still loads."""
    from cosim.log.foxglove import layout_bytes
    from cosim.review.report import is_dual_run
    try:
        sc = run.scenario
    except Exception:  # noqa: BLE001 - FMUs gone: the layout without per-arm topics
        sc = None
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(layout_bytes("dual" if is_dual_run(run) else "single", sc))
    return out
