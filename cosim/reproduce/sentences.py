"""How report.md words its results: the numbers (:func:`fmt`) and, for each finding of
cosim.reproduce.findings, the sentence its outcome chooses (:data:`SENTENCES`)."""
from __future__ import annotations

import math

__all__ = ["fmt", "pct", "quoted", "sentence", "SENTENCES"]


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


def quoted(v):
    """A quoted number of the paper, or a pair of them, as the report prints it."""
    if isinstance(v, (list, tuple)):
        return f"({fmt(v[0], 3)}, {fmt(v[1], 3)})"
    return fmt(v, 3)


def pct(x):
    """A fraction as a percentage (3 digits), n/a for None."""
    return "n/a" if x is None else fmt(100 * x, 3)


def _s_agree(f):
    i, o = f["inputs"], f["outcome"]
    a, b = i["what"]
    head = f"{f.get('row', f['name'])}: {a} {fmt(i['a'])}, {b} {fmt(i['b'])}"
    if o is None:
        return f"{head}: no comparison ({a} or {b} missing)."
    apart = f"{pct(abs(i['rel']))} % apart"
    return (f"{head} ({apart}): they **agree** within {fmt(100 * f['threshold'])} %." if o else
            f"{head} ({apart}): they **differ** by more than {fmt(100 * f['threshold'])} %.")


def _conf_list(i, skip_first):
    cs = i["configurations"][1:] if skip_first else i["configurations"][:1]
    return ", ".join(f"{c['label']}: ({fmt(c['m'][0], 3)}, {fmt(c['m'][1], 3)})" for c in cs)


def _s_chosen(f):
    i = f["inputs"]
    return (f"At the chosen configuration Theorem 1's diagonal bound is {_conf_list(i, False)}, "
            + ("within" if f["outcome"] else "**not** within")
            + f" {fmt(100 * f['threshold'])} % of the paper's theory {quoted(i['paper'])} (quoted).")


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
    ov = ", ".join(f"{lab}: {pct(x)} %" for lab, x in zip(i["labels"], i["overshoot"]))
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
            + (f"is first crossed at k = {fmt(i['k_star'], 3)} N/m ({i.get('how', 'log-linear interpolation')})."
               if f["outcome"] else f"is not crossed between {fmt(i['k'][0], 3)} and {fmt(i['k'][-1], 3)} N/m."))


def _s_resonance(f):
    i, o = f["inputs"], f["outcome"]
    c = (f"c = {fmt(i['c'])} N s/m" if i["zeta"] is None else f"damping ratio {fmt(i['zeta'])}")
    head = (f"{_sweep_head(i)}: the theory on 20 points a decade ({c}; tool normal mass m_n = {fmt(i['m_n'], 3)} kg, "
            f"sampling 1/h = {fmt(1 / i['h'])} Hz) ")
    if o is None:
        return head + "has no deep minimum: the contact mode is damped enough not to alias."
    mins = ", ".join(f"{fmt(m['k'], 3)} N/m (f_c h = {fmt(m['fh'], 3)})" for m in i["minima"])
    if o:
        return head + (f"falls at {mins}: each near a multiple of the sampling frequency, where the contact "
                       "resonance aliases onto the slow force loop, and no kappa is stable around "
                       f"k = {fmt(i['nyquist_k'], 3)} N/m, f_c = 1/(2h). The simulated points, a decade apart, "
                       "sample this curve: that is the zig-zag.")
    return head + f"has minima at {mins}, not all near a multiple of the sampling frequency: aliasing does not explain them all."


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


def _s_arm_independent(f):
    i, o = f["inputs"], f["outcome"]
    rows = "; ".join(f"{r['key']} {fmt(r['arm'], 4)} against {fmt(r['puma'], 4)} ({pct(r['rel'])} %)" for r in i["rows"])
    if o is None:
        return f"{i['arm']} against the PUMA 560, kappa form: {rows}. A bound is missing: the data cannot decide."
    return (f"{i['arm']} against the PUMA 560, kappa form: {rows}. " + (
        "The kappa form's bound does not depend on the arm, as Theorems 1 and 2 say (the bound is on M "
        "relative to the arm's own estimated end-point inertia)." if o else
        "The kappa form's bound **differs** between the arms, which the theorems do not predict."))


def _s_moves(f):
    i, o = f["inputs"], f["outcome"]
    head = (f"{i['arm']} against the PUMA 560, M along {tuple(i['ray'][:2])} ({i['key']}): simulated s = "
            f"{fmt(i['other'], 4)} against {fmt(i['puma'], 4)}, a ratio of {fmt(i['sim_ratio'], 4)}; the theory's "
            f"{fmt(i['other_theory'], 4)} against {fmt(i['puma_theory'], 4)}, {fmt(i['theory_ratio'], 4)}. ")
    if o is None:
        return head + "A bound is missing: the data cannot decide."
    return head + ("The diagonal form's bound moves with the arm's inertia as the theory says." if o else
                   "The simulated bound does **not** move as the theory's does.")


def _s_friction(f):
    i, o = f["inputs"], f["outcome"]
    head = (f"Point contact, M along (36, 1.3): simulated s = {fmt(i['with'], 4)} with the plant's joint friction "
            f"({pct(i['rel_with'])} % from the theory's {fmt(i['theory'], 4)}), {fmt(i['without'], 4)} without it "
            f"({pct(i['rel_without'])} %). ")
    if o is None:
        return head + "A bound is missing: the data cannot decide."
    if o:
        return head + ("The gap is the friction's: without it the simulation meets the theory. The linearised "
                       "loop keeps friction's viscous part only, so what it leaves out is the Coulomb part (stiction "
                       "at rest), acting on the point contact's five free directions. "
                       f"Rerun: `{i['command']}`.")
    return head + "Friction does not account for the gap."


def _s_figures(f):
    i = f["inputs"]
    if f["outcome"]:
        return f"Every step figure the paper shows stable ({len(i['rows'])} figures) is stable here."
    figs = ", ".join(f"Fig. {x['figure']} (paper: {x['paper']}; here: {x['simulated']})" for x in i["differ"])
    th = [x["theory_stable"] for x in i["differ"]]
    why = (" The theory here predicts each of these unstable too: the difference from the paper is the model's "
           "(its bound lies above these M), not the simulation's." if th and not any(th) else "")
    return f"The paper shows stable what is **not** stable here: {figs}.{why}"


def _s_reproduces(f):
    i, o = f["inputs"], f["outcome"]
    errs = ", ".join(f"{k} {pct(v)} %" for k, v in i["errors"].items())
    fitted = i.get("fitted")
    head = (f"The {i['setup']} arm's plant set on the FMUs: {errs} from the paper's experiment. "
            + (f"The set is **fitted** ({', '.join(f'`{p}`' for p in fitted)} searched against these two "
               "bounds), so meeting them is a fit, not a reproduction. " if fitted else ""))
    if o is None:
        return head + "A bound is missing: the data cannot decide."
    if fitted:
        edge = (f" It sits at the searched box's edge in {', '.join(i['at_edge'])} (the search's record says "
                "what one point beyond the edge gave)." if i.get("at_edge") else "")
        return head + ("The fit meets both within the threshold." if o else
                       f"The fit does **not** meet both: it misses the {i['worse']} bound most.") + edge
    return head + ("It reproduces both experimental bounds." if o else
                   f"It does **not** reproduce both: it misses the {i['worse']} bound most.")


def _s_fit_ratio(f):
    i, o = f["inputs"], f["outcome"]
    head = (f"The test the {i['setup']} arm's fit does not control is the ratio s / kappa* of its two bounds: "
            f"{fmt(i['ratio'], 3)} on the FMUs against the paper's {fmt(i['paper'], 3)} ({pct(i['rel'])} %). ")
    if o is None:
        return head + "A bound is missing: the data cannot decide."
    out = head + ("Within the threshold: the model gives the experiment's ratio as well as its level."
                  if o else "Outside the threshold: the fit meets the two numbers only by splitting the "
                  "ratio's miss into two errors, so the model does **not** reproduce the experiment.")
    if i.get("ridge_ratio"):
        b = i["best"]
        out += (f" Along the fit's ridge (damping ratio {fmt(i['ridge_zeta'][0])} to {fmt(i['ridge_zeta'][1])}, "
                f"the best k at each) the ratio stays {fmt(i['ridge_ratio'][0], 2)} to {fmt(i['ridge_ratio'][1], 2)}; "
                f"the fit's best objective, {pct(b['objective'])} %, is at zeta = {fmt(b['zeta'])}"
                + (", an end of the searched range" if i["best_at_edge"] else "") + f". Rerun: `{i['command']}`.")
    return out


def _s_common(f):
    i = f["inputs"]
    head = (f"In the stored search, the best joint stiffness gives both set-ups at best {pct(i['best'])} % "
            "(the worse of the two objectives). ")
    return head + ("One joint stiffness explains both set-ups." if f["outcome"] else
                   "No joint stiffness in the searched range explains both set-ups.")


def _s_recomputed(f):
    i = f["inputs"]
    what = "kappa*" if i["param"] == "kappa" else "s"
    if i.get("error"):
        return f"The stored model {what} = {fmt(i['model'])} could not be checked in this run: {i['error']}."
    return (f"The stored model {what} = {fmt(i['model'])} was " + ("found again" if f["outcome"] else "**not** found again")
            + f" in this run: the exact linearisation's spectral radius is {i['radius_lo']:.4f} at {fmt(i['lo'])} and "
            f"{i['radius_hi']:.4f} at {fmt(i['hi'])} (the model's {100 * i['rtol']:g} % bracket, each end moved out by "
            f"0.1 %; {i['seconds']:.0f} s).")


SENTENCES = {"model_recomputed": _s_recomputed, "agree": _s_agree, "arm_independent": _s_arm_independent, "moves_with_the_arm": _s_moves, "figures_vs_paper": _s_figures, "friction_gap": _s_friction, "reproduces": _s_reproduces, "fit_ratio": _s_fit_ratio, "common_joints": _s_common,
             "chosen_matches": _s_chosen, "others_match": _s_others,
             "free_space_stable": _s_free, "default_contact": _s_default, "as_predicted": _s_predicted,
             "decreasing": _s_decreasing, "pre_step_quiet": _s_quiet, "claims_met": _s_claims,
             "monotone": _s_monotone, "crosses": _s_crosses, "resonance": _s_resonance, "stable_below": _s_below,
             "explains_diagonal": _s_explains, "drifts": _s_drifts}


def sentence(f) -> str:
    """The report's sentence for one finding, chosen by its outcome, with its rule."""
    return f"{SENTENCES[f['check']](f)} [`{f['name']}`: {f['rule']}]"
