"""The report of a suite: ``report.md`` and ``figures/*.png`` from its results folder.

Per scenario group (scenario_id) the page holds the leaderboard table, the analogues of the
seed paper's Tables 4 and 5 when ConvNets ran (insbench.outputs.tables) and the figures
(insbench.outputs.figures), drawn from the folder's tables and positions
(insbench.outputs.folder).
"""

from pathlib import Path

import pandas as pd

from ..protocol.protocols import get_protocol
from ..store.atomic import write_text
from ..validation import InputError
from .declared import Comparisons, with_declared
from .figures import (
    AXES,
    _save,
    component_figure,
    depth_figure,
    effect_figure,
    error_growth_figure,
    figure_part,
    outage_depth_figure,
    outage_error_figure,
    rmse_distribution_figure,
    trajectory_figure,
)
from .folder import (
    BOARD_COLUMNS,
    LATER_COLUMNS,
    OUTAGES_COLUMNS,
    RUNS_COLUMNS,
    _load_tracks,
    _read_manifest,
    _read_table,
    read_comparisons,
)
from .leaderboard import family_words, nothing_scored, scenario_tag
from .power import ALPHA, sequence_split
from .style import Look
from .tables import (
    _seeds,
    consistency_lines,
    convnets,
    leaderboard_table,
    literature_table,
    md_table,
    outage_table,
    paper_tables,
    primary_table,
    reference_lines,
)
from .twin import twin_section


def _figures(out_dir, sid, group, runs, leaky, look):
    """Draw and save the figures of one scenario group; yields (caption, relative path) or, for
    what cannot be drawn, (note, None)."""

    def save(stem, fig):
        rel = Path("figures") / f"{sid}__{stem}.png"
        _save(fig, out_dir / rel)
        return rel.as_posix()

    tracks = _load_tracks(out_dir, sid, look.comparisons.pure_ins)
    if tracks:
        shown = tracks[0]
        for axis, (num, name) in enumerate(zip((8, 9, 10), AXES, strict=True)):
            yield (
                f"Figure {num} analogue: {name} against time, seed {shown.seed}",
                save(f"fig{num:02d}_{name}", component_figure(shown, axis, look)),
            )
        yield (
            f"Figure 11 analogue: trajectories, seed {shown.seed}",
            save("fig11_trajectory", trajectory_figure(shown, look)),
        )
        yield (
            f"Error growth over {_seeds(len(tracks))}",
            save("error_growth", error_growth_figure(tracks, look)),
        )
    else:
        yield f"No positions under `tracks/{sid}/`: trajectory figures skipped.", None
    mine = None if runs is None else runs[(runs.scenario_id == sid) & (runs.status == "ok")]
    if mine is not None and len(mine):
        yield (
            "rmse_3d per seed",
            save("rmse_distribution", rmse_distribution_figure(mine, leaky, look)),
        )
    if convnets(group):
        yield "Table 5 analogue", save("table5_depth", depth_figure(group, look))


def group_title(first):
    """The heading of a scenario group, from its first leaderboard row."""
    grade = f"{first.grade}{scenario_tag(first)}"
    rules = get_protocol(first.protocol)
    title = rules.report_title.format(
        family=family_words(first), grade=grade, split=first.split, duration_s=first.duration_s
    )
    return title + (rules.report_leaky if first.leaky else "")


def _unscored_section(parts, group):
    """The section of a group where nothing was scored: its ``parts`` so far and the one
    reason (leaderboard.nothing_scored), said once; '' where something was scored."""
    none = nothing_scored(group)
    return "\n\n".join([*parts, none[0].upper() + none[1:] + "."]) if none else ""


def seed_key(path):
    """The order of a seed's file or folder (``3.rrd``, ``runs/<scenario>/3``): by number."""
    return (0, int(path.stem)) if path.stem.isdigit() else (1, path.stem)


def _scenario_section(out_dir, sid, group, runs, look):
    """Markdown of one scenario group; writes its figures."""
    first = group.iloc[0]
    leaky = bool(first.leaky)
    title = group_title(first)
    parts = [f"## {title}", f"Scenario `{sid}`.{truth_note(first)}"]
    if unscored := _unscored_section(parts, group):
        return unscored
    parts += ["### Leaderboard", leaderboard_table(group, look.comparisons)]
    parts.append(reference_lines(group, look.comparisons))
    consistency = consistency_lines(group)
    if consistency:
        parts += ["### Consistency of the returned covariances", consistency]
    if convnets(group):
        parts += ["### The paper's tables", paper_tables(group)]
    parts.append("### Figures")
    for caption, rel in _figures(out_dir, sid, group, runs, leaky, look):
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


def procedure_words(group, comparisons):
    """How a scenario group's primary comparisons were corrected (the comparisons' order):
    the comparisons of its family, those a row skipped left out."""
    stated = group[group.primary.astype(bool) & (group.test_family.fillna("") != "")]
    if comparisons.order == "none":
        return f"by Holm over this group's {len(stated)} comparisons"
    k = sequence_split(comparisons.order, stated.method.nunique())
    split = f" at {ALPHA:g}/{k} (Bonferroni over the {k} rows)" if k > 1 else f" at {ALPHA:g}"
    own = ", each row a family of its own" if comparisons.order == "longest-first-per-row" else ""
    return (
        f"in a fixed sequence per primary row{own}, the longest outage first, each{split}: a "
        "shorter outage is tested only once every longer one rejected"
    )


def _outage_section(out_dir, sid, group, runs, look):
    """Markdown of one outage-protocol scenario group; writes its figure."""
    first = group.iloc[0]
    title = group_title(first)
    parts = [f"## {title}", f"Scenario `{sid}`.{truth_note(first)}"]
    if unscored := _unscored_section(parts, group):
        return unscored
    if group.primary.astype(bool).any():
        c = look.comparisons
        parts += [
            "### The pre-stated comparisons",
            f"Each primary row against the strongest classical filter of its cell: the "
            "reduction of the end-of-outage error (median over seeds and training draws "
            "of a seed's mean log-ratio; positive: smaller), its 95 % interval "
            "(bootstrap of seeds and training draws, crossed: each draw's model is "
            "scored on every seed), and the p-value that the row differs from the bar "
            "in every training draw (the largest of the draws' one-sided signed-rank "
            f"p-values over seeds, doubled), adjusted {procedure_words(group, c)} (bold: "
            f"under {ALPHA:g}). The power is that test's, at the level the procedure gives "
            f"the comparison, to see a {c.power_effect_pct:g} % reduction consistent over "
            "training draws, simulated from the comparison's own seed and training spreads: "
            "an insignificant cell of low power is no evidence that the row and the bar are "
            "alike, only that this design could not tell; of high power, it rules out a "
            "reduction that large. The training share is how much of the seed-by-draw "
            "variance of the log-ratios is training's (a draw's model) rather than the seeds'.",
            primary_table(group),
        ]
        effects = effect_figure(group, look)
        if effects is not None:
            caption = "The pre-stated comparisons: effect against the bar per outage length"
            parts.append(figure_part(out_dir, f"{sid}__effects", effects, caption))
    for length, by_length in group.groupby("outage_s", sort=True):
        parts += [f"### {length:g} s outages", outage_table(by_length, look.comparisons)]
    parts.append(reference_lines(group, look.comparisons))
    parts += ["### In the literature's form", literature_table(group, look)]
    tracks = _load_tracks(out_dir, sid, look.comparisons.pure_ins)
    if tracks:
        errors = outage_error_figure(tracks, sorted(group.outage_s.unique()), look)
        parts += [
            "### Figures",
            figure_part(
                out_dir,
                f"{sid}__outage_error",
                errors,
                f"Error inside the outages over {_seeds(len(tracks))}",
            ),
        ]
        depth = outage_depth_figure(group, look)
        if depth is not None:
            caption = "End-of-outage error against the regressor's depth, beside the bars"
            parts.append(figure_part(out_dir, f"{sid}__outage_depth", depth, caption))
        if group.family.iloc[0] == "recorded":
            # A real drive is worth seeing: where it went and where each row thought it went.
            caption = f"The first log's path ({group.logs.iloc[0].split(' (')[0]}) and the rows'"
            path = trajectory_figure(tracks[0], look)
            parts.append(figure_part(out_dir, f"{sid}__trajectory", path, caption))
    else:
        parts.append(f"No positions under `tracks/{sid}/`: figures skipped.")
    return "\n\n".join(parts)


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
        declared = Comparisons.from_dict(stated)
        how = (
            "Holm-corrected within each scenario group"
            if declared.order == "none"
            else "in a fixed sequence per row and scenario group, the longest outage first"
            + (
                ", each row a family of its own"
                if declared.order == "longest-first-per-row"
                else ""
            )
        )
        lines.append(
            f"- pre-stated comparisons: {', '.join(f'`{m}`' for m in stated['primary'])}"
            f" against the strongest of "
            f"{', '.join(f'`{m}`' for m in declared.classical_bars)}, {how}; power stated "
            f"for a {declared.power_effect_pct:g} % reduction"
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
The flags say first what a row is: the suite's reference rows by their part (baseline, pure
INS, constrained, inertial floor: each group's lines under its table say what each means there)
and what a method states a reader must know of it (the hand-set `ekf-nhc-fixed`). The oracle
gets no fix over the scored span, so on the interleaved split, where filters are given every
other epoch's fix inside the span, they sit far below it: leaky rows, never ranked. The site's
"error growth % of distance" (the paper protocol's `drift_pct`) is the growth of the 3-D error
from the first to the last scored epoch over the distance between them: signed, negative where
the error ends smaller than it began (a filter aided inside the span), not a size.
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
the strongest classical filter of its cell (`ekf`, `ekf-sf`, the tuned `ekf-nhc` (its
constraint's variance scheduled), `ekf-nhc-const` (one constant sigma), the hand-set
`ekf-nhc-fixed`, or the suite's own list, whichever has the least median there):
`effect vs bar %` is the median over seeds and training draws of a seed's mean log-ratio of
the end errors, as a reduction (positive: smaller), with its 95 % interval (seeds and draws
resampled, crossed); `p vs bar` the p-value that the row differs from the bar in every
training draw (the largest of the draws' one-sided signed-rank p-values over seeds, doubled);
`p adjusted` its correction within the scenario group's pre-stated comparisons by the suite's
procedure (Holm over all of them, or a fixed sequence per row, the longest outage first; empty
for other rows, and a comparison the row skipped leaves the family), `power` that test's
simulated power to see the stated reduction consistent over training draws; `draws` the
training draws pooled. `p vs ekf` and `p vs ekf-nhc` are the same
test.
Rows are grouped by role: classical, learned, ablation (a learned row with one part removed or
changed), diagnostic (a test of the simulation, not ranked), reference. Rank is by the median
end error. Every honest method is audited for causality on every outage of each run (its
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
        md_table(["scenario", "seed", "method", "status", "last line of the error"], rows)
    )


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
    if "p_adjusted" not in board:  # written before the declared procedure: Holm's
        board = board.assign(p_adjusted=board.p_holm)
    runs_path = out_dir / "runs.csv"
    runs = _read_table(runs_path, RUNS_COLUMNS) if runs_path.is_file() else None
    manifest = _read_manifest(out_dir / "manifest.json")
    # What each method declares, from runs.csv where it has it (insbench.outputs.declared).
    board = with_declared(board, runs)
    look = Look.of(board, read_comparisons(manifest))
    parts = [_header(out_dir, manifest), _READING]
    if runs is None:
        parts.append("No runs.csv in this folder: per-seed distributions skipped.")
    for sid, group in board.groupby("scenario_id", sort=True):
        if get_protocol(group.protocol.iloc[0]).per_outage:
            parts.append(_outage_section(out_dir, sid, group, runs, look))
        else:
            parts.append(_scenario_section(out_dir, sid, group, runs, look))
    outages_path = out_dir / "outages.csv"
    if outages_path.is_file():
        outages = _read_table(outages_path, OUTAGES_COLUMNS)
        parts.append(twin_section(out_dir, board, outages, look))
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
