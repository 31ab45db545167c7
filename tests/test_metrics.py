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
    assert m["drift_pct"] == pytest.approx(100 * 2.0 / 7.0)  # path 3 + 4 m
    assert m["cep50"] == pytest.approx(1.0)  # median of 1, 2, 0
    assert m["r95"] == pytest.approx(np.percentile([1, 2, 2], 95))
    assert m["improvement_vs_raw_pct"] == pytest.approx(100 * (1 - np.sqrt(3) / 4))


def test_paper_table_5_average_is_mean_of_table_4_axes():
    # rmse_avg3 reproduces the seed paper's Table 5 from its Table 4.
    for e, n, u, avg in ((23.63, 22.10, 81.50, 42.41), (5.08, 6.93, 66.47, 26.16),
                         (2.39, 6.31, 14.10, 7.60)):  # fmt: skip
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
