"""Plots of a sweep table (matplotlib, Agg): a heat map for two swept values with the
theory's stability boundary over it, a line plot for one.

The value shown is the sweep file's ``plot`` column, else ``bound.value`` for a bound sweep,
else ``stability.ratio`` (A_last / A_first of cosim.review.metrics: < 0.2 is a decaying force error),
else ``theory.spectral_radius``.  The boundary is the contour spectral radius = 1 of
cosim.theory.predict at the points (for a bound sweep: the theory's bound, as a line).
More than two swept values: the first two, averaged over the others (the title says so).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["plot_sweep", "plot_column"]

RADIUS = "theory.spectral_radius"


def plot_column(spec, rows):
    if spec.plot:
        return spec.plot
    cols = set().union(*(r.keys() for r in rows))
    for c in ("bound.value", "stability.ratio", RADIUS):
        if c in cols and any(_num(r.get(c)) for r in rows):
            return c
    return RADIUS


def _num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v is not None \
        and math.isfinite(v)


def _numeric_axes(spec, rows):
    """Swept names whose values are numbers and take more than one value."""
    out = []
    for k in spec.swept:
        vals = [r.get(k) for r in rows]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals) \
                and len(set(vals)) > 1:
            out.append(k)
    return out


def _log_axis(vals):
    v = np.asarray(vals, dtype=float)
    return bool(np.all(v > 0) and v.max() / v.min() > 50)


def _mean_by(rows, keys, col):
    """{(values of keys): mean of col over the rows with those values (finite ones)}."""
    acc = {}
    for r in rows:
        acc.setdefault(tuple(r.get(k) for k in keys), []).append(r.get(col))
    out = {}
    for k, vs in acc.items():
        f = [float(v) for v in vs if _num(v)]
        out[k] = float(np.mean(f)) if f else math.nan
    return out


def plot_sweep(spec, rows, out_dir):
    """Write the sweep's plot(s) into out_dir; returns the paths written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cosim.output import PNG, atomic
    axes = _numeric_axes(spec, rows)
    col = plot_column(spec, rows)
    out_dir = Path(out_dir)
    if not axes or not any(_num(r.get(col)) for r in rows):
        return []
    others = [k for k in spec.swept if k not in axes[:2]]
    note = f" (mean over {', '.join(others)})" if others else ""
    if len(axes) == 1:
        path = out_dir / "line.png"
        with atomic(path, PNG) as tmp:                    # cosim.output's rule
            _line(plt, spec, rows, axes[0], col, note, tmp)
    else:
        path = out_dir / "heatmap.png"
        with atomic(path, PNG) as tmp:
            _heat(plt, spec, rows, axes[0], axes[1], col, note, tmp)
    return [path]


def _line(plt, spec, rows, x, col, note, path):
    m = _mean_by(rows, [x], col)
    r = _mean_by(rows, [x], RADIUS)
    xs = sorted(k[0] for k in m)
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    y = [m[(v,)] for v in xs]
    a1.plot(xs, y, "o-", label=col)
    if col == "bound.value":
        tb = _mean_by(rows, [x], "theory.bound")
        a1.plot(xs, [tb[(v,)] for v in xs], "k--", label="theory bound")
        a1.legend()
    failed = [float(row[x]) for row in rows if row.get("status") not in ("completed", "diverged")]
    if failed:
        a1.plot(failed, [np.nanmin(y) if np.isfinite(np.nanmin(y)) else 0] * len(failed),
                "rx", label="failed")
        a1.legend()
    if col == "stability.ratio" and all(v > 0 for v in y if _num(v)):
        a1.set_yscale("log")
    a1.set_ylabel(col)
    a1.set_title(f"{spec.path.name}: {col}{note}")
    a2.plot(xs, [r[(v,)] for v in xs], "s-", color="C1")
    a2.axhline(1.0, color="k", ls="--", lw=1, label="spectral radius = 1 (stability boundary)")
    a2.set_ylabel("theory spectral radius")
    a2.set_xlabel(x)
    a2.legend()
    if _log_axis(xs):
        a2.set_xscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _heat(plt, spec, rows, x, y, col, note, path):
    from matplotlib.colors import LogNorm
    m = _mean_by(rows, [x, y], col)
    r = _mean_by(rows, [x, y], RADIUS)
    xs = sorted({k[0] for k in m})
    ys = sorted({k[1] for k in m})
    Z = np.array([[m.get((a, b), math.nan) for a in xs] for b in ys])
    R = np.array([[r.get((a, b), math.nan) for a in xs] for b in ys])
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    finite = Z[np.isfinite(Z)]
    norm = LogNorm(vmin=max(finite.min(), 1e-6 * finite.max()), vmax=finite.max()) \
        if col == "stability.ratio" and finite.size and finite.max() > 0 and \
        finite.max() / max(finite[finite > 0].min(), 1e-300) > 20 else None
    grid_full = len(m) == len(xs) * len(ys) and len(xs) > 1 and len(ys) > 1
    if grid_full:
        mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(Z), shading="nearest",
                             cmap="viridis", norm=norm)
    else:                                   # random samples: a scatter, coloured
        mesh = ax.scatter([k[0] for k in m], [k[1] for k in m], c=list(m.values()),
                          cmap="viridis", norm=norm, s=40)
    fig.colorbar(mesh, ax=ax, label=col)
    bad = [(row[x], row[y]) for row in rows if row.get("status") not in ("completed", "diverged")]
    if bad:
        ax.plot(*zip(*bad), "rx", ms=10, mew=2, label="failed")
    # a diverged run has no finite ratio (left blank by the colour map): marked instead
    div = [(row[x], row[y]) for row in rows if row.get("status") == "diverged"]
    if div:
        ax.plot(*zip(*div), "r^", ms=9, label="diverged (stop condition)")
    if col == "stability.ratio":
        unstable = [(row[x], row[y]) for row in rows if row.get("stability.stable") is False]
        if unstable:
            ax.plot(*zip(*unstable), "wo", mfc="none", ms=9, label="simulated unstable")
    # the theory's boundary: spectral radius = 1 (or the theory's bound for a bound sweep)
    if col == "bound.value":
        tb = _mean_by(rows, [x, y], "theory.bound")
        T = np.array([[tb.get((a, b), math.nan) for a in xs] for b in ys])
        if grid_full and np.isfinite(T).sum() >= 4:
            cs = ax.contour(xs, ys, T, colors="w", linewidths=1)
            ax.clabel(cs, fmt="theory %.3g", fontsize=7)
    elif np.isfinite(R).any() and np.nanmin(R) < 1.0 < np.nanmax(R):
        try:
            if grid_full:
                ax.contour(xs, ys, R, levels=[1.0], colors="r", linewidths=2)
            else:
                ks = [k for k, v in r.items() if _num(v)]
                ax.tricontour([k[0] for k in ks], [k[1] for k in ks], [r[k] for k in ks],
                              levels=[1.0], colors="r", linewidths=2)
            ax.plot([], [], "r-", lw=2, label="theory: spectral radius = 1")
        except (ValueError, RuntimeError):   # too few points for a contour
            pass
    if _log_axis(xs):
        ax.set_xscale("log")
    if _log_axis(ys):
        ax.set_yscale("log")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f"{spec.path.name}: {col}{note}", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8, framealpha=0.7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
