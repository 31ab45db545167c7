"""Position-error metrics over the scored epochs.

The seed paper reports per-axis RMSE (its eq. (11), Table 4) and an "RMSE average over 3D"
(Table 5) that is the mean of the three axis RMSEs: (23.63 + 22.10 + 81.50) / 3 = 42.41.
Its "accuracy %" is not defined anywhere in the paper and is not computed here.

East, north and up are read as a navigator at the true position reads them: the east and
north arc lengths and the height difference from the truth to the estimate, in the local-level
frame there (the error-state definition of the filters, so their covariances are compared with
the same error). In the tangent plane at the origin, an error of 100 km would instead lean
into "up" by the earth's curvature (d^2 / 2R = 785 m for 100 km). The 3-D norms (rmse_3d,
final and maximum error, r95_3d) are the straight-line distance, free of any frame.
"""

import numpy as np
from scipy.stats import chi2

from ..nav.earth import enu_to_lla, local_enu_offset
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
    "r95_3d",
    "improvement_vs_raw_pct",
    "nees_mean",
    "nees_in_band95",
)
# Per outage (outage protocol): horizontal and 3-D error at its end, maximum horizontal error,
# RMS horizontal and 3-D error over its epochs, horizontal end error over the distance
# travelled in it (%), and the mean position NEES over its epochs.
OUTAGE_METRICS = ("end_h", "end_3d", "max_h", "rms_h", "rms_3d", "drift_pct", "nees_mean")
# Two-sided 95 % band of a 3-dof chi-square: where the position NEES of a consistent filter
# falls at 95 % of the epochs.
NEES_BAND95 = tuple(chi2.ppf([0.025, 0.975], df=3))


def rmse_3d(err):
    """sqrt(mean |e|^2) of errors (M, 3), m."""
    return float(np.sqrt(np.mean(np.sum(np.asarray(err) ** 2, axis=1))))


def nees(err, cov):
    """Normalised estimation error squared e^T P^-1 e per epoch (M,) of errors (M, 3) and
    their covariances (M, 3, 3): chi-square with 3 dof if the covariance is honest."""
    return np.einsum("mi,mi->m", err, np.linalg.solve(cov, err[:, :, None])[:, :, 0])


def _checked_estimate(est_enu, truth_enu):
    est = np.asarray(est_enu, dtype=float)
    truth = np.asarray(truth_enu, dtype=float)
    if est.shape != truth.shape or est.ndim != 2 or est.shape[1] != 3 or len(est) == 0:
        raise InputError(f"estimate: shape {est.shape} given, {truth.shape} required")
    if not np.all(np.isfinite(est)):
        raise InputError("estimate: contains NaN or inf positions")
    return est, truth


def _checked_cov(cov, m):
    cov = np.asarray(cov, dtype=float)
    if cov.shape != (m, 3, 3):
        raise InputError(f"estimate: covariance shape {cov.shape} given, {(m, 3, 3)} required")
    return cov


def local_error(est_enu, truth_enu, origin_lla=None):
    """Errors (M, 3) m of ENU estimates against the truth, in the local-level frame at each true
    position (east and north arc lengths, height difference), or, without origin_lla, in the
    frame the positions are given in."""
    if origin_lla is None:
        return est_enu - truth_enu
    # T (lla_est - lla_true) with T at the truth: minus the truth's offset from the estimate.
    return -local_enu_offset(enu_to_lla(truth_enu, origin_lla), enu_to_lla(est_enu, origin_lla))


def score_outages(est_enu, truth_enu, outage_of, distance, *, origin_lla=None, cov=None):
    """OUTAGE_METRICS of each outage, from the estimates at the scored epochs.

    Parameters
    ----------
    est_enu, truth_enu : (M, 3) m
        Estimate and truth at the scored epochs (the epochs inside outages, in time order).
    outage_of : (M,) int
        The outage of each scored epoch, 0..n-1.
    distance : (n,) m
        Distance travelled in each outage (``drift_pct`` is NaN where it is 0).
    origin_lla, cov
        As for ``score``.

    Returns
    -------
    list of dict
        One dict per outage, OUTAGE_METRICS as keys.
    """
    est, truth = _checked_estimate(est_enu, truth_enu)
    e = local_error(est, truth, origin_lla)
    norm_h = np.linalg.norm(e[:, :2], axis=1)
    norm_3d = np.linalg.norm(est - truth, axis=1)
    q = np.full(len(e), np.nan) if cov is None else nees(e, _checked_cov(cov, len(e)))
    out = []
    for k, d in enumerate(np.asarray(distance, dtype=float)):
        sel = np.flatnonzero(outage_of == k)
        h, e3 = norm_h[sel], norm_3d[sel]
        out.append(
            {
                "end_h": float(h[-1]),
                "end_3d": float(e3[-1]),
                "max_h": float(h.max()),
                "rms_h": float(np.sqrt(np.mean(h**2))),
                "rms_3d": float(np.sqrt(np.mean(e3**2))),
                "drift_pct": 100.0 * float(h[-1]) / d if d > 0 else float("nan"),
                "nees_mean": float(np.mean(q[sel])),
            }
        )
    return out


def score(est_enu, truth_enu, raw_rmse_3d=None, *, origin_lla=None, cov=None):
    """Metrics of estimated ENU positions (M, 3) against the truth (M, 3), m.

    Parameters
    ----------
    est_enu, truth_enu : (M, 3) arrays
        Estimate and truth at the same epochs, ENU m from origin_lla.
    raw_rmse_3d : float, optional
        rmse_3d of the free INS on the same epochs, for ``improvement_vs_raw_pct``.
    origin_lla : (3,), optional
        Origin of the ENU positions; per-axis errors are then taken in the local-level frame
        at each true position (arc lengths east and north, height difference up). Without
        it, in the frame the positions are given in.
    cov : (M, 3, 3), optional
        The method's covariance of its positions, m^2 (local-level ENU), for the NEES.

    Returns
    -------
    dict
        ``rmse_e, rmse_n, rmse_u`` (eq. (11) per axis), ``rmse_avg3`` (their mean, the paper's
        "RMSE average over 3D"), ``rmse_3d`` = sqrt(mean |e|^2), ``rmse_h`` (horizontal),
        ``final_error`` and ``max_error`` (3-D), ``drift_pct`` (growth of the 3-D error from
        the first to the last scored epoch over the distance travelled between them, %),
        ``cep50`` (median horizontal error), ``r95`` (95th percentile of the horizontal
        error), ``r95_3d`` (of the 3-D error), ``improvement_vs_raw_pct`` =
        100 (1 - rmse_3d / raw_rmse_3d), ``nees_mean`` (mean position NEES, 3 if consistent)
        and ``nees_in_band95`` (share of epochs whose NEES lies in the 95 % band of a 3-dof
        chi-square, 0.95 if consistent); the last two NaN without a covariance.
    """
    est, truth = _checked_estimate(est_enu, truth_enu)
    norm_3d = np.linalg.norm(est - truth, axis=1)
    total = rmse_3d(est - truth)
    e = local_error(est, truth, origin_lla)
    axis_rmse = np.sqrt(np.mean(e**2, axis=0))
    norm_h = np.linalg.norm(e[:, :2], axis=1)
    distance = float(np.sum(np.linalg.norm(np.diff(truth, axis=0), axis=1)))
    if cov is None:
        nees_mean = in_band = float("nan")
    else:
        q = nees(e, _checked_cov(cov, len(e)))
        nees_mean = float(np.mean(q))
        in_band = float(np.mean((q >= NEES_BAND95[0]) & (q <= NEES_BAND95[1])))
    return {
        "rmse_e": float(axis_rmse[0]),
        "rmse_n": float(axis_rmse[1]),
        "rmse_u": float(axis_rmse[2]),
        "rmse_avg3": float(np.mean(axis_rmse)),
        "rmse_3d": total,
        "rmse_h": float(np.sqrt(np.mean(norm_h**2))),
        "final_error": float(norm_3d[-1]),
        "max_error": float(np.max(norm_3d)),
        "drift_pct": (
            100.0 * float(norm_3d[-1] - norm_3d[0]) / distance if distance > 0 else float("nan")
        ),
        "cep50": float(np.median(norm_h)),
        "r95": float(np.percentile(norm_h, 95.0)),
        "r95_3d": float(np.percentile(norm_3d, 95.0)),
        "improvement_vs_raw_pct": (
            100.0 * (1.0 - total / raw_rmse_3d) if raw_rmse_3d else float("nan")
        ),
        "nees_mean": nees_mean,
        "nees_in_band95": in_band,
    }
