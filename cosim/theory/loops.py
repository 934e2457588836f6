"""The scenario's closed loop in-process (the single arm's Loop, the two arms' DualLoop) at its
operating point, and the exact linearisation's bound found on it by bisection."""

from __future__ import annotations

import math

import numpy as np

from cosim.theory.linearise import (SETTLE_KAPPA, SETTLE_TIME, Linearisation, Loop, jacobian,
                                    linearise, relative_difference)

__all__ = ["build_loop", "radius_bound", "bracket_radii"]



def build_loop(sc, settle_kappa=SETTLE_KAPPA, settle_time=SETTLE_TIME):
    """The loop of the scenario (single arm: :class:`Loop`; two arms on the DualArmObjectPlant:
    cosim.theory.linearise_dual.DualLoop) at the run's operating point region: the scenario run in-process
    up to its last event, then settle_time more with M raised to settle_kappa times the kappa form
    (stable for every row of the sweeps), so that Newton (:func:`operating_point`) starts close."""
    from cosim import rig
    if sc.instances[rig.plant(sc)].model.model_name == "DualArmObjectPlant":
        from cosim.theory.linearise_dual import DualLoop
        loop = DualLoop(sc)
    else:
        loop = Loop(sc)
    last = max((ev.k for ev in sc.events), default=0)
    for _ in range(last + 1):
        loop.apply_events()
        loop.step()
    saved = loop.impedance()
    loop.set_impedance(impedance_form="kappa", kappa=settle_kappa)
    for _ in range(int(round(settle_time / sc.step_size))):
        loop.step()
    loop.restore_impedance(saved)
    return loop


def radius_bound(sc, lo, hi, rtol=1e-3, param="kappa", loop=None, delta=None, method="bisection"):
    """Least kappa (param "kappa") or scale s of M = s diag(m1 I3, m2 I3) (param "scale", along the
    scenario's (m_trans, m_rot)) with the exact linearisation's spectral radius < 1, on [lo, hi]
    (radius >= 1 at lo, < 1 at hi, else the bracket is widened three times by 2); every arm gets
    the same value. loop: a built loop of sc (default: build_loop(sc)); delta: the
    finite-difference step (None: chosen at the first probe by :func:`choose_step`).
    method "bisection" (geometric midpoints) or "illinois": false position on (log value,
    log radius) with the Illinois halving, the new point kept inside the inner 80 % of the
    bracket (the radius is continuous but kinks where the dominant eigenvalue changes; the
    clamp keeps the bracket shrinking): about half the probes for the same rtol.
    Returns {"bound", "bracket", "radius_lo", "radius_hi", "fd_step", "fd_agreement", "probes"}."""
    loop = build_loop(sc) if loop is None else loop
    saved = loop.impedance()
    lin, probes, step = _prober(loop, param, delta)

    for _ in range(3):
        if lin(lo).radius >= 1.0:
            break
        lo /= 2.0
    for _ in range(3):
        if lin(hi).radius < 1.0:
            break
        hi *= 2.0
    ok = lin(lo).radius >= 1.0 > lin(hi).radius
    fa, fb, side = math.log(lin(lo).radius), math.log(lin(hi).radius), 0
    while ok and hi / lo - 1.0 > rtol:
        a, b = math.log(lo), math.log(hi)
        if method == "illinois" and math.isfinite(fa) and fa > fb:
            c = (a * fb - b * fa) / (fb - fa)
            c = min(max(c, a + 0.1 * (b - a)), b - 0.1 * (b - a))
        else:
            c = 0.5 * (a + b)
        mid = math.exp(c)
        fc = math.log(lin(mid).radius)
        if fc < 0.0:
            hi, fb = mid, fc
            if side == 1:
                fa *= 0.5
            side = 1
        else:
            lo, fa = mid, fc
            if side == -1:
                fb *= 0.5
            side = -1
    final, delta = lin(hi), step[0]
    agreement = relative_difference(final.A, jacobian(loop, final.x, 2.0 * delta)) if math.isfinite(final.radius) else math.nan
    loop.restore_impedance(saved)
    return {"bound": hi if ok else None, "bracket": [lo, hi], "radius_lo": lin(lo).radius,
            "radius_hi": final.radius, "fd_step": delta, "fd_agreement": agreement,
            "fd_agreement_first": probes[0]["fd_agreement"], "probes": probes,
            "linearisation": final.record()}


def _prober(loop, param, delta):
    """(lin, probes, step): lin(v) is the exact linearisation with every arm's kappa (param
    "kappa") or scale s along the loop's ray (param "scale") set to v, memoised, each from the
    fixed point of the nearest value already linearised; probes lists them in order; step[0]
    the finite-difference step (chosen at the first probe when delta is None)."""
    from plant.errors import PlantError
    base, ray = loop.pack(), loop.ray
    probes, cache, step = [], {}, [delta]

    def lin(v):
        if v not in cache:
            if param == "kappa":
                loop.set_impedance(impedance_form="kappa", kappa=v)
            else:
                loop.set_impedance(impedance_form="diagonal", m_trans=v * ray[0], m_rot=v * ray[1])
            near = min((u for u in cache if math.isfinite(cache[u].radius)),
                       key=lambda u: abs(math.log(u / v)), default=None)
            x0, A0 = (base, None) if near is None else (cache[near].x, cache[near].A)
            try:
                cache[v] = linearise(loop, x0, A0, step[0], check=False)
                step[0] = cache[v].delta         # chosen once, at the first probe that linearises
            except PlantError:   # the Newton path left the plant's range: unstable side
                cache[v] = Linearisation(np.eye(1), base, math.inf, np.array([math.inf]), step[0] or 1e-8,
                                         math.nan)
            probes.append({"value": v, "radius": cache[v].radius, "fd_agreement": cache[v].agreement})
        return cache[v]
    return lin, probes, step


def bracket_radii(sc, lo, hi, param="kappa", loop=None, delta=None) -> dict:
    """The spectral radius of the exact linearisation at lo and at hi (param as
    :func:`radius_bound`'s): a stored bound b was found again when the radius is >= 1 at
    lo = b / (1 + rtol) and < 1 at hi = b, two linearisations instead of a bisection.
    Returns {"lo", "hi", "radius_lo", "radius_hi", "holds", "fd_step"}."""
    loop = build_loop(sc) if loop is None else loop
    saved = loop.impedance()
    lin, _, step = _prober(loop, param, delta)
    r_lo, r_hi = lin(lo).radius, lin(hi).radius
    loop.restore_impedance(saved)
    return {"lo": lo, "hi": hi, "radius_lo": r_lo, "radius_hi": r_hi, "holds": bool(r_lo >= 1.0 > r_hi),
            "fd_step": step[0]}
