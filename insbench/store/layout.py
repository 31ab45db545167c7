"""The results folder of a suite: where each file lives and the key that makes a stored result
reusable.

::

    <out_root>/<suite>/<grid hash>/
      manifest.json
      runs/<scenario id>/<seed>/<method>.json   one method's result on one run
      tracks/<scenario id>/<seed>.npz           positions per epoch, for the figures
      recordings/<scenario id>/<seed>.rrd       the run's Rerun recording
      runs.csv, leaderboard.csv, report.md, figures/*.png

A run spec here is anything with ``scenario`` (a Scenario), ``seed``, ``salt`` (None or the
suite's salt) and ``params`` ({method: constructor parameters});
insbench.harness.config.RunSpec is one.
"""

import hashlib
import json
from pathlib import Path

from .. import __version__
from ..sim.seeding import salt_fingerprint
from ..validation import InputError
from .checksum import record_intact
from .provenance import code_hash, method_code_hash
from .records import ResultRecord


def digest(obj, n):
    """The first n hex digits of the SHA-256 of obj as canonical JSON: a stable short id."""
    blob = json.dumps(obj, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:n]


def scenario_id(scenario, training=False):
    """Readable, unique folder name of a scenario; ``training``: of what its cross-trained
    models depend on (the same unless it scores recorded logs: Scenario.training_dict)."""
    sc = scenario
    fields = sc.training_dict() if training else sc.to_dict()
    return f"{sc.protocol}-{sc.family_label}-{sc.grade}-{sc.reading}-{digest(fields, 6)}"


def result_key(spec, method):
    """Key of one method's result on one run: a stored result with this key is reused. It
    covers the scenario, the seed and salt, the method's config, and the code (insbench's
    and, for a plugin, its package's)."""
    key = [
        spec.scenario.to_dict(),
        spec.seed,
        salt_fingerprint(spec.salt),
        method,
        spec.params.get(method, {}),
        __version__,
        code_hash(),
    ]
    if (plugin := method_code_hash(method)) is not None:
        key.append(plugin)
    return digest(key, 16)


def results_dir(suite_name, grid_hash, out_root="results"):
    return Path(out_root) / suite_name / grid_hash


def inside(out_dir, *parts):
    """out_dir/parts..., proven to lie under out_dir (a name that is a path cannot lead a
    write out of the results folder)."""
    path = Path(out_dir).joinpath(*map(str, parts))
    if Path(out_dir).resolve() not in path.resolve().parents:
        raise InputError(
            f"{'/'.join(map(str, parts))!r}: leads out of the results folder {str(out_dir)!r}"
        )
    return path


def result_path(out_dir, spec, method):
    return inside(out_dir, "runs", scenario_id(spec.scenario), spec.seed, f"{method}.json")


def tracks_path(out_dir, spec):
    return inside(out_dir, "tracks", scenario_id(spec.scenario), f"{spec.seed}.npz")


def recording_path(out_dir, spec):
    return inside(out_dir, "recordings", scenario_id(spec.scenario), f"{spec.seed}.rrd")


def inspect_result(out_dir, spec, method):
    """(record, problem): the stored ResultRecord of a method on a run and None, or None and
    what is wrong with the file: "missing", or "damaged: ..." (it cannot be trusted: set it
    aside)."""
    try:
        record = json.loads(result_path(out_dir, spec, method).read_text())
    except FileNotFoundError:
        return None, "missing"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"damaged: unreadable result ({type(exc).__name__})"
    if not isinstance(record, dict):
        return None, f"damaged: result is a JSON {type(record).__name__}, not an object"
    if not record_intact(out_dir, record):  # a plain SHA-256 of older code fails it too
        return None, "damaged: result fails its MAC"
    return ResultRecord.from_json(record), None


def load_result(out_dir, spec, method):
    """The stored result record of a method on a run, or None if there is none to trust."""
    return inspect_result(out_dir, spec, method)[0]


def read_result(out_dir, spec, method):
    """The stored result of a method on a run if it is finished and has the spec's key."""
    res = load_result(out_dir, spec, method)
    return res if res and res.key == result_key(spec, method) else None
