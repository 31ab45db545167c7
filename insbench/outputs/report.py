"""The report of a suite: ``report.md`` and ``figures/*.png`` from its results folder.

Per scenario group (scenario_id) it writes the leaderboard table, the analogues of the seed
paper's Tables 4 and 5 when ConvNets ran, and these figures:

- Figures 8-10: east, north and up against time for one seed (the lowest with positions on
  disk), with a zoom on the start of the scored span;
- Figure 11: the 2-D and 3-D trajectories of that seed, framed on the reference;
- error growth: the 3-D error over the scored span, median and 10-90 % band over seeds;
- the distribution of rmse_3d over seeds per method;
- the Table 5 analogue: training time, parameters and rmse_avg3 per ConvNet depth.

Colours follow the paper (reference red, shallow blue, medium green, deep magenta); every other
method gets a neutral colour and its own line style. Figures are drawn with matplotlib's
object API on an Agg canvas, so no display or global backend is involved.
"""

import json
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from ..learned.architectures import ARCHITECTURES
from ..protocol.metrics import rmse_3d
from ..protocol.protocols import get_protocol
from ..protocol.registry import split_draw
from ..store.atomic import atomic_path, write_text
from ..validation import InputError
from .leaderboard import CLASSICAL_BARS, ROLES, below_floor_flag, scenario_tag
from .style import REFERENCE_COLOR, at_scored, drawing_order, drawn_estimates, method_style

CONVNETS = tuple(f"convnet-{depth}" for depth in ARCHITECTURES)

# The seed paper's numbers (one 3000 s run of its Table 3 IMU), shown beside ours.
PAPER_TABLE4 = {  # RMSE east, north, up, m
    "convnet-shallow": (23.63, 22.10, 81.50),
    "convnet-medium": (5.08, 6.93, 66.47),
    "convnet-deep": (2.39, 6.31, 14.10),
}
PAPER_TABLE5 = {"convnet-shallow": 42.41, "convnet-medium": 26.16, "convnet-deep": 7.60}
AXES = ("east", "north", "up")
_DPI = 110
_ZOOM_FRACTION = 0.1  # of the scored span, from its start: where the methods part ways
_MIN_ZOOM_EPOCHS = 20


class _Track:
    """The positions of one run (tracks/<scenario>/<seed>.npz) and the curves drawn from it."""

    def __init__(self, path):
        with np.load(path) as z:
            self.seed = int(path.stem)
            self.t = z["t"]
            self.truth = z["truth_enu"]
            self.train_idx = z["train_idx"]
            self.test_idx = z["test_idx"]
            self.outages = z["outages"] if "outages" in z.files else np.zeros((0, 2))
            methods = {k[len("enu__") :]: z[k] for k in z.files if k.startswith("enu__")}
            self.estimates = drawn_estimates(
                len(self.t),
                self.test_idx,
                z["ins_enu"],
                methods,
                raw_is_free_ins=not len(self.outages),
            )

    @property
    def temporal(self):
        """True when every scored epoch follows every training epoch."""
        return self.train_idx.max() < self.test_idx.min()

    def scored_error(self, name):
        """3-D error norm (M,) of a method at the scored epochs, or None if it has no estimate."""
        if name not in self.estimates:
            return None
        est = at_scored(*self.estimates[name], self.test_idx)
        return np.linalg.norm(est - self.truth[self.test_idx], axis=1)

    def outage_errors(self, name, length):
        """Horizontal error curves (one per outage of this length and training draw) of a
        method, in the ENU plane of the origin (the tables use the local level at the truth;
        for an outage's few kilometres the two agree to far below the figure's resolution)."""
        which = np.searchsorted(self.outages[:, 1], self.t[self.test_idx] - 1e-9)
        lengths = np.diff(self.outages, axis=1)[:, 0]
        curves = []
        for key in (k for k in self.estimates if split_draw(k)[0] == name):
            est = at_scored(*self.estimates[key], self.test_idx)
            err = np.linalg.norm((est - self.truth[self.test_idx])[:, :2], axis=1)
            curves += [err[which == k] for k in np.flatnonzero(np.isclose(lengths, length))]
        return curves

    def rmse_3d(self, name):
        est = at_scored(*self.estimates[name], self.test_idx)
        return rmse_3d(est - self.truth[self.test_idx])


def _line(ax, x, y, name, label=None):
    color, style = method_style(name)
    ax.plot(x, y, color=color, linestyle=style, linewidth=1.2, label=label or name)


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


def _zoom_window(track):
    """(t_start, t_end) of the zoom: a tenth of the scored span from its start, with a little
    of the training span before it, where the estimates part from the reference."""
    scored = track.t[track.test_idx]
    span = max(_ZOOM_FRACTION * (scored[-1] - scored[0]), _MIN_ZOOM_EPOCHS * np.diff(track.t)[0])
    return max(scored[0] - 0.25 * span, track.t[0]), min(scored[0] + span, track.t[-1])


def component_figure(track, axis):
    """Figures 8-10: one ENU component against time, the whole run and a zoom.

    Parameters
    ----------
    track : _Track
    axis : int
        0 east, 1 north, 2 up.
    """
    fig = _new_figure(11, 7.5)
    full, zoom = fig.subplots(2, 1)
    name = AXES[axis]
    t0, t1 = _zoom_window(track)
    for ax in (full, zoom):
        note = _mark_split(ax, track)
        _reference_line(ax, track.t, track.truth[:, axis])
        for m in drawing_order(track.estimates):
            idx, enu = track.estimates[m]
            _line(ax, track.t[idx], enu[:, axis], m)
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


def trajectory_figure(track):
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
    names = drawing_order(track.estimates)
    for k, m in enumerate(names):
        label = f"{m} ({_fmt_m(track.rmse_3d(m))} m)"
        width = max(2.4 - 0.18 * k, 0.9)
        curves.append(
            (
                label,
                _framed(track.estimates[m][1], lo, hi),
                *method_style(m),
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


def error_growth_figure(tracks):
    """3-D position error over the scored span: median and 10-90 % band over seeds, log scale."""
    fig = _new_figure(11, 6)
    ax = fig.subplots()
    ref = tracks[0]
    t = ref.t[ref.test_idx]
    names = drawing_order({m for tr in tracks for m in tr.estimates})
    for m in names:
        errs = np.array([e for tr in tracks if (e := tr.scored_error(m)) is not None])
        lo, med, hi = np.percentile(errs, [10, 50, 90], axis=0)
        color, _ = method_style(m)
        _line(ax, t, med, m, label=f"{m} (median of {_seeds(len(errs))})")
        ax.fill_between(t, lo, hi, color=color, alpha=0.15, linewidth=0)
    ax.set_yscale("log")
    ax.set_xlabel("time since start of the run (s)")
    ax.set_ylabel("3-D position error (m)")
    ax.set_title("error growth over the scored span (band: 10-90 % of seeds)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize="small")
    return fig


def outage_error_figure(tracks, lengths):
    """Horizontal error against time into the outage, one panel per outage length: median and
    10-90 % band over every outage of that length of every seed, per method, log scale."""
    fig = _new_figure(4.2 * len(lengths) + 2.5, 4.6)
    axes = np.atleast_1d(fig.subplots(1, len(lengths), squeeze=False)[0])
    names = drawing_order({split_draw(m)[0] for tr in tracks for m in tr.estimates})
    for ax, length in zip(axes, lengths, strict=True):
        for m in names:
            curves = [c for tr in tracks for c in tr.outage_errors(m, length)]
            if not curves:
                continue
            lo, med, hi = np.percentile(np.array(curves), [10, 50, 90], axis=0)
            into = np.arange(1, len(med) + 1) * (length / len(med))
            color, _ = method_style(m)
            _line(ax, into, med, m, label=f"{m} ({len(curves)} outages)")
            ax.fill_between(into, lo, hi, color=color, alpha=0.12, linewidth=0)
        ax.set_yscale("log")
        ax.set_title(f"{length:g} s outages")
        ax.set_xlabel("time into the outage (s)")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("horizontal position error (m)")
    handles, labels = axes[-1].get_legend_handles_labels()
    fig.legend(
        handles,
        [lab.split(" (")[0] for lab in labels],
        loc="outside right center",
        fontsize="small",
    )
    fig.suptitle("error growth inside GNSS outages (median, band: 10-90 % of outages)")
    return fig


def rmse_distribution_figure(runs, leaky):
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
        color, _ = method_style(m)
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


def depth_figure(board):
    """Table 5 analogue: training time, parameters and rmse_avg3 per ConvNet depth."""
    rows = board.set_index("method")
    depths = [m for m in CONVNETS if m in rows.index]
    fig = _new_figure(12, 4.2)
    axes = fig.subplots(1, 3)
    colors = [method_style(m)[0] for m in depths]
    labels = [m.removeprefix("convnet-") for m in depths]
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
    rmse_ax.plot(labels, [PAPER_TABLE5[m] for m in depths], "kD", label="paper, Table 5")
    for m in ("raw-ins", "ekf"):
        if m in rows.index and np.isfinite(rows.loc[m, "rmse_avg3"]):
            color, style = method_style(m)
            rmse_ax.axhline(rows.loc[m, "rmse_avg3"], color=color, linestyle=style, label=m)
    rmse_ax.legend(fontsize="small")
    fig.suptitle("ConvNet depth: cost and accuracy (Table 5 analogue)")
    return fig


LEARNED_FAMILIES = {
    "-ekf": "learned velocity in the EKF",
    "-coast": "learned coasting error",
    "-nhc": "learned constraint covariance (AI-IMU)",
}
FAMILY_COLORS = ("#1f77b4", "#9467bd", "#8c564b")
DEPTH_COLORS = ("#2ca02c", "#ff7f0e", "#d62728")  # shallow, medium, deep
DEPTH_AXIS = ("ridge", *ARCHITECTURES)  # the linear control, then the Table 2 depths
BARS = ("ekf", "ekf-nhc", "const-vel", "oracle")


def outage_depth_figure(group):
    """End-of-outage horizontal error (median, 95 % interval) against the regressor (ridge,
    shallow, medium, deep) of each learned family, one panel per outage length, with the
    bars (ekf, ekf-nhc, const-vel) and the oracle as horizontal lines. None without learned
    rows."""
    rows = group.set_index(["method", "outage_s"])
    names = set(group.method)
    families = {
        suffix: label
        for suffix, label in LEARNED_FAMILIES.items()
        if any(_learned_name(d, suffix) in names for d in DEPTH_AXIS)
    }
    if not families:
        return None
    lengths = sorted(group.outage_s.unique())
    fig = _new_figure(3.6 * len(lengths) + 2.5, 4.2)
    axes = np.atleast_1d(fig.subplots(1, len(lengths), squeeze=False)[0])
    x = np.arange(len(DEPTH_AXIS))
    for ax, length in zip(axes, lengths, strict=True):
        for k, (suffix, label) in enumerate(families.items()):
            cells = [
                rows.loc[(_learned_name(d, suffix), length)]
                if (_learned_name(d, suffix), length) in rows.index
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
        for m in BARS:
            if (m, length) in rows.index and np.isfinite(rows.loc[(m, length)].end_h_median):
                color, style = method_style(m)
                ax.axhline(
                    rows.loc[(m, length)].end_h_median, color=color, linestyle=style, label=m
                )
        ax.set_xticks(x, DEPTH_AXIS)
        ax.set_yscale("log")
        ax.set_title(f"{length:g} s outages")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("end-of-outage horizontal error, median (m)")
    handles, labels = axes[-1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", fontsize="small")
    fig.suptitle("learned methods by regressor depth (median and 95 % interval over seeds)")
    return fig


def effect_figure(group):
    """The pre-stated comparisons of one scenario group: each primary row's end error over
    its bar's (the effect as a ratio, log scale: 0.5 halves the error, 2 doubles it, with its
    95 % interval over seeds and training draws) against the outage length, a star where
    Holm's p < 0.05; None without primary rows."""
    primary = group[group.primary.astype(bool) & group.effect_vs_bar_pct.notna()]
    if primary.empty:
        return None
    fig = _new_figure(7.5, 4.4)
    ax = fig.subplots()
    names = drawing_order(set(primary.method))
    lengths = sorted(group.outage_s.unique())
    for k, m in enumerate(names):
        rows = primary[primary.method == m].set_index("outage_s").reindex(lengths)
        x = np.arange(len(lengths)) + 0.07 * (k - 0.5 * (len(names) - 1))
        # A reduction of r % is an error ratio of 1 - r / 100; the interval's ends swap.
        ratio = 1.0 - rows.effect_vs_bar_pct.to_numpy() / 100.0
        lo, hi = (
            1.0 - rows[c].to_numpy() / 100.0 for c in ("effect_ci95_hi_pct", "effect_ci95_lo_pct")
        )
        # Colour by depth, line and marker by family (the learned velocity or constraint).
        depth = next((d for d in ARCHITECTURES if f"-{d}" in m), None)
        color = DEPTH_COLORS[list(ARCHITECTURES).index(depth) % 3] if depth else "0.4"
        hybrid = m.endswith("-ekf")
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
        held = (rows.p_holm < 0.05).to_numpy()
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
    fig.suptitle("pre-stated comparisons: error ratio and 95 % interval (star: Holm p < 0.05)")
    return fig


def _learned_name(depth, suffix):
    return f"ridge{suffix}" if depth == "ridge" else f"convnet-{depth}{suffix}"


def _seeds(n):
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _fmt_m(x):
    """A length in metres for a table: thousands separators when large, 3 digits when small."""
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


def _fmt(x, spec):
    return "-" if x is None or pd.isna(x) else format(x, spec)


def _md_table(header, rows):
    """A markdown table; a '|' inside a cell (an error message, say) is escaped."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _flags(r):
    """The flags of a leaderboard row, of either protocol."""
    outage = get_protocol(r.protocol).per_outage
    flags = []
    if r.reference:
        flags.append("reference (not ranked)")
    if r.leaky:
        flags.append("leaky (not ranked)")
    if getattr(r, "role", "") == "diagnostic":
        flags.append("diagnostic (not ranked)")
    if below_floor_flag(r):
        where = (
            f"at {int(r.below_floor)} of {int(r.floor_pairs)} outage ends"
            if outage
            else f"in {int(r.below_floor)} of {int(r.n_runs)} runs"
        )
        flags.append(
            f"**under the inertial floor** {where} (p = {r.below_floor_p:.2g}): the method uses "
            "a motion prior or information beyond the IMU"
        )
    if outage and r.n_noncausal:
        flags.append(
            f"**not causal** in {int(r.n_noncausal)} of {int(r.n_runs)} runs (its "
            f"estimates moved by up to {r.causal_change_m_max:.3g} m when later data "
            "were withheld): not ranked"
        )
    if r.n_failed:
        flags.append(f"{int(r.n_failed)} of {int(r.n_runs)} runs failed (not ranked)")
    return ", ".join(flags)


def leaderboard_table(group):
    """The markdown leaderboard of one scenario group (rows as in leaderboard.csv)."""
    header = [
        "rank",
        "method",
        "rmse_3d median [95 % CI] (m)",
        "rmse_avg3 (m)",
        "E / N / U (m)",
        "vs raw-ins %",
        "win vs ekf",
        "p vs ekf",
        "params",
        "train s",
        "flags",
    ]
    rows = []
    for r in group.itertuples():
        ci = (
            f"{_fmt_m(r.rmse_3d_median)} [{_fmt_m(r.rmse_3d_ci95_lo)}, {_fmt_m(r.rmse_3d_ci95_hi)}]"
        )
        rows.append(
            [
                _fmt(r.rank, ".0f"),
                f"`{r.method}`",
                ci,
                _fmt_m(r.rmse_avg3),
                " / ".join(_fmt_m(v) for v in (r.rmse_e, r.rmse_n, r.rmse_u)),
                _fmt(r.improvement_vs_raw_pct, ".1f"),
                _fmt(r.win_rate_vs_ekf, ".2f"),
                _fmt(r.p_value_vs_ekf, ".3g"),
                f"{int(r.params):,}",
                _fmt(r.train_s_median, ".2f"),
                _flags(r),
            ]
        )
    return _md_table(header, rows)


def consistency_lines(group):
    """One line per method that returned a position covariance: its NEES over the scored
    epochs against what an honest covariance gives."""
    lines = []
    for r in group.itertuples():
        if pd.notna(r.nees_mean_median):
            lines.append(
                f"- `{r.method}`: mean position NEES {r.nees_mean_median:.3g} (3 if the "
                "covariance is honest, more if over-confident, less if conservative), "
                f"{100 * r.nees_in_band95_median:.0f} % of the scored epochs inside the 95 % "
                "chi-square band (95 % expected); medians over seeds"
            )
    return "\n".join(lines)


def paper_tables(group):
    """Tables 4 and 5 of the paper beside ours, for the ConvNet depths present in the group."""
    rows = group.set_index("method")
    depths = [m for m in CONVNETS if m in rows.index]
    t4 = [
        [
            f"`{m}`",
            *(
                f"{_fmt_m(rows.loc[m, f'rmse_{a}'])} ({p:g})"
                for a, p in zip("enu", PAPER_TABLE4[m], strict=True)
            ),
        ]
        for m in depths
    ]
    t5 = [
        [
            f"`{m}`",
            ARCHITECTURES[m.removeprefix("convnet-")].summary,
            f"{int(rows.loc[m, 'params']):,}",
            _fmt(rows.loc[m, "train_s_median"], ".2f"),
            _fmt(rows.loc[m, "train_cpu_s_median"], ".1f"),
            _fmt(rows.loc[m, "epochs_run_median"], ".0f"),
            _fmt_m(rows.loc[m, "rmse_avg3"]),
            f"{PAPER_TABLE5[m]:g}",
        ]
        for m in depths
    ]
    return (
        "Table 4 analogue: median RMSE over seeds, paper's value in brackets.\n\n"
        + _md_table(["method", "east (m)", "north (m)", "up (m)"], t4)
        + "\n\nTable 5 analogue: the paper's CPU utilization, measured (medians over seeds; "
        "fit wall time, trainer CPU time over all threads, epochs until early stopping).\n\n"
        + _md_table(
            [
                "method",
                "architecture",
                "parameters",
                "fit wall s",
                "train CPU s",
                "epochs",
                "rmse_avg3 (m)",
                "paper rmse_avg3 (m)",
            ],
            t5,
        )
    )


def _load_tracks(out_dir, sid):
    paths = sorted((out_dir / "tracks" / sid).glob("*.npz"), key=lambda p: int(p.stem))
    return [_Track(p) for p in paths]


def _figures(out_dir, sid, group, runs, leaky):
    """Draw and save the figures of one scenario group; yields (caption, relative path) or, for
    what cannot be drawn, (note, None)."""

    def save(stem, fig):
        rel = Path("figures") / f"{sid}__{stem}.png"
        _save(fig, out_dir / rel)
        return rel.as_posix()

    tracks = _load_tracks(out_dir, sid)
    if tracks:
        shown = tracks[0]
        for axis, (num, name) in enumerate(zip((8, 9, 10), AXES, strict=True)):
            yield (
                f"Figure {num} analogue: {name} against time, seed {shown.seed}",
                save(f"fig{num:02d}_{name}", component_figure(shown, axis)),
            )
        yield (
            f"Figure 11 analogue: trajectories, seed {shown.seed}",
            save("fig11_trajectory", trajectory_figure(shown)),
        )
        yield (
            f"Error growth over {_seeds(len(tracks))}",
            save("error_growth", error_growth_figure(tracks)),
        )
    else:
        yield f"No positions under `tracks/{sid}/`: trajectory figures skipped.", None
    mine = None if runs is None else runs[(runs.scenario_id == sid) & (runs.status == "ok")]
    if mine is not None and len(mine):
        yield "rmse_3d per seed", save("rmse_distribution", rmse_distribution_figure(mine, leaky))
    if any(m in set(group.method) for m in CONVNETS):
        yield "Table 5 analogue", save("table5_depth", depth_figure(group))


def group_title(first):
    """The heading of a scenario group, from its first leaderboard row."""
    grade = f"{first.grade}{scenario_tag(first)}"
    rules = get_protocol(first.protocol)
    title = rules.report_title.format(
        family=first.family, grade=grade, split=first.split, duration_s=first.duration_s
    )
    return title + (rules.report_leaky if first.leaky else "")


def _scenario_section(out_dir, sid, group, runs):
    """Markdown of one scenario group; writes its figures."""
    first = group.iloc[0]
    leaky = bool(first.leaky)
    parts = [f"## {group_title(first)}", f"Scenario `{sid}`.{truth_note(first)}"]
    parts += ["### Leaderboard", leaderboard_table(group)]
    consistency = consistency_lines(group)
    if consistency:
        parts += ["### Consistency of the returned covariances", consistency]
    if any(m in set(group.method) for m in CONVNETS):
        parts += ["### The paper's tables", paper_tables(group)]
    parts.append("### Figures")
    for caption, rel in _figures(out_dir, sid, group, runs, leaky):
        parts.append(caption if rel is None else f"![{caption}]({rel})\n\n*{caption}.*")
    recs = sorted((out_dir / "recordings" / sid).glob("*.rrd"), key=lambda p: int(p.stem))
    if recs:
        parts.append(
            "### Recordings\n\nOpen one with `rerun FILE` (or "
            "`python -m insbench view RESULTS_DIR --scenario S --seed N`):"
        )
        parts.append(
            "\n".join(f"- seed {p.stem}: `{p.relative_to(out_dir).as_posix()}`" for p in recs)
        )
    return "\n\n".join(parts)


def outage_table(group):
    """The markdown leaderboard of one outage length (rows as in leaderboard.csv), grouped
    by role (classical, learned, ablation, diagnostic, reference), ranked inside each; a
    learned or ablation row beside the strongest classical filter of its cell."""
    header = [
        "role",
        "rank",
        "method",
        "end horizontal median [95 % CI] (m)",
        "max horiz. (m)",
        "RMS horiz. (m)",
        "end 3-D (m)",
        "drift % of distance",
        "vs ekf %",
        "vs ekf-nhc %",
        "vs pure INS %",
        "bar",
        "effect vs bar % [95 % CI]",
        "p vs bar",
        "p Holm",
        "win vs ekf",
        "p vs ekf",
        "p vs ekf-nhc",
        "NEES",
        "outages",
        "draws",
        "training (s)",
        "flags",
    ]
    order = {role: k for k, role in enumerate(ROLES)}
    group = group.assign(_order=group.role.map(order).fillna(len(order)))
    group = group.sort_values(["_order", "rank", "end_h_median"], na_position="last")
    rows = []
    for r in group.itertuples():
        if r.n_skipped == r.n_runs:
            rows.append([r.role, "", f"`{r.method}`", *["-"] * 19, f"skipped: {r.skip_reason}"])
            continue
        rows.append(
            [
                r.role,
                _fmt(r.rank, ".0f"),
                f"`{r.method}`",
                f"{_fmt_m(r.end_h_median)} [{_fmt_m(r.end_h_ci95_lo)}, {_fmt_m(r.end_h_ci95_hi)}]",
                _fmt_m(r.max_h_median),
                _fmt_m(r.rms_h_median),
                _fmt_m(r.end_3d_median),
                _fmt(r.drift_pct_median, ".2g"),
                _fmt(r.improvement_vs_ekf_pct, ".0f"),
                _fmt(r.improvement_vs_ekf_nhc_pct, ".0f"),
                _fmt(r.improvement_vs_raw_pct, ".0f"),
                f"`{r.bar}`" if isinstance(r.bar, str) and r.bar else "-",
                effect_cell(r),
                _fmt(r.p_value_vs_bar, ".2g"),
                _fmt(r.p_holm, ".2g"),
                _fmt(r.win_rate_vs_ekf, ".2f"),
                _fmt(r.p_value_vs_ekf, ".2g"),
                _fmt(r.p_value_vs_ekf_nhc, ".2g"),
                _fmt(r.nees_mean_median, ".3g"),
                f"{int(r.n_outages)}",
                f"{int(r.n_draws)}",
                _fmt(r.train_s_median, ".0f"),
                _flags(r),
            ]
        )
    return _md_table(header, rows)


def effect_cell(r):
    """'effect [lo, hi]' of a row against its bar, %: positive where its error is smaller."""
    if pd.isna(r.effect_vs_bar_pct):
        return "-"
    return (
        f"{r.effect_vs_bar_pct:+.0f} [{_fmt(r.effect_ci95_lo_pct, '+.0f')}, "
        f"{_fmt(r.effect_ci95_hi_pct, '+.0f')}]"
    )


def primary_table(group):
    """The pre-stated comparisons of one scenario group: each primary row (rows) against its
    bar per outage length (columns), effect [95 % CI] with the Holm-corrected p-value; bold
    where Holm's p < 0.05."""
    group = group[group.primary.astype(bool)]
    lengths = sorted(group.outage_s.unique())
    cells = group.set_index(["method", "outage_s"])
    rows = []
    for m in dict.fromkeys(group.method):
        row = [f"`{m}`"]
        for length in lengths:
            r = cells.loc[(m, length)]
            if pd.isna(r.effect_vs_bar_pct):
                row.append("-")
                continue
            text = f"{effect_cell(r)} vs `{r.bar}`, p<sub>Holm</sub> {_fmt(r.p_holm, '.2g')}"
            if r.n_failed:
                text += f" ({int(r.n_failed)} of {int(r.n_runs)} runs failed: over the rest)"
            row.append(f"**{text}**" if r.p_holm < 0.05 else text)
        spread = cells.loc[m].training_share.median()
        row.append(_fmt(spread, ".2f"))
        rows.append(row)
    header = [
        "method",
        *(f"{x:g} s: effect % [95 % CI]" for x in lengths),
        "training share of the spread",
    ]
    return _md_table(header, rows)


def literature_table(group):
    """The bridging papers' form: max and end-of-outage horizontal error (medians, m) per
    outage length (columns) and method (rows)."""
    lengths = sorted(group.outage_s.unique())
    names = drawing_order(set(group.method))
    cells = group.set_index(["method", "outage_s"])
    rows = []
    for m in names:
        row = [f"`{m}`"]
        for length in lengths:
            r = cells.loc[(m, length)]
            row.append(
                "-"
                if pd.isna(r.max_h_median)
                else f"{_fmt_m(r.max_h_median)} / {_fmt_m(r.end_h_median)}"
            )
        rows.append(row)
    return _md_table(["method", *(f"{x:g} s: max / end (m)" for x in lengths)], rows)


def truth_note(row):
    """What a recorded scenario is scored against, for its section; nothing when simulated."""
    truth = row.get("truth", "simulated")
    if pd.isna(truth) or truth == "simulated":
        return ""
    kind, _, fixes = truth.partition(", ")
    caveat = (
        " (computed from this same IMU: a method can share its errors)"
        if kind.startswith("non-independent")
        else ""
    )
    made = " The fixes were made from the reference with the stated noise." if fixes else ""
    return (
        f" Recorded logs: scored against the log's {kind}{caveat}; its own accuracy is "
        f"{row.truth_sigma_m:g} m, and an error under it is not resolved.{made}"
    )


def _outage_section(out_dir, sid, group, runs):
    """Markdown of one outage-protocol scenario group; writes its figure."""
    first = group.iloc[0]
    parts = [f"## {group_title(first)}", f"Scenario `{sid}`.{truth_note(first)}"]
    if group.primary.astype(bool).any():
        n = int(group.primary.astype(bool).sum())
        parts += [
            "### The pre-stated comparisons",
            f"Each primary row against the strongest classical filter of its cell: the "
            "reduction of the end-of-outage error (median over seeds and training draws "
            "of a seed's mean log-ratio; positive: smaller), its 95 % interval "
            "(bootstrap of seeds and training draws, crossed: each draw's model is "
            "scored on every seed), and the p-value that the row differs from the bar "
            "in every training draw (the largest of the draws' one-sided signed-rank "
            f"p-values over seeds, doubled), Holm-corrected over this group's {n} "
            "comparisons (bold: under 0.05). The training share is how much of the "
            "seed-by-draw variance of the log-ratios is training's (a draw's model) "
            "rather than the seeds'.",
            primary_table(group),
        ]
        effects = effect_figure(group)
        if effects is not None:
            caption = "The pre-stated comparisons: effect against the bar per outage length"
            parts.append(_figure_part(out_dir, f"{sid}__effects", effects, caption))
    for length, by_length in group.groupby("outage_s", sort=True):
        parts += [f"### {length:g} s outages", outage_table(by_length)]
    parts += ["### In the literature's form", literature_table(group)]
    tracks = _load_tracks(out_dir, sid)
    if tracks:
        errors = outage_error_figure(tracks, sorted(group.outage_s.unique()))
        parts += [
            "### Figures",
            _figure_part(
                out_dir,
                f"{sid}__outage_error",
                errors,
                f"Error inside the outages over {_seeds(len(tracks))}",
            ),
        ]
        depth = outage_depth_figure(group)
        if depth is not None:
            caption = "End-of-outage error against the regressor's depth, beside the bars"
            parts.append(_figure_part(out_dir, f"{sid}__outage_depth", depth, caption))
    else:
        parts.append(f"No positions under `tracks/{sid}/`: figures skipped.")
    return "\n\n".join(parts)


def _figure_part(out_dir, stem, fig, caption):
    """Save fig as figures/<stem>.png of the results folder; its markdown with the caption."""
    rel = Path("figures") / f"{stem}.png"
    _save(fig, out_dir / rel)
    return f"![{caption}]({rel.as_posix()})\n\n*{caption}.*"


def precision_line(precision):
    """What each learned method trained in, and why: the manifest's training_precision."""
    by = {}
    for method, p in sorted(precision["methods"].items()):
        by.setdefault(p, []).append(f"`{method}`")
    native = "native" if precision["native_bf16"] else "no native"
    units = ", ".join(precision["bf16_units"]) or "none"
    trained = "; ".join(f"{p} for {', '.join(ms)}" for p, ms in sorted(by.items()))
    return (
        f"{trained or 'no method trains'} (CPU capability {precision['cpu_capability']}, "
        f"{native} bfloat16, units: {units}; 'auto' resolves to {precision['auto']})"
    )


def _header(out_dir, manifest):
    if manifest is None:
        return (
            f"# insbench report: `{out_dir}`\n\nNo manifest.json in this folder: suite "
            "configuration, versions and timings are unknown."
        )
    suite, ex, tm = manifest["suite"], manifest["execution"], manifest["timings"]
    versions = ", ".join(f"{k} {v}" for k, v in manifest["versions"].items() if v)
    lines = [
        f"# insbench report: suite `{suite['name']}`",
        suite.get("description") or "",
        f"- results: `{out_dir}`; suite file: `{suite.get('source', '')}`",
        f"- seeds: {', '.join(map(str, manifest['seeds']))}",
        f"- git commit: `{manifest.get('git_commit') or 'unknown'}`",
        f"- versions: {versions}",
        f"- machine: {manifest['machine'].get('cpu_model') or manifest['machine']['platform']}, "
        f"{manifest['machine']['cpu_count']} cores; "
        f"{ex['workers']} workers x {ex['threads_per_job']} threads ({ex['scheduler']})",
        f"- this invocation: {ex['jobs_run']} runs computed, {ex['jobs_skipped']} reused, "
        f"{len(ex['failed'])} method results failed, {tm['wall_s']:.1f} s wall"
        + (
            f" (estimated {manifest['estimate']['wall_s']:.0f} s)"
            if ex["jobs_run"] and "estimate" in manifest
            else ""
        ),
        _earlier_line(manifest.get("earlier_invocations") or []),
    ]
    precision = manifest.get("training_precision")
    if precision:
        lines.append("- training precision: " + precision_line(precision))
    stated = suite.get("comparisons") or {}
    if stated.get("primary"):
        lines.append(
            f"- pre-stated comparisons: {', '.join(f'`{m}`' for m in stated['primary'])}"
            f" against the strongest of "
            f"{', '.join(f'`{m}`' for m in stated['bars'] or CLASSICAL_BARS)}, "
            "Holm-corrected within each scenario group"
        )
    if suite.get("training_draws", 1) > 1:
        which = "primary" if stated.get("draws") == "primary" else "cross-trained"
        lines.append(
            f"- training draws: {suite['training_draws']} per {which} row and "
            "scenario, independent training sets and initialisations (on recorded "
            "logs the same training logs, other initialisations)"
        )
    if suite.get("salted"):
        lines.append(f"- salted: seed tree hidden, salt fingerprint `{suite['salt_fingerprint']}`")
    models = ex.get("models") or {}
    if any(models.values()):
        lines.append(
            f"- cross-trained models: {models['trained']} trained, {models['reused']} "
            "reused from `models/`"
        )
    return "\n".join(line for line in lines if line)


def _earlier_line(earlier):
    """The earlier invocations of a results folder: those that computed runs, with their
    wall time, commit and machine (a resume's or a rerun's manifest keeps them)."""
    if not earlier:
        return ""
    parts = [
        f"{e['execution']['jobs_run']} runs in {e['timings']['wall_s']:.0f} s wall at "
        f"`{(e.get('git_commit') or 'unknown')[:7]}` on "
        f"{e['machine'].get('cpu_model') or 'an unknown CPU'}"
        + (f" ({e['finished_utc']})" if "finished_utc" in e else "")
        for e in earlier
        if e["execution"]["jobs_run"]
    ]
    done = f"; they computed {'; '.join(parts)}" if parts else ", none computed a run"
    return f"- earlier invocations: {len(earlier)}{done}"


_READING = """\
How to read the tables: errors are estimate minus truth over the scored epochs, in metres.
`rmse_avg3` is the paper's "RMSE average over 3D" (mean of the east, north and up RMSEs);
`rmse_3d` is the RMSE of the 3-D error norm; medians and bootstrap 95 % intervals are over
seeds. Rank is by median `rmse_3d` among honest rows only: reference rows (privileged, e.g. the
noise-only `oracle`) and leaky rows (interleaved split) are shown but never ranked, nor are
methods with failed runs. "Under the inertial floor" marks a method whose `rmse_3d` is under
the oracle's over the seeds (one-sided paired Wilcoxon test, p < 0.05). The oracle is the floor
of correctors that use the IMU alone; a method under it uses a motion prior or information
beyond the IMU (a fact to read, not an accusation); one run under it can be chance.
Consistency: for methods that return a covariance, the median over seeds of the mean position
NEES over the scored epochs (3 if the covariance is honest, larger if over-confident) and of
the share of epochs whose NEES lies in the 95 % band of a 3-dof chi-square (0.95 expected).
`win vs ekf` is the share of seeds on which a method's `rmse_3d` is below the EKF's; `p vs ekf`
is the Wilcoxon signed-rank p-value.

Outage protocol: per outage length, errors are the horizontal (and 3-D) position error at the
outage end, its maximum and RMS over the outage, and the end error over the distance travelled
in it; medians over every outage of that length. The 95 % interval resamples seeds and
training draws (a seed's outages share one IMU unit and one filter, a draw's one model, so
they are not independent); `win vs ekf` counts outages, `p vs ekf` is the signed-rank test
over seeds of a seed's mean log-ratio of the end errors (in every training draw). `vs ekf %` and
`vs pure INS %` are the median's improvement over EKF coasting (the honest bar) and over
`raw-ins`, the INS re-initialised from the aided state and mechanized without sensor-error
correction (the literature's bar). Each learned and ablation row is also held against `bar`,
the strongest classical filter of its cell (`ekf`, `ekf-sf`, the tuned `ekf-nhc` or the
hand-set `ekf-nhc-fixed`, or the suite's own list, whichever has the least median there):
`effect vs bar %` is the median over seeds and training draws of a seed's mean log-ratio of
the end errors, as a reduction (positive: smaller), with its 95 % interval (seeds and draws
resampled, crossed); `p vs bar` the p-value that the row differs from the bar in every
training draw (the largest of the draws' one-sided signed-rank p-values over seeds, doubled);
`p Holm` its Holm correction within the scenario group's pre-stated comparisons (empty for
other rows); `draws` the training draws pooled. `p vs ekf` and `p vs ekf-nhc` are the same
test.
Rows are grouped by role: classical, learned, ablation (a learned row with one part removed or
changed), diagnostic (a test of the simulation, not ranked), reference. Rank is by the median
end error. Every honest method is audited for causality on the first outage of each run (its
estimates there may not change when the fixes after the outage start and the IMU after its end
are withheld); a method that fails the audit is flagged and not ranked."""


def _failures(runs):
    bad = runs[~runs.status.isin(["ok", "skipped"])]
    if bad.empty:
        return ""
    rows = [
        [r.scenario_id, r.seed, f"`{r.method}`", r.status, "" if pd.isna(r.error) else r.error]
        for r in bad.itertuples()
    ]
    return "## Failed runs\n\nTracebacks are in `runs/<scenario>/<seed>/<method>.json`.\n\n" + (
        _md_table(["scenario", "seed", "method", "status", "last line of the error"], rows)
    )


LATER_COLUMNS = {
    "primary": False,
    "n_draws": 1,
    "effect_vs_bar_pct": np.nan,
    "effect_ci95_lo_pct": np.nan,
    "effect_ci95_hi_pct": np.nan,
    "p_holm": np.nan,
    "p_bh": np.nan,
    "training_share": np.nan,
}


def write_report(out_dir):
    """Write ``report.md`` and ``figures/*.png`` of a suite's results folder.

    Parameters
    ----------
    out_dir : path
        Results folder with ``leaderboard.csv`` (required), ``runs.csv``, ``manifest.json`` and
        ``tracks/`` (each optional: what is missing is skipped and said so in the report).

    Returns
    -------
    pathlib.Path
        The report.md written.
    """
    out_dir = Path(out_dir)
    board = _read_table(out_dir / "leaderboard.csv", BOARD_COLUMNS)
    # A leaderboard written before the training draws and the corrected tests: read as one
    # draw, no pre-stated comparison.
    board = board.assign(**{c: v for c, v in LATER_COLUMNS.items() if c not in board})
    runs_path = out_dir / "runs.csv"
    runs = _read_table(runs_path, RUNS_COLUMNS) if runs_path.is_file() else None
    manifest = _read_manifest(out_dir / "manifest.json")
    parts = [_header(out_dir, manifest), _READING]
    if runs is None:
        parts.append("No runs.csv in this folder: per-seed distributions skipped.")
    for sid, group in board.groupby("scenario_id", sort=True):
        if get_protocol(group.protocol.iloc[0]).per_outage:
            parts.append(_outage_section(out_dir, sid, group, runs))
        else:
            parts.append(_scenario_section(out_dir, sid, group, runs))
    if runs is not None:
        parts.append(_failures(runs))
    report = out_dir / "report.md"
    try:
        write_text(report, "\n\n".join(p for p in parts if p) + "\n")
    except OSError as exc:
        raise InputError(
            f"RESULTS_DIR = {str(out_dir)!r}: cannot write {report.name} there ({exc.strerror})"
        ) from None
    return report


# The columns the report reads: a table without them is not insbench's (or is damaged).
BOARD_COLUMNS = ("scenario_id", "protocol", "method", "reference")
RUNS_COLUMNS = ("scenario_id", "seed", "method", "status", "error")
_REBUILD = "rerun the suite command that wrote the folder to rebuild it from the runs"


def _read_table(path, columns):
    """A table of the results folder with the columns the report needs; else one InputError
    naming the file."""
    where = f"RESULTS_DIR = {str(path.parent)!r}"
    if not path.is_file():
        raise InputError(
            f"{where}: no {path.name} there; give the folder a suite printed (results/<suite>/<id>)"
        )
    try:
        table = pd.read_csv(path)
    except (OSError, UnicodeDecodeError, pd.errors.EmptyDataError, pd.errors.ParserError) as exc:
        raise InputError(
            f"{where}: {path.name} is unreadable ({type(exc).__name__}); {_REBUILD}"
        ) from None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise InputError(
            f"{where}: {path.name} is not an insbench table (no column "
            f"{', '.join(missing)}); {_REBUILD}"
        )
    return table


_MANIFEST_KEYS = ("suite", "execution", "timings", "versions", "machine", "seeds")


def _read_manifest(path):
    """The manifest, or None when there is none; a damaged one is one InputError."""
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(
            f"RESULTS_DIR = {str(path.parent)!r}: {path.name} is unreadable "
            f"({type(exc).__name__}); {_REBUILD}"
        ) from None
    if not (isinstance(manifest, dict) and all(k in manifest for k in _MANIFEST_KEYS)):
        raise InputError(
            f"RESULTS_DIR = {str(path.parent)!r}: {path.name} is not an insbench "
            f"manifest; {_REBUILD}"
        )
    return manifest
