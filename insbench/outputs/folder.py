"""Reading a results folder for the report and the site: its tables, its manifest and the
positions of its runs (tracks/<scenario>/<seed>.npz), each checked on reading (what is damaged
is one InputError naming the file)."""

import json
import sys

import numpy as np
import pandas as pd

from ..protocol.metrics import rmse_3d
from ..protocol.registry import split_draw
from ..validation import InputError
from .declared import STATED, Comparisons
from .style import at_scored, drawn_estimates


class _Track:
    """The positions of one run (tracks/<scenario>/<seed>.npz) and the curves drawn from it
    (``pure_ins``: the suite's pure INS row, drawn as the free INS in the paper protocol)."""

    def __init__(self, path, pure_ins=STATED.pure_ins):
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
                pure_ins=pure_ins,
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


def _load_tracks(out_dir, sid, pure_ins=STATED.pure_ins):
    """The tracks of a scenario's runs; a damaged one is left out with a line on stderr, and
    the report is drawn without its run."""
    paths = sorted((out_dir / "tracks" / sid).glob("*.npz"), key=lambda p: int(p.stem))
    tracks = []
    for path in paths:
        try:
            tracks.append(_Track(path, pure_ins))
        except Exception as exc:  # noqa: BLE001 -- damage of any kind: zip, zlib, a missing array
            print(
                f"insbench: {path}: damaged ({type(exc).__name__}); the report is written "
                "without this run's figures (rerun the suite command to rebuild it)",
                file=sys.stderr,
            )
    return tracks


def read_comparisons(manifest):
    """The suite's comparisons a manifest records (the defaults without one)."""
    return Comparisons.from_dict(manifest["suite"].get("comparisons")) if manifest else STATED


LATER_COLUMNS = {
    "primary": False,
    "n_draws": 1,
    "effect_vs_bar_pct": np.nan,
    "effect_ci95_lo_pct": np.nan,
    "effect_ci95_hi_pct": np.nan,
    "p_holm": np.nan,
    "p_bh": np.nan,
    "test_family": "",
    "power": np.nan,
    "power_effect_pct": np.nan,
    "training_share": np.nan,
}


# The columns the report reads: a table without them is not insbench's (or is damaged).
BOARD_COLUMNS = ("scenario_id", "protocol", "method", "reference")
RUNS_COLUMNS = ("scenario_id", "seed", "method", "status", "error")
OUTAGES_COLUMNS = ("scenario_id", "seed", "method", "outage_s", "end_h")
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
