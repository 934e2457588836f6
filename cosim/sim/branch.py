"""Branching from a saved state: the shared prefix of several runs runs once.

Runs that are the same scenario up to a communication point t_b, and differ only in what
an event sets at t_b (a tunable parameter, an unconnected input), share everything before
t_b.  :func:`run_branches` runs that prefix once, saves every FMU's state there
(``fmi2GetFMUstate``: all four rifi FMUs can), and runs each variant on from t_b on the
same instances after ``fmi2SetFMUstate``.  Each result equals, value for value, a run from
t = 0 of :func:`variant` (the scenario with that event), and so does its MCAP file: the
prefix's points and events are written into each variant's log before it goes on.

What it saves is the prefix's share of the run: with the branch at half the run, about
half of every variant but the first.  It cannot serve variants that differ from t = 0 (a
start value such as ``arm1.kappa`` of a bisection probe): those prefixes differ from the
first step on (by 1e-14 N in the wrench, measured), so they are not the same run.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from cosim.sim.loop import Watch, run_loop
from cosim.sim.master import Master, RunResult, run_master
from cosim.sim.session import open_session
from cosim.scenario import Scenario
from cosim.sim.slave import defer_signals, restore_signals

__all__ = ["run_branches", "variant", "Branch"]


def variant(scenario, at, values, message=None) -> Scenario:
    """The scenario with one more event: at time ``at`` set ``values`` ({"arm1.kappa": 1.2})."""
    raw = copy.deepcopy(scenario.raw)
    text = ", ".join(f"{k} = {v}" for k, v in values.items())
    raw.setdefault("events", []).append({"t": float(at), "set": dict(values),
                                         "message": message or f"branch: {text}"})
    return Scenario(raw, scenario.path, scenario.text, scenario.overrides)


@dataclass
class Branch:
    """The state of a session at point k, before that point's events."""
    k: int
    states: dict          # instance name -> fmi2FMUstate
    V: np.ndarray         # every value the master reads or sets
    H: np.ndarray         # the prefix's points 0 .. k-1
    events: list          # the prefix's events as the loop recorded them
    t0: float
    h: float

    def restore(self, session, H, events_done):
        """Put the session back at point k; returns k (where the loop goes on)."""
        for name, slave in session.slaves.items():
            slave.fmu.setFMUState(self.states[name])
        session.V[:] = self.V          # in place: the compiled batches point into V
        if H is not None:
            H[:self.k] = self.H
        events_done[:] = copy.deepcopy(self.events)
        return self.k

    def replay(self, logger):
        """The prefix's events and points into a new log, in the loop's order."""
        by_k = {}
        for ev in self.events:
            by_k.setdefault(int(round((ev["t"] - self.t0) / self.h)), []).append(ev["message"])
        for k in range(self.k):
            t_ns = int(round((self.t0 + k * self.h) * 1e9))
            for message in by_k.get(k, ()):
                logger.event(t_ns, message)
            logger.step(t_ns, self.H[k])


def run_branches(scenario, at, variants, outs=None, *, history=True, theory=None):
    """One RunResult per variant (a dict of values set at time ``at``), each the run of
    ``variant(scenario, at, values)``; outs: one MCAP path (or None) per variant.

    The prefix [t0, at) runs once.  If it ends early (diverged or failed before ``at``),
    every variant would end the same way: each is then run from t = 0 instead."""
    scs = [variant(scenario, at, v) for v in variants]
    outs = list(outs) if outs is not None else [None] * len(scs)
    if len(outs) != len(scs):
        raise ValueError(f"{len(scs)} variants but {len(outs)} output paths")
    masters = [Master(sc) for sc in scs]
    m0 = masters[0]
    for m in masters[1:]:
        if m.slot != m0.slot:       # cannot happen for event-only differences; checked
            raise ValueError("the variants do not share one schedule")
    sc0 = scs[0]
    k_b = int(math.ceil((at - sc0.start_time) / sc0.step_size - 1e-9))   # as Scenario does
    stop_flag, old = defer_signals()
    session = open_session(m0, stop_flag)
    states = {}
    try:
        H = np.full((max(k_b, 1), m0.n_slots), np.nan)
        watch = Watch(stop_flag=stop_flag)
        end = run_loop(m0, session, H, watch, 0, k_b, keep_states=True)
        events_done = watch.events_done
        if end.status != "paused":
            session.close()
            session = None
            restore_signals(old)
            old = None
            return [run_master(m, out, progress=None, theory=theory, log=True, callback=None,
                         history=history) for m, out in zip(masters, outs)]
        states = {n: s.fmu.getFMUState() for n, s in session.slaves.items()}
        branch = Branch(k_b, states, session.V.copy(), H[:k_b].copy(), events_done,
                        sc0.start_time, sc0.step_size)
        results: list[RunResult] = []
        for m, out in zip(masters, outs):
            results.append(run_master(m, out, progress=None, theory=theory, log=True, callback=None,
                                history=history, session=session, start=branch))
        return results
    finally:
        if session is not None:
            for name, state in states.items():
                session.slaves[name].fmu.freeFMUState(state)
            session.close()
        if old is not None:
            restore_signals(old)
