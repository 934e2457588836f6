"""The theory record of a scenario by the exact linearisation of its simulated loop (cosim.theory.linearise,
cosim.theory.linearise_dual): what cosim.theory.predict returns as model "numerical" where no closed form
holds (cosim.theory.predict.numerical_reason), and its text."""
from __future__ import annotations

from cosim import rig

__all__ = ["numerical_record", "format_numerical"]


def numerical_record(sc, reason) -> dict:
    """predict() by the exact linearisation of the simulated loop (cosim.theory.linearise): the spectral
    radius and largest eigenvalues at the scenario's own M, and the bound along its impedance
    form (kappa, or the scale s of its (m_trans, m_rot)) where the radius crosses 1."""
    from controllers import stability as st

    from cosim.theory.linearise import linearise
    from cosim.theory.loops import build_loop, radius_bound
    arms, plant = rig.arms(sc), rig.plant(sc)
    delays = rig.loop_delays(sc)
    e = max(d["loop"] for d in delays.values())
    form = sc.value(f"{arms[0]}.impedance_form")
    loop = build_loop(sc)
    lin = linearise(loop)
    pm = sc.instances[plant].model.model_name
    rec = {"available": True, "rigid_theory": False, "model": "numerical", "why_numerical": reason,
           "theorem": 2 if pm == "DualArmObjectPlant" else 1, "algorithm": sc.algorithm, "delays": delays,
           "extra_delay": e, "kappa_bound_rigid": st.kappa_bound(e), "plant": _plant_summary(sc),
           "arms": {a: {"impedance_form": sc.value(f"{a}.impedance_form"),
                        **{k: float(sc.value(f"{a}.{k}")) for k in ("kappa", "m_trans", "m_rot")}} for a in arms},
           "spectral_radius": lin.radius, "stable": lin.radius < 1.0,
           "eigenvalues": lin.record()["eigenvalues"], "fd_step": lin.delta, "fd_agreement": lin.agreement,
           "states": int(lin.x.size)}
    if form == "kappa":
        kb = st.kappa_bound(e)
        r = radius_bound(sc, 0.5 * kb, 4.0 * kb, rtol=5e-3, loop=loop, delta=lin.delta)
        rec["kappa_bound"] = r["bound"] if r["bound"] is not None else float("inf")
        rec["bound"] = {"form": "kappa", "kappa": rec["kappa_bound"]}
    elif form == "diagonal":
        ray = loop.ray
        r = radius_bound(sc, 0.25, 4.0, rtol=5e-3, param="scale", loop=loop, delta=lin.delta)
        s = r["bound"] if r["bound"] is not None else float("inf")
        rec["diagonal_bound"] = {"ray": list(ray), "scale": s, "m_trans": s * ray[0], "m_rot": s * ray[1]}
        rec["bound"] = {"form": "diagonal", "scale": s, "ray": list(ray)}
    else:
        rec["bound"] = {"form": form}
        return rec
    rec["bound_fd_agreement"] = r["fd_agreement"]
    if r["bound"] is None:
        rec["note"] = f"no {form} value in the searched bracket {r['bracket']} makes the spectral radius < 1"
    return rec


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


def format_numerical(rec):
    from cosim.theory.text import bound_lines, eig_text
    p = rec["plant"]
    lines = [f"Theorem {rec['theorem']} set-up, model numerical: exact linearisation of one macro step of the "
             f"simulated loop ({rec['states']} states; why: {rec['why_numerical']}), algorithm {rec['algorithm']}, "
             f"extra loop delay e = {rec['extra_delay']} sample(s)",
             "  plant: " + ", ".join(f"{k} = {v}" for k, v in p.items())]
    for arm, a in rec["arms"].items():
        imp = ", ".join(f"{k} = {a[k]:g}" for k in (("kappa",) if a["impedance_form"] == "kappa" else ("m_trans", "m_rot"))
                        if k in a)
        lines.append(f"  {arm}: M {a['impedance_form']} ({imp}); delays {rec['delays'][arm]}")
    lines.append(f"  largest eigenvalues of the macro-step map: {eig_text(rec['eigenvalues'])}")
    lines.append(f"  spectral radius: {rec['spectral_radius']:.4f} -> {'stable' if rec['stable'] else 'UNSTABLE'} "
                 f"(finite-difference step {rec['fd_step']:g}, two-step agreement {rec['fd_agreement']:.1e})")
    lines += bound_lines(rec)
    lines.append("  model: numerical")
    return "\n".join(lines)
