"""The clock, the reference workload and the statistics of benchmarks/bench_cosim.py.

Every figure of the benchmark is computed in each round from that round's measurements alone
and reported as the median over the rounds beside ``<figure>_iqr``, its interquartile range
(:func:`median_iqr`); a difference of two paths is taken within a round (:func:`paired`).
The reference workload (:func:`machine_reference`) is timed in every round, and by the other
benchmarks (bench_sweep.py, bench_branch.py, bench_memory.py) too.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

#: The clock of the per-step split (models, FMI, log, reference): this process's CPU time, so
#: that the figures and their ratios to the reference hold on a shared machine (the
#: same on a fast or a slow machine); the real-time factors are wall-clock by definition.
CLOCK = time.process_time


def machine_reference():
    """Seconds for a fixed mix of small numpy and pinocchio calls and Python float work,
    the kind of work one co-simulation step does: timed in every round, it shows how fast
    the (shared) machine ran while the figures were taken."""
    import pinocchio as pin
    model = pin.buildSampleModelManipulator()
    data = model.createData()
    q, v = pin.neutral(model), np.full(model.nv, 0.1)
    a = np.arange(6.0)
    t = CLOCK()
    for _ in range(2000):
        pin.forwardKinematics(model, data, q, v)
        b = (a * 0.5 + a).dot(a)
        sum([x * b for x in a.tolist()])
    return CLOCK() - t


def quartiles(v):
    """(q1, median, q3) of one figure's rounds (statistics.quantiles, inclusive method)."""
    if len(v) < 2:
        return v[0], v[0], v[0]
    q1, q2, q3 = statistics.quantiles(v, n=4, method="inclusive")
    return q1, q2, q3


def median_iqr(v):
    """(median, interquartile range q3 - q1) of one figure's rounds."""
    q1, q2, q3 = quartiles(v)
    return q2, q3 - q1


def medians(per):
    """{figure: its median over the rounds, ``<figure>_iqr``: its interquartile range over the
    same rounds} of {figure: [one value a round]}."""
    out = {}
    for k, v in per.items():
        out[k], out[f"{k}_iqr"] = median_iqr(v)
    return out


def paired(rows, key, base, n):
    """Median over the rounds of (row key - row base) / n, in us (a difference taken within
    each round), and its interquartile range."""
    return median_iqr([(a - b) / n * 1e6 for a, b in zip(rows[key], rows[base])])
