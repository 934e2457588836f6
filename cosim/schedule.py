"""The master's schedule: direct feedthrough from modelDescription.xml, in call order.

A graph of (instance, output) and (instance, input) variable nodes with the connections and
each FMU's ModelStructure/Outputs dependencies as edges; :func:`schedule` sorts it in layers
(a cycle is an algebraic loop: AlgebraicLoopError names it), :func:`call_order` turns it
into the fewest fmi2Get/fmi2Set calls.  See cosim/sim/master.py for how a step uses them.
"""

from __future__ import annotations

from collections import defaultdict

from cosim.errors import AlgebraicLoopError

__all__ = ["schedule", "call_order"]


def _needed_outputs(scenario, extra):
    """Outputs the master must read: connection sources plus extra (logged, stop) signals."""
    need = {(si, sv) for si, sv, _, _ in scenario.connections}
    for iname, ref in extra:
        model = scenario.instances[iname].model
        for n in model.expand(ref):
            if model.vars[n].causality == "output":
                need.add((iname, n))
    return need


def _graph(scenario, extra, initial=False):
    """Variable nodes ('o'|'i', instance, name) and direct-feedthrough edges.  initial: the
    dependencies of initialization mode, the declared ones for every instance (a CommsDelay's
    y follows u there for any N; the vendor annotation drops them only while stepping)."""
    outs = _needed_outputs(scenario, extra)
    ins = {(di, dv) for _, _, di, dv in scenario.connections}
    nodes = [("o",) + o for o in sorted(outs)] + [("i",) + i for i in sorted(ins)]
    succ = defaultdict(list)
    indeg = {n: 0 for n in nodes}

    def edge(a, b):
        succ[a].append(b)
        indeg[b] += 1

    for si, sv, di, dv in scenario.connections:
        edge(("o", si, sv), ("i", di, dv))
    for iname, y in outs:
        inst = scenario.instances[iname]
        if not initial and not inst.model.has_feedthrough(inst.parameters):
            continue                          # e.g. CommsDelay with delay_samples >= 1
        ft = inst.model.feedthrough.get(y, [])
        for u in ft:
            if (iname, u) in ins:            # an unconnected input is a constant here
                edge(("i", iname, u), ("o", iname, y))
    return nodes, succ, indeg


def schedule(scenario, extra=(), initial=False):
    """Layers of variable nodes in direct-feedthrough order.

    Returns a list of layers; a layer is (gets, sets) with gets: list of (instance, output)
    and sets: list of (instance, input).  Raises AlgebraicLoopError on a cycle.
    """
    nodes, succ, indeg = _graph(scenario, extra, initial)
    indeg = dict(indeg)
    layers = []
    ready = [n for n in nodes if indeg[n] == 0]
    done = 0
    while ready:
        layers.append(([(n[1], n[2]) for n in ready if n[0] == "o"],
                       [(n[1], n[2]) for n in ready if n[0] == "i"]))
        done += len(ready)
        nxt = []
        for n in ready:
            for m in succ[n]:
                indeg[m] -= 1
                if indeg[m] == 0:
                    nxt.append(m)
        ready = nxt
    if done < len(nodes):
        left = {n for n in nodes if indeg[n] > 0}
        raise AlgebraicLoopError(scenario.path, _find_cycle(left, succ))
    return layers


def call_order(scenario, extra=(), max_states=20000, initial=False):
    """The feedthrough schedule as the fewest fmi2Get/fmi2Set calls: a list of
    ('get'|'set', instance, FMI type, [names]) in an order that respects every
    direct-feedthrough dependency.

    A call takes every ready variable of one (instance, direction, type); which one to
    issue next is chosen by an A* search over the set of variables done (cost: one per
    call; bound: the number of (instance, direction, type) still to serve), so that, e.g.,
    a controller whose peer input comes from the other arm gets all its inputs in one
    fmi2SetReal and all its outputs in one fmi2GetReal when an order allows it.  The order
    changes no value: every input is still set from its source after the source's own
    inputs.  Beyond ``max_states`` explored, the layer order of :func:`schedule` is used.
    Raises AlgebraicLoopError on a cycle.  initial: the order of initialization mode (see
    :func:`_graph`).
    """
    import heapq
    layers = schedule(scenario, extra, initial)          # refuses algebraic loops
    nodes, succ, _ = _graph(scenario, extra, initial)
    index = {n: i for i, n in enumerate(nodes)}
    preds = [0] * len(nodes)                    # bit masks of predecessors
    for a, bs in succ.items():
        for b in bs:
            preds[index[b]] |= 1 << index[a]
    kinds = {}
    for i, n in enumerate(nodes):
        t = scenario.instances[n[1]].model.vars[n[2]].type
        kinds.setdefault((n[0], n[1], t), []).append(i)
    groups = list(kinds.items())
    full = (1 << len(nodes)) - 1

    def bound(done):
        return sum(1 for _, idx in groups if any(not (done >> i) & 1 for i in idx))

    def moves(done):
        for g, (key, idx) in enumerate(groups):
            take = 0
            for i in idx:
                if not (done >> i) & 1 and preds[i] & done == preds[i]:
                    take |= 1 << i
            if take:
                yield g, take

    best = None
    heap = [(bound(0), 0, 0, ())]
    seen = {0: 0}
    explored = 0
    while heap and explored < max_states:
        f, cost, done, path = heapq.heappop(heap)
        if done == full:
            best = path
            break
        if seen.get(done, cost) < cost:
            continue
        explored += 1
        for g, take in moves(done):
            nd = done | take
            c = cost + 1
            if c < seen.get(nd, 1 << 30):
                seen[nd] = c
                heapq.heappush(heap, (c + bound(nd), c, nd, path + ((g, take),)))
    calls = []
    if best is None:                            # too large to search: layer by layer
        for gets, sets in layers:
            for kind, items in (("get", gets), ("set", sets)):
                by = {}
                for iname, n in items:
                    t = scenario.instances[iname].model.vars[n].type
                    by.setdefault((iname, t), []).append(n)
                calls += [(kind, i, t, ns) for (i, t), ns in by.items()]
    else:
        for g, take in best:
            (d, iname, t), idx = groups[g]
            calls.append(("get" if d == "o" else "set", iname, t,
                          [nodes[i][2] for i in idx if (take >> i) & 1]))
    # value-reference order inside a call: contiguous references are one slice in the FMU
    for _k, iname, _t, ns in calls:
        v = scenario.instances[iname].model.vars
        ns.sort(key=lambda n: v[n].vr)
    return calls


def _find_cycle(left, succ):
    """One cycle among the nodes Kahn's algorithm could not order, as 'inst.var' names.

    Every node left has a predecessor that is left too (else its in-degree would have
    reached zero), so walking predecessors from any of them must close a cycle; walking
    successors need not (a node downstream of a loop may lead nowhere).
    """
    preds = defaultdict(list)
    for a, bs in succ.items():
        for b in bs:
            if a in left and b in left:
                preds[b].append(a)
    n = min(left)
    path, seen = [n], {n: 0}
    while True:
        n = min(preds[n])
        if n in seen:
            cyc = path[seen[n]:][::-1]          # walked backwards: reverse into flow order
            i = cyc.index(min(cyc))             # start at the smallest node: a stable name
            cyc = cyc[i:] + cyc[:i] + [cyc[i]]
            return [f"{c[1]}.{c[2]}" for c in cyc]
        seen[n] = len(path)
        path.append(n)
