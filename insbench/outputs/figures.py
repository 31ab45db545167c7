"""The report's figures, drawn with matplotlib's object API on an Agg canvas (no display or
global backend involved):

- Figures 8-10: east, north and up against time for one seed, with a zoom on the start of the
  scored span; Figure 11: the 2-D and 3-D trajectories of that seed, framed on the reference;
- error growth: the 3-D error over the scored span, median and 10-90 % band over seeds; in
  the outage protocol the horizontal error inside the outages;
- the distribution of rmse_3d over seeds per method;
- the Table 5 analogue: training time, parameters and rmse_avg3 per ConvNet depth; in the
  outage protocol the end error against the regressor's depth, and the pre-stated
  comparisons' effects.

Colours follow the paper (reference red, shallow blue, medium green, deep magenta); every other
method gets a neutral colour and its own line style.
"""

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from ..learned.architectures import ARCHITECTURES
from ..protocol.registry import split_draw
from ..store.atomic import atomic_path
from .style import REFERENCE_COLOR
from .tables import PAPER_TABLE5, _fmt_m, _seeds, convnets

AXES = ("east", "north", "up")
_DPI = 110
_LEGEND_ROWS = 16  # a legend beside a figure gets another column past this many entries
_ZOOM_FRACTION = 0.1  # of the scored span, from its start: where the methods part ways
_MIN_ZOOM_EPOCHS = 20
_MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def _line(ax, x, y, name, look, label=None):
    color, style = look.style(name)
    ax.plot(x, y, color=color, linestyle=style, linewidth=1.2, label=label or name)


def _no_data(ax, reason):
    """Say in an axes that it has nothing to draw, and why, instead of leaving it blank."""
    ax.text(
        0.5,
        0.5,
        f"no data: {reason}",
        transform=ax.transAxes,
        ha="center",
        va="center",
        wrap=True,
        color="0.35",
    )
    ax.set_xticks([])
    ax.set_yticks([])


def _figure_legend(fig, axes, **kwargs):
    """One legend beside the figure of every labelled line of its axes (each label once),
    none where no axes has one."""
    labelled = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labelled.setdefault(label, handle)
    if labelled:
        fig.legend(
            list(labelled.values()),
            list(labelled),
            loc="outside right center",
            ncol=1 + (len(labelled) - 1) // _LEGEND_ROWS,
            **kwargs,
        )


def _reference_line(ax, x, y):
    ax.plot(x, y, color=REFERENCE_COLOR, linewidth=2.0, label="reference")


def _mark_split(ax, track):
    """Shade the scored span; returns a note for the title where the split has no span."""
    if not track.temporal:
        return " (interleaved split: every other epoch scored)"
    t = track.t[track.test_idx]
    ax.axvspan(t[0], t[-1], color="0.92", zorder=0, label="scored span")
    return ""


def _new_figure(width, height):
    return Figure(figsize=(width, height), dpi=_DPI, layout="constrained")


def _save(fig, path):
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def figure_part(out_dir, stem, fig, caption):
    """Save fig as figures/<stem>.png of the results folder; its markdown with the caption."""
    rel = f"figures/{stem}.png"
    _save(fig, out_dir / rel)
    return f"![{caption}]({rel})\n\n*{caption}.*"


def _zoom_window(track):
    """(t_start, t_end) of the zoom: a tenth of the scored span from its start, with a little
    of the training span before it, where the estimates part from the reference."""
    scored = track.t[track.test_idx]
    span = max(_ZOOM_FRACTION * (scored[-1] - scored[0]), _MIN_ZOOM_EPOCHS * np.diff(track.t)[0])
    return max(scored[0] - 0.25 * span, track.t[0]), min(scored[0] + span, track.t[-1])


def component_figure(track, axis, look):
    """Figures 8-10: one ENU component against time, the whole run and a zoom.

    Parameters
    ----------
    track : insbench.outputs.folder._Track
    axis : int
        0 east, 1 north, 2 up.
    look : insbench.outputs.style.Look
        The methods' colours, line styles and drawing order.
    """
    fig = _new_figure(11, 7.5)
    full, zoom = fig.subplots(2, 1)
    name = AXES[axis]
    t0, t1 = _zoom_window(track)
    for ax in (full, zoom):
        note = _mark_split(ax, track)
        _reference_line(ax, track.t, track.truth[:, axis])
        for m in look.order(track.estimates):
            idx, enu = track.estimates[m]
            _line(ax, track.t[idx], enu[:, axis], m, look)
        ax.set_xlabel("time since start (s)")
        ax.set_ylabel(f"{name} (m)")
        ax.grid(alpha=0.3)
    ref = track.truth[(track.t >= t0) & (track.t <= t1), axis]
    pad = max(0.5 * float(np.ptp(ref)), 20.0)
    zoom.set_xlim(t0, t1)
    zoom.set_ylim(ref.min() - pad, ref.max() + pad)
    full.set_title(f"(a) {name} position, seed {track.seed}{note}")
    zoom.set_title(f"(b) zoom: {t0:.0f}-{t1:.0f} s (curves off the scale leave the frame)")
    full.legend(loc="best", fontsize="small", ncol=2)
    return fig


def _framed(enu, lo, hi):
    """Positions with the points outside the box [lo, hi] blanked, so lines stop at the frame."""
    out = np.array(enu, dtype=float)
    out[np.any((out < lo) | (out > hi), axis=1)] = np.nan
    return out


# Markers set lines that run on top of each other apart (a held fix is a single point).
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">", "*")
_MARKS_PER_LINE = 12


def trajectory_figure(track, look):
    """Figure 11: (a) the 2-D (east, north) and (b) the 3-D trajectories, framed on the truth.

    Each method's line carries its own marker, and lines drawn first are wider, so a line that
    runs under another stays visible; the legend has a column of its own.
    """
    lo, hi = track.truth.min(axis=0), track.truth.max(axis=0)
    margin = np.maximum(0.15 * (hi - lo), 50.0)  # per axis: heights span far less than E, N
    lo, hi = lo - margin, hi + margin
    extent = hi - lo
    # The figure is as tall as the map needs at equal scales (within bounds), so the map
    # fills its panel instead of floating in white space.
    map_width_in = 6.5
    height = float(np.clip(map_width_in * extent[1] / extent[0] + 1.6, 4.5, 8.0))
    fig = _new_figure(15, height)
    grid = fig.add_gridspec(1, 3, width_ratios=(3.2, 2.6, 1.4))
    ax2 = fig.add_subplot(grid[0])
    ax3 = fig.add_subplot(grid[1], projection="3d")
    legend_ax = fig.add_subplot(grid[2])
    legend_ax.axis("off")
    curves = [("reference", track.truth, REFERENCE_COLOR, "-", 3.0, None)]
    names = look.order(track.estimates)
    for k, m in enumerate(names):
        label = f"{m} ({_fmt_m(track.rmse_3d(m))} m)"
        width = max(2.4 - 0.18 * k, 0.9)
        curves.append(
            (
                label,
                _framed(track.estimates[m][1], lo, hi),
                *look.style(m),
                width,
                _MARKERS[k % len(_MARKERS)],
            )
        )
    for ax, dims in ((ax2, 2), (ax3, 3)):
        for label, enu, color, style, width, marker in curves:
            every = max(1, len(enu) // _MARKS_PER_LINE)
            ax.plot(
                *enu[:, :dims].T,
                color=color,
                linestyle=style,
                linewidth=width,
                marker=marker,
                markevery=every,
                markersize=5,
                label=label,
            )
        for k, name in enumerate(AXES[:dims]):
            getattr(ax, f"set_{'xyz'[k]}lim")(lo[k], hi[k])
            getattr(ax, f"set_{'xyz'[k]}label")(f"{name} (m)")
    ax2.set_aspect("equal", adjustable="box")
    ax2.grid(alpha=0.3)
    ax2.set_title(f"(a) 2-D trajectory, seed {track.seed}")
    ax3.set_box_aspect((1.0, extent[1] / extent[0], 0.45), zoom=0.95)
    ax3.set_title("(b) 3-D trajectory (up exaggerated)")
    handles, labels = ax2.get_legend_handles_labels()
    legend_ax.legend(
        handles,
        labels,
        loc="center left",
        fontsize="small",
        frameon=False,
        title="scored RMSE 3-D",
        title_fontsize="small",
    )
    return fig


def error_growth_figure(tracks, look):
    """3-D position error over the scored span: median and 10-90 % band over seeds, log scale."""
    fig = _new_figure(11, 6)
    ax = fig.subplots()
    ref = tracks[0]
    t = ref.t[ref.test_idx]
    names = look.order({m for tr in tracks for m in tr.estimates})
    if not names:
        _no_data(ax, "no method's positions in the runs' tracks")
        return fig
    for m in names:
        errs = np.array([e for tr in tracks if (e := tr.scored_error(m)) is not None])
        lo, med, hi = np.percentile(errs, [10, 50, 90], axis=0)
        color, _ = look.style(m)
        _line(ax, t, med, m, look, label=f"{m} (median of {_seeds(len(errs))})")
        ax.fill_between(t, lo, hi, color=color, alpha=0.15, linewidth=0)
    ax.set_yscale("log")
    ax.set_xlabel("time since start of the run (s)")
    ax.set_ylabel("3-D position error (m)")
    ax.set_title("error growth over the scored span (band: 10-90 % of seeds)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize="small")
    return fig


def outage_error_figure(tracks, lengths, look):
    """Horizontal error against time into the outage, one panel per outage length: median and
    10-90 % band over every outage of that length of every seed, per method, log scale."""
    fig = _new_figure(4.2 * len(lengths) + 2.5, 4.6)
    axes = np.atleast_1d(fig.subplots(1, len(lengths), squeeze=False)[0])
    names = look.order({split_draw(m)[0] for tr in tracks for m in tr.estimates})
    for ax, length in zip(axes, lengths, strict=True):
        ax.set_title(f"{length:g} s outages")
        drawn = 0
        for m in names:
            curves = [c for tr in tracks for c in tr.outage_errors(m, length)]
            if not curves:
                continue
            lo, med, hi = np.percentile(np.array(curves), [10, 50, 90], axis=0)
            into = np.arange(1, len(med) + 1) * (length / len(med))
            color, _ = look.style(m)
            _line(ax, into, med, m, look)
            ax.fill_between(into, lo, hi, color=color, alpha=0.12, linewidth=0)
            drawn += 1
        if not drawn:
            _no_data(ax, f"no {length:g} s outage in the runs' tracks")
            continue
        ax.set_yscale("log")
        ax.set_xlabel("time into the outage (s)")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("horizontal position error (m)")
    _figure_legend(fig, axes, fontsize="small")
    fig.suptitle("error growth inside GNSS outages (median, band: 10-90 % of outages)")
    return fig


def rmse_distribution_figure(runs, leaky, look):
    """rmse_3d over seeds per method: box plot with the seeds as points, log scale."""
    ok = runs[runs.status == "ok"]
    medians = ok.groupby("method").rmse_3d.median().sort_values(ascending=False)
    names = list(medians.index)
    fig = _new_figure(10, 1.2 + 0.55 * len(names))
    ax = fig.subplots()
    data = [ok[ok.method == m].rmse_3d.to_numpy() for m in names]
    ax.boxplot(
        data, orientation="horizontal", widths=0.6, showfliers=False, medianprops={"color": "black"}
    )
    gen = np.random.default_rng(0)  # fixed jitter: the same results draw the same figure
    for i, (m, x) in enumerate(zip(names, data, strict=True), start=1):
        color, _ = look.style(m)
        ax.scatter(x, i + gen.uniform(-0.18, 0.18, len(x)), s=14, color=color, alpha=0.8, zorder=3)
    reference = set(ok[ok.reference.astype(bool)].method)
    ax.set_yticks(
        range(1, len(names) + 1),
        [
            f"{m}{' (reference)' if m in reference else ''}, n={len(x)}"
            for m, x in zip(names, data, strict=True)
        ],
    )
    ax.set_xscale("log")
    ax.set_xlabel("rmse_3d over the scored span (m)")
    ax.set_title("rmse_3d per seed" + (" - LEAKY split, not ranked" if leaky else ""))
    ax.grid(alpha=0.3, axis="x", which="both")
    return fig


def depth_figure(board, look):
    """Table 5 analogue: training time, parameters and rmse_avg3 per ConvNet depth, beside the
    pure INS and the baseline (the comparisons' of ``look``)."""
    rows = board.set_index("method")
    by_depth = convnets(board)
    depths = list(by_depth.values())
    fig = _new_figure(12, 4.2)
    axes = fig.subplots(1, 3)
    colors = [look.style(m)[0] for m in depths]
    labels = list(by_depth)
    panels = (  # parameters and errors span decades, training times do not
        ("train_s_median", "training time, median (s)", "linear"),
        ("params", "learned parameters", "log"),
        ("rmse_avg3", "rmse_avg3, median (m)", "log"),
    )
    for ax, (col, ylabel, scale) in zip(axes, panels, strict=True):
        ax.bar(labels, rows.loc[depths, col].to_numpy(dtype=float), color=colors)
        ax.set_xlabel("ConvNet depth")
        ax.set_ylabel(ylabel)
        ax.set_yscale(scale)
        ax.grid(alpha=0.3, axis="y", which="both")
    rmse_ax = axes[2]
    rmse_ax.plot(labels, [PAPER_TABLE5[d] for d in by_depth], "kD", label="paper, Table 5")
    for m in (look.comparisons.pure_ins, look.comparisons.baseline):
        if m in rows.index and np.isfinite(rows.loc[m, "rmse_avg3"]):
            color, style = look.style(m)
            rmse_ax.axhline(rows.loc[m, "rmse_avg3"], color=color, linestyle=style, label=m)
    rmse_ax.legend(fontsize="small")
    fig.suptitle("ConvNet depth: cost and accuracy (Table 5 analogue)")
    return fig


LEARNED_FAMILIES = {  # the families a learned row declares, drawn against the depth
    "velocity-ekf": "learned velocity in the EKF",
    "coast": "learned coasting error",
    "nhc-covariance": "learned constraint covariance (AI-IMU)",
    "hybrid": "learned speed beside the constraint",
}
FAMILY_COLORS = ("#1f77b4", "#9467bd", "#8c564b", "#17becf")
DEPTH_COLORS = ("#2ca02c", "#ff7f0e", "#d62728")  # shallow, medium, deep
DEPTH_AXIS = ("ridge", *ARCHITECTURES)  # the linear control, then the Table 2 depths


def outage_depth_figure(group, look):
    """End-of-outage horizontal error (median, 95 % interval) against the regressor (ridge,
    shallow, medium, deep) of each learned family, one panel per outage length, with the
    comparisons' baseline, constrained filter and floor (of ``look``) as horizontal lines.
    None without learned rows."""
    rows = group.set_index(["method", "outage_s"])
    learned = group[group.role == "learned"]
    name_of = {(r.method_family, r.regressor): r.method for r in learned.itertuples(index=False)}
    families = {
        family: label
        for family, label in LEARNED_FAMILIES.items()
        if any((family, d) in name_of for d in DEPTH_AXIS)
    }
    if not families:
        return None
    c = look.comparisons
    lengths = sorted(group.outage_s.unique())
    fig = _new_figure(3.6 * len(lengths) + 2.5, 4.2)
    axes = np.atleast_1d(fig.subplots(1, len(lengths), squeeze=False)[0])
    x = np.arange(len(DEPTH_AXIS))
    for ax, length in zip(axes, lengths, strict=True):
        for k, (family, label) in enumerate(families.items()):
            cells = [
                rows.loc[(name_of[family, d], length)]
                if (name_of.get((family, d)), length) in rows.index
                else None
                for d in DEPTH_AXIS
            ]
            med = np.array([np.nan if c is None else c.end_h_median for c in cells])
            lo = np.array([np.nan if c is None else c.end_h_ci95_lo for c in cells])
            hi = np.array([np.nan if c is None else c.end_h_ci95_hi for c in cells])
            shift = 0.08 * (k - 0.5 * (len(families) - 1))
            ax.errorbar(
                x + shift,
                med,
                yerr=[med - lo, hi - med],
                marker="o",
                capsize=3,
                label=label,
                color=FAMILY_COLORS[k % len(FAMILY_COLORS)],
            )
        for m in (c.baseline, c.constrained, c.floor):
            if (m, length) in rows.index and np.isfinite(rows.loc[(m, length)].end_h_median):
                color, style = look.style(m)
                ax.axhline(
                    rows.loc[(m, length)].end_h_median, color=color, linestyle=style, label=m
                )
        ax.set_xticks(x, DEPTH_AXIS)
        ax.set_yscale("log")
        ax.set_title(f"{length:g} s outages")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("end-of-outage horizontal error, median (m)")
    _figure_legend(fig, axes, fontsize="small")
    fig.suptitle("learned methods by regressor depth (median and 95 % interval over seeds)")
    return fig


def effect_figure(group, look):
    """The pre-stated comparisons of one scenario group: each primary row's end error over
    its bar's (the effect as a ratio, log scale: 0.5 halves the error, 2 doubles it, with its
    95 % interval over seeds and training draws) against the outage length, a star where
    the p-value adjusted by the suite's procedure is under 0.05; None without primary rows."""
    primary = group[group.primary.astype(bool) & group.effect_vs_bar_pct.notna()]
    if primary.empty:
        return None
    fig = _new_figure(7.5, 4.4)
    ax = fig.subplots()
    names = look.order(primary.method)
    declared = primary.drop_duplicates("method").set_index("method")
    lengths = sorted(group.outage_s.unique())
    for k, m in enumerate(names):
        rows = primary[primary.method == m].set_index("outage_s").reindex(lengths)
        x = np.arange(len(lengths)) + 0.07 * (k - 0.5 * (len(names) - 1))
        # A reduction of r % is an error ratio of 1 - r / 100; the interval's ends swap.
        ratio = 1.0 - rows.effect_vs_bar_pct.to_numpy() / 100.0
        lo, hi = (
            1.0 - rows[c].to_numpy() / 100.0 for c in ("effect_ci95_hi_pct", "effect_ci95_lo_pct")
        )
        # Colour by depth, marker by family (a learned velocity or speed, or the constraint's).
        depth = declared.regressor[m]
        color = (
            DEPTH_COLORS[list(ARCHITECTURES).index(depth) % 3] if depth in ARCHITECTURES else "0.4"
        )
        hybrid = declared.method_family[m] in ("velocity-ekf", "hybrid")
        ax.errorbar(
            x,
            ratio,
            yerr=[ratio - lo, hi - ratio],
            marker="o" if hybrid else "s",
            capsize=3,
            color=color,
            linestyle="--" if hybrid else "-",
            label=m,
        )
        held = (rows.p_adjusted < 0.05).to_numpy()
        ax.plot(x[held], ratio[held], "*", color=color, markersize=13, markeredgecolor="k")
    ax.axhline(1.0, color="k", linewidth=0.8)
    ax.set_yscale("log")
    plain = FuncFormatter(lambda v, _: f"{v:g}")  # ratios read as 0.5, 2, not 5 x 10^-1
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_formatter(plain)
    ax.set_xticks(np.arange(len(lengths)), [f"{x:g} s" for x in lengths])
    ax.set_xlabel("outage length")
    ax.set_ylabel("end error / the bar's (below 1: better)")
    ax.grid(alpha=0.3, which="both")
    fig.legend(loc="outside right center", fontsize="small")
    fig.suptitle("pre-stated comparisons: error ratio and 95 % interval (star: adjusted p < 0.05)")
    return fig


def twin_figure(drift, look):
    """A recorded log's classical rows against its simulated twin's, one panel per log: the
    error at the outage end per outage length, the real log's as points, the twin's median
    as a line with the range of its seeds' medians as a band (twin.drift_comparison)."""
    logs = list(dict.fromkeys(drift.log))
    cols = min(len(logs), 3)
    rows = -(-len(logs) // cols)
    fig = _new_figure(4.0 * cols + 2.5, 3.6 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    order = look.order(set(drift.method))
    markers = {m: _MARKERS[k % len(_MARKERS)] for k, m in enumerate(order)}
    for ax, name in zip(axes, logs, strict=False):
        mine = drift[drift.log == name]
        for m in look.order(set(mine.method)):
            marker = markers[m]
            row = mine[mine.method == m].sort_values("outage_s")
            color, style = look.style(m)
            # The twin hollow on its line, the real log filled: one marker per method.
            ax.plot(
                row.outage_s,
                row.twin_end_h_m,
                color=color,
                linestyle=style,
                marker=marker,
                markerfacecolor="none",
                linewidth=1.2,
                label=m,
            )
            ax.fill_between(
                row.outage_s, row.twin_seed_min_m, row.twin_seed_max_m, color=color, alpha=0.12
            )
            ax.plot(row.outage_s, row.real_end_h_m, marker, color=color, markersize=7)
        ax.set_title(name, fontsize="medium")
        ax.set_xscale("log")
        ax.set_yscale("log")
        lengths = sorted(set(mine.outage_s))
        ax.set_xticks(lengths, [f"{x:g}" for x in lengths])
        ax.minorticks_off()
        ax.set_xlabel("outage length (s)")
        ax.grid(alpha=0.3, which="both")
    for ax in axes[len(logs) :]:
        ax.set_visible(False)
    axes[0].set_ylabel("horizontal error at the outage end (m)")
    _figure_legend(fig, axes, fontsize="small")
    fig.suptitle(
        "real log (filled) against its simulated twin (hollow on the line: median; band: its "
        "seeds' range)"
    )
    return fig
