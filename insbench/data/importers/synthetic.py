"""What the text formats' importers share: the first field of a line that is not a number
(for the message naming it), and GNSS fixes synthesised from a log's reference, for formats
that record no raw receiver (KITTI's OXTS, EuRoC): flagged ``gnss_synthetic`` in run.toml."""

import numpy as np

from ...validation import InputError, require_positive
from ..native import LogError


def first_non_number(fields):
    """Index of the first of fields (str or bytes) that is not a finite number, or None."""
    for k, field in enumerate(fields):
        try:
            if np.isfinite(float(field)):
                continue
        except ValueError:
            pass
        return k
    return None


def synthetic_fixes(t, lla, rate_hz, sigma_h_m, sigma_v_m, seed):
    """GNSS fixes made from reference positions, for logs that record no raw GNSS.

    The true position at epochs ``t[0] + k / rate_hz``, k = 1, 2, ... (as the simulation's
    fixes, docs/conventions.md), interpolated linearly in ECEF between the reference's
    samples, plus one standard normal per epoch and axis from ``default_rng(seed)`` scaled by
    (sigma_h_m, sigma_h_m, sigma_v_m) in the local-level East, North, Up axes at the fix.

    Parameters
    ----------
    t : (N,) s, increasing
    lla : (N, 3) latitude rad, longitude rad, height m
    rate_hz, sigma_h_m, sigma_v_m : float
        Fix rate, Hz, and noise, m (1 sigma).
    seed : int

    Returns
    -------
    dict
        The gnss table: t, lat_deg, lon_deg, height_m, sigma_h_m, sigma_v_m.
    """
    from ...nav.earth import ecef_to_lla, lla_to_ecef, mat_enu_ecef

    try:
        rate_hz = require_positive("gnss_rate_hz", rate_hz)
        sigma_h_m = require_positive("gnss_sigma_h_m", sigma_h_m)
        sigma_v_m = require_positive("gnss_sigma_v_m", sigma_v_m)
    except InputError as exc:
        raise LogError(str(exc)) from None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise LogError(f"seed = {seed!r}: must be an integer")
    span = float(t[-1] - t[0])
    # The tolerance keeps an epoch that lands on the last sample up to rounding.
    n = int(np.floor(span * rate_hz + 1e-9))
    epochs = t[0] + np.arange(1, n + 1) / rate_hz
    if n < 2:
        raise LogError(
            f"the reference spans {span:.3g} s: fewer than 2 synthetic fixes at "
            f"gnss_rate_hz = {rate_hz:g}; raise the rate or import a longer "
            "log"
        )
    xyz = lla_to_ecef(lla)
    truth = np.stack([np.interp(epochs, t, xyz[:, k]) for k in range(3)], axis=1)
    noise = np.random.default_rng(seed).standard_normal((n, 3))  # epoch by epoch: E, N, U
    noise_enu = noise * np.array([sigma_h_m, sigma_h_m, sigma_v_m])
    truth_lla = ecef_to_lla(truth)
    # C_enu_ecef^T turns each fix's ENU noise into ECEF.
    noisy = ecef_to_lla(truth + np.einsum("nji,nj->ni", mat_enu_ecef(truth_lla), noise_enu))
    return {
        "t": epochs,
        "lat_deg": np.rad2deg(noisy[:, 0]),
        "lon_deg": np.rad2deg(noisy[:, 1]),
        "height_m": noisy[:, 2],
        "sigma_h_m": np.full(n, sigma_h_m),
        "sigma_v_m": np.full(n, sigma_v_m),
    }
