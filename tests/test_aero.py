import numpy as np
import pytest
from scipy.signal import welch

from insbench.nav.rotation import quat_from_euler_array, rotate_array
from insbench.sim import aero
from insbench.validation import InputError

FT, KT = 0.3048, 1852.0 / 3600.0
RATE_HZ = 100.0


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _plan(duration_s=300.0, speed=(100.0, 100.0), turn_rate=0.0, rate_hz=RATE_HZ):
    """Level flight 1500 m up at speed[0], changing to speed[1] over 100-130 s, with a left
    turn of yaw rate turn_rate (rad/s) ramped in over 60-65 s and out over 240-245 s."""
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    v = speed[0] + (speed[1] - speed[0]) * _smoothstep((t - 100.0) / 30.0)
    yaw_rate = turn_rate * (_smoothstep((t - 60.0) / 5.0) - _smoothstep((t - 240.0) / 5.0))
    yaw = 0.3 + np.concatenate([[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]))]) / rate_hz
    vel = v[:, None] * np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(t)], axis=1)
    return t, vel, np.full_like(t, 1500.0), yaw


def _gens(seed):
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)]


def _fly(seed, plan, **kw):
    t, vel, height, _ = plan
    return aero.aircraft_motion(t, vel, height, *_gens(seed), **kw)


def _body(euler, vec_enu):
    return rotate_array(quat_from_euler_array(euler), vec_enu, inverse=True)


def test_isa_density():
    np.testing.assert_allclose(aero.air_density(0.0), 1.225, rtol=1e-3)
    np.testing.assert_allclose(aero.air_density(np.array([1500.0, 0.0])), [1.058, 1.225], rtol=1e-3)
    with pytest.raises(InputError, match="height_m"):
        aero.air_density(np.array([0.0, 12000.0]))


def test_dryden_low_altitude_formulas():
    sigma, length = aero.dryden_parameters(500.0 * FT, "light")
    sigma_w = 0.1 * 15.0 * KT
    shape = 0.177 + 0.000823 * 500.0
    np.testing.assert_allclose(sigma, [sigma_w / shape**0.4] * 2 + [sigma_w], rtol=1e-12)
    np.testing.assert_allclose(length, [500.0 * FT / shape**1.2] * 2 + [500.0 * FT], rtol=1e-12)
    # Floored at 10 ft: the scale lengths do not shrink to zero at the ground.
    np.testing.assert_array_equal(
        aero.dryden_parameters(0.0, "severe")[1], aero.dryden_parameters(10.0 * FT, "severe")[1]
    )


@pytest.mark.parametrize(
    "severity, table_3750, table_7500",
    [("light", 7.4, 6.7), ("moderate", 10.6, 10.1), ("severe", 23.0, 23.6)],
)
def test_dryden_high_altitude_table(severity, table_3750, table_7500):
    # MIL-F-8785C Fig. 7 at 3750 and 7500 ft, ft/s, interpolated to 5000 ft.
    sigma, length = aero.dryden_parameters(5000.0 * FT, severity)
    expected = (table_3750 + (table_7500 - table_3750) * 1250.0 / 3750.0) * FT
    np.testing.assert_allclose(sigma, [expected] * 3, rtol=1e-12)
    np.testing.assert_allclose(length, [1750.0 * FT] * 3, rtol=1e-12)


def test_dryden_transition_interpolates_between_the_models():
    low_sigma = 0.1 * 15.0 * KT  # the low-altitude model at 1000 ft: isotropic, L = h
    high_sigma = (6.9 + (7.4 - 6.9) * 250.0 / 2000.0) * FT  # Fig. 7, 1e-2, at 2000 ft
    sigma, length = aero.dryden_parameters(1500.0 * FT, "light")
    np.testing.assert_allclose(sigma, [0.5 * (low_sigma + high_sigma)] * 3, rtol=1e-12)
    np.testing.assert_allclose(length, [0.5 * (1000.0 + 1750.0) * FT] * 3, rtol=1e-12)
    for edge_ft in (1000.0, 2000.0):  # continuous where the models meet
        below = aero.dryden_parameters((edge_ft - 1e-6) * FT, "light")
        above = aero.dryden_parameters((edge_ft + 1e-6) * FT, "light")
        np.testing.assert_allclose(below, above, rtol=1e-6)
    sigma, length = aero.dryden_parameters(1500.0, "none")
    np.testing.assert_array_equal(sigma, 0.0)
    assert np.all(length > 0.0)


def test_dryden_parameters_refuse_bad_input():
    with pytest.raises(InputError) as err:
        aero.dryden_parameters(100.0, "medium")
    assert all(s in str(err.value) for s in ("severity", "'medium'", "'light'", "'severe'"))
    with pytest.raises(InputError) as err:
        aero.dryden_parameters(-1.0, "light")
    assert all(s in str(err.value) for s in ("height_agl_m", "-1.0", "[0.0, 24384"))


def test_dryden_spectra_and_variances():
    sigma, length = aero.dryden_parameters(100.0, "moderate")  # L_u = 263 m, L_w = 100 m
    speed, rate_hz = 80.0, 10.0
    gusts = aero.dryden_gusts(
        int(4 * 3600 * rate_hz), rate_hz, speed, sigma, length, np.random.default_rng(1)
    )
    np.testing.assert_allclose(gusts.var(axis=0), sigma**2, rtol=0.1)
    f_hz, psd_hz = welch(gusts, fs=rate_hz, nperseg=2048, axis=0)
    omega, psd = 2.0 * np.pi * f_hz, psd_hz / (2.0 * np.pi)  # one-sided per rad/s
    tau = length / speed
    expected = np.stack(
        [
            sigma[0] ** 2 * 2.0 * tau[0] / np.pi / (1.0 + (tau[0] * omega) ** 2),
            *(
                sigma[i] ** 2
                * tau[i]
                / np.pi
                * (1.0 + 3.0 * (tau[i] * omega) ** 2)
                / (1.0 + (tau[i] * omega) ** 2) ** 2
                for i in (1, 2)
            ),
        ],
        axis=1,
    )
    # Bands well inside 0.2 V / L_u = 0.06 rad/s .. 0.2 x Nyquist = 6.3 rad/s.
    edges = np.geomspace(0.3, 3.0, 6)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        band = (omega >= lo) & (omega < hi)
        ratio = psd[band].mean(axis=0) / expected[band].mean(axis=0)
        np.testing.assert_allclose(ratio, 1.0, atol=0.2)


def test_dryden_gusts_start_stationary():
    sigma, length = aero.dryden_parameters(100.0, "moderate")
    gen = np.random.default_rng(7)
    first = np.array([aero.dryden_gusts(1, 10.0, 80.0, sigma, length, gen)[0] for _ in range(1000)])
    np.testing.assert_allclose(first.var(axis=0), sigma**2, rtol=0.15)


def test_mean_wind_power_law_and_direction():
    wind = aero.mean_wind_enu(np.array([0.0, 10.0, 1500.0]), 6.0, np.pi / 2)
    np.testing.assert_allclose(np.linalg.norm(wind, axis=1), [6.0, 6.0, 6.0 * 150.0 ** (1 / 7)])
    np.testing.assert_allclose(wind[:, [0, 2]], 0.0, atol=1e-12)  # horizontal ...
    assert np.all(wind[:, 1] > 0.0)  # ... blowing toward pi/2, the North


def test_calm_attitude_follows_the_airflow():
    t, vel, height, yaw = plan = _plan(turn_rate=4.0 / 100.0)
    for seed in range(3):
        vel_enu, euler, info = _fly(seed, plan, severity="none", wind_speed_10m_mps=0.0)
        np.testing.assert_array_equal(vel_enu, vel)
        alpha, beta, alpha_0 = info["alpha_rad"], info["beta_rad"], info["zero_lift_alpha_rad"]
        # Air-relative velocity in the body: nose up by alpha, sideslip beta from the right.
        speed = np.linalg.norm(vel, axis=1)[:, None]
        expected = speed * np.stack(
            [np.cos(alpha) * np.cos(beta), -np.sin(beta), -np.sin(alpha) * np.cos(beta)], axis=1
        )
        np.testing.assert_allclose(_body(euler, vel_enu), expected, rtol=0, atol=1e-9 * 100.0)
        straight, turn = t < 55.0, (t > 70.0) & (t < 230.0)
        # Level cruise at the run's mean airspeed: the drawn cruise angle of attack, 2-5 deg;
        # nose up is negative pitch, the yaw is the air course plus the sideslip.
        assert np.ptp(alpha[straight]) < 1e-9
        assert np.deg2rad(2.0) <= alpha[0] <= np.deg2rad(5.0)
        np.testing.assert_allclose(euler[straight, 1], -alpha[straight], atol=1e-9)
        np.testing.assert_allclose(euler[straight, 2], yaw[straight] + beta[straight], atol=1e-9)
        # Steady level left turn: banked left by atan(V psi_dot / g), load factor
        # n = 1 / cos(bank), and the lift coefficient, so alpha - alpha_0, grows by n.
        lateral = 100.0 * 0.04 / aero.G0
        np.testing.assert_allclose(-euler[turn, 0], np.arctan(lateral), atol=np.deg2rad(0.5))
        load = np.hypot(1.0, lateral)
        np.testing.assert_allclose(info["load_factor"][turn], load, rtol=1e-6)
        np.testing.assert_allclose(alpha[turn] - alpha_0, load * (alpha[0] - alpha_0), rtol=1e-6)
        assert np.all(alpha[turn] > alpha[0] + 0.05 * (alpha[0] - alpha_0))


def test_slow_flight_raises_the_angle_of_attack():
    t, vel, height, _ = plan = _plan(speed=(100.0, 70.0))
    _, _, info = _fly(0, plan, severity="none", wind_speed_10m_mps=0.0)
    alpha, alpha_0 = info["alpha_rad"], info["zero_lift_alpha_rad"]
    # Same lift at a lower dynamic pressure: C_L, so alpha - alpha_0, grows as 1 / V^2.
    np.testing.assert_allclose(alpha[-1] - alpha_0, (alpha[0] - alpha_0) / 0.7**2, rtol=1e-9)
    # W/S is set so that level flight at the mean airspeed has the drawn cruise angle.
    mean_speed = np.mean(np.linalg.norm(vel, axis=1))
    q = 0.5 * aero.air_density(1500.0) * mean_speed**2
    alpha_mean = alpha_0 + info["wing_loading_pa"] / (q * info["lift_slope_per_rad"])
    assert np.deg2rad(2.0) <= alpha_mean <= np.deg2rad(5.0)
    assert 500.0 < info["wing_loading_pa"] < 5000.0


def test_wind_and_light_turbulence():
    t, vel, height, _ = plan = _plan(turn_rate=4.0 / 100.0)
    straight = t < 55.0
    for seed in range(3):
        vel_enu, euler, info = _fly(seed, plan)
        _, _, calm = _fly(seed, plan, severity="none", wind_speed_10m_mps=0.0)
        alpha, beta = np.rad2deg(info["alpha_rad"]), np.rad2deg(info["beta_rad"])
        # The gusts scatter the angle of attack about the same trim (same aircraft draws).
        trim = np.rad2deg(calm["alpha_rad"][0])
        assert abs(np.median(alpha[straight]) - trim) < 0.3
        assert 0.3 < np.std(alpha) < 1.5
        # Coordinated: the sideslip of imperfect coordination (0.5 deg) plus the lateral
        # gust faster than the weathercock response (about 0.65 deg at sigma_v = 2.2 m/s).
        assert np.std(beta) < 1.0
        assert np.percentile(np.abs(beta), 99) < 2.5
        # Crab and gusts: the body-frame ground velocity is no longer (v, 0, 0).
        vel_body = _body(euler, vel_enu)
        assert np.std(vel_body[:, 1]) > 0.3 and np.std(vel_body[:, 2]) > 0.3
        # The air mass moves at the mean wind plus the gust; the aircraft drifts with it.
        wind_mean = aero.mean_wind_enu(
            np.array([1500.0]), info["wind_speed_10m_mps"], info["wind_direction_rad"]
        )
        np.testing.assert_allclose(np.mean(info["wind_enu"], axis=0), wind_mean[0], atol=1.5)
        assert 6.0 < np.linalg.norm(wind_mean) < 25.0
        assert np.linalg.norm(np.mean(vel_enu - vel, axis=0) - wind_mean[0]) < 1.5


def test_calm_sideslip_is_the_coordination_offset():
    _, _, info = _fly(1, _plan(duration_s=3000.0, rate_hz=10.0), severity="none")
    np.testing.assert_allclose(np.std(info["beta_rad"]), np.deg2rad(0.5), rtol=0.15)
    # Smooth (the yaw rate it adds is continuous): its second difference over 0.1 s stays far
    # below the 2.5e-3 rad RMS a first-order Gauss-Markov process of 5 s would have.
    assert np.max(np.abs(np.diff(info["beta_rad"], n=2))) < 5e-4


def test_altitude_hold_bounds_the_height_wander():
    t, vel, height, _ = plan = _plan(duration_s=3000.0, rate_hz=10.0)
    vel_enu, _, info = _fly(0, plan, severity="moderate")
    sigma_w, tau_w = info["turbulence_sigma_mps"][2], info["turbulence_length_m"][2] / 100.0
    climb = np.cumsum(vel_enu[:, 2]) * (t[1] - t[0])
    # Following the vertical gusts would wander as a random walk, sqrt(2 sigma^2 T t): 570 m
    # after 3000 s. The altitude hold makes the height a stationary process of standard
    # deviation sqrt(T_hold sigma^2 T / 2), 23 m, about a start offset of the same size.
    assert np.std(climb) < 1.5 * np.sqrt(aero.ALTITUDE_HOLD_S * sigma_w**2 * tau_w / 2.0)
    assert np.max(np.abs(climb)) < 200.0
    assert np.std(vel_enu[:, 2]) > 0.5


def test_reproducible_and_streams_independent():
    plan = _plan()
    first, second = _fly(5, plan), _fly(5, plan)
    for a, b in zip(first[:2], second[:2], strict=True):
        np.testing.assert_array_equal(a, b)
    for key, value in first[2].items():
        np.testing.assert_array_equal(value, second[2][key])
    gen_aircraft, gen_wind, _ = _gens(5)
    other = aero.aircraft_motion(*plan[:3], gen_aircraft, gen_wind, np.random.default_rng(99))
    assert not np.allclose(other[0], first[0])
    assert other[2]["wing_loading_pa"] == first[2]["wing_loading_pa"]
    assert other[2]["wind_direction_rad"] == first[2]["wind_direction_rad"]


def test_aircraft_motion_refuses_a_slow_plan():
    t, vel, height, _ = _plan(speed=(100.0, 15.0))
    with pytest.raises(InputError, match="horizontal airspeed 15 m/s"):
        aero.aircraft_motion(t, vel, height, *_gens(0))
