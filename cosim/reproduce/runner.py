"""Every experiment of the paper's section V, from the built FMUs: ``rifi reproduce [-o DIR]``.

The runner. What to run is cosim.reproduce.experiments (data), what the paper says cosim.paper, the
conclusions cosim.reproduce.findings (records computed from the results), the text cosim.reproduce.report.
Writes DIR/report.md, DIR/results.json (every record the report is generated from), one PNG
per figure and the MCAP of every run and bisection probe.

- Simulated numbers: co-simulations of the FMUs of fmus/dist/ (copied to DIR/fmus/ first, so that
  a rebuild during the reproduction cannot mix binaries) driven by cosim.sim.master, judged by
  cosim.review.metrics; bounds by the bisection of cosim.studies.bound.
- Theory: controllers.stability through cosim.theory.predict, at each scenario's own configuration.

Independent jobs run in a local process pool (:func:`_pool`, the one place to swap an executor).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from cosim.reproduce import experiments as X
from cosim.studies.bound import BoundError, find_bound, load_base, probe_run
from cosim.reproduce.findings import crossing, curve_key, failures, findings, no_bound, sweeps
from cosim.helpers import jsonable
from cosim.rig import contact_flag, force_error, is_dual, step_time
from cosim.review.metrics import StabilityCriterion, case_metrics, step_timing
from cosim.paper import PAPER
from cosim.reproduce.report import bound_row, fmt, render_report

#: one line for `rifi --help`
HELP = "every experiment of the paper's section V: figures, bounds, report.md"

__all__ = ["run_case", "run_bound", "reproduce", "setup_theory", "configure", "main",
           "check_outputs", "planned_outputs",
           # re-exported for callers of the former single module
           "figure_cases", "bound_cases", "render_report", "bound_row", "fmt", "PAPER"]

figure_cases, bound_cases = X.figure_cases, X.bound_cases


def _scenario(name, overrides=()):
    from cosim.scenario import Scenario
    return Scenario.load(X.SCENARIOS / name if not Path(name).is_absolute() else name).with_values(dict(overrides))


def _theory_or_none(sc):
    """The log's theory record, as `rifi run` writes it: the exact linearisation is not waited
    for (at the experimental set's 5e-6 s sub-step it takes minutes); the row's own theory is
    beside it (_prediction)."""
    try:
        from cosim.theory.predict import predict
        return predict(sc, numerical=False)
    except Exception as e:  # noqa: BLE001 - the MCAP theory record must not stop a run
        from cosim.theory.record import Unavailable
        return Unavailable(reason=f"{type(e).__name__}: {e}")


def _prediction(sc, form, value, kind) -> dict:
    """The theory beside a step run: rigid (predict) or the linearised compliant contact at its M."""
    from cosim.theory.predict import compliant_prediction, predict
    if kind == "rigid":
        th = predict(sc)
        return {"source": "rigid theory", "spectral_radius": th.spectral_radius, "stable": th.stable}
    if kind == "set":               # the set's own model, stored (its sub-step makes it minutes here)
        scale = (X.experimental_sets().get("dual") or {}).get("model", {}).get("scale")
        at = value[0] / PAPER["T2_diagonal"]["theory"][0]
        return {"source": "the set's stored model (exact linearisation)", "bound": scale,
                "stable": None if scale is None else at > scale}
    p = compliant_prediction(sc, form, ray=value if form == "diagonal" else None)
    at = value[0] if form == "kappa" else 1.0  # kappa, or the scale 1 of its own ray (m1, m2)
    return {"source": "linearised contact", "bound": p.bound,
            "stable": None if p.bound is None else at > p.bound}


def run_case(case: X.Case, outdir: str) -> dict:
    """Run one figure case through the master: MCAP, PNG, metrics (a plain dict)."""
    from cosim.reproduce.figures import plot_response
    from cosim.sim.master import run
    out = Path(outdir)
    sc = _scenario(case.scenario, case.overrides)
    if case.stop_time is not None:
        sc = sc.with_values({"stop_time": case.stop_time})
    mcap = out / "mcap" / f"{case.key}.mcap"
    mcap.parent.mkdir(parents=True, exist_ok=True)
    res = run(sc, out=mcap, theory=_theory_or_none)
    dual = is_dual(sc)
    rec = {"key": case.key, "figure": case.figure, "title": case.title, "group": case.group,
           "label": case.label, "scenario": case.scenario, "overrides": case.overrides, "setup": case.setup,
           "kind": case.kind, "form": case.form, "value": list(case.value), "status": res.status,
           "message": res.message, "t_end": res.t_end, "wall_time": res.wall_time,
           "mcap": str(mcap.relative_to(out)), "command": case.command(f"{case.key}.mcap")}
    g = res.signals
    if dual:
        wrench, desired = g["arm1.xi_measured"], g["arm1.xi"]
    else:
        wrench, desired = g["plant.wrench"], g["arm1.wrench"] - g["arm1.force_error"]  # f_d = f - df (eq. 24)
    # which signal goes into which metric: cosim.review.metrics.case_metrics, shared with `rifi review`
    timing = step_timing(sc.resolved()["events"], sc.value("arm1.xi"))
    if case.kind == "step":
        rec.update(case_metrics(res.time, {"wrench": wrench, "force_error": force_error(res),
                                           "in_contact": contact_flag(res)},
                                "step", res.status, t_step=step_time(sc), direction=timing["direction"]))
        rec["theory"] = _prediction(sc, case.form, case.value, case.prediction)
    else:
        rec.update(case_metrics(res.time, {"position_error": g["arm1.position_error"],
                                           "orientation_error": g["arm1.orientation_error"],
                                           "xi_measured": g["arm1.xi_measured"], "xi_desired": g["arm1.xi"],
                                           "object_pose": g["plant.object_pose"],
                                           "desired_pose": g["arm1.desired_pose"]},
                                "motion", res.status, t_from=timing["t_from"]))
    rec["paper_outcome"], rec["outcome"] = figure_outcomes(rec)
    png = out / f"{case.key}.png"
    clamped = dual and sc.value("plant.object_constraint") == "clamped"
    plot_response(png, res.time, wrench, g["arm1.position_error"], g["arm1.orientation_error"], case.title,
                  wrench_label="internal (object axes)" if dual else "end-point",
                  desired=desired, t_step=step_time(sc) if case.kind == "step" else None,
                  outcome=f"paper (section V): {rec['paper_outcome'] or 'n/a'}; simulated: {rec['outcome']}",
                  diverged=f"diverged at t = {res.t_end:.4g} s" if res.status == "diverged" else "",
                  flat_note="zero: the rod is clamped" if clamped else "zero to rounding")
    rec["png"] = png.name
    return jsonable(rec)


def figure_outcomes(rec) -> tuple[str | None, str]:
    """(the paper's outcome of the figure, quoted in cosim.paper.FIGURE_OUTCOMES; the simulated
    run's: stable, diverged or the tracking claims, with the theory's verdict beside a step)."""
    from cosim.paper import FIGURE_OUTCOMES
    paper = (FIGURE_OUTCOMES.get(rec.get("figure")) or (None,))[0]
    if rec.get("status") == "diverged":
        sim = f"diverged at t = {rec['t_end']:.4g} s"
    elif rec.get("kind") == "motion":
        met = ((rec.get("tracking") or {}).get("meets_claims") or {})
        sim = "claims met" if met and all(met.values()) else f"claims met: {met or 'n/a'}"
    else:
        st = rec.get("stability") or {}
        sim = "stable" if st.get("stable") else f"not stable ({st.get('reason', rec.get('status'))})"
    th = rec.get("theory") or {}
    if rec.get("kind") == "step" and th.get("stable") is not None:
        sim += f" (theory here: {'stable' if th['stable'] else 'unstable'})"
    return paper, sim


def _bound_theory(case: X.BoundCase, simulated: float | None = None) -> dict | None:
    """The theory beside a bisection row (case.theory says which; simulated: the row's bound,
    where the exact linearisation starts its search)."""
    from cosim.theory.predict import compliant_prediction, point_contact_prediction, predict
    spec = case.spec
    sc = _scenario(spec.scenario, spec.overrides)
    if case.theory == "exact":       # kappa rows: the radius crossing 1 near the simulated bound
        from cosim.theory.predict import exact_bound
        return {"source": "exact linearisation (cosim/theory/linearise.py)", "bound": None,
                "exact": exact_bound(sc, simulated or 1.0)}
    if case.theory in ("rigid", "set"):   # "set": the scenario as set, in predict()'s own model
        th = predict(sc.with_values(spec.values(1.0)) if spec.ray else sc)  # the ray: diagonal_bound's scale
        bound = th.kappa_bound if case.form == "kappa" else getattr(th.diagonal_bound, "scale", None)
        if case.theory == "rigid":
            return {"source": "rigid theory (stability.py)", "bound": bound, "extra_delay": th.extra_delay}
        return {"source": f"rifi theory ({th.model})", "bound": bound, "model": th.model}
    if case.theory in ("compliant", "point"):
        ray = spec.ray[:2] if spec.ray else None
        p = (point_contact_prediction(sc, case.form, ray) if case.theory == "point"
             else compliant_prediction(sc, case.form, ray))
        return {"source": "linearised contact loop" + (", rigid point limit" if case.theory == "point" else ""),
                **p.as_dict()}
    return None


def run_bound(case: X.BoundCase, outdir: str) -> dict:
    """One bisection row: the simulated bound (every probe logged to MCAP) and the theory."""
    out = Path(outdir)
    spec = case.spec
    rec = {"key": case.key, "theorem": case.theorem, "form": case.form, "contact": case.contact,
           "stiffness": case.stiffness, "label": case.label, "paper": case.paper, "series": case.series,
           "damping": case.damping, "expect_bound": case.expect_bound, "scenario": Path(spec.scenario).name, "command": spec.command(),
           "ray": list(spec.ray) if spec.ray else None, "params": list(spec.params),
           "horizon": spec.horizon, "rtol": spec.rtol}
    t0 = time.perf_counter()
    sc0 = _scenario(spec.scenario)
    rec["stop_limits"] = sorted({st.limit for st in sc0.stops})
    rec["t_step"] = step_time(sc0)
    if case.stored:                 # bisected on the FMUs elsewhere (experiments.RERUN_SUBSTEP)
        rec["simulated"] = {"bound": case.stored["bound"], "n_runs": 0, "stored": case.stored["source"],
                            "bound_values": spec.values(case.stored["bound"])}
        rec["theory"] = {"source": "the search's model, stored with the set", "bound": case.stored["model"]}
        if case.stored.get("recheck") and case.stored.get("model") is not None:
            rec["theory"]["recheck"] = _recheck(spec, case.stored)
        rec["wall_time"] = time.perf_counter() - t0
        return jsonable(rec)
    try:
        res = find_bound(spec, mcap_dir=out / "mcap" / case.key)
        rec["simulated"] = res.as_dict()
        rec["simulated"]["bound_values"] = spec.values(res.bound)
        if case.verify:
            base = load_base(spec)
            rec["verify"] = []
            for f in case.verify:
                s = float(f"{f * (res.hi if f >= 1 else res.lo):.6g}")  # printed exactly in its command
                name = f"verify_x{f:g}_s{s:.6g}.mcap"
                v, _ = probe_run(base, spec, s, out=out / "mcap" / case.key / name)
                rec["verify"].append({"factor": f, "value": s, "stable": v.stable, "reason": v.reason,
                                      "command": spec.probe_command(s, base.stop_time, name)})
    except BoundError as e:
        runs = [p.as_dict() for p in getattr(e, "runs", ())]
        rec["simulated"] = {"bound": None, "error": str(e), "runs": runs, "n_runs": len(runs)}
    rec["wall_time"] = time.perf_counter() - t0
    rec["theory"] = _bound_theory(case, (rec.get("simulated") or {}).get("bound"))
    return jsonable(rec)


def _recheck(spec, stored) -> dict:
    """The stored model value b of a set found again in this run: the exact linearisation of the
    row's scenario has radius >= 1 at b / (1 + rtol) and < 1 at b (each end moved out by 0.1 %:
    b is stored to 4 digits), cosim.theory.loops.bracket_radii; ~10 s at the dual set's 5e-6 s."""
    from cosim.theory.loops import bracket_radii
    r, b = stored["recheck"], float(stored["model"])
    t0 = time.perf_counter()
    try:
        out = bracket_radii(_scenario(spec.scenario, spec.overrides), float(f"{b / (1 + r['rtol']) / 1.001:.6g}"),
                            float(f"{b * 1.001:.6g}"), r["param"], delta=r["delta"])
    except Exception as e:  # noqa: BLE001 - recorded; failures() fails the exit status
        out = {"holds": False, "error": f"{type(e).__name__}: {e}"}
    return {**out, "model": b, "rtol": r["rtol"], "param": r["param"], "seconds": time.perf_counter() - t0}


def setup_theory() -> dict:
    """The theory of the set-up section: the calibration's alternatives, the free-space loop with and
    without friction, the ball tip against the plant's default contact. Each with its `rifi` command."""
    from cosim.helpers import toml_value
    from cosim.theory.predict import compliant_prediction, configuration_bounds, free_space_radius
    single = _scenario(X.SINGLE)
    ray = PAPER["T1_diagonal"]["theory"]
    alts = []
    for a in X.ALTERNATIVES:
        rec = configuration_bounds(single, a["values"], ray)
        sets = "".join(f" --set {k}={toml_value(v)}" for k, v in a["values"].items())
        alts.append({**a, **rec.as_dict(), "command": f"rifi theory scenarios/{X.SINGLE}{sets} "
                                            "--set arm1.impedance_form=\"diagonal\" --json"})
    default_c = compliant_prediction(single.with_values({"plant.contact_model": "compliant"}), "kappa")
    return jsonable({"alternatives": alts, "ray": list(ray),
                     "free_space": {"with_friction": free_space_radius(single, True),
                                    "without_friction": free_space_radius(single, False), "kappa": 2.0},
                     "default_contact": default_c, "ball_tip": X.ball_tip(), "calibration": X.CALIBRATION})


def _job(args):
    kind, obj, outdir, fmu_dir = args
    if fmu_dir:      # a remote Dask worker does not inherit this process's environment
        os.environ["RIFI_FMU_DIR"] = fmu_dir
    t0 = time.perf_counter()
    try:
        if kind == "curves":                # the theory's own work, beside the runs on a worker
            rec = {"key": "theory_curves", "curves": theory_curves(obj.rows), "setup": setup_theory()}
        else:
            rec = run_case(obj, outdir) if kind == "run" else run_bound(obj, outdir)
    except Exception as e:  # noqa: BLE001 - one failed experiment is recorded (and fails the exit status)
        import traceback
        rec = {"key": obj.key, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    rec["job_time"] = time.perf_counter() - t0
    return kind, rec


def _pool(work, executor):
    """(kind, record) of every job as it finishes: on the executor (cosim/studies/executor.py: local
    processes or Dask), or in this process when there is none (or one job)."""
    if executor is None or len(work) <= 1:
        yield from map(_job, work)
        return
    for i, res in executor.imap_unordered(_job, work):
        if isinstance(res, BaseException):   # a worker lost: recorded as failed, the rest go on
            kind, obj = work[i][:2]
            res = kind, {"key": obj.key, "error": f"worker lost: {type(res).__name__}: {res}"}
        yield res


def reproduce(outdir, jobs: int = 2, cases=None, bounds=None, followup: bool = True, progress=None,
              executor=None) -> dict:
    """Run the experiments, write figures, results.json and report.md; return the results.

    executor: a cosim.studies.executor.Executor to run the jobs on; None: a local pool of `jobs`
    processes (jobs = 1: everything in this process)."""
    own = None
    if executor is None and jobs > 1:
        from cosim.studies.executor import make_executor
        executor = own = make_executor(jobs=jobs)
    try:
        return _reproduce(outdir, cases, bounds, followup, progress, executor)
    finally:
        if own is not None:
            own.close()


def planned_outputs(cases=None, bounds=None) -> dict:
    """{name in DIR: cosim.output Kind} of the files and folders a reproduction writes."""
    from cosim.output import FMU, FOLDER, MCAP, PNG, REPORT_MD, RESULTS_JSON
    from cosim.scenario import default_fmu_dir
    cases = X.figure_cases() if cases is None else cases
    bounds = X.bound_cases() + X.experimental_set_cases() if bounds is None else bounds
    planned = {"report.md": REPORT_MD, "results.json": RESULTS_JSON, "fmus": FOLDER,
               "mcap": FOLDER, "bound_vs_stiffness_T1.png": PNG, "bound_vs_stiffness_T2.png": PNG}
    planned.update((f"fmus/{f.name}", FMU) for f in default_fmu_dir().glob("*.fmu"))
    for c in cases:
        planned.update({f"{c.key}.png": PNG, f"mcap/{c.key}.mcap": MCAP})
    planned.update((f"mcap/{b.key}", FOLDER) for b in bounds)
    return planned


def check_outputs(outdir, cases=None, bounds=None) -> Path:
    """DIR checked by cosim.output's rule before any experiment runs (OutputError, exit 2)."""
    from cosim.output import check_dir
    return check_dir(outdir, planned_outputs(cases, bounds))


def _reproduce(outdir, cases, bounds, followup, progress, executor):
    from cosim.output import REPORT_MD, RESULTS_JSON, make_folder, write_text
    out = check_outputs(outdir, cases, bounds)
    make_folder(out)
    t0 = time.perf_counter()
    fmu_dir, guids = _snapshot_fmus(out)
    old_env = os.environ.get("RIFI_FMU_DIR")
    os.environ["RIFI_FMU_DIR"] = str(fmu_dir)  # the workers (spawned) inherit it
    try:
        cases = X.figure_cases() if cases is None else cases
        bounds = X.bound_cases() + X.experimental_set_cases() if bounds is None else bounds
        # longest first: bisections, the stiffest compliant ones first
        job = [str(out), str(fmu_dir)]
        # a stored row's recheck (two linearisations at a fine sub-step, ~10-20 s) goes first
        work = [("bound", b, *job) for b in sorted(bounds, key=lambda b: (not (b.stored or {}).get("recheck"),
                                                                            -(b.stiffness or 0.0)))]
        work.insert(2, ("curves", _theory_job(bounds), *job))     # after the two longest
        work += [("run", c, *job) for c in cases]
        results = {"runs": [], "bounds": []}
        for kind, rec in _pool(work, executor):
            _collect(kind, rec, results, progress)
        if followup:
            crossings = {key: k for key, sweep in sweeps(results["bounds"]).items()
                         if (k := crossing(sweep, PAPER[f"T{key[0]}_kappa"]["experiment"],
                                           results["theory_curves"].get(curve_key(*key)))) is not None}
            for kind, rec in _pool([("bound", b, *job) for b in X.followup_cases(crossings)], executor):
                _collect(kind, rec, results, progress)
        results["runs"].sort(key=lambda r: (r.get("figure") or 0, r["key"]))
        order = {b.key: i for i, b in enumerate(bounds)}
        results["bounds"].sort(key=lambda r: order.get(r["key"], len(order)))
        results["experimental_sets"] = X.experimental_sets()
        results["meta"] = {"wall_time": time.perf_counter() - t0,
                           "jobs": executor.describe() if executor is not None else "this process",
                           "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                           "criterion": vars(StabilityCriterion()), "paper": PAPER,
                           "fmu_guids": guids, "cpu_count": os.cpu_count()}
        _bound_figures(results, out)
        results = jsonable(results)
        results["findings"] = findings(results)
        write_text(out / "results.json", RESULTS_JSON, json.dumps(results, indent=1))
        write_text(out / "report.md", REPORT_MD, render_report(results))
        return results
    finally:
        if old_env is None:
            os.environ.pop("RIFI_FMU_DIR", None)
        else:
            os.environ["RIFI_FMU_DIR"] = old_env


def _snapshot_fmus(out: Path):
    """Copy the built FMUs to DIR/fmus/: every run of one reproduction uses the same binaries
    even if fmus/dist/ is rebuilt meanwhile. Returns (folder, {model: guid})."""
    from cosim.fmu.info import model_info
    from cosim.output import FMU, copy_file
    from cosim.scenario import default_fmu_dir
    dst = out / "fmus"
    guids = {}
    for f in sorted(default_fmu_dir().glob("*.fmu")):
        copy_file(f, dst / f.name, FMU)                      # cosim.output's rule: atomic
        guids[f.stem] = model_info(dst / f.name).guid
    return dst.resolve(), guids


def _collect(kind, rec, results, progress):
    if kind == "curves":
        results["theory_curves"], results["setup"] = rec.get("curves") or {}, rec.get("setup") or {}
        return
    results["runs" if kind == "run" else "bounds"].append(rec)
    if progress is not None:
        progress(kind, rec)


@dataclass(frozen=True)
class _TheoryJob:
    """The theory curves and the set-up's theory as one job: the sweep rows (as records) they
    are drawn for."""
    rows: tuple
    key: str = "theory_curves"


def _theory_job(bounds) -> _TheoryJob:
    return _TheoryJob(tuple({"key": b.key, "theorem": b.theorem, "form": b.form, "contact": b.contact,
                             "series": b.series, "stiffness": b.stiffness} for b in bounds))


def theory_curves(bounds) -> dict:
    """The single arm's kappa bound on 20 points a decade for each compliant sweep (the improved
    model, ~1 s a curve; cosim.reproduce.curves). The dual arm's model is the exact
    linearisation at ~10 s a bound: its curve would cost minutes, so it has the points only."""
    from cosim.reproduce.curves import stiffness_grid, theory_curve
    out = {}
    for (th, series), sweep in sweeps(bounds).items():
        if th == 1 and sweep:
            zeta = X.ZETA if series.startswith("zeta") else None
            ks = stiffness_grid(sweep[0]["stiffness"], sweep[-1]["stiffness"])
            out[curve_key(th, series)] = theory_curve(ks, zeta)
    return out


def _bound_figures(results, out: Path):
    """The bound against stiffness: simulated points and (single arm) the theory's fine curve,
    with the stiffnesses where the contact resonance meets the sampling frequency."""
    from cosim.reproduce.curves import resonance_stiffness
    from cosim.reproduce.figures import plot_bound_vs_stiffness
    curves = results.get("theory_curves") or {}
    for th, name in ((1, "single arm, compliant surface"), (2, "dual arm, compliant grasp (held rod)")):
        series, vlines = [], []
        for (t, label), sweep in sweeps(results["bounds"]).items():
            if t != th:
                continue
            curve = curves.get(curve_key(t, label))
            color = f"C{len(series) // 2}"
            if curve:
                series.append({"stiffness": curve["k"], "bound": curve["bound"], "style": "-", "color": color,
                               "label": f"theory, 20 points a decade, {label}"})
                vlines = [(resonance_stiffness(curve["m_n"], curve["h"], n), text) for n, text in
                          ((0.5, "f_c = 1/(2h)"), (1, "f_c = 1/h"), (2, "2/h"), (3, "3/h"))]
            ks = [b["stiffness"] for b in sweep]
            series.append({"stiffness": ks, "bound": [(b.get("simulated") or {}).get("bound") for b in sweep],
                           "label": f"simulated (FMUs), {label}", "style": "o" if curve else "o-",
                           "color": color})
        if not series:
            continue
        rigid = next((b for b in results["bounds"] if b["key"] == f"T{th}_kappa"), None)
        hl = []
        if rigid is not None and (rigid.get("theory") or {}).get("bound") is not None:
            hl.append((rigid["theory"]["bound"], "rigid theory (stability.py)", ":"))
        hl.append((PAPER[f"T{th}_kappa"]["experiment"], "paper experiment (quoted)", "-."))
        png = out / f"bound_vs_stiffness_T{th}.png"
        plot_bound_vs_stiffness(png, series, f"kappa bound vs stiffness: {name}", hlines=hl, vlines=vlines)
        results.setdefault("bound_figures", {})[f"T{th}"] = png.name


# --------------------------------------------------------------------------- command line


def configure(p: argparse.ArgumentParser):
    """Arguments of ``rifi reproduce`` (cosim.cli extension protocol)."""
    p.add_argument("-o", "--output", default="runs/reproduce", metavar="DIR",
                   help="output folder (default runs/reproduce)")
    from cosim.studies.executor import add_executor_options
    add_executor_options(p)      # --jobs N (default: the cores) | --dask ADDRESS
    p.add_argument("--quick", action="store_true",
                   help="the bounds table (no stiffness sweep) and Figs. 7, 13, 19 only, shortened runs")
    p.add_argument("--quiet", action="store_true")
    return p


def main(args) -> int:
    """``rifi reproduce``: 0 if every experiment ran, 1 if one failed (named on stderr), 2 on bad input."""
    from cosim.scenario import default_fmu_dir
    missing = [m for m in ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant", "CommsDelay")
               if not (default_fmu_dir() / f"{m}.fmu").is_file()]
    if missing:
        print(f"rifi reproduce: missing FMUs in {default_fmu_dir()}: {', '.join(missing)} (run `rifi build`)",
              file=sys.stderr)
        return 2

    def progress(kind, rec):
        if args.quiet:
            return
        if kind == "bound":
            sim = rec.get("simulated") or {}
            chk = (rec.get("theory") or {}).get("recheck")
            runs = ("stored" + ("" if chk is None else "; model " + ("found again" if chk.get("holds") else "NOT found again"))
                    if sim.get("stored") else f"{sim.get('n_runs', 0)} runs")
            msg = f"bound {rec['key']}: {fmt(sim.get('bound'))} ({runs})"
        else:
            msg = f"run {rec['key']}: {rec.get('status', 'error')}"
        why = no_bound(rec) if kind == "bound" else None
        if why:
            msg = f"bound {rec['key']}: no bound, as expected ({rec['simulated'].get('n_runs', 0)} runs): {why}"
        elif rec.get("error") or (rec.get("simulated") or {}).get("error"):
            msg += f" ERROR {rec.get('error') or rec['simulated']['error']}"
        print(f"[{rec.get('job_time', 0):6.1f} s] {msg}", file=sys.stderr)

    kw = {}
    if args.quick:
        kw = {"cases": [c for c in X.figure_cases(stop_time=0.6, motion_stop_time=2.2)
                        if c.key in ("fig07", "fig13", "fig19")],
              "bounds": X.bound_cases(compliant=False), "followup": False}
    check_outputs(args.output, kw.get("cases"), kw.get("bounds"))   # OutputError: exit 2
    from cosim.studies.executor import ExecutorError, executor_from_args
    try:
        ex = executor_from_args(args)
    except ExecutorError as e:
        print(f"rifi reproduce: {e}", file=sys.stderr)
        return 2
    with ex:
        res = reproduce(args.output, progress=progress, executor=ex, **kw)
    if not args.quiet:
        print(f"rifi reproduce: {Path(args.output) / 'report.md'} in {res['meta']['wall_time']:.1f} s", file=sys.stderr)
    bad = failures(res)
    if bad:
        print(f"rifi reproduce: {len(bad)} experiment(s) failed: "
              + "; ".join(f"{k} ({why})" for k, why in bad), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    _p = configure(argparse.ArgumentParser(prog="rifi reproduce"))
    sys.exit(main(_p.parse_args()))
