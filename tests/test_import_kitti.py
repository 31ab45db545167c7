"""The KITTI raw OXTS importer on drives written from a simulated run: the round trip within
the format's text precision, the flags, the synthetic fixes' noise and the format's errors."""

import numpy as np
import pytest

import insbench.nav as nav
from insbench.data.frames import rotation
from insbench.data.importers import import_log, read_source
from insbench.data.importers.kitti import OXTS_FIELDS
from insbench.data.native import LogError, read_log
from insbench.sim.imu import ideal_imu
from insbench.sim.trajectory import make_trajectory

START = np.datetime64("2011-09-26T13:02:25.964389445", "ns")
POS_ACCURACY_M = 0.03


@pytest.fixture(scope="module")
def run():
    traj = make_trajectory("land", 120.0, 100.0, seed=1)
    return traj, ideal_imu(traj)


def oxts_rows(traj, imu, every=1):
    """OXTS records (N, 30) at the IMU's times, every ``every``-th, and their times, s."""
    k = np.arange(0, len(imu.t), every)
    i = k + 1  # imu sample k is at traj.t[k + 1]
    lat, lon, alt = np.rad2deg(traj.lla[i, 0]), np.rad2deg(traj.lla[i, 1]), traj.lla[i, 2]
    roll, pitch, yaw = traj.euler[i].T
    ve, vn, vu = traj.vel_enu[i].T
    # Forward and leftward velocity parallel to the surface: the ENU velocity turned by -yaw.
    vf, vl = np.cos(yaw) * ve + np.sin(yaw) * vn, -np.sin(yaw) * ve + np.cos(yaw) * vn
    ax, ay, az = imu.accel[k].T
    wx, wy, wz = imu.gyro[k].T
    n = len(k)
    pos_acc = POS_ACCURACY_M + 0.01 * np.sin(np.arange(n))  # median POS_ACCURACY_M
    cols = [
        lat,
        lon,
        alt,
        roll,
        pitch,
        yaw,
        vn,
        ve,
        vf,
        vl,
        vu,
        ax,
        ay,
        az,
        ax,
        ay,
        az,
        wx,
        wy,
        wz,
        wx,
        wy,
        wz,
        pos_acc,
        np.full(n, 0.01),
        np.full(n, 4.0),
        np.full(n, 11.0),
        np.full(n, 6.0),
        np.full(n, 6.0),
        np.full(n, 6.0),
    ]
    assert len(cols) == len(OXTS_FIELDS)
    return np.stack(cols, axis=1), imu.t[k]


def write_drive(folder, rows, t):
    """A drive folder as the devkit lays it out: oxts/timestamps.txt and oxts/data/*.txt,
    numbers as the real records print them (14 significant digits)."""
    data = folder / "oxts" / "data"
    data.mkdir(parents=True)
    stamps = START + np.rint(t * 1e9).astype("timedelta64[ns]")
    text = "\n".join(s.replace("T", " ") for s in np.datetime_as_string(stamps, unit="ns"))
    (folder / "oxts" / "timestamps.txt").write_text(text + "\n")
    for k, row in enumerate(rows):
        (data / f"{k:010d}.txt").write_text(" ".join(f"{v:.14g}" for v in row) + "\n")
    return folder


def angle_between(q1, q2):
    return (rotation(q1).inv() * rotation(q2)).magnitude()


def enu(table, origin):
    lla = np.stack(
        [np.deg2rad(table["lat_deg"]), np.deg2rad(table["lon_deg"]), table["height_m"]], axis=1
    )
    return nav.lla_to_enu(lla, origin)


@pytest.mark.slow
def test_100hz_drive_round_trips(tmp_path, run):
    traj, imu = run
    rows, t = oxts_rows(traj, imu)
    src = write_drive(tmp_path / "2011_09_26_drive_0001_extract", rows, t)
    info = import_log("kitti", src, tmp_path / "log", gnss_rate_hz=10.0)
    log = read_log(tmp_path / "log")
    assert info.digest == log.info.digest
    i = np.arange(1, len(traj.t))
    # Times: nanosecond stamps, s from the first record.
    np.testing.assert_allclose(log.imu["t"], t - t[0], atol=2e-9)
    np.testing.assert_array_equal(log.reference["t"], log.imu["t"])
    # IMU: the 14 digits of the text.
    gyro = np.stack([log.imu[f"gyro_{a}"] for a in "xyz"], axis=1)
    accel = np.stack([log.imu[f"accel_{a}"] for a in "xyz"], axis=1)
    np.testing.assert_allclose(gyro, imu.gyro, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(accel, imu.accel, rtol=1e-13)
    # Reference: positions in ENU metres about the first record, velocity, attitude.
    origin = traj.lla[1]
    np.testing.assert_allclose(log.info.origin_lla, origin, rtol=1e-13)
    truth_enu = nav.lla_to_enu(traj.lla[i], origin)
    np.testing.assert_allclose(enu(log.reference, log.info.origin_lla), truth_enu, atol=1e-6)
    vel = np.stack([log.reference[c] for c in ("vel_e", "vel_n", "vel_u")], axis=1)
    np.testing.assert_allclose(vel, traj.vel_enu[i], atol=1e-12)
    quat = np.stack([log.reference[c] for c in ("qw", "qx", "qy", "qz")], axis=1)
    assert angle_between(quat, traj.quat_nb[i]).max() < 1e-12
    # What the run is.
    assert log.info.vehicle == "ground"
    assert "CC BY-NC-SA 3.0" in log.info.licence
    assert "2011_09_26_drive_0001_extract" in log.info.source
    assert not log.info.reference_independent
    assert log.info.gnss_in_reference and log.info.gnss_synthetic
    assert log.info.reference_sigma_m == pytest.approx(POS_ACCURACY_M, abs=1e-3)
    assert log.info.imu_to_body == (1.0, 0.0, 0.0, 0.0)
    assert log.info.max_gap_s == pytest.approx(0.1)
    assert not any(w.startswith("kitti:") for w in log.info.warnings)
    # Synthetic fixes: every 0.1 s from the first record, the stated noise per ENU axis.
    fixes = log.gnss
    np.testing.assert_allclose(np.diff(fixes["t"]), 0.1, atol=1e-9)
    assert fixes["t"][0] == pytest.approx(0.1)
    truth = np.stack([np.interp(fixes["t"], t - t[0], truth_enu[:, k]) for k in range(3)], 1)
    err = enu(fixes, log.info.origin_lla) - truth
    assert len(err) > 1000
    assert np.abs(err.mean(axis=0)).max() < 0.5
    std = err.std(axis=0)
    np.testing.assert_allclose(std, [2.5, 2.5, 5.0], rtol=0.1)
    np.testing.assert_array_equal(fixes["sigma_h_m"], 2.5)
    np.testing.assert_array_equal(fixes["sigma_v_m"], 5.0)
    assert (log.info.gnss_sigma_h_m, log.info.gnss_sigma_v_m) == (2.5, 5.0)


def test_10hz_synced_drive(tmp_path, run):
    traj, imu = run
    rows, t = oxts_rows(traj, imu, every=10)
    src = write_drive(tmp_path / "2011_09_26_drive_0001_sync", rows, t)
    import_log("kitti", src, tmp_path / "log", seed=3, gnss_sigma_h_m=1.0)
    log = read_log(tmp_path / "log")
    assert len(log.imu["t"]) == len(rows)
    np.testing.assert_allclose(np.diff(log.imu["t"]), 0.1, atol=2e-9)
    np.testing.assert_allclose(log.imu["accel_z"], rows[:, OXTS_FIELDS.index("az")], rtol=1e-13)
    assert log.info.max_gap_s == pytest.approx(0.3)
    assert any(w.startswith("kitti:") and "point samples" in w for w in log.info.warnings)
    assert "synced" in log.info.source
    # Default rate 1 Hz; the seed and the sigma as given.
    np.testing.assert_allclose(np.diff(log.gnss["t"]), 1.0, atol=1e-9)
    assert log.info.gnss_sigma_h_m == 1.0
    again = read_source("kitti", src, seed=3, gnss_sigma_h_m=1.0)
    np.testing.assert_array_equal(again.gnss["lat_deg"], log.gnss["lat_deg"])
    other = read_source("kitti", src, seed=4, gnss_sigma_h_m=1.0)
    assert not np.array_equal(other.gnss["lat_deg"], log.gnss["lat_deg"])
    # The oxts folder itself is accepted as the source.
    assert len(read_source("kitti", src / "oxts").imu["t"]) == len(rows)


@pytest.fixture
def small_drive(tmp_path, run):
    traj, imu = run
    rows, t = oxts_rows(traj, imu, every=10)
    return write_drive(tmp_path / "drive_sync", rows[:50], t[:50])


def test_missing_folder_and_files(tmp_path, small_drive):
    with pytest.raises(LogError, match="nowhere: no such folder"):
        read_source("kitti", tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogError, match=r"empty/oxts: missing"):
        read_source("kitti", tmp_path / "empty")
    (small_drive / "oxts" / "timestamps.txt").unlink()
    with pytest.raises(LogError, match=r"timestamps\.txt: missing"):
        read_source("kitti", small_drive)


def test_malformed_record_is_named(small_drive):
    bad = small_drive / "oxts" / "data" / "0000000007.txt"
    fields = bad.read_text().split()
    bad.write_text(" ".join(fields[:5] + ["abc"] + fields[6:]) + "\n")
    with pytest.raises(LogError, match=r"0000000007\.txt line 1: field 6 \(yaw\) is 'abc'"):
        read_source("kitti", small_drive)
    bad.write_text(" ".join(fields[:29]) + "\n")
    with pytest.raises(LogError, match=r"0000000007\.txt line 1: 29 fields, 30 expected"):
        read_source("kitti", small_drive)
    bad.write_text("")
    with pytest.raises(LogError, match=r"0000000007\.txt: empty"):
        read_source("kitti", small_drive)
    bad.unlink()
    with pytest.raises(LogError, match=r"0000000007\.txt missing"):
        read_source("kitti", small_drive)


def test_timestamp_file_problems_are_named(small_drive):
    stamps = small_drive / "oxts" / "timestamps.txt"
    lines = stamps.read_text().splitlines()
    stamps.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(LogError, match=r"timestamps\.txt: 49 time stamp lines, but .* 50 "):
        read_source("kitti", small_drive)
    lines[12] = "2011-09-26 13:02:xx.000000000"
    stamps.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"timestamps\.txt line 13: '2011-09-26 13:02:xx"):
        read_source("kitti", small_drive)


def test_bad_options(small_drive):
    with pytest.raises(LogError, match="gnss_rate_hz"):
        read_source("kitti", small_drive, gnss_rate_hz=0.0)
    with pytest.raises(LogError, match="seed"):
        read_source("kitti", small_drive, seed=1.5)
    with pytest.raises(
        LogError, match="option 'gnss_rate': the kitti importer takes 'gnss_rate_hz'"
    ):
        read_source("kitti", small_drive, gnss_rate=1.0)


def test_scaled_time_stamps_are_named_by_the_step_they_have(tmp_path, run):
    """Times x1000: the importer says what step it measured and what KITTI's is, through the
    real command line."""
    import subprocess
    import sys

    rows, t = oxts_rows(*run, every=10)
    src = write_drive(tmp_path / "drive_sync", rows[:50], t[:50] * 1000.0)
    cmd = [sys.executable, "-m", "insbench", "import", "kitti", str(src), str(tmp_path / "log")]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert "timestamps.txt: the records are 100 s apart (median, 0.01 Hz)" in out.stderr
    assert "0.1 s apart (10 Hz, the synced layout)" in out.stderr
    assert not (tmp_path / "log").exists()
