"""KITTI raw data: a drive's OXTS records (the GPS/IMU) as a RecordedLog.

What the format is, from the raw-data development kit's ``oxts/dataformat.txt`` (shipped in
every drive's zip) and Geiger et al. 2013, "Vision meets Robotics: The KITTI Dataset", IJRR:

- ``oxts/timestamps.txt``: one line per record, ``2011-09-26 13:02:25.964389445`` (the
  recording PC's clock, nanoseconds); ``oxts/data/0000000000.txt`` ...: one file per record,
  one line of 30 space-separated fields, ``OXTS_FIELDS`` below. The synced layout
  (``*_sync``) keeps the record nearest each camera frame, 10 Hz; the unsynced layout
  (``*_extract``) every record, 100 Hz. Both have this form.
- Angles, rad: roll 0 = level, positive = left side up; pitch 0 = level, positive = front
  down; yaw 0 = east, positive = counter-clockwise; R = Rz(yaw) Ry(pitch) Rx(roll) (pykitti's
  ``pose_from_oxts_packet``). Those are insbench's own Euler angles (docs/conventions.md:
  right-handed about the body's x forward, y left, z up, so front down is positive pitch),
  taken as they are.
- vn, ve (north, east) and vu (up, perpendicular to the earth's surface), m/s: ENU velocity.
- ax, ay, az, m/s^2, and wx, wy, wz, rad/s: along and about the vehicle's x (front), y
  (left), z (top); af, al, au and wf, wl, wu are the same resolved in the level (forward,
  left, up) frame. The devkit does not say whether the accelerations hold gravity. The data
  do: drive 2011_09_26_drive_0001, record 0 (a car driving level, pitch 0.009 rad) reads
  az = 10.21 and au = 10.21 m/s^2, and peers that integrate them (mbrossar/ai-imu-dr,
  ``main_kitti.py`` and ``utils_numpy_filter.py``: ``Rot (u - b) + g``, g = (0, 0, -9.80665))
  take ax, ay, az as the specific force, +g up at rest. So ax..az and wx..wz are insbench's
  IMU columns as they stand, body axes = IMU axes (imu_to_body identity).
- pos_accuracy, m ("velocity accuracy (north/east in m)" in the devkit, a typo for position):
  the unit's own horizontal accuracy estimate; its median is the reference's sigma.
- The records are the unit's outputs at each stamp, not means over the interval since the
  last. At 100 Hz that is close enough; the synced layout's 10 Hz records are a warning
  ("kitti: ..."), and its default ``max_gap_s`` is 3 record intervals.

The OXTS RT3003 is a GNSS/INS: the IMU rates and the position, velocity and attitude are
the same unit's outputs, its Kalman filter fusing its own GNSS receiver. The reference is
that solution, so it is not independent of this IMU (reference_independent = False) and it
holds the GNSS (gnss_in_reference = True). No raw GNSS is recorded: the fixes are made from
the reference positions every ``1 / gnss_rate_hz`` s with the stated noise
(``synthetic.synthetic_fixes``, gnss_synthetic = True). The position reported is the
unit's own, so the reference lever arm is zero. The ENU origin is the first record's lat,
lon, alt (alt as the unit reports it: the devkit names no datum; a constant offset moves
nothing in ENU).

Licence: KITTI states "All datasets and benchmarks on this page are copyright by us and
published under the Creative Commons Attribution-NonCommercial-ShareAlike 3.0 License"
(https://www.cvlibs.net/datasets/kitti/).
"""

import os
from pathlib import Path

import numpy as np

from ..native import LogError, LogInfo, RecordedLog
from .synthetic import first_non_number, synthetic_fixes

OXTS_FIELDS = (
    "lat",
    "lon",
    "alt",
    "roll",
    "pitch",
    "yaw",
    "vn",
    "ve",
    "vf",
    "vl",
    "vu",
    "ax",
    "ay",
    "az",
    "af",
    "al",
    "au",
    "wx",
    "wy",
    "wz",
    "wf",
    "wl",
    "wu",
    "pos_accuracy",
    "vel_accuracy",
    "navstat",
    "numsats",
    "posmode",
    "velmode",
    "orimode",
)
FIELD = {name: i for i, name in enumerate(OXTS_FIELDS)}
LICENCE = "CC BY-NC-SA 3.0 (KITTI Vision Benchmark Suite, www.cvlibs.net/datasets/kitti)"
STAMP_EXAMPLE = "2011-09-26 13:02:25.964389445"
# The default largest IMU gap, in sample intervals: KITTI drops records now and then, and
# the synced layout's 10 Hz steps would otherwise all be "gaps" of the native 0.1 s default.
GAP_STEPS = 3.0
# The median record step, s, of a KITTI drive: 0.1 s (synced) or 0.01 s (extract), with room
# for dropped records; outside it the time stamps are not the devkit's (scaled, say).
STEP_RANGE_S = (0.002, 0.5)


def read(
    src,
    gnss_rate_hz=1.0,
    gnss_sigma_h_m=2.5,
    gnss_sigma_v_m=5.0,
    seed=0,
    grade="industrial",
    max_gap_s=None,
):
    """A KITTI raw drive's OXTS records as a RecordedLog.

    Parameters
    ----------
    src : path
        The drive folder (``2011_09_26_drive_0001_sync``, holding ``oxts/``) or its ``oxts``
        folder.
    gnss_rate_hz : float
        Rate of the synthetic fixes made from the reference, Hz.
    gnss_sigma_h_m, gnss_sigma_v_m : float
        Their noise, 1 sigma, m: east and north each, and up.
    seed : int
        Seed of the noise's ``numpy.random.default_rng``.
    grade : str
        The datasheet (insbench.sim.grades) the filters assume for the RT3003's IMU.
    max_gap_s : float or None
        Largest IMU gap accepted, s; None: 3 sample intervals, at least 0.1 s.

    Returns
    -------
    RecordedLog
        IMU and reference at every record, t in s from the first record; fixes every
        ``1 / gnss_rate_hz`` s. Raises LogError for a missing folder or file, a malformed
        line or time stamp, or a time stamp file whose length differs from the records'.
    """
    oxts = _oxts_folder(Path(src))
    stamps_path, data_dir = oxts / "timestamps.txt", oxts / "data"
    t, first_stamp = read_timestamps(stamps_path)
    rec = read_records(data_dir, len(t), stamps_path)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if not (step == 0.0 or STEP_RANGE_S[0] <= step <= STEP_RANGE_S[1]):
        raise LogError(
            f"{stamps_path}: the records are {step:.6g} s apart (median, {1.0 / step:.3g} Hz); "
            "KITTI's OXTS records are 0.1 s apart (10 Hz, the synced layout) or 0.01 s "
            f"(100 Hz, the extract layout), stamped like {STAMP_EXAMPLE!r}: are the times "
            "scaled?"
        )
    if max_gap_s is None:
        max_gap_s = max(0.1, round(GAP_STEPS * step, 6))
    lla = np.stack(
        [np.deg2rad(rec[:, FIELD["lat"]]), np.deg2rad(rec[:, FIELD["lon"]]), rec[:, FIELD["alt"]]],
        axis=1,
    )
    reference = _reference(t, rec)
    imu = {"t": t}
    for axis in "xyz":
        imu[f"gyro_{axis}"] = rec[:, FIELD[f"w{axis}"]]
    for axis in "xyz":
        imu[f"accel_{axis}"] = rec[:, FIELD[f"a{axis}"]]
    gnss = synthetic_fixes(t, lla, gnss_rate_hz, gnss_sigma_h_m, gnss_sigma_v_m, seed)
    pos_acc = rec[:, FIELD["pos_accuracy"]]
    drive = oxts.parent.name
    layout = _layout(drive, step)
    info = LogInfo(
        source=f"KITTI raw data, drive {drive} (oxts/, {layout})",
        licence=LICENCE,
        vehicle="ground",
        origin_lla_deg=tuple(float(v) for v in rec[0, :3]),
        grade=grade,
        time_base=f"s from the first OXTS record, {first_stamp} (oxts/timestamps.txt, the "
        "recording PC's clock)",
        reference_independent=False,
        gnss_in_reference=True,
        gnss_synthetic=True,
        reference_sigma_m=float(np.median(pos_acc)),
        gnss_sigma_h_m=gnss_sigma_h_m,
        gnss_sigma_v_m=gnss_sigma_v_m,
        max_gap_s=max_gap_s,
        notes=f"OXTS RT3003 GNSS/INS solution as the reference (pos_accuracy median "
        f"{np.median(pos_acc):.3g} m, max {pos_acc.max():.3g} m); IMU = its ax..az, wx..wz "
        f"in the vehicle's axes; {len(gnss['t'])} synthetic fixes at {gnss_rate_hz:g} Hz, "
        f"sigma {gnss_sigma_h_m:g} m horizontal, {gnss_sigma_v_m:g} m vertical, seed {seed}",
        warnings=_warnings(step),
    )
    # check_log names rows: say which file and line a row is.
    rows = f"{data_dir} (row k: file k, {stamps_path.name} line k + 1)"
    where = {"imu": rows, "reference": rows, "gnss": f"fixes made from {data_dir}"}
    return RecordedLog(info, imu, gnss, reference, None, where)


def _oxts_folder(src):
    if not src.exists():
        raise LogError(
            f"{src}: no such folder; give a KITTI raw drive folder (one holding "
            "oxts/timestamps.txt and oxts/data/)"
        )
    if not src.is_dir():
        raise LogError(f"{src}: not a folder; give a KITTI raw drive folder holding oxts/")
    oxts = src if src.name == "oxts" and not (src / "oxts").is_dir() else src / "oxts"
    if not oxts.is_dir():
        raise LogError(
            f"{oxts}: missing; a KITTI raw drive folder holds oxts/ (unzip the "
            "drive's _sync.zip or _extract.zip into it)"
        )
    for need in ("timestamps.txt", "data"):
        if not (oxts / need).exists():
            raise LogError(
                f"{oxts / need}: missing; a KITTI oxts folder holds timestamps.txt "
                "and data/ (an incomplete download?)"
            )
    return oxts


def _layout(drive, step):
    if drive.endswith("_sync"):
        return "synced layout, 10 Hz"
    if drive.endswith("_extract"):
        return "unsynced extract layout, 100 Hz"
    return f"{1.0 / step:.0f} Hz" if step > 0 else "one record"


def _warnings(step):
    if step <= 0.05:
        return ()
    # The synced layout keeps one record per camera frame, not an average over the interval.
    return (
        f"kitti: OXTS records every {step:.3g} s (the synced layout keeps one per camera "
        "frame): the IMU columns are point samples, not means over the interval; the "
        "*_extract layout has every 100 Hz record for inertial navigation",
    )


def _reference(t, rec):
    from ...nav.rotation import quat_from_euler_array

    euler = np.ascontiguousarray(rec[:, [FIELD["roll"], FIELD["pitch"], FIELD["yaw"]]])
    quat = quat_from_euler_array(euler)
    columns = {
        "t": t,
        "lat_deg": rec[:, FIELD["lat"]],
        "lon_deg": rec[:, FIELD["lon"]],
        "height_m": rec[:, FIELD["alt"]],
        "vel_e": rec[:, FIELD["ve"]],
        "vel_n": rec[:, FIELD["vn"]],
        "vel_u": rec[:, FIELD["vu"]],
    }
    columns.update({c: quat[:, k] for k, c in enumerate(("qw", "qx", "qy", "qz"))})
    return columns


# -- files -----------------------------------------------------------------------------------


def read_timestamps(path):
    """Times of ``oxts/timestamps.txt``, s from its first line, and that first line.

    Raises LogError naming the line of a stamp that is not ``YYYY-MM-DD HH:MM:SS.fffffffff``.
    """
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: unreadable ({exc})") from None
    while lines and not lines[-1].strip():
        lines.pop()  # a trailing newline or blank line is not a record
    if not lines:
        raise LogError(f"{path}: empty; one time stamp per OXTS record is needed")
    stamps = np.array([s.strip() for s in lines])
    try:
        # numpy reads "2011-09-26 13:02:25.964389445" (space or T) to the nanosecond.
        ns = stamps.astype("datetime64[ns]")
        bad = np.flatnonzero(np.isnat(ns))  # the text "NaT" reads as a missing time
    except ValueError:
        ns, bad = None, [_bad_stamp(stamps)]
    if len(bad):
        row = int(bad[0])
        raise LogError(
            f"{path} line {row + 1}: {lines[row]!r} is not a time stamp like "
            f"{STAMP_EXAMPLE!r}; fix or drop the line and its record"
        )
    t = (ns - ns[0]).astype(np.int64) * 1e-9
    return t, str(stamps[0])


def _bad_stamp(stamps):
    """The first line numpy cannot read as a time stamp (the error path only)."""
    for row, s in enumerate(stamps):
        try:
            np.datetime64(s, "ns")
        except ValueError:
            return row
    return 0


def read_records(folder, n_expected, stamps_path):
    """The records of ``oxts/data`` as an (N, 30) float64 array, row k from file k.

    The files are read into one text and parsed at once (pandas' C reader): a drive of an
    hour at 100 Hz is 360000 files. Only when that parse fails are the files looked at one
    by one, to name the bad one.
    """
    names = sorted(e.name for e in os.scandir(folder) if e.name.endswith(".txt"))
    expected = [f"{k:010d}.txt" for k in range(len(names))]
    if names != expected:
        k = next(k for k, (a, b) in enumerate(zip(names, expected, strict=True)) if a != b)
        raise LogError(
            f"{folder}: {expected[k]} missing (found {names[k]} in its place); "
            "records are 0000000000.txt, 0000000001.txt, ... with no hole"
        )
    if len(names) != n_expected:
        raise LogError(
            f"{stamps_path}: {n_expected} time stamp lines, but {folder} holds "
            f"{len(names)} records; each record needs its line (a truncated file "
            "or download?)"
        )
    blobs = _read_files(folder, names)
    # One record per file: a stripped record that is empty or holds a newline would shift
    # every later row, so such files go to the slow path that names them.
    lines = [b.strip() for b in blobs]
    text = b"\n".join(lines)
    rec = _parse(text, len(names)) if text.count(b"\n") == len(names) - 1 else None
    if rec is None:
        raise _record_problem(folder, names, lines)
    return rec


def _read_files(folder, names):
    """The bytes of each file (a record is a few hundred bytes).

    Opened relative to the folder's descriptor where the platform can: opening the files
    is most of an import's time, and this spares resolving the folder's path each time.
    """
    if os.open not in os.supports_dir_fd:
        return [_read_bytes(os.path.join(folder, name)) for name in names]
    dfd = os.open(folder, os.O_RDONLY)
    try:
        return [_read_bytes(name, dfd) for name in names]
    finally:
        os.close(dfd)


def _read_bytes(path, dir_fd=None):
    fd = os.open(path, os.O_RDONLY, dir_fd=dir_fd)
    try:
        return os.read(fd, 1 << 16)
    finally:
        os.close(fd)


def _parse(text, n):
    import io

    import pandas as pd

    if not text.strip():
        return None
    try:
        frame = pd.read_csv(
            io.BytesIO(text),
            sep=" ",
            header=None,
            dtype=np.float64,
            engine="c",
            skip_blank_lines=False,
        )
    except (ValueError, pd.errors.ParserError):
        return None
    rec = frame.to_numpy()
    if rec.shape != (n, len(OXTS_FIELDS)) or not np.isfinite(rec).all():
        return None  # short rows come back padded with NaN
    return rec


def _record_problem(folder, names, lines):
    """The LogError naming the first malformed record file."""
    for name, line in zip(names, lines, strict=True):
        path = os.path.join(folder, name)
        fields = line.split()
        if b"\n" in line or not fields:
            what = f"{len(line.splitlines())} lines" if fields else "empty"
            return LogError(
                f"{path}: {what}; a KITTI OXTS record is one line of "
                f"{len(OXTS_FIELDS)} space-separated numbers"
            )
        if len(fields) != len(OXTS_FIELDS):
            return LogError(
                f"{path} line 1: {len(fields)} fields, {len(OXTS_FIELDS)} expected "
                f"({' '.join(OXTS_FIELDS)}); a truncated or mixed file?"
            )
        if (k := first_non_number(fields)) is not None:
            return LogError(
                f"{path} line 1: field {k + 1} ({OXTS_FIELDS[k]}) is "
                f"{fields[k].decode(errors='replace')!r}, not a finite number; "
                "fix the file or drop the record and its time stamp"
            )
    return LogError(f"{folder}: its records could not be read as {len(OXTS_FIELDS)} numbers a line")


# -- synthetic GNSS (also for euroc) --------------------------------------------------------
