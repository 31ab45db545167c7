"""Pseudo-measurements of the error-state filter as small objects, in the manner of pyins'
``Measurement``: each says at which samples it updates and what it contributes there, the
innovation z, its covariance R and its rows H of the error state.

The filter (insbench.filters.ekf) asks every measurement due at a sample for its (z, R, H)
at the nominal velocity and attitude, updates once with them stacked, and hands each the
correction it fed back (a measurement may carry error states of its own: ``states``).
"""

import numpy as np

from .states import ATT, VEL


class Measurement:
    """A pseudo-measurement over one run.

    Parameters
    ----------
    samples : (m,) int
        The sample counts after which it updates.

    Attributes
    ----------
    states : slice or None
        Error states of its own, after the filter's; None: none.
    initial_sigma : (len(states),) or None
        Their initial sigma, in their units.
    """

    states = None
    initial_sigma = None

    def __init__(self, samples):
        self.samples = np.asarray(samples)

    def matrices(self, n_k, vel, quat, n):
        """(z, R, H) after sample n_k at the nominal velocity vel (3,) ENU m/s and attitude
        quat (4,) of n error states: the innovation z (m,) (predicted minus measured), its
        covariance R (m, m) and H (m, n), in filterpy's order of ``update``."""
        raise NotImplementedError

    def feed_back(self, dx):
        """Take this measurement's part of the correction dx (n,) the filter fed back."""


class ZeroVelocity(Measurement):
    """A zero-velocity update, v^n = 0 with sigma ``sigma_mps`` per axis, m/s."""

    def __init__(self, samples, sigma_mps):
        super().__init__(samples)
        self.r = np.eye(3) * sigma_mps**2

    def matrices(self, n_k, vel, quat, n):
        h = np.zeros((3, n))
        h[:, VEL] = np.eye(3)
        return np.asarray(vel), self.r, h  # v^n = 0


class LearnedVelocity(Measurement):
    """A learned body-frame velocity v^b and its variance as the measurement of the nominal
    body velocity (TLIO's reading), on its rows ``rows`` (0 forward, 1 left, 2 up).

    Parameters
    ----------
    samples : (m,) int
    regress : callable
        regress(n_k, quat) -> (v_b (1, 3) m/s, variance (1, 3) m^2/s^2) after sample n_k at
        the nominal attitude quat (4,).
    rows : sequence of int
    min_sigma_mps : float
        Floor of the measurement's sigma per axis, m/s.
    """

    def __init__(self, samples, regress, rows, min_sigma_mps):
        super().__init__(samples)
        self.regress, self.rows, self.min_sigma_mps = regress, list(rows), min_sigma_mps

    def matrices(self, n_k, vel, quat, n):
        v_b, var = self.regress(n_k, quat)
        predicted, h = body_velocity(vel, quat, n)
        rows = self.rows
        r = np.diag(np.maximum(var[0], self.min_sigma_mps**2)[rows])
        return (predicted - v_b[0])[rows], r, h[rows]


def body_velocity(vel, quat, n):
    """The nominal body-frame velocity v^b = C_bn_hat v_hat (x forward, y left, z up) and
    its H (3, n) in the error state. With
    C_nb_hat = (I + [psi x]) C_nb, to first order v^b_hat - v^b = C_bn (dv + [v x] psi)."""
    from .dynamics import dcm, skew

    c_bn = dcm(*quat).T
    h = np.zeros((len(c_bn), n))
    h[:, VEL] = c_bn
    h[:, ATT] = c_bn @ skew(*vel)
    return c_bn @ vel, h


def stack_measurements(parts):
    """One update from several pseudo-measurements (z, R, H) of independent errors: z and H
    stacked, R block-diagonal."""
    from scipy.linalg import block_diag

    if len(parts) == 1:
        return parts[0]
    return (
        np.concatenate([p[0] for p in parts]),
        block_diag(*[p[1] for p in parts]),
        np.vstack([p[2] for p in parts]),
    )
