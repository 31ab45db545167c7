"""Position-error metrics over the scored epochs.

The seed paper reports per-axis RMSE (its eq. (11), Table 4) and an "RMSE average over 3D"
(Table 5) that is the mean of the three axis RMSEs: (23.63 + 22.10 + 81.50) / 3 = 42.41.
Its "accuracy %" is not defined anywhere in the paper and is not computed here.
"""

import numpy as np

from ..validation import InputError

METRICS = (
    "rmse_e",
    "rmse_n",
    "rmse_u",
    "rmse_avg3",
    "rmse_3d",
    "rmse_h",
    "final_error",
    "max_error",
    "drift_pct",
    "cep50",
    "r95",
    "improvement_vs_raw_pct",
)


def score(est_enu, truth_enu, raw_rmse_3d=None):
    """Metrics of estimated ENU positions (M, 3) against the truth (M, 3), m.

    Parameters
    ----------
    est_enu, truth_enu : (M, 3) arrays
        Estimate and truth at the same epochs.
    raw_rmse_3d : float, optional
        rmse_3d of the free INS on the same epochs, for ``improvement_vs_raw_pct``.

    Returns
    -------
    dict
        ``rmse_e, rmse_n, rmse_u`` (eq. (11) per axis), ``rmse_avg3`` (their mean, the paper's
        "RMSE average over 3D"), ``rmse_3d`` = sqrt(mean |e|^2), ``rmse_h`` (horizontal),
        ``final_error`` and ``max_error`` (3-D), ``drift_pct`` (final 3-D error over the
        distance travelled in the span, %), ``cep50`` (median horizontal error), ``r95``
        (95th percentile of the 3-D error), ``improvement_vs_raw_pct`` =
        100 (1 - rmse_3d / raw_rmse_3d).
    """
    est = np.asarray(est_enu, dtype=float)
    truth = np.asarray(truth_enu, dtype=float)
    if est.shape != truth.shape or est.ndim != 2 or est.shape[1] != 3 or len(est) == 0:
        raise InputError(f"estimate: shape {est.shape} given, {truth.shape} required")
    if not np.all(np.isfinite(est)):
        raise InputError("estimate: contains NaN or inf positions")
    e = est - truth
    axis_rmse = np.sqrt(np.mean(e**2, axis=0))
    norm_3d = np.linalg.norm(e, axis=1)
    norm_h = np.linalg.norm(e[:, :2], axis=1)
    distance = float(np.sum(np.linalg.norm(np.diff(truth, axis=0), axis=1)))
    rmse_3d = float(np.sqrt(np.mean(norm_3d**2)))
    return {
        "rmse_e": float(axis_rmse[0]),
        "rmse_n": float(axis_rmse[1]),
        "rmse_u": float(axis_rmse[2]),
        "rmse_avg3": float(np.mean(axis_rmse)),
        "rmse_3d": rmse_3d,
        "rmse_h": float(np.sqrt(np.mean(norm_h**2))),
        "final_error": float(norm_3d[-1]),
        "max_error": float(np.max(norm_3d)),
        "drift_pct": 100.0 * float(norm_3d[-1]) / distance if distance > 0 else float("nan"),
        "cep50": float(np.median(norm_h)),
        "r95": float(np.percentile(norm_3d, 95.0)),
        "improvement_vs_raw_pct": (
            100.0 * (1.0 - rmse_3d / raw_rmse_3d) if raw_rmse_3d else float("nan")
        ),
    }
