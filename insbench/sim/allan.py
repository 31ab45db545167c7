"""Allan deviation of rate samples: how the simulated noise is checked against a datasheet."""

import numpy as np

from ..validation import InputError


def allan_deviation(x, rate_hz, taus):
    """Overlapping Allan deviation of rate samples x (N,) or (N, k) at averaging times taus, s.

    IEEE Std 952-1997, annex C: sigma^2(tau) = < (theta[k+2m] - 2 theta[k+m] + theta[k])^2 >
    / (2 tau^2), with theta the integral of x and m = tau * rate.
    """
    x = np.asarray(x, dtype=float)
    theta = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)]) / rate_hz
    out = []
    for tau in np.atleast_1d(taus):
        m = int(round(tau * rate_hz))
        if m < 1 or 2 * m >= len(theta):
            raise InputError(f"taus: tau = {tau} s needs 1 <= tau*rate and 2 tau < record length")
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        out.append(np.sqrt(np.mean(d**2, axis=0) / (2.0 * (m / rate_hz) ** 2)))
    return np.array(out)
