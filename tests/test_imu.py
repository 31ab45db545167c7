from dataclasses import replace

import numpy as np
import pytest

import insbench as ib
from insbench.sim.grades import DEG, G0, HOUR, TERMS


@pytest.fixture(scope="module")
def still():
    return ib.ideal_imu(ib.stationary(duration_s=2000.0))


def test_paper_grade_is_table_3():
    g = ib.GRADES["paper"]
    assert g.rate_hz == 100.0 and g.warmup_s == 5.0
    assert g.gyro.scale_factor == 0.05
    assert g.gyro.bias == pytest.approx(100.0 * DEG / HOUR)
    assert g.gyro.noise_density == pytest.approx(0.1 * DEG)
    assert g.accel.scale_factor == 0.01
    assert g.accel.bias == pytest.approx(1000e-6 * G0)
    assert g.accel.noise_density == pytest.approx(500e-6 * G0)


@pytest.mark.parametrize("grade", sorted(ib.GRADES))
def test_allan_deviation_at_1s_matches_density(still, grade):
    g = ib.GRADES[grade]
    meas = ib.corrupt(still, grade, seed=7, terms=("noise",))
    for noise, density in (
        (meas.gyro - still.gyro, g.gyro.noise_density),
        (meas.accel - still.accel, g.accel.noise_density),
    ):
        adev = ib.allan_deviation(noise, g.rate_hz, [1.0, 10.0])
        np.testing.assert_allclose(adev[0], density, rtol=0.10)
        # white noise: sigma(tau) = N / sqrt(tau)
        np.testing.assert_allclose(adev[1], density / np.sqrt(10.0), rtol=0.15)


def test_constants_are_table_magnitude_with_random_sign(still):
    meas = ib.corrupt(still, "paper", seed=3)
    e, g = meas.errors, ib.GRADES["paper"]
    np.testing.assert_allclose(np.abs(e.gyro_scale_factor), g.gyro.scale_factor)
    np.testing.assert_allclose(np.abs(e.gyro_bias), g.gyro.bias)
    np.testing.assert_allclose(np.abs(e.accel_scale_factor), g.accel.scale_factor)
    np.testing.assert_allclose(np.abs(e.accel_bias), g.accel.bias)
    signs = np.concatenate(
        [np.sign(ib.corrupt(still, "paper", s).errors.gyro_bias) for s in range(20)]
    )
    assert 0.3 < np.mean(signs > 0) < 0.7


def test_eq_5_6_deterministic_part_and_compensate(still):
    meas = ib.corrupt(still, "consumer", seed=1, terms=("scale_factor", "bias", "misalignment"))
    e = meas.errors
    expected = still.gyro @ (np.eye(3) + np.diag(e.gyro_scale_factor) + e.gyro_misalignment).T
    np.testing.assert_allclose(meas.gyro, expected + e.gyro_bias, rtol=0, atol=1e-15)
    assert np.all(np.diag(e.gyro_misalignment) == 0) and np.any(e.gyro_misalignment != 0)
    back = ib.compensate(meas, e)
    np.testing.assert_allclose(back.gyro, still.gyro, atol=1e-15)
    np.testing.assert_allclose(back.accel, still.accel, atol=1e-12)


def test_extra_terms_are_opt_in_and_leave_base_draws_unchanged(still):
    base = ib.corrupt(still, "industrial", seed=5)
    more = ib.corrupt(still, "industrial", seed=5, terms=TERMS)
    np.testing.assert_array_equal(base.errors.gyro_bias, more.errors.gyro_bias)
    np.testing.assert_array_equal(base.errors.accel_scale_factor, more.errors.accel_scale_factor)
    assert not np.allclose(base.gyro, more.gyro)


def test_gauss_markov_bias_has_configured_sigma(still):
    spec = replace(ib.GRADES["industrial"].gyro, bias_instability=1e-3, bias_corr_time_s=5.0)
    grade = replace(ib.GRADES["industrial"], gyro=spec)
    meas = ib.corrupt(still, grade, seed=2, terms=("bias_instability",))
    gm = meas.gyro - still.gyro
    assert np.std(gm) == pytest.approx(1e-3, rel=0.1)
    lag = int(5.0 * 100)  # autocorrelation at one correlation time: exp(-1)
    rho = np.mean([np.corrcoef(gm[:-lag, i], gm[lag:, i])[0, 1] for i in range(3)])
    assert rho == pytest.approx(np.exp(-1.0), abs=0.1)


def test_quantization_rounds_to_lsb(still):
    meas = ib.corrupt(still, "consumer", seed=0, terms=("bias", "quantization"))
    lsb = ib.GRADES["consumer"].accel.quantization
    np.testing.assert_allclose(meas.accel / lsb, np.round(meas.accel / lsb), atol=1e-6)


def test_rate_random_walk_grows_as_sqrt_time():
    imu = ib.ideal_imu(ib.stationary(duration_s=400.0))
    finals = np.array(
        [
            (ib.corrupt(imu, "consumer", s, terms=("rate_random_walk",)).gyro - imu.gyro)[-1]
            for s in range(40)
        ]
    )
    k = ib.GRADES["consumer"].gyro.random_walk
    assert np.std(finals) == pytest.approx(k * np.sqrt(400.0), rel=0.2)


def test_same_seed_same_bytes_different_seed_differs(still):
    a, b = ib.corrupt(still, "paper", 11), ib.corrupt(still, "paper", 11)
    np.testing.assert_array_equal(a.gyro, b.gyro)
    np.testing.assert_array_equal(a.accel, b.accel)
    c = ib.corrupt(still, "paper", 12)
    assert not np.array_equal(a.gyro, c.gyro)


def test_bad_inputs_name_argument_value_and_allowed(still):
    with pytest.raises(ValueError, match=r"grade = 'navy'.*'paper'"):
        ib.corrupt(still, "navy")
    with pytest.raises(ValueError, match=r"terms = 'drift'"):
        ib.corrupt(still, "paper", terms=("drift",))
    with pytest.raises(
        ValueError, match=r"terms = 'misalignment': grade 'paper' defines no misalignment"
    ):
        ib.corrupt(still, "paper", terms=("misalignment",))
    gyro = still.gyro.copy()
    gyro[10, 1] = np.nan
    with pytest.raises(ValueError, match=r"ImuData.gyro: value nan at index \(10, 1\)"):
        ib.ImuData(still.t, gyro, still.accel, 100.0)
    with pytest.raises(ValueError, match=r"rate_hz = 0"):
        ib.ImuData(still.t, still.gyro, still.accel, 0.0)


def test_span_selects_whole_intervals(still):
    part = still.span(10.0, 20.0)
    assert part.t[0] == pytest.approx(10.01) and part.t[-1] == pytest.approx(20.0)
    assert len(part) == 1000
