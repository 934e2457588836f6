"""`rifi review` as text: one block per run, then a comparison of several."""
from __future__ import annotations

import math


__all__ = ["format_text"]


def _n(x, unit="", digits=4):
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (int, float)) and not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}{unit}"


def _text_metrics(m, w):
    nc = m["not_computable"]
    if m["kind"] is None:
        w("  metrics: none (no force step and no motion in the scenario's events)")
    st, sp = m.get("stability"), m.get("step")
    if m["kind"] == "step" or "stability" in m:
        w(f"  metrics ({'dual' if m['dual'] else 'single'} arm, step at t = {_n(m['t_step'])} s):")
        if st:
            w(f"    stability: {'stable' if st['stable'] else 'UNSTABLE'} ({st['reason']}: A_last/A_first = "
              f"{_n(st['ratio'])}, A_first = {_n(st['a_first'])} N, A_last = {_n(st['a_last'])} N)")
        if sp:
            w(f"    decay ratio {_n(sp['decay_ratio'])}, overshoot {_n(100 * sp['overshoot'] if sp['overshoot'] is not None else None, ' %')}, "
              f"settling time {_n(sp['settling_time'], ' s')}")
        if sp is None and "step" not in nc and m["kind"] == "step":
            w("    step metrics: none (they are measured on a completed run)")
        if st and math.isfinite(st["offset"]):
            w(f"    steady-state force error ||e_inf|| = {_n(st['offset'])} N (mean over the last "
              f"window, moments / 0.1 m)")
        if m.get("pre_step_peak_force") is not None:
            w(f"    pre-step peak force {_n(m['pre_step_peak_force'], ' N')}")
        if m.get("note"):
            w(f"    note: {m['note']}")
    if m.get("note_lost"):
        w(f"    note: {m['note_lost']}")
    tr = m.get("tracking")
    if tr:
        w(f"  tracking from t = {_n(tr['t_from'])} s: max position error {_n(1e3 * tr['max_position_error'], ' mm')}, "
          f"max orientation error {_n(math.degrees(tr['max_orientation_error']), ' deg')}, internal force band "
          f"[{_n(100 * tr['force_band'][0])}, {_n(100 * tr['force_band'][1])}] % of {_n(tr['reference_force'])} N "
          f"(claims met: {', '.join(k for k, v in tr['meets_claims'].items() if v) or 'none'})")
        if "true_max_position_error" in tr:
            w(f"    true object pose vs trajectory: {_n(1e3 * tr['true_max_position_error'], ' mm')}, "
              f"{_n(math.degrees(tr['true_max_orientation_error']), ' deg')}")
    for k, why in nc.items():
        w(f"    {k}: not computable: {why}")
    for sg in m.get("segments", []):
        p, ms = sg["predicted"], sg["measured"]
        head = f"  theory t = {_n(sg['t0'])}..{_n(sg['t1'])} s" + (
            f" (changed: {', '.join(sg['changed'])})" if sg["changed"] else "")
        if not p.get("available", True) or not p:
            w(f"{head}: no prediction ({p.get('reason', 'not recorded')})")
            continue
        pred = (f"predicted {'stable' if p.get('stable') else 'unstable'}, spectral radius "
                f"{_n(p.get('spectral_radius'))}, kappa bound {_n(p.get('kappa_bound'))}")
        meas = ("measured " + ("stable" if ms["stable"] else "unstable") + f" ({ms['reason']})"
                + (f", decay ratio {_n(ms['decay_ratio'])}" if "decay_ratio" in ms else "")) if ms else \
            "measured: " + "; ".join(f"{k} not computable: {v}" for k, v in sg.get("not_computable", {}).items())
        agree = "" if "agrees" not in sg else ("  [agrees]" if sg["agrees"] else "  [DISAGREES]")
        w(f"{head}: {pred}; {meas}{agree}")


def format_text(rep) -> str:
    lines = []
    w = lines.append
    for r in rep["runs"]:
        s = r["summary"]
        w(f"{s['file']}: {s['scenario']} - {s['description']}")
        if s["overrides"]:
            w("  values differing from the scenario file: "
              + ", ".join(f"{k} = {fmt_value(v)}" for k, v in s["overrides"].items()))
        w(f"  status: {s['status']}: {s['message']}")
        if s["ends_without_summary"]:
            w(f"  {s['ends_without_summary']} (reviewed: what the file holds)")
        wt = f", wall time {_n(s['wall_time'], ' s')}" if s["wall_time"] is not None else ", wall time not recorded"
        w(f"  simulated {_n(s['simulated']['start'])}..{_n(s['simulated']['end'])} s, {s['steps']} points "
          f"of {_n(s['step_size'])} s ({s['algorithm']}){wt}")
        if s.get("engine") not in (None, "rifi"):
            w(f"  stepped by {s['engine']} ({s.get('engine_version') or 'version not recorded'})")
        if s["window"]["from"] is not None or s["window"]["to"] is not None:
            w(f"  window --from {_n(s['window']['from'])} --to {_n(s['window']['to'])}: "
              f"{s['points_in_window']} points")
        w("  topics: " + ", ".join(f"{t} ({n})" for t, n in s["topics"].items()))
        for name, f in s["fmus"].items():
            w(f"  FMU {name}: {f['model']} ({f['fmu']}) version {f['version'] or '?'} GUID {f['guid']}"
              + (f" - {f['note']}" if f.get("note") else ""))
        w(f"  rifi {s['rifi_version'] or '?'}; " + ", ".join(f"{k} {v}" for k, v in s["versions"].items()
                                                            if k not in ("rifi", "platform")))
        for ev in s["events"]:
            w(f"  event t = {_n(ev['t'])} s [{ev['level']}] {ev['message']}")
        _text_metrics(r["metrics"], w)
        w("")
    if len(rep["runs"]) > 1:
        w("compared:")
        for lab, r in zip(rep["labels"], rep["runs"]):
            m = r["metrics"]
            st, sp, tr = m.get("stability"), m.get("step"), m.get("tracking")
            cells = [r["summary"]["status"]]
            if st:
                cells.append("stable" if st["stable"] else f"unstable ({st['reason']})")
            if sp:
                cells.append(f"decay {_n(sp['decay_ratio'])}, overshoot {_n(100 * sp['overshoot'])} %, "
                             f"settling {_n(sp['settling_time'])} s")
            if tr:
                cells.append(f"pos {_n(1e3 * tr['max_position_error'])} mm, "
                             f"ori {_n(math.degrees(tr['max_orientation_error']))} deg")
            w(f"  {lab}: " + "; ".join(cells))
    return "\n".join(lines).rstrip()


# --------------------------------------------------------------------------- several runs
def fmt_value(v):
    if isinstance(v, list):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)
