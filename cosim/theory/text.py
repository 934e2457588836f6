"""The theory's records as text (``rifi theory``): one function per model of cosim.theory.record."""

from __future__ import annotations

from cosim.theory.record import CompliantPrediction, NumericalPrediction, Unavailable

__all__ = ["eig_text", "bound_lines", "format_text"]


def eig_text(ev):
    """[[re, im], ...] as the text prints eigenvalues."""
    return ", ".join(f"{re:.4g}{im:+.3g}j" if abs(im) > 1e-12 else f"{re:.4g}" for re, im in ev)


def bound_lines(rec, rigid="rigid theory"):
    """The bound lines of a compliant or numerical record: kappa*, the diagonal bound, a note."""
    lines = []
    if rec.kappa_bound is not None:
        lines.append(f"  kappa* = {rec.kappa_bound:.4f} ({rigid}: {rec.kappa_bound_rigid:.4f})")
    if rec.diagonal_bound is not None:
        d = rec.diagonal_bound
        lines.append(f"  diagonal bound along ({d.ray[0]:g}, {d.ray[1]:g}): scale {d.scale:.4f}, "
                     f"(m1, m2) = ({d.m_trans:.3g}, {d.m_rot:.3g})")
    if rec.note is not None:
        lines.append(f"  note: {rec.note}")
    return lines


def format_text(rec) -> str:
    """Human-readable summary of a prediction (cosim.theory.predict.predict)."""
    if isinstance(rec, Unavailable):
        return f"theory not available: {rec.reason}"
    if isinstance(rec, NumericalPrediction):
        return _numerical_text(rec)
    if isinstance(rec, CompliantPrediction):
        return _compliant_text(rec)
    return _rigid_text(rec)


def _arm_lines(rec, own_form=False):
    """One line per arm: its M (every impedance value set, or with own_form only those of its
    form) and its loop's delays."""
    lines = []
    for arm, a in rec.arms.items():
        keys = (("kappa",) if a.impedance_form == "kappa" else ("m_trans", "m_rot")) if own_form \
            else ("kappa", "m_trans", "m_rot")
        imp = ", ".join(f"{k} = {getattr(a, k):g}" for k in keys if getattr(a, k) is not None)
        lines.append(f"  {arm}: M {a.impedance_form} ({imp}); delays {rec.delays[arm]}")
    return lines


def _rigid_text(rec):
    peer = rec.peer_delay
    lines = [f"Theorem {rec.theorem} (rigid), algorithm {rec.algorithm}, "
             f"extra loop delay e = {rec.extra_delay} sample(s)"
             + (f", the peer's wrench p = {peer} sample(s) later (controllers/peer_delay.py)"
                if peer else "")]
    lines += _arm_lines(rec)
    ev = rec.Phi_eigenvalues if rec.theorem == 1 else rec.A11_eigenvalues
    lines.append(f"  eig({'Phi_cl' if rec.theorem == 1 else 'A11'}) = {eig_text(ev)}")
    ep = f"e = {rec.extra_delay}" + (f", p = {peer}" if peer else "")
    lines.append(f"  spectral radius with {ep}: {rec.spectral_radius:.4f}"
                 f" -> {'stable' if rec.stable else 'UNSTABLE'}")
    lines.append(f"  kappa* = {rec.kappa_bound:.4f} ({ep}; "
                 f"{rec.kappa_bound_e0:.3f} for e = 0)")
    d = rec.diagonal_bound
    lines.append(f"  diagonal bound along ({d.ray[0]:g}, {d.ray[1]:g}): "
                 f"(m1, m2) = ({d.m_trans:.3g}, {d.m_rot:.3g})")
    if rec.note is not None:
        lines.append(f"  note: {rec.note}")
    lines.append("  model: rigid")
    return "\n".join(lines)


def _compliant_text(rec):
    c = rec.contact
    how = f"the plant's {rec.substeps} sub-steps"
    lines = [f"Theorem 1 set-up, compliant contact k = {c['stiffness']:g} N/m, c = {c['damping']:g} N s/m "
             f"(model {rec.model}: {how}), algorithm {rec.algorithm}, extra loop delay e = "
             f"{rec.extra_delay} sample(s)"]
    lines += _arm_lines(rec)
    lines.append(f"  largest eigenvalues of the sampled loop: {eig_text(rec.eigenvalues)}")
    lines.append(f"  spectral radius: {rec.spectral_radius:.4f} -> {'stable' if rec.stable else 'UNSTABLE'}")
    return "\n".join(lines + bound_lines(rec, "rigid Theorem 1"))


def _numerical_text(rec):
    lines = [f"Theorem {rec.theorem} set-up, model numerical: exact linearisation of one macro step of the "
             f"simulated loop ({rec.states} states; why: {rec.why_numerical}), algorithm {rec.algorithm}, "
             f"extra loop delay e = {rec.extra_delay} sample(s)",
             "  plant: " + ", ".join(f"{k} = {v}" for k, v in rec.plant.items())]
    lines += _arm_lines(rec, own_form=True)
    lines.append(f"  largest eigenvalues of the macro-step map: {eig_text(rec.eigenvalues)}")
    lines.append(f"  spectral radius: {rec.spectral_radius:.4f} -> {'stable' if rec.stable else 'UNSTABLE'} "
                 f"(finite-difference step {rec.fd_step:g}, two-step agreement {rec.fd_agreement:.1e})")
    lines += bound_lines(rec)
    lines.append("  model: numerical")
    return "\n".join(lines)
