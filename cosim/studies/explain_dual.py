"""Can joint flexibility, with contact and grasp compliance, explain the paper's experimental
bounds of BOTH set-ups? (``rifi explain-bounds --setup dual``)

The paper's experiments: single arm (section V-A) kappa* ~ 0.8 and the diagonal bound (23, 0.8)
against the theory's (36, 1.3), a scale s = 23/36 = 0.639 along that ray; dual arm (section V-B)
kappa* ~ 0.9 and (11, 0.4) against (18, 0.6), s = 11/18 = 0.611 (cosim.paper.PAPER). The rigid
theory gives 0.5 and s = 1 for both. cosim.studies.explain searched contact compliance alone
for the single arm (analytic model, rigid joints). Here each set-up has four plant parameters:

  single: contact stiffness k (N/m) and damping ratio zeta on the tool's normal mass
          (c = 2 zeta sqrt(k m_n)), joint stiffness scale s_K, joint damping ratio zeta_j;
  dual:   grasp (force sensor) stiffness k_g (N/m) and damping ratio zeta_g on half the rod's
          mass (c = 2 zeta_g sqrt(k_g m / 2): the plant's default is zeta_g = 0.2), s_K, zeta_j;

with flexible joints (plant.joint_model = "flexible") K_j = s_K * JOINT_STIFFNESS (plant.
flexible_joints: (4e4, 4e4, 2e4, 5e3, 5e3, 5e3) N m/rad) and D_j = 2 zeta_j sqrt(K_j B_j)
(B_j = G_j^2 Jm_j, puma560.ARMATURE). The bounds are those of the exact linearisation of the
simulated loop (cosim.theory.linearise, cosim.theory.linearise_dual): no closed form covers flexible joints or a
compliant grasp, and the linearisation crosses 1 within 1 % of the FMUs' bisection (
0.4 % and 0.1 % at k_g = 1e6, 1e7; 0.2 % for a flexible single arm). Each bound costs seconds
(single) to ~10 s (dual), so the search is: a one-at-a-time sensitivity at a base point (which
two parameters move the bounds most: the map's axes, from the data), a map over those two, and
the joint-stiffness question below; the best set of each set-up is the least objective
max(|kappa*/target - 1|, |s/target - 1|) among all points evaluated.

ONE set of plant parameters per set-up. The key question: if joint flexibility is the common
cause, ONE joint stiffness (s_K, zeta_j) must serve both set-ups (the same two arms), with each
set-up free to have its own contact or grasp. The record's "common_joints" answers it: for each
s_K of the grid (and rigid joints), the best objective of each set-up over its own stiffness.

Plausible ranges (the defaults), with their reasons:
  - joint stiffness: the PUMA 560's joint stiffness was measured ("Configuration dependent
    stiffness of the PUMA 560 manipulator: analytical and experimental results", Mechanism and
    Machine Theory: three arms, joints 1-3 similar between them), but its per-joint numbers were
    not found by the searches made for this module (2026-12-22, abstracts only). The range
    1e4 - 1e5 N m/rad for joints 1-3 is therefore ASSUMED (the order of gear-train stiffness of arms
    of this size), i.e. s_K in 0.25 .. 2.5 of the defaults; no citation gives these numbers.
  - zeta_j in 0.1 .. 1: gear-train and motor damping, assumed; below ~0.1 the loop with the
    time-delay estimate is unstable for every kappa (measured: the plant's default dampers,
    zeta_j ~ 0.05, give spectral radius 1.18 at kappa = 0.5 and 1.12 at 5 on the weld).
  - contact k 1e4 .. 1e8 N/m, zeta 0.05 .. 1: as cosim.studies.explain (ball-tip Hertz
    stiffness 1.1e7 N/m, anything in series softens it).
  - grasp k_g 1e5 .. 1e8 N/m: the six-axis force sensors the rod is bolted to, in series with the
    bolted joint and the rod; assumed (sensor data sheets give 1e7 - 1e8 N/m axially, less
    laterally; the paper names no sensor). zeta_g 0.05 .. 1, assumed.

Sub-steps: the flexible plants' default sub-step resolves the joint modes (~1e-5 s), too slow for
a search; both the linearisation and the FMU verification use plant.substep = min(OMEGA_H /
sqrt(k / m_n), 1 ms) (single) and 1 ms (dual): the joint springs are integrated implicitly, so
this is a choice of accuracy, the same for both.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from cosim.studies.explain import TOLERANCE, finite_rows, four_digits, bisect_on_fmus, experiment_targets, objective

__all__ = ["Param", "SETUPS", "TARGETS", "overrides", "bounds", "sensitivity", "bound_map", "common_joints",
           "explain", "verify_specs", "plot", "main", "RIGID"]

#: s_K standing for rigid joints (plant.joint_model = "rigid")
RIGID = math.inf
SCENARIO = {"single": "single_arm_step.toml", "dual": "dual_arm_step.toml"}
#: (kappa*, s, ray) of the experiments (cosim.paper.PAPER, section V)
TARGETS = {"single": experiment_targets(1), "dual": experiment_targets(2)}
#: finite-difference step of the exact linearisation per set-up (two-step agreement 1e-8 at the
#: sweep rows; the agreement at each bound is recorded)
DELTA = {"single": 1e-8, "dual": 1e-7}
RTOL = 2e-2


@dataclass(frozen=True)
class Param:
    name: str
    lo: float
    hi: float
    log: bool
    base: float

    def moved(self, up: bool) -> float:
        """A one-at-a-time move from the base: x / 3 (log) or -25 % of the range, kept inside."""
        if self.log:
            v = self.base * (3.0 if up else 1.0 / 3.0)
        else:
            v = self.base + (0.25 if up else -0.25) * (self.hi - self.lo)
        return float(min(max(v, self.lo), self.hi))

    def grid(self, n: int):
        return (np.logspace(math.log10(self.lo), math.log10(self.hi), n) if self.log
                else np.linspace(self.lo, self.hi, n)).tolist()


JOINT = [Param("joint_scale", 0.25, 2.5, True, 1.0), Param("joint_zeta", 0.1, 1.0, False, 0.5)]
SETUPS = {
    # single base: the contact-only optimum of cosim.studies.explain (k = 3.3e5, zeta = 0.05)
    "single": [Param("contact_stiffness", 1e4, 1e8, True, 3.3e5), Param("contact_zeta", 0.05, 1.0, False, 0.05)] + JOINT,
    "dual": [Param("grasp_stiffness", 1e5, 1e8, True, 3e6), Param("grasp_zeta", 0.05, 1.0, False, 0.2)] + JOINT,
}


def _base(setup):
    return {p.name: p.base for p in SETUPS[setup]}


def _scenario(setup):
    from cosim.scenario import SCENARIO_DIR as SCENARIOS
    from cosim.scenario import Scenario
    return Scenario.load(SCENARIOS / SCENARIO[setup])


def overrides(setup: str, values: dict) -> dict:
    """The scenario values (rifi --set) of one point of the search (module docstring)."""
    from plant._common import COMPLIANT_SUBSTEP_MAX, OMEGA_H
    from plant.dual_arm_object import GRAVITY
    from plant.flexible_joints import JOINT_STIFFNESS
    from plant.puma560 import ARMATURE

    from cosim.theory.predict import normal_mass
    ray = TARGETS[setup][2]
    arms = ("arm1",) if setup == "single" else ("arm1", "arm2")
    ov = {f"{a}.{k}": v for a in arms for k, v in (("m_trans", ray[0]), ("m_rot", ray[1]))}
    if setup == "single":
        k = float(values["contact_stiffness"])
        m_n = normal_mass(_scenario("single").with_values({"plant.contact_model": "compliant"}))
        ov.update({"plant.contact_model": "compliant", "plant.contact_stiffness": four_digits(k),
                   "plant.contact_damping": four_digits(2.0 * values["contact_zeta"] * math.sqrt(k * m_n)),
                   "plant.substep": four_digits(min(OMEGA_H / math.sqrt(k / m_n), COMPLIANT_SUBSTEP_MAX))})
    else:
        k = float(values["grasp_stiffness"])
        m = float(_scenario("dual").value("plant.object_weight")) / GRAVITY
        ov.update({"plant.grasp_model": "compliant", "plant.object_constraint": "free", "plant.grasp_stiffness": four_digits(k),
                   "plant.grasp_damping": four_digits(2.0 * values["grasp_zeta"] * math.sqrt(k * m / 2.0)),
                   "plant.substep": COMPLIANT_SUBSTEP_MAX})
    s = float(values["joint_scale"])
    if math.isfinite(s):
        K = s * np.asarray(JOINT_STIFFNESS)
        ov.update({"plant.joint_model": "flexible", "plant.joint_stiffness": [four_digits(x) for x in K],
                   "plant.joint_damping": [four_digits(x) for x in 2.0 * values["joint_zeta"] * np.sqrt(K * ARMATURE)]})
    return ov


_CACHE: dict = {}     # memo of bounds() by scenario values, shared by a process's searches
_VISITED: list = []   # the keys bounds() served since explain() began: that search's points


def bounds(setup: str, values: dict) -> dict:
    """{"kappa", "scale", "objective", "fd_agreement", "wall_time_s"} of the exact linearisation at
    one point (memoised by its scenario values); a bound not found in its bracket is inf."""
    ov = overrides(setup, values)
    key = (setup, json.dumps(ov, sort_keys=True))
    if key not in _CACHE:
        t0 = time.perf_counter()
        kb, sb, agree = linearised_bounds(setup, ov)
        tk, ts, _ = TARGETS[setup]
        _CACHE[key] = {"values": dict(values), "kappa": kb, "scale": sb,
                       "objective": float(objective(kb, sb, tk, ts)), "fd_agreement": agree,
                       "wall_time_s": time.perf_counter() - t0}
    _VISITED.append(key)
    return dict(_CACHE[key])


def linearised_bounds(setup: str, ov: dict) -> tuple[float, float, float]:
    """(kappa*, s, the worse two-step agreement) of the exact linearisation of the set-up's
    scenario with the values ov; inf where no bound is found in the bracket 0.3 .. 1.5."""
    from cosim.theory.loops import build_loop, radius_bound
    sc = _scenario(setup).with_values(ov)
    loop = build_loop(sc)
    out, agree = {}, []
    for name in ("kappa", "scale"):
        try:
            r = radius_bound(sc, 0.3, 1.5, rtol=RTOL, param=name, loop=loop, delta=DELTA[setup], method="illinois")
            out[name] = r["bound"] if r["bound"] is not None else math.inf
            agree.append(r["fd_agreement"])
        except Exception:  # noqa: BLE001 - a point whose loop cannot be linearised: no bound
            out[name] = math.inf
    return out["kappa"], out["scale"], max((a for a in agree if a == a), default=math.nan)


def sensitivity(setup: str, base: dict | None = None, progress=None) -> dict:
    """One-at-a-time moves from the base point: {"base", "moves", "influence" (per parameter:
    mean of |d kappa*/kappa*| + |d s/s| over its two moves), "axes" (the two largest)}."""
    base = dict(_base(setup) if base is None else base)
    b0 = bounds(setup, base)
    moves, infl = [], {}
    for p in SETUPS[setup]:
        d = []
        for up in (False, True):
            v = dict(base, **{p.name: p.moved(up)})
            if v[p.name] == base[p.name]:
                continue
            b = bounds(setup, v)
            moves.append({"param": p.name, "value": v[p.name], **_brief(b)})
            d.append(_rel(b["kappa"], b0["kappa"]) + _rel(b["scale"], b0["scale"]))
            if progress:
                progress(f"{setup} sensitivity {p.name} = {v[p.name]:.4g}: kappa* {b['kappa']:.4g}, s {b['scale']:.4g}")
        infl[p.name] = float(np.mean(d)) if d else 0.0
    axes = sorted(infl, key=lambda n: -infl[n])[:2]
    return {"base": _brief(b0) | {"values": base}, "moves": moves, "influence": infl, "axes": axes}


def _rel(a, b):
    return abs(a / b - 1.0) if math.isfinite(a) and math.isfinite(b) and b else 10.0


def _brief(b):
    return {k: b[k] for k in ("kappa", "scale", "objective", "fd_agreement", "wall_time_s")}


def bound_map(setup: str, axes, n: int, base: dict, progress=None) -> dict:
    """kappa*[i, j], s[i, j] at axes[1] = grid1[i], axes[0] = grid0[j], the others at base."""
    params = {p.name: p for p in SETUPS[setup]}
    g0, g1 = params[axes[0]].grid(n), params[axes[1]].grid(n)
    K = np.full((len(g1), len(g0)), np.nan)
    S = K.copy()
    for i, y in enumerate(g1):
        for j, x in enumerate(g0):
            b = bounds(setup, dict(base, **{axes[0]: x, axes[1]: y}))
            K[i, j], S[i, j] = b["kappa"], b["scale"]
            if progress:
                progress(f"{setup} map {axes[0]} = {x:.4g}, {axes[1]} = {y:.4g}: kappa* {b['kappa']:.4g}, s {b['scale']:.4g}")
    tk, ts, _ = TARGETS[setup]
    return {"axes": list(axes), "x": g0, "y": g1, "kappa": K, "scale": S, "objective": objective(K, S, tk, ts),
            "log": [params[a].log for a in axes]}


def common_joints(scales, n_stiffness: int, progress=None) -> dict:
    """For each joint scale (RIGID: rigid joints), each set-up's best objective over its own
    stiffness grid (the other parameters at their base): can ONE joint stiffness serve both?"""
    rows = []
    for s in scales:
        row = {"joint_scale": s}
        for setup in ("single", "dual"):
            k = SETUPS[setup][0]
            pts = [bounds(setup, dict(_base(setup), joint_scale=s, **{k.name: x})) for x in k.grid(n_stiffness)]
            best = min(pts, key=lambda b: b["objective"])
            row[setup] = {**_brief(best), "values": best["values"]}
            if progress:
                progress(f"common joints s_K = {s}: {setup} best objective {best['objective']:.3f}")
        row["worse"] = max(row["single"]["objective"], row["dual"]["objective"])
        rows.append(row)
    best = min(rows, key=lambda r: r["worse"])
    return {"rows": rows, "best": best, "one_joint_stiffness_explains_both": bool(best["worse"] <= TOLERANCE)}


def _verdict(setup, best, tolerance):
    tk, ts, _ = TARGETS[setup]
    err = {"kappa": best["kappa"] / tk - 1.0, "scale": best["scale"] / ts - 1.0}
    out = {"exists": bool(best["objective"] <= tolerance), "errors": err, "objective": best["objective"]}
    if not out["exists"]:
        worse = max(err, key=lambda n: abs(err[n]) if math.isfinite(err[n]) else math.inf)
        out["missed"] = {"experiment": f"kappa* = {tk:g}" if worse == "kappa" else
                         f"s = {ts:.3f} along {TARGETS[setup][2]}", "relative_error": err[worse]}
    return out


def explain(setups=("single", "dual"), n_map: int = 4, scales=(0.25, 0.5, 1.0, 2.5, RIGID), n_stiffness: int = 4,
            tolerance: float = TOLERANCE, progress=None) -> tuple[dict, dict]:
    """(record, maps): per set-up the sensitivity, the map over its two most influential parameters,
    its best set and verdict; the common-joint-stiffness study over both set-ups."""
    t0 = time.perf_counter()
    _VISITED.clear()
    rec, maps = {"targets": {s: {"kappa": TARGETS[s][0], "scale": TARGETS[s][1], "ray": list(TARGETS[s][2])}
                             for s in setups},
                 "tolerance": tolerance, "ranges": {s: [vars(p) for p in SETUPS[s]] for s in setups},
                 "model": "exact linearisation of the simulated loop (cosim.theory.linearise, cosim.theory.linearise_dual), "
                          f"bounds by false position to rtol {RTOL}", "setups": {}}, {}
    for s in setups:
        sens = sensitivity(s, progress=progress)
        maps[s] = bound_map(s, sens["axes"], n_map, _base(s), progress)
        rec["setups"][s] = {"sensitivity": sens, "map": {k: (finite_rows(v) if isinstance(v, np.ndarray) else v)
                                                         for k, v in maps[s].items()}}
    if len(setups) == 2:
        rec["common_joints"] = common_joints(scales, n_stiffness, progress)
    for s in setups:
        pts = [_CACHE[k] for k in dict.fromkeys(_VISITED) if k[0] == s]
        best = min(pts, key=lambda b: b["objective"])
        rec["setups"][s]["best"] = {**_brief(best), "values": best["values"], "set": overrides(s, best["values"])}
        rec["setups"][s]["verdict"] = _verdict(s, best, tolerance)
        rec["setups"][s]["points_evaluated"] = len(pts)
    rec["wall_time_s"] = time.perf_counter() - t0
    return rec, maps


# --------------------------------------------------------------------------- FMU verification


def verify_specs(setup: str, best: dict):
    """The two BoundSpecs (kappa, diagonal along the set-up's ray) at a best set, brackets around
    the model's bounds."""
    from cosim.studies.bound import BoundSpec
    from cosim.scenario import SCENARIO_DIR as SCENARIOS
    arms = ("arm1",) if setup == "single" else ("arm1", "arm2")
    ov = overrides(setup, best["values"])
    scen = str(SCENARIOS / SCENARIO[setup])
    kap = BoundSpec(scen, tuple(f"{a}.kappa" for a in arms), four_digits(0.7 * best["kappa"]), four_digits(1.4 * best["kappa"]),
                    overrides={**ov, **{f"{a}.impedance_form": "kappa" for a in arms}}, rtol=0.01, expand=3)
    m = tuple(f"{a}.{n}" for a in arms for n in ("m_trans", "m_rot"))
    dia = BoundSpec(scen, m, four_digits(0.7 * best["scale"]), four_digits(1.4 * best["scale"]), ray=TARGETS[setup][2] * len(arms),
                    overrides={**ov, **{f"{a}.impedance_form": "diagonal" for a in arms}}, rtol=0.01, expand=3)
    return kap, dia


def verify(setup: str, best: dict, progress=None) -> dict:
    """One FMU bisection of each bound at the best set (cosim.studies.bound.find_bound)."""
    return bisect_on_fmus(verify_specs(setup, best), best, TARGETS[setup][:2], progress)


# --------------------------------------------------------------------------- figure


def plot(setup: str, m: dict, best: dict, path, tolerance: float = TOLERANCE):
    """Two panels (kappa*, s) over the map's two axes; the experimental values (solid) and their
    +-tolerance (dashed) as contours (white: kappa*, red: s), the best set marked (*)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tk, ts, ray = TARGETS[setup]
    tr = [np.log10 if lg else (lambda v: np.asarray(v)) for lg in m["log"]]
    X, Y = np.meshgrid(tr[0](m["x"]), tr[1](m["y"]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    for ax, key, title in ((axes[0], "kappa", "kappa*"), (axes[1], "scale", f"s along {ray}")):
        Z = np.where(np.isfinite(m[key]), m[key], np.nan)
        pc = ax.pcolormesh(X, Y, Z, shading="nearest", cmap="viridis")
        fig.colorbar(pc, ax=ax)
        for k2, t2, col in (("kappa", tk, "w"), ("scale", ts, "r")):
            Z2 = np.where(np.isfinite(m[k2]), m[k2], np.nan)
            if np.all(np.isnan(Z2)):
                continue
            for lv, style in ((t2, "solid"), (t2 * (1 - tolerance), "dashed"), (t2 * (1 + tolerance), "dashed")):
                if np.nanmin(Z2) < lv < np.nanmax(Z2):
                    ax.contour(X, Y, Z2, levels=[lv], colors=col, linewidths=1.5 if style == "solid" else 0.8,
                               linestyles=style)
        bx, by = (tr[i](best["values"][a]) for i, a in enumerate(m["axes"]))
        ax.plot(bx, by, "k*", ms=14, mec="w")
        ax.set_xlabel(("log10 " if m["log"][0] else "") + m["axes"][0])
        ax.set_ylabel(("log10 " if m["log"][1] else "") + m["axes"][1])
        ax.set_title(f"{setup} arm: {title}, experiment {tk if key == 'kappa' else ts:.3g}")
    off = {k: v for k, v in best["values"].items() if k not in m["axes"] and v != _base(setup)[k]}
    where = f" (off this map: {', '.join(f'{k} = {v:g}' for k, v in off.items())})" if off else ""
    fig.suptitle(f"exact linearisation, other parameters at base; white: kappa* = {tk:g}, red: s = {ts:.3f} (dashed "
                 f"+-{100 * tolerance:g} %)\n* best set{where}, objective {best['objective']:.3f}")
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- command line


def _joint_scale(text):
    """One --joint-scales item: a number > 0 (times the default joint stiffness) or 'rigid'."""
    t = text.strip()
    if t == "rigid":
        return RIGID
    try:
        v = float(t)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"--joint-scales: expected numbers > 0 or 'rigid', separated by commas, got {t!r}")
    return v


def main(args) -> int:
    """rifi explain-bounds --setup dual (the arguments of cosim.studies.explain.configure)."""
    from cosim.helpers import jsonable
    try:
        setups = ("single", "dual") if args.setup == "dual" else (args.setup,)
        scales = tuple(_joint_scale(x) for x in args.joint_scales.split(","))
        if args.map_points < 2 or args.stiffness_points < 1:
            raise ValueError("--map-points must be >= 2 and --stiffness-points >= 1")
    except ValueError as e:
        print(f"rifi explain-bounds: {e}", file=sys.stderr)
        return 2

    def progress(msg):
        print(f"  {msg}", flush=True)
    from cosim.output import EXPLAIN_JSON, PNG, atomic, check_dir, write_text
    out = check_dir(args.output, {"explain_bounds_dual.json": EXPLAIN_JSON,   # OutputError: exit 2
                                  **{f"explain_bounds_{s}.png": PNG for s in setups}})
    rec, maps = explain(setups, args.map_points, scales, args.stiffness_points, args.tolerance, progress)
    for s in setups:
        r = rec["setups"][s]
        b, v = r["best"], r["verdict"]
        print(f"{s}: the two most influential parameters {r['sensitivity']['axes']} "
              f"(influence {', '.join(f'{k} {x:.2f}' for k, x in r['sensitivity']['influence'].items())})")
        print(f"{s}: best set {b['values']}: kappa* = {b['kappa']:.4f} ({100 * v['errors']['kappa']:+.1f} %), "
              f"s = {b['scale']:.4f} ({100 * v['errors']['scale']:+.1f} %); within {100 * args.tolerance:g} %: {v['exists']}")
        if not v["exists"]:
            print(f"{s}: misses {v['missed']['experiment']} by {100 * v['missed']['relative_error']:+.1f} %")
        with atomic(out / f"explain_bounds_{s}.png", PNG) as tmp:
            plot(s, maps[s], b, tmp, args.tolerance)
        if args.verify:
            r["fmu"] = verify(s, b)
            for name in ("kappa", "scale"):
                f = r["fmu"][name]
                print(f"{s} FMU {name}: {f['bound']} (model {f['model']:.4f}); {f['command']}")
        else:
            for spec in verify_specs(s, b):
                print(f"{s} verify: {spec.command()}")
    if "common_joints" in rec:
        c = rec["common_joints"]
        for row in c["rows"]:
            print(f"joint scale s_K = {row['joint_scale']}: single best objective {row['single']['objective']:.3f}, "
                  f"dual {row['dual']['objective']:.3f}")
        print(f"one joint stiffness explains both set-ups within {100 * args.tolerance:g} %: "
              f"{c['one_joint_stiffness_explains_both']} (best s_K = {c['best']['joint_scale']}, worse of the two "
              f"{c['best']['worse']:.3f})")
    write_text(out / "explain_bounds_dual.json", EXPLAIN_JSON, json.dumps(jsonable(rec), indent=1))
    print(f"wrote {out / 'explain_bounds_dual.json'} and the maps explain_bounds_<setup>.png ({rec['wall_time_s']:.0f} s)")
    return 0
