import numpy as np
import pytest

import insbench as ib


@pytest.fixture(scope="module", params=sorted(ib.FAMILIES))
def traj(request):
    return ib.make_trajectory(request.param, 1200.0, 100.0, seed=4)


def test_shapes_units_and_start(traj):
    n = len(traj)
    assert n == 120001
    for name in ("lla", "enu", "vel_enu", "euler"):
        arr = getattr(traj, name)
        assert arr.shape == (n, 3) and arr.dtype == np.float64
    assert traj.quat_nb.shape == (n, 4)
    np.testing.assert_allclose(np.linalg.norm(traj.quat_nb, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(traj.origin_lla, ib.DEFAULT_ORIGIN_LLA)
    np.testing.assert_allclose(np.rad2deg(traj.lla[0, :2]), [30.42, -9.60])


def test_motion_is_smooth_and_within_family_limits(traj):
    imu = ib.ideal_imu(traj)
    # C2 motion: specific force and rates change by small amounts between 10 ms samples.
    assert np.max(np.abs(np.diff(imu.accel, axis=0))) < 0.05
    assert np.max(np.abs(np.diff(imu.gyro, axis=0))) < 0.01
    speed = np.linalg.norm(traj.vel_enu, axis=1)
    assert speed.max() > 5.0  # it moves
    if traj.family == "land":
        assert np.max(np.abs(imu.accel[:, 1])) < 3.0 + 0.05  # lateral accel <= 3 m/s^2
        np.testing.assert_allclose(traj.euler[:, 0], 0.0, atol=1e-12)  # zero roll
    if traj.family == "air":
        # Coordinated turns keep the specific force in the body x-z plane.
        assert np.max(np.abs(imu.accel[:, 1])) < 0.05
        assert np.ptp(traj.euler[:, 0]) > np.deg2rad(20.0)
    if traj.family in ("land", "paper"):
        # Warm-up standstill of Table 3 (5 s).
        assert np.max(speed[:500]) == 0.0
    height = traj.lla[:, 2] - traj.lla[0, 2]
    assert np.ptp(height) > 10.0  # altitude changes
    band = ib.FAMILIES[traj.family].altitude_band_m
    assert np.max(np.abs(height)) <= band + 1.0  # ... and climbs turn back in time


@pytest.mark.parametrize("family", sorted(ib.FAMILIES))
def test_height_stays_in_the_family_band_over_seeds(family):
    band = ib.FAMILIES[family].altitude_band_m
    for seed in range(8):
        traj = ib.make_trajectory(family, 3000.0, 10.0, seed)
        assert np.max(np.abs(traj.lla[:, 2] - traj.lla[0, 2])) <= band + 1.0


def test_turns_in_both_directions(traj):
    yaw_rate = np.diff(np.unwrap(traj.euler[:, 2])) * 100.0
    assert yaw_rate.max() > 0.01 and yaw_rate.min() < -0.01


def test_determinism():
    a = ib.make_trajectory("paper", 300.0, 100.0, seed=9)
    b = ib.make_trajectory("paper", 300.0, 100.0, seed=9)
    c = ib.make_trajectory("paper", 300.0, 100.0, seed=10)
    np.testing.assert_array_equal(a.lla, b.lla)
    np.testing.assert_array_equal(a.quat_nb, b.quat_nb)
    assert not np.array_equal(a.lla, c.lla)


def test_any_duration_and_rate():
    t = ib.make_trajectory("air", 12.5, 50.0, seed=0)
    assert len(t) == 626 and t.t[-1] == pytest.approx(12.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"duration_s": 0.0}, r"duration_s = 0.0: must be a finite number > 0"),
        ({"duration_s": -5}, r"duration_s = -5"),
        ({"rate_hz": 0}, r"rate_hz = 0"),
        ({"family": "boat"}, r"family = 'boat': allowed values are 'land', 'air', 'paper'"),
        ({"origin_lla": [np.deg2rad(91.0), 0.0, 0.0]}, r"origin latitude \(rad\) = .*\(-1.57"),
        ({"duration_s": float("nan")}, r"duration_s = nan"),
    ],
)
def test_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ib.make_trajectory(**kwargs)
