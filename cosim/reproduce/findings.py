"""The conclusions of `rifi reproduce`, as records computed from its results.

Each finding is a named check with its rule and threshold, the inputs it read and its
outcome (True, False, or None when the data cannot decide it). The report (cosim.reproduce.report)
chooses each sentence from the outcome; nothing here writes prose.
"""
from __future__ import annotations

import math

from cosim.paper import PAPER

__all__ = ["findings", "failures", "no_bound", "curve_key", "arm_pairs", "ARM_PAIRS", "sweeps", "crossing", "vs_experiment", "THRESHOLDS"]

#: Thresholds of the checks, and why each has its value.
THRESHOLDS = {
    # the bisection's bracket is 0.5 % wide (rigid rows) and the criterion biases a bound by +0.2 %
    "agree": 0.02,
    # compliant rows bisect to 2 %, and the linearised loop leaves out the contact's unilaterality
    "agree_compliant": 0.05,
    # the exact linearisation crosses 1 at the simulated bound within 2 % (the bisection's width)
    "exact_vs_sim": 0.02,
    # the paper quotes its bounds to one or two digits ("approximately 0.8": +-0.05 is 6 %)
    "paper": 0.10,
    # N: a force below this before the step is rounding and sensor noise, not a start-up transient
    "pre_step_force": 1.0,
}


def _sim(b):
    return (b.get("simulated") or {}).get("bound")


def _theory(b):
    return (b.get("theory") or {}).get("bound")


def _m1(b):
    """The factor from a row's bound to the paper's first number: kappa* as it is; a diagonal
    row's scale s times m1 of its ray (the paper's theoretical bound)."""
    return (b.get("ray") or [1.0])[0] if b["form"] == "diagonal" else 1.0


def vs_experiment(b):
    """(simulated, paper experiment) of a row with a PAPER key, both as kappa* or as m1."""
    exp = PAPER[b["paper"]]["experiment"]
    return (None if _sim(b) is None else _sim(b) * _m1(b)), (exp[0] if b["form"] == "diagonal" else exp)


def _rel(a, b):
    return None if a is None or b is None or b == 0 else (a - b) / b


def sweeps(bounds) -> dict:
    """Compliant kappa sweeps: {(theorem, series): [records sorted by stiffness]}."""
    out = {}
    for b in bounds:
        if b.get("contact") == "compliant" and b.get("form") == "kappa":
            out.setdefault((b["theorem"], b.get("series", "")), []).append(b)
    return {k: sorted(v, key=lambda b: b["stiffness"]) for k, v in sorted(out.items())}


def crossing(sweep, target, curve=None):
    """Stiffness where the bound first crosses target (log-linear interpolation), or None: on the
    theory's fine curve when there is one (cosim.reproduce.curves), else between the simulated
    points (a decade apart: only as good as the curve is straight between them)."""
    if curve:
        pts = [(math.log10(k), b) for k, b in zip(curve["k"], curve["bound"]) if b is not None]
    else:
        pts = [(math.log10(b["stiffness"]), _sim(b)) for b in sweep if _sim(b) is not None]
    for (x0, b0), (x1, b1) in zip(pts, pts[1:]):
        if (b0 - target) * (b1 - target) <= 0 and b0 != b1:
            return 10 ** (x0 + (target - b0) * (x1 - x0) / (b1 - b0))
    return None


def early_stops(b) -> list:
    """The probes of a bound row that stopped before its step (status other than completed)."""
    ts = b.get("t_step", 0.0)
    return [p for p in (b.get("simulated") or {}).get("runs", [])
            if p.get("status") not in (None, "completed") and (p.get("t_end") or 0) < ts - 1e-9]


def no_bound(b) -> str | None:
    """Why a row that expects no bound (``expect_bound = False``) has none, from its probes: every
    probe unstable, each named by how it ended. None when its data do not show it (a bound was
    found, an error, or a stable probe): then the row did not come out as expected."""
    sim = b.get("simulated") or {}
    runs = sim.get("runs") or []
    if b.get("expect_bound", True) or b.get("error") or not sim.get("error") or not runs \
            or any(p.get("stable") for p in runs):
        return None
    vals = [p["value"] for p in runs]
    ends = [p.get("t_end") for p in runs if p.get("status") == "diverged" and p.get("t_end") is not None]
    how = (f"diverged at t = {min(ends):.3g} to {max(ends):.3g} s (step at {b.get('t_step', 0):g} s)"
           if len(ends) == len(runs) else "were unstable")
    return f"every probe, {b['params'][0]} = {min(vals):.3g} to {max(vals):.3g} ({len(runs)} runs), {how}"


def failures(results) -> list:
    """(key, reason) of every experiment that did not come out as expected: an error, a
    bisection that found no bound or did not converge, a row that expects no bound and found one
    (or has none for another reason than its probes show), a run that ended other than completed
    or diverged (a divergence is a result, not a failure)."""
    bad = []
    for r in results.get("runs", []):
        if r.get("error") or r.get("status") not in ("completed", "diverged"):
            bad.append((r["key"], r.get("error") or f"run {r.get('status')}: {r.get('message')}"))
    for b in results.get("bounds", []):
        sim = b.get("simulated") or {}
        if not b.get("expect_bound", True) and not b.get("error"):
            if no_bound(b) is None:
                bad.append((b["key"], "expected no bound, found " + (
                    f"one: {_sim(b):.4g}" if sim.get("bound") is not None else
                    f"a stable probe or no probe ({sim.get('error')})")))
        elif b.get("error") or sim.get("error"):
            bad.append((b["key"], b.get("error") or sim["error"]))
        elif sim.get("converged") is False:
            bad.append((b["key"], f"bisection not converged after {sim.get('n_runs')} runs"))
        chk = (b.get("theory") or {}).get("recheck")
        if chk is not None and not chk.get("holds"):
            bad.append((b["key"], "the stored model value was not found again: " + (chk.get("error") or (
                f"radius {chk['radius_lo']:.4g} at {chk['lo']:.4g}, {chk['radius_hi']:.4g} at {chk['hi']:.4g} "
                "(expected >= 1, then < 1)"))))
    return bad


def _rec(name, check, rule, threshold, inputs, outcome, section):
    return {"name": name, "check": check, "rule": rule, "threshold": threshold, "inputs": inputs,
            "outcome": outcome, "section": section}


def _agree(name, a, b, section, thr=THRESHOLDS["agree"], what=("simulated", "theory")):
    """|a - b| <= thr |b|, None when either is missing."""
    rel = _rel(a, b)
    return _rec(name, "agree", f"|{what[0]} - {what[1]}| <= {100 * thr:g} % of {what[1]}", thr,
                {"a": a, "b": b, "what": list(what), "rel": rel}, None if rel is None else abs(rel) <= thr, section)


def findings(results) -> list:
    """Every finding of the report, computed from the results (list of plain dicts)."""
    out = []
    bounds = {b["key"]: b for b in results.get("bounds", [])}
    for b in results.get("bounds", []):
        if b.get("contact") in ("compliant", "compliant_followup", "compliant_clamped"):
            continue
        section = ("experimental" if b.get("contact") == "experimental_set" else
                   "arms" if b["key"].startswith("UR5_") else "bounds")
        if b.get("theory"):
            thr = THRESHOLDS["agree"] if b["contact"] in ("rigid", "rigid_free", "point") else THRESHOLDS["agree_compliant"]
            out.append({**_agree(f"{b['key']}.sim_vs_theory", _sim(b), _theory(b), section, thr), "row": b["label"],
                        "source": b["theory"].get("source")})
        p = PAPER.get(b.get("paper") or "")
        if p:
            sim, exp = vs_experiment(b)
            out.append({**_agree(f"{b['key']}.sim_vs_paper_experiment", sim, exp, section, THRESHOLDS["paper"],
                                 ("simulated", "paper experiment")), "row": b["label"]})
            if b["contact"] == "rigid" and _theory(b) is not None:
                th = p["theory"][0] if b["form"] == "diagonal" else p["theory"]
                out.append({**_agree(f"{b['key']}.theory_vs_paper_theory", _theory(b) * _m1(b), th, "bounds",
                                     THRESHOLDS["agree"], ("theory here", "paper theory")), "row": b["label"]})
    for a, b, what in (("T1_kappa_point", "T1_kappa", ("point contact", "weld")),
                       ("T1_diagonal_point", "T1_diagonal", ("point contact", "weld")),
                       ("T1_kappa_balltip", "T1_kappa", ("ball tip", "weld")),
                       ("T1_diagonal_balltip", "T1_diagonal", ("ball tip", "weld")),
                       ("T2_kappa_free", "T2_kappa", ("held rod", "clamped rod"))):
        if a in bounds and b in bounds:
            out.append({**_agree(f"{a}.vs_{b}", _sim(bounds[a]), _sim(bounds[b]), "contact", THRESHOLDS["agree"], what),
                        "row": bounds[a]["label"]})
    out += _friction_findings(bounds)
    out += _second_arm_findings(bounds)
    out += _setup_findings(results.get("setup") or {})
    out += _run_findings(results.get("runs", []))
    out += _figure_findings(results.get("runs", []))
    out += _sweep_findings(results.get("bounds", []), bounds, results.get("theory_curves") or {})
    out += _linearisation_findings(results.get("bounds", []))
    out += _experimental_findings(results, bounds)
    return out


def _experimental_findings(results, bounds) -> list:
    """Per set-up: does its found plant set give both experimental bounds within 10 % on the FMUs;
    and, from the stored search (scenarios/experimental_sets.toml, not rerun), does one joint
    stiffness serve both set-ups."""
    out, thr = [], THRESHOLDS["paper"]
    for th, setup in ((1, "single"), (2, "dual")):
        rows = [bounds.get(f"E{th}_kappa_set"), bounds.get(f"E{th}_diagonal_set")]
        if not all(rows):
            continue
        errs = {b["form"]: _rel(*vs_experiment(b)) for b in rows}
        ok = None if None in errs.values() else all(abs(e) <= thr for e in errs.values())
        worse = None if ok is None else max(errs, key=lambda k: abs(errs[k]))
        entry = (results.get("experimental_sets") or {}).get(setup, {})
        fit = entry.get("fit") or {}
        out.append(_rec(f"E{th}.reproduces_experiment", "reproduces", f"both FMU bounds of the set within "
                        f"{100 * thr:g} % of the paper's experiment", thr,
                        {"setup": setup, "errors": errs, "worse": worse, "set": entry.get("set"),
                         "fitted": fit.get("parameters"),
                         "at_edge": sorted(k for k, v in (entry.get("at_edge") or {}).items() if v in ("lo", "hi"))},
                        ok, "experimental"))
        if fit.get("untested_by_fit") == "ratio":     # two parameters on two targets: the ratio is left
            out.append(_fit_ratio(th, setup, rows, fit, thr))
    for b in bounds.values():
        chk = (b.get("theory") or {}).get("recheck")
        if chk is not None:
            out.append({**_rec(f"{b['key']}.model_recomputed", "model_recomputed", "the exact linearisation's "
                               "radius >= 1 at model / (1 + rtol) and < 1 at model (this run)", chk.get("rtol"),
                               chk, bool(chk.get("holds")), "experimental"), "row": b["label"]})
    cj = (results.get("experimental_sets") or {}).get("common_joints") or []
    both = [max(r["single"], r["dual"]) for r in cj if r.get("single") is not None and r.get("dual") is not None]
    if both and out:          # beside the sets' rows, in their section
        out.append(_rec("E.common_joint_stiffness", "common_joints", f"some joint stiffness gives both set-ups "
                        f"an objective <= {100 * thr:g} % (the stored search, not rerun)", thr,
                        {"rows": cj, "best": min(both)}, min(both) <= thr, "experimental"))
    return out


def _fit_ratio(th, setup, rows, fit, thr):
    """The test a fit of two bounds does not control: the ratio s / kappa* of the set's FMU
    bounds against the paper's (s and kappa* as the experiment gives them), and the stored ridge
    of the fit (scenarios/experimental_sets.toml [*.fit], cosim.studies.explain_ridge)."""
    (kb, _), (sb, _) = (vs_experiment(b) for b in rows)
    ray0 = _m1(rows[1])
    k_exp, m1_exp = vs_experiment(rows[0])[1], vs_experiment(rows[1])[1]
    sim = None if kb is None or sb is None else (sb / ray0) / kb
    paper = (m1_exp / ray0) / k_exp
    rel = _rel(sim, paper)
    ridge = fit.get("ridge") or []
    on = [r for r in ridge if r["objective"] <= 1.5 * thr]
    best = min(ridge, key=lambda r: r["objective"]) if ridge else None
    zs = [r["zeta"] for r in ridge]
    return _rec(f"E{th}.fit_ratio", "fit_ratio", f"s / kappa* of the fitted set's FMU bounds within "
                f"{100 * thr:g} % of the paper's", thr,
                {"setup": setup, "fitted": fit.get("parameters"), "targets": fit.get("targets"),
                 "ratio": sim, "paper": paper, "rel": rel, "command": fit.get("command"),
                 "ridge_zeta": [min(r["zeta"] for r in on), max(r["zeta"] for r in on)] if on else None,
                 "ridge_ratio": [min(r["ratio"] for r in on), max(r["ratio"] for r in on)] if on else None,
                 "best": best, "best_at_edge": bool(best) and best["zeta"] in (min(zs), max(zs))},
                None if rel is None else abs(rel) <= thr, "experimental")


#: the rows of a second arm and the PUMA's of the same name (cosim.reproduce.experiments.SECOND_ARM)
ARM_PAIRS = (("T1_kappa", "kappa"), ("T1_kappa_delay", "kappa"), ("T2_kappa", "kappa"),
             ("T1_diagonal", "diagonal"), ("T2_diagonal", "diagonal"))


def arm_pairs(bounds, arm="UR5"):
    """[(key, PUMA row, second arm's row)] of the pairs both present."""
    return [(k, bounds[k], bounds[f"{arm}_{k}"]) for k, _ in ARM_PAIRS if k in bounds and f"{arm}_{k}" in bounds]


def _second_arm_findings(bounds, arm="UR5") -> list:
    """The kappa form's bound on a second arm equals the PUMA's (the theory: it does not depend on
    the arm); the diagonal form's moves with the arm as the theory's does (their ratios agree)."""
    pairs = arm_pairs(bounds, arm)
    if not pairs:
        return []
    thr = THRESHOLDS["agree"]
    kap = [(k, _sim(p), _sim(u), _rel(_sim(u), _sim(p))) for k, p, u in pairs if p["form"] == "kappa"]
    out = []
    if kap:
        ok = None if any(r is None for *_, r in kap) else all(abs(r) <= thr for *_, r in kap)
        out.append(_rec(f"{arm}.kappa_arm_independent", "arm_independent", f"each kappa-form bound of the {arm} "
                        f"within {100 * thr:g} % of the PUMA 560's", thr,
                        {"arm": arm, "rows": [{"key": k, "puma": a, "arm": b, "rel": r} for k, a, b, r in kap]},
                        ok, "arms"))
    dia = [(k, p, u) for k, p, u in pairs if p["form"] == "diagonal" and p.get("ray") == u.get("ray")]
    for k, p, u in dia:
        sim_ratio = None if _sim(p) in (None, 0) or _sim(u) is None else _sim(u) / _sim(p)
        th_ratio = None if not _theory(p) or _theory(u) is None else _theory(u) / _theory(p)
        rel = _rel(sim_ratio, th_ratio)
        out.append(_rec(f"{arm}.{k}.moves_with_the_arm", "moves_with_the_arm", f"the {arm}'s diagonal bound over "
                        f"the PUMA's, simulated, within {100 * thr:g} % of the theory's ratio", thr,
                        {"arm": arm, "key": k, "ray": p.get("ray"), "puma": _sim(p), "other": _sim(u),
                         "puma_theory": _theory(p), "other_theory": _theory(u), "sim_ratio": sim_ratio,
                         "theory_ratio": th_ratio, "rel": rel}, None if rel is None else abs(rel) <= thr, "arms"))
    return out


def _friction_findings(bounds) -> list:
    """The point contact's diagonal row against its theory, with and without joint friction:
    does the gap close without it (the linearised loop keeps friction's viscous part only)?"""
    a, b = bounds.get("T1_diagonal_point"), bounds.get("T1_diagonal_point_nofriction")
    if not a or not b:
        return []
    th = _theory(a)
    with_f, without = _rel(_sim(a), th), _rel(_sim(b), th)
    thr = THRESHOLDS["agree"]
    ok = None if with_f is None or without is None else abs(without) <= thr < abs(with_f)
    return [_rec("T1_diagonal_point.friction", "friction_gap", f"the simulated bound within {100 * thr:g} % of "
                 "the theory without joint friction, not with it", thr,
                 {"theory": th, "with": _sim(a), "without": _sim(b), "rel_with": with_f, "rel_without": without,
                  "command": b["command"]}, ok, "contact")]


def _figure_findings(runs) -> list:
    """Each step figure's simulated outcome beside the paper's (cosim.paper.FIGURE_OUTCOMES):
    True when every figure the paper shows stable is stable here."""
    rows = [{"figure": r["figure"], "key": r["key"], "paper": r["paper_outcome"], "simulated": r.get("outcome"),
             "stable": r.get("status") != "diverged" and bool((r.get("stability") or {}).get("stable")),
             "theory_stable": (r.get("theory") or {}).get("stable")}
            for r in runs if r.get("kind") == "step" and r.get("paper_outcome")]
    if not rows:
        return []
    differ = [x for x in rows if x["paper"].startswith("stable") and not x["stable"]]
    return [_rec("figures.vs_paper", "figures_vs_paper", "every step figure the paper shows stable is "
                 "stable here", None, {"rows": rows, "differ": differ}, not differ, "runs")]


def _linearisation_findings(all_bounds) -> list:
    """Compliant rows: the exact linearisation against the simulation (2 %), single and dual arm;
    single arm also the improved analytic model against the exact linearisation and the simulation
    (5 %), and the old one (the dual arm has no analytic compliant model)."""
    out = []
    for (theorem, _), sweep in sweeps(all_bounds).items():
        for r in sweep:
            th = r.get("theory") or {}
            exact = (th.get("exact") or {}).get("bound")
            key = r["key"]
            if exact is not None:
                out.append({**_agree(f"{key}.exact_vs_sim", exact, _sim(r), "compliant", THRESHOLDS["exact_vs_sim"],
                                     ("exact linearisation", "simulated")), "row": r["label"]})
            if theorem != 1:
                continue
            if exact is not None:
                out.append({**_agree(f"{key}.improved_vs_exact", th.get("bound"), exact, "compliant",
                                     THRESHOLDS["agree_compliant"], ("improved prediction", "exact linearisation")),
                            "row": r["label"]})
            out.append({**_agree(f"{key}.improved_vs_sim", th.get("bound"), _sim(r), "compliant",
                                 THRESHOLDS["agree_compliant"], ("improved prediction", "simulated")), "row": r["label"]})
            out.append({**_agree(f"{key}.zoh_vs_sim", th.get("bound_zoh"), _sim(r), "compliant",
                                 THRESHOLDS["agree_compliant"], ("old prediction (ZOH)", "simulated")), "row": r["label"]})
    return out


def _setup_findings(setup) -> list:
    out = []
    alts = setup.get("alternatives") or []
    if alts:
        th = PAPER["T1_diagonal"]["theory"]
        rel = [_rel(a["diagonal_bound"][0], th[0]) for a in alts]
        thr = THRESHOLDS["agree"]
        inputs = {"configurations": [{"label": a["label"], "m": a["diagonal_bound"], "rel": r}
                                     for a, r in zip(alts, rel)], "paper": list(th)}
        out.append(_rec("T1_diagonal.chosen_matches_paper_theory", "chosen_matches", f"|m1 - 36| <= {100 * thr:g} % of 36",
                        thr, inputs, abs(rel[0]) <= thr, "setup"))
        out.append(_rec("T1_diagonal.others_match_paper_theory", "others_match",
                        f"every other configuration: |m1 - 36| <= {100 * thr:g} % of 36", thr, inputs,
                        all(abs(r) <= thr for r in rel[1:]), "setup"))
    fs = setup.get("free_space") or {}
    for key in ("with_friction", "without_friction"):
        if fs.get(key) is not None:
            out.append(_rec(f"free_space.{key}", "free_space_stable", "spectral radius < 1", 1.0,
                            {"radius": fs[key], "friction": key == "with_friction", "kappa": fs.get("kappa")},
                            fs[key] < 1.0, "setup"))
    dc = setup.get("default_contact") or {}
    if dc:
        ks = PAPER["T1_kappa"]["figures"]
        out.append(_rec("default_contact.figures_above_bound", "default_contact", "every figure kappa > predicted "
                        "kappa* at the plant's default contact", None,
                        {"bound": dc.get("bound"), "kappas": list(ks), "k": dc.get("stiffness"), "c": dc.get("damping")},
                        None if dc.get("bound") is None else all(k > dc["bound"] for k in ks), "setup"))
    return out


def _run_findings(runs) -> list:
    out = []
    steps = [r for r in runs if r.get("kind") == "step" and not r.get("error")]
    for r in steps:
        st = (r.get("stability") or {}).get("stable")
        pred = (r.get("theory") or {}).get("stable")
        out.append(_rec(f"{r['key']}.stability_as_predicted", "as_predicted", "criterion verdict == theory verdict",
                        None, {"figure": r["figure"], "label": r["label"], "stable": st, "predicted": pred,
                               "source": (r.get("theory") or {}).get("source")},
                        None if st is None or pred is None else st == pred, "oscillation"))
    groups = {}
    for r in steps:
        groups.setdefault(r["group"], []).append(r)
    for g, rs in groups.items():
        if len(rs) < 2:
            continue
        ov = [(r.get("step") or {}).get("overshoot") for r in rs]  # in the paper's order: M increasing
        ok = None if any(x is None for x in ov) else all(a >= b for a, b in zip(ov, ov[1:]))
        out.append(_rec(f"{g}.oscillation_decreases", "decreasing", "overshoot non-increasing as M grows", None,
                        {"group": g, "labels": [r["label"] for r in rs], "overshoot": ov}, ok, "oscillation"))
    peaks = [(r["key"], r.get("pre_step_peak_force")) for r in steps
             if r.get("status") == "completed" and r.get("pre_step_peak_force") is not None]
    if peaks:
        k, v = max(peaks, key=lambda x: x[1])
        out.append(_rec("pre_step_quiet", "pre_step_quiet", f"peak force before the step <= "
                        f"{THRESHOLDS['pre_step_force']:g} N in every completed step run", THRESHOLDS["pre_step_force"],
                        {"key": k, "peak": v, "n": len(peaks)}, v <= THRESHOLDS["pre_step_force"], "oscillation"))
    for r in runs:
        t = r.get("tracking")
        if r.get("kind") == "motion" and t:
            mc = t["meets_claims"]
            out.append(_rec(f"{r['key']}.tracking_claims", "claims_met", "position, orientation and force claims all met",
                            None, {"figure": r["figure"], "label": r["label"], "key": r["key"],
                                   "failed": [k for k, v in mc.items() if not v]}, all(mc.values()), "tracking"))
    return out


def curve_key(theorem, series) -> str:
    """The key of a sweep's fine theory curve in results["theory_curves"]."""
    return f"T{theorem}|{series}"


def _sweep_findings(all_bounds, bounds, curves) -> list:
    from cosim.reproduce.curves import resonance_check
    out = []
    for (th, series), sweep in sweeps(all_bounds).items():
        name = f"T{th}.{series}"
        curve = curves.get(curve_key(th, series))
        bs = [_sim(b) for b in sweep]
        found = [x for x in bs if x is not None]
        mono = None if len(found) < len(bs) or len(found) < 3 else (
            all(a <= b for a, b in zip(found, found[1:])) or all(a >= b for a, b in zip(found, found[1:])))
        inputs = {"theorem": th, "series": series, "k": [b["stiffness"] for b in sweep], "bounds": bs,
                  "rigid": _sim(bounds.get(f"T{th}_kappa") or {})}
        out.append(_rec(f"{name}.monotone", "monotone", "simulated kappa* monotone in k", None, inputs, mono, "compliant"))
        target = PAPER[f"T{th}_kappa"]["experiment"]
        k_star = crossing(sweep, target, curve)
        how = (f"the theory's curve ({curve['model']}, {len(curve['k'])} points)" if curve
               else "log-linear interpolation between the simulated points")
        out.append(_rec(f"{name}.crosses_experiment", "crosses", "kappa* crosses the paper's experimental "
                        "bound between the sweep's stiffnesses", target, {**inputs, "k_star": k_star, "how": how},
                        k_star is not None, "compliant"))
        if curve:
            rc = resonance_check(curve)
            out.append(_rec(f"{name}.resonance", "resonance", "the theory curve's deep minima lie near contact "
                            "resonances f_c = sqrt(k/m_n)/2pi at multiples of the sampling frequency 1/h "
                            "(|f_c h - n| <= 0.1 n), and no kappa is stable near f_c = 1/(2h)", None,
                            {**inputs, **rc, "m_n": curve["m_n"], "h": curve["h"], "c": curve["c_default"],
                             "zeta": curve["zeta"]}, rc["outcome"], "compliant"))
        below = [b["key"] for b in sweep if any(v["factor"] < 1 and v["stable"] for v in b.get("verify") or [])]
        out.append(_rec(f"{name}.stable_below", "stable_below", "a probe below the unstable end of the bracket is "
                        "stable", None, {**inputs, "rows": below}, bool(below), "compliant"))
        fol = next((b for b in all_bounds if b.get("contact") == "compliant_followup" and b["theorem"] == th
                    and b.get("series") == series), None)
        rigid_d = _theory(bounds.get(f"T{th}_diagonal") or {})
        if fol is not None:
            p = PAPER[f"T{th}_diagonal"]
            r_exp = p["experiment"][0] / p["theory"][0]
            r_sim = None if _sim(fol) is None or not rigid_d else _sim(fol) / rigid_d
            thr = THRESHOLDS["paper"]
            out.append(_rec(f"{name}.explains_diagonal", "explains_diagonal",
                            f"|r_sim / r_exp - 1| <= {100 * thr:g} % (r = diagonal bound / rigid theory)", thr,
                            {**inputs, "k_star": fol["stiffness"], "s": _sim(fol), "rigid": rigid_d, "r_sim": r_sim,
                             "r_exp": r_exp, "key": fol["key"], "command": fol["command"]},
                            None if r_sim is None else abs(r_sim / r_exp - 1.0) <= thr, "compliant"))
    cc = bounds.get("T2_kappa_k1e+06_clamped")
    if cc is not None:
        runs = (cc.get("simulated") or {}).get("runs", [])
        early = early_stops(cc)
        out.append(_rec("T2_clamped_compliant.drifts", "drifts", "a probe stops before the step", None,
                        {"n": len(early), "of": len(runs), "t_end": [p["t_end"] for p in early[:6]],
                         "command": cc["command"]}, bool(early), "compliant"))
    return out
