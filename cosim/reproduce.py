"""Every experiment of the paper's section V, from the built FMUs: ``rifi reproduce [-o DIR]``.

Writes DIR/report.md, one PNG per figure (Figs. 7-22, the motion runs again with a one-sample
CommsDelay between the controllers, the bound against stiffness), the MCAP of every run
(figure runs and every bisection probe) and DIR/results.json, the results the report's tables
are generated from.

Where the numbers come from
- Simulated numbers: co-simulations of the FMUs of fmus/dist/ (copied to DIR/fmus/ first, so that a
  rebuild during the reproduction cannot mix binaries) driven by cosim.master, judged by
  cosim.metrics (the stability criterion, step and tracking metrics). Bounds by the bisection of
  cosim.bound; each table row carries the command that reruns it.
- Theory columns: controllers.stability (through cosim.theory.predict for the rigid theorems)
  at the scenario's own configuration (the plant's initial q); the linearised compliant-contact
  prediction for the single arm (stability.compliant_kappa_bound). The theory is not the FMU path.
- The paper's own numbers appear only in PAPER below and are labelled "paper (quoted)".

Independent jobs (bisections, figure runs) run in a process pool of 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .bound import (DEFAULT_HORIZON, BoundError, BoundSpec, contact_flag, find_bound, force_error, is_dual,
                    jsonable, step_time, toml_value)
from .metrics import StabilityCriterion, case_metrics, step_timing

#: one line for `rifi --help`
HELP = "every experiment of the paper's section V: figures, bounds, report.md"

__all__ = ["PAPER", "Case", "BoundCase", "figure_cases", "bound_cases", "run_case", "run_bound",
           "reproduce", "render_report", "configure", "main"]

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

#: The paper's own numbers (section V), quoted: the only numbers of the report not computed here.
PAPER = {
    "T1_kappa": {"theory": 0.5, "experiment": 0.8},
    "T1_diagonal": {"theory": (36.0, 1.3), "experiment": (23.0, 0.8)},
    "T2_kappa": {"theory": 0.5, "experiment": 0.9},
    "T2_diagonal": {"theory": (18.0, 0.6), "experiment": (11.0, 0.4)},
    "tracking": {"position_mm": 1.0, "orientation_deg": 1.0, "force_band_pct": 20.0},
}

#: A diagonal-M ray (m1, m2) on which Theorem 2 has a finite bound at this project's dual-arm
#: configuration (along the paper's (18, 0.6) it has none: an eigenvalue of the loop gain has a
#: negative real part, stability.gain_bound returns inf).
ALT_RAY_T2 = (18.0, 2.0)
#: A longer probe horizon for the (18, 0.6) dual ray, whose unstable mode the step hardly excites.
LONG_HORIZON = 6.0

#: Stiffnesses of the compliant-contact / compliant-grasp sweep (N/m).
STIFFNESSES = (1e5, 1e6, 1e7, 1e8, 1e9)
#: Damping laws of the sweeps: the single-arm scenario's fixed contact damping, a constant
#: damping ratio ZETA on the tool's effective normal mass, the dual plant's default grasp damping.
SERIES_DEFAULT_C = "c = scenario default"
ZETA = 0.5
SERIES_GRASP = "held rod, grasp damping: plant default (damping ratio 0.2)"
#: After a compliant bisection, probe these multiples of the bound: stability need not be
#: monotone in kappa with a stiff, lightly damped unilateral contact.
VERIFY = (0.6, 0.8, 1.25, 2.0)


def normal_mass(scenario_path) -> float:
    """Effective mass of the tool along the surface normal at q0, 1 / (n^T J_v D^-1 J_v^T n) (kg):
    only used to turn a damping ratio into the contact damping c = 2 zeta sqrt(k m_n)."""
    from plant.puma560 import Puma560, pose_to_se3

    from .scenario import Scenario
    sc = Scenario.load(scenario_path)
    v = lambda ref: np.asarray(sc.value(ref), dtype=float)  # noqa: E731
    robot = Puma560(pedestal=bool(sc.value("plant.pedestal")), tool=pose_to_se3(v("plant.tool")),
                    base=pose_to_se3(v("plant.base")))
    q0 = v("plant.q0")
    Jv = robot.jacobian(q0)[:3]
    n = v("plant.surface_normal")
    n = n / np.linalg.norm(n)
    return float(1.0 / (n @ Jv @ np.linalg.solve(robot.inertia(q0), Jv.T) @ n))


# --------------------------------------------------------------------------- the experiments


@dataclass(frozen=True)
class Case:
    """One co-simulation run of a figure."""

    key: str
    figure: int | None
    title: str
    scenario: str  # file name in scenarios/
    overrides: dict
    kind: str  # "step" | "motion"
    group: str
    label: str
    stop_time: float | None = None  # None: the scenario's own

    def command(self, out: str | None = None) -> str:
        parts = ["rifi run", f"scenarios/{self.scenario}"]
        for k, v in self.overrides.items():
            parts += ["--set", f"{k}={toml_value(v)}"]
        if self.stop_time is not None:
            parts += ["--set", f"stop_time={self.stop_time:g}"]
        if out:
            parts += ["-o", out]
        return " ".join(parts)


@dataclass(frozen=True)
class BoundCase:
    """One bisection row: a theorem, an M form, a contact model."""

    key: str
    theorem: int
    form: str  # "kappa" | "diagonal"
    contact: str  # "rigid" | "compliant"
    stiffness: float | None
    spec: BoundSpec
    label: str
    paper: str | None  # key of PAPER
    expand: int = 0
    series: str = ""  # compliant sweeps: which damping law
    damping: float | None = None  # N s/m, when the series sets it
    verify: tuple = ()  # factors f: probe f * bound after the bisection (is it stable above?)
    long_check: tuple | None = None  # (factor, horizon): one long run above the bound


def _both(arms, values):
    return {f"{a}.{k}": v for a in arms for k, v in values.items()}


def figure_cases(stop_time: float | None = None, motion_stop_time: float | None = None) -> list[Case]:
    """Figs. 7-22 and the motion runs with a one-sample CommsDelay between the controllers."""
    cases = []
    one, two = ("arm1",), ("arm1", "arm2")
    # (figures, arms, scenario, M text for kappa, form, values): Figs. 7-18, section V-A/B
    steps = [((7, 8, 9), one, "single_arm_step.toml", "M = {:g} J^-T D_bar J^-1", "kappa",
              (0.9, 1.0, 2.0)),
             ((10, 11, 12), one, "single_arm_step.toml", None, "diagonal",
              ((23.0, 0.8), (36.0, 1.3), (50.0, 1.8))),
             ((13, 14, 15), two, "dual_arm_step.toml", "M_i = {:g} J_i^-T D_bar_i J_i^-1", "kappa",
              (0.9, 1.0, 2.0)),
             ((16, 17, 18), two, "dual_arm_step.toml", None, "diagonal",
              ((11.0, 0.4), (18.0, 0.6), (37.0, 1.3)))]
    for figs, arms, scenario, m_text, form, values in steps:
        who = "single-arm" if arms == one else "dual-arm"
        group = f"{'single' if arms == one else 'dual'}, {form}"
        for n, v in zip(figs, values):
            if form == "kappa":
                what, label = m_text.format(v), f"kappa = {v:g}"
                params = {"impedance_form": "kappa", "kappa": v}
            else:
                label = f"(m1, m2) = ({v[0]:g}, {v[1]:g})"
                what = label
                params = {"impedance_form": "diagonal", "m_trans": v[0], "m_rot": v[1]}
            cases.append(Case(f"fig{n:02d}", n, f"Fig. {n}: {who} step response, {what}", scenario,
                              _both(arms, params), "step", group, label, stop_time))
    motion = [(19, 8.0, 0.0), (20, 8.0, 20.0), (21, 30.0, 0.0), (22, 30.0, 20.0)]
    for delay in (False, True):
        for n, w, xi in motion:
            ov = {"plant.object_weight": w}
            ov.update(_both(two, {"impedance_form": "kappa", "kappa": 2.0,
                                  "xi": [xi, 0.0, 0.0, 0.0, 0.0, 0.0]}))
            key = f"fig{n:02d}" + ("_delay" if delay else "")
            title = (f"Fig. {n}: dual-arm motion, object {w:g} N, xi = {xi:g} N"
                     + (", one-sample CommsDelay between the controllers" if delay else ""))
            cases.append(Case(key, n, title,
                              "dual_arm_motion_delay.toml" if delay else "dual_arm_motion.toml",
                              ov, "motion", "motion, delayed link" if delay else "motion",
                              f"object {w:g} N, xi = {xi:g} N", motion_stop_time))
    return cases


def bound_cases(horizon: float = DEFAULT_HORIZON, rtol: float = 0.005, stiffnesses=STIFFNESSES,
                compliant: bool = True) -> list[BoundCase]:
    """The rows of the bounds tables (rigid) and of the stiffness sweep (compliant)."""
    single = str(SCENARIOS / "single_arm_step.toml")
    dual = str(SCENARIOS / "dual_arm_step.toml")
    weld = {"plant.contact_model": "weld"}
    clamped = {"plant.grasp_model": "rigid", "plant.object_constraint": "clamped"}
    kap1 = {"arm1.impedance_form": "kappa"}
    kap2 = {"arm1.impedance_form": "kappa", "arm2.impedance_form": "kappa"}
    dia1 = {"arm1.impedance_form": "diagonal"}
    dia2 = {"arm1.impedance_form": "diagonal", "arm2.impedance_form": "diagonal"}
    r1, r2 = PAPER["T1_diagonal"]["theory"], PAPER["T2_diagonal"]["theory"]
    out = [
        BoundCase("T1_kappa", 1, "kappa", "rigid", None,
                  BoundSpec(single, ("arm1.kappa",), 0.3, 1.2, overrides={**weld, **kap1},
                            horizon=horizon, rtol=rtol),
                  "Theorem 1, M = kappa J^-T D_bar J^-1, weld", "T1_kappa"),
        BoundCase("T1_diagonal", 1, "diagonal", "rigid", None,
                  BoundSpec(single, ("arm1.m_trans", "arm1.m_rot"), 0.5, 2.0, ray=r1,
                            overrides={**weld, **dia1}, horizon=horizon, rtol=rtol),
                  "Theorem 1, M = diag(m1 I3, m2 I3) along (36, 1.3), weld", "T1_diagonal"),
        BoundCase("T2_kappa", 2, "kappa", "rigid", None,
                  BoundSpec(dual, ("arm1.kappa", "arm2.kappa"), 0.3, 1.2, overrides={**clamped, **kap2},
                            horizon=horizon, rtol=rtol),
                  "Theorem 2, M_i = kappa J_i^-T D_bar_i J_i^-1, rigid grasp, clamped rod", "T2_kappa"),
        BoundCase("T2_diagonal", 2, "diagonal", "rigid", None,
                  BoundSpec(dual, ("arm1.m_trans", "arm1.m_rot", "arm2.m_trans", "arm2.m_rot"), 0.5, 2.0,
                            ray=r2 + r2, overrides={**clamped, **dia2}, horizon=horizon, rtol=rtol),
                  "Theorem 2, M_i = diag(m1 I3, m2 I3) along (18, 0.6), rigid grasp, clamped rod",
                  "T2_diagonal", expand=3, long_check=(1.25, LONG_HORIZON)),
        BoundCase("T2_diagonal_alt", 2, "diagonal", "rigid", None,
                  BoundSpec(dual, ("arm1.m_trans", "arm1.m_rot", "arm2.m_trans", "arm2.m_rot"), 0.5, 3.0,
                            ray=ALT_RAY_T2 + ALT_RAY_T2, overrides={**clamped, **dia2}, horizon=horizon, rtol=rtol),
                  f"Theorem 2, M_i = diag(m1 I3, m2 I3) along ({ALT_RAY_T2[0]:g}, {ALT_RAY_T2[1]:g}), "
                  "rigid grasp, clamped rod (a ray with a finite bound at this configuration)", None),
        BoundCase("T2_kappa_free", 2, "kappa", "rigid", None,
                  BoundSpec(dual, ("arm1.kappa", "arm2.kappa"), 0.2, 1.2,
                            overrides={"plant.grasp_model": "rigid", "plant.object_constraint": "free", **kap2},
                            horizon=horizon, rtol=rtol),
                  "Theorem 2 set-up with the rod held, not clamped (free object, rigid grasp: the experiment's "
                  "set-up; Theorem 2 does not cover it)", None, expand=2),
        BoundCase("T1_kappa_delay", 1, "kappa", "rigid", None,
                  BoundSpec(str(SCENARIOS / "single_arm_step_delay.toml"), ("arm1.kappa",), 0.5, 2.0,
                            overrides={**weld, **kap1}, horizon=horizon, rtol=rtol),
                  "Theorem 1 with one extra sample of delay (CommsDelay on the sensor path), weld", None),
    ]
    if compliant:
        m_n = normal_mass(single)
        comp = {"plant.contact_model": "compliant", **kap1}
        for k in stiffnesses:
            for series, c in ((SERIES_DEFAULT_C, None), (f"zeta = {ZETA:g}", 2 * ZETA * math.sqrt(k * m_n))):
                ov = {**comp, "plant.contact_stiffness": k}
                if c is not None:
                    ov["plant.contact_damping"] = float(f"{c:.4g}")
                tag = "c650" if c is None else f"z{ZETA:g}"
                out.append(BoundCase(
                    f"T1_kappa_k{k:.0e}_{tag}", 1, "kappa", "compliant", k,
                    BoundSpec(single, ("arm1.kappa",), 0.4, 1.6, overrides=ov, horizon=horizon, rtol=4 * rtol),
                    f"Theorem 1 set-up, compliant surface k = {k:.0e} N/m, {series}", "T1_kappa", expand=3,
                    series=series, damping=ov.get("plant.contact_damping"), verify=VERIFY))
            out.append(BoundCase(
                f"T2_kappa_k{k:.0e}", 2, "kappa", "compliant", k,
                BoundSpec(dual, ("arm1.kappa", "arm2.kappa"), 0.4, 1.6,
                          overrides={"plant.grasp_model": "compliant", "plant.grasp_stiffness": k,
                                     "plant.object_constraint": "free", **kap2},
                          horizon=horizon, rtol=4 * rtol),
                f"Theorem 2 set-up, compliant grasp k = {k:.0e} N/m, held rod", "T2_kappa", expand=3,
                series=SERIES_GRASP, verify=VERIFY))
        out.append(BoundCase(
            "T2_kappa_k1e+06_clamped", 2, "kappa", "compliant_clamped", 1e6,
            BoundSpec(dual, ("arm1.kappa", "arm2.kappa"), 0.4, 1.6,
                      overrides={"plant.grasp_model": "compliant", "plant.grasp_stiffness": 1e6,
                                 "plant.object_constraint": "clamped", **kap2},
                      horizon=horizon, rtol=4 * rtol),
            "Theorem 2 set-up, compliant grasp k = 1e+06 N/m, CLAMPED rod", "T2_kappa", expand=2))
    return out


# --------------------------------------------------------------------------- theory


def _theory(scenario_path, overrides) -> dict:
    """cosim.theory.predict at the scenario's own configuration (rigid Theorems 1 and 2)."""
    from .scenario import Scenario
    from .theory import predict
    sc = Scenario.load(scenario_path).with_values(dict(overrides))
    return predict(sc)


def _compliant_prediction(spec: BoundSpec, k: float) -> dict:
    """Linearised single-arm contact loop (stability.compliant_kappa_bound) at the plant's q0."""
    from controllers import stability as st
    from plant.puma560 import COULOMB_V0, FrictionModel, Puma560, pose_to_se3

    from .scenario import Scenario
    sc = Scenario.load(spec.scenario).with_values(dict(spec.overrides))
    v = lambda ref: np.asarray(sc.value(ref), dtype=float)  # noqa: E731
    robot = Puma560(pedestal=bool(sc.value("plant.pedestal")), tool=pose_to_se3(v("plant.tool")),
                    base=pose_to_se3(v("plant.base")))
    q0 = v("plant.q0")
    J, D = robot.jacobian(q0), robot.inertia(q0)
    c = float(sc.value("plant.contact_damping"))
    L = st.cartesian_inertia(J, v("arm1.D_bar"))
    M2 = 2.0 * L  # kappa = 2
    b_r, k_r = float(sc.value("arm1.b_ratio")), float(sc.value("arm1.k_ratio"))
    # the plant's friction linearised at rest: viscous plus the slope of the smoothed Coulomb
    # term (mean of its two sides), valid for the small oscillations around the bound
    Fv = (FrictionModel().visc + FrictionModel().mid / COULOMB_V0
          if bool(sc.value("plant.friction")) else None)
    free = st.spectral_radius(st.contact_loop_matrix(J, D, v("arm1.D_bar"), M2, b_r * M2, k_r * M2, 0.0, 0.0,
                                                     sc.step_size, joint_damping=Fv))
    try:
        kb = st.compliant_kappa_bound(J, D, v("arm1.D_bar"), k, c, sc.step_size,
                                      b_ratio=float(sc.value("arm1.b_ratio")),
                                      k_ratio=float(sc.value("arm1.k_ratio")),
                                      normal=tuple(v("plant.surface_normal")), joint_damping=Fv)
    except Exception as e:  # noqa: BLE001 - a prediction that cannot be made is reported as such
        return {"kappa_bound": None, "damping": c, "note": f"{type(e).__name__}: {e}", "free_radius": free}
    return {"kappa_bound": kb if math.isfinite(kb) else None, "damping": c, "free_radius": free,
            "note": "" if math.isfinite(kb) else "no kappa stabilises the linearised loop"}


# --------------------------------------------------------------------------- jobs


def _signals(res, dual: bool) -> dict:
    """The arrays a figure and the metrics need, from a RunResult."""
    g = res.signals
    if dual:
        wrench, desired = g["arm1.xi_measured"], g["arm1.xi"]
    else:
        wrench = g["plant.wrench"]
        desired = g["arm1.wrench"] - g["arm1.force_error"]  # f_d = f - df (eq. 24)
    return {"t": res.time, "wrench": wrench, "desired": desired, "pe": g["arm1.position_error"],
            "oe": g["arm1.orientation_error"]}


def run_case(case: Case, outdir: str) -> dict:
    """Run one figure case through the master: MCAP, PNG, metrics (a plain dict)."""
    from .figures import plot_response
    from .master import run
    from .scenario import Scenario
    out = Path(outdir)
    sc = Scenario.load(SCENARIOS / case.scenario).with_values(dict(case.overrides))
    if case.stop_time is not None:
        sc = sc.with_values({"stop_time": case.stop_time})
    mcap = out / "mcap" / f"{case.key}.mcap"
    mcap.parent.mkdir(parents=True, exist_ok=True)
    res = run(sc, out=mcap, theory=_theory_or_none)
    dual = is_dual(sc)
    rec = {"key": case.key, "figure": case.figure, "title": case.title, "group": case.group,
           "label": case.label, "scenario": case.scenario, "overrides": case.overrides,
           "kind": case.kind, "status": res.status, "message": res.message, "t_end": res.t_end,
           "wall_time": res.wall_time, "mcap": str(mcap.relative_to(out)),
           "command": case.command(f"{case.key}.mcap")}
    s = _signals(res, dual)
    png = out / f"{case.key}.png"
    plot_response(png, s["t"], s["wrench"], s["pe"], s["oe"], case.title,
                  wrench_label="internal (object axes)" if dual else "end-point",
                  desired=s["desired"], t_step=step_time(sc) if case.kind == "step" else None)
    rec["png"] = png.name
    # the metrics glue (which signal, step time and direction, motion start) is
    # cosim.metrics.case_metrics / step_timing, shared with `rifi review`
    timing = step_timing(sc.resolved()["events"], sc.value("arm1.xi"))
    if case.kind == "step":
        rec.update(case_metrics(s["t"], {"wrench": s["wrench"], "force_error": force_error(res),
                                         "in_contact": contact_flag(res)},
                                "step", res.status, t_step=step_time(sc),
                                direction=timing["direction"]))
        th = _theory(SCENARIOS / case.scenario, case.overrides)
        rec["theory"] = {"spectral_radius": th.get("spectral_radius"), "stable": th.get("stable")}
    else:
        g = res.signals
        rec.update(case_metrics(s["t"], {"position_error": s["pe"], "orientation_error": s["oe"],
                                         "xi_measured": g["arm1.xi_measured"], "xi_desired": g["arm1.xi"],
                                         "object_pose": g["plant.object_pose"],
                                         "desired_pose": g["arm1.desired_pose"]},
                                "motion", res.status, t_from=timing["t_from"]))
    return jsonable(rec)


def _theory_or_none(sc):
    try:
        from .theory import predict
        return predict(sc)
    except Exception as e:  # noqa: BLE001 - the MCAP theory record must not stop a run
        return {"available": False, "reason": f"{type(e).__name__}: {e}"}


def run_bound(case: BoundCase, outdir: str) -> dict:
    """One bisection row: the simulated bound (every probe logged to MCAP) and the theory."""
    out = Path(outdir)
    rec = {"key": case.key, "theorem": case.theorem, "form": case.form, "contact": case.contact,
           "stiffness": case.stiffness, "label": case.label, "paper": case.paper,
           "scenario": Path(case.spec.scenario).name, "command": case.spec.command(),
           "ray": list(case.spec.ray) if case.spec.ray else None, "params": list(case.spec.params),
           "horizon": case.spec.horizon, "rtol": case.spec.rtol}
    t0 = time.perf_counter()
    rec["series"], rec["damping"] = case.series, case.damping
    from .scenario import Scenario
    sc0 = Scenario.load(case.spec.scenario)
    rec["stop_limits"] = sorted({st.limit for st in sc0.stops})
    rec["t_step"] = step_time(sc0)
    try:
        res = find_bound(case.spec, mcap_dir=out / "mcap" / case.key, expand=case.expand)
        rec["simulated"] = res.as_dict()
        rec["simulated"]["bound_values"] = case.spec.values(res.bound)
        if case.verify:
            from .bound import load_base, probe_run
            base = load_base(case.spec)
            rec["verify"] = []
            for f in case.verify:
                s = f * (res.hi if f >= 1 else res.lo)
                v, r = probe_run(base, case.spec, s, out=out / "mcap" / case.key / f"verify_x{f:g}_s{s:.6g}.mcap")
                rec["verify"].append({"factor": f, "value": s, "stable": v.stable, "reason": v.reason})
        if case.long_check:
            rec["long_check"] = _long_check(case, res.hi, out)
    except BoundError as e:
        rec["simulated"] = {"bound": None, "error": str(e),
                            "runs": [p.as_dict() for p in getattr(e, "runs", ())]}
        rec["simulated"]["n_runs"] = len(rec["simulated"]["runs"])
    rec["wall_time"] = time.perf_counter() - t0
    if case.contact == "rigid":
        ov = dict(case.spec.overrides)
        if case.spec.ray:
            ov.update(case.spec.values(1.0))  # the ray direction: theory's diagonal_bound scale
        th = _theory(case.spec.scenario, ov)
        rec["theory"] = {"bound": th["kappa_bound"] if case.form == "kappa" else th["diagonal_bound"]["scale"],
                         "extra_delay": th["extra_delay"],
                         "eigenvalues_at_ray": th.get("A11_eigenvalues") or th.get("Phi_eigenvalues")}
    elif case.theorem == 1 and case.form == "kappa":
        rec["theory"] = {"predicted": _compliant_prediction(case.spec, case.stiffness)}
    return jsonable(rec)


def _long_check(case: BoundCase, s_hi: float, out: Path) -> dict:
    """One run at factor * (stable end of the bracket) over a long horizon: does the force error
    that had decayed at the bisection's horizon stay small afterwards?"""
    from .bound import load_base, probe_run
    factor, horizon = case.long_check
    spec = replace(case.spec, horizon=horizon)
    s = factor * s_hi
    v, res = probe_run(load_base(spec), spec, s, out=out / "mcap" / case.key / f"long_x{factor:g}_s{s:.6g}.mcap")
    e = np.linalg.norm(force_error(res)[:, :3], axis=1)
    ts = step_time(res.scenario)
    t_b = ts + case.spec.horizon
    at = res.time <= t_b + 1e-9
    late = res.time > t_b + 1e-9
    rec = {"factor": factor, "value": s, "horizon": horizon, "status": res.status, "verdict": v.as_dict(),
           "t_bisection_end": t_b,
           "error_at_bisection_end": float(e[at][-1]) if at.any() else None,
           "late_peak": float(e[late].max()) if late.any() else None,
           "t_late_peak": float(res.time[late][np.argmax(e[late])]) if late.any() else None}
    return rec


def _job(args):
    kind, obj, outdir = args
    t0 = time.perf_counter()
    try:
        rec = run_case(obj, outdir) if kind == "run" else run_bound(obj, outdir)
    except Exception as e:  # noqa: BLE001 - one failed experiment is reported, the rest go on
        import traceback
        rec = {"key": obj.key, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
    rec["job_time"] = time.perf_counter() - t0
    return kind, rec


# --------------------------------------------------------------------------- the driver


def _crossing(ks, bounds, target):
    """Stiffness where the bound crosses target (log-linear interpolation); None if it does not."""
    pts = [(math.log10(k), b) for k, b in zip(ks, bounds) if b is not None and math.isfinite(b)]
    for (x0, b0), (x1, b1) in zip(pts, pts[1:]):
        if (b0 - target) * (b1 - target) <= 0 and b0 != b1:
            return 10 ** (x0 + (target - b0) * (x1 - x0) / (b1 - b0))
    return None


def reproduce(outdir, jobs: int = 2, cases=None, bounds=None, followup: bool = True,
              progress=None) -> dict:
    """Run the experiments, write figures, results.json and report.md; return the results."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    fmu_dir, guids = _snapshot_fmus(out)
    old_env = os.environ.get("RIFI_FMU_DIR")
    os.environ["RIFI_FMU_DIR"] = str(fmu_dir)  # the workers (spawned) inherit it
    try:
        return _reproduce(out, t0, jobs, cases, bounds, followup, progress, guids)
    finally:
        if old_env is None:
            os.environ.pop("RIFI_FMU_DIR", None)
        else:
            os.environ["RIFI_FMU_DIR"] = old_env


def _snapshot_fmus(out: Path):
    """Copy the built FMUs to DIR/fmus/: every run of one reproduction uses the same binaries
    even if fmus/dist/ is rebuilt meanwhile. Returns (folder, {model: guid})."""
    import shutil

    from .scenario import default_fmu_dir, model_info
    src = default_fmu_dir()
    dst = out / "fmus"
    dst.mkdir(parents=True, exist_ok=True)
    guids = {}
    for f in sorted(src.glob("*.fmu")):
        shutil.copy2(f, dst / f.name)
        guids[f.stem] = model_info(dst / f.name).guid
    return dst.resolve(), guids


def _reproduce(out, t0, jobs, cases, bounds, followup, progress, guids):
    cases = figure_cases() if cases is None else cases
    bounds = bound_cases() if bounds is None else bounds
    # longest first: bisections, the stiffest compliant ones first
    work = [("bound", b, str(out)) for b in sorted(bounds, key=lambda b: -(b.stiffness or 0.0))]
    work += [("run", c, str(out)) for c in cases]
    results = {"runs": [], "bounds": []}
    _pool(work, jobs, results, progress)
    if followup:
        extra = _followup_cases(results)
        _pool([("bound", b, str(out)) for b in extra], jobs, results, progress)
    results["runs"].sort(key=lambda r: (r.get("figure") or 0, r["key"]))
    order = {b.key: i for i, b in enumerate(bounds)}
    results["bounds"].sort(key=lambda r: order.get(r["key"], len(order)))
    results["meta"] = {"wall_time": time.perf_counter() - t0, "jobs": jobs,
                       "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                       "criterion": vars(StabilityCriterion()), "paper": PAPER,
                       "fmu_guids": guids, "cpu_count": os.cpu_count()}
    _bound_figures(results, out)
    results = jsonable(results)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "report.md").write_text(render_report(results))
    return results


def _pool(work, jobs, results, progress):
    if not work:
        return
    if jobs <= 1:
        it = map(_job, work)
        for kind, rec in it:
            _collect(kind, rec, results, progress)
        return
    import multiprocessing as mp
    with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as pool:
        for kind, rec in pool.map(_job, work):
            _collect(kind, rec, results, progress)


def _collect(kind, rec, results, progress):
    results["runs" if kind == "run" else "bounds"].append(rec)
    if progress is not None:
        progress(kind, rec)


def _sweeps(bounds) -> dict:
    """Compliant kappa sweeps: {(theorem, series): [records sorted by stiffness]}."""
    out = {}
    for b in bounds:
        if b.get("contact") == "compliant" and b.get("form") == "kappa":
            out.setdefault((b["theorem"], b.get("series", "")), []).append(b)
    return {k: sorted(v, key=lambda b: b["stiffness"]) for k, v in sorted(out.items())}


def _sweep_crossing(sweep, target):
    ks = [b["stiffness"] for b in sweep]
    bs = [(b.get("simulated") or {}).get("bound") for b in sweep]
    return _crossing(ks, bs, target)


def _followup_cases(results) -> list[BoundCase]:
    """Diagonal-M bisections at the stiffness that reproduces the paper's experimental kappa
    bound: does the same compliance also move the diagonal bound to the experiment's?"""
    extra = []
    m_n = None
    for (th, series), sweep in _sweeps(results["bounds"]).items():
        k_star = _sweep_crossing(sweep, PAPER[f"T{th}_kappa"]["experiment"])
        if k_star is None:
            continue
        k_star = float(f"{k_star:.3g}")
        ray = PAPER[f"T{th}_diagonal"]["theory"]
        if th == 1:
            ov = {"arm1.impedance_form": "diagonal", "plant.contact_model": "compliant",
                  "plant.contact_stiffness": k_star}
            c = None
            if series.startswith("zeta"):
                m_n = m_n or normal_mass(SCENARIOS / "single_arm_step.toml")
                c = float(f"{2 * ZETA * math.sqrt(k_star * m_n):.4g}")
                ov["plant.contact_damping"] = c
            spec = BoundSpec(str(SCENARIOS / "single_arm_step.toml"), ("arm1.m_trans", "arm1.m_rot"), 0.3, 2.0,
                             ray=ray, overrides=ov, rtol=0.02)
        else:
            c = None
            ov = {"arm1.impedance_form": "diagonal", "arm2.impedance_form": "diagonal",
                  "plant.grasp_model": "compliant", "plant.object_constraint": "free",
                  "plant.grasp_stiffness": k_star}
            spec = BoundSpec(str(SCENARIOS / "dual_arm_step.toml"),
                             ("arm1.m_trans", "arm1.m_rot", "arm2.m_trans", "arm2.m_rot"), 0.3, 2.0,
                             ray=ray + ray, overrides=ov, rtol=0.02)
        tag = "".join(ch for ch in series.split(":")[0] if ch.isalnum())
        extra.append(BoundCase(
            f"T{th}_diagonal_kstar_{tag}", th, "diagonal", "compliant_followup", k_star, spec,
            f"Theorem {th} set-up, diagonal M, compliant at k* = {k_star:.3g} N/m ({series})",
            f"T{th}_diagonal", expand=3, series=series, damping=c, verify=VERIFY))
    return extra


def _bound_figures(results, out: Path):
    from .figures import plot_bound_vs_stiffness
    for th, name in ((1, "single arm, compliant surface"), (2, "dual arm, compliant grasp (held rod)")):
        series = []
        for (t, label), sweep in _sweeps(results["bounds"]).items():
            if t != th:
                continue
            ks = [b["stiffness"] for b in sweep]
            series.append({"stiffness": ks, "bound": [(b.get("simulated") or {}).get("bound") for b in sweep],
                           "label": f"simulated, {label}", "style": "o-"})
            if th == 1:
                series.append({"stiffness": ks,
                               "bound": [b["theory"]["predicted"]["kappa_bound"] for b in sweep],
                               "label": f"linearised prediction, {label}", "style": "s--"})
        if not series:
            continue
        rigid = next((b for b in results["bounds"] if b["key"] == f"T{th}_kappa"), None)
        hl = []
        if rigid is not None and (rigid.get("theory") or {}).get("bound") is not None:
            hl.append((rigid["theory"]["bound"], "rigid theory (stability.py)", ":"))
        hl.append((PAPER[f"T{th}_kappa"]["experiment"], "paper experiment (quoted)", "-."))
        png = out / f"bound_vs_stiffness_T{th}.png"
        plot_bound_vs_stiffness(png, series, f"kappa bound vs stiffness: {name}", hlines=hl)
        results.setdefault("bound_figures", {})[f"T{th}"] = png.name


# --------------------------------------------------------------------------- the report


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


def bound_row(b) -> dict:
    """The cells of one bounds-table row, from a result record (used by the report and tests)."""
    sim = b.get("simulated") or {}
    theory_rec = b.get("theory") or {}
    th = theory_rec.get("bound")
    th_inf = "bound" in theory_rec and th is None  # jsonable() stores inf as None
    s = sim.get("bound")
    ray = b.get("ray")
    if th_inf:
        theory = "inf (no stabilising scale)"
    elif b["form"] == "kappa":
        theory = fmt(th)
    else:
        theory = f"s = {fmt(th)}: {_pair(th, ray)}"
    if s is None:
        simulated = "none found" + (f" ({sim['error']})" if sim.get("error") else "")
    elif b["form"] == "kappa":
        simulated = fmt(s)
    else:
        simulated = f"s = {fmt(s)}: {_pair(s, ray)}"
    rel = (s - th) / th if (s is not None and th) else None
    if rel is not None:
        agree = abs(rel) <= 0.02
    elif th_inf:
        agree = s is None
    else:
        agree = None
    return {"theory": theory, "simulated": simulated, "rel": fmt(100 * rel, 3) if rel is not None else "n/a",
            "agree": agree,
            "bracket": (f"[{fmt(sim['bracket'][0])}, {fmt(sim['bracket'][1])}]" if sim.get("bracket") else "n/a"),
            "runs": str(sim.get("n_runs", "n/a"))}


def render_report(results: dict) -> str:
    """report.md from the results (every number formatted from a result record)."""
    meta = results.get("meta", {})
    L = []
    w = L.append
    w("# Reproduction of section V: robust internal-force impedance control of two PUMA 560 arms\n")
    w(f"Generated by `rifi reproduce` on {meta.get('date', '?')} in {fmt(meta.get('wall_time'), 4)} s "
      f"of wall time with a process pool of {meta.get('jobs', '?')}. Every simulated number below comes from "
      "the FMUs built in `fmus/dist/` (copied to `fmus/` of this folder at the start, so that every run uses the "
      "same binaries; GUIDs: " + ", ".join(f"{k} `{v}`" for k, v in sorted((meta.get("fmu_guids") or {}).items()))
      + ") driven by the co-simulation master (`cosim/master.py`); theory columns come from "
      "`controllers/stability.py` at each scenario's own configuration (the plant's initial q); numbers marked "
      "**paper (quoted)** are the paper's. `results.json` holds every record the tables are generated from, and "
      "`mcap/` the MCAP log of every run, bisection probes included.\n")
    crit = meta.get("criterion", {})
    w("## Stability criterion (\"the force error decays\")\n")
    w("Defined in `cosim/metrics.py`. e_k is the force error (single arm: f - f_d, end point, world axes; "
      "dual arm: the internal wrench in object axes minus xi), moments divided by a lever of "
      f"{fmt(crit.get('moment_length'))} m; e_inf is its mean over the last {fmt(crit.get('window'))} s. "
      f"A_first, A_prev and A_last are the largest ||e_k - e_inf|| over the first {fmt(crit.get('window'))} s "
      "after the step, the window before the last and the last window. A run is **stable** iff it completed (no "
      "divergence stop of the scenario, no NaN, no FMU error) and (a) it decayed: "
      f"A_last <= {fmt(crit.get('ratio'))} A_first + {fmt(crit.get('floor'))} N; (b) it is not growing at the end: "
      f"A_last <= {fmt(crit.get('growth'))} A_prev, or A_last <= {fmt(crit.get('settled'))} A_first (settled); "
      "(c) single arm: the tip is in contact with the surface throughout the last window. A steady offset of the "
      "error (K dx with compliance) is allowed. Bound probes simulate "
      f"{fmt(DEFAULT_HORIZON)} s after the step unless a row's command says `--horizon`; the bisection stops "
      "when the bracket is narrower than rtol (0.005 for the rigid rows, 0.02 for the compliant ones) times its "
      "midpoint, and the bound is the midpoint.\n")
    _bounds_section(results, w)
    _compliant_section(results, w)
    _oscillation_section(results, w)
    _tracking_section(results, w)
    _figures_section(results, w)
    _deviations_section(results, w)
    return "\n".join(L) + "\n"


def _bounds_section(results, w):
    rows = [b for b in results["bounds"] if b.get("contact") == "rigid"]
    w("## Bounds: Theorems 1 and 2 (rigid weld / rigid grasp of a clamped rod)\n")
    w("Scenarios `scenarios/single_arm_step.toml` (weld) and `scenarios/dual_arm_step.toml` (rigid grasp, "
      "clamped rod). Kappa form: the bound is kappa*. Diagonal form: the bound is the scale s* along the ray "
      "(m1, m2) of the paper's theoretical bound, i.e. (s* m1, s* m2). *agree* = |simulated - theory| <= 2 % "
      "of theory.\n")
    w("| row | theory (stability.py) | simulated (FMUs, bisection) | diff % | agree | final bracket | runs "
      "| paper theory (quoted) | paper experiment (quoted) |")
    w("|---|---|---|---|---|---|---|---|---|")
    for b in rows:
        c = bound_row(b)
        p = PAPER.get(b.get("paper") or "", {})
        w(f"| {b['label']} | {c['theory']} | {c['simulated']} | {c['rel']} | {fmt(c['agree'])} | {c['bracket']} "
          f"| {c['runs']} | {_quoted(p.get('theory'))} | {_quoted(p.get('experiment'))} |")
    w("\nRerun one row:\n")
    for b in rows:
        w(f"- {b['label']}: `{b['command']}`")
    errs = [b for b in rows if (b.get("simulated") or {}).get("error") or b.get("error")]
    for b in errs:
        w(f"- **{b['key']} failed**: {(b.get('simulated') or {}).get('error') or b.get('error')}")
    w("")


def _pre_step_stops(b) -> int:
    """Probes of a bisection stopped (diverged) before the step: the start-up transient."""
    ts = b.get("t_step", 0.0)
    return sum(1 for p in (b.get("simulated") or {}).get("runs", [])
               if p.get("status") not in (None, "completed") and (p.get("t_end") or 0.0) < ts - 1e-9)


def _verify_cell(b) -> str:
    ver = b.get("verify") or []
    if not ver:
        return "n/a"
    return " / ".join(f"{fmt(v['factor'], 3)}x: {'stable' if v['stable'] else 'unstable'}" for v in ver)


def _compliant_section(results, w):
    sweeps = _sweeps(results["bounds"])
    if not sweeps:
        return
    w("## Bound against contact / grasp stiffness (compliant models)\n")
    w("Single arm: `scenarios/single_arm_step.toml` with `plant.contact_model = \"compliant\"` (unilateral "
      "spring-damper surface; two damping laws: the scenario's fixed contact damping, and a constant damping ratio on "
      "the tool's effective normal mass). Dual arm: `scenarios/dual_arm_step.toml` with `plant.grasp_model = "
      "\"compliant\"` (the plant's default grasp damping) and the rod held (free), as in the experiment: with "
      "the rod clamped and the grasp compliant the arms drift apart from t = 0 (see the deviations). The linearised prediction is "
      "`stability.compliant_kappa_bound` (exact sampled linearisation of the single-arm contact loop with the "
      "time-delay estimator, the plant's joint friction linearised at rest); n/a = no kappa stabilises the linearised loop. A simulated "
      "n/a means no bound in the (widened) bracket. *Around the bound*: the verdicts at multiples of the final "
      "bracket's ends (f < 1: of the unstable end, f > 1: of the stable end), since stability need not be monotone in "
      "kappa with a stiff contact. A run whose contact force exceeds the scenario's divergence stop ("
      + ", ".join(f"{fmt(x)} N" for x in sorted({x for b in results["bounds"] for x in b.get("stop_limits", [])}))
      + ", `[[stop]]` of the scenario file) counts as unstable, also when that happens before the step (column "
      "*pre-step stops*: probes stopped by the start-up transient).\n")
    for (th, series), sweep in sweeps.items():
        who = "single arm" if th == 1 else "dual arm"
        w(f"**{who}, {series}**\n")
        if th == 1:
            w("| stiffness (N/m) | damping c (N s/m) | simulated kappa* | around the bound | linearised prediction "
              "| runs | pre-step stops |")
            w("|---|---|---|---|---|---|---|")
        else:
            w("| stiffness (N/m) | simulated kappa* | around the bound | runs | pre-step stops |")
            w("|---|---|---|---|---|")
        for b in sweep:
            sim = b.get("simulated") or {}
            if th == 1:
                pred = b["theory"]["predicted"]
                w(f"| {fmt(b['stiffness'], 3)} | {fmt(pred.get('damping'))} | {fmt(sim.get('bound'))} "
                  f"| {_verify_cell(b)} | {fmt(pred.get('kappa_bound'))} | {sim.get('n_runs', 0)} "
                  f"| {_pre_step_stops(b)} |")
            else:
                w(f"| {fmt(b['stiffness'], 3)} | {fmt(sim.get('bound'))} | {_verify_cell(b)} | {sim.get('n_runs', 0)} "
                  f"| {_pre_step_stops(b)} |")
        w("")
    w("Rerun one row:\n")
    for sweep in sweeps.values():
        for b in sweep:
            note = (b.get("simulated") or {}).get("error")
            w(f"- {b['label']}: `{b['command']}`" + (f" (bisection: {note})" if note else ""))
    for key, fig in sorted((results.get("bound_figures") or {}).items()):
        w(f"\n![bound vs stiffness {key}]({fig})")
    w("")
    w("### Which (k, c) reproduce the paper's experimental bounds, and does compliance alone explain the gap?\n")
    for (th, series), sweep in sweeps.items():
        target = PAPER[f"T{th}_kappa"]["experiment"]
        k_star = _sweep_crossing(sweep, target)
        who = "single arm" if th == 1 else "dual arm"
        ks_ = [b["stiffness"] for b in sweep]
        if k_star is None:
            w(f"- {who}, {series}: the simulated kappa* does not cross the paper's experimental {fmt(target, 3)} "
              f"(quoted) between {fmt(ks_[0], 3)} and {fmt(ks_[-1], 3)} N/m.")
            continue
        w(f"- {who}, {series}: kappa* = {fmt(target, 3)} (paper experiment, quoted) is first crossed at k = "
          f"{fmt(k_star, 3)} N/m (log-linear interpolation between the sweep's stiffnesses).")
        fol = next((b for b in results["bounds"] if b.get("contact") == "compliant_followup"
                    and b["theorem"] == th and b.get("series") == series), None)
        if fol is not None:
            sim = fol.get("simulated") or {}
            p = PAPER[f"T{th}_diagonal"]
            damp = f", c = {fmt(fol['damping'])} N s/m" if fol.get("damping") else ""
            w(f"  At k = {fmt(fol['stiffness'], 3)} N/m{damp} the diagonal-M bound along ({fmt(p['theory'][0], 3)}, "
              f"{fmt(p['theory'][1], 3)}) is s* = {fmt(sim.get('bound'))}: {_pair(sim.get('bound'), fol.get('ray'))} "
              f"(around the bound: {_verify_cell(fol)}), against the experiment's {_quoted(p['experiment'])} and the "
              f"theory's {_quoted(p['theory'])} (both quoted). Rerun: `{fol['command']}`.")
    w("")


def _oscillation_section(results, w):
    steps = [r for r in results["runs"] if r.get("kind") == "step"]
    if not steps:
        return
    w("## Oscillation: overshoot, settling time and decay ratio (Figs. 7-18)\n")
    w("The response is the measured force along the commanded step (single arm: end-point force; dual arm: internal "
      "force in object axes). Overshoot in % of the step; settling time to the 5 % band, from the step; decay ratio = "
      "geometric mean of the ratios of successive half-cycle peaks (`cosim/metrics.py`; 0 = no oscillation). The "
      "rigid theory's spectral radius (stability.py, this configuration) is what the decay ratio of a pure sampled "
      "mode equals. Scenario defaults: weld (single) and rigid grasp of a clamped rod (dual).\n")
    w("| figure | set-up | case | overshoot % | settling time (s) | decay ratio | theory spectral radius "
      "| stable (criterion) | run status |")
    w("|---|---|---|---|---|---|---|---|---|")
    for r in steps:
        m = r.get("step") or {}
        th = r.get("theory") or {}
        stab = (r.get("stability") or {}).get("stable")
        w(f"| {r['figure']} | {r['group']} | {r['label']} | {fmt(100 * m['overshoot'], 3) if m.get('overshoot') is not None else 'n/a'} "
          f"| {fmt(m.get('settling_time'), 3)} | {fmt(m.get('decay_ratio'), 3)} | {fmt(th.get('spectral_radius'), 3)} "
          f"| {fmt(stab)} | {r.get('status', r.get('error', '?'))} |")
    groups = {}
    for r in steps:
        groups.setdefault(r["group"], []).append(r)
    w("")
    for g, rs in groups.items():
        w(f"- {g}: overshoot " + ", ".join(
            f"{r['label']}: {fmt(100 * r['step']['overshoot'], 3) + ' %' if (r.get('step') or {}).get('overshoot') is not None else r.get('status', '?')}"
            for r in rs) + ".")
    w("\n*stable (criterion)* is judged over the figure run's own length after the step (shorter than a bound probe's "
      "horizon): a spectral radius close to 1 decays too slowly to pass within it.")
    w("\nRerun one row: e.g. " + ", ".join(f"`{r['command']}`" for r in steps[:1]) + "; every row's command is in "
      "`results.json` (`runs[].command`) and under its figure below.\n")


def _tracking_section(results, w):
    mot = [r for r in results["runs"] if r.get("kind") == "motion"]
    if not mot:
        return
    c = PAPER["tracking"]
    w("## Tracking (Figs. 19-22): pose (41) -> (42) in 2 s, M_i = 2 J_i^-T D_bar_i J_i^-1\n")
    w(f"Scenario `scenarios/dual_arm_motion.toml` (held rod, rigid grasp), and `scenarios/dual_arm_motion_delay.toml` "
      f"(one-sample CommsDelay on the link between the controllers). The 30 N runs use the same controller "
      f"parameters as the 8 N runs (only `plant.object_weight` changes). Errors from the motion start on; position "
      f"and orientation errors as arm 1's controller measures them (what the paper plots), and the plant's true object "
      f"pose against the trajectory. The force band is the internal-force error (forces, object axes) relative to the "
      f"set-point |xi|, or to 20 N when xi = 0. Paper claims (quoted): position < {fmt(c['position_mm'])} mm, "
      f"orientation < {fmt(c['orientation_deg'])} deg, internal force within +-{fmt(c['force_band_pct'])} %.\n")
    w("| figure | link | case | max position error (mm) | max orientation error (deg) | true object: position (mm) "
      "| true object: orientation (deg) | force band % | force band (N) | claims met (pos / ori / force) | run status |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in mot:
        t = r.get("tracking") or {}
        if not t:
            w(f"| {r.get('figure')} | | {r.get('label', r['key'])} | n/a | n/a | n/a | n/a | n/a | n/a | n/a "
              f"| {r.get('status', r.get('error'))} |")
            continue
        mc = t["meets_claims"]
        w(f"| {r['figure']} | {'1-sample delay' if 'delay' in r['key'] else 'direct'} | {r['label']} "
          f"| {fmt(1e3 * t['max_position_error'], 3)} | {fmt(math.degrees(t['max_orientation_error']), 3)} "
          f"| {fmt(1e3 * t['true_max_position_error'], 3)} | {fmt(math.degrees(t['true_max_orientation_error']), 3)} "
          f"| [{fmt(100 * t['force_band'][0], 3)}, {fmt(100 * t['force_band'][1], 3)}] "
          f"| [{fmt(t['force_band_newton'][0], 3)}, {fmt(t['force_band_newton'][1], 3)}] "
          f"| {fmt(mc['position'])} / {fmt(mc['orientation'])} / {fmt(mc['force'])} | {r['status']} |")
    w("\nRerun one row: " + ", ".join(f"`{r['command']}`" for r in mot[:2]) + " (all in `results.json`).\n")


def _figures_section(results, w):
    w("## Figures\n")
    for r in results["runs"]:
        if r.get("png"):
            w(f"### {r['title']}\n")
            w(f"![{r['key']}]({r['png']})\n")
            w(f"`{r['command']}` (log: `{r['mcap']}`; status {r['status']})\n")
        elif r.get("error"):
            w(f"### {r['key']}: FAILED\n\n{r['error']}\n")


def _eig_text(eigs):
    out = []
    for re_, im in eigs or ():
        out.append(fmt(re_, 4) if abs(im) < 1e-12 else f"{fmt(re_, 4)}{'+' if im >= 0 else '-'}{fmt(abs(im), 3)}j")
    return ", ".join(out)


def _deviations_section(results, w):
    w("## Deviations from the paper, and what the runs show\n")
    bounds = {b["key"]: b for b in results["bounds"]}
    for key in ("T1_kappa", "T1_diagonal", "T2_kappa"):
        b = bounds.get(key)
        if b is None:
            continue
        c = bound_row(b)
        p = PAPER[key]
        w(f"- {b['label']}: the simulated rigid bound ({c['simulated']}) is the rigid theory's ({c['theory']}, "
          f"{c['rel']} % apart), not the paper's experiment ({_quoted(p['experiment'])}, quoted): the simulation has "
          "the rigid weld / rigid grasp the theorem assumes; the experiment had a real surface or rod and arms with "
          "flexible joints and noncollocated sensors, which the rigid-body PUMA model leaves out.")
    d = bounds.get("T2_diagonal")
    if d is not None and (d.get("theory") or {}).get("bound") is not None:
        c = bound_row(d)
        w(f"- {d['label']}: the simulated rigid bound ({c['simulated']}) is the rigid theory's ({c['theory']}, "
          f"{c['rel']} % apart) at this project's configuration (plant/layout.py), not the paper's theory "
          f"({_quoted(PAPER['T2_diagonal']['theory'])}, quoted, for the paper's own arm placement, which it does not "
          f"give) nor its experiment ({_quoted(PAPER['T2_diagonal']['experiment'])}, quoted).")
    elif d is not None:
        th = d.get("theory") or {}
        s2 = (d.get("simulated") or {}).get("bound")
        lc = d.get("long_check") or {}
        w(f"- Theorem 2 along the paper's ray (18, 0.6) (quoted): at this project's dual-arm configuration "
          f"(plant/layout.py) the theory has **no** stabilising scale: the eigenvalues of A11 (eq. 37) at the ray are "
          f"{_eig_text(th.get('eigenvalues_at_ray'))}; one loop-gain eigenvalue has a negative real part, so its "
          "eigenvalue of A11 stays above 1 for every scale (stability.gain_bound returns inf). The paper's (18, 0.6) "
          "belongs to its own arm placement, which the paper does not give. The bisection still finds a boundary, "
          f"s = {fmt(s2)} with its {fmt(d.get('horizon'))} s horizon, because the unstable mode (object z) is hardly "
          "excited by the x step and grows from round-off, the slower the larger s."
          + (f" A {fmt(lc.get('horizon'))} s run at s = {fmt(lc.get('value'))} ({fmt(lc.get('factor'))} x the stable "
             f"end) shows it: the force error is {fmt(lc.get('error_at_bisection_end'), 3)} N at "
             f"t = {fmt(lc.get('t_bisection_end'), 3)} s and then grows to {fmt(lc.get('late_peak'), 3)} N at "
             f"t = {fmt(lc.get('t_late_peak'), 3)} s." if lc else "")
          + " So the simulated 'bound' on this ray is an artefact of the finite horizon and the theory's 'no bound' "
          "stands; along (18, 2), where the theory has a finite bound, simulation and theory agree within "
          f"{bound_row(bounds['T2_diagonal_alt'])['rel'] if 'T2_diagonal_alt' in bounds else 'n/a'} %.")
    cc = bounds.get("T2_kappa_k1e+06_clamped")
    if cc is not None:
        runs = (cc.get("simulated") or {}).get("runs", [])
        stops = [p for p in runs if p.get("status") not in (None, "completed")]
        w(f"- Clamped rod with a compliant grasp (k = 1e6 N/m): {len(stops)} of {len(runs)} probes hit the divergence "
          "stop, at t = " + ", ".join(f"{fmt(p['t_end'], 3)} s (kappa {fmt(p['value'], 3)})" for p in stops[:6])
          + ": the arms drift apart from the start, before the step, the slower the larger kappa (the net force, "
          "Theorem 2's unreachable part, is not held by anything once the grasp is compliant and the rod cannot move). "
          "The compliant sweep therefore holds the rod free, as the experiment did. Rerun: `" + cc["command"] + "`.")
    f = bounds.get("T2_kappa_free")
    if f is not None:
        w(f"- With the rod held instead of clamped (the experiment's set-up), the simulated kappa bound is "
          f"{bound_row(f)['simulated']} against {bound_row(bounds['T2_kappa'])['simulated'] if 'T2_kappa' in bounds else 'n/a'} "
          "clamped: Theorem 2 is stated for the constrained system only.")
    steps = {r["key"]: r for r in results["runs"] if r.get("kind") == "step"}
    f7 = steps.get("fig07")
    if f7 is not None:
        st = (f7.get("stability") or {}).get("stable")
        w(f"- Fig. 7 (kappa = 0.9, single arm) was stable in the experiment although the experimental bound was "
          f"about 0.8 (quoted). With the rigid weld the theory's bound is "
          f"{fmt((bounds.get('T1_kappa') or {}).get('theory', {}).get('bound'))}, so 0.9 is inside the stable range "
          f"(eigenvalue 1 - 1/0.9 of eq. 28); the simulated run is {'stable' if st else 'not stable'} and decays by "
          f"{fmt((f7.get('step') or {}).get('decay_ratio'), 3)} per sample. A near-limit-cycle at 0.9 needs the "
          "compliant surface (below).")
    f13 = steps.get("fig13")
    if f13 is not None:
        st = (f13.get("stability") or {}).get("stable")
        w(f"- Fig. 13 (kappa = 0.9, dual arm): the experiment put the boundary at about 0.9 (quoted); the rigid "
          f"clamped model is {'stable' if st else 'not stable'} there.")
    peaks = [(r["key"], r.get("pre_step_peak_force")) for r in steps.values()
             if r.get("status") == "completed"            # a diverging run's peak is not a start-up
             and (r.get("pre_step_peak_force") or 0.0) > 1.0]   # N: more than rounding
    if peaks:
        k, v = max(peaks, key=lambda x: x[1])
        w(f"- Start-up transient: before the step, with zero force commanded, the runs show a force transient at the "
          f"first samples (up to {fmt(v, 3)} N in {k}). It comes from "
          "the controller's first samples (the time-delay estimate has no history yet; see arm*.tde_start) and "
          "the plant starting at tau = g(q0); it has died out before the step at t = 0.1 s in the rigid runs, but on a compliant surface it can "
          "make the tip bounce before the step.")
    comp1 = [b for b in results["bounds"] if b.get("contact") == "compliant" and b["theorem"] == 1
             and (b.get("theory") or {}).get("predicted")]
    if comp1:
        fr = comp1[0]["theory"]["predicted"].get("free_radius")
        n_na = sum(1 for b in comp1 if b["theory"]["predicted"].get("kappa_bound") is None)
        if n_na:
            w(f"- Linearised contact prediction: {n_na} of {len(comp1)} rows are n/a (no kappa stabilises "
              f"the linearised loop); with no contact its spectral radius at kappa = 2 is {fmt(fr, 4)}.")
    sweeps = _sweeps(results["bounds"])
    for (th, series), sweep in sweeps.items():
        bs = [(b.get("simulated") or {}).get("bound") for b in sweep]
        found = [x for x in bs if x is not None]
        if not found:
            continue
        rigid = (bounds.get(f"T{th}_kappa") or {}).get("theory", {}).get("bound")
        nonmono = [b["key"] for b in sweep if any(v["factor"] < 1 and v["stable"] for v in b.get("verify") or [])]
        w(f"- Compliance ({'single arm' if th == 1 else 'dual arm'}, {series}): the simulated kappa bound ranges over "
          f"[{fmt(min(found), 3)}, {fmt(max(found), 3)}] for k = {fmt(sweep[0]['stiffness'], 3)} .. "
          f"{fmt(sweep[-1]['stiffness'], 3)} N/m, against {fmt(rigid, 3)} for the rigid model, and is not monotone in k."
          + (f" Below the bound, stable values also exist ({', '.join(nonmono)}): with a stiff unilateral contact "
             "the stable set in kappa is not an interval." if nonmono else ""))
        fol = next((b for b in results["bounds"] if b.get("contact") == "compliant_followup"
                    and b["theorem"] == th and b.get("series") == series), None)
        if fol is not None and (fol.get("simulated") or {}).get("bound") is not None:
            sd = fol["simulated"]["bound"]
            p = PAPER[f"T{th}_diagonal"]
            s_exp = p["experiment"][0] / p["theory"][0]  # the experiment relative to the paper's theory
            rd = (bounds.get(f"T{th}_diagonal") or {}).get("theory", {}).get("bound")
            if rd is None:
                w(f"  At that stiffness the diagonal bound is s* = {fmt(sd, 3)} ({_pair(sd, p['theory'])}); the rigid "
                  "theory has no finite bound on this ray here, so no ratio can be formed.")
            else:
                r_sim = sd / rd  # the simulation relative to the rigid theory at this configuration
                same = (r_sim < 1.0) == (s_exp < 1.0)
                close = same and abs(r_sim / s_exp - 1.0) < 0.25
                w(f"  At that stiffness the diagonal bound is s* = {fmt(sd, 3)} along the ray ({_pair(sd, p['theory'])}), "
                  f"{fmt(r_sim, 3)} times the rigid theory's s = {fmt(rd, 3)} at this configuration; the experiment's "
                  f"{_quoted(p['experiment'])} is {fmt(s_exp, 3)} times the paper's theory {_quoted(p['theory'])} "
                  "(quoted numbers). "
                  + ("Compliance moves the diagonal bound the same way as in the experiment, and by about as much"
                     if close else "Compliance moves the diagonal bound the same way as in the experiment, but by "
                     "a different amount" if same else "Compliance moves the diagonal bound the opposite way to the "
                     "experiment")
                  + f" (kappa bound raised by {fmt(PAPER[f'T{th}_kappa']['experiment'] / rigid, 3) if rigid else 'n/a'} "
                  "at the same (k, c), by construction): compliance alone "
                  + ("can reproduce both experimental bounds with one (k, c)." if close else
                     "does not reproduce both experimental bounds with one (k, c)."))
    mot = [r for r in results["runs"] if r.get("kind") == "motion" and r.get("tracking")]
    bad = [r for r in mot if not all(r["tracking"]["meets_claims"].values())]
    if mot:
        w(f"- Tracking: {len(mot) - len(bad)} of {len(mot)} motion runs meet all three claims of section V-C."
          + ("" if not bad else " Not met: " + "; ".join(
              f"{r['key']} ({', '.join(k for k, v in r['tracking']['meets_claims'].items() if not v)})" for r in bad)
             + "."))
    w("- The internal-force band for xi = 0 is given relative to 20 N (the paper's other set-point), since +-20 % "
      "of zero is empty; the paper does not say what its band refers to in the xi = 0 runs. The band is measured from "
      "the motion start (t = 0.1 s): with xi = 20 N the set-point is applied from t = 0.")
    w("- Bisection probes are plain reruns from t = 0 (the master has no FMU state save/restore); the bound is the "
      "midpoint of the final bracket, whose width is the rtol of each row's command.")
    failed = [r for r in results["runs"] + results["bounds"] if r.get("error")]
    for r in failed:
        w(f"- **{r['key']}** could not be produced: {r['error']}")
    w("")



# --------------------------------------------------------------------------- command line


def configure(p: argparse.ArgumentParser):
    """Arguments of ``rifi reproduce`` (cosim.cli extension protocol)."""
    p.add_argument("-o", "--output", default="runs/reproduce", metavar="DIR",
                   help="output folder (default runs/reproduce)")
    p.add_argument("--jobs", type=int, default=2, help="process pool size (default 2)")
    p.add_argument("--quick", action="store_true",
                   help="rigid bounds and Figs. 7, 13, 19 only, shortened runs (a smoke test)")
    p.add_argument("--quiet", action="store_true")
    return p


def main(args) -> int:
    """``rifi reproduce``: 0 if every experiment ran, 1 if one failed, 2 on bad input."""
    from .scenario import default_fmu_dir
    missing = [m for m in ("ArmController", "SurfaceContactPlant", "DualArmObjectPlant", "CommsDelay")
               if not (default_fmu_dir() / f"{m}.fmu").is_file()]
    if missing:
        print(f"rifi reproduce: missing FMUs in {default_fmu_dir()}: {', '.join(missing)} (run `rifi build`)",
              file=sys.stderr)
        return 2
    if args.jobs < 1:
        print(f"rifi reproduce: --jobs must be >= 1, got {args.jobs}", file=sys.stderr)
        return 2

    def progress(kind, rec):
        if args.quiet:
            return
        if kind == "bound":
            sim = rec.get("simulated") or {}
            msg = f"bound {rec['key']}: {fmt(sim.get('bound'))} ({sim.get('n_runs', 0)} runs)"
        else:
            msg = f"run {rec['key']}: {rec.get('status', 'error')}"
        if rec.get("error") or (rec.get("simulated") or {}).get("error"):
            msg += f" ERROR {rec.get('error') or rec['simulated']['error']}"
        print(f"[{rec.get('job_time', 0):6.1f} s] {msg}", file=sys.stderr)

    kw = {}
    if args.quick:
        kw = {"cases": [c for c in figure_cases(stop_time=0.6, motion_stop_time=2.2)
                        if c.key in ("fig07", "fig13", "fig19")],
              "bounds": bound_cases(compliant=False), "followup": False}
    res = reproduce(args.output, jobs=args.jobs, progress=progress, **kw)
    if not args.quiet:
        print(f"rifi reproduce: {Path(args.output) / 'report.md'} in {res['meta']['wall_time']:.1f} s", file=sys.stderr)
    bad = [r for r in res["runs"] + res["bounds"] if r.get("error") or r.get("status") not in (None, "completed")]
    return 1 if any(r.get("error") for r in bad) else 0


if __name__ == "__main__":
    _p = configure(argparse.ArgumentParser(prog="rifi reproduce"))
    sys.exit(main(_p.parse_args()))
