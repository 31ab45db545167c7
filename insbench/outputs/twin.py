"""The simulator held against real IMUs: a recorded log's scenario group beside its simulated
twin's (the log's route with the log's own described IMU, ``sensor = "log"``: family
twin-NAME; docs/data.md), the pairs found by the log's content (its run.toml digest, which
the records keep), not by its folder's name.

Two readings, each real beside twin with their ratio: the classical rows' median error at
the outage end per outage length (the twin's over its seeds, the real log's over its own
outages), and the Allan deviation of the two IMUs where the reference stands still, per
triad, axis and averaging time (``Run.facts``' ``standstill_allan``). Where the two are more
than TWIN_FACTOR apart the report says so in words: the simulator (or the description it was
given) does not hold for that sensor there.
"""

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..store.records import ResultRecord
from .figures import figure_part, twin_figure
from .tables import md_table

TWIN_FACTOR = 2.0
AXES = ("x", "y", "z")


def _seed_records(out_dir, sid):
    """{seed: the first readable ResultRecord of that seed} of a scenario group."""
    out = {}
    for seed_dir in (Path(out_dir) / "runs" / sid).glob("*/"):
        for path in sorted(seed_dir.glob("*.json")):
            try:
                out[int(seed_dir.name)] = ResultRecord.from_json(json.loads(path.read_text()))
                break
            except (OSError, UnicodeDecodeError, ValueError, AttributeError, TypeError):
                continue  # damaged: the suite sets it aside on its next invocation
    return dict(sorted(out.items()))


def _standstill(record):
    """A record's run facts' standstill Allan deviation (None where it has none)."""
    return (record.run or {}).get("standstill_allan")


def _at(facts, triad, taus):
    """(T, 3) Allan deviation of a triad at taus, from ``standstill_allan`` facts."""
    row = {tau: k for k, tau in enumerate(facts["taus_s"])}
    return np.array([facts[triad][row[tau]] for tau in taus])


def twin_pairs(records):
    """[(log name, real scenario_id, the log's seed there, twin scenario_id)]: each recorded
    log of an outage-protocol group (run k of a group on logs is log k; the first group that
    scores it) with each twin group of that log's route (same content digest), in order;
    ``records``: {scenario_id: _seed_records of that group}."""
    logs, twins = [], []
    for sid, by_seed in records.items():
        scenario = next(iter(by_seed.values())).scenario if by_seed else {}
        for seed, digest in enumerate(scenario.get("data_sha256", ())):
            logs.append((sid, seed, digest, Path(scenario["data"][seed]).name))
        if scenario.get("sensor") == "log" and "route_sha256" in scenario:
            twins.append((sid, scenario["route_sha256"]))
    # A log scored in several groups (its learned rows trained two ways) has the same
    # classical rows in each: its first group stands for it.
    first = {}
    for real, seed, digest, name in logs:
        first.setdefault(digest, (real, seed, name))
    return [
        (name, real, seed, twin)
        for digest, (real, seed, name) in first.items()
        for twin, route in twins
        if route == digest
    ]


def drift_comparison(board, outages, pairs):
    """DataFrame, one row per (log, outage length, classical or reference method both groups
    ran): the real log's median end-of-outage horizontal error over its outages and the
    twin's over all its seeds' outages, m, the least and the largest of the twin's per-seed
    medians, twin / real, and whether they are more than TWIN_FACTOR apart."""
    roles = board.drop_duplicates(["scenario_id", "method"]).set_index(["scenario_id", "method"])
    rows = []
    for name, real, seed, twin in pairs:
        mine = outages[(outages.scenario_id == real) & (outages.seed == seed)]
        theirs = outages[outages.scenario_id == twin]
        for (length, method), group in mine.groupby(["outage_s", "method"]):
            if roles.loc[(real, method), "role"] not in ("classical", "reference"):
                continue
            other = theirs[(theirs.outage_s == length) & (theirs.method == method)]
            r = group.end_h.median()
            if other.empty or not np.isfinite(r):
                continue
            t = other.end_h.median()
            per_seed = other.groupby("seed").end_h.median()
            ratio = t / r if r > 0 else np.nan
            rows.append(
                {
                    "log": name,
                    "outage_s": length,
                    "method": method,
                    "real_end_h_m": r,
                    "twin_end_h_m": t,
                    "twin_seed_min_m": per_seed.min(),
                    "twin_seed_max_m": per_seed.max(),
                    "twin_seeds": len(per_seed),
                    "ratio": ratio,
                    "apart": bool(ratio > TWIN_FACTOR or ratio < 1.0 / TWIN_FACTOR),
                }
            )
    return pd.DataFrame(rows)


def allan_comparison(records, pairs):
    """DataFrame, one row per (log, triad, axis, averaging time both standstills reach): the
    real IMU's Allan deviation at rest and the twin's (the median over its seeds), rad/s or
    m/s^2, twin / real, and whether they are more than TWIN_FACTOR apart."""
    rows = []
    for name, real, seed, twin in pairs:
        record = records[real].get(seed)
        mine = _standstill(record) if record else None
        theirs = [f for r in records[twin].values() if (f := _standstill(r))]
        if not mine or not theirs:
            continue
        # The averaging times both reach (standstill.STANDSTILL_TAUS_S, fixed).
        taus = sorted(set(mine["taus_s"]).intersection(*(f["taus_s"] for f in theirs)))
        for triad in ("gyro", "accel"):
            real_sigma = _at(mine, triad, taus)
            twin_sigma = np.median([_at(f, triad, taus) for f in theirs], axis=0)
            for k, tau in enumerate(taus):
                for i, axis in enumerate(AXES):
                    r, t = real_sigma[k, i], twin_sigma[k, i]
                    ratio = t / r if r > 0 else np.nan
                    rows.append(
                        {
                            "log": name,
                            "sensor": f"{triad} {axis}",
                            "tau_s": tau,
                            "real": r,
                            "twin": t,
                            "ratio": ratio,
                            "apart": bool(ratio > TWIN_FACTOR or ratio < 1.0 / TWIN_FACTOR),
                        }
                    )
    return pd.DataFrame(rows)


def _apart_words(rows, what):
    """One sentence per row more than TWIN_FACTOR apart (``what(row)`` names it), or the
    sentence that none is."""
    apart = rows[rows.apart]
    if apart.empty:
        return f"Every one is within a factor of {TWIN_FACTOR:g} of the real sensor's."
    said = [
        f"{what(r)}: the twin's is {r.ratio:.3g} times the real one's" for r in apart.itertuples()
    ]
    return (
        f"More than a factor of {TWIN_FACTOR:g} apart (the simulator, or the description it "
        "was given, does not hold there): " + "; ".join(said) + "."
    )


def _table(table, columns):
    return md_table(columns, table[columns].itertuples(index=False))


def twin_section(out_dir, board, outages, look):
    """report.md's section of the simulator against the real logs ('' where the suite has
    no log beside its twin); ``outages``: outages.csv's rows; ``look``: the figure's."""
    records = {sid: _seed_records(out_dir, sid) for sid in board.scenario_id.unique()}
    pairs = twin_pairs(records)
    if not pairs:
        return ""
    drift, allan = drift_comparison(board, outages, pairs), allan_comparison(records, pairs)
    parts = [
        "## The simulator against the real logs",
        "Each recorded log beside its simulated twin: the same route, rates and outage "
        "placements (seed 0), the IMU's errors drawn from the log's own description of it "
        "(run.toml `[imu_errors]`; its source is in the log), the filters told the same "
        "grade. Both figures are medians over outages: the real log's own (one drive), and the "
        "twin's over all its seeds, with the range of its seeds' medians beside them.",
    ]
    if len(drift):
        table = drift.assign(
            **{
                c: drift[c].map(lambda x: f"{x:.3g}")
                for c in ("real_end_h_m", "twin_end_h_m", "ratio")
            },
            twin_seed_range_m=[
                f"{lo:.3g}-{hi:.3g}"
                for lo, hi in zip(drift.twin_seed_min_m, drift.twin_seed_max_m, strict=True)
            ],
        )
        parts += [
            "### Error at the outage end",
            _table(
                table,
                [
                    "log",
                    "outage_s",
                    "method",
                    "real_end_h_m",
                    "twin_end_h_m",
                    "twin_seed_range_m",
                    "twin_seeds",
                    "ratio",
                ],
            ),
            _apart_words(drift, lambda r: f"`{r.method}` on {r.log}, {r.outage_s:g} s outages"),
            figure_part(
                out_dir,
                "twin_drift",
                twin_figure(drift, look),
                "Real against twin: the error at the outage end per outage length, the real "
                "log's (filled) and its simulated twin's (hollow: median; band: its seeds' "
                "range)",
            ),
        ]
    if len(allan):
        table = allan.assign(
            **{c: allan[c].map(lambda x: f"{x:.3g}") for c in ("real", "twin", "ratio")}
        )
        parts += [
            "### The IMUs at rest: Allan deviation",
            "Where the reference stands still (rad/s for the gyros, m/s^2 for the "
            "accelerometers), at fixed averaging times both standstills reach.",
            _table(table, ["log", "sensor", "tau_s", "real", "twin", "ratio"]),
            _apart_words(allan, lambda r: f"{r.sensor} of {r.log} at tau = {r.tau_s:g} s"),
        ]
    else:
        parts.append("Neither standstill is long enough for an Allan deviation (5 s of rest).")
    return "\n\n".join(parts)
