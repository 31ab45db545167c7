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
from .tables import md_table

TWIN_FACTOR = 2.0
AXES = ("x", "y", "z")


def _first_records(out_dir, sid):
    """The first readable ResultRecord of each seed of a scenario group, in seed order."""
    out = []
    for seed_dir in sorted((Path(out_dir) / "runs" / sid).glob("*/"), key=lambda p: p.name):
        for path in sorted(seed_dir.glob("*.json")):
            try:
                out.append(ResultRecord.from_json(json.loads(path.read_text())))
                break
            except (OSError, UnicodeDecodeError, ValueError, AttributeError, TypeError):
                continue  # damaged: the suite sets it aside on its next invocation
    return out


def _standstill(record):
    """A record's run facts' standstill Allan deviation (None where it has none)."""
    return (record.run or {}).get("standstill_allan")


def _at(facts, triad, taus):
    """(T, 3) Allan deviation of a triad at taus, from ``standstill_allan`` facts."""
    row = {tau: k for k, tau in enumerate(facts["taus_s"])}
    return np.array([facts[triad][row[tau]] for tau in taus])


def twin_pairs(out_dir, board):
    """[(log name, real scenario_id, twin scenario_id)]: each outage-protocol group on one
    recorded log with each twin group of that log's route (same content digest), in order."""
    digests = {}
    for sid in board.scenario_id.unique():
        records = _first_records(out_dir, sid)
        scenario = records[0].scenario if records else {}
        if len(scenario.get("data_sha256", ())) == 1:
            digests[sid] = ("real", scenario["data_sha256"][0], scenario["data"][0])
        elif scenario.get("sensor") == "log" and "route_sha256" in scenario:
            name = scenario["family"].removeprefix("log:")
            digests[sid] = ("twin", scenario["route_sha256"], name)
    return [
        (name, real, twin)
        for real, (kind, digest, name) in digests.items()
        if kind == "real"
        for twin, (other, twin_digest, _) in digests.items()
        if other == "twin" and twin_digest == digest
    ]


def drift_comparison(board, pairs):
    """DataFrame, one row per (log, outage length, classical or reference method both groups
    ran): the real and the twin's median end-of-outage horizontal error, m, twin / real, and
    whether they are more than TWIN_FACTOR apart."""
    rows = []
    for name, real, twin in pairs:
        a = board[board.scenario_id == real].set_index(["outage_s", "method"])
        b = board[board.scenario_id == twin].set_index(["outage_s", "method"])
        for key in a.index.intersection(b.index):
            if a.loc[key, "role"] not in ("classical", "reference"):
                continue
            r, t = a.loc[key, "end_h_median"], b.loc[key, "end_h_median"]
            ratio = t / r if r > 0 else np.nan
            rows.append(
                {
                    "log": name,
                    "outage_s": key[0],
                    "method": key[1],
                    "real_end_h_m": r,
                    "twin_end_h_m": t,
                    "twin_seeds": int(b.loc[key, "n_runs"]),
                    "ratio": ratio,
                    "apart": bool(ratio > TWIN_FACTOR or ratio < 1.0 / TWIN_FACTOR),
                }
            )
    return pd.DataFrame(rows)


def allan_comparison(out_dir, pairs):
    """DataFrame, one row per (log, triad, axis, averaging time both standstills reach): the
    real IMU's Allan deviation at rest and the twin's (the median over its seeds), rad/s or
    m/s^2, twin / real, and whether they are more than TWIN_FACTOR apart."""
    rows = []
    for name, real, twin in pairs:
        mine = [f for r in _first_records(out_dir, real) if (f := _standstill(r))][:1]
        theirs = [f for r in _first_records(out_dir, twin) if (f := _standstill(r))]
        if not mine or not theirs:
            continue
        # The averaging times both reach (standstill.STANDSTILL_TAUS_S, fixed).
        taus = sorted(set(mine[0]["taus_s"]).intersection(*(f["taus_s"] for f in theirs)))
        for triad in ("gyro", "accel"):
            real_sigma = _at(mine[0], triad, taus)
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


def twin_section(out_dir, board):
    """report.md's section of the simulator against the real logs ('' where the suite has
    no log beside its twin)."""
    pairs = twin_pairs(out_dir, board)
    if not pairs:
        return ""
    drift, allan = drift_comparison(board, pairs), allan_comparison(out_dir, pairs)
    parts = [
        "## The simulator against the real logs",
        "Each recorded log beside its simulated twin: the same route, rates and outage "
        "placements (seed 0), the IMU's errors drawn from the log's own description of it "
        "(run.toml `[imu_errors]`; its source is in the log), the filters told the same "
        "grade. The twin's figures are medians over its seeds; the real log's, over its own "
        "outages: one drive.",
    ]
    if len(drift):
        table = drift.assign(
            **{
                c: drift[c].map(lambda x: f"{x:.3g}")
                for c in ("real_end_h_m", "twin_end_h_m", "ratio")
            }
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
                    "twin_seeds",
                    "ratio",
                ],
            ),
            _apart_words(drift, lambda r: f"`{r.method}` on {r.log}, {r.outage_s:g} s outages"),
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
