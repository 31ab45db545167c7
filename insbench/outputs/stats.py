"""Statistics of the outage leaderboard: paired effects with intervals over seeds and training
draws, their tests, and the corrections for testing many comparisons at once.

The unit of evidence is the seed: a seed's outages share its IMU unit, its trajectory and the
filter's state, so they are not independent, and every learned model of a training draw is
scored on every seed. A comparison of a row with another on the same runs is made of the
paired log-ratios log(e_row / e_other) of the end errors of the same outages; their mean over a
seed's outages is the unit value u[seed, draw] of each training draw. Then

- the effect is the median of the unit values, as a change of the error,
  100 (1 - exp(median u)) % (positive: the row's error is smaller);
- its 95 % interval is a two-level (nested) bootstrap: seeds resampled with replacement, and
  within each drawn seed its training draws (Davison & Hinkley 1997, sec. 3.8: resampling at
  both stages of a two-stage design);
- the test is Wilcoxon's signed-rank test of the per-seed means of u over the draws (the
  seeds are the independent pairs), so effect and test are of the same kind;
- the spread of u splits into training (between draws of a seed) and seed (between seeds)
  by the one-way random-effects estimator (Searle, Casella & McCulloch 1992, sec. 3.5).
"""

import numpy as np
import pandas as pd
from scipy.stats import false_discovery_control, wilcoxon

BOOTSTRAP_RESAMPLES = 2000
TINY_M = 1e-9  # a floor under end errors: a log-ratio of an exact estimate stays finite


def log_ratios(mine, other):
    """Per-outage log(mine / other) of a row and another on the same runs.

    Parameters
    ----------
    mine : Series indexed by (seed, draw, outage)
    other : Series indexed by (seed, draw, outage)
        The other row; a classical row has draw 0 only, and its outage is then paired with
        the same outage of every draw of ``mine``.

    Returns
    -------
    Series indexed by (seed, draw, outage), over the outages both have.
    """
    if other.index.get_level_values("draw").nunique() == 1:
        other = other.droplevel("draw")
        theirs = other.reindex(mine.index.droplevel("draw")).to_numpy()
    else:
        theirs = other.reindex(mine.index).to_numpy()
    out = pd.Series(np.log(np.maximum(mine.to_numpy(), TINY_M))
                    - np.log(np.maximum(theirs, TINY_M)), index=mine.index)  # fmt: skip
    return out[np.isfinite(out)]


def unit_matrix(ratios):
    """(seeds, U): the unit values u[seed, draw], the mean log-ratio over a seed's outages in
    one training draw, as an (n_seeds, n_draws) array with NaN for a missing draw."""
    units = ratios.groupby(level=["seed", "draw"]).mean().unstack("draw")
    return units.index.to_numpy(), units.to_numpy(dtype=float)


def as_change_pct(log_ratio):
    """A log-ratio of errors as the change it makes, 100 (1 - exp(log_ratio)) %: positive
    where the row's error is smaller."""
    return 100.0 * (1.0 - np.exp(log_ratio))


def nested_bootstrap(U, gen, resamples=BOOTSTRAP_RESAMPLES):
    """Medians of U resampled at two levels: seeds (rows) with replacement, then within each
    drawn seed its draws (its finite entries) with replacement; (resamples,) array."""
    n_seeds, n_draws = U.shape
    # Each seed's finite draws first, so a draw index below its count picks a real draw.
    counts = np.isfinite(U).sum(axis=1)
    packed = np.take_along_axis(U, np.argsort(~np.isfinite(U), axis=1, kind="stable"), axis=1)
    rows = gen.integers(n_seeds, size=(resamples, n_seeds))
    cols = np.floor(gen.random((resamples, n_seeds, n_draws)) * counts[rows][..., None])
    values = packed[rows[..., None], cols.astype(int)]
    return np.median(values.reshape(resamples, -1), axis=1)


def signed_rank_p(x, alternative="two-sided"):
    """Wilcoxon signed-rank p-value of the paired differences x (NaN with fewer than two, 1
    when every one is 0)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return np.nan
    if np.all(x == 0):
        return 1.0
    return float(wilcoxon(x, alternative=alternative).pvalue)


def variance_components(U):
    """(sd_training, sd_seed) of the unit values: the standard deviation between training
    draws of a seed, and between seeds beyond what the draws' mean carries of it (one-way
    random-effects, method of moments, truncated at 0); NaN where it cannot be told (one
    draw, or one seed)."""
    n_draws = np.isfinite(U).sum(axis=1)
    sd_training = sd_seed = np.nan
    several = n_draws >= 2
    within = np.nan
    if several.any():
        within = float(np.mean(np.nanvar(U[several], axis=1, ddof=1)))
        sd_training = np.sqrt(within)
    means = np.nanmean(U, axis=1)
    if len(means) >= 2:
        between = float(np.var(means, ddof=1))
        if np.isfinite(within):
            between -= within * float(np.mean(1.0 / n_draws))
        sd_seed = np.sqrt(max(between, 0.0))
    return sd_training, sd_seed


def paired_effect(mine, other, gen, alternative="two-sided"):
    """A row against another on the same outages.

    Returns
    -------
    dict
        ``effect_pct`` (the median unit value as a change, %), ``ci95_lo_pct`` and
        ``ci95_hi_pct`` (its nested-bootstrap interval, NaN with one seed), ``p`` (Wilcoxon
        signed-rank of the per-seed means, ``alternative`` "less": the row's error smaller),
        ``win_rate`` (the share of outages where the row's error is smaller), ``n_seeds``,
        ``sd_training`` and ``sd_seed`` (of the unit values, log-ratio units), NaN where the two
        share no outage.
    """
    ratios = log_ratios(mine, other)
    if ratios.empty:
        return {"effect_pct": np.nan, "ci95_lo_pct": np.nan, "ci95_hi_pct": np.nan,
                "p": np.nan, "win_rate": np.nan, "n_seeds": 0, "sd_training": np.nan,
                "sd_seed": np.nan}  # fmt: skip
    _, U = unit_matrix(ratios)
    effect = float(np.median(U[np.isfinite(U)]))
    lo = hi = np.nan
    if len(U) > 1:
        # The interval of the log-ratio's median, mapped: a larger ratio is a smaller change.
        hi, lo = as_change_pct(np.percentile(nested_bootstrap(U, gen), [2.5, 97.5]))
    sd_training, sd_seed = variance_components(U)
    return {"effect_pct": float(as_change_pct(effect)), "ci95_lo_pct": float(lo),
            "ci95_hi_pct": float(hi), "p": signed_rank_p(np.nanmean(U, axis=1), alternative),
            "win_rate": float(np.mean(ratios < 0)), "n_seeds": len(U),
            "sd_training": sd_training, "sd_seed": sd_seed}  # fmt: skip


def holm(p):
    """Holm's step-down adjusted p-values (Holm 1979): the i-th smallest of m is
    max over j <= i of min(1, (m - j + 1) p_(j)); NaN entries are not tests and stay NaN."""
    p = np.asarray(p, dtype=float)
    out = np.full_like(p, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    if len(ok):
        order = ok[np.argsort(p[ok], kind="stable")]
        m = len(order)
        stepped = np.minimum(1.0, (m - np.arange(m)) * p[order])
        out[order] = np.maximum.accumulate(stepped)
    return out


def benjamini_hochberg(p):
    """Benjamini-Hochberg adjusted p-values (the false discovery rate's step-up procedure,
    scipy.stats.false_discovery_control); NaN entries stay NaN."""
    p = np.asarray(p, dtype=float)
    out = np.full_like(p, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = false_discovery_control(p[ok], method="bh")
    return out


def cluster_bootstrap_median_ci(values, clusters, gen, resamples=BOOTSTRAP_RESAMPLES):
    """95 % interval of the median over values, resampling whole clusters (seeds); NaN with
    one cluster, where resampling its members would pretend they are independent."""
    unique, cluster = np.unique(clusters, return_inverse=True)
    if len(unique) == 1:
        return np.nan, np.nan
    members = [values[cluster == c] for c in range(len(unique))]
    draws = gen.integers(len(unique), size=(resamples, len(unique)))
    medians = [np.median(np.concatenate([members[c] for c in row])) for row in draws]
    lo, hi = np.percentile(medians, [2.5, 97.5])
    return float(lo), float(hi)
