"""The ekf / ekf-sf baselines and their filter engine (insbench.filters): linearisation,
observability, consistency, accuracy."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

import insbench as ib
from insbench.baselines.ekf import Ekf, EkfScaleFactor
from insbench.filters.dynamics import error_transition
from insbench.filters.states import (
    ACC_BIAS,
    ACC_MIS,
    ACC_SF,
    ATT,
    GYRO_BIAS,
    GYRO_MIS,
    GYRO_SF,
    OFF_DIAGONAL,
    POS,
    VEL,
)
from insbench.nav import local_enu_offset, quat_conj, quat_from_rotvec, quat_mul, rotvec_from_quat
from insbench.protocol.evaluate import evaluate

PAPER = ib.GRADES["paper"]


def quiet(noise_scale, grade=PAPER):
    """The grade with its white-noise densities scaled, so the constant errors dominate."""

    def scaled(spec):
        return dataclasses.replace(spec, noise_density=noise_scale * spec.noise_density)

    return dataclasses.replace(
        grade, name=f"quiet-{noise_scale}", gyro=scaled(grade.gyro), accel=scaled(grade.accel)
    )


def aided(scenario, seed, method=Ekf):
    """Run the filter over the training span of a run, output at every fix."""
    run = ib.build_run(scenario, seed)
    train, _ = run.episodes()
    return run, method().filter().run(train, train.t)


def error_state(run, out):
    """Estimate minus truth in the filter's error-state convention, (K, n)."""
    k = np.searchsorted(run.traj.t, out.t - 1e-9)
    truth, drawn = run.traj, run.meas.errors
    e = np.zeros(out.cov.shape[:2])
    e[:, POS] = local_enu_offset(out.lla, truth.lla[k])
    e[:, VEL] = out.vel_enu - truth.vel_enu[k]
    e[:, ATT] = [
        rotvec_from_quat(quat_mul(tuple(q_hat), quat_conj(tuple(q))))
        for q_hat, q in zip(out.quat_nb, truth.quat_nb[k], strict=True)
    ]
    e[:, ACC_BIAS] = out.accel_bias - drawn.accel_bias
    e[:, GYRO_BIAS] = out.gyro_bias - drawn.gyro_bias
    if e.shape[1] >= 21:
        e[:, ACC_SF] = out.accel_scale_factor - drawn.accel_scale_factor
        e[:, GYRO_SF] = out.gyro_scale_factor - drawn.gyro_scale_factor
    if e.shape[1] == 33:
        rows, cols = np.array(OFF_DIAGONAL).T
        e[:, ACC_MIS] = (out.accel_misalignment - drawn.accel_misalignment)[:, rows, cols]
        e[:, GYRO_MIS] = (out.gyro_misalignment - drawn.gyro_misalignment)[:, rows, cols]
    return e


@pytest.mark.slow
def test_transition_is_the_linearised_mechanization():
    """Phi dx0 predicts the nonlinear strapdown's error growth from each perturbed state."""
    traj = ib.make_trajectory("land", 300.0, 100.0, seed=3)
    imu = ib.ideal_imu(traj)
    k0 = int(np.argmax(np.abs(imu.gyro[:, 2]) > 0.05)) - 200  # a window through a turn
    m = 2000  # 20 s
    start, end = traj.state_at(k0), traj.state_at(k0 + m)
    gyro, accel = imu.gyro[k0 : k0 + m], imu.accel[k0 : k0 + m]
    # Perturbations about the size of the filter's errors: 1 m, 1 cm/s, 0.1 mrad, 1 mg,
    # 2 deg/h, 0.1 % scale factor, 1 mrad misalignment.
    size = np.concatenate(
        [np.repeat([1.0, 1e-2, 1e-4, 1e-2, 1e-5, 1e-3, 1e-3], 3), np.full(12, 1e-3)]
    )
    rows, cols = np.array(OFF_DIAGONAL).T
    for i in range(33):
        dx = np.zeros(33)
        dx[i] = size[i]
        r_m, r_n = ib.radii(start.lla[0])
        h = start.lla[2]
        lla = start.lla + [dx[1] / (r_m + h), dx[0] / ((r_n + h) * np.cos(start.lla[0])), dx[2]]
        quat = np.array(quat_mul(quat_from_rotvec(*dx[ATT]), tuple(start.quat_nb)))
        # The filter's compensation matrices when its estimates are off by dx (A = I + dA).
        a_a, a_g = np.eye(3) + np.diag(dx[ACC_SF]), np.eye(3) + np.diag(dx[GYRO_SF])
        a_a[rows, cols] += dx[ACC_MIS]
        a_g[rows, cols] += dx[GYRO_MIS]
        g_a, g_g = np.linalg.inv(a_a), np.linalg.inv(a_g)
        acc_c, gyro_c = (accel - dx[ACC_BIAS]) @ g_a.T, (gyro - dx[GYRO_BIAS]) @ g_g.T
        nav = ib.mechanize(
            ib.ImuData(imu.t[k0 : k0 + m], gyro_c, acc_c, 100.0),
            ib.NavState(start.t, lla, start.vel_enu + dx[VEL], quat),
        )
        actual = np.concatenate(
            [
                local_enu_offset(nav.lla[-1], end.lla),
                nav.vel_enu[-1] - end.vel_enu,
                rotvec_from_quat(quat_mul(tuple(nav.quat_nb[-1]), quat_conj(tuple(end.quat_nb)))),
                dx[9:],
            ]
        )
        phi, _ = error_transition(
            nav.lla, nav.vel_enu, nav.quat_nb, gyro_c, acc_c, 0.01, 10, g_a, g_g, np.zeros(4), 33
        )
        predicted = phi @ dx
        # What is left is second order in dx: relative size dx[i] itself for scale factors
        # and misalignments.
        tol = 2e-3 if i >= 15 else 2e-4
        assert np.max(np.abs(actual - predicted)) < tol * np.max(np.abs(actual)), i


def test_biases_are_observable_with_turns():
    """Bias-only IMU, low noise, 600 s of aiding on a road with turns: every bias is
    estimated (sigma < 10 % of the datasheet value) and within 3 sigma of the drawn one."""
    grade = quiet(0.01)
    sc = ib.Scenario(
        family="land", grade=grade, duration_s=600.0, train_fraction=0.999, terms=("bias", "noise")
    )
    for seed in (0, 1):
        run, out = aided(sc, seed)
        e = error_state(run, out)
        sigma = np.sqrt(np.diagonal(out.cov[-1]))
        prior = np.repeat([grade.accel.bias, grade.gyro.bias], 3)
        assert np.all(np.abs(e[-1, 9:15]) < 3.0 * sigma[9:15]), seed
        assert np.all(sigma[9:15] < 0.1 * prior), seed
        # Aided positions: of the order of the GNSS sigma (1.5 m horizontal, 3 m vertical).
        rms = np.sqrt(np.mean(e[:, POS] ** 2, axis=0))
        assert np.all(rms < run.fixes.sigma_enu), (seed, rms)


@pytest.mark.slow
def test_nees_is_consistent_on_aided_spans():
    """With only the errors the filter models (bias and noise), the average NEES of the 15
    states over 10 seeds lies inside the chi-square 95 % band (Bar-Shalom, Li and
    Kirubarajan 2001, ch. 5): on average over the span and at >= 90 % of the epochs."""
    n_seeds = 10
    sc = ib.Scenario(duration_s=600.0, train_fraction=0.999, terms=("bias", "noise"))
    nees, nis = [], []
    for seed in range(n_seeds):
        run, out = aided(sc, seed)
        e = error_state(run, out)
        nees.append(np.einsum("ki,kij,kj->k", e, np.linalg.inv(out.cov), e))
        nis.append(out.nis.mean())
    anees = np.mean(nees, axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 15 * n_seeds) / n_seeds
    assert lo < anees.mean() < hi
    assert np.mean((anees > lo) & (anees < hi)) > 0.9
    n_updates = len(nees[0]) * n_seeds
    assert abs(np.mean(nis) - 3.0) < 3.0 * np.sqrt(6.0 / n_updates)  # NIS ~ chi2(3), white


@pytest.mark.slow
def test_coasting_ekf_beats_raw_ins_on_the_paper_grade():
    """Temporal split: aided over the first half, coasting over the scored half."""
    wins = 0
    for seed in range(5):
        run = ib.build_run(ib.Scenario(duration_s=1000.0), seed)
        train, test = run.episodes()
        est = Ekf().fit(train).predict(test)
        raw = ib.score(test.ins.enu[test.ins_index], run.truth_enu)["rmse_3d"]
        wins += ib.score(est.enu, run.truth_enu)["rmse_3d"] < raw
        assert est.enu.shape == (len(test.t), 3) and est.cov.shape == (len(test.t), 3, 3)
        assert np.all(np.linalg.eigvalsh(est.cov) > 0.0)
    assert wins >= 4


@pytest.mark.slow
def test_ekf_sf_estimates_the_gyro_scale_factor_and_beats_ekf():
    """Scale factors dominating (paper grade, noise / 10): ekf-sf pins the z gyro scale
    factor down from the turns of the aided span, and then coasts better than ekf."""
    grade = quiet(0.1)
    wins = 0
    for seed in range(5):
        run = ib.build_run(ib.Scenario(grade=grade, duration_s=1000.0), seed)
        train, test = run.episodes()
        sf = EkfScaleFactor().fit(train).predict(test)
        s_z = sf.info["gyro_scale_factor"][2] - run.meas.errors.gyro_scale_factor[2]
        sigma_z = sf.info["gyro_scale_factor_sigma"][2]
        assert abs(s_z) < 3.0 * sigma_z and sigma_z < 0.25 * grade.gyro.scale_factor, seed
        ekf = Ekf().fit(train).predict(test)
        wins += (
            ib.score(sf.enu, run.truth_enu)["rmse_3d"] < ib.score(ekf.enu, run.truth_enu)["rmse_3d"]
        )
    assert wins >= 4


@pytest.mark.slow
def test_low_rate_covariance_changes_estimates_by_far_less_than_sigma():
    """Phi accumulated at 10 Hz (default) against the IMU rate, 100 Hz, on the paper run."""
    run = ib.build_run(ib.Scenario(duration_s=600.0), 0)
    train, test = run.episodes()
    fine = EkfScaleFactor(cov_rate_hz=100.0).fit(train).predict(test)
    coarse = EkfScaleFactor().fit(train).predict(test)
    sigma = np.sqrt(np.diagonal(fine.cov, axis1=1, axis2=2))
    assert np.max(np.abs(coarse.enu - fine.enu) / sigma) < 0.01
    for key in ("accel_bias", "gyro_bias", "gyro_scale_factor"):
        d = np.subtract(coarse.info[key], fine.info[key]) / fine.info[key + "_sigma"]
        assert np.max(np.abs(d)) < 0.01, key


def test_interleaved_split_with_noise_free_reference_positions():
    """Leaky split: aided at the even epochs (sigma 0, floored to 0.1 m), scored at the odd."""
    sc = ib.Scenario(duration_s=300.0, split="interleaved", gnss_sigma_h_m=0.0, gnss_sigma_v_m=0.0)
    run = ib.build_run(sc, 0)
    train, test = run.episodes()
    est = Ekf().fit(train).predict(test)
    assert ib.score(est.enu, run.truth_enu)["rmse_3d"] < 1.0
    assert est.info["n_updates"] == int(np.sum(train.t < test.t[-1]))
    # One second of paper-grade coasting: the filter's sigma covers the error.
    err = est.enu - run.truth_enu
    sigma = np.sqrt(np.diagonal(est.cov, axis1=1, axis2=2))
    assert np.mean(np.abs(err) < 3.0 * sigma) > 0.95


def test_unavailable_fixes_are_not_used():
    """An outage in the availability mask: no updates there, and the sigma grows through it."""
    run = ib.build_run(ib.Scenario(duration_s=200.0, train_fraction=0.99), 0)
    train, _ = run.episodes()
    mask = np.ones(len(train.t), dtype=bool)
    mask[100:130] = False
    fixes = dataclasses.replace(train.fixes, available=mask)
    out = Ekf().filter().run(dataclasses.replace(train, fixes=fixes), train.t)
    assert len(out.nis) == mask.sum()
    sigma_e = np.sqrt(out.cov[:, 0, 0])
    assert np.all(np.diff(sigma_e[100:130]) > 0.0) and sigma_e[129] > 3.0 * sigma_e[99]


def test_registered_and_guards_its_inputs():
    assert isinstance(ib.make_method("ekf"), Ekf)
    sf = ib.make_method("ekf-sf")
    assert isinstance(sf, EkfScaleFactor) and sf.n_params == 0
    assert sf.filter().n_states(PAPER) == 21 and sf.filter().n_states(ib.GRADES["industrial"]) == 33
    assert sf.filter().n_states(ib.GRADES["industrial"].active(("bias", "noise"))) == 21
    assert ib.make_method("ekf").filter().n_states(ib.GRADES["industrial"]) == 15
    run = ib.build_run(ib.Scenario(duration_s=20.0), 0)
    train, test = run.episodes()
    with pytest.raises(ib.InputError, match="no GNSS fixes"):
        Ekf().predict(dataclasses.replace(test, fixes=None))
    with pytest.raises(ib.InputError, match="IMU sample times"):
        Ekf().filter().run(test, test.t + 0.005)
    with pytest.raises(ib.InputError, match="cov_rate_hz"):
        Ekf(cov_rate_hz=0.0)


# Median over 8 seeds of rmse_3d(ekf) / rmse_3d(oracle) on the temporal paper protocol, 1200 s
# (600 s aided, 600 s coasting), must stay under this on every grade and family. The oracle
# starts from the true state with every error known at hand-over removed, so the ratio is
# what the filter's own uncertainty at hand-over costs (docs/ekf.md has the table at 3000 s
# and what each excess comes from). Before the filters' noise model followed what the
# simulator draws, air-industrial was at 27.7.
EKF_OVER_FLOOR_BOUND = 2.5


@pytest.mark.slow
@pytest.mark.parametrize("grade", ["paper", "industrial", "tactical"])
def test_ekf_stays_near_the_inertial_floor_on_every_grade_and_family(grade):
    for family in ("land", "air", "paper"):
        ratios = []
        for seed in range(8):
            run = ib.build_run(ib.Scenario(family=family, grade=grade, duration_s=1200.0), seed)
            res = evaluate(run, ["ekf", "oracle"], isolate=False)  # numerics, not isolation
            ratios.append(res["ekf"].metrics["rmse_3d"] / res["oracle"].metrics["rmse_3d"])
        assert np.median(ratios) < EKF_OVER_FLOOR_BOUND, (grade, family, np.round(ratios, 2))
