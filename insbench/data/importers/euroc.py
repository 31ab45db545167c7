"""EuRoC MAV datasets (ASL CSV layout): a sequence's IMU and ground truth as a RecordedLog.

What the format is, from the sequence's own files (each folder's ``sensor.yaml`` and the CSV
headers; the dataset's paper is Burri et al. 2016, "The EuRoC micro aerial vehicle
datasets", IJRR 35(10)) and from the data themselves where the files are silent:

- ``mav0/imu0/data.csv``: ``#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],
  w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]``: the ADIS16448's
  angular rate and specific force (gravity included: about +9.8 m/s^2 along the axis that
  points up), 200 Hz, in its own sensor frame S. ``mav0/imu0/sensor.yaml`` ("VI-Sensor IMU
  (ADIS16448)") gives ``T_BS``, S in the MAV's body frame B: the identity, so B = S. S is the
  ADIS16448's case axes, not a vehicle forward-left-up: level, its x points about up. The
  body here is S (imu_to_body identity), the frame the reference's attitude is of.
- ``mav0/state_groundtruth_estimate0/data.csv``: ``#timestamp, p_RS_R_x [m], p_RS_R_y,
  p_RS_R_z, q_RS_w, q_RS_x, q_RS_y, q_RS_z, v_RS_R_x [m s^-1], v_RS_R_y, v_RS_R_z,
  b_w_RS_S_x..z [rad s^-1], b_a_RS_S_x..z [m s^-2]``: position and velocity of S in the
  fixed frame R, the Hamilton quaternion (w first) rotating S vectors into R, and the IMU's
  biases, 200 Hz, on the same nanosecond clock as imu0. Its ``sensor.yaml`` says what it is:
  "The nonlinear least-squares batch solution over the Vicon pose and IMU measurements
  including time offset estimation" (Vicon rooms), "... over the Leica position and IMU
  measurements ... The orientation is only observed by the IMU" (machine hall). It fuses this
  very IMU: reference_independent = False. No GNSS went into it (gnss_in_reference = False).
- R is the motion-capture (Vicon) or laser-tracker (Leica MS50) frame, the estimator's
  world frame. Neither the files nor the format say it is gravity-aligned. The data suggest
  it is: MH_01_easy's first IMU samples as quoted in public code ((8.17, -0.39, -3.65) and
  (8.30, -0.19, -3.96) m/s^2), turned by its first ground-truth attitude, point 1.0 deg from
  R's z, within single samples' noise; and peers align estimates to this ground truth by
  position and yaw only, which presumes it. So this importer measures it: the mean over the
  sequence of the specific force (less the ground truth's accelerometer bias) in R, less the
  mean acceleration the velocities give, is gravity's up. Within ``level_tol_deg`` of R's z,
  R is taken as level as it stands; beyond, R is levelled by the smallest rotation taking
  that up onto z (a warning says by how much). Either way the tilt found is in the notes.
- The positions are local metres; R's x, y, z are taken as East, North, Up of the tangent
  frame at the stated origin (``origin_lla_deg``, ETH Zurich by default, where the data were
  recorded). So headings are from R's x axis, not true East: the earth rate the gyros sense
  (below 7.3e-5 rad/s) is from the true heading, far under the ADIS16448's noise. Attitude
  and velocity are turned from R into the local-level ENU at each position (a rotation of
  1e-6 rad per 6 m from the origin, exact for any extent).

The GNSS fixes are synthetic, made from the reference positions as for KITTI
(``synthetic.synthetic_fixes``: gnss_synthetic = True). The reference is of S, where the IMU is:
lever arms zero.

Licence: the sequences' record at the ETH Research Collection
(doi:10.3929/ethz-b-000690084) states "In Copyright - Non-Commercial Use Permitted"
(rightsstatements.org InC-NC 1.0).
"""

import re
from pathlib import Path

import numpy as np

from ...validation import InputError, require_range
from ..frames import mat_local_tangent, quat_from_matrix, rotation
from ..native import LogError, LogInfo, RecordedLog
from .synthetic import first_non_number, synthetic_fixes

IMU_COLUMNS = ("timestamp", "w_RS_S_x", "w_RS_S_y", "w_RS_S_z", "a_RS_S_x", "a_RS_S_y", "a_RS_S_z")
GT_COLUMNS = (
    "timestamp",
    "p_RS_R_x",
    "p_RS_R_y",
    "p_RS_R_z",
    "q_RS_w",
    "q_RS_x",
    "q_RS_y",
    "q_RS_z",
    "v_RS_R_x",
    "v_RS_R_y",
    "v_RS_R_z",
    "b_w_RS_S_x",
    "b_w_RS_S_y",
    "b_w_RS_S_z",
    "b_a_RS_S_x",
    "b_a_RS_S_y",
    "b_a_RS_S_z",
)
GT_REQUIRED = 11  # position, quaternion and velocity; the biases may be absent
# Units as the headers print them; a header may leave a unit out, never give another.
UNITS = {
    "timestamp": "ns",
    "w": "rad s^-1",
    "a": "m s^-2",
    "p": "m",
    "v": "m s^-1",
    "b_w": "rad s^-1",
    "b_a": "m s^-2",
}
IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
ETH_ZURICH_LLA_DEG = (47.3764, 8.5476, 500.0)
LICENCE = (
    "In Copyright - Non-Commercial Use Permitted (rightsstatements.org InC-NC 1.0; "
    "EuRoC MAV Dataset, ETH Zurich ASL, doi:10.3929/ethz-b-000690084)"
)
# The ground truth's quoted accuracy: the Vicon's and the Leica MS50's millimetre.
REFERENCE_SIGMA_M = 0.001
QUAT_NORM_TOL = 1e-3
NOISE_KEYS = (
    "gyroscope_noise_density",
    "gyroscope_random_walk",
    "accelerometer_noise_density",
    "accelerometer_random_walk",
)


def read(
    src,
    origin_lla_deg=ETH_ZURICH_LLA_DEG,
    gnss_rate_hz=1.0,
    gnss_sigma_h_m=2.5,
    gnss_sigma_v_m=5.0,
    seed=0,
    grade="industrial",
    reference_sigma_m=REFERENCE_SIGMA_M,
    level_tol_deg=0.1,
    max_gap_s=0.1,
):
    """A EuRoC MAV sequence (ASL CSV) as a RecordedLog.

    Parameters
    ----------
    src : path
        The sequence folder (``MH_01_easy``, holding ``mav0/``) or its ``mav0`` folder.
    origin_lla_deg : (3,) latitude deg, longitude deg, height m, or "lat,lon,h"
        Where R's origin is placed; R's x, y, z are taken as East, North, Up there.
    gnss_rate_hz, gnss_sigma_h_m, gnss_sigma_v_m, seed
        The synthetic fixes: rate, Hz; noise 1 sigma, m (east and north each, up); seed of
        ``numpy.random.default_rng``.
    grade : str
        The datasheet (insbench.sim.grades) the filters assume for the ADIS16448.
    reference_sigma_m : float
        The ground truth's position accuracy, m.
    level_tol_deg : float
        Largest tilt of R from level, deg, taken as level; R is levelled beyond it.
    max_gap_s : float
        Largest IMU gap accepted, s.

    Returns
    -------
    RecordedLog
        IMU and reference, t in s from the first IMU sample. Raises LogError for a missing
        folder or file, a header that is not the format's, or a malformed line (its file and
        line named).
    """
    opt = {
        "gnss_rate_hz": gnss_rate_hz,
        "gnss_sigma_h_m": gnss_sigma_h_m,
        "gnss_sigma_v_m": gnss_sigma_v_m,
        "seed": seed,
    }
    mav = _mav_folder(Path(src))
    imu_path = mav / "imu0" / "data.csv"
    gt_path = mav / "state_groundtruth_estimate0" / "data.csv"
    sensor = read_sensor_yaml(mav / "imu0" / "sensor.yaml")
    gt_sensor_path = gt_path.parent / "sensor.yaml"
    gt_sensor = read_sensor_yaml(gt_sensor_path) if gt_sensor_path.is_file() else {}
    if not np.allclose(gt_sensor.get("T_BS", np.eye(4)), np.eye(4)):
        raise LogError(
            f"{gt_sensor_path}: T_BS is not the identity; insbench reads ground "
            "truth of the body frame only"
        )
    origin_lla_deg, origin = _origin(origin_lla_deg)
    level_tol_deg = _option("level_tol_deg", level_tol_deg, 0.0, 90.0)
    ts_imu, imu_vals = read_asl_csv(imu_path, IMU_COLUMNS, len(IMU_COLUMNS))
    ts_gt, gt_vals = read_asl_csv(gt_path, GT_COLUMNS, GT_REQUIRED)
    t_imu = _seconds(ts_imu, ts_imu[0])
    t_gt = _seconds(ts_gt, ts_imu[0])
    mat_bs = sensor["T_BS"][:3, :3]
    imu = {"t": t_imu}
    imu.update({f"gyro_{a}": imu_vals[:, k] for k, a in enumerate("xyz")})
    imu.update({f"accel_{a}": imu_vals[:, 3 + k] for k, a in enumerate("xyz")})
    quat_rb = _quaternions(gt_path, gt_vals[:, 3:7])
    has_bias = gt_vals.shape[1] == len(GT_COLUMNS) - 1
    bias_a = gt_vals[:, 13:16] if has_bias else np.zeros((len(t_gt), 3))
    up, tilt_deg = gravity_up(
        t_imu, imu_vals[:, 3:6], t_gt, quat_rb, gt_vals[:, 7:10], bias_a, mat_bs
    )
    level = np.eye(3) if tilt_deg <= level_tol_deg else levelling(up)
    reference, lla = _reference(t_gt, gt_vals, quat_rb, level, origin)
    gnss = synthetic_fixes(t_gt, lla, gnss_rate_hz, gnss_sigma_h_m, gnss_sigma_v_m, seed)
    warnings = ()
    if tilt_deg > level_tol_deg:
        warnings = (
            f"euroc: the ground truth's frame R is {tilt_deg:.3f} deg from level (the "
            "mean specific force in R); R was levelled by that rotation",
        )
    name = mav.parent.name
    info = LogInfo(
        source=f"EuRoC MAV Dataset, sequence {name} (mav0/, ASL CSV)",
        licence=LICENCE,
        vehicle="air",
        origin_lla_deg=origin_lla_deg,
        grade=grade,
        imu_to_body=tuple(float(v) for v in quat_from_matrix(mat_bs[None])[0]),
        # The reference is of the body's origin; the IMU sits at T_BS's translation.
        reference_lever_arm_m=tuple(float(v) + 0.0 for v in -sensor["T_BS"][:3, 3]),
        time_base=f"s from the first imu0 sample, {ts_imu[0]} ns (the VI-sensor clock "
        "imu0 and state_groundtruth_estimate0 share)",
        reference_independent=False,
        gnss_in_reference=False,
        gnss_synthetic=True,
        reference_sigma_m=_option("reference_sigma_m", reference_sigma_m, 0.0, 100.0),
        gnss_sigma_h_m=gnss_sigma_h_m,
        gnss_sigma_v_m=gnss_sigma_v_m,
        max_gap_s=max_gap_s,
        notes=_notes(sensor, gt_sensor, gt_vals, tilt_deg, level_tol_deg, gnss, opt),
        warnings=warnings,
    )
    # check_log names rows: row k is the file's line k + 2 (after the header).
    where = {
        "imu": f"{imu_path} (row k: line k + 2)",
        "reference": f"{gt_path} (row k: line k + 2)",
        "gnss": f"fixes made from {gt_path}",
    }
    return RecordedLog(info, imu, gnss, reference, None, where)


def _option(name, value, lo, hi):
    try:
        return require_range(name, value, lo, hi)
    except InputError as exc:
        raise LogError(str(exc)) from None


def _origin(value):
    """(lat deg, lon deg, h m) and the same as lla (rad, rad, m); "lat,lon,h" (the CLI's
    ``--option origin_lla_deg=47.3764,8.5476,500``) is read too."""
    parts = value.split(",") if isinstance(value, str) else value
    try:
        lat, lon, h = (float(v) for v in parts)
    except (TypeError, ValueError):
        raise LogError(
            f"origin_lla_deg = {value!r}: must be (latitude deg, longitude deg, height m)"
        ) from None
    _option("origin_lla_deg latitude", lat, -90.0, 90.0)
    _option("origin_lla_deg longitude", lon, -180.0, 180.0)
    _option("origin_lla_deg height", h, -1e4, 1e5)
    return (lat, lon, h), np.array([np.deg2rad(lat), np.deg2rad(lon), h])


def _mav_folder(src):
    if not src.exists():
        raise LogError(
            f"{src}: no such folder; give a EuRoC sequence folder (one holding "
            "mav0/imu0/ and mav0/state_groundtruth_estimate0/)"
        )
    if not src.is_dir():
        raise LogError(
            f"{src}: not a folder; give a EuRoC sequence folder holding mav0/ (the "
            "ASL zip unpacked, not the ROS bag)"
        )
    mav = src if src.name == "mav0" and not (src / "mav0").is_dir() else src / "mav0"
    if not mav.is_dir():
        raise LogError(
            f"{mav}: missing; a EuRoC sequence in the ASL layout holds mav0/ (unzip "
            "the sequence's .zip, not its ROS bag)"
        )
    for need in ("imu0/data.csv", "imu0/sensor.yaml", "state_groundtruth_estimate0/data.csv"):
        if not (mav / need).is_file():
            raise LogError(
                f"{mav / need}: missing; a EuRoC sequence's mav0/ holds "
                "imu0/data.csv, imu0/sensor.yaml and "
                "state_groundtruth_estimate0/data.csv"
            )
    return mav


def _seconds(ts, ts0):
    # Differences in int64 ns first: 1.4e18 ns as a float64 would keep only 256 ns steps.
    return (ts - ts0).astype(np.float64) * 1e-9


# -- the frames --------------------------------------------------------------------------------


def _quaternions(path, quat):
    norm = np.linalg.norm(quat, axis=1)
    if (k := np.flatnonzero(np.abs(norm - 1.0) > QUAT_NORM_TOL)).size:
        row = int(k[0])
        raise LogError(
            f"{path} line {row + 2}: q_RS has norm {norm[row]:.6g}, not 1 (a "
            "tracking dropout written as zeros?); drop the line"
        )
    return quat / norm[:, None]


def gravity_up(t_imu, accel, t_gt, quat_rb, vel_r, bias_a, mat_bs):
    """Gravity's up in R and its angle from R's z, deg, from the data.

    The specific force at each ground-truth time (the nearest IMU sample, less the ground
    truth's accelerometer bias, in the body, then in R) averages to the mean acceleration
    plus gravity's up; the mean acceleration is the velocity's change over the span.

    Parameters
    ----------
    t_imu : (M,) s; accel : (M, 3) m/s^2, IMU axes
    t_gt : (N,) s; quat_rb : (N, 4) body -> R; vel_r : (N, 3) m/s in R
    bias_a : (N, 3) m/s^2, IMU axes; mat_bs : (3, 3) IMU axes -> body

    Returns
    -------
    up : (3,) unit vector in R; tilt_deg : float
    """
    inside = (t_gt >= t_imu[0]) & (t_gt <= t_imu[-1])
    if inside.sum() < 2:
        raise LogError(
            "imu0 and state_groundtruth_estimate0 do not overlap in time; both "
            "must be on the same clock (the sequence's own files)"
        )
    k = np.clip(np.searchsorted(t_imu, t_gt[inside]), 0, len(t_imu) - 1)
    force_b = (accel[k] - bias_a[inside]) @ mat_bs.T
    force_r = rotation(quat_rb[inside]).apply(force_b)
    t, v = t_gt[inside], vel_r[inside]
    up = force_r.mean(axis=0) - (v[-1] - v[0]) / (t[-1] - t[0])
    up = up / np.linalg.norm(up)
    return up, float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))


def levelling(up):
    """The smallest rotation (3, 3) taking the unit vector ``up`` onto z."""
    from scipy.spatial.transform import Rotation

    axis = np.cross(up, [0.0, 0.0, 1.0])
    sin = np.linalg.norm(axis)
    if sin < 1e-15:
        return np.eye(3) if up[2] > 0 else np.diag([1.0, -1.0, -1.0])
    angle = np.arctan2(sin, up[2])
    return Rotation.from_rotvec(axis / sin * angle).as_matrix()


def _reference(t, gt, quat_rb, level, origin):
    """The reference table and its positions (N, 3) lla rad.

    R, levelled, is the ENU tangent frame at the origin; C_n_R(lla) =
    C_enu_ecef(lla) C_enu_ecef(origin)^T turns it into the local-level ENU at each position.
    """
    from ...nav.earth import enu_to_lla

    enu = gt[:, 0:3] @ level.T
    lla = enu_to_lla(enu, origin)
    mat_nr = mat_local_tangent(lla, origin) @ level
    vel = np.einsum("nij,nj->ni", mat_nr, gt[:, 7:10])
    quat = quat_from_matrix(mat_nr @ rotation(quat_rb).as_matrix())
    table = {
        "t": t,
        "lat_deg": np.rad2deg(lla[:, 0]),
        "lon_deg": np.rad2deg(lla[:, 1]),
        "height_m": lla[:, 2],
        "vel_e": vel[:, 0],
        "vel_n": vel[:, 1],
        "vel_u": vel[:, 2],
    }
    table.update({c: quat[:, k] for k, c in enumerate(("qw", "qx", "qy", "qz"))})
    return table, lla


def _notes(sensor, gt_sensor, gt, tilt_deg, level_tol_deg, gnss, opt):
    parts = [
        f"IMU: {sensor.get('comment', 'imu0')}, T_BS identity"
        if np.allclose(sensor["T_BS"], np.eye(4))
        else f"IMU: {sensor.get('comment', 'imu0')}, T_BS {sensor['T_BS'].tolist()}"
    ]
    noise = [f"{k} {sensor[k]}" for k in NOISE_KEYS if k in sensor]
    if noise:
        parts.append("imu0/sensor.yaml " + ", ".join(noise))
    parts.append(f"reference: {gt_sensor.get('comment', 'state_groundtruth_estimate0')}")
    if gt.shape[1] == len(GT_COLUMNS) - 1:
        b_w, b_a = gt[:, 10:13].mean(axis=0), gt[:, 13:16].mean(axis=0)
        parts.append(
            f"its mean biases: gyro {np.round(b_w, 6).tolist()} rad/s, accel "
            f"{np.round(b_a, 5).tolist()} m/s^2 (IMU axes)"
        )
    verdict = "levelled" if tilt_deg > level_tol_deg else "taken as level"
    parts.append(
        f"R's z is {tilt_deg:.3f} deg from the mean specific force's up: {verdict} "
        f"(level_tol_deg {level_tol_deg:g}); R's x, y taken as East, North"
    )
    parts.append(
        f"{len(gnss['t'])} synthetic fixes at {opt['gnss_rate_hz']:g} Hz, sigma "
        f"{opt['gnss_sigma_h_m']:g} m horizontal, {opt['gnss_sigma_v_m']:g} m vertical, "
        f"seed {opt['seed']}"
    )
    return "; ".join(parts)


# -- files ---------------------------------------------------------------------------------------


def read_sensor_yaml(path):
    """The keys of an ASL ``sensor.yaml`` insbench reads: the top-level scalars (strings),
    the noise parameters (floats) and ``T_BS`` as a (4, 4) array (identity when absent).

    A reader of this one layout, not of YAML: the files are a handful of ``key: value`` lines
    and the flow list of ``T_BS: data: [...]`` (some copies start with OpenCV's
    ``%YAML:1.0``, which a YAML parser refuses).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: unreadable ({exc})") from None
    keys = {}
    for line in text.splitlines():
        match = re.match(r"([A-Za-z_]\w*)\s*:\s*(.*)$", line.split("#", 1)[0].rstrip())
        if match and match.group(2):
            keys[match.group(1)] = match.group(2).strip().strip("'\"")
    for key in (*NOISE_KEYS, "rate_hz"):
        if key in keys:
            try:
                keys[key] = float(keys[key])
            except ValueError:
                raise LogError(f"{path}: {key} = {keys[key]!r}, not a number") from None
    if keys.get("sensor_type", "imu") not in ("imu", "visual-inertial"):
        raise LogError(
            f"{path}: sensor_type = {keys['sensor_type']!r}; imu0/sensor.yaml "
            "describes the IMU (sensor_type: imu)"
        )
    keys["T_BS"] = _t_bs(path, text)
    return keys


def _t_bs(path, text):
    match = re.search(r"^T_BS\s*:.*?data\s*:\s*\[([^\]]*)\]", text, re.S | re.M)
    if match is None:
        if re.search(r"^T_BS\s*:", text, re.M):
            raise LogError(
                f"{path}: T_BS has no 'data: [16 numbers]'; give the 4x4 transformation row by row"
            )
        return np.eye(4)
    try:
        values = [float(v) for v in match.group(1).replace("\n", " ").split(",") if v.strip()]
    except ValueError:
        values = []
    mat = np.array(values).reshape(4, 4) if len(values) == 16 else None
    if mat is None or not np.allclose(mat[3], [0, 0, 0, 1]):
        raise LogError(
            f"{path}: T_BS data is not a 4x4 rigid transformation (16 numbers, last row 0 0 0 1)"
        )
    rot = mat[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise LogError(f"{path}: T_BS's rotation part is not a rotation matrix")
    return mat


def read_asl_csv(path, names, min_columns):
    """An ASL CSV's time stamps (N,) int64 ns and its other columns (N, C) float64.

    The header must name ``names`` (or, from ``min_columns`` on, a leading part of them) in
    order; units may be left out but not changed. The rows are parsed at once (pandas' C
    reader); only when that fails is the file read line by line, to name the bad line.
    """
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            header = fh.readline().rstrip("\r\n")
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: unreadable ({exc})") from None
    n = _check_header(path, header, names, min_columns)
    values = _parse_csv(path, n)
    if values is None:
        raise _line_problem(path, names[:n])
    ts, rest = values
    if len(ts) < 2:
        raise LogError(f"{path}: {len(ts)} data lines; at least 2 needed")
    return ts, rest


def _check_header(path, header, names, min_columns):
    example = ",".join(names)
    if not header.startswith("#"):
        raise LogError(
            f"{path} line 1: {header[:60]!r} is not an ASL header; the first line "
            f"names the columns, '#{example}' (units in brackets optional)"
        )
    fields = [f.strip() for f in header[1:].split(",")]
    if fields and not fields[-1]:
        fields.pop()  # a trailing comma
    if len(fields) < min_columns or len(fields) > len(names):
        count = str(min_columns) if min_columns == len(names) else f"{min_columns} to {len(names)}"
        raise LogError(
            f"{path} line 1: {len(fields)} columns; this file has {count} ('#{example}')"
        )
    for k, field in enumerate(fields):
        match = re.fullmatch(r"([^\[\]\s]+)\s*(?:\[(.*)\])?", field)
        name, unit = (match.group(1), match.group(2)) if match else (field, None)
        if name != names[k]:
            raise LogError(
                f"{path} line 1: column {k + 1} is {field!r}, {names[k]!r} expected ('#{example}')"
            )
        expected = UNITS.get(name) or UNITS.get(name.split("_RS")[0])
        if unit and unit.strip() and expected and unit.strip() != expected:
            raise LogError(
                f"{path} line 1: column {k + 1} {name} is in [{unit}], the format's "
                f"[{expected}]; convert the column"
            )
    return len(fields)


def _parse_csv(path, n):
    import pandas as pd

    dtype = {0: np.int64} | {k: np.float64 for k in range(1, n)}
    try:
        frame = pd.read_csv(
            path, header=None, skiprows=1, dtype=dtype, engine="c", skipinitialspace=True
        )
    except pd.errors.EmptyDataError:
        return np.zeros(0, dtype=np.int64), np.zeros((0, n - 1))
    except (ValueError, OverflowError, pd.errors.ParserError):
        return None
    if frame.shape[1] != n:
        return None
    rest = frame.iloc[:, 1:].to_numpy(dtype=np.float64)
    if not np.isfinite(rest).all():
        return None  # short lines come back padded with NaN
    return frame.iloc[:, 0].to_numpy(dtype=np.int64), rest


def _line_problem(path, names):
    """The LogError naming the first line the fast reader could not take (error path)."""
    with open(path, encoding="utf-8", newline="") as fh:
        for number, line in enumerate(fh, start=1):
            line = line.rstrip("\r\n")
            if number == 1 or not line.strip():
                continue
            fields = [f.strip() for f in line.split(",")]
            if len(fields) != len(names):
                return LogError(
                    f"{path} line {number}: {len(fields)} fields, {len(names)} "
                    f"expected ({','.join(names)})"
                )
            if not re.fullmatch(r"[0-9]+", fields[0]):
                return LogError(
                    f"{path} line {number}: timestamp {fields[0]!r} is not a whole "
                    "number of nanoseconds"
                )
            if (k := first_non_number(fields[1:])) is not None:
                k += 1
                return LogError(
                    f"{path} line {number}: field {k + 1} ({names[k]}) is "
                    f"{fields[k]!r}, not a finite number; fix or drop it"
                )
    return LogError(f"{path}: its lines could not be read as {len(names)} numbers each")
