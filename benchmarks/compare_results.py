"""Compare every number of two results folders: the gate of a change that must not move one.

    python benchmarks/compare_results.py BEFORE AFTER

BEFORE and AFTER are results folders of the same suite (``results/<suite>/<id>`` or a folder
above one: the one results folder below it is taken). Compared, to the bit: every field of
every result record (runs/**.json) but what says when, where or by which code it was computed
(timings, MACs and the checksums before them, keys and code hashes); every array of every
tracks file; and every column of runs.csv, outages.csv and leaderboard.csv but the timing
columns (a field or column only AFTER has is named, not counted: it moves no number). Prints
one line per difference (at most ``--most``), then a summary; exits 1 when anything differs or
is missing.
"""

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd

# What differs from one computation of the same numbers to the next.
VOLATILE_KEYS = {"checksum", "mac", "code_hash", "method_code_hash", "key", "timing", "model_key"}
VOLATILE = re.compile(r"(^|_)(s|ms|cpu|wall|time|seconds|ms_per_window|utc)$|_s_|_cpu_|_wall_")
CSV_FILES = ("runs.csv", "outages.csv", "leaderboard.csv")


def results_folder(path):
    """The results folder at or below path (the one holding runs/)."""
    path = Path(path)
    if (path / "runs").is_dir():
        return path
    found = sorted(p.parent for p in path.rglob("runs") if p.is_dir())
    if len(found) != 1:
        sys.exit(f"{path}: expected one results folder below it, found {len(found)}")
    return found[0]


def volatile(key):
    return key in VOLATILE_KEYS or bool(VOLATILE.search(str(key)))


def same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def diff_values(a, b, where, out, new):
    """Append 'where: a != b' for every leaf that differs; add to ``new`` the keys only b has."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if volatile(k):
                continue
            if k not in b:
                out.append(f"{where}.{k}: only in before")
            elif k not in a:  # a new field moves no number; it is counted, not a difference
                new.add(k)
            else:
                diff_values(a[k], b[k], f"{where}.{k}", out, new)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} items before, {len(b)} after")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            diff_values(x, y, f"{where}[{i}]", out, new)
    elif not same(a, b):
        out.append(f"{where}: {a!r} != {b!r}")


def compare_records(before, after, out):
    """Compare the result records; returns (how many, the fields only AFTER's have)."""
    new = set()
    names = {p.relative_to(before) for p in before.glob("runs/**/*.json")}
    names |= {p.relative_to(after) for p in after.glob("runs/**/*.json")}
    for rel in sorted(names):
        if not (before / rel).exists() or not (after / rel).exists():
            out.append(f"{rel}: only in {'after' if (after / rel).exists() else 'before'}")
            continue
        a = json.loads((before / rel).read_text())
        b = json.loads((after / rel).read_text())
        diff_values(a, b, str(rel), out, new)
    return len(names), new


def compare_tracks(before, after, out):
    names = {p.relative_to(before) for p in before.glob("tracks/**/*.npz")}
    for rel in sorted(names):
        if not (after / rel).exists():
            out.append(f"{rel}: only in before")
            continue
        with np.load(before / rel) as za, np.load(after / rel) as zb:
            for k in sorted(set(za.files) | set(zb.files)):
                if k not in za.files or k not in zb.files:
                    out.append(f"{rel}:{k}: only in {'after' if k in zb.files else 'before'}")
                elif not np.array_equal(za[k], zb[k], equal_nan=True):
                    out.append(f"{rel}:{k}: arrays differ")
    return len(names)


def compare_csv(before, after, name, out):
    if not (before / name).exists():
        return
    if not (after / name).exists():
        out.append(f"{name}: only in before")
        return
    a, b = pd.read_csv(before / name), pd.read_csv(after / name)
    keep = [c for c in a.columns if not volatile(c)]
    missing = [c for c in keep if c not in b.columns]
    if missing:
        out.append(f"{name}: columns missing after: {missing}")
    extra = [c for c in b.columns if c not in a.columns and not volatile(c)]
    if extra:  # a new column moves no number; it is said, not counted
        print(f"{name}: new columns after: {extra}")
    if len(a) != len(b):
        out.append(f"{name}: {len(a)} rows before, {len(b)} after")
        return
    for c in (c for c in keep if c in b.columns):
        x, y = a[c], b[c]
        equal = (x == y) | (x.isna() & y.isna())
        for i in np.flatnonzero(~equal.to_numpy()):
            out.append(f"{name}[{i}].{c}: {x.iloc[i]!r} != {y.iloc[i]!r}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--most", type=int, default=40, help="differences printed at most")
    args = ap.parse_args(argv)
    before, after = results_folder(args.before), results_folder(args.after)
    out = []
    n_records, new_fields = compare_records(before, after, out)
    n_tracks = compare_tracks(before, after, out)
    for name in CSV_FILES:
        compare_csv(before, after, name, out)
    if new_fields:
        print(f"records: new fields after: {sorted(new_fields)}")
    for line in out[: args.most]:
        print(line)
    if len(out) > args.most:
        print(f"... and {len(out) - args.most} more")
    verdict = "identical" if not out else f"{len(out)} differences"
    print(f"{n_records} records, {n_tracks} tracks files, {len(CSV_FILES)} tables: {verdict}")
    return 1 if out else 0


if __name__ == "__main__":
    sys.exit(main())
