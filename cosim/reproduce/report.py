"""report.md of `rifi reproduce`, from its results: tables from the records, sentences from the findings.

Every number is formatted from a result record; every conclusion is the sentence that
:data:`SENTENCES` chooses for a finding's outcome (cosim.reproduce.findings), so that a changed
result changes what the report says.
"""
from __future__ import annotations

import math

from cosim.studies.bound import DEFAULT_HORIZON
from cosim.reproduce.findings import THRESHOLDS, sweeps, vs_experiment
from cosim.helpers import toml_value
from cosim.paper import PAPER

__all__ = ["fmt", "bound_row", "sentence", "render_report", "SENTENCES"]


def fmt(x, digits: int = 4) -> str:
    """A number as the report prints it (the tests compare against this)."""
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    x = float(x)
    if math.isinf(x):
        return "inf"
    if math.isnan(x):
        return "nan"
    return f"{x:.{digits}g}"


def _pair(s, ray, digits=3):
    if s is None or ray is None:
        return "n/a"
    return f"({fmt(s * ray[0], digits)}, {fmt(s * ray[1], digits)})"


def _quoted(v):
    if isinstance(v, (list, tuple)):
        return f"({fmt(v[0], 3)}, {fmt(v[1], 3)})"
    return fmt(v, 3)


def _pct(x):
    return "n/a" if x is None else fmt(100 * x, 3)


def bound_row(b) -> dict:
    """The cells of one bounds-table row, from a result record (used by the report and tests)."""
    sim = b.get("simulated") or {}
    th = (b.get("theory") or {}).get("bound")
    s, ray = sim.get("bound"), b.get("ray")
    kappa = b["form"] == "kappa"
    theory = fmt(th) if kappa else (f"s = {fmt(th)}: {_pair(th, ray)}" if th is not None else "n/a")
    if s is None:
        simulated = "none found" + (f" ({sim['error']})" if sim.get("error") else "")
    else:
        simulated = fmt(s) if kappa else f"s = {fmt(s)}: {_pair(s, ray)}"
    rel = (s - th) / th if (s is not None and th) else None
    return {"theory": theory, "simulated": simulated, "rel": _pct(rel),
            "bracket": (f"[{fmt(sim['bracket'][0])}, {fmt(sim['bracket'][1])}]" if sim.get("bracket") else "n/a"),
            "runs": str(sim.get("n_runs", "n/a"))}


# --------------------------------------------------------------------------- sentences


def _s_agree(f):
    i, o = f["inputs"], f["outcome"]
    a, b = i["what"]
    head = f"{f.get('row', f['name'])}: {a} {fmt(i['a'])}, {b} {fmt(i['b'])}"
    if o is None:
        return f"{head}: no comparison ({a} or {b} missing)."
    pct = f"{_pct(abs(i['rel']))} % apart"
    return (f"{head} ({pct}): they **agree** within {fmt(100 * f['threshold'])} %." if o else
            f"{head} ({pct}): they **differ** by more than {fmt(100 * f['threshold'])} %.")


def _conf_list(i, skip_first):
    cs = i["configurations"][1:] if skip_first else i["configurations"][:1]
    return ", ".join(f"{c['label']}: ({fmt(c['m'][0], 3)}, {fmt(c['m'][1], 3)})" for c in cs)


def _s_chosen(f):
    i = f["inputs"]
    return (f"At the chosen configuration Theorem 1's diagonal bound is {_conf_list(i, False)}, "
            + ("within" if f["outcome"] else "**not** within")
            + f" {fmt(100 * f['threshold'])} % of the paper's theory {_quoted(i['paper'])} (quoted).")


def _s_others(f):
    i = f["inputs"]
    return (f"At the other configurations it is {_conf_list(i, True)}: "
            + ("every one also within " + fmt(100 * f["threshold"]) + " % of the paper's, so the match does not "
               "depend on the choice." if f["outcome"] else
               "not all within " + fmt(100 * f["threshold"]) + " % of the paper's: the match with the paper's "
               "theory is a consequence of the chosen configuration, not a prediction."))


def _s_free(f):
    i = f["inputs"]
    w = "with" if i["friction"] else "without"
    return (f"Linearised free-space single arm (no contact, kappa = {fmt(i['kappa'])}) {w} the plant's joint "
            f"friction: spectral radius {fmt(i['radius'])}, " + ("**stable**." if f["outcome"] else "**unstable**."))


def _s_default(f):
    i = f["inputs"]
    if f["outcome"] is None:
        return (f"At the plant's default contact (k = {fmt(i['k'])} N/m, c = {fmt(i['c'])} N s/m) no kappa "
                "stabilises the linearised loop.")
    return (f"At the plant's default contact (k = {fmt(i['k'])} N/m, c = {fmt(i['c'])} N s/m) the linearised loop "
            f"needs kappa > {fmt(i['bound'], 3)}: "
            + ("every kappa of Figs. 7-9 is above it." if f["outcome"] else
               "not every kappa of Figs. 7-9 (" + ", ".join(fmt(k) for k in i["kappas"]) + ") is above it, "
               "which is why the figures use the ball tip below, not this default."))


def _s_predicted(f):
    i, o = f["inputs"], f["outcome"]
    head = f"Fig. {i['figure']} ({i['label']}): "
    if o is None:
        return head + f"simulated {fmt(i['stable'])} stable, predicted {fmt(i['predicted'])}: not compared."
    word = "stable" if i["stable"] else "not stable"
    return head + (f"{word}, as the {i['source']} predicts." if o else
                   f"{word}, **against** the {i['source']}'s prediction.")


def _s_decreasing(f):
    i, o = f["inputs"], f["outcome"]
    ov = ", ".join(f"{lab}: {_pct(x)} %" for lab, x in zip(i["labels"], i["overshoot"]))
    if o is None:
        return f"{i['group']}: overshoot {ov}; not every run has one, so the trend is not decided."
    return f"{i['group']}: overshoot {ov}: " + ("it falls as M grows, as the paper reports." if o else
                                                "it does **not** fall monotonically as M grows.")


def _s_quiet(f):
    i = f["inputs"]
    return (f"Before the step (zero force commanded) the largest force in the {i['n']} completed step runs is "
            f"{fmt(i['peak'], 3)} N ({i['key']}): "
            + ("no start-up transient above " + fmt(f["threshold"]) + " N." if f["outcome"] else
               "a start-up transient above " + fmt(f["threshold"]) + " N (the estimator's first samples, "
               "arm*.tde_start, and the plant starting at tau = g(q0))."))


def _s_claims(f):
    i = f["inputs"]
    return (f"{i['key']} ({i['label']}): " + ("meets all three claims of section V-C." if f["outcome"] else
                                              "does **not** meet the claim(s) on " + ", ".join(i["failed"]) + "."))


def _sweep_head(i):
    return f"{'single' if i['theorem'] == 1 else 'dual'} arm, {i['series']}"


def _s_monotone(f):
    i, o = f["inputs"], f["outcome"]
    bs = ", ".join(fmt(x, 3) for x in i["bounds"])
    if o is None:
        return f"{_sweep_head(i)}: simulated kappa* {bs} over k = {fmt(i['k'][0], 3)} .. {fmt(i['k'][-1], 3)} N/m: " \
               "too few bounds found to say whether it is monotone in k."
    return (f"{_sweep_head(i)}: simulated kappa* {bs} over k = {fmt(i['k'][0], 3)} .. {fmt(i['k'][-1], 3)} N/m "
            f"(rigid: {fmt(i['rigid'], 3)}): " + ("monotone in k." if o else "**not** monotone in k."))


def _s_crosses(f):
    i = f["inputs"]
    return (f"{_sweep_head(i)}: kappa* = {fmt(f['threshold'], 3)} (paper experiment, quoted) "
            + (f"is crossed at k = {fmt(i['k_star'], 3)} N/m (log-linear interpolation)." if f["outcome"] else
               f"is not crossed between {fmt(i['k'][0], 3)} and {fmt(i['k'][-1], 3)} N/m."))


def _s_below(f):
    i = f["inputs"]
    return (f"{_sweep_head(i)}: " + (f"stable probes exist below the bound ({', '.join(i['rows'])}): the stable set "
                                     "in kappa is not an interval there." if f["outcome"] else
                                     "no probe below a bound was stable."))


def _s_explains(f):
    i, o = f["inputs"], f["outcome"]
    head = (f"{_sweep_head(i)}: at k* = {fmt(i['k_star'], 3)} N/m the diagonal bound is s = {fmt(i['s'], 3)}, "
            f"{fmt(i['r_sim'], 3)} times the rigid theory's {fmt(i['rigid'], 3)}; the paper's experiment is "
            f"{fmt(i['r_exp'], 3)} times its theory (quoted numbers). Rerun: `{i['command']}`. ")
    if o is None:
        return head + "No ratio can be formed."
    return head + ("One (k, c) reproduces both experimental bounds." if o else
                   "One (k, c) does **not** reproduce both experimental bounds.")


def _s_drifts(f):
    i = f["inputs"]
    return (f"Clamped rod, compliant grasp: {i['n']} of {i['of']} probes stop before the step"
            + (f" (at t = {', '.join(fmt(t, 3) for t in i['t_end'])} s): the arms drift apart from the start (the "
               "net force, Theorem 2's unreachable part, is held by nothing); the sweep holds the rod free."
               if f["outcome"] else ": none drifts before the step.") + f" Rerun: `{i['command']}`.")


def _s_reproduces(f):
    i, o = f["inputs"], f["outcome"]
    errs = ", ".join(f"{k} {_pct(v)} %" for k, v in i["errors"].items())
    head = f"The {i['setup']} arm's found plant set on the FMUs: {errs} from the paper's experiment. "
    if o is None:
        return head + "A bound is missing: the data cannot decide."
    return head + ("It reproduces both experimental bounds." if o else
                   f"It does **not** reproduce both: it misses the {i['worse']} bound most.")


def _s_common(f):
    i = f["inputs"]
    head = (f"In the stored search, the best joint stiffness gives both set-ups at best {_pct(i['best'])} % "
            "(the worse of the two objectives). ")
    return head + ("One joint stiffness explains both set-ups." if f["outcome"] else
                   "No joint stiffness in the searched range explains both set-ups.")


SENTENCES = {"agree": _s_agree, "reproduces": _s_reproduces, "common_joints": _s_common,
             "chosen_matches": _s_chosen, "others_match": _s_others,
             "free_space_stable": _s_free, "default_contact": _s_default, "as_predicted": _s_predicted,
             "decreasing": _s_decreasing, "pre_step_quiet": _s_quiet, "claims_met": _s_claims,
             "monotone": _s_monotone, "crosses": _s_crosses, "stable_below": _s_below,
             "explains_diagonal": _s_explains, "drifts": _s_drifts}


def sentence(f) -> str:
    """The report's sentence for one finding, chosen by its outcome, with its rule."""
    return f"{SENTENCES[f['check']](f)} [`{f['name']}`: {f['rule']}]"


def _say(results, w, section):
    for f in results.get("findings", []):
        if f["section"] == section:
            w(f"- {sentence(f)}")
    w("")


# --------------------------------------------------------------------------- sections


def render_report(results: dict) -> str:
    """report.md from the results (every number from a record, every conclusion from a finding)."""
    meta = results.get("meta", {})
    L = []
    w = L.append
    w("# Reproduction of section V: robust internal-force impedance control of two PUMA 560 arms\n")
    w(f"Generated by `rifi reproduce` on {meta.get('date', '?')} in {fmt(meta.get('wall_time'), 4)} s "
      f"of wall time with a process pool of {meta.get('jobs', '?')}. Simulated numbers come from the FMUs built in "
      "`fmus/dist/` (copied to `fmus/` of this folder first; GUIDs: "
      + ", ".join(f"{k} `{v}`" for k, v in sorted((meta.get("fmu_guids") or {}).items()))
      + ") driven by `cosim/sim/master.py`; theory from `controllers/stability.py` through `cosim/theory/predict.py` at each "
      "scenario's own configuration; **paper (quoted)** marks the paper's numbers (`cosim/paper.py`). Every "
      "conclusion is a finding of `results.json` (`findings[]`: the check, its rule and threshold, its inputs and "
      "outcome), named in brackets after its sentence. Each row carries the command that reruns it.\n")
    _criterion(meta.get("criterion", {}), w)
    _setup(results, w)
    _bounds(results, w)
    _compliant(results, w)
    _experimental(results, w)
    _oscillation(results, w)
    _tracking(results, w)
    _figures(results, w)
    _deviations(results, w)
    return "\n".join(L) + "\n"


def _criterion(c, w):
    w("## Stability criterion (\"the force error decays\")\n")
    w("Defined in `cosim/review/metrics.py`. e_k is the force error (single arm: f - f_d, end point, world axes; dual "
      f"arm: the internal wrench in object axes minus xi), moments over a lever of {fmt(c.get('moment_length'))} m; "
      f"A_first, A_prev, A_last the largest ||e_k - e_inf|| over the first {fmt(c.get('window'))} s after the step, "
      "the window before the last and the last (e_inf the last window's mean). **Stable** iff the run completed and "
      f"A_last <= {fmt(c.get('ratio'))} A_first + {fmt(c.get('floor'))} N, A_last <= {fmt(c.get('growth'))} A_prev "
      f"(or <= {fmt(c.get('settled'))} A_first), and a single arm's tip touches the surface throughout the last "
      f"window. Bound probes simulate {fmt(DEFAULT_HORIZON)} s after the step unless a command says `--horizon`; the "
      "bound is the midpoint of the final bracket (width `--rtol`, 0.005 by default).\n")


def _setup(results, w):
    s = results.get("setup") or {}
    w("## Set-up: what was chosen to match the paper\n")
    w("| choice | where | the paper | why |")
    w("|---|---|---|---|")
    for c in s.get("calibration", []):
        w(f"| {c['choice']} | `{c['where']}` | {c['paper']} | {c['why']} |")
    if s.get("alternatives"):
        w(f"\nTheorem 1 (weld) at other plausible single-arm set-ups, M along {_quoted(s['ray'])} "
          "(`cosim.theory.predict.configuration_bounds`):\n")
        w("| set-up | diagonal bound (m1, m2) | kappa* | cond(J) | in joint limits | command |")
        w("|---|---|---|---|---|---|")
        for a in s["alternatives"]:
            w(f"| {a['label']} | ({fmt(a['diagonal_bound'][0], 3)}, {fmt(a['diagonal_bound'][1], 3)}) "
              f"| {fmt(a['kappa_bound'])} | {fmt(a['cond_J'], 3)} | {fmt(a['in_limits'])} | `{a['command']}` |")
        w("")
    tip = s.get("ball_tip") or {}
    if tip:
        w(f"Contact models. Figs. 7-12 use the paper's ball tip: a unilateral normal-only contact "
          f"(`plant.contact_model = \"compliant\"`, k = {fmt(tip.get('plant.contact_stiffness'))} N/m, "
          f"c = {fmt(tip.get('plant.contact_damping'))} N s/m): no moment, no friction along the surface, it never pulls "
          "and the tip can bounce. Theorem 1 assumes a manipulator constrained in all six directions: the rows "
          "marked *weld* hold the tool rigidly (six directions, bilateral); *point contact* holds it along the normal "
          "only, rigidly and bilaterally (the ball tip without compliance and without lift-off); its theory is the "
          "linearised contact loop at 1e10 N/m. Figs. 13-18 use the rigid grasp of a clamped rod that Theorem 2 "
          "assumes.\n")
    _say(results, w, "setup")


def _bounds(results, w):
    rows = [b for b in results["bounds"] if b.get("contact") in ("rigid", "rigid_free", "point", "ball_tip")]
    if not rows:
        return
    w("## Bounds: Theorems 1 and 2, and the ball tip\n")
    w("Kappa form: the bound is kappa*. Diagonal form: the scale s* along the ray (m1, m2) of the paper's theoretical "
      "bound, i.e. (s* m1, s* m2).\n")
    w("| row | theory | theory source | simulated (FMUs, bisection) | diff % | final bracket | runs "
      "| paper theory (quoted) | paper experiment (quoted) |")
    w("|---|---|---|---|---|---|---|---|---|")
    for b in rows:
        c = bound_row(b)
        p = PAPER.get(b.get("paper") or "", {})
        w(f"| {b['label']} | {c['theory']} | {(b.get('theory') or {}).get('source', 'n/a')} | {c['simulated']} "
          f"| {c['rel']} | {c['bracket']} | {c['runs']} | {_quoted(p.get('theory'))} | {_quoted(p.get('experiment'))} |")
    w("\nRerun one row:\n")
    for b in rows:
        w(f"- {b['label']}: `{b['command']}`")
    w("")
    _say(results, w, "bounds")
    _say(results, w, "contact")


def _experimental(results, w):
    rows = [b for b in results["bounds"] if b.get("contact") == "experimental_set"]
    if not rows:
        return
    sets = results.get("experimental_sets") or {}
    w("## The paper's experimental bounds: the plant sets found for them\n")
    w("`rifi explain-bounds` searched plausible plant parameters for each set-up (`scenarios/experimental_sets.toml`: "
      "what was searched, the command, the set and its model's bounds); here both bounds of each set are bisected "
      "on the FMUs. Diagonal rows: the scale s* along the paper's theoretical ray, and m1 = s* times its first "
      "element beside the paper's experimental m1.\n")
    w("| row | simulated (FMUs) | as m1 | paper experiment (quoted) | diff % | search's model | theory here | runs |")
    w("|---|---|---|---|---|---|---|---|")
    for b in rows:
        c, p = bound_row(b), PAPER.get(b.get("paper") or "", {})
        setup = "single" if b["theorem"] == 1 else "dual"
        model = (sets.get(setup) or {}).get("model", {}).get("kappa" if b["form"] == "kappa" else "scale")
        m1, e1 = vs_experiment(b)
        th = b.get("theory") or {}
        w(f"| {b['label']} | {c['simulated']} | {fmt(m1)} | {_quoted(p.get('experiment'))} "
          f"| {_pct(None if m1 is None else m1 / e1 - 1)} "
          f"| {fmt(model)} | {fmt(th.get('bound'))} ({th.get('model', 'n/a')}) | {c['runs']} |")
    for setup in ("single", "dual"):
        e = sets.get(setup)
        if e:
            w(f"\n*{setup} arm set*: " + ", ".join(f"`{k}={toml_value(v)}`" for k, v in e.get("set", {}).items())
              + f"; searched: {e.get('searched', '?')}; search: `{e.get('command', '?')}` ({e.get('date', '?')}).")
    cj = sets.get("common_joints") or []
    if cj:
        w("\nThe search's common joint stiffness (not rerun here): best objective max(|kappa*/target - 1|, "
          "|s/target - 1|) of each set-up over its own contact or grasp, per joint stiffness scale:\n")
        w("| joint stiffness scale | single arm | dual arm |")
        w("|---|---|---|")
        for r in cj:
            w(f"| {r.get('joint_scale')} | {fmt(r.get('single'))} | {fmt(r.get('dual'))} |")
    w("\nRerun one row:\n")
    for b in rows:
        w(f"- {b['label']}: `{b['command']}`")
    w("")
    _say(results, w, "experimental")


def _verify_cell(b) -> str:
    ver = b.get("verify") or []
    return " / ".join(f"{fmt(v['factor'], 3)}x: {'stable' if v['stable'] else 'unstable'}" for v in ver) or "n/a"


def _pre_step_stops(b) -> int:
    ts = b.get("t_step", 0.0)
    return sum(1 for p in (b.get("simulated") or {}).get("runs", [])
               if p.get("status") not in (None, "completed") and (p.get("t_end") or 0.0) < ts - 1e-9)


def _compliant(results, w):
    sw = sweeps(results["bounds"])
    if not sw:
        return
    w("## Bound against contact / grasp stiffness (compliant models)\n")
    w("Single arm: `plant.contact_model = \"compliant\"` (unilateral spring-damper surface), two damping laws. Dual "
      "arm: `plant.grasp_model = \"compliant\"`, the rod held (free). *Old prediction (ZOH)*: "
      "`stability.compliant_kappa_bound` with the plant discretised exactly and the wrench read at t_k (estimator "
      "and friction linearised at rest). *Improved prediction*: the same with the plant's own semi-implicit Euler "
      "sub-steps and its sensor reading, the wrench of the last sub-step (a lag of one sub-step): the term the old "
      "model left out. *Exact linearisation*: the kappa at which the spectral radius of one macro step of the "
      "simulated loop, linearised numerically about its operating point (`cosim/theory/linearise.py`, "
      "`cosim/theory/linearise_dual.py`), crosses 1: single and dual arm, searched from the simulated bound (the rows of the "
      "dual arm have no analytic model). *Around the bound*: verdicts at multiples of the final bracket's ends. A probe whose "
      "force exceeds the scenario's divergence stop ("
      + ", ".join(f"{fmt(x)} N" for x in sorted({x for b in results["bounds"] for x in b.get("stop_limits", [])}))
      + ") is unstable, also before the step (*pre-step stops*).\n")
    for (th, series), sweep in sw.items():
        w(f"**{'single' if th == 1 else 'dual'} arm, {series}**\n")
        w("| stiffness (N/m) | damping c (N s/m) | simulated kappa* | around the bound | old prediction (ZOH) "
          "| exact linearisation | improved prediction | runs | pre-step stops |")
        w("|---|---|---|---|---|---|---|---|---|")
        for b in sweep:
            sim, pred = b.get("simulated") or {}, b.get("theory") or {}
            exact = (pred.get("exact") or {}).get("bound")
            w(f"| {fmt(b['stiffness'], 3)} | {fmt(pred.get('damping', b.get('damping')))} | {fmt(sim.get('bound'))} "
              f"| {_verify_cell(b)} | {fmt(pred.get('bound_zoh'))} | {fmt(exact)} | {fmt(pred.get('bound'))} "
              f"| {sim.get('n_runs', 0)} | {_pre_step_stops(b)} |")
        w("")
    w("Rerun one row (bisection), and one probe around its bound (`rifi review` on its MCAP gives the verdict):\n")
    for sweep in sw.values():
        for b in sweep:
            probe = (b.get("verify") or [{}])[0].get("command")
            w(f"- {b['label']}: `{b['command']}`" + (f"; probe: `{probe}`" if probe else ""))
    for key, fig in sorted((results.get("bound_figures") or {}).items()):
        w(f"\n![bound vs stiffness {key}]({fig})")
    w("")
    _say(results, w, "compliant")


def _oscillation(results, w):
    steps = [r for r in results["runs"] if r.get("kind") == "step"]
    if not steps:
        return
    w("## Oscillation: overshoot, settling time and decay ratio (Figs. 7-18)\n")
    w("The response is the measured force along the commanded step (single arm: end-point force; dual arm: internal "
      "force in object axes). Overshoot in % of the step; settling time to the 5 % band; decay ratio = geometric mean "
      "of successive half-cycle peak ratios (0 = no oscillation). *Predicted stable*: the rigid theory (dual arm) or "
      "the linearised contact loop at the run's own M (ball tip). The verdict is over the run's own length.\n")
    w("| figure | set-up | case | overshoot % | settling time (s) | decay ratio | predicted stable "
      "| stable (criterion) | run status |")
    w("|---|---|---|---|---|---|---|---|---|")
    for r in steps:
        m, th = r.get("step") or {}, r.get("theory") or {}
        w(f"| {r.get('figure')} | {r.get('setup', '')} | {r.get('label', r['key'])} | {_pct(m.get('overshoot'))} "
          f"| {fmt(m.get('settling_time'), 3)} | {fmt(m.get('decay_ratio'), 3)} | {fmt(th.get('stable'))} "
          f"| {fmt((r.get('stability') or {}).get('stable'))} | {r.get('status', r.get('error', '?'))} |")
    w("\nEach row's command is under its figure below.\n")
    _say(results, w, "oscillation")


def _tracking(results, w):
    mot = [r for r in results["runs"] if r.get("kind") == "motion"]
    if not mot:
        return
    c = PAPER["tracking"]
    w("## Tracking (Figs. 19-22): pose (41) -> (42) in 2 s, M_i = 2 J_i^-T D_bar_i J_i^-1\n")
    w("Held rod, rigid grasp; the `_delay` runs add a one-sample CommsDelay between the controllers. Errors from the "
      "motion start, as arm 1 measures them and for the plant's true object pose. Force band: internal-force error "
      "relative to |xi|, or to 20 N when xi = 0. Paper claims (quoted): position < "
      f"{fmt(c['position_mm'])} mm, orientation < {fmt(c['orientation_deg'])} deg, force within "
      f"+-{fmt(c['force_band_pct'])} %.\n")
    w("| figure | link | case | max position error (mm) | max orientation error (deg) | true object: position (mm) "
      "| true object: orientation (deg) | force band % | force band (N) | claims met (pos / ori / force) | run status |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in mot:
        t = r.get("tracking") or {}
        if not t:
            w(f"| {r.get('figure')} | | {r.get('label', r['key'])} |" + " n/a |" * 7 + f" {r.get('status', r.get('error'))} |")
            continue
        mc = t["meets_claims"]
        w(f"| {r['figure']} | {'1-sample delay' if 'delay' in r['key'] else 'direct'} | {r['label']} "
          f"| {fmt(1e3 * t['max_position_error'], 3)} | {fmt(math.degrees(t['max_orientation_error']), 3)} "
          f"| {fmt(1e3 * t['true_max_position_error'], 3)} | {fmt(math.degrees(t['true_max_orientation_error']), 3)} "
          f"| [{fmt(100 * t['force_band'][0], 3)}, {fmt(100 * t['force_band'][1], 3)}] "
          f"| [{fmt(t['force_band_newton'][0], 3)}, {fmt(t['force_band_newton'][1], 3)}] "
          f"| {fmt(mc['position'])} / {fmt(mc['orientation'])} / {fmt(mc['force'])} | {r['status']} |")
    w("")
    _say(results, w, "tracking")


def _figures(results, w):
    w("## Figures\n")
    for r in results["runs"]:
        if r.get("png"):
            w(f"### {r['title']}\n")
            w(f"![{r['key']}]({r['png']})\n")
            w(f"Set-up: {r.get('setup', '')}. `{r['command']}` (log: `{r['mcap']}`; status {r['status']})\n")
        elif r.get("error"):
            w(f"### {r['key']}: FAILED\n\n{r['error']}\n")


def _deviations(results, w):
    w("## Deviations from the paper\n")
    w("- Estimator start: `tde_start = \"static\"` (the default) takes H_hat_0 = g(q0) + J^T f0 from the plant's exact "
      "gravity model, once; the paper does not say how its controller started. `--set arm1.tde_start=\"tau_initial\"` "
      "is the bare start of eq. 8.")
    w("- The free-space stability of the law with the paper's D_bar depends on the plant's joint friction (see the "
      "set-up findings `free_space.*`): the rigid-body theorems leave friction out, the PUMA model has it.")
    w("- The internal-force band for xi = 0 is relative to 20 N (the paper's other set-point); the paper does not say "
      "what its band refers to then. It is measured from the motion start (t = 0.1 s).")
    w("- Bisection probes are plain reruns from t = 0 (the master has no FMU state save/restore).")
    w(f"- Thresholds of the findings: agreement {fmt(100 * THRESHOLDS['agree'])} % (rigid rows: the 0.5 % bracket "
      f"and the criterion's +0.2 % bias), {fmt(100 * THRESHOLDS['agree_compliant'])} % for compliant rows (2 % "
      f"brackets), {fmt(100 * THRESHOLDS['paper'])} % against the paper's numbers (quoted to one or two digits).")
    for r in results["runs"] + results["bounds"]:
        err = r.get("error") or (r.get("simulated") or {}).get("error")
        if err:
            w(f"- **{r['key']}** could not be produced: {err}")
    w("")
