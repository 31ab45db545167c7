import numpy as np
import pytest

import insbench as ib


def test_metrics_against_hand_computed_values():
    truth = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    est = truth + np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]])
    m = ib.score(est, truth, raw_rmse_3d=4.0)
    assert m["rmse_e"] == pytest.approx(np.sqrt(1 / 3))
    assert m["rmse_n"] == pytest.approx(np.sqrt(4 / 3))
    assert m["rmse_u"] == pytest.approx(np.sqrt(4 / 3))
    assert m["rmse_avg3"] == pytest.approx((np.sqrt(1 / 3) + 2 * np.sqrt(4 / 3)) / 3)
    assert m["rmse_3d"] == pytest.approx(np.sqrt(3.0))  # |e|^2 = 1, 4, 4
    assert m["rmse_h"] == pytest.approx(np.sqrt(5 / 3))  # horizontal |e|^2 = 1, 4, 0
    assert m["final_error"] == pytest.approx(2.0)
    assert m["max_error"] == pytest.approx(2.0)
    assert m["drift_pct"] == pytest.approx(100 * (2.0 - 1.0) / 7.0)  # growth 1 m, path 3 + 4 m
    assert m["cep50"] == pytest.approx(1.0)  # median of 1, 2, 0
    assert m["r95"] == pytest.approx(np.percentile([1, 2, 0], 95))  # horizontal
    assert m["r95_3d"] == pytest.approx(np.percentile([1, 2, 2], 95))
    assert np.isnan(m["nees_mean"]) and np.isnan(m["nees_in_band95"])  # no covariance
    assert m["improvement_vs_raw_pct"] == pytest.approx(100 * (1 - np.sqrt(3) / 4))


def test_paper_table_5_average_is_mean_of_table_4_axes():
    # rmse_avg3 reproduces the seed paper's Table 5 from its Table 4.
    for e, n, u, avg in (
        (23.63, 22.10, 81.50, 42.41),
        (5.08, 6.93, 66.47, 26.16),
        (2.39, 6.31, 14.10, 7.60),
    ):
        truth = np.zeros((1, 3))
        assert ib.score(np.array([[e, n, u]]), truth)["rmse_avg3"] == pytest.approx(avg, abs=0.01)


def test_score_rejects_bad_estimates():
    truth = np.zeros((4, 3))
    with pytest.raises(ValueError, match="shape"):
        ib.score(np.zeros((3, 3)), truth)
    bad = np.zeros((4, 3))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ib.score(bad, truth)


def test_axes_are_read_in_the_local_level_frame_at_the_true_position():
    # 300 km east of the origin, an estimate 10 km further east at the same height: in the
    # tangent plane at the origin the error leans into "up" by about 300/6371 rad (470 m) plus
    # the curvature drop of the chord; a navigator at the true position reads 10 km east and
    # no height error.
    origin = ib.DEFAULT_ORIGIN_LLA
    lla = ib.enu_to_lla(np.array([[300e3, 0.0, 0.0]]), origin)
    lla_err = lla + np.array([[0.0, 10e3 / (6.378e6 * np.cos(lla[0, 0])), 0.0]])
    truth, est = ib.lla_to_enu(lla, origin), ib.lla_to_enu(lla_err, origin)
    plain = ib.score(est, truth)
    local = ib.score(est, truth, origin_lla=origin)
    assert plain["rmse_u"] > 400.0
    assert local["rmse_u"] < 1e-6 and local["rmse_n"] < 1e-6
    east_arc = (lla_err - lla)[0, 1] * ib.nav.metres_per_radian(lla[0, 0], lla[0, 2])[1]
    assert local["rmse_e"] == pytest.approx(east_arc, rel=1e-9)
    # The 3-D norm is the straight-line distance, whatever the frame.
    assert local["rmse_3d"] == pytest.approx(plain["rmse_3d"], rel=1e-12)
    assert local["rmse_3d"] == pytest.approx(np.linalg.norm(est - truth), rel=1e-12)


def test_nees_of_errors_drawn_from_the_covariance_is_consistent():
    gen = np.random.default_rng(0)
    m = 20000
    a = gen.normal(size=(m, 3, 3))
    cov = a @ np.transpose(a, (0, 2, 1)) + 0.1 * np.eye(3)
    err = np.einsum("mij,mj->mi", np.linalg.cholesky(cov), gen.standard_normal((m, 3)))
    metrics = ib.score(err, np.zeros((m, 3)), cov=cov)
    assert metrics["nees_mean"] == pytest.approx(3.0, rel=0.03)
    assert metrics["nees_in_band95"] == pytest.approx(0.95, abs=0.006)
    over = ib.score(err, np.zeros((m, 3)), cov=cov / 4.0)  # a filter twice too confident
    assert over["nees_mean"] == pytest.approx(12.0, rel=0.03)
    with pytest.raises(ValueError, match="covariance shape"):
        ib.score(err, np.zeros((m, 3)), cov=cov[:, :2, :2])
