"""Paired comparison of two suites' results on the same runs: does a lever (bf16 training,
say) move the results by less than their seed-to-seed spread?

Runs are paired by scenario id, seed and method (the same scenario and seed simulate the
same run in both). Per scenario and method (and outage length in the outage protocol) it
reports the mean of the reference and the candidate over the shared seeds, the mean paired
difference, the reference's seed-to-seed standard deviation, their ratio, and the Wilcoxon
signed-rank p-value of the paired differences. The paper protocol is compared on rmse_3d,
the outage protocol on each run's median horizontal error at the end of its outages of a
length (end_h; the leaderboard's statistic). A lever is kept when |difference| < spread in
every cell; methods it does not touch must show a difference of exactly 0, which checks the
pairing.

Usage::

    python benchmarks/paired_results.py REFERENCE_DIR CANDIDATE_DIR [--methods a,b] [--csv F]
"""

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import wilcoxon


def _paper(folder):
    runs = pd.read_csv(Path(folder) / "runs.csv")
    runs = runs[(runs.protocol == "paper") & (runs.status == "ok")]
    return runs.assign(outage_s=np.nan)[["scenario_id", "method", "outage_s", "seed", "rmse_3d"]]


def _outage(folder):
    path = Path(folder) / "outages.csv"
    if not path.exists():
        return pd.DataFrame(columns=["scenario_id", "method", "outage_s", "seed", "end_h"])
    rows = pd.read_csv(path)
    keys = ["scenario_id", "method", "outage_s", "seed"]
    return rows.groupby(keys, as_index=False)["end_h"].median()


def compare(reference, candidate, methods=None):
    """One row per (scenario, method, outage length) of the paired comparison."""
    out = []
    for read, metric in ((_paper, "rmse_3d"), (_outage, "end_h")):
        ref, cand = read(reference), read(candidate)
        keys = ["scenario_id", "method", "outage_s", "seed"]
        both = ref.merge(cand, on=keys, suffixes=("_ref", "_cand"))
        if methods:
            both = both[both.method.isin(methods)]
        for (sid, method, length), cell in both.groupby(keys[:3], dropna=False):
            a, b = cell[f"{metric}_ref"].to_numpy(), cell[f"{metric}_cand"].to_numpy()
            diff = b - a
            spread = a.std(ddof=1) if len(a) > 1 else np.nan
            moved = np.any(diff != 0)
            out.append(
                {
                    "scenario_id": sid,
                    "method": method,
                    "outage_s": length,
                    "metric": metric,
                    "n_seeds": len(a),
                    "reference_mean": a.mean(),
                    "candidate_mean": b.mean(),
                    "mean_difference": diff.mean(),
                    "reference_std": spread,
                    "difference_over_spread": abs(diff.mean()) / spread if spread else np.nan,
                    "p_wilcoxon": wilcoxon(a, b).pvalue if moved and len(a) > 5 else np.nan,
                    "identical": not moved,
                }
            )
    return pd.DataFrame(out)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reference", help="results folder of the reference (e.g. float32)")
    parser.add_argument("candidate", help="results folder of the candidate (e.g. bf16)")
    parser.add_argument("--methods", help="comma-separated methods to compare (default all)")
    parser.add_argument("--csv", help="write the table here")
    args = parser.parse_args(argv)
    table = compare(args.reference, args.candidate, args.methods and args.methods.split(","))
    if args.csv:
        table.to_csv(args.csv, index=False)
    moved = table[~table.identical]
    print(
        f"{len(table)} cells paired, {int(table.identical.sum())} identical; "
        f"{len(moved)} moved, of which {int((moved.difference_over_spread >= 1).sum())} by "
        "at least the reference's seed-to-seed spread"
    )
    if len(moved):
        summary = moved.groupby("method").agg(
            cells=("difference_over_spread", "size"),
            median_ratio=("difference_over_spread", "median"),
            max_ratio=("difference_over_spread", "max"),
            p_below_005=("p_wilcoxon", lambda p: int((p < 0.05).sum())),
            mean_rel_change_pct=(
                "mean_difference",
                lambda d: 100 * np.median(d / moved.loc[d.index, "reference_mean"]),
            ),
        )
        print(summary.to_string(float_format=lambda v: f"{v:.3g}"))


if __name__ == "__main__":
    main()
