"""`rifi review --plot`: the paper's figure layout (Figs. 7-22) from logged runs.

Four panels against time: force and moment (single arm: the measured end-point wrench
``/arm1/wrench``; dual arm: the internal wrench in object axes ``/object/internal_wrench``),
position error (mm) and orientation error (deg) (``/arm1/tracking`` or ``/object/tracking``).
One run: a colour per component, the set-point dashed. Several runs: a colour per run, a line
style per component, the legend from the values in which the runs differ.

Noise floor: a component whose largest magnitude is below NOISE_FLOOR of its SI unit (1e-9 N,
N m, m, rad) is drawn as zero and its legend entry says so with its actual scale ("mx = 0
(|mx| < 1e-9 N m; max 1.5e-15)"); axes never use an offset, and an axes whose data span is
below the floor gets limits of +-1 of the plotted unit around its data, so numerical noise is
never magnified into a signal.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cosim.review.load import ReviewError  # noqa: E402
from cosim.review.report import is_dual_run, legend_labels, missing  # noqa: E402

__all__ = ["NOISE_FLOOR", "plot"]

#: of the SI unit of each signal (N, N m, m, rad): below it, a component is drawn as zero
NOISE_FLOOR = 1e-9

_AX = ("x", "y", "z")
_STYLES = ("-", "--", ":")
_COLORS = ("tab:blue", "tab:orange", "tab:green")


def _panels(run):
    """(t, wrench (N,6) or None, desired (N,6) or None, pe (N,3) or None, oe (N,) or None, label)."""
    dual = is_dual_run(run)
    wt, wr, de = None, None, None
    if dual and "/object/internal_wrench" in run.topics:
        tp = run.topics["/object/internal_wrench"]
        wt, wr, de = tp.time, tp["measured"], tp["desired"]
    elif "/arm1/wrench" in run.topics:
        tp = run.topics["/arm1/wrench"]
        wt, wr, de = tp.time, tp["measured"], tp["measured"] - tp["force_error"]
    track = "/object/tracking" if dual else "/arm1/tracking"
    tt = pe = oe = None
    if track in run.topics:
        tp = run.topics[track]
        tt, pe, oe = tp.time, tp["position_error"], tp["orientation_error"]
    return (wt, wr, de), (tt, pe, oe), "internal (object axes)" if dual else "end-point"


def _nothing(run):
    """Why the run has nothing to draw (cosim.review.report.missing), or None."""
    dual = is_dual_run(run)
    wrench = "/object/internal_wrench" if dual else "/arm1/wrench"
    track = "/object/tracking" if dual else "/arm1/tracking"
    if wrench in run.topics or track in run.topics:
        return None
    return missing(run, wrench)


def _floor(y_si, scale, name, unit):
    """y (SI units) drawn times scale, or zero with the scale said when below the noise floor.
    Returns (values to draw, legend suffix)."""
    y = np.asarray(y_si, dtype=float)
    peak = float(np.nanmax(np.abs(y))) if y.size and np.isfinite(y).any() else 0.0
    if peak < NOISE_FLOOR:
        note = f" = 0 (|{name}| < {NOISE_FLOOR:g} {unit}" + (f"; max {peak:.2g})" if peak else ")")
        return np.zeros_like(y), note
    return y * scale, ""


def _limits(ax, plotted_unit_floor):
    ax.ticklabel_format(axis="y", useOffset=False)
    lo, hi = ax.get_ylim()
    if hi - lo < plotted_unit_floor:
        mid = 0.5 * (hi + lo)
        ax.set_ylim(mid - 1.0, mid + 1.0)


def plot(runs, out) -> Path:
    """Write the figure of one run, or several overlaid; returns the PNG path."""
    if not runs:
        raise ReviewError("--plot: no run to plot")
    empty = {i: _nothing(r) for i, r in enumerate(runs)}
    empty = {i: why for i, why in empty.items() if why is not None}
    if len(empty) == len(runs) and all("is not in the log" in why for why in empty.values()):
        dual = is_dual_run(runs[0])
        raise ReviewError(f"{runs[0].path}: nothing to plot: none of /arm1/wrench, "
                          f"/object/internal_wrench, {'/object/tracking' if dual else '/arm1/tracking'} "
                          "is in the log")
    labels = legend_labels(runs)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    many = len(runs) > 1
    cmap = plt.get_cmap("tab10")
    wlabel, zeros = _draw_runs(ax, [r for i, r in enumerate(runs) if i not in empty], many, cmap,
                               [i for i in range(len(runs)) if i not in empty])
    _dress_axes(ax, wlabel or ("internal (object axes)" if is_dual_run(runs[0]) else "end-point"),
                many and len(empty) < len(runs))
    fig.suptitle(_title(runs, labels, many), fontsize=10)
    if len(empty) == len(runs) and not many:      # nothing at all: the reason on the figure
        import textwrap
        fig.text(0.5, 0.5, "\n".join(textwrap.wrap(empty[0], 90)), ha="center", va="center",
                 fontsize=9, bbox={"facecolor": "white", "edgecolor": "0.6"})
    bottom = _footer(fig, runs, labels, zeros, many, cmap, empty)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _draw_runs(ax, runs, many, cmap, index=None):
    """Draw every run's force, moment, position and orientation errors on the four panels
    (one run: a colour a component; several: a colour a run, a line style a component) and
    the step time.  Returns (the wrench panels' label, {component: [runs, max |x|, unit]}
    of the components drawn as zero when several runs are drawn)."""
    wlabel, zeros = None, {}

    def draw(a, t, y_si, scale, name, unit, color, ls, lw, r_i):
        y, note = _floor(y_si, scale, name, unit)
        a.plot(t, y, ls, color=color, lw=lw, label=None if many else name + note)
        if note and many:
            z = zeros.setdefault(name, [[], 0.0, unit])
            z[0].append(str(r_i + 1))
            z[1] = max(z[1], float(np.nanmax(np.abs(y_si))) if np.isfinite(y_si).any() else 0.0)

    for r_i, run in zip(index if index is not None else range(len(runs)), runs):
        (wt, wr, de), (tt, pe, oe), wl = _panels(run)
        wlabel = wlabel or wl
        for i in range(3):
            color = cmap(r_i % 10) if many else _COLORS[i]
            ls = _STYLES[i] if many else "-"
            if wr is not None:
                for a, j, name, unit in ((ax[0, 0], i, f"f{_AX[i]}", "N"), (ax[0, 1], 3 + i, f"m{_AX[i]}", "N m")):
                    draw(a, wt, wr[:, j], 1.0, name, unit, color, ls, 1.0, r_i)
                    if not many and de is not None and np.any(np.abs(de[:, j]) >= NOISE_FLOOR):
                        a.plot(wt, de[:, j], "--", color=color, lw=0.8)
            if pe is not None:
                draw(ax[1, 0], tt, pe[:, i], 1e3, f"e{_AX[i]}", "m", color, ls, 1.0, r_i)  # in mm
        if pe is not None:
            c = "k" if not many else cmap(r_i % 10)
            draw(ax[1, 0], tt, np.linalg.norm(pe, axis=1), 1e3, "|e|", "m", c, "-", 0.5, r_i)
            draw(ax[1, 1], tt, oe, math.degrees(1.0), "orientation error", "rad", c, "-", 1.0, r_i)
        t_step = run.metrics().get("t_step")
        if t_step is not None:
            for a in ax.flat:
                a.axvline(t_step, color="0.6", lw=0.6, ls=":")
    return wlabel, zeros


def _dress_axes(ax, wlabel, many):
    """Axis labels, grids, limits (no noise magnified) and the panels' legends."""
    from matplotlib.lines import Line2D
    ax[0, 0].set_ylabel(f"{wlabel} force (N)")
    ax[0, 1].set_ylabel(f"{wlabel} moment (N m)")
    ax[1, 0].set_ylabel("position error (mm)")
    ax[1, 1].set_ylabel("orientation error (deg)")
    for a, unit_floor in ((ax[0, 0], NOISE_FLOOR), (ax[0, 1], NOISE_FLOOR),
                          (ax[1, 0], NOISE_FLOOR * 1e3), (ax[1, 1], math.degrees(NOISE_FLOOR))):
        a.grid(True, lw=0.3)
        _limits(a, unit_floor)
    if many:     # line style = component (each panel), colour = run (the figure's legend)
        for a, names in ((ax[0, 0], ("fx", "fy", "fz")), (ax[0, 1], ("mx", "my", "mz")),
                         (ax[1, 0], ("ex", "ey", "ez"))):
            a.legend([Line2D([], [], color="0.3", ls=st) for st in _STYLES], names, loc="best", fontsize=7)
    else:
        for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
            if a.get_legend_handles_labels()[0]:      # a run with no data has none
                a.legend(loc="best", fontsize=7)
        if any(" = 0 (" in ln.get_label() for ln in ax[1, 1].lines):
            ax[1, 1].legend(loc="best", fontsize=7)
    ax[1, 0].set_xlabel("time (s)")
    ax[1, 1].set_xlabel("time (s)")


def _title(runs, labels, many):
    """The figure's title: the runs' files, or one run's description, status and label."""
    if many:
        title = f"{len(runs)} runs"
        files = sorted({Path(str(r.resolved.get("file", ""))).name for r in runs})
        title += ": " + ", ".join(files)
    else:
        ending = runs[0].ending
        ending = ending if len(ending) <= 60 else ending[:57] + "..."
        title = f"{runs[0].resolved.get('description') or runs[0].path.name}  [{ending}]"
        if labels[0] != runs[0].path.stem:
            title += f"\n{labels[0]}"
    return title


def _footer(fig, runs, labels, zeros, many, cmap, empty=None):
    """Below the panels: the note on components drawn as zero, the runs with nothing to draw
    and, for several runs, the legend of their colours.  Returns the height (figure
    fraction) they take."""
    import textwrap
    from matplotlib.lines import Line2D
    bottom, lines = 0.0, []
    if empty and many:
        lines = textwrap.wrap("nothing drawn: " + "; ".join(
            f"run {i + 1} ({why})" for i, why in empty.items()), 170)
        fig.text(0.01, 0.005, "\n".join(lines), fontsize=6.5, va="bottom")
        bottom += 0.018 * len(lines) + 0.01
    if zeros:
        text = (f"drawn as zero (|x| < {NOISE_FLOOR:g} of its SI unit): " + "; ".join(
            f"{name} (run {', '.join(rs)}; max {peak:.2g} {unit})" for name, (rs, peak, unit) in zeros.items()))
        lines = textwrap.wrap(text, 170)
        fig.text(0.01, 0.005 + bottom, "\n".join(lines), fontsize=6.5, va="bottom")
        bottom += 0.018 * len(lines) + 0.01
    if many:
        fig.legend([Line2D([], [], color=cmap(i % 10)) for i in range(len(runs))],
                   [f"{i + 1}: {lab}" for i, lab in enumerate(labels)], loc="lower center",
                   bbox_to_anchor=(0.5, bottom), ncol=1 if len(runs) > 3 else len(runs),
                   fontsize=8, frameon=False)
        bottom += 0.03 * (len(runs) if len(runs) > 3 else 1) + 0.01
    return bottom
