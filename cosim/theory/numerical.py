"""The theory record of a scenario by the exact linearisation of its simulated loop (cosim.theory.linearise,
cosim.theory.linearise_dual): what cosim.theory.predict returns as model "numerical" where no closed form
holds (cosim.theory.predict.numerical_reason)."""
from __future__ import annotations

from cosim import rig
from cosim.theory.record import ArmSetup, Bound, DiagonalBound, NumericalPrediction

__all__ = ["numerical_record"]


def numerical_record(sc, reason) -> NumericalPrediction:
    """predict() by the exact linearisation of the simulated loop (cosim.theory.linearise): the spectral
    radius and largest eigenvalues at the scenario's own M, and the bound along its impedance
    form (kappa, or the scale s of its (m_trans, m_rot)) where the radius crosses 1."""
    from controllers import rigid_theory as st

    from cosim.theory.linearise import linearise
    from cosim.theory.loops import build_loop
    arms, plant = rig.arms(sc), rig.plant(sc)
    delays = rig.loop_delays(sc)
    e = max(d["loop"] for d in delays.values())
    form = sc.value(f"{arms[0]}.impedance_form")
    loop = build_loop(sc)
    lin = linearise(loop)
    pm = sc.instances[plant].model.model_name
    setups = {a: ArmSetup(impedance_form=sc.value(f"{a}.impedance_form"),
                          **{k: float(sc.value(f"{a}.{k}")) for k in ("kappa", "m_trans", "m_rot")})
              for a in arms}
    found = _bound(sc, form, e, loop, lin)
    return NumericalPrediction(
        why_numerical=reason, theorem=2 if pm == "DualArmObjectPlant" else 1, algorithm=sc.algorithm,
        delays=delays, extra_delay=e, kappa_bound_rigid=st.kappa_bound(e), plant=_plant_summary(sc),
        arms=setups, spectral_radius=lin.radius, stable=lin.radius < 1.0,
        eigenvalues=lin.record()["eigenvalues"], fd_step=lin.delta, fd_agreement=lin.agreement,
        states=int(lin.x.size), **found)


def _bound(sc, form, e, loop, lin) -> dict:
    """The bound along the scenario's impedance form where the radius crosses 1 (the record's
    kappa_bound or diagonal_bound, bound, bound_fd_agreement and note)."""
    from controllers import rigid_theory as st

    from cosim.theory.loops import radius_bound
    if form == "kappa":
        kb = st.kappa_bound(e)
        r = radius_bound(sc, 0.5 * kb, 4.0 * kb, rtol=5e-3, loop=loop, delta=lin.delta)
        k = r["bound"] if r["bound"] is not None else float("inf")
        out = {"kappa_bound": k, "bound": Bound.of("kappa", kappa=k)}
    elif form == "diagonal":
        r = radius_bound(sc, 0.25, 4.0, rtol=5e-3, param="scale", loop=loop, delta=lin.delta)
        diag = DiagonalBound.along(loop.ray, r["bound"] if r["bound"] is not None else float("inf"))
        out = {"diagonal_bound": diag, "bound": Bound.of("diagonal", diagonal=diag)}
    else:
        return {"bound": Bound.of(form)}
    out["bound_fd_agreement"] = r["fd_agreement"]
    if r["bound"] is None:
        out["note"] = f"no {form} value in the searched bracket {r['bracket']} makes the spectral radius < 1"
    return out


def _plant_summary(sc):
    """The plant values the numerical model depends on most, for the text."""
    plant = rig.plant(sc)
    pm = sc.instances[plant].model.model_name
    keys = (("grasp_model", "grasp_stiffness", "object_constraint") if pm == "DualArmObjectPlant"
            else ("contact_model", "contact_stiffness", "contact_damping"))
    out = {k: sc.value(f"{plant}.{k}") for k in keys + ("joint_model",)}
    if rig.flexible(sc):
        out["joint_stiffness"] = list(sc.value(f"{plant}.joint_stiffness"))
        out["joint_damping"] = list(sc.value(f"{plant}.joint_damping"))
    return out
