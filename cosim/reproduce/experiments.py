"""What `rifi reproduce` runs, as data: every experiment of the paper's section V.

A figure is a :class:`Case` (one ``rifi run``), a bound a :class:`BoundCase` (one ``rifi bound``,
with the theory to set beside it); the set-up choices made to match the paper are
:data:`CALIBRATION`. Adding an experiment is adding one entry to a list below; the runner
(cosim.reproduce.runner) and the writer (cosim.reproduce.report) need no change. The paper's numbers are in
cosim.paper.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from cosim.studies import explain, explain_dual
from cosim.studies.bound import DEFAULT_HORIZON, BoundSpec
from cosim.helpers import toml_value
from cosim.scenario import SCENARIO_DIR
from cosim.paper import PAPER

__all__ = ["SCENARIOS", "Case", "BoundCase", "figure_cases", "bound_cases", "followup_cases",
           "experimental_sets", "experimental_set_cases", "EXPERIMENTAL_SETS",
           "ball_tip", "CALIBRATION", "ALTERNATIVES", "STIFFNESSES", "ZETA", "VERIFY"]

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = SCENARIO_DIR
SINGLE, DUAL = "single_arm_step.toml", "dual_arm_step.toml"

#: Stiffnesses of the compliant-contact / compliant-grasp sweep (N/m).
STIFFNESSES = (1e5, 1e6, 1e7, 1e8, 1e9)
#: Damping laws of the sweeps: the single-arm scenario's fixed contact damping, a constant
#: damping ratio ZETA on the tool's effective normal mass, the dual plant's default grasp damping.
SERIES_DEFAULT_C = "c = {c:g} N s/m (the scenario's default)"
ZETA = 0.5
SERIES_GRASP = "held rod, grasp damping: plant default (damping ratio 0.2)"
#: After a compliant bisection, probe these multiples of the bound: stability need not be
#: monotone in kappa with a stiff, lightly damped unilateral contact.
VERIFY = (0.6, 0.8, 1.25, 2.0)

#: The ball tip of Figs. 7-12 (section V-A: "a rigid aluminum rod with a ball tip" on "a rigid
#: surface"): a unilateral normal-only contact (plant contact_model "compliant": it can bounce,
#: never pulls, carries no moment and no friction along the surface). Stiffness: the Hertz
#: stiffness (6 E*^2 R F)^(1/3) of a 5 mm ball on aluminium (E* ~ 50 GPa) at the 20 N step,
#: 1.1e7 N/m, rounded; damping ratio 0.5 on the tool's normal mass: a choice (the paper gives none).
BALL_TIP_STIFFNESS = 1e7
BALL_TIP_ZETA = 0.5


def ball_tip() -> dict:
    """The plant overrides of the ball-tip contact (c = 2 zeta sqrt(k m_n), m_n at q0)."""
    from cosim.scenario import Scenario
    from cosim.theory.predict import normal_mass
    m_n = normal_mass(Scenario.load(SCENARIOS / SINGLE))
    c = float(f"{2 * BALL_TIP_ZETA * math.sqrt(BALL_TIP_STIFFNESS * m_n):.4g}")
    return {"plant.contact_model": "compliant", "plant.contact_stiffness": BALL_TIP_STIFFNESS,
            "plant.contact_damping": c}


#: Every choice of the set-up made to match the paper (the report's set-up section lists them).
#: "alternatives": other plausible values whose theory the report shows beside the chosen one.
CALIBRATION = [
    {"key": "q0", "choice": "single-arm configuration SURFACE_Q0 = (0, 40, -190, 0, -30, 0) deg",
     "where": "plant/layout.py SURFACE_Q0", "paper": "not given (Fig. 5 shows the rod pointing down)",
     "why": "the rod points straight down and Theorem 1's diagonal bound along (36, 1.3) lands on the "
            "paper's theoretical (36, 1.3)"},
    {"key": "tool", "choice": "ball-tip rod 0.20 m along the flange z; grasp point 0.05 m",
     "where": "plant/layout.py BALL_TIP_LENGTH, GRASP_TOOL_LENGTH", "paper": "not given",
     "why": "with the 0.05 m grasp tool and BASE2 the dual-arm diagonal bound along (18, 0.6) is finite"},
    {"key": "base2", "choice": "arm 2's base BASE2 = (1.28, 0.50, 0) m, turned pi about z",
     "where": "plant/layout.py BASE2", "paper": "not given (Fig. 6)",
     "why": "at the previous placement (1.45, 0.30) with a 0.10 m tool the theory had no finite bound "
            "along (18, 0.6) (plant/layout.py docstring)"},
    {"key": "D_bar", "choice": "D_bar = diag(2.57 * 0.5, 6.79, 1.16, 0.2, 0.19, 0.18)",
     "where": "scenarios/*.toml arm*.D_bar", "paper": "section V: the first element of [18]'s values "
     "reduced by 50 % based on experimental data", "why": "the paper's own choice, kept"},
    {"key": "tde_start", "choice": "estimator start tde_start = \"static\": H_hat_0 = g(q0) + J^T f0 from "
     "the exact plant gravity model, once", "where": "controllers/impedance.py (ArmController tde_start)",
     "paper": "does not say how its controller started",
     "why": "no start-up transient; tde_start = \"tau_initial\" is the bare start of eq. 8 (H_hat_0 = 0)"},
    {"key": "ball_tip", "choice": f"ball tip: unilateral normal contact k = {BALL_TIP_STIFFNESS:g} N/m, "
     f"damping ratio {BALL_TIP_ZETA:g}", "where": "cosim/reproduce/experiments.py BALL_TIP_*",
     "paper": "\"a rigid aluminum rod with a ball tip\" on \"a rigid surface\"",
     "why": "Hertz stiffness of a 5 mm ball on aluminium at 20 N (~1.1e7 N/m); the damping is not known"},
]

#: Other plausible single-arm set-ups (rod down: q2 + q3 + q5 = -180 deg; other tool lengths), for
#: the theory's bounds beside the chosen one. Values as `--set`.
_DEG = math.pi / 180.0
ALTERNATIVES = [
    {"label": "chosen: q0 = (0, 40, -190, 0, -30, 0) deg, tool 0.20 m", "values": {}},
    {"label": "q0 = (0, 45, -180, 0, -45, 0) deg",
     "values": {"plant.q0": [0.0, 45 * _DEG, -180 * _DEG, 0.0, -45 * _DEG, 0.0]}},
    {"label": "q0 = (0, 50, -170, 0, -60, 0) deg",
     "values": {"plant.q0": [0.0, 50 * _DEG, -170 * _DEG, 0.0, -60 * _DEG, 0.0]}},
    {"label": "tool 0.30 m at the chosen q0",
     "values": {"plant.tool": [0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0], "arm1.tool": [0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0]}},
]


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
    setup: str = ""  # the contact / grasp, as the report names it
    prediction: str = "rigid"  # the theory set beside the run: "rigid" | "compliant"
    form: str = ""  # "kappa" | "diagonal" for a step
    value: tuple = ()  # kappa, or (m1, m2)

    def command(self, out: str | None = None) -> str:
        parts = ["rifi run", f"scenarios/{self.scenario}"]
        for k, v in self.overrides.items():
            parts += ["--set", f"{k}={toml_value(v)}"]
        if self.stop_time is not None:
            parts += ["--set", f"stop_time={toml_value(float(self.stop_time))}"]
        if out:
            parts += ["-o", out]
        return " ".join(parts)


@dataclass(frozen=True)
class BoundCase:
    """One bisection row: a theorem, an M form, a contact model, and the theory beside it."""

    key: str
    theorem: int
    form: str  # "kappa" | "diagonal"
    contact: str  # "rigid" | "point" | "ball_tip" | "compliant" | "compliant_clamped" | "compliant_followup"
    stiffness: float | None
    spec: BoundSpec
    label: str
    paper: str | None  # key of PAPER
    theory: str | None = "rigid"  # "rigid" (Theorems 1, 2) | "compliant" | "point" (linearised) |
    #   "exact" (the exact linearisation near the simulated bound) | "set" (predict() of the row's scenario) | None
    series: str = ""  # compliant sweeps: which damping law
    damping: float | None = None  # N s/m, when the series sets it
    verify: tuple = ()  # factors f: probe f * bracket end after the bisection (is it stable above?)
    expect_bound: bool = True  # False: the row shows that no bound exists (its bisection error is the result)
    stored: dict | None = None  # {"bound", "model", "source"}: a bisection made elsewhere, not rerun here


def _both(arms, values):
    return {f"{a}.{k}": v for a in arms for k, v in values.items()}


def figure_cases(stop_time: float | None = None, motion_stop_time: float | None = None) -> list[Case]:
    """Figs. 7-22 and the motion runs with a one-sample CommsDelay between the controllers."""
    cases = []
    one, two = ("arm1",), ("arm1", "arm2")
    tip = ball_tip()
    tip_text = (f"ball tip (unilateral contact, k = {tip['plant.contact_stiffness']:g} N/m, "
                f"c = {tip['plant.contact_damping']:g} N s/m)")
    # (figures, arms, scenario, plant set-up, its name, prediction, form, values): section V-A/B
    steps = [((7, 8, 9), one, SINGLE, tip, tip_text, "compliant", "kappa", PAPER["T1_kappa"]["figures"]),
             ((10, 11, 12), one, SINGLE, tip, tip_text, "compliant", "diagonal", PAPER["T1_diagonal"]["figures"]),
             ((13, 14, 15), two, DUAL, {}, "rigid grasp, clamped rod", "rigid", "kappa",
              PAPER["T2_kappa"]["figures"]),
             ((16, 17, 18), two, DUAL, {}, "rigid grasp, clamped rod", "rigid", "diagonal",
              PAPER["T2_diagonal"]["figures"])]
    for figs, arms, scenario, plant, setup, pred, form, values in steps:
        who = "single-arm" if arms == one else "dual-arm"
        group = f"{'single' if arms == one else 'dual'}, {form}"
        for n, v in zip(figs, values):
            if form == "kappa":
                label, what = f"kappa = {v:g}", f"M = {v:g} J^-T D_bar J^-1"
                params = {"impedance_form": "kappa", "kappa": v}
            else:
                label = what = f"(m1, m2) = ({v[0]:g}, {v[1]:g})"
                params = {"impedance_form": "diagonal", "m_trans": v[0], "m_rot": v[1]}
            cases.append(Case(f"fig{n:02d}", n, f"Fig. {n}: {who} step response, {what}", scenario,
                              {**plant, **_both(arms, params)}, "step", group, label, stop_time,
                              setup, pred, form, v if form == "diagonal" else (v,)))
    cases += _set_figure_cases(two, stop_time)
    motion = [(19, 8.0, 0.0), (20, 8.0, 20.0), (21, 30.0, 0.0), (22, 30.0, 20.0)]
    for delay in (False, True):
        for n, w, xi in motion:
            ov = {"plant.object_weight": w}
            ov.update(_both(two, {"impedance_form": "kappa", "kappa": 2.0,
                                  "xi": [xi, 0.0, 0.0, 0.0, 0.0, 0.0]}))
            title = (f"Fig. {n}: dual-arm motion, object {w:g} N, xi = {xi:g} N"
                     + (", one-sample CommsDelay between the controllers" if delay else ""))
            cases.append(Case(f"fig{n:02d}" + ("_delay" if delay else ""), n, title,
                              "dual_arm_motion_delay.toml" if delay else "dual_arm_motion.toml",
                              ov, "motion", "motion, delayed link" if delay else "motion",
                              f"object {w:g} N, xi = {xi:g} N", motion_stop_time, "held rod, rigid grasp"))
    return cases


def _set_figure_cases(two, stop_time) -> list[Case]:
    """Figs. 16-18 again at the dual arm's experimental set (experimental_sets.toml [dual]) when
    its FMU bisection found one within the paper's 10 %. ~5 s a run: the
    set's plant sub-step is 5e-6 s."""
    entry = experimental_sets().get("dual") or {}
    fmu = entry.get("fmu") or {}
    if not entry.get("set") or fmu.get("objective") is None or fmu["objective"] > 0.10:
        return []
    out = []
    for n, v in zip((16, 17, 18), PAPER["T2_diagonal"]["figures"]):
        params = {"impedance_form": "diagonal", "m_trans": v[0], "m_rot": v[1]}
        out.append(Case(f"fig{n:02d}_set", n, f"Fig. {n} at the dual arm's experimental set: (m1, m2) = "
                        f"({v[0]:g}, {v[1]:g})", DUAL, {**entry["set"], **_both(two, params)}, "step",
                        "dual, diagonal, experimental set", f"(m1, m2) = ({v[0]:g}, {v[1]:g})", stop_time,
                        "the dual arm's experimental set (experimental_sets.toml [dual])", "set", "diagonal", v))
    return out


def bound_cases(horizon: float = DEFAULT_HORIZON, rtol: float = 0.005, stiffnesses=STIFFNESSES,
                compliant: bool = True) -> list[BoundCase]:
    """The rows of the bounds table and, with compliant, of the stiffness sweep."""
    spec = _spec_maker(horizon, rtol)
    out = _rigid_bound_cases(spec, horizon, rtol) + _second_arm_cases(spec)
    if compliant:
        out += _compliant_bound_cases(spec, rtol, stiffnesses)
    return out


#: a second arm: the UR5's rows beside the PUMA's of the same name (key "UR5_" + it)
SECOND_ARM = "UR5"


def _second_arm_cases(spec) -> list[BoundCase]:
    """Theorems 1 and 2 on two UR5s (scenarios/ur5_*.toml, plant/robots/ur5.*): the kappa form's
    bound is the arm's own inertia's ratio, so the theory says it does not depend on the arm;
    the diagonal form's moves with the arm's inertia. Rays: the PUMA's (36, 1.3) for one arm; for
    two, (18, 2): along the PUMA's (18, 0.6) no scale is stable for the UR5 (rifi theory)."""
    single, dual = str(SCENARIOS / "ur5_single_arm_step.toml"), str(SCENARIOS / "ur5_dual_arm_step.toml")
    kap1, dia1 = {"arm1.impedance_form": "kappa"}, {"arm1.impedance_form": "diagonal"}
    kap2 = {"arm1.impedance_form": "kappa", "arm2.impedance_form": "kappa"}
    dia2 = {"arm1.impedance_form": "diagonal", "arm2.impedance_form": "diagonal"}
    r1 = PAPER["T1_diagonal"]["theory"]
    m1, m2 = ("arm1.m_trans", "arm1.m_rot"), ("arm1.m_trans", "arm1.m_rot", "arm2.m_trans", "arm2.m_rot")
    u = SECOND_ARM
    from cosim.scenario import Scenario
    from cosim.theory.predict import normal_mass
    m_n = normal_mass(Scenario.load(single).with_values({"plant.contact_model": "compliant"}))
    contact = {"plant.contact_model": "compliant", "plant.contact_stiffness": 1e5,   # where a bound exists:
               "plant.contact_damping": float(f"{2 * ZETA * math.sqrt(1e5 * m_n):.4g}")}   # none at 1e6, 1e7
    return [
        BoundCase(f"{u}_T1_kappa", 1, "kappa", "rigid", None, spec(single, ("arm1.kappa",), 0.3, 1.2, kap1),
                  f"{u}: Theorem 1, M = kappa J^-T D_bar J^-1, weld", None),
        BoundCase(f"{u}_T1_kappa_delay", 1, "kappa", "rigid", None,
                  spec(single, ("arm1.kappa",), 0.5, 2.0, {**kap1, "algorithm": "jacobi"}),
                  f"{u}: Theorem 1 with one extra sample of delay (the Jacobi run), weld", None),
        BoundCase(f"{u}_T1_diagonal", 1, "diagonal", "rigid", None, spec(single, m1, 0.3, 1.5, dia1, r1),
                  f"{u}: Theorem 1, M along (36, 1.3), weld", None),
        BoundCase(f"{u}_T1_kappa_compliant", 1, "kappa", "compliant_arm", 1e5,
                  spec(single, ("arm1.kappa",), 0.3, 0.7, {**kap1, **contact}, rtol=0.02, expand=3),
                  f"{u}: Theorem 1 set-up, compliant surface k = 1e+05 N/m, damping ratio {ZETA:g}", None,
                  "compliant", damping=contact["plant.contact_damping"]),
        BoundCase(f"{u}_T2_kappa", 2, "kappa", "rigid", None,
                  spec(dual, ("arm1.kappa", "arm2.kappa"), 0.3, 1.2, kap2),
                  f"{u}: Theorem 2, M_i = kappa J_i^-T D_bar_i J_i^-1, rigid grasp, clamped rod", None),
        BoundCase(f"{u}_T2_diagonal", 2, "diagonal", "rigid", None,
                  spec(dual, m2, 0.3, 1.5, dia2, (18.0, 2.0, 18.0, 2.0)),
                  f"{u}: Theorem 2, M_i along (18, 2), rigid grasp, clamped rod", None),
    ]


def _spec_maker(horizon, rtol):
    """spec(scenario, params, lo, hi, overrides, ray=None, **kw): the BoundSpec of a row,
    at the table's horizon and (unless kw says rtol) its rtol."""
    def spec(scenario, params, lo, hi, ov, ray=None, **kw):
        return BoundSpec(scenario, params, lo, hi, ray=ray, overrides=ov, horizon=horizon,
                         rtol=kw.pop("rtol", rtol), **kw)
    return spec


def _rigid_bound_cases(spec, horizon, rtol) -> list[BoundCase]:
    """The bounds table: Theorems 1 and 2 on rigid contact and grasp, the point contact,
    the ball tip, the free rod and one extra sample of delay."""
    single, dual = str(SCENARIOS / SINGLE), str(SCENARIOS / DUAL)
    weld, point, tip = {"plant.contact_model": "weld"}, {"plant.contact_model": "point"}, ball_tip()
    clamped = {"plant.grasp_model": "rigid", "plant.object_constraint": "clamped"}
    kap1, dia1 = {"arm1.impedance_form": "kappa"}, {"arm1.impedance_form": "diagonal"}
    kap2 = {"arm1.impedance_form": "kappa", "arm2.impedance_form": "kappa"}
    dia2 = {"arm1.impedance_form": "diagonal", "arm2.impedance_form": "diagonal"}
    r1, r2 = PAPER["T1_diagonal"]["theory"], PAPER["T2_diagonal"]["theory"]
    m1, m2 = ("arm1.m_trans", "arm1.m_rot"), ("arm1.m_trans", "arm1.m_rot", "arm2.m_trans", "arm2.m_rot")
    return [
        BoundCase("T1_kappa", 1, "kappa", "rigid", None, spec(single, ("arm1.kappa",), 0.3, 1.2, {**weld, **kap1}),
                  "Theorem 1, M = kappa J^-T D_bar J^-1, weld", "T1_kappa"),
        BoundCase("T1_diagonal", 1, "diagonal", "rigid", None, spec(single, m1, 0.5, 2.0, {**weld, **dia1}, r1),
                  "Theorem 1, M = diag(m1 I3, m2 I3) along (36, 1.3), weld", "T1_diagonal"),
        BoundCase("T1_kappa_point", 1, "kappa", "point", None,
                  spec(single, ("arm1.kappa",), 0.3, 1.2, {**point, **kap1}),
                  "ball tip, rigid point contact (bilateral), M = kappa J^-T D_bar J^-1", "T1_kappa", "point"),
        BoundCase("T1_diagonal_point", 1, "diagonal", "point", None,
                  spec(single, m1, 0.1, 1.0, {**point, **dia1}, r1),
                  "ball tip, rigid point contact (bilateral), M along (36, 1.3)", "T1_diagonal", "point"),
        # the same without the plant's joint friction: where the row's gap to the theory comes from
        BoundCase("T1_diagonal_point_nofriction", 1, "diagonal", "point", None,
                  spec(single, m1, 0.1, 1.0, {**point, **dia1, "plant.friction": False}, r1),
                  "as above, without the plant's joint friction", None, None),   # the linearised loop has no
        #   bound without friction (its free directions' mode is marginal): finding T1_diagonal_point.friction
        BoundCase("T1_kappa_balltip", 1, "kappa", "ball_tip", tip["plant.contact_stiffness"],
                  spec(single, ("arm1.kappa",), 0.3, 1.2, {**tip, **kap1}),
                  "ball tip as in Figs. 7-9 (unilateral contact), M = kappa J^-T D_bar J^-1", "T1_kappa",
                  "compliant", damping=tip["plant.contact_damping"]),
        BoundCase("T1_diagonal_balltip", 1, "diagonal", "ball_tip", tip["plant.contact_stiffness"],
                  spec(single, m1, 0.1, 1.0, {**tip, **dia1}, r1),
                  "ball tip as in Figs. 10-12 (unilateral contact), M along (36, 1.3)", "T1_diagonal",
                  "compliant", damping=tip["plant.contact_damping"]),
        BoundCase("T2_kappa", 2, "kappa", "rigid", None, spec(dual, ("arm1.kappa", "arm2.kappa"), 0.3, 1.2,
                                                              {**clamped, **kap2}),
                  "Theorem 2, M_i = kappa J_i^-T D_bar_i J_i^-1, rigid grasp, clamped rod", "T2_kappa"),
        BoundCase("T2_diagonal", 2, "diagonal", "rigid", None, spec(dual, m2, 0.5, 2.0, {**clamped, **dia2}, r2 + r2),
                  "Theorem 2, M_i = diag(m1 I3, m2 I3) along (18, 0.6), rigid grasp, clamped rod", "T2_diagonal"),
        BoundCase("T2_kappa_free", 2, "kappa", "rigid_free", None,
                  spec(dual, ("arm1.kappa", "arm2.kappa"), 0.2, 1.2,
                       {"plant.grasp_model": "rigid", "plant.object_constraint": "free", **kap2}),
                  "Theorem 2 set-up with the rod held, not clamped (free object, rigid grasp: the experiment's "
                  "set-up; Theorem 2 does not cover it)", "T2_kappa"),
        BoundCase("T1_kappa_delay", 1, "kappa", "rigid", None,
                  BoundSpec(str(SCENARIOS / "single_arm_step_delay.toml"), ("arm1.kappa",), 0.5, 2.0,
                            overrides={**weld, **kap1}, horizon=horizon, rtol=rtol),
                  "Theorem 1 with one extra sample of delay (CommsDelay on the sensor path), weld", None),
    ]


#: a bracket of +-SEED about the row's own theory (the improved model: 15 ms, within 3 % of the
#: FMUs on every row of the sweep), where the default [0.4, 1.6] takes 3 or 4 probes more
SEED = 1.06


def _seeded(theory: float) -> tuple[float, float]:
    """The bisection's first bracket from the theory's bound; [0.4, 1.6] where it has none. The
    bisection still takes the bound from the FMUs: a bracket whose ends agree is moved outwards
    (expand), so a wrong seed costs probes, not the result."""
    if not math.isfinite(theory) or theory <= 0:
        return 0.4, 1.6
    return float(f"{theory / SEED:.4g}"), float(f"{theory * SEED:.4g}")


def _compliant_bound_cases(spec, rtol, stiffnesses) -> list[BoundCase]:
    """The stiffness sweep: Theorem 1's set-up on a compliant surface (two damping laws) and
    Theorem 2's with a compliant grasp of the held rod, at each stiffness; one clamped row."""
    from cosim.scenario import Scenario
    from cosim.theory.predict import normal_mass
    single, dual = str(SCENARIOS / SINGLE), str(SCENARIOS / DUAL)
    kap1 = {"arm1.impedance_form": "kappa"}
    kap2 = {"arm1.impedance_form": "kappa", "arm2.impedance_form": "kappa"}
    sc = Scenario.load(single)
    m_n, c0 = normal_mass(sc), float(sc.value("plant.contact_damping"))
    comp = {"plant.contact_model": "compliant", **kap1}
    S = explain.setup()
    out = []
    for k in stiffnesses:
        for series, c in ((SERIES_DEFAULT_C.format(c=c0), None), (f"zeta = {ZETA:g}", 2 * ZETA * math.sqrt(k * m_n))):
            ov = {**comp, "plant.contact_stiffness": k}
            if c is not None:
                ov["plant.contact_damping"] = float(f"{c:.4g}")
            tag = "c650" if c is None else f"z{ZETA:g}"
            lo, hi = _seeded(explain.kappa_bound_at(S, k, ov.get("plant.contact_damping", c0)))
            out.append(BoundCase(
                f"T1_kappa_k{k:.0e}_{tag}", 1, "kappa", "compliant", k,
                spec(single, ("arm1.kappa",), lo, hi, ov, rtol=4 * rtol, expand=3),
                f"Theorem 1 set-up, compliant surface k = {k:.0e} N/m, {series}", "T1_kappa", "compliant",
                series=series, damping=ov.get("plant.contact_damping"), verify=VERIFY))
        out.append(BoundCase(
            f"T2_kappa_k{k:.0e}", 2, "kappa", "compliant", k,
            spec(dual, ("arm1.kappa", "arm2.kappa"), 0.4, 1.6,
                 {"plant.grasp_model": "compliant", "plant.grasp_stiffness": k, "plant.object_constraint": "free",
                  **kap2}, rtol=4 * rtol, expand=3),
            f"Theorem 2 set-up, compliant grasp k = {k:.0e} N/m, held rod", "T2_kappa", "exact",
            series=SERIES_GRASP, verify=VERIFY))
    out.append(BoundCase(
        "T2_kappa_k1e+06_clamped", 2, "kappa", "compliant_clamped", 1e6,
        spec(dual, ("arm1.kappa", "arm2.kappa"), 0.4, 1.6,
             {"plant.grasp_model": "compliant", "plant.grasp_stiffness": 1e6, "plant.object_constraint": "clamped",
              **kap2}, rtol=4 * rtol, expand=2),
        "Theorem 2 set-up, compliant grasp k = 1e+06 N/m, CLAMPED rod", "T2_kappa", None,
        expect_bound=False))  # no kappa holds a clamped rod through compliant grasps: every probe diverges
    # (findings.no_bound says so from the probes; T2_clamped_compliant.drifts whether one stops before the step)
    return out


#: The plant sets `rifi explain-bounds` found for the paper's experimental bounds
EXPERIMENTAL_SETS = SCENARIOS / "experimental_sets.toml"


#: a set whose plant sub-step is finer than this is not bisected again by `rifi reproduce`: its
#: probes cost minutes (a dual-arm probe is ~0.4 s at 1 ms and scales with 1/substep), so the
#: row takes the FMU bisection `rifi explain-bounds ... --verify` stored with the set ("fmu")
RERUN_SUBSTEP = 1e-4


def experimental_sets(path=EXPERIMENTAL_SETS) -> dict:
    """The stored sets (scenarios/experimental_sets.toml), {} when there is no such file."""
    import tomllib
    p = Path(path)
    return tomllib.loads(p.read_text(encoding="utf-8")) if p.exists() else {}


def experimental_set_cases(path=EXPERIMENTAL_SETS, horizon: float = DEFAULT_HORIZON) -> list[BoundCase]:
    """Both bounds of each set-up's found plant set, bisected on the FMUs: kappa* and the diagonal
    scale along the paper's theoretical ray, beside the paper's experiment (findings at 10 %) and the
    theory of the scenario as set (cosim.theory.predict: analytic or the exact linearisation)."""
    sets = experimental_sets(path)
    out = []
    for th, name in ((1, "single"), (2, "dual")):
        if name not in sets:
            continue
        entry = sets[name]
        arms = ("arm1",) if th == 1 else ("arm1", "arm2")
        ray = PAPER[f"T{th}_diagonal"]["theory"]
        model = entry.get("model", {})
        kb, sb = float(model.get("kappa", 1.0)), float(model.get("scale", 1.0))
        scen = str(SCENARIOS / entry["scenario"])
        ov = dict(entry["set"])
        fmu = entry.get("fmu")
        keep = (fmu is not None and float(ov.get("plant.substep", 1.0)) < RERUN_SUBSTEP)
        source = f"`{entry.get('command', '?')}` ({entry.get('date', '?')}), not rerun here"
        # the model values are checked in the run (runner._recheck): the exact linearisation's
        # radius on each side of the stored bound, at the search's bisection tolerance and
        # finite-difference step; two linearisations instead of a bisection
        check = {"rtol": explain_dual.RTOL, "delta": explain_dual.DELTA[name]}
        stored = ({"kappa": {"bound": fmu["kappa"], "model": model.get("kappa"), "source": source,
                             "recheck": {**check, "param": "kappa"}},
                   "diagonal": {"bound": fmu["scale"], "model": model.get("scale"), "source": source,
                                "recheck": {**check, "param": "scale"}}}
                  if keep else {})
        m = tuple(f"{a}.{n}" for a in arms for n in ("m_trans", "m_rot"))
        rays = {f"{a}.{n}": r for a in arms for n, r in zip(("m_trans", "m_rot"), ray)}
        form = lambda f: {f"{a}.impedance_form": f for a in arms}  # noqa: E731
        where = f"{name} arm, the found plant set"
        out += [
            BoundCase(f"E{th}_kappa_set", th, "kappa", "experimental_set", None,
                      BoundSpec(scen, tuple(f"{a}.kappa" for a in arms), float(f"{0.7 * kb:.4g}"),
                                float(f"{1.4 * kb:.4g}"), overrides={**ov, **form("kappa")}, horizon=horizon,
                                rtol=0.01, expand=3),
                      f"{where}, M = kappa J^-T D_bar J^-1", f"T{th}_kappa", "set", stored=stored.get("kappa")),
            BoundCase(f"E{th}_diagonal_set", th, "diagonal", "experimental_set", None,
                      BoundSpec(scen, m, float(f"{0.7 * sb:.4g}"), float(f"{1.4 * sb:.4g}"), ray=ray * len(arms),
                                overrides={**ov, **rays, **form("diagonal")}, horizon=horizon, rtol=0.01,
                                expand=3),
                      f"{where}, M along {ray}", f"T{th}_diagonal", "set", stored=stored.get("diagonal")),
        ]
    return out


def followup_cases(crossings: dict) -> list[BoundCase]:
    """Diagonal-M bisections at the stiffness k* that reproduces the paper's experimental kappa
    bound (crossings: {(theorem, series): k*}): does the same compliance also move the diagonal
    bound to the experiment's?"""
    from cosim.scenario import Scenario
    from cosim.theory.predict import normal_mass
    extra = []
    for (th, series), k_star in crossings.items():
        k_star = float(f"{k_star:.3g}")
        ray = PAPER[f"T{th}_diagonal"]["theory"]
        c = None
        if th == 1:
            ov = {"arm1.impedance_form": "diagonal", "plant.contact_model": "compliant",
                  "plant.contact_stiffness": k_star}
            if series.startswith("zeta"):
                m_n = normal_mass(Scenario.load(SCENARIOS / SINGLE))
                c = ov["plant.contact_damping"] = float(f"{2 * ZETA * math.sqrt(k_star * m_n):.4g}")
            spec = BoundSpec(str(SCENARIOS / SINGLE), ("arm1.m_trans", "arm1.m_rot"), 0.3, 2.0,
                             ray=ray, overrides=ov, rtol=0.02, expand=3)
        else:
            ov = {"arm1.impedance_form": "diagonal", "arm2.impedance_form": "diagonal",
                  "plant.grasp_model": "compliant", "plant.object_constraint": "free",
                  "plant.grasp_stiffness": k_star}
            spec = BoundSpec(str(SCENARIOS / DUAL), ("arm1.m_trans", "arm1.m_rot", "arm2.m_trans", "arm2.m_rot"),
                             0.3, 2.0, ray=ray + ray, overrides=ov, rtol=0.02, expand=3)
        tag = "".join(ch for ch in series.split(":")[0] if ch.isalnum())
        extra.append(BoundCase(
            f"T{th}_diagonal_kstar_{tag}", th, "diagonal", "compliant_followup", k_star, spec,
            f"Theorem {th} set-up, diagonal M, compliant at k* = {k_star:.3g} N/m ({series})",
            f"T{th}_diagonal", None, series=series, damping=c, verify=VERIFY))
    return extra

