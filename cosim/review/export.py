"""`rifi review --csv DIR`: one CSV per topic of a loaded run.

CSV columns are ``time`` (s), then one per element, named as the FMI variables are:
``measured[1]`` .. ``measured[6]`` (1-based, as in the scenario's ``--set xi[3]=...``); a
scalar field is one column of its name; /tf has ``FRAME.x y z qx qy qz qw``; the events are
``events.csv`` (time, level, name, message); a topic that is not a table of numbers is
``time, json``.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

__all__ = ["write_csv"]


def _csv_name(topic):
    return topic.strip("/").replace("/", "_") + ".csv"


def _cell(x):
    return repr(float(x))


def write_csv(run, out, topics=None) -> list:
    """One CSV per topic into the folder out; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, tp in run.topics.items():
        if topics is not None and name not in topics:
            continue
        head, cols = ["time"], [tp.time.reshape(-1, 1)]
        for field, a in tp.fields.items():
            if name == "/tf":
                head += [f"{field}.{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]
            elif a.ndim == 1:
                head.append(field)
            else:
                head += [f"{field}[{i}]" for i in range(1, a.shape[1] + 1)]
            cols.append(a.reshape(len(tp.time), -1))
        table = np.hstack(cols)
        p = out / _csv_name(name)
        with open(p, "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(head)
            wr.writerows([_cell(x) for x in row] for row in table.tolist())
        files.append(p)
    if run.events and (topics is None or "/events" in topics):
        p = out / "events.csv"
        with open(p, "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(["time", "level", "name", "message"])
            wr.writerows([_cell(e["t"]), e["level"], e["name"], e["message"]] for e in run.events)
        files.append(p)
    for name, items in run.raw.items():
        if topics is not None and name not in topics:
            continue
        p = out / _csv_name(name)
        with open(p, "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(["time", "json"])
            wr.writerows([_cell(t), json.dumps(m)] for t, m in items)
        files.append(p)
    return files
