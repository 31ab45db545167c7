import dataclasses
from dataclasses import replace

import numpy as np
import pytest

import insbench as ib
from insbench.sim.grades import DEG, G0, HOUR, PAPER_TERMS, TERMS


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


@pytest.mark.slow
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


def test_a_grade_simulates_every_term_its_datasheet_defines(still):
    assert ib.GRADES["paper"].terms == PAPER_TERMS
    assert ib.GRADES["industrial"].terms == TERMS
    meas = ib.corrupt(still, "industrial", seed=5)
    assert meas.errors.terms == TERMS and meas.errors.gyro_drift is not None
    assert ib.Scenario(grade="industrial").terms == TERMS
    assert ib.Scenario(grade="paper").terms == PAPER_TERMS


def test_extra_terms_leave_base_draws_unchanged(still):
    base = ib.corrupt(still, "industrial", seed=5, terms=PAPER_TERMS)
    more = ib.corrupt(still, "industrial", seed=5)
    np.testing.assert_array_equal(base.errors.gyro_bias, more.errors.gyro_bias)
    np.testing.assert_array_equal(base.errors.accel_scale_factor, more.errors.accel_scale_factor)
    assert not np.allclose(base.gyro, more.gyro)


def test_the_filters_are_told_which_terms_are_on():
    grade = ib.GRADES["industrial"]
    told = grade.active(PAPER_TERMS)
    assert told.gyro.random_walk == 0.0 and told.gyro.bias_instability == 0.0
    assert told.accel.misalignment == 0.0 and told.accel.quantization == 0.0
    assert told.gyro.bias == grade.gyro.bias and told.gyro.noise_density == grade.gyro.noise_density
    sc = ib.Scenario(grade="industrial", terms=PAPER_TERMS, duration_s=20.0)
    assert ib.build_run(sc, 0).episodes()[1].grade == told
    assert ib.build_run(dataclasses.replace(sc, terms=None), 0).episodes()[1].grade == grade


def test_drift_known_at_an_instant_is_removed_exactly_up_to_it(still):
    # Drift terms only: up to t_known compensate removes it exactly; after it, only the
    # drift's innovations since t_known remain.
    meas = ib.corrupt(still, "industrial", seed=3, terms=("bias_instability", "rate_random_walk"))
    t_known = 1000.0
    back = ib.compensate(meas, meas.errors, t_known=t_known)
    before = meas.t <= t_known
    np.testing.assert_allclose(back.gyro[before], still.gyro[before], atol=1e-15)
    np.testing.assert_allclose(back.accel[before], still.accel[before], atol=1e-15)
    drift = meas.errors.gyro_drift
    k0 = np.searchsorted(meas.t, t_known)
    after = ~before
    innovation = (drift.gauss_markov + drift.random_walk)[after] - drift.known_at(
        meas.t[after], t_known
    )
    np.testing.assert_allclose(back.gyro[after] - still.gyro[after], innovation, atol=1e-15)
    # One sample after t_known the prediction misses by one step's innovation, about
    # sqrt(2 dt / tau) = 0.8 % of the bias instability; far ahead only the random walk is held.
    assert np.abs(innovation[0]).max() < 0.1 * ib.GRADES["industrial"].gyro.bias_instability
    np.testing.assert_allclose(
        drift.known_at(np.array([t_known + 1e6]), t_known), drift.random_walk[k0][None], atol=1e-18
    )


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
