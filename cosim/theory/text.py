"""Lines of text shared by the theory's records: eigenvalues and bounds."""

from __future__ import annotations

__all__ = ["eig_text", "bound_lines"]



def eig_text(ev):
    """[[re, im], ...] as the text prints eigenvalues."""
    return ", ".join(f"{re:.4g}{im:+.3g}j" if abs(im) > 1e-12 else f"{re:.4g}" for re, im in ev)


def bound_lines(rec, rigid="rigid theory"):
    """The bound lines of a compliant or numerical record: kappa*, the diagonal bound, a note."""
    lines = []
    if "kappa_bound" in rec:
        lines.append(f"  kappa* = {rec['kappa_bound']:.4f} ({rigid}: {rec['kappa_bound_rigid']:.4f})")
    if "diagonal_bound" in rec:
        d = rec["diagonal_bound"]
        lines.append(f"  diagonal bound along ({d['ray'][0]:g}, {d['ray'][1]:g}): scale {d['scale']:.4f}, "
                     f"(m1, m2) = ({d['m_trans']:.3g}, {d['m_rot']:.3g})")
    if "note" in rec:
        lines.append(f"  note: {rec['note']}")
    return lines
