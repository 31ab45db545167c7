"""The report's markdown tables: the leaderboards of both protocols, the pre-stated
comparisons, the literature's form of the outage results, the consistency lines and the
analogues of the seed paper's Tables 4 and 5 (with the paper's numbers beside ours)."""

import numpy as np
import pandas as pd

from ..learned.architectures import ARCHITECTURES
from ..protocol.api import ROLES
from ..protocol.protocols import get_protocol
from .declared import STATED, method_words, reference_words
from .leaderboard import below_floor_flag
from .power import ALPHA

# The seed paper's numbers (one 3000 s run of its Table 3 IMU) by Table 2 depth, shown beside
# ours.
PAPER_TABLE4 = {  # RMSE east, north, up, m
    "shallow": (23.63, 22.10, 81.50),
    "medium": (5.08, 6.93, 66.47),
    "deep": (2.39, 6.31, 14.10),
}
PAPER_TABLE5 = {"shallow": 42.41, "medium": 26.16, "deep": 7.60}


def convnets(group):
    """{Table 2 depth: method} of the paper's ConvNets in a leaderboard group (its learned rows
    of the window family with a Table 2 depth, as they declare), in Table 2's order."""
    mine = group[(group.role == "learned") & (group.method_family == "window")]
    by_depth = dict(zip(mine.regressor, mine.method, strict=True))
    return {d: by_depth[d] for d in ARCHITECTURES if d in by_depth}


def _seeds(n):
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _fmt_m(x):
    """A length in metres for a table: thousands separators when large, 3 digits when small."""
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


def _fmt(x, spec):
    return "-" if x is None or pd.isna(x) else format(x, spec)


def md_table(header, rows):
    """A markdown table; a '|' inside a cell (an error message, say) is escaped."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _flags(r, comparisons=STATED):
    """The flags of a leaderboard row, of either protocol: first what the row is (the
    reference row of the comparisons it is, the caveat its method states), then why it is not
    ranked or what its numbers show."""
    outage = get_protocol(r.protocol).per_outage
    flags = []
    if words := reference_words(r.method, comparisons):
        flags.append(words[0])
    if caveat := method_words(r.method)[1]:
        tag, why = caveat
        flags.append(f"**{tag}**: {why}" if why else tag)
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
    if outage and not r.n_outages and isinstance(r.skip_reason, str) and r.skip_reason:
        flags.append(r.skip_reason)  # no outage of the length was placed (a short log)
    return ", ".join(flags)


def leaderboard_table(group, comparisons=STATED):
    """The markdown leaderboard of one scenario group (rows as in leaderboard.csv; the paired
    columns against the comparisons' baseline)."""
    header = [
        "rank",
        "method",
        "rmse_3d median [95 % CI] (m)",
        "rmse_avg3 (m)",
        "E / N / U (m)",
        "vs raw-ins %",
        f"win vs {comparisons.baseline}",
        f"p vs {comparisons.baseline}",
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
                _flags(r, comparisons),
            ]
        )
    return md_table(header, rows)


def reference_lines(group, comparisons=STATED):
    """One line per reference row of the comparisons in a group: what it is, so that a row
    above or below it reads right (why a filter given fixes can sit under the floor)."""
    lines = []
    for method in dict.fromkeys(group.method):
        if words := reference_words(method, comparisons):
            lines.append(f"- `{method}`, {words[0]}: {words[1]}.")
    return "\n".join(lines)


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
    depths = convnets(group)
    t4 = [
        [
            f"`{m}`",
            *(
                f"{_fmt_m(rows.loc[m, f'rmse_{a}'])} ({p:g})"
                for a, p in zip("enu", PAPER_TABLE4[d], strict=True)
            ),
        ]
        for d, m in depths.items()
    ]
    t5 = [
        [
            f"`{m}`",
            ARCHITECTURES[d].summary,
            f"{int(rows.loc[m, 'params']):,}",
            _fmt(rows.loc[m, "train_s_median"], ".2f"),
            _fmt(rows.loc[m, "train_cpu_s_median"], ".1f"),
            _fmt(rows.loc[m, "epochs_run_median"], ".0f"),
            _fmt_m(rows.loc[m, "rmse_avg3"]),
            f"{PAPER_TABLE5[d]:g}",
        ]
        for d, m in depths.items()
    ]
    return (
        "Table 4 analogue: median RMSE over seeds, paper's value in brackets.\n\n"
        + md_table(["method", "east (m)", "north (m)", "up (m)"], t4)
        + "\n\nTable 5 analogue: the paper's CPU utilization, measured (medians over seeds; "
        "fit wall time, trainer CPU time over all threads, epochs until early stopping).\n\n"
        + md_table(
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


def outage_table(group, comparisons=STATED):
    """The markdown leaderboard of one outage length (rows as in leaderboard.csv), grouped
    by role (classical, learned, ablation, diagnostic, reference), ranked inside each; a
    learned or ablation row beside the strongest classical filter of its cell; the paired
    columns against the comparisons' baseline and constrained filter."""
    baseline, constrained = comparisons.baseline, comparisons.constrained
    header = [
        "role",
        "rank",
        "method",
        "end horizontal median [95 % CI] (m)",
        "max horiz. (m)",
        "RMS horiz. (m)",
        "end 3-D (m)",
        "drift % of distance",
        f"vs {baseline} %",
        f"vs {constrained} %",
        "vs pure INS %",
        "bar",
        "effect vs bar % [95 % CI]",
        "p vs bar",
        "p adjusted",
        "power",
        f"win vs {baseline}",
        f"p vs {baseline}",
        f"p vs {constrained}",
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
            rows.append([r.role, "", f"`{r.method}`", *["-"] * 20, f"skipped: {r.skip_reason}"])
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
                _fmt(r.p_adjusted, ".2g"),
                _fmt(r.power, ".0%"),
                _fmt(r.win_rate_vs_ekf, ".2f"),
                _fmt(r.p_value_vs_ekf, ".2g"),
                _fmt(r.p_value_vs_ekf_nhc, ".2g"),
                _fmt(r.nees_mean_median, ".3g"),
                f"{int(r.n_outages)}",
                f"{int(r.n_draws)}",
                _fmt(r.train_s_median, ".0f"),
                _flags(r, comparisons),
            ]
        )
    return md_table(header, rows)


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
    bar per outage length (columns), effect [95 % CI] with the p-value adjusted by the suite's
    procedure and the test's power; bold where the adjusted p < ALPHA."""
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
            text = (
                f"{effect_cell(r)} vs `{r.bar}`, p<sub>adj</sub> {_fmt(r.p_adjusted, '.2g')}, "
                f"power {_fmt(r.power, '.0%')}"
            )
            if r.n_failed:
                text += f" ({int(r.n_failed)} of {int(r.n_runs)} runs failed: over the rest)"
            row.append(f"**{text}**" if r.p_adjusted < ALPHA else text)
        spread = cells.loc[m].training_share.median()
        row.append(_fmt(spread, ".2f"))
        rows.append(row)
    header = [
        "method",
        *(f"{x:g} s: effect % [95 % CI]" for x in lengths),
        "training share of the spread",
    ]
    return md_table(header, rows)


def literature_table(group, look):
    """The bridging papers' form: max and end-of-outage horizontal error (medians, m) per
    outage length (columns) and method (rows, in the figures' order: ``look``, a
    insbench.outputs.style.Look)."""
    lengths = sorted(group.outage_s.unique())
    names = look.order(group.method)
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
    return md_table(["method", *(f"{x:g} s: max / end (m)" for x in lengths)], rows)
