"""The PX4 ULog importer: a round trip through a ULog written from a simulated flight, its error
messages, and the real sample log in ../shared/data."""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from ulog_writer import write_ulog

import insbench.nav as nav
from insbench.data.frames import enu_from_ned, flu_from_frd, quat_nb_from_ned_frd, rotation
from insbench.data.importers import import_log, px4, read_source
from insbench.data.native import LogError, read_log
from insbench.sim.imu import ideal_imu
from insbench.sim.trajectory import make_trajectory

pyulog = pytest.importorskip("pyulog", reason="pyulog reads ULog files: pip install pyulog")

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / ".." / "shared" / "data" / "px4-ulog-sample" / "sample_log_small.ulg"
BOOT_US = 12_345_678  # the boot time of the flight's first instant, us
UNDULATION_M = 40.0  # geoid above the ellipsoid at the simulated place (MSL = h - 40 m)
GPS_DELAY_MS = 110.0  # receiver latency: fixes are stamped this late (EKF2_GPS_DELAY)
PUBLISH_LAG_US = 250  # estimator topics published this long after their sample (new PX4)
# Every 4th instant a global position (50 Hz), local positions on the odd instants (100 Hz,
# so the velocity is interpolated), GNSS every 40th (5 Hz); attitude at every IMU instant.
GPOS_STEP, GPS_STEP = 4, 40

# -- a simulated flight as PX4 logs it ------------------------------------------------------


@pytest.fixture(scope="module")
def flight():
    traj = make_trajectory("air", 60.0, 200.0, seed=1)
    return traj, ideal_imu(traj)


def _us(t):
    return np.round(np.asarray(t) * 1e6).astype(np.int64) + BOOT_US


def _px4_quaternion(quat_nb):
    """PX4's q (FRD body -> NED, w x y z) built from Euler angles, independently of frames.py:
    heading clockwise from north = pi/2 - yaw, PX4 pitch (nose up positive) = -pitch, roll the
    same (positive raises the left side in both)."""
    roll, pitch, yaw = nav.euler_from_quat_array(quat_nb).T
    q = Rotation.from_euler("ZYX", np.stack([np.pi / 2 - yaw, -pitch, roll], axis=1)).as_quat()
    return np.roll(q, 1, axis=1)


def _sensor_combined(imu, snapshot=False):
    """sensor_combined, FRD; ``snapshot``: a first row 160 ms before the stream, as the logger
    writes a topic's last message when it subscribes."""
    t, gyro, accel = imu.t, imu.gyro, imu.accel
    if snapshot:
        t, gyro, accel = np.r_[t[0] - 0.16, t], np.r_[gyro[:1], gyro], np.r_[accel[:1], accel]
    n = len(t)
    frd_gyro, frd_accel = flu_from_frd(gyro), flu_from_frd(accel)  # FLU<->FRD: one matrix
    fields = [
        ("uint64_t", "timestamp"),
        ("float", "gyro_rad", 3),
        ("uint32_t", "gyro_integral_dt"),
        ("int32_t", "accelerometer_timestamp_relative"),
        ("float", "accelerometer_m_s2", 3),
        ("uint32_t", "accelerometer_integral_dt"),
        ("uint8_t", "accelerometer_clipping"),
    ]
    dt = np.full(n, round(1e6 / imu.rate_hz))
    columns = {
        "timestamp": _us(t),
        "gyro_rad": frd_gyro,
        "gyro_integral_dt": dt,
        "accelerometer_timestamp_relative": np.zeros(n),
        "accelerometer_m_s2": frd_accel,
        "accelerometer_integral_dt": dt,
        "accelerometer_clipping": np.zeros(n),
    }
    return "sensor_combined", fields, columns


def _stamped(t, new):
    """Estimator stamps: old PX4 stamps the sample instant; new PX4 adds timestamp_sample and
    stamps the publication, a little later."""
    fields = [("uint64_t", "timestamp")] + ([("uint64_t", "timestamp_sample")] if new else [])
    columns = {"timestamp": _us(t) + (PUBLISH_LAG_US if new else 0), "timestamp_sample": _us(t)}
    return fields, columns


def _attitude(traj, new):
    fields, columns = _stamped(traj.t, new)
    columns["q"] = _px4_quaternion(traj.quat_nb)
    return "vehicle_attitude", fields + [("float", "q", 4)], columns


def _local_position(traj, new):
    idx = np.arange(1, len(traj.t), 2)
    fields, columns = _stamped(traj.t[idx], new)
    ned = enu_from_ned(traj.vel_enu[idx])  # ENU<->NED: one permutation both ways
    for k, c in enumerate(("vx", "vy", "vz")):
        fields.append(("float", c))
        columns[c] = ned[:, k]
    for flag in ("v_xy_valid", "v_z_valid", "xy_global"):
        fields.append(("bool", flag))
        columns[flag] = np.ones(len(idx))
    return "vehicle_local_position", fields, columns


def _global_position(traj, new, ellipsoid):
    idx = np.arange(0, len(traj.t), GPOS_STEP)
    fields, columns = _stamped(traj.t[idx], new)
    lla = traj.lla[idx]
    fields += [("double", "lat"), ("double", "lon"), ("float", "alt")]
    columns.update(
        lat=np.degrees(lla[:, 0]), lon=np.degrees(lla[:, 1]), alt=lla[:, 2] - UNDULATION_M
    )
    if ellipsoid:
        fields.append(("float", "alt_ellipsoid"))
        columns["alt_ellipsoid"] = lla[:, 2]
    fields += [("float", "eph"), ("float", "epv"), ("uint8_t", "lat_lon_reset_counter")]
    columns.update(
        eph=np.full(len(idx), 0.4),
        epv=np.full(len(idx), 0.7),
        lat_lon_reset_counter=np.zeros(len(idx)),
    )
    return "vehicle_global_position", fields, columns


def _gps(traj, spelling, ellipsoid):
    """Fixes every GPS_STEP instants, stamped GPS_DELAY_MS late; the first two are 2D fixes."""
    idx = np.arange(GPS_STEP, len(traj.t), GPS_STEP)
    n, lla = len(idx), traj.lla[idx]
    lat, lon, h = np.degrees(lla[:, 0]), np.degrees(lla[:, 1]), lla[:, 2]
    fields = [("uint64_t", "timestamp")]
    columns = {"timestamp": _us(traj.t[idx]) + int(GPS_DELAY_MS * 1000)}
    if spelling == "deg":  # sensor_gps in new PX4
        name = "sensor_gps"
        fields += [
            ("double", "latitude_deg"),
            ("double", "longitude_deg"),
            ("double", "altitude_msl_m"),
            ("double", "altitude_ellipsoid_m"),
        ]
        columns.update(
            latitude_deg=lat,
            longitude_deg=lon,
            altitude_msl_m=h - UNDULATION_M,
            altitude_ellipsoid_m=h,
        )
    else:  # vehicle_gps_position up to PX4 v1.13: 1e-7 deg and mm integers
        name = "vehicle_gps_position"
        fields += [("int32_t", "lat"), ("int32_t", "lon"), ("int32_t", "alt")]
        columns.update(
            lat=np.round(lat * 1e7), lon=np.round(lon * 1e7), alt=np.round((h - UNDULATION_M) * 1e3)
        )
        if ellipsoid:
            fields.append(("int32_t", "alt_ellipsoid"))
            columns["alt_ellipsoid"] = np.round(h * 1e3)
    ned = enu_from_ned(traj.vel_enu[idx])
    for k, c in enumerate(("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")):
        fields.append(("float", c))
        columns[c] = ned[:, k]
    fields += [
        ("float", "eph"),
        ("float", "epv"),
        ("uint8_t", "fix_type"),
        ("bool", "vel_ned_valid"),
    ]
    fix = np.full(n, 3)
    fix[:2] = 2
    columns.update(eph=np.full(n, 1.2), epv=np.full(n, 2.1), fix_type=fix, vel_ned_valid=np.ones(n))
    return name, fields, columns


# The three kinds of log: (GNSS spelling, estimator timestamp_sample, ellipsoid heights in the
# GNSS, in the global position). "old": PX4 v1.11 (the sample's); "new": sensor_gps and
# timestamp_sample, without the global position's alt_ellipsoid (older PX4 had none) so the
# receiver's undulation puts it on the ellipsoid; "msl": a receiver that reports no ellipsoid.
KINDS = {
    "old": ("int", False, True, True),
    "new": ("deg", True, True, False),
    "msl": ("int", False, False, False),
}


def _write(path, traj, imu, kind, drop=(), snapshot=False):
    spelling, new, gnss_ellipsoid, ref_ellipsoid = KINDS[kind]
    topics = [
        _sensor_combined(imu, snapshot),
        _attitude(traj, new),
        _local_position(traj, new),
        _global_position(traj, new, ref_ellipsoid),
        _gps(traj, spelling, gnss_ellipsoid),
    ]
    topics = [t for t in topics if t[0] not in drop]
    params = {
        "EKF2_GPS_DELAY": GPS_DELAY_MS,
        "EKF2_IMU_POS_X": 0.1,
        "EKF2_IMU_POS_Y": 0.0,
        "EKF2_IMU_POS_Z": 0.0,
        "EKF2_GPS_POS_X": 0.1,
        "EKF2_GPS_POS_Y": 0.2,
        "EKF2_GPS_POS_Z": -0.3,
        "SYS_AUTOSTART": 4001,
    }
    write_ulog(
        path,
        topics,
        info={"sys_name": "PX4", "ver_hw": "INSBENCH_SIM"},
        parameters=params,
        start_us=BOOT_US - 1000,
    )
    return path


@pytest.fixture(scope="module", params=sorted(KINDS))
def written(request, flight, tmp_path_factory):
    traj, imu = flight
    path = tmp_path_factory.mktemp("px4") / f"{request.param}.ulg"
    return request.param, _write(path, traj, imu, request.param)


# -- round trip -----------------------------------------------------------------------------


def test_writer_makes_a_valid_ulog(written, flight):
    """pyulog itself reads what the writer wrote: topics, fields, stamps, parameters."""
    kind, path = written
    traj, imu = flight
    ulog = pyulog.ULog(str(path))
    names = {d.name for d in ulog.data_list}
    gnss = "sensor_gps" if kind == "new" else "vehicle_gps_position"
    assert names == {
        "sensor_combined",
        "vehicle_attitude",
        "vehicle_local_position",
        "vehicle_global_position",
        gnss,
    }
    sc = ulog.get_dataset("sensor_combined")
    assert np.array_equal(sc.data["timestamp"], _us(imu.t))
    np.testing.assert_allclose(sc.data["accelerometer_m_s2[2]"], -imu.accel[:, 2], rtol=1e-6)
    assert ulog.initial_parameters["EKF2_GPS_DELAY"] == GPS_DELAY_MS
    assert ulog.initial_parameters["SYS_AUTOSTART"] == 4001
    assert ulog.msg_info_dict["ver_hw"] == "INSBENCH_SIM"
    assert ulog.start_timestamp == BOOT_US - 1000
    assert not ulog.file_corruption


def test_round_trip(written, flight, tmp_path):
    kind, path = written
    traj, imu = flight
    info = import_log("px4", path, tmp_path / "run")
    log = read_log(tmp_path / "run")
    ref, gnss = log.reference, log.gnss
    offset = -UNDULATION_M if kind == "msl" else 0.0  # MSL heights where no ellipsoid is given

    # Reference: on the global position's sample stamps, the estimator's states to float32.
    idx = np.arange(0, len(traj.t), GPOS_STEP)
    odd = traj.t[1::2]  # the local position's instants: no extrapolation beyond them
    idx = idx[(traj.t[idx] >= odd[0]) & (traj.t[idx] <= odd[-1])]
    np.testing.assert_allclose(ref["t"], traj.t[idx] + BOOT_US * 1e-6, rtol=0, atol=1e-9)
    origin = traj.lla[0]
    truth_enu = nav.lla_to_enu(traj.lla[idx] + [0.0, 0.0, offset], origin)
    lla = np.stack([np.radians(ref["lat_deg"]), np.radians(ref["lon_deg"]), ref["height_m"]], 1)
    np.testing.assert_allclose(nav.lla_to_enu(lla, origin), truth_enu, rtol=0, atol=1e-3)
    vel = np.stack([ref["vel_e"], ref["vel_n"], ref["vel_u"]], axis=1)
    np.testing.assert_allclose(vel, traj.vel_enu[idx], rtol=0, atol=1e-3)
    quat = np.stack([ref[c] for c in ("qw", "qx", "qy", "qz")], axis=1)
    angle = (rotation(quat).inv() * rotation(traj.quat_nb[idx])).magnitude()
    assert angle.max() < 1e-5, angle.max()
    np.testing.assert_allclose(ref["sigma_m"], 0.4, rtol=1e-6)

    # IMU: every sample, FLU, on the boot time.
    np.testing.assert_allclose(log.imu["t"], imu.t + BOOT_US * 1e-6, rtol=0, atol=1e-9)
    for k, axis in enumerate("xyz"):
        np.testing.assert_allclose(log.imu[f"gyro_{axis}"], imu.gyro[:, k], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(log.imu[f"accel_{axis}"], imu.accel[:, k], rtol=1e-6, atol=1e-6)

    # GNSS: 3D fixes only, the receiver delay taken off, ellipsoidal heights, ENU velocities.
    fix = np.arange(GPS_STEP, len(traj.t), GPS_STEP)[2:]
    np.testing.assert_allclose(gnss["t"], traj.t[fix] + BOOT_US * 1e-6, rtol=0, atol=1e-9)
    lla = np.stack([np.radians(gnss["lat_deg"]), np.radians(gnss["lon_deg"]), gnss["height_m"]], 1)
    err = nav.lla_to_enu(lla, origin) - nav.lla_to_enu(traj.lla[fix] + [0, 0, offset], origin)
    assert np.abs(err[:, :2]).max() < 0.02  # 1e-7 deg integers: about 1 cm
    assert np.abs(err[:, 2]).max() < 1.5e-3  # mm integers
    vel = np.stack([gnss["vel_e"], gnss["vel_n"], gnss["vel_u"]], axis=1)
    np.testing.assert_allclose(vel, traj.vel_enu[fix], rtol=0, atol=1e-4)
    np.testing.assert_allclose(gnss["sigma_h_m"], 1.2, rtol=1e-6)
    np.testing.assert_allclose(gnss["sigma_v_m"], 2.1, rtol=1e-6)

    # run.toml: the board's EKF, which fused this IMU and these fixes.
    assert info.reference_independent is False and info.gnss_in_reference is True
    assert not info.gnss_synthetic
    assert (info.vehicle, info.grade, info.sample_convention) == ("air", "consumer", "rates")
    assert info.origin_lla_deg == (ref["lat_deg"][0], ref["lon_deg"][0], ref["height_m"][0])
    assert info.reference_sigma_m == pytest.approx(0.4)
    assert (info.gnss_sigma_h_m, info.gnss_sigma_v_m) == pytest.approx((1.2, 2.1))
    # EKF2_IMU_POS (0.1, 0, 0) and EKF2_GPS_POS (0.1, 0.2, -0.3), FRD from the body origin.
    assert info.gnss_lever_arm_m == pytest.approx((0.0, -0.2, 0.3))
    assert info.reference_lever_arm_m == pytest.approx((-0.1, 0.0, 0.0))
    assert "boot" in info.time_base and "110 ms" in info.notes
    msl = [w for w in info.warnings if "mean sea level" in w]
    assert bool(msl) == (kind == "msl"), info.warnings


# -- error messages -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_flight():
    traj = make_trajectory("air", 5.0, 200.0, seed=2)
    return traj, ideal_imu(traj)


@pytest.mark.parametrize(
    "topic, text",
    [
        ("vehicle_global_position", "no estimator position"),
        ("vehicle_attitude", "attitude"),
        ("vehicle_local_position", "velocity"),
        ("sensor_combined", "no IMU samples"),
        ("vehicle_gps_position", "no GNSS receiver output"),
    ],
)
def test_missing_topic_is_one_clear_error(short_flight, tmp_path, topic, text):
    traj, imu = short_flight
    path = _write(tmp_path / "flight.ulg", traj, imu, "old", drop=(topic,))
    with pytest.raises(LogError) as err:
        import_log("px4", path, tmp_path / "run")
    message = str(err.value)
    assert str(path) in message and f"no {topic}" in message and text in message, message
    assert not (tmp_path / "run").exists()


def test_options_and_sources(short_flight, tmp_path):
    traj, imu = short_flight
    path = _write(tmp_path / "flight.ulg", traj, imu, "new", snapshot=True)
    log = px4.read(
        path, vehicle="ground", grade="industrial", licence="CC-BY-4.0", gnss_delay_s=0.0
    )
    np.testing.assert_allclose(log.imu["t"], imu.t + BOOT_US * 1e-6, rtol=0, atol=1e-9)
    assert any("snapshot" in w for w in log.info.warnings), log.info.warnings
    assert (log.info.vehicle, log.info.grade, log.info.licence) == (
        "ground",
        "industrial",
        "CC-BY-4.0",
    )
    first = GPS_STEP * 3 / 200.0 + BOOT_US * 1e-6 + GPS_DELAY_MS * 1e-3  # stamps as logged
    assert log.gnss["t"][0] == pytest.approx(first, abs=1e-9)
    assert log.where == {
        "imu": f"{path}:sensor_combined",
        "gnss": f"{path}:sensor_gps",
        "reference": f"{path}:vehicle_global_position",
    }
    assert log.info.source == "PX4 ULog flight.ulg (INSBENCH_SIM, PX4 unknown version)"
    with pytest.raises(LogError, match="option 'vehicel': the px4 importer takes 'vehicle'"):
        read_source("px4", path, vehicel="air")
    with pytest.raises(LogError, match="vehicle"):
        px4.read(path, vehicle="boat")
    with pytest.raises(LogError, match="max_gap_s = '0.1'"):
        px4.read(path, max_gap_s="0.1")


def test_no_3d_fix(short_flight, tmp_path):
    traj, imu = short_flight
    name, fields, columns = _gps(traj, "int", True)
    columns["fix_type"] = np.full(len(columns["fix_type"]), 2)
    path = tmp_path / "flight.ulg"
    write_ulog(path, [_sensor_combined(imu), (name, fields, columns)])
    with pytest.raises(LogError, match="no fix with fix_type >= 3"):
        px4.read(path)


def test_not_a_ulog(tmp_path):
    path = tmp_path / "notes.ulg"
    path.write_text("timestamp,gyro\n0,1\n")
    with pytest.raises(LogError, match="not a readable PX4 ULog file") as err:
        import_log("px4", path, tmp_path / "run")
    assert str(path) in str(err.value)
    with pytest.raises(LogError, match="no such file"):
        px4.read(tmp_path / "absent.ulg")


def test_without_pyulog(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyulog", None)  # import pyulog now raises ImportError
    with pytest.raises(LogError, match="pip install pyulog") as err:
        px4.read(tmp_path / "flight.ulg")
    assert "flight.ulg" in str(err.value)


# -- the real sample ------------------------------------------------------------------------


def test_real_sample(tmp_path):
    """A CubeOrange on a VTOL, 6.5 s of sensor_combined, mostly on the ground; its EKF (PX4
    v1.11) fused no GNSS position in this excerpt, so there is no global position: the IMU and
    the fixes are sane, and the import says why the log cannot be a reference."""
    if not SAMPLE.is_file():
        pytest.skip(f"{SAMPLE}: absent (a clone without ../shared/data)")
    ulog = px4.open_ulog(SAMPLE)
    warnings = []
    imu = px4.imu_table(ulog, SAMPLE, warnings)
    # The logger's snapshot row, 161 ms before the stream, is dropped; the rest has no gap.
    assert len(warnings) == 1 and "161.3 ms before the stream" in warnings[0], warnings
    assert len(imu["t"]) == 1297 and 6.0 < imu["t"][-1] - imu["t"][0] < 7.0
    assert np.median(np.diff(imu["t"])) == pytest.approx(0.00489, abs=1e-4)  # IMU_INTEG_RATE 200
    assert np.diff(imu["t"]).max() < 0.0055
    accel = np.stack([imu[f"accel_{a}"] for a in "xyz"], axis=1)
    gyro = np.stack([imu[f"gyro_{a}"] for a in "xyz"], axis=1)
    assert 9.4 < np.median(np.linalg.norm(accel, axis=1)) < 10.2  # g at (near) rest
    assert np.median(accel[:, 2]) > 9.0  # FLU: the specific force points up, +z
    assert np.abs(np.median(accel[:, :2], axis=0)).max() < 0.5  # nearly level
    assert np.abs(gyro).max() < 0.1
    # The board's attitude, read as FRD body -> NED (its msg definition), levels the measured
    # specific force: the direction of q checked on real data (the inverse leaves 0.2 m/s^2).
    att = px4.dataset(ulog, SAMPLE, ("vehicle_attitude",), "")
    q = np.stack([att.data[f"q[{k}]"] for k in range(4)], axis=1)
    same = np.isin(att.data["timestamp"] * 1e-6, imu["t"])  # v1.11: stamped at the IMU sample
    force_enu = rotation(quat_nb_from_ned_frd(q[same])).apply(accel)
    assert np.abs(np.median(force_enu[:, :2], axis=0)).max() < 0.03
    name, gnss, undulation = px4.gnss_table(ulog, SAMPLE, 0.110, warnings)
    assert name == "vehicle_gps_position" and len(gnss["t"]) == 32
    assert np.all((gnss["t"] > imu["t"][0] - 1.0) & (gnss["t"] < imu["t"][-1] + 1.0))
    assert np.allclose(gnss["lat_deg"], 63.417, atol=0.01)  # Trondheim, Norway
    assert np.allclose(gnss["lon_deg"], 10.408, atol=0.01)
    assert np.all((gnss["height_m"] > 95.0) & (gnss["height_m"] < 115.0))  # ellipsoidal
    assert np.allclose(undulation[1], 39.95, atol=0.1)  # the receiver's geoid there
    assert np.all((gnss["sigma_h_m"] > 2.0) & (gnss["sigma_h_m"] < 4.0))
    assert len(warnings) == 1  # nothing more about the fixes
    with pytest.raises(LogError) as err:
        import_log("px4", SAMPLE, tmp_path / "run")
    message = str(err.value)
    assert str(SAMPLE) in message and "no vehicle_global_position" in message
    assert "xy_global false throughout" in message
    assert not (tmp_path / "run").exists()
