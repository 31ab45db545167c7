import numpy as np
import pytest

import insbench as ib
from insbench.nav import normal_gravity

LATITUDES_DEG = (0.0, 30.42, 60.0, -45.0)
HEADINGS_DEG = (0.0, 37.0, 90.0, 200.0, -120.0)


@pytest.mark.parametrize("family", sorted(ib.FAMILIES))
def test_error_free_round_trip_under_1_cm_after_3000_s(family):
    traj = ib.make_trajectory(family, 3000.0, 100.0, seed=3)
    nav = ib.mechanize(ib.ideal_imu(traj), traj.initial_state(), traj.origin_lla)
    err = np.linalg.norm(nav.enu - traj.enu, axis=1)
    assert err.max() < 0.01
    np.testing.assert_allclose(nav.vel_enu, traj.vel_enu, atol=1e-6)
    assert np.max(np.abs(np.abs(np.sum(nav.quat_nb * traj.quat_nb, axis=1)) - 1)) < 1e-12


@pytest.mark.parametrize("lat_deg", LATITUDES_DEG)
def test_stationary_imu_reads_plus_g_up_and_earth_rate(lat_deg):
    lat = np.deg2rad(lat_deg)
    w = 7.292115e-5
    for yaw_deg in HEADINGS_DEG:
        yaw = np.deg2rad(yaw_deg)
        origin = np.array([lat, 0.3, 250.0])
        imu = ib.ideal_imu(ib.stationary(origin, (0.0, 0.0, yaw), duration_s=2.0))
        g = normal_gravity(lat, 250.0)
        np.testing.assert_allclose(imu.accel, np.tile([0.0, 0.0, g], (len(imu), 1)), atol=1e-9)
        # ENU earth rate (0, w cos L, w sin L) seen from a level body with yaw from East:
        # C_bn = Rz(yaw)^T.
        w_b = [np.sin(yaw) * w * np.cos(lat), np.cos(yaw) * w * np.cos(lat), w * np.sin(lat)]
        np.testing.assert_allclose(imu.gyro, np.tile(w_b, (len(imu), 1)), atol=1e-15)


def test_tilted_stationary_imu_sees_gravity_in_body_axes():
    # Nose up 10 deg is negative pitch (right-handed about y left): gravity reaction tips
    # toward body +x.
    imu = ib.ideal_imu(ib.stationary(euler=(0.0, np.deg2rad(-10.0), 0.0), duration_s=1.0))
    g = normal_gravity(ib.DEFAULT_ORIGIN_LLA[0], ib.DEFAULT_ORIGIN_LLA[2])
    assert imu.accel[0, 0] == pytest.approx(g * np.sin(np.deg2rad(10.0)), rel=1e-9)
    assert imu.accel[0, 2] == pytest.approx(g * np.cos(np.deg2rad(10.0)), rel=1e-9)


def _rest_with(gyro_bias=(0, 0, 0), accel_bias=(0, 0, 0), seconds=60.0):
    traj = ib.stationary(duration_s=seconds)
    imu = ib.ideal_imu(traj)
    meas = ib.ImuData(imu.t, imu.gyro + gyro_bias, imu.accel + accel_bias, imu.rate_hz)
    return traj, ib.mechanize(meas, traj.initial_state(), traj.origin_lla)


def test_accel_bias_error_grows_as_b_t2_over_2():
    b = np.array([2e-3, -1e-3, 3e-3])  # m/s^2, level body with yaw 0: body = ENU axes
    traj, nav = _rest_with(accel_bias=b)
    err = nav.enu[-1] - traj.enu[-1]
    np.testing.assert_allclose(err, b * 60.0**2 / 2, rtol=0.05)


def test_gyro_bias_horizontal_error_grows_as_g_eps_t3_over_6():
    eps = np.deg2rad(100.0) / 3600.0  # rad/s about body x = East: tilts, North error
    traj, nav = _rest_with(gyro_bias=(eps, 0.0, 0.0))
    err = nav.enu[-1] - traj.enu[-1]
    g = normal_gravity(ib.DEFAULT_ORIGIN_LLA[0], ib.DEFAULT_ORIGIN_LLA[2])
    assert np.hypot(err[0], err[1]) == pytest.approx(g * eps * 60.0**3 / 6, rel=0.10)
    # The INS believes the body turned +eps t about East, so it resolves the true specific
    # force (0, 0, g) as (0, -g eps t, g): it accelerates South. Sign checked, not just size.
    assert err[1] < 0


def test_mechanize_output_times_and_length():
    traj = ib.make_trajectory("land", 10.0, 100.0, seed=0)
    imu = ib.ideal_imu(traj)
    assert len(imu) == len(traj) - 1
    np.testing.assert_array_equal(imu.t, traj.t[1:])
    nav = ib.mechanize(imu, traj.initial_state())
    np.testing.assert_array_equal(nav.t, traj.t)
    np.testing.assert_array_equal(nav.origin_lla, traj.lla[0])


def test_nav_solution_at_times():
    traj = ib.make_trajectory("land", 10.0, 100.0, seed=0)
    sub = traj.at([1.0, 2.5, 10.0])
    np.testing.assert_array_equal(sub.t, [1.0, 2.5, 10.0])
    with pytest.raises(ValueError, match="not sample times"):
        traj.at([1.005])
