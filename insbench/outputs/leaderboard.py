"""Aggregate a suite's runs: runs.csv (one row per scenario x seed x method) and
leaderboard.csv (one row per scenario group x method, ranked inside each honest group).

Statistics over seeds: medians with bootstrap 95 % intervals of the median of rmse_3d,
paired comparisons with the EKF on the same seeds (win rate, Wilcoxon signed-rank p-value),
``below_floor``, the runs a method scored under the oracle (the inertial floor) of the same
run, and ``below_floor_p``, the one-sided paired test over seeds that flags a method under
the floor: a fact to read (the method uses a motion prior or information beyond the IMU), not
an accusation. The medians of the position NEES and of its share in the 95 % band score the
consistency of the methods that return a covariance.
Leaky (interleaved-split) rows and reference rows are reported but never ranked.
"""

import zlib

import numpy as np
import pandas as pd
from scipy.stats import wilcoxon

from ..protocol.metrics import METRICS
from ..store.atomic import atomic_path
from ..store.layout import load_result, result_key

GROUP = ["scenario_id", "protocol", "family", "grade", "split", "leaky", "duration_s"]
TIMINGS = ("fit_s", "fit_cpu_s", "predict_s", "predict_cpu_s")
# Trainer records of learned methods (Estimate.info): the paper's Table 5 "CPU utilization",
# measured.
INFO = ("train_wall_s", "train_cpu_s", "epochs_run", "best_epoch", "best_val_loss",
        "infer_ms_per_window")  # fmt: skip
# Metrics whose median over seeds is a leaderboard column under the metric's own name (the
# paper's per-axis RMSEs), and those that get a "_median" suffix.
MEDIANS_AS_IS = ("rmse_e", "rmse_n", "rmse_u", "rmse_avg3", "improvement_vs_raw_pct")
MEDIANS_SUFFIXED = ("final_error", "max_error", "drift_pct", "r95", "r95_3d", "nees_mean",
                    "nees_in_band95")  # fmt: skip
FLOOR_ALPHA = 0.05  # one-sided paired test level for flagging a method below the floor
BOOTSTRAP_RESAMPLES = 2000
FLOOR_METHOD = "oracle"
BASELINE_METHOD = "ekf"


def collect_runs(out_dir, specs):
    """One row per (scenario, seed, method) of the specs, from the stored result files."""
    rows = []
    for spec in specs:
        for method in spec.methods:
            res = load_result(out_dir, spec, method)
            if res is None or res.get("key") != result_key(spec, method):
                # Missing, or computed by other code or for another spec: never aggregated.
                res = {"status": "missing" if res is None else "stale", "metrics": {}, "timing": {}}
            sc = spec.scenario
            row = {
                "scenario_id": spec.scenario_id,
                "protocol": sc.protocol,
                "family": sc.family,
                "grade": sc.grade,
                "split": sc.split,
                "leaky": sc.leaky,
                "duration_s": sc.duration_s,
                "seed": spec.seed,
                "method": method,
                "status": res["status"],
                "reference": bool(res.get("reference", False)),
                "n_params": res.get("n_params", 0),
            }
            row.update({m: res["metrics"].get(m, np.nan) for m in METRICS})
            row.update({t: res["timing"].get(t, np.nan) for t in TIMINGS})
            row.update({k: res.get("info", {}).get(k, np.nan) for k in INFO})
            row["error"] = ((res.get("error") or "").strip().splitlines() or [""])[-1]
            rows.append(row)
    runs = pd.DataFrame(rows)
    floor = runs[(runs.method == FLOOR_METHOD) & (runs.status == "ok")].set_index(
        ["scenario_id", "seed"]
    )["rmse_3d"]
    key = pd.MultiIndex.from_frame(runs[["scenario_id", "seed"]])
    floor_of_run = floor.reindex(key).to_numpy()
    runs["below_floor"] = (
        (runs.method != FLOOR_METHOD) & (runs.status == "ok") & (runs.rmse_3d < floor_of_run)
    )
    return runs


def _below_floor_p(ok, method_rows):
    """One-sided Wilcoxon signed-rank p-value of 'rmse_3d below the oracle's', seed by seed.

    A single run under the oracle proves nothing: the oracle's error is one realisation of a
    noise-driven random walk, and an honest method whose extra error is small lands on
    either side of it. Systematically under it, over seeds, is the signal.
    """
    floor = ok[ok.method == FLOOR_METHOD].set_index("seed")["rmse_3d"]
    mine = method_rows.set_index("seed")["rmse_3d"]
    seeds = mine.index.intersection(floor.index)
    diff = (mine[seeds] - floor[seeds]).to_numpy()
    if method_rows.method.iloc[0] == FLOOR_METHOD or len(diff) < 2 or np.all(diff == 0):
        return np.nan
    return float(wilcoxon(diff, alternative="less").pvalue)


def _bootstrap_median_ci(x, gen):
    if len(x) == 1:
        return float(x[0]), float(x[0])
    draws = gen.choice(x, size=(BOOTSTRAP_RESAMPLES, len(x)), replace=True)
    lo, hi = np.percentile(np.median(draws, axis=1), [2.5, 97.5])
    return float(lo), float(hi)


def _paired_vs_baseline(ok, method_rows):
    """Win rate and Wilcoxon p-value of a method's rmse_3d against the EKF, seed by seed."""
    base = ok[ok.method == BASELINE_METHOD].set_index("seed")["rmse_3d"]
    mine = method_rows.set_index("seed")["rmse_3d"]
    seeds = mine.index.intersection(base.index)
    if method_rows.method.iloc[0] == BASELINE_METHOD or len(seeds) == 0:
        return np.nan, np.nan
    diff = (mine[seeds] - base[seeds]).to_numpy()
    win = float(np.mean(diff < 0))
    if len(diff) < 2 or np.all(diff == 0):
        return win, np.nan if len(diff) < 2 else 1.0
    return win, float(wilcoxon(diff).pvalue)


def leaderboard(runs):
    """One row per (scenario group, method); rank 1..k by median rmse_3d in honest groups."""
    rows = []
    for group_key, group in runs.groupby(GROUP, sort=True, dropna=False):
        ok = group[group.status == "ok"]
        for method, all_rows in group.groupby("method", sort=False):
            mrows = ok[ok.method == method]
            row = dict(zip(GROUP, group_key, strict=True))
            row.update(
                method=method, n_runs=len(all_rows), n_failed=int((all_rows.status != "ok").sum())
            )
            row["reference"] = bool(all_rows.reference.any())
            r3 = mrows.rmse_3d.to_numpy()
            if len(r3):
                # One generator per row, so a row's interval does not depend on the others.
                gen = np.random.default_rng(zlib.crc32(f"{group_key[0]}/{method}".encode()))
                lo, hi = _bootstrap_median_ci(r3, gen)
                win, p = _paired_vs_baseline(ok, mrows)
                p_floor = _below_floor_p(ok, mrows)
            else:
                lo = hi = win = p = p_floor = np.nan
            row.update({m: mrows[m].median() for m in MEDIANS_AS_IS})
            row.update({f"{m}_median": mrows[m].median() for m in MEDIANS_SUFFIXED})
            row.update(
                rmse_3d_mean=mrows.rmse_3d.mean(),
                rmse_3d_median=mrows.rmse_3d.median(),
                rmse_3d_std=mrows.rmse_3d.std(ddof=1)
                if len(r3) > 1
                else 0.0
                if len(r3)
                else np.nan,
                rmse_3d_ci95_lo=lo,
                rmse_3d_ci95_hi=hi,
                win_rate_vs_ekf=win,
                p_value_vs_ekf=p,
                below_floor=int(mrows.below_floor.sum()),
                below_floor_p=p_floor,
                train_s_median=mrows.fit_s.median(),
                train_cpu_s_median=mrows.train_cpu_s.median(),
                epochs_run_median=mrows.epochs_run.median(),
                predict_s_median=mrows.predict_s.median(),
                params=int(all_rows.n_params.max()),
            )
            rows.append(row)
    board = pd.DataFrame(rows)
    # A method with failed runs is not ranked: its median would be over the seeds it survived.
    rankable = (
        ~board.leaky.astype(bool)
        & ~board.reference
        & (board.n_failed == 0)
        & board.rmse_3d_median.notna()
    )
    board["rank"] = pd.array([pd.NA] * len(board), dtype="Int64")
    ranks = board[rankable].groupby("scenario_id").rmse_3d_median.rank(method="first")
    board.loc[rankable, "rank"] = ranks.astype(int).to_numpy()
    return board.sort_values(
        ["scenario_id", "rank", "rmse_3d_median"], na_position="last"
    ).reset_index(drop=True)


def _write_csv(df, path):
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.6g")


def write_tables(out_dir, specs):
    """Write runs.csv and leaderboard.csv into out_dir; returns (runs, board)."""
    runs = collect_runs(out_dir, specs)
    board = leaderboard(runs)
    _write_csv(runs, out_dir / "runs.csv")
    _write_csv(board, out_dir / "leaderboard.csv")
    return runs, board


def format_board(board):
    """A short ranked table per scenario group, for the terminal."""
    lines = []
    for _, group in board.groupby("scenario_id", sort=True):
        first = group.iloc[0]
        tag = "  LEAKY split: not ranked" if first.leaky else ""
        lines.append(f"\n{first.family}/{first.grade}/{first.split}, {first.duration_s:g} s{tag}")
        lines.append(f"  {'rank':>4}  {'method':<18}{'rmse_3d median [95% CI] (m)':>38}"
                     f"{'vs raw %':>10}{'win vs ekf':>11}  flags")  # fmt: skip
        for _, r in group.iterrows():
            flags = []
            if r.reference:
                flags.append("reference")
            if below_floor_flag(r):
                flags.append(f"under the inertial floor (p = {r.below_floor_p:.2g})")
            if r.n_failed:
                flags.append(f"{r.n_failed} failed, not ranked")
            rank = "" if pd.isna(r["rank"]) else str(int(r["rank"]))
            ci = f"{r.rmse_3d_median:.4g} [{r.rmse_3d_ci95_lo:.4g}, {r.rmse_3d_ci95_hi:.4g}]"
            win = "" if pd.isna(r.win_rate_vs_ekf) else f"{r.win_rate_vs_ekf:.2f}"
            lines.append(f"  {rank:>4}  {r.method:<18}{ci:>38}{r.improvement_vs_raw_pct:>10.1f}"
                         f"{win:>11}  {', '.join(flags)}")  # fmt: skip
    return "\n".join(lines)


def below_floor_flag(row):
    """True when a leaderboard row is under the oracle over seeds (paired test, FLOOR_ALPHA)."""
    return bool(pd.notna(row.below_floor_p) and row.below_floor_p < FLOOR_ALPHA)
