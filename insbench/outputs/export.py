"""Trajectory files for the field's tools: each run's reference (the truth) and each method's
estimate in the TUM and KITTI formats, read directly by evo (``evo_ape tum ...``,
``evo_ape kitti ...``) and by most SLAM and odometry evaluation scripts.

::

    <out_dir>/                                  default <RESULTS_DIR>/export/
      README.txt                                what the files hold (this layout, frame, epochs)
      <scenario id>/<seed>/
        tum/reference.tum                       truth at the scored epochs
        tum/<method>.tum                        the method's estimate at the scored epochs
        kitti/reference.txt                     truth at the scored epochs, one pose a line
        kitti/<method>.txt                      the estimate at the same epochs, line by line
        kitti/times.txt                         their times, s (KITTI odometry's times.txt)

TUM: ``timestamp tx ty tz qx qy qz qw`` per line, space separated, ``#`` header lines (which
evo and the TUM RGB-D tools skip). KITTI: the 12 numbers of the row-major 3x4 pose ``[R | t]``
per line, no header (KITTI's devkit reads no comment lines), no timestamps: line i of every file
in one ``kitti/`` folder is the same epoch, whose time is line i of ``times.txt``.

Which epochs: the run's scored epochs, ``test_idx`` of ``tracks/<scenario id>/<seed>.npz`` (the
test span of the paper protocol, the epochs inside the GNSS outages of the outage protocol):
the epochs a method estimates and ``rmse_3d`` of ``runs/<scenario id>/<seed>/<method>.json`` is
computed over (insbench.protocol.metrics.score). So evo's APE of the translation part, without
alignment or scale correction, equals the stored ``rmse_3d``. The stored estimates are finite
(the scorer refuses NaN); should a method lack a finite position at some scored epochs, its
TUM file leaves those epochs out, and its KITTI files are written as a pair of its own on the
epochs it has: ``kitti/<method>.txt``, ``kitti/<method>.reference.txt`` and
``kitti/<method>.times.txt``.

Frame and units: positions are ENU (east, north, up) metres in the tangent frame at the
run's origin (WGS-84; the latitude and longitude the trajectory starts at), times seconds
from the run's start. insbench stores
no attitude with the positions, so every pose carries the identity orientation: quaternion
``qx = qy = qz = 0, qw = 1`` in TUM, ``R = I`` in KITTI. Only the translation part of a pose is
meaningful (evo: ``-r trans_part``, its default); rotation metrics on these files are zero by
construction. Numbers are written with Python's shortest round-trip repr, so reading them back
gives the stored float64 values exactly.
"""

import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..store.atomic import write_text
from ..validation import InputError, not_one_of, require_writable_dir

FORMATS = ("tum", "kitti")
REFERENCE = "reference"  # file stem of the truth
KITTI_TIMES = "times"  # file stem of a KITTI folder's epoch times
TRACK_KEYS = ("t", "truth_enu", "test_idx")  # what an export reads from a tracks file
ESTIMATE_PREFIX = "enu__"  # tracks key of a method's estimate: enu__<method>
# A method's name becomes a file name: letters, digits and . _ + - only, not a reserved stem.
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
_RESERVED = (REFERENCE, KITTI_TIMES)
_TUM_IDENTITY_QUAT = "0 0 0 1"  # qx qy qz qw

# README.txt of an export: this module's docstring (a pointer to it under python -OO).
_DOC = __doc__ or "See insbench/outputs/export.py.\n"
README = "insbench trajectory export\n\n" + _DOC.replace("\n::\n", "\nLayout:\n")


@dataclass
class Exported:
    """What an export wrote."""

    out_dir: Path
    files: list = field(default_factory=list)  # every Path written, README.txt first
    n_runs: int = 0
    # (scenario id, seed, method, n): estimates with n scored epochs lacking a finite position
    # (left out of its files; a method without any finite position gets no files)
    dropped: list = field(default_factory=list)


def tum_text(t_s, pos_enu_m, header=()):
    """A TUM trajectory file's text: ``timestamp tx ty tz qx qy qz qw`` per line.

    Parameters
    ----------
    t_s : (N,) float
        Times, s, increasing.
    pos_enu_m : (N, 3) float
        Positions, ENU m.
    header : sequence of str
        Comment lines, written first with a leading ``# ``.

    Returns
    -------
    str
        The file's text; the orientation of every pose is the identity quaternion.
    """
    lines = [f"# {h}\n" for h in header]
    for t, (e, n, u) in zip(
        np.asarray(t_s, float).tolist(), np.asarray(pos_enu_m, float).tolist(), strict=True
    ):
        lines.append(f"{t!r} {e!r} {n!r} {u!r} {_TUM_IDENTITY_QUAT}\n")
    return "".join(lines)


def kitti_text(pos_enu_m):
    """A KITTI pose file's text: the row-major 3x4 ``[R | t]`` per line, ``R`` the identity.

    Parameters
    ----------
    pos_enu_m : (N, 3) float
        Positions, ENU m: the translation ``t`` of each pose.

    Returns
    -------
    str
    """
    return "".join(
        f"1 0 0 {e!r} 0 1 0 {n!r} 0 0 1 {u!r}\n"
        for e, n, u in np.asarray(pos_enu_m, float).tolist()
    )


def times_text(t_s):
    """KITTI odometry's ``times.txt``: one time, s, per line."""
    return "".join(f"{t!r}\n" for t in np.asarray(t_s, float).tolist())


def parse_formats(formats):
    """The formats asked for, as a tuple in FORMATS order.

    Parameters
    ----------
    formats : str or sequence of str
        Format names, or one comma-separated string of them ("tum,kitti").

    Raises
    ------
    InputError
        An unknown or no format.
    """
    names = formats.split(",") if isinstance(formats, str) else list(formats)
    names = [str(x).strip().lower() for x in names if str(x).strip()]
    bad = [x for x in names if x not in FORMATS]
    if bad or not names:
        shown = formats if isinstance(formats, str) else ",".join(map(str, formats))
        allowed = not_one_of(bad[0] if bad else shown, FORMATS, "allowed are")
        raise InputError(f"--format = {shown!r}: must be one or both, comma-separated; {allowed}")
    return tuple(f for f in FORMATS if f in names)


def find_tracks(results_dir):
    """The tracks files of a results folder, checked, in scenario and seed order.

    Parameters
    ----------
    results_dir : path
        A suite's results folder (``results/<suite>/<id>``).

    Returns
    -------
    list of (scenario id, seed, path, methods)
        ``methods``: the names of the estimates the file holds.

    Raises
    ------
    InputError
        No such folder, no tracks in it, or a tracks file that cannot be read, lacks an
        array the export needs or holds arrays that do not fit together (the message names
        the file).
    """
    root = Path(results_dir)
    if not root.is_dir():
        what = "not a folder" if root.exists() else "no such folder"
        raise InputError(
            f"RESULTS_DIR = {str(results_dir)!r}: {what}; give the folder a suite "
            "printed (results/<suite>/<id>)"
        )
    paths = [p for p in (root / "tracks").glob("*/*.npz") if p.stem.isdigit()]
    if not paths:
        raise InputError(
            f"RESULTS_DIR = {str(results_dir)!r}: not a suite results folder (no "
            "tracks/<scenario id>/<seed>.npz there); give the folder a suite "
            "printed (results/<suite>/<id>)"
        )
    out = []
    for path in sorted(paths, key=lambda p: (p.parent.name, int(p.stem))):
        try:
            with np.load(path) as z:
                keys = set(z.files)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"tracks file = {str(path)!r}: not readable ({exc})") from None
        missing = [k for k in TRACK_KEYS if k not in keys]
        if missing:
            raise InputError(
                f"tracks file = {str(path)!r}: lacks {', '.join(missing)}; an "
                f"export needs {', '.join(TRACK_KEYS)} (rerun the suite with this "
                "insbench)"
            )
        methods = sorted(k[len(ESTIMATE_PREFIX) :] for k in keys if k.startswith(ESTIMATE_PREFIX))
        for m in methods:
            if not _SAFE_NAME.fullmatch(m) or m in _RESERVED:
                raise InputError(
                    f"method = {m!r} (in {path}): cannot be a file name here; "
                    "allowed are letters, digits and . _ + -, not "
                    f"{', '.join(map(repr, _RESERVED))}"
                )
        try:
            _check_shapes(path, methods)
        except InputError:
            raise
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
            raise InputError(f"tracks file = {str(path)!r}: not readable ({exc})") from None
        out.append((path.parent.name, int(path.stem), path, methods))
    return out


def _check_shapes(path, methods):
    """Refuse a tracks file whose arrays do not fit together (before anything is written)."""
    with np.load(path) as z:
        n_epochs = len(z["t"])
        test_idx = np.asarray(z["test_idx"])
        keys = ["truth_enu", *(f"{ESTIMATE_PREFIX}{m}" for m in methods)]
        shapes = {k: z[k].shape for k in keys}
    if test_idx.ndim != 1 or test_idx.dtype.kind not in "iu" or not len(test_idx):
        raise InputError(
            f"tracks file = {str(path)!r}: test_idx must be a non-empty list of epoch indices"
        )
    if test_idx.min() < 0 or test_idx.max() >= n_epochs or np.any(np.diff(test_idx) <= 0):
        raise InputError(
            f"tracks file = {str(path)!r}: test_idx must increase within the {n_epochs} epochs of t"
        )
    want = {"truth_enu": (n_epochs, 3)} | {
        f"{ESTIMATE_PREFIX}{m}": (len(test_idx), 3) for m in methods
    }
    for key, shape in shapes.items():
        if shape != want[key]:
            raise InputError(
                f"tracks file = {str(path)!r}: {key} has shape {shape}, {want[key]} required"
            )


def _header(name, sid, seed, n_written, n_scored):
    return (
        f"insbench export: {name} | scenario {sid} | seed {seed}",
        "frame: ENU (east, north, up) m from the run's origin; time: s from the run's start",
        f"epochs: {n_written} of the run's {n_scored} scored epochs (those rmse_3d is "
        "computed over)",
        "orientation: not stored by insbench (positions only): identity quaternion, "
        "qx = qy = qz = 0, qw = 1",
        "timestamp tx ty tz qx qy qz qw",
    )


def export_run(track_path, run_dir, sid, seed, formats=FORMATS):
    """Write the trajectory files of one run.

    Parameters
    ----------
    track_path : path
        The run's ``tracks/<scenario id>/<seed>.npz``.
    run_dir : path
        Where its files go (``<out_dir>/<scenario id>/<seed>``).
    sid : str
        Scenario id, for the TUM headers.
    seed : int
    formats : sequence of str
        Some of FORMATS.

    Returns
    -------
    files : list of Path
        The files written.
    dropped : list of (method, n)
        Methods with n scored epochs lacking a finite position.
    """
    run_dir = Path(run_dir)
    with np.load(track_path) as z:
        test_idx = np.asarray(z["test_idx"], dtype=int)
        t_s = np.asarray(z["t"], dtype=float)[test_idx]
        truth_enu_m = np.asarray(z["truth_enu"], dtype=float)[test_idx]
        estimates_enu_m = {
            k[len(ESTIMATE_PREFIX) :]: np.asarray(z[k], dtype=float)
            for k in z.files
            if k.startswith(ESTIMATE_PREFIX)
        }
    n_scored = len(test_idx)
    files, dropped = [], []

    def put(path, text):
        write_text(path, text)
        files.append(path)

    if "tum" in formats:
        head = _header(REFERENCE, sid, seed, n_scored, n_scored)
        put(run_dir / "tum" / f"{REFERENCE}.tum", tum_text(t_s, truth_enu_m, head))
    if "kitti" in formats:
        put(run_dir / "kitti" / f"{REFERENCE}.txt", kitti_text(truth_enu_m))
        put(run_dir / "kitti" / f"{KITTI_TIMES}.txt", times_text(t_s))
    for name in sorted(estimates_enu_m):
        est_enu_m = estimates_enu_m[name]
        ok = np.all(np.isfinite(est_enu_m), axis=1)
        if not ok.all():
            dropped.append((name, int(np.count_nonzero(~ok))))
        if not ok.any():
            continue
        if "tum" in formats:
            head = _header(name, sid, seed, int(ok.sum()), n_scored)
            put(run_dir / "tum" / f"{name}.tum", tum_text(t_s[ok], est_enu_m[ok], head))
        if "kitti" in formats:
            put(run_dir / "kitti" / f"{name}.txt", kitti_text(est_enu_m[ok]))
            if not ok.all():  # a pair of its own, on the epochs it has
                put(run_dir / "kitti" / f"{name}.{REFERENCE}.txt", kitti_text(truth_enu_m[ok]))
                put(run_dir / "kitti" / f"{name}.{KITTI_TIMES}.txt", times_text(t_s[ok]))
    return files, dropped


def export_results(results_dir, out_dir=None, formats=FORMATS):
    """Write every run's reference and every method's estimate as TUM and KITTI files.

    The layout, the epochs (each run's scored epochs, those ``rmse_3d`` is computed over),
    the frame (ENU m) and the identity orientation are described in this module's docstring,
    which is also written to ``<out_dir>/README.txt``. Every file is written atomically, and
    every input is checked before the first one is.

    Parameters
    ----------
    results_dir : path
        A suite's results folder (``results/<suite>/<id>``); read from its ``tracks/``.
    out_dir : path, optional
        Where the export goes; default ``<results_dir>/export``.
    formats : str or sequence of str
        Some of FORMATS ("tum", "kitti"), or a comma-separated string of them.

    Returns
    -------
    Exported

    Raises
    ------
    InputError
        No such folder or not a results folder (RESULTS_DIR), an unknown format (--format),
        an unwritable out_dir (--out), or an unreadable tracks file; nothing is written then.
    """
    formats = parse_formats(formats)
    runs = find_tracks(results_dir)
    out = Path(results_dir) / "export" if out_dir is None else Path(out_dir)
    require_writable_dir("--out", out)
    summary = Exported(out, n_runs=len(runs))
    write_text(out / "README.txt", README.lstrip())
    summary.files.append(out / "README.txt")
    for sid, seed, path, _ in runs:
        files, dropped = export_run(path, out / sid / str(seed), sid, seed, formats)
        summary.files += files
        summary.dropped += [(sid, seed, m, n) for m, n in dropped]
    return summary
